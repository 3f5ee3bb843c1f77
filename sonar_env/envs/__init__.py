"""Gymnasium environments, registered under the ``sonar_env/`` namespace.

A version is data, as in Gymnasium's own CartPole-v0/v1: an id, the entry points and the
keyword arguments that pick its task table and defaults. Every version from v1 on is the
same env class (:class:`~sonar_env.envs.active_mapping.ActiveMappingEnv`) and the same
batched form; a breaking rewrite gets its own folder, as the frozen v0 has (``envs/v0/``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

#: SonarMapping-v0 (deprecated, frozen: ``sonar_env.envs.v0``).
ENV_ID = "sonar_env/SonarMapping-v0"
ENV_ID_V0 = ENV_ID
MAX_EPISODE_STEPS = 20
#: SonarMapping-v1 (supersedes v0): task families with train and test splits.
ENV_ID_V1 = "sonar_env/SonarMapping-v1"
#: SonarMapping-v2: the same env class with v2's task table (``sonar_env.tasks.TASKS_V2``).
ENV_ID_V2 = "sonar_env/SonarMapping-v2"
#: SonarMapping-v1 with the bar on a differential-drive robot in MuJoCo (the .[mujoco] extra).
ENV_ID_MUJOCO = "sonar_env/SonarMappingMujoco-v1"

#: The versions of the current env class: name -> the keyword arguments of its registration.
VERSIONS: dict[str, dict[str, Any]] = {
    "v1": {},
    # v2: v1's class and batched form with v2's task table (sonar_env.tasks.TASKS_V2).
    "v2": {"version": "v2"},
}
#: Every SonarMapping version by name, as ``--env`` takes it.
ENV_IDS: dict[str, str] = {"v0": ENV_ID_V0, **{v: f"sonar_env/SonarMapping-{v}" for v in VERSIONS}}
#: The version a command runs when none is named.
NEWEST = max(VERSIONS, key=lambda v: int(v[1:]))


def env_id(version: str) -> str:
    """The gym id of a SonarMapping version (``"v1"`` -> ``"sonar_env/SonarMapping-v1"``).

    Raises:
        ValueError: On an unknown version.
    """
    if version not in ENV_IDS:
        raise ValueError(f"unknown env version {version!r}: choose one of {sorted(ENV_IDS)}")
    return ENV_IDS[version]


def register_envs() -> None:
    """Register the envs; calling it again (a subprocess worker importing twice) is a no-op."""
    if ENV_ID_V0 not in gym.registry:
        gym.register(
            id=ENV_ID_V0,
            entry_point="sonar_env.envs.v0.sonar_mapping:SonarMappingEnv",
            # workers=1 (default): the in-process batched env; workers=W: W processes of it.
            vector_entry_point="sonar_env.envs.v0.batched:make_batched",
            max_episode_steps=MAX_EPISODE_STEPS,
        )
    for version, kwargs in VERSIONS.items():
        if ENV_IDS[version] not in gym.registry:
            gym.register(
                id=ENV_IDS[version],
                entry_point="sonar_env.envs.active_mapping:ActiveMappingEnv",
                vector_entry_point="sonar_env.envs.active_batched:make_batched",
                # Each task has its own limit, which the env applies itself; a
                # max_episode_steps given to make() only cuts episodes shorter.
                max_episode_steps=None,
                kwargs=dict(kwargs),
            )
    if ENV_ID_MUJOCO not in gym.registry:
        gym.register(
            id=ENV_ID_MUJOCO,
            # mujoco is imported when the env is made, not here: registering needs no extra.
            entry_point="sonar_env.envs.mujoco_mapping:MujocoMappingEnv",
            max_episode_steps=None,
        )


def __getattr__(name: str) -> Any:
    # The env classes are imported on first use: registering needs neither.
    if name == "ActiveMappingEnv":
        from sonar_env.envs.active_mapping import ActiveMappingEnv

        return ActiveMappingEnv
    if name == "SonarMappingEnv":  # v0's class, frozen
        from sonar_env.envs.v0.sonar_mapping import SonarMappingEnv

        return SonarMappingEnv
    raise AttributeError(f"module 'sonar_env.envs' has no attribute {name!r}")


__all__ = [
    "ENV_ID",
    "ENV_IDS",
    "ENV_ID_MUJOCO",
    "ENV_ID_V0",
    "ENV_ID_V1",
    "ENV_ID_V2",
    "MAX_EPISODE_STEPS",
    "NEWEST",
    "VERSIONS",
    "ActiveMappingEnv",
    "SonarMappingEnv",
    "env_id",
    "register_envs",
]
