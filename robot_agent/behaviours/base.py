"""The behaviour contract: what the agent calls on a behaviour, and what a behaviour sees.

A behaviour decides the robot's velocity command at each control tick from the robot's own
sensors and estimates (:class:`Observation`), never from the world's ground truth. The agent
holds one instance per episode: a reset of the world builds a fresh one through the factory
(:func:`robot_agent.behaviours.make_behaviour`), so a behaviour keeps all its per-episode state
in itself and needs no reset hook.

The hooks, in the order a run meets them (all but ``from_context`` and ``step`` have a default
that a behaviour may keep):

- ``from_context(ctx)``: build the behaviour from what the agent offers (:class:`BehaviourContext`),
  passing its constructor exactly the dependencies the constructor declares.
- ``step(obs)``, every control tick: the (v, w) command.
- ``awaiting_decision()``, after each lockstep tick's ``step``: True while the behaviour waits
  for an external decision; the agent then holds the tick's answer, feeding it messages, for up
  to ``decision_timeout_s`` of wall time and calls ``decision_timed_out()`` when that runs out.
- ``on_goal(msg)``, on each :class:`~usar_swarm.base.messages.PolicyGoal` the robot receives.
- ``announced_goals()``, whenever the radio builds a beacon: (current, previous) goal.
- ``status_detail()``, at each status message: the behaviour's fields of the status detail.
- ``close()``, when the agent drops the instance (a reset, or shutdown).

Teammate information is read, not pushed: a behaviour that needs it declares a ``team``
dependency (:class:`~robot_agent.behaviours.team.TeamView`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from usar_swarm.base.config.models import Config, RobotModelConfig
from usar_swarm.base.messages import CmdVel, Odom, PolicyGoal, PolicyObs, Scan

if TYPE_CHECKING:
    from robot_agent.behaviours.team import TeamView
    from robot_agent.perception import Perception

XY = tuple[float, float]


@dataclass
class Observation:
    """What a behaviour sees at a control tick: only the robot's own sensors and estimates."""

    now: float
    scan: Scan | None
    odom: Odom | None
    teleop: CmdVel | None = None
    perception: Perception | None = None


@dataclass(frozen=True, kw_only=True)
class BehaviourContext:
    """Everything the agent can give a behaviour; each behaviour takes only what it declares.

    ``seed`` is this robot's and this episode's (the agent derives it from the run seed, the
    robot's name and the episode); ``team`` is the radio side's view of the teammates;
    ``publish_obs`` sends a decision request to an external policy.
    """

    config: Config
    model: RobotModelConfig
    robot: str
    seed: int
    episode: int = 0
    team: TeamView | None = None
    publish_obs: Callable[[PolicyObs], None] | None = None
    victims: Callable[[], Sequence[tuple[float, float]]] | None = None  # the team's, map frame


class Behaviour(ABC):
    """Base of every behaviour: ``step`` is required, every other hook has a default."""

    @classmethod
    @abstractmethod
    def from_context(cls, ctx: BehaviourContext) -> Behaviour:
        """The behaviour built from the agent's context (a new instance per episode)."""

    @abstractmethod
    def step(self, obs: Observation) -> tuple[float, float]:
        """The (v, w) command for this control tick, in m/s and rad/s."""

    def awaiting_decision(self) -> bool:
        """True while an external decision is pending: in lockstep the tick's answer waits."""
        return False

    @property
    def decision_timeout_s(self) -> float:
        """Wall seconds the agent waits for a pending decision (read only while pending)."""
        return 0.0

    def decision_timed_out(self) -> None:  # noqa: B027 (a hook that may be ignored)
        """No decision within ``decision_timeout_s``: the agent answers the tick regardless."""

    def on_goal(self, msg: PolicyGoal) -> None:  # noqa: B027 (a hook that may be ignored)
        """A goal from an external policy; a behaviour that takes none ignores it."""

    def announced_goals(self) -> tuple[XY | None, XY | None]:
        """(current, previous) goal, for the teammates in the radio beacon; none by default."""
        return None, None

    def status_detail(self) -> dict[str, Any]:
        """This behaviour's entries of the agent's status detail (plain JSON values)."""
        return {}

    def close(self) -> None:  # noqa: B027 (a hook that may be ignored)
        """The agent drops this instance (a reset or shutdown): release what it holds."""
