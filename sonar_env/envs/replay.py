"""A ``sonar-env record`` session replayed as an env: the kwargs that rebuild its env."""

from __future__ import annotations

import os
from typing import Any

from sonar_env.backends.replay import ReplayBackend
from sonar_env.geometry import Pose


def replay_env_kwargs(
    path: str | os.PathLike[str],
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The env arguments and reset options that replay a ``sonar-env record`` session.

    The recording's metadata says how its env was set up (start pose, calibration file);
    the env built from these kwargs, reset with these options on the recorded episode seeds
    and driven by the recorded policy, asks for exactly the recorded captures.

    Returns:
        ``(env_kwargs, reset_options)``: ``backend`` (a sequential :class:`ReplayBackend`),
        ``reward="infogain"`` and the recorded sensing matrix and background if any;
        ``{"pose": start}``.
    """
    backend = ReplayBackend(path)
    meta = backend.recording.meta
    kwargs: dict[str, Any] = {"backend": backend, "reward": "infogain"}
    if meta.get("sensing_matrix"):
        from sonar_env.sensing.model import load_calibration

        kwargs["sensing_matrix"], kwargs["background"] = load_calibration(meta["sensing_matrix"])
    start = meta.get("start_pose") or [0.0, 0.0, 0.0]
    return kwargs, {"pose": Pose(*(float(v) for v in start))}
