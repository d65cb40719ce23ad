"""MADE-Net's reward from the ingredients a decision request carries (its ``reward`` map).

Per macro action: newly explored area and newly known victims are rewarded, re-observed area
and time spent close to a teammate (MADE-Net's local-interaction penalty) are penalized; every
robot gets the team completion bonus once the team reaches the coverage target. The robot
sends the raw ingredients, so each client weighs them as it likes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class RewardWeights:
    explored: float = 1.0  # per m^2 the robot newly explored (its own contribution)
    reobserved: float = 0.02  # per m^2 re-observed (already known at the decision)
    interaction: float = 1.0  # per sim second with a teammate within teammate_radius_m
    completion: float = 100.0  # to every robot when the team reaches the coverage target
    victims: float = 20.0  # per victim the robot's team came to know of during the macro action


def macro_reward(ingredients: Mapping[str, float | None], weights: RewardWeights) -> float:
    """The reward of one finished macro action (the completion bonus is added by the env)."""
    return (
        weights.explored * float(ingredients.get("new_m2") or 0.0)
        - weights.reobserved * float(ingredients.get("reobserved_m2") or 0.0)
        - weights.interaction * float(ingredients.get("interaction_s") or 0.0)
        + weights.victims * float(ingredients.get("victims_found") or 0.0)
    )
