"""An MCAP log of a sonar run that Foxglove opens: poses, detections and the map.

Messages are JSON with Foxglove's schemas (``foxglove.FrameTransform``,
``foxglove.PoseInFrame``, ``foxglove.PointCloud``, ``foxglove.Grid``), so the 3D panel
shows the bar, its detections and the occupancy map without a ROS install::

    with McapLog("run.mcap") as log:
        ...
        if reading is not None:
            log.reading(reading)
            log.grid(sonar.map, reading.stamp)

Topics: ``/tf`` (``map`` -> ``sonar_bar``), ``/sonar/pose``, ``/sonar/detections`` (world
frame points at the bar's height) and ``/map`` (one INT8 cell per map cell: ROS's -1..100).
Needs the ``mcap`` package: ``pip install "sonar-env[mcap]"``.
"""

from __future__ import annotations

import base64
import json
import math
import os
from typing import Any, BinaryIO

import numpy as np

from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap
from sonar_env.perception.sensor import Reading

try:
    from mcap.writer import Writer
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    from gymnasium.error import DependencyNotInstalled

    raise DependencyNotInstalled('McapLog needs mcap: pip install "sonar-env[mcap]"') from exc

#: Foxglove's NumericType values used here.
FLOAT32, INT8 = 7, 2

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_VEC3 = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in "xyz"},
}
_QUAT = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in "xyzw"},
}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_FIELDS = {
    "type": "array",
    "items": {
        "type": "object",
        "properties": {
            "name": {"type": "string"},
            "offset": {"type": "integer"},
            "type": {"type": "integer"},
        },
    },
}
_BYTES = {"type": "string", "contentEncoding": "base64"}
#: The subset of Foxglove's JSON schemas these messages use (foxglove/schemas).
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    "foxglove.PoseInFrame": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    "foxglove.PointCloud": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
        "point_stride": {"type": "integer"},
        "fields": _FIELDS,
        "data": _BYTES,
    },
    "foxglove.Grid": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
        "column_count": {"type": "integer"},
        "cell_size": {
            "type": "object",
            "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
        },
        "row_stride": {"type": "integer"},
        "cell_stride": {"type": "integer"},
        "fields": _FIELDS,
        "data": _BYTES,
    },
}
TOPICS = {
    "/tf": "foxglove.FrameTransform",
    "/sonar/pose": "foxglove.PoseInFrame",
    "/sonar/detections": "foxglove.PointCloud",
    "/map": "foxglove.Grid",
}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _stamp(t: float) -> dict[str, int]:
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _yaw(heading: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(heading / 2), "w": math.cos(heading / 2)}


class McapLog:
    """Writes a sonar run to an MCAP file (JSON messages, Foxglove schemas).

    Args:
        path: The file to write (or an open binary stream).
        frame_id: The world frame's name.
        height: z of the bar and its detections, metres (the rig's 20 cm).
    """

    def __init__(
        self, path: str | os.PathLike[str] | BinaryIO, frame_id: str = "map", height: float = 0.2
    ) -> None:
        self._own = not hasattr(path, "write")
        if isinstance(path, (str, os.PathLike)):
            self._stream: BinaryIO = open(path, "wb")  # closed by close()
        else:
            self._stream = path
        self.frame_id = frame_id
        self.height = float(height)
        self._writer = Writer(self._stream)
        self._writer.start(profile="", library="sonar-env")
        self._channels: dict[str, int] = {}
        for topic, name in TOPICS.items():
            schema = {"title": name, "type": "object", "properties": SCHEMAS[name]}
            sid = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        self.messages = 0

    def _write(self, topic: str, t: float, message: dict[str, Any]) -> None:
        ns = round(t * 1e9)
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=ns,
            publish_time=ns,
            data=json.dumps(message).encode(),
        )
        self.messages += 1

    def pose(self, pose: Pose, t: float, child_frame_id: str = "sonar_bar") -> None:
        """The bar's pose at ``t`` seconds, on ``/tf`` and ``/sonar/pose``."""
        position = {"x": pose.x, "y": pose.y, "z": self.height}
        self._write(
            "/tf",
            t,
            {
                "timestamp": _stamp(t),
                "parent_frame_id": self.frame_id,
                "child_frame_id": child_frame_id,
                "translation": position,
                "rotation": _yaw(pose.heading),
            },
        )
        self._write(
            "/sonar/pose",
            t,
            {
                "timestamp": _stamp(t),
                "frame_id": self.frame_id,
                "pose": {"position": position, "orientation": _yaw(pose.heading)},
            },
        )

    def reading(self, reading: Reading, t: float | None = None, points: Any = None) -> None:
        """A reading's pose and its detections at ``t`` seconds.

        Args:
            reading: A ``MujocoReading`` (its ``stamp`` and world ``points`` are used), or
                any :class:`~sonar_env.perception.sensor.Reading` with ``t`` and ``points`` given.
            t: The time stamp, seconds (default: the reading's ``stamp``).
            points: World-frame detections, shape (k, 2) (default: the reading's).

        Raises:
            ValueError: If the reading has no stamp or points and none are given.
        """
        stamp = getattr(reading, "stamp", None) if t is None else t
        points = getattr(reading, "points", None) if points is None else points
        if stamp is None or points is None:
            raise ValueError(
                "a plain Reading has no time stamp or world points: pass t= and points= "
                "(reading.pose.to_world(roi.centers[reading.detected])), or log a MujocoReading"
            )
        stamp = float(stamp)
        xyz = np.zeros((len(points), 3), dtype=np.float32)
        xyz[:, :2] = np.asarray(points, dtype=float).reshape(-1, 2)
        xyz[:, 2] = self.height
        self.pose(reading.pose, stamp)
        self._write(
            "/sonar/detections",
            stamp,
            {
                "timestamp": _stamp(stamp),
                "frame_id": self.frame_id,
                "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _IDENTITY},
                "point_stride": 12,
                "fields": [
                    {"name": axis, "offset": 4 * i, "type": FLOAT32} for i, axis in enumerate("xyz")
                ],
                "data": base64.b64encode(xyz.astype("<f4").tobytes()).decode(),
            },
        )

    def grid(self, occupancy_map: OccupancyMap, t: float) -> None:
        """The map at ``t`` on ``/map``: ROS OccupancyGrid values as one INT8 field."""
        g = occupancy_map.to_occupancy_grid(self.frame_id, t)
        info = g["info"]
        origin = info["origin"]
        self._write(
            "/map",
            t,
            {
                "timestamp": _stamp(t),
                "frame_id": self.frame_id,
                "pose": {"position": origin["position"], "orientation": origin["orientation"]},
                "column_count": info["width"],
                "cell_size": {"x": info["resolution"], "y": info["resolution"]},
                "row_stride": info["width"],
                "cell_stride": 1,
                "fields": [{"name": "occupancy", "offset": 0, "type": INT8}],
                "data": base64.b64encode(np.asarray(g["data"], dtype=np.int8).tobytes()).decode(),
            },
        )

    def close(self) -> None:
        """Finish the file (its summary and index): Foxglove needs it to seek."""
        if self._writer is not None:
            self._writer.finish()
            if self._own:
                self._stream.close()
            self._writer = None  # type: ignore[assignment]

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
