"""A recording as an acquisition backend: captured echoes served again, deterministically.

``ReplayBackend(run.h5)`` answers ``acquire(pose)`` from a file written by
``sonar-env record`` (:mod:`sonar_env.backends.recording`), in one of two ways:

* ``mode="sequential"`` (default): the records in the order they were taken. The pose
  asked for must be the one recorded (within the tolerances), so an env replaying the
  recorded policy with the recorded seed sees exactly the observations it saw live, and
  a policy that wanders off the recording is stopped with :class:`ReplayMismatch`.
* ``mode="nearest"``: the record whose pose is nearest the one asked for, within the
  tolerances (a pose-grid recording of a real scene becomes an offline env), raising
  :class:`ReplayMismatch` when none is close enough.
"""

from __future__ import annotations

import math
import os
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sonar_env.acoustics.simulator import noise_key
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.backends.recording import Record, Recording, read_recording
from sonar_env.errors import SonarEnvError
from sonar_env.geometry import Pose, wrap_angle
from sonar_env.scene import Scene

ReplayMode = Literal["sequential", "nearest"]


class ReplayMismatch(SonarEnvError, LookupError):
    """The pose asked for is not in the recording (or the recording is used up)."""


class ReplayBackend(AcquisitionBackend):
    """Serve a recording's captures as a backend (see the module docstring).

    Args:
        path: A recording written by ``sonar-env record`` (or a :class:`Recording`).
        mode: ``"sequential"`` or ``"nearest"``.
        tolerance_m: Largest distance between the pose asked for and a recorded one, metres.
        tolerance_rad: Largest heading difference, radians.
        check_pose: In sequential mode, refuse a pose that is not the recorded one.

    Attributes:
        recording: The recording read back (header and records).
        rig_description: The rig the board described when recording (its HELLO).
        scene: The recorded ground-truth scene, or None.

    Raises:
        FileNotFoundError: If there is no such file.
        sonar_env.backends.recording.RecordingError: If it is not a readable recording or holds no
            complete record.
    """

    nondeterministic = False  # a recording gives the same captures every time

    def __init__(
        self,
        path: str | os.PathLike[str] | Recording,
        *,
        mode: ReplayMode = "sequential",
        tolerance_m: float = 0.005,
        tolerance_rad: float = math.radians(2.0),
        check_pose: bool = True,
    ) -> None:
        from sonar_env.backends.recording import RecordingError

        if mode not in ("sequential", "nearest"):
            raise ValueError(f"mode must be 'sequential' or 'nearest', got {mode!r}")
        if not (tolerance_m >= 0 and tolerance_rad >= 0):
            raise ValueError(
                f"tolerances must be >= 0, got {tolerance_m} m and {tolerance_rad} rad"
            )
        self.recording = path if isinstance(path, Recording) else read_recording(path)
        if len(self.recording) == 0:
            raise RecordingError(
                f"{self.recording.path} holds no complete record: nothing to replay"
            )
        self.mode: ReplayMode = mode
        self.tolerance_m = float(tolerance_m)
        self.tolerance_rad = float(tolerance_rad)
        self.check_pose = bool(check_pose)
        r = self.recording
        self.n_tx, self.n_rx, self.n_samples = r.n_tx, r.n_rx, r.n_samples
        self.sample_rate = r.sample_rate
        self.rig_description: dict[str, Any] = r.rig
        self.scene: Scene | None = r.scene
        self._next = 0
        self._poses: NDArray[np.float64] = np.array(
            [_pose_of(rec) for rec in r.records], dtype=float
        )
        unknown = np.flatnonzero(~np.isfinite(self._poses).all(axis=1))
        if mode == "nearest" and unknown.size:
            # Served "nearest" to any pose, a capture of unknown pose would stand in for
            # wherever it was asked (it used to be taken as (0, 0, 0)).
            raise RecordingError(
                f"{r.path}: {unknown.size} of {len(r)} records have no pose (first: record "
                f"{int(unknown[0])}), so mode='nearest' cannot place them; replay it in "
                "sequential mode, or record with a motion backend that reports poses"
            )

    def __len__(self) -> int:
        return len(self.recording)

    @property
    def position(self) -> int:
        """Index of the record the next sequential ``acquire`` returns."""
        return self._next

    def rewind(self, index: int = 0) -> None:
        """Start the sequential replay again from record ``index``."""
        if not 0 <= index <= len(self):
            raise ValueError(f"index must be in [0, {len(self)}], got {index}")
        self._next = int(index)

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """The recorded capture for ``pose``.

        ``rng``, if given, advances by one draw, as the simulator and the emulated board
        draw a capture's noise key, so the caller's generator stays where it was live.

        Raises:
            ReplayMismatch: Sequential: the recording is used up, or its next record was
                taken at another pose. Nearest: no record within the tolerances.
        """
        record = self.record_for(pose)
        if rng is not None:
            noise_key(rng)
        return record.acquisition()

    def record_for(self, pose: Pose) -> Record:
        """The record :meth:`acquire` would serve for ``pose`` (advancing a sequential replay)."""
        if self.mode == "sequential":
            if self._next >= len(self):
                raise ReplayMismatch(
                    f"the recording {self.recording.path} is used up: all {len(self)} "
                    "captures were served (rewind() to start again, or record more)"
                )
            rec = self.recording.records[self._next]
            if self.check_pose and not self._close(self._poses[self._next], pose):
                raise ReplayMismatch(
                    f"record {self._next} of {self.recording.path} was taken at "
                    f"{_fmt(self._poses[self._next])}, not at the pose asked for {_fmt(pose)}: "
                    "replay the recorded policy and seed, or use mode='nearest'"
                )
            self._next += 1
            return rec
        d_xy = np.hypot(self._poses[:, 0] - pose.x, self._poses[:, 1] - pose.y)
        d_h = np.abs(np.angle(np.exp(1j * (self._poses[:, 2] - pose.heading))))
        ok = (d_xy <= self.tolerance_m) & (d_h <= self.tolerance_rad)
        if not ok.any():
            best = int(np.argmin(d_xy + 0.1 * d_h))
            raise ReplayMismatch(
                f"no capture of {self.recording.path} within {self.tolerance_m} m and "
                f"{math.degrees(self.tolerance_rad):.1f} deg of {_fmt(pose)}; the nearest is "
                f"record {best} at {_fmt(self._poses[best])}"
            )
        # Nearest in position, then in heading; ties go to the earliest record.
        score = np.where(ok, d_xy + 0.1 * d_h, np.inf)
        return self.recording.records[int(np.argmin(score))]

    def _close(self, recorded: NDArray[np.float64], pose: Pose) -> bool:
        return (
            math.hypot(recorded[0] - pose.x, recorded[1] - pose.y) <= self.tolerance_m
            and abs(wrap_angle(recorded[2] - pose.heading)) <= self.tolerance_rad
        )


def _pose_of(rec: Record) -> tuple[float, float, float]:
    # The replay is asked for the pose the caller commanded; fall back to the measured one.
    p = rec.commanded_pose or rec.measured_pose
    # NaN, not (0, 0, 0): a capture of unknown pose matches no pose asked for.
    return (math.nan, math.nan, math.nan) if p is None else (p.x, p.y, p.heading)


def _fmt(p: Pose | NDArray[np.float64]) -> str:
    x, y, h = (p.x, p.y, p.heading) if isinstance(p, Pose) else (p[0], p[1], p[2])
    return f"(x={x:.3f} m, y={y:.3f} m, heading={math.degrees(h):.1f} deg)"
