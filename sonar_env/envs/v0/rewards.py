"""Reward functions of the mapping env: privileged "shadow" and ground-truth-free "infogain"."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

RewardName = Literal["shadow", "infogain"]


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms.

    Attributes:
        resolve: Credit for each obstacle newly resolved ("shadow"); taken back if lost.
        shadowed_bonus: Extra credit for resolving an obstacle shadowed at the start pose.
        false_positive: Penalty per false-positive map cell that appears (refunded when it goes).
        unresolved_at_stop: Penalty per obstacle still unresolved when the policy says STOP.
        step: Cost of every step that acquires (time on the rig).
        motion: Cost per metre travelled (turns count 0.1 m per radian).
        blocked: Penalty for commanding a move the robot refuses (wall, obstacle).
        entropy: "infogain" credit per bit of map entropy removed.
    """

    resolve: float = 1.0
    shadowed_bonus: float = 2.0
    false_positive: float = 0.25
    unresolved_at_stop: float = 2.0
    step: float = 0.02
    motion: float = 0.2
    blocked: float = 0.1
    entropy: float = 0.01

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value >= 0:
                raise ValueError(
                    f"RewardConfig.{name} is a magnitude and must be >= 0, got {value}"
                )


def shadow_reward(
    cfg: RewardConfig,
    newly_resolved: int,
    newly_resolved_shadowed: int,
    lost: int,
    lost_shadowed: int,
    fp_change: int,
) -> float:
    """The mapping part of the privileged reward for one step."""
    gained = cfg.resolve * (newly_resolved - lost) + cfg.shadowed_bonus * (
        newly_resolved_shadowed - lost_shadowed
    )
    return gained - cfg.false_positive * fp_change


def infogain_reward(cfg: RewardConfig, entropy_before: float, entropy_after: float) -> float:
    """The ground-truth-free reward: bits of map entropy removed this step."""
    return cfg.entropy * (entropy_before - entropy_after)
