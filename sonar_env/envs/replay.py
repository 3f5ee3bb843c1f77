"""A ``sonar-env record`` session replayed as an env: the kwargs that rebuild its env."""

from __future__ import annotations

import os
from typing import Any

from sonar_env.backends.replay import ReplayBackend, check_same_rig, hello_of_rig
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

    Raises:
        ReplayRigMismatch: If the recording's rig (the board's HELLO) is not the rig of its
            sensing matrix (a calibration's), or of the default model H (the paper's).
    """
    backend = ReplayBackend(path)
    meta = backend.recording.meta
    recorded_rig = backend.rig_description or {}
    kwargs: dict[str, Any] = {"backend": backend, "reward": "infogain"}
    if meta.get("sensing_matrix"):
        from sonar_env.sensing.calibration_run import load_calibration_settings
        from sonar_env.sensing.model import load_calibration

        calibrated = load_calibration_settings(meta["sensing_matrix"]) or {}
        h_rig = calibrated.get("rig") or {}
        check_same_rig(recorded_rig, h_rig, f"its sensing matrix {meta['sensing_matrix']}", path)
        kwargs["sensing_matrix"], kwargs["background"] = load_calibration(meta["sensing_matrix"])
    else:
        from sonar_env.acoustics.rig import Rig

        # No H recorded: the env models the paper's rig, so the recording must be of it.
        check_same_rig(recorded_rig, hello_of_rig(Rig.paper()), "the default model H", path)
    start = meta.get("start_pose") or [0.0, 0.0, 0.0]
    return kwargs, {"pose": Pose(*(float(v) for v in start))}
