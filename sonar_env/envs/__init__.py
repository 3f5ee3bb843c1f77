"""Gymnasium environments, registered under the ``sonar_env/`` namespace."""

from __future__ import annotations

import gymnasium as gym

from sonar_env.envs.sonar_mapping import SonarMappingEnv

ENV_ID = "sonar_env/SonarMapping-v0"
MAX_EPISODE_STEPS = 20
#: SonarMapping-v1 (supersedes v0): task families with train and test splits.
ENV_ID_V1 = "sonar_env/SonarMapping-v1"
#: SonarMapping-v2: the same env class with v2's task table (``sonar_env.tasks.TASKS_V2``).
ENV_ID_V2 = "sonar_env/SonarMapping-v2"
#: The env id of each version.
ENV_IDS = {"v0": ENV_ID, "v1": ENV_ID_V1, "v2": ENV_ID_V2}
#: SonarMapping-v1 with the bar on a differential-drive robot in MuJoCo (the .[mujoco] extra).
ENV_ID_MUJOCO = "sonar_env/SonarMappingMujoco-v1"


def register_envs() -> None:
    """Register the envs; calling it again (a subprocess worker importing twice) is a no-op."""
    if ENV_ID not in gym.registry:
        _register_v0()
    if ENV_ID_V1 not in gym.registry:
        gym.register(
            id=ENV_ID_V1,
            entry_point="sonar_env.envs.active_mapping:ActiveMappingEnv",
            vector_entry_point="sonar_env.envs.active_batched:make_batched_v1",
            # Each task has its own limit (cluster 20, multi 40, room 60), which the env
            # applies itself; a max_episode_steps given to make() only cuts episodes shorter.
            max_episode_steps=None,
        )
    if ENV_ID_V2 not in gym.registry:
        # Versions as data: v2 is v1's class and vector form with v2's task table.
        gym.register(
            id=ENV_ID_V2,
            entry_point="sonar_env.envs.active_mapping:ActiveMappingEnv",
            vector_entry_point="sonar_env.envs.active_batched:make_batched_v1",
            max_episode_steps=None,
            kwargs={"version": "v2"},
        )
    if ENV_ID_MUJOCO not in gym.registry:
        gym.register(
            id=ENV_ID_MUJOCO,
            # mujoco is imported when the env is made, not here: registering needs no extra.
            entry_point="sonar_env.envs.mujoco_mapping:MujocoMappingEnv",
            max_episode_steps=None,
        )


def _register_v0() -> None:
    gym.register(
        id=ENV_ID,
        entry_point="sonar_env.envs.sonar_mapping:SonarMappingEnv",
        # workers=1 (default): the in-process batched env; workers=W: W processes of it.
        vector_entry_point="sonar_env.envs.sharded:make_batched",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


__all__ = [
    "ENV_ID",
    "ENV_IDS",
    "ENV_ID_MUJOCO",
    "ENV_ID_V1",
    "ENV_ID_V2",
    "MAX_EPISODE_STEPS",
    "SonarMappingEnv",
    "register_envs",
]
