"""usar-swarm: a multi-robot Urban Search and Rescue exploration simulator.

This shared package holds what every process needs: config models, messages and their codec,
key expressions, the launcher and CLI, metrics and reports. It imports neither PyBullet nor
KISS-ICP, so a policy client can use it on a machine without them.
"""

__version__ = "0.1.0"
