"""Gymnasium environments, registered under the ``sonar_env/`` namespace."""

from __future__ import annotations

import gymnasium as gym

from sonar_env.envs.sonar_mapping import SonarMappingEnv

ENV_ID = "sonar_env/SonarMapping-v0"
MAX_EPISODE_STEPS = 20


def register_envs() -> None:
    """Register the envs; calling it again (a subprocess worker importing twice) is a no-op."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="sonar_env.envs.sonar_mapping:SonarMappingEnv",
        # workers=1 (default): the in-process batched env; workers=W: W processes of it.
        vector_entry_point="sonar_env.envs.sharded:make_batched",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "SonarMappingEnv", "register_envs"]
