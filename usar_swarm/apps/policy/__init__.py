"""The external-policy interface on the client side (docs/policy.md).

- :class:`UsarParallelEnv`: a PettingZoo ``ParallelEnv`` over real world and agent processes
  (needs the ``rl`` extra: ``pip install 'usar-swarm[rl]'``);
- :class:`PolicyClient`: the bare Zenoh client of one world's decision requests and goals;
- :class:`RewardWeights` / :func:`macro_reward`: MADE-Net's reward from the request's terms.

Everything but the env and ``observation_space`` imports without PettingZoo and Gymnasium: the
env is loaded on first use, and without the extra that use raises an ImportError that says
what to install.
"""

from typing import TYPE_CHECKING, Any

from usar_swarm.apps.policy.client import PolicyClient
from usar_swarm.apps.policy.rewards import RewardWeights, macro_reward
from usar_swarm.apps.policy.spaces import observation_space, to_observation

if TYPE_CHECKING:
    from usar_swarm.apps.policy.env import UsarParallelEnv

__all__ = [
    "PolicyClient",
    "RewardWeights",
    "UsarParallelEnv",
    "macro_reward",
    "observation_space",
    "to_observation",
]


def __getattr__(name: str) -> Any:
    if name == "UsarParallelEnv":
        from usar_swarm.apps.policy.env import UsarParallelEnv

        return UsarParallelEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
