"""The task families of SonarMapping-v1: frozen configurations, each with a train and a test split.

A task says what world an episode is drawn from (:class:`LayoutConfig`), how long it may
last, how it is scored, and whether the rig, the air and the robot's odometry are drawn
per episode (:class:`Randomization`). ``TASKS[name][split]`` is the registry; the test
split of every family is what published numbers use, and it differs from train in
distribution (more poles, other radii, other layouts), not only in seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from recon import RoiGrid
from sonar_env.perception.mapping import WorldGrid

#: The v1 sensor's field of view: a 36 x 20 grid of 1.25 cm cells in the bar frame, from
#: 0.375 m to 0.825 m ahead and 0.125 m to either side (the 1024-sample record reaches
#: 0.88 m; the piston's first null is at +-12.7 deg, about +-0.13 m at 0.6 m).
V1_ROI = RoiGrid(36, 20, 0.0125, (0.60, 0.0))

LayoutKind = Literal["cluster", "multi", "room"]
Split = Literal["train", "test"]


@dataclass(frozen=True)
class Randomization:
    """Per-episode ranges of domain randomisation (uniform draws from the episode's generator).

    Attributes:
        temperature_c: Air temperature range, deg C (H stays at its calibration temperature:
            a warmer room shifts the echoes, as on the rig).
        humidity_pct: Relative humidity range, percent.
        gain_db: Per-channel transmit and receive gain spread, +- dB.
        noise_scale: Range of the factor on the rig's analogue noise (``Rig.noise_lsb``).
        pose_noise_xy: Range of the odometry translation error per move (std), metres.
        pose_noise_heading_deg: Range of the odometry heading error per move (std), degrees.
    """

    temperature_c: tuple[float, float] = (12.0, 32.0)
    humidity_pct: tuple[float, float] = (20.0, 80.0)
    gain_db: float = 1.0
    noise_scale: tuple[float, float] = (0.5, 2.0)
    pose_noise_xy: tuple[float, float] = (0.0, 0.01)
    pose_noise_heading_deg: tuple[float, float] = (0.0, 2.0)

    def __post_init__(self) -> None:
        for name in (
            "temperature_c",
            "humidity_pct",
            "noise_scale",
            "pose_noise_xy",
            "pose_noise_heading_deg",
        ):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"Randomization.{name} must be (low, high), got {(lo, hi)}")
        if not (0.0 <= self.humidity_pct[0] and self.humidity_pct[1] <= 100.0):
            raise ValueError(
                f"Randomization.humidity_pct must lie in [0, 100], got {self.humidity_pct}"
            )
        if not (self.gain_db >= 0 and self.noise_scale[0] > 0 and self.pose_noise_xy[0] >= 0):
            raise ValueError("Randomization: gain_db, noise_scale and pose noise must be >= 0")


@dataclass(frozen=True)
class LayoutConfig:
    """Where the poles, walls and boxes of an episode are, relative to a random start pose.

    Attributes:
        kind: "cluster" (one cluster), "multi" (several clusters and clutter) or "room" (a
            walled room with poles and boxes).
        n_clusters: Inclusive range of the number of clusters.
        poles_per_cluster: Inclusive range of poles per cluster.
        cluster_radius: Poles of a cluster lie within this distance of its centre, metres.
        cluster_range: Range of the first cluster's centre from the start pose, metres.
        cluster_bearing_deg: The first cluster's bearing from the start heading is uniform in
            +- this, degrees (the sensor sees +-12 deg: the agent often has to turn to it).
        pole_radius: Range of pole radii, metres.
        clutter: Inclusive range of lone clutter poles placed anywhere.
        clutter_radius: Range of the clutter poles' radii, metres.
        min_spacing: Minimum gap between pole centres, metres (sets the scoring tolerance).
        shadow_depth: Depth behind its occluder of the planted shadowed pole, metres.
        room_size: Range of the room's side, metres ("room" only).
        boxes: Inclusive range of box obstacles ("room" only).
        box_size: Range of a box's side, metres.
        poles: Inclusive range of the room's total pole count ("room" only).
    """

    kind: LayoutKind = "cluster"
    n_clusters: tuple[int, int] = (1, 1)
    poles_per_cluster: tuple[int, int] = (2, 4)
    cluster_radius: float = 0.13
    cluster_range: tuple[float, float] = (0.45, 0.75)
    cluster_bearing_deg: float = 30.0
    pole_radius: tuple[float, float] = (0.0125, 0.0125)
    clutter: tuple[int, int] = (0, 0)
    clutter_radius: tuple[float, float] = (0.008, 0.02)
    min_spacing: float = 0.10
    shadow_depth: tuple[float, float] = (0.10, 0.14)
    room_size: tuple[float, float] = (1.5, 3.0)
    boxes: tuple[int, int] = (0, 0)
    box_size: tuple[float, float] = (0.10, 0.25)
    poles: tuple[int, int] = (4, 12)

    def __post_init__(self) -> None:
        if self.kind not in ("cluster", "multi", "room"):
            raise ValueError(f"LayoutConfig.kind must be cluster, multi or room, got {self.kind!r}")
        for name in ("n_clusters", "poles_per_cluster", "clutter", "boxes", "poles"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"LayoutConfig.{name} must be 0 <= min <= max, got {(lo, hi)}")
        if self.poles_per_cluster[0] < 2:
            raise ValueError(
                "LayoutConfig.poles_per_cluster: a cluster needs >= 2 poles (one hides)"
            )
        if not self.min_spacing > 2 * max(self.pole_radius[1], self.clutter_radius[1]):
            raise ValueError(
                "LayoutConfig.min_spacing must exceed a pole diameter: poles cannot overlap"
            )

    @property
    def max_radius(self) -> float:
        """The largest pole radius the layout can draw, metres."""
        return max(self.pole_radius[1], self.clutter_radius[1] if self.clutter[1] else 0.0)


@dataclass(frozen=True)
class TaskConfig:
    """One task family in one split.

    Attributes:
        name: The family ("cluster", "multi", "room").
        split: "train" or "test".
        world: The map's grid (the room, when there is one, lies inside it).
        layout: What the episodes hold.
        max_steps: Steps before the env truncates the episode.
        randomize: Domain randomisation on by default in this split.
        randomization: The ranges drawn from when randomising.
        tolerance: Matching tolerance of a pole, metres: below half the minimum spacing, so
            that one blob can never be claimed by two poles. 4.5 cm against 10 cm spacing:
            a 2 degree heading error before the first sighting moves a pole 0.6 m ahead by
            2.1 cm, and a blob sits about one radius in front of its pole's centre.
    """

    name: str
    split: Split
    world: WorldGrid
    layout: LayoutConfig
    max_steps: int
    randomize: bool = False
    randomization: Randomization = field(default_factory=Randomization)
    tolerance: float = 0.045

    def __post_init__(self) -> None:
        if self.split not in ("train", "test"):
            raise ValueError(f"TaskConfig.split must be 'train' or 'test', got {self.split!r}")
        if int(self.max_steps) != self.max_steps or self.max_steps < 1:
            raise ValueError(
                f"TaskConfig.max_steps must be a positive integer, got {self.max_steps}"
            )
        if not 0 < self.tolerance < self.layout.min_spacing / 2:
            raise ValueError(
                f"TaskConfig.tolerance ({self.tolerance} m) must be positive and below half the "
                f"minimum pole spacing ({self.layout.min_spacing / 2} m): one-to-one matching "
                "needs it"
            )


def _task(
    name: str, world: WorldGrid, max_steps: int, train: LayoutConfig, test: LayoutConfig
) -> dict[str, TaskConfig]:
    return {
        "train": TaskConfig(name, "train", world, train, max_steps, randomize=False),
        "test": TaskConfig(name, "test", world, test, max_steps, randomize=True),
    }


#: The registry of task families: ``TASKS[name]["train" | "test"]``.
TASKS: dict[str, dict[str, TaskConfig]] = {
    # One cluster at a random range and bearing from a random start pose: find it, pick the
    # orbit whose pivot matches its range, look behind it, stop.
    "cluster": _task(
        "cluster",
        WorldGrid(2.0, 2.0, 0.025),
        20,
        LayoutConfig("cluster"),
        # Test: more poles, thinner and thicker ones.
        LayoutConfig("cluster", poles_per_cluster=(3, 5), pole_radius=(0.010, 0.016)),
    ),
    # Several clusters and clutter of several radii in a larger arena.
    "multi": _task(
        "multi",
        WorldGrid(2.5, 2.5, 0.025),
        40,
        LayoutConfig("multi", n_clusters=(2, 2), poles_per_cluster=(2, 3), clutter=(1, 2)),
        LayoutConfig(
            "multi",
            n_clusters=(2, 3),
            poles_per_cluster=(2, 4),
            clutter=(2, 4),
            pole_radius=(0.010, 0.016),
        ),
    ),
    # A walled room with poles and boxes: explore, then look behind what was found.
    "room": _task(
        "room",
        WorldGrid(3.0, 3.0, 0.025),
        60,
        LayoutConfig("room", room_size=(1.5, 2.5), boxes=(1, 1), poles=(4, 8)),
        LayoutConfig(
            "room", room_size=(2.0, 3.0), boxes=(1, 2), poles=(6, 12), pole_radius=(0.010, 0.016)
        ),
    ),
}


def get_task(name: str, split: str = "train") -> TaskConfig:
    """The configuration of task ``name`` in ``split``.

    Raises:
        ValueError: On an unknown task or split, naming the known ones.
    """
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; the tasks are {sorted(TASKS)}")
    if split not in TASKS[name]:
        raise ValueError(f"unknown split {split!r}; the splits are 'train' and 'test'")
    return TASKS[name][split]


#: Degrees to radians, for the heading-noise ranges.
DEG = math.pi / 180.0
