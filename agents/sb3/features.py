"""A features extractor for the mapping observation: one small CNN over both maps + the pose.

SB3's default ``CombinedExtractor`` gives each image key its own NatureCNN, whose 8x8
stride-4 first layer blurs 2.5 cm cells away. Stacking occupancy and observed into one
2-channel image keeps the cell-level detail that says "something may hide behind this".
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


class MapFeatures(BaseFeaturesExtractor):
    """CNN over the stacked (occupancy, observed) maps, concatenated with the pose vector.

    Args:
        observation_space: The env's Dict space (keys occupancy, observed, pose).
        features_dim: Output size of the map branch.
    """

    def __init__(self, observation_space: gym.spaces.Dict, features_dim: int = 128) -> None:
        pose_dim = int(_shape(observation_space["pose"])[0])
        super().__init__(observation_space, features_dim + pose_dim)
        shape = _shape(observation_space["occupancy"])
        self.image = len(shape) == 3
        self.cnn: nn.Module
        if self.image:
            # Stride 2 from the first layer: a cell (2.5 cm) is still resolved by the 5x5
            # kernels, and the network stays cheap enough for PPO on two CPU cores.
            self.cnn = nn.Sequential(
                nn.Conv2d(2, 16, 5, stride=2, padding=2),
                nn.ReLU(),
                nn.Conv2d(16, 16, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                n = self.cnn(torch.zeros(1, 2, *shape[1:])).shape[1]
        else:
            self.cnn = nn.Flatten()
            n = 2 * int(shape[0])
        self.head = nn.Sequential(nn.Linear(n, features_dim), nn.ReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Features of a batch of observations (images already scaled to [0, 1] by SB3)."""
        maps = torch.cat([obs["occupancy"], obs["observed"]], dim=1)
        return torch.cat([self.head(self.cnn(maps)), obs["pose"]], dim=1)


def _shape(space: gym.Space) -> tuple[int, ...]:
    if space.shape is None:
        raise ValueError(f"MapFeatures needs Box observations with a shape, got {space}")
    return tuple(space.shape)


def policy_kwargs(features_dim: int = 128, net_arch: Sequence[int] = (128, 128)) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for ``MultiInputPolicy`` with :class:`MapFeatures` (what train uses).

    ``PPO("MultiInputPolicy", env, policy_kwargs=agents.policy_kwargs())`` gives the network
    of `sonar-env train`: one small CNN over both maps instead of a NatureCNN per map.

    Args:
        features_dim: Output size of the map branch.
        net_arch: Hidden layers of the policy and value heads.

    Returns:
        The keywords, ready for SB3.
    """
    return {
        "features_extractor_class": MapFeatures,
        "features_extractor_kwargs": {"features_dim": int(features_dim)},
        "net_arch": [int(n) for n in net_arch],
    }
