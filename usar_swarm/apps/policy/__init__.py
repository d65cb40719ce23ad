"""The external-policy interface on the client side (docs/policy.md).

- :class:`UsarParallelEnv`: a PettingZoo ``ParallelEnv`` over real world and agent processes;
- :class:`PolicyClient`: the bare Zenoh client of one world's decision requests and goals;
- :class:`RewardWeights` / :func:`macro_reward`: MADE-Net's reward from the request's terms.
"""

from usar_swarm.apps.policy.client import PolicyClient
from usar_swarm.apps.policy.env import UsarParallelEnv
from usar_swarm.apps.policy.rewards import RewardWeights, macro_reward
from usar_swarm.apps.policy.spaces import observation_space, to_observation

__all__ = [
    "PolicyClient",
    "RewardWeights",
    "UsarParallelEnv",
    "macro_reward",
    "observation_space",
    "to_observation",
]
