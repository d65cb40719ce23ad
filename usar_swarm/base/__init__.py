"""The shared base: config models, messages and their codec, keys, transport, comm models,
metrics. It imports no process package (``world_server``, ``robot_agent``) and no application
(``usar_swarm.apps``), and neither PyBullet nor KISS-ICP, so a policy client can use it on a
machine without them.
"""
