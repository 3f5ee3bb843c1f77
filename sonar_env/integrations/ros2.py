"""ROS 2 messages and bags of a sonar run, without a ROS install (``rosbags``).

The messages are the ROS 2 Humble types of ``rosbags``' typestore, so RViz, ``ros2 bag
play``, Foxglove's ROS 2 panels and nav2 read the bag as a robot's own::

    with SonarBag("run_bag") as bag:  # a rosbag2 folder, MCAP storage
        ...
        if reading is not None:
            bag.reading(reading, roi, reading.stamp, odometry=odom, truth=true_pose)
            bag.map(sonar.map, reading.stamp)

Topics, frames after REP 105 (``world`` -> ``odom`` -> ``sonar_bar``):

========================  ================================  ================================
topic                     type                              what
========================  ================================  ================================
``/map``                  ``nav_msgs/msg/OccupancyGrid``    the fused map, frame ``world``
``/sonar/detections``     ``sensor_msgs/msg/PointCloud2``   a reading's detections in the
                                                            bar frame ``sonar_bar`` (x
                                                            forward, y left, z 0): float32
                                                            x, y, z, intensity (the
                                                            reconstruction's magnitude)
``/sonar/capture``        ``std_msgs/msg/Float32MultiArray`` the raw full-matrix capture
``/tf``                   ``tf2_msgs/msg/TFMessage``        ``world -> odom`` (the
                                                            correction of the odometry),
                                                            ``odom -> sonar_bar`` (the
                                                            odometry), and the truth as
                                                            ``world -> sonar_bar_truth``
========================  ================================  ================================

The capture's layout (:func:`capture_msg`): three dimensions ``tx`` (transmitter fired),
``rx`` (receiver), ``sample`` (at the rig's sample rate), row-major as ``std_msgs``'s
MultiArrayLayout defines it (``dim[i].stride`` = product of the sizes from ``i`` on,
``data_offset`` 0); values are ADC counts. ``world -> sonar_bar`` composed is the pose
the reading was fused at; with no odometry given, ``world -> odom`` is the identity.

Every message is stamped on the loop's clock (simulated time, or the board's), and the bag's
log time is the same stamp. The storage is MCAP where ``rosbags`` writes it (Foxglove opens
the file as it is), else SQLite 3. Needs ``rosbags``: ``pip install "sonar-env[ros2]"``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import OccupancyMap, ros_time
from sonar_env.perception.sensor import Reading

try:
    from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.store import Typestore
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    from gymnasium.error import DependencyNotInstalled

    raise DependencyNotInstalled(
        "ROS 2 messages and bags need rosbags: pip install 'sonar-env[ros2]'"
    ) from exc

#: Message types of the sonar's topics.
TOPICS: dict[str, str] = {
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/sonar/detections": "sensor_msgs/msg/PointCloud2",
    "/sonar/capture": "std_msgs/msg/Float32MultiArray",
    "/tf": "tf2_msgs/msg/TFMessage",
}
#: The capture's dimensions, outermost first (:func:`capture_msg`).
CAPTURE_LABELS = ("tx", "rx", "sample")
#: sensor_msgs/msg/PointField's FLOAT32.
_FLOAT32 = 7
_CLOUD_FIELDS = ("x", "y", "z", "intensity")


@cache
def typestore() -> Typestore:
    """The ROS 2 Humble message types (``rosbags``' typestore), built once."""
    return get_typestore(Stores.ROS2_HUMBLE)


def message(msgtype: str, value: Mapping[str, Any]) -> Any:
    """A typed message of ``msgtype`` from nested dicts of its fields.

    Fields of a nested message are dicts; arrays of numbers become numpy arrays of the
    field's type (what ``rosbags`` serialises). ``message("nav_msgs/msg/OccupancyGrid",
    occupancy_map.to_occupancy_grid().message())`` is the map's message.

    Raises:
        ValueError: If a field of the type is missing from ``value`` or ``value`` has one
            the type does not.
    """
    ts = typestore()
    # rosbags types the definitions as a wide union; this walk reads them by node kind.
    fielddefs: Any = ts.fielddefs[msgtype][1]
    names = [name for name, _ in fielddefs]
    if set(value) != set(names):
        raise ValueError(
            f"{msgtype} has the fields {names}, got {sorted(value)}: build the dict from "
            "the message definition"
        )
    kwargs: dict[str, Any] = {}
    for name, (kind, detail) in fielddefs:
        v = value[name]
        if kind.name == "NAME":
            kwargs[name] = message(detail, v)
        elif kind.name in ("SEQUENCE", "ARRAY") and detail[0][0].name == "BASE":
            base = detail[0][1][0]
            kwargs[name] = v if base == "string" else np.asarray(v, dtype=_DTYPES[base])
        elif kind.name in ("SEQUENCE", "ARRAY"):
            kwargs[name] = [message(detail[0][1], item) for item in v]
        else:
            kwargs[name] = v
    return ts.types[msgtype](**kwargs)


_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def header(stamp: float, frame_id: str) -> dict[str, Any]:
    """A ``std_msgs/msg/Header`` as a dict."""
    return {"stamp": ros_time(stamp), "frame_id": frame_id}


def yaw_quaternion(heading: float) -> dict[str, float]:
    """The ``geometry_msgs/msg/Quaternion`` of a rotation by ``heading`` about z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(heading / 2), "w": math.cos(heading / 2)}


def quaternion_yaw(q: Any) -> float:
    """The heading (rotation about z) of a quaternion with fields x, y, z, w."""
    # The z-y-x Euler yaw: exact for a planar rotation, the projection otherwise.
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def occupancy_grid_msg(occupancy_map: OccupancyMap, stamp: float, frame_id: str = "world") -> Any:
    """The map as a ``nav_msgs/msg/OccupancyGrid`` (:meth:`OccupancyMap.to_occupancy_grid`)."""
    grid = occupancy_map.to_occupancy_grid(frame_id, stamp)
    return message("nav_msgs/msg/OccupancyGrid", grid.message())


def point_cloud_msg(
    points: NDArray[np.float64],
    stamp: float,
    frame_id: str = "sonar_bar",
    intensity: NDArray[np.float64] | None = None,
) -> Any:
    """Planar points as a ``sensor_msgs/msg/PointCloud2``: float32 x, y, z (0), intensity.

    Args:
        points: The points in ``frame_id``, shape (k, 2), metres.
        stamp: The header's stamp, seconds.
        frame_id: Their frame (the bar's by default).
        intensity: One value per point (default 1).
    """
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    cloud = np.zeros((len(xy), len(_CLOUD_FIELDS)), dtype="<f4")
    cloud[:, :2] = xy
    cloud[:, 3] = 1.0 if intensity is None else np.asarray(intensity, dtype=float).reshape(-1)
    step = 4 * len(_CLOUD_FIELDS)
    return message(
        "sensor_msgs/msg/PointCloud2",
        {
            "header": header(stamp, frame_id),
            "height": 1,
            "width": len(xy),
            "fields": [
                {"name": name, "offset": 4 * i, "datatype": _FLOAT32, "count": 1}
                for i, name in enumerate(_CLOUD_FIELDS)
            ],
            "is_bigendian": False,
            "point_step": step,
            "row_step": step * len(xy),
            "data": np.frombuffer(cloud.tobytes(), dtype=np.uint8),
            "is_dense": True,
        },
    )


def cloud_points(msg: Any) -> NDArray[np.float32]:
    """The (k, 4) float32 x, y, z, intensity of a cloud :func:`point_cloud_msg` wrote."""
    return np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dtype="<f4").reshape(
        -1, len(_CLOUD_FIELDS)
    )


def capture_msg(echoes: NDArray[np.float64]) -> Any:
    """A raw capture (n_tx, n_rx, n_samples) as a ``std_msgs/msg/Float32MultiArray``.

    The layout's dimensions are ``tx``, ``rx``, ``sample`` (:data:`CAPTURE_LABELS`),
    row-major: sample ``s`` of receiver ``r`` on transmitter ``t``'s shot is
    ``data[t * dim[1].stride + r * dim[2].stride + s]``.
    """
    e = np.asarray(echoes, dtype=np.float32)
    if e.ndim != 3:
        raise ValueError(f"a capture is (n_tx, n_rx, n_samples), got shape {e.shape}")
    strides = [int(np.prod(e.shape[i:])) for i in range(3)]
    return message(
        "std_msgs/msg/Float32MultiArray",
        {
            "layout": {
                "dim": [
                    {"label": label, "size": size, "stride": stride}
                    for label, size, stride in zip(CAPTURE_LABELS, e.shape, strides, strict=True)
                ],
                "data_offset": 0,
            },
            "data": e.reshape(-1),
        },
    )


def transform(stamp: float, parent: str, child: str, pose: Pose, z: float = 0.0) -> dict[str, Any]:
    """A ``geometry_msgs/msg/TransformStamped`` (as a dict) placing ``child`` at ``pose``."""
    return {
        "header": header(stamp, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": pose.x, "y": pose.y, "z": float(z)},
            "rotation": yaw_quaternion(pose.heading),
        },
    }


def correction(estimate: Pose, odometry: Pose) -> Pose:
    """The ``world -> odom`` transform that takes the ``odometry`` pose to ``estimate``."""
    inverse = odometry.inverse()
    return estimate.compose(inverse.x, inverse.y, inverse.heading)


@dataclass(frozen=True)
class Frames:
    """The names of the TF frames a bag uses.

    Attributes:
        world: The fixed frame the map is in.
        odom: The odometry's frame.
        bar: The bar's frame (the estimate's).
        truth: The bar's true pose's frame, a child of ``world``.
    """

    world: str = "world"
    odom: str = "odom"
    bar: str = "sonar_bar"
    truth: str = "sonar_bar_truth"


class SonarBag:
    """Writes a sonar run as a ROS 2 bag (a rosbag2 folder) of typed messages.

    Args:
        path: The bag's folder, which must not exist yet (rosbag2's rule).
        storage: "mcap" (default, Foxglove opens it; SQLite 3 where ``rosbags`` has no
            MCAP writer) or "sqlite3".
        frames: TF frame names.
        height: z of the bar above the world frame, metres (the rig's 20 cm).
        capture: Also write each raw capture on ``/sonar/capture`` (64 KiB a reading).

    Raises:
        ValueError: If ``path`` exists.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: Literal["mcap", "sqlite3"] = "mcap",
        frames: Frames | None = None,
        height: float = 0.2,
        capture: bool = True,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f"{self.path} exists: a ROS 2 bag is written to a new folder")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        plugin = getattr(StoragePlugin, "MCAP", None) if storage == "mcap" else None
        self.storage = "mcap" if plugin is not None else "sqlite3"
        self._writer = Writer(self.path, version=8, storage_plugin=plugin or StoragePlugin.SQLITE3)
        self._writer.open()
        ts = typestore()
        self._connections = {
            topic: self._writer.add_connection(topic, msgtype, typestore=ts)
            for topic, msgtype in TOPICS.items()
            if capture or topic != "/sonar/capture"
        }
        self.frames = frames or Frames()
        self.height = float(height)
        self.messages = 0
        self._closed = False

    def write(self, topic: str, stamp: float, msg: Any) -> None:
        """Serialise ``msg`` (of ``topic``'s type) at log time ``stamp`` seconds."""
        ts = typestore()
        t = ros_time(stamp)
        self._writer.write(
            self._connections[topic],
            t["sec"] * 1_000_000_000 + t["nanosec"],
            ts.serialize_cdr(msg, TOPICS[topic]),
        )
        self.messages += 1

    def tf(
        self,
        stamp: float,
        estimate: Pose,
        *,
        odometry: Pose | None = None,
        truth: Pose | None = None,
    ) -> None:
        """The bar's TF: ``world -> odom -> sonar_bar``, and the truth beside it.

        Args:
            stamp: Seconds on the loop's clock.
            estimate: Where the bar is believed to be (where readings are fused).
            odometry: The bar's odometry pose (None: the estimate, ``world -> odom`` the
                identity).
            truth: The bar's true pose, published as ``world -> sonar_bar_truth``.
        """
        f = self.frames
        odom = odometry if odometry is not None else estimate
        items = [
            transform(stamp, f.world, f.odom, correction(estimate, odom)),
            transform(stamp, f.odom, f.bar, odom, self.height),
        ]
        if truth is not None:
            items.append(transform(stamp, f.world, f.truth, truth, self.height))
        self.write("/tf", stamp, message("tf2_msgs/msg/TFMessage", {"transforms": items}))

    def detections(
        self,
        stamp: float,
        points: NDArray[np.float64],
        intensity: NDArray[np.float64] | None = None,
    ) -> None:
        """Bar-frame detections (k, 2) on ``/sonar/detections``."""
        self.write(
            "/sonar/detections", stamp, point_cloud_msg(points, stamp, self.frames.bar, intensity)
        )

    def capture(self, stamp: float, echoes: NDArray[np.float64]) -> None:
        """A raw capture on ``/sonar/capture`` (skipped when the bag was made without)."""
        if "/sonar/capture" in self._connections:
            self.write("/sonar/capture", stamp, capture_msg(echoes))

    def map(self, occupancy_map: OccupancyMap, stamp: float) -> None:
        """The map on ``/map``, in the world frame."""
        self.write("/map", stamp, occupancy_grid_msg(occupancy_map, stamp, self.frames.world))

    def reading(
        self,
        reading: Reading,
        roi: RoiGrid,
        stamp: float,
        *,
        estimate: Pose | None = None,
        odometry: Pose | None = None,
        truth: Pose | None = None,
    ) -> None:
        """A reading's TF (at its fused pose), detections and capture.

        Args:
            reading: The reading; its ``detected`` cells of ``roi`` are the detections, its
                ``acquisition`` (if kept) the capture.
            roi: The grid of the reading's cells (the sensing matrix's).
            stamp: Seconds on the loop's clock.
            estimate: The pose the reading was fused at (default: the reading's ``pose``).
            odometry: The bar's odometry pose (see :meth:`tf`).
            truth: The bar's true pose (see :meth:`tf`).
        """
        fused = estimate if estimate is not None else reading.pose
        self.tf(stamp, fused, odometry=odometry, truth=truth)
        detected = np.asarray(reading.detected, dtype=bool).reshape(-1)
        self.detections(
            stamp,
            roi.centers[detected],
            np.asarray(reading.image, dtype=float).reshape(-1)[detected],
        )
        if reading.acquisition is not None:
            self.capture(stamp, reading.acquisition.echoes)

    def close(self) -> None:
        """Finish the bag (its metadata.yaml and the storage's index)."""
        if not self._closed:
            self._writer.close()
            self._closed = True

    def __enter__(self) -> SonarBag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------ reading a robot's bag
#: The message types a path is read from.
PATH_TYPES = (
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "geometry_msgs/msg/PoseStamped",
)


class BagTopicError(ValueError):
    """A bag lacks the topic asked for, or holds it in a type that gives no path."""


def bag_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """``{topic: message type}`` of a ROS 2 bag.

    Raises:
        BagTopicError: If ``path`` is not a bag rosbags can read.
    """
    with _open(Path(path)) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


@contextmanager
def _open(bag: Path) -> Iterator[Reader]:
    """The bag's reader, open; one that will not open is the user's error, in one line."""
    try:
        reader = Reader(bag)
        reader.open()
    except (ReaderError, OSError) as exc:
        raise BagTopicError(f"{bag} is not a ROS 2 bag that rosbags reads: {exc}") from None
    try:
        yield reader
    finally:
        reader.close()


def _listing(topics: Mapping[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"


def read_path(
    path: str | os.PathLike[str], topic: str, tf_frame: str | None = None
) -> list[tuple[float, Pose]]:
    """The planar poses a robot's bag records on ``topic``, in time order.

    Args:
        path: The bag (a rosbag2 folder, or its MCAP or SQLite file).
        topic: A ``nav_msgs/msg/Odometry``, ``geometry_msgs/msg/PoseStamped`` or
            ``tf2_msgs/msg/TFMessage`` topic.
        tf_frame: For a TF topic, the child frame whose transforms are the path (the
            robot's base, ``base_link``); ignored for the other types.

    Returns:
        ``(stamp, pose)`` pairs: the header's stamp in seconds, the pose's x, y and the
        yaw of its orientation.

    Raises:
        BagTopicError: If the bag has no ``topic``, its type is none of :data:`PATH_TYPES`,
            a TF topic is read without ``tf_frame`` or holds no transform of it, or it holds
            no message; each message names the bag's topics.
    """
    bag = Path(path)
    with _open(bag) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        if topic not in topics:
            raise BagTopicError(f"{bag} has no topic {topic}; its topics: {_listing(topics)}")
        msgtype = topics[topic]
        if msgtype not in PATH_TYPES:
            raise BagTopicError(
                f"{topic} in {bag} is {msgtype}, which holds no pose: give a topic of "
                f"{', '.join(PATH_TYPES)}; the bag's topics: {_listing(topics)}"
            )
        if msgtype == "tf2_msgs/msg/TFMessage" and not tf_frame:
            raise BagTopicError(
                f"{topic} in {bag} is TF: name the robot's frame with --tf-frame (base_link, "
                f"say); the bag's topics: {_listing(topics)}"
            )
        ts = typestore()
        poses = list(_poses(reader, topic, msgtype, tf_frame, ts))
    if not poses:
        what = f"a transform to {tf_frame}" if msgtype == "tf2_msgs/msg/TFMessage" else "a message"
        raise BagTopicError(
            f"{topic} in {bag} holds no {what}; the bag's topics: {_listing(topics)}"
        )
    poses.sort(key=lambda item: item[0])
    return poses


def _poses(
    reader: Reader, topic: str, msgtype: str, tf_frame: str | None, ts: Typestore
) -> Iterable[tuple[float, Pose]]:
    connections = [c for c in reader.connections if c.topic == topic]
    for _, _, raw in reader.messages(connections=connections):
        msg: Any = ts.deserialize_cdr(raw, msgtype)
        if msgtype == "tf2_msgs/msg/TFMessage":
            for item in msg.transforms:
                if item.child_frame_id == tf_frame:
                    p = item.transform.translation
                    yield (
                        _stamp(item.header.stamp),
                        Pose(p.x, p.y, quaternion_yaw(item.transform.rotation)),
                    )
            continue
        pose = msg.pose.pose if msgtype == "nav_msgs/msg/Odometry" else msg.pose
        yield (
            _stamp(msg.header.stamp),
            Pose(pose.position.x, pose.position.y, quaternion_yaw(pose.orientation)),
        )


def _stamp(t: Any) -> float:
    return float(t.sec) + 1e-9 * float(t.nanosec)
