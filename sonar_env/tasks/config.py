"""The task families of SonarMapping-v1: frozen configurations, each with a train and a test split.

A task says what world an episode is drawn from (:class:`LayoutConfig`), how long it may
last, how it is scored, and whether the rig, the air and the robot's odometry are drawn
per episode (:class:`Randomization`). ``TASKS[name][split]`` is the registry; the test
split of every family is what published numbers use, and it differs from train in
distribution (more poles, other radii, other layouts), not only in seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from recon import RoiGrid
from sonar_env.perception.mapping import WorldGrid

#: The v1 sensor's field of view: a 36 x 20 grid of 1.25 cm cells in the bar frame, from
#: 0.375 m to 0.825 m ahead and 0.125 m to either side (the 1024-sample record reaches
#: 0.88 m; the piston's first null is at +-12.7 deg, about +-0.13 m at 0.6 m).
V1_ROI = RoiGrid(36, 20, 0.0125, (0.60, 0.0))

LayoutKind = Literal["cluster", "multi", "room"]
#: Free floor kept clear around the start pose and between a box and any pole, metres.
CLEARANCE = 0.35
#: Poles keep this far inside the floor's edges, metres.
EDGE_MARGIN = 0.1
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
        sector_clusters: Which clusters are drawn in the sector of ``cluster_range`` and
            ``cluster_bearing_deg`` about the start pose: "first" (v1: the others anywhere
            on the floor) or "all" (every cluster: a task whose clusters the step budget
            can reach).
        clutter_range: Range of the clutter poles' distance from the start pose, metres;
            None: anywhere on the floor (v1).
        clutter_bearing_deg: The clutter's bearing from the start heading is uniform in +-
            this, degrees (with ``clutter_range``).
        cluster_gap: Least distance from a new cluster's centre to any pole placed before
            it, metres (each cluster is a place to go and look at).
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
    sector_clusters: Literal["first", "all"] = "first"
    clutter_range: tuple[float, float] | None = None
    clutter_bearing_deg: float = 180.0
    cluster_gap: float = 0.4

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
        if self.sector_clusters not in ("first", "all"):
            raise ValueError(
                "LayoutConfig.sector_clusters must be 'first' or 'all', got "
                f"{self.sector_clusters!r}"
            )
        ranges = [("cluster_range", self.cluster_range)]
        if self.clutter_range is not None:
            ranges.append(("clutter_range", self.clutter_range))
        for name, (lo, hi) in ranges:
            if not 0 < lo <= hi:
                raise ValueError(f"LayoutConfig.{name} must be 0 < near <= far, got {(lo, hi)}")
        for name in ("cluster_bearing_deg", "clutter_bearing_deg"):
            if not 0 <= getattr(self, name) <= 180:
                raise ValueError(f"LayoutConfig.{name} must lie in [0, 180] degrees")
        fit = cluster_capacity(self.cluster_radius, self.min_spacing)
        if self.poles_per_cluster[1] > fit:
            raise ValueError(
                f"LayoutConfig.poles_per_cluster: at most {fit} poles fit in a cluster of radius "
                f"{self.cluster_radius} m at {self.min_spacing} m spacing, the range asks for "
                f"up to {self.poles_per_cluster[1]}: lower poles_per_cluster or raise "
                "cluster_radius"
            )
        if self.sector_clusters == "all":
            # Clusters apart by cluster_gap, all within the sector's annulus: their count
            # must fit in it (area of the annulus sector over a disc of cluster_gap / 2).
            lo, hi = self.cluster_range
            width = math.radians(2 * self.cluster_bearing_deg)
            area = (
                0.5
                * width
                * ((hi + self.cluster_radius) ** 2 - max(lo - self.cluster_radius, 0) ** 2)
            )
            room = int(0.9069 * area / (math.pi * (self.cluster_gap / 2) ** 2)) + 1
            if self.n_clusters[1] > room:
                raise ValueError(
                    f"LayoutConfig.n_clusters: at most {room} clusters {self.cluster_gap} m apart "
                    f"fit in the sector {self.cluster_range} m, +-{self.cluster_bearing_deg} deg; "
                    "widen cluster_range or cluster_bearing_deg, or lower n_clusters"
                )

    def min_moves(self) -> int:
        """A lower bound of the moves any policy needs to resolve a shadowed pole of each cluster.

        A shadowed pole hides behind its occluder from the start pose: seeing it takes at
        least one move, and the orbits turn 15 deg a move, so two per cluster (one cluster
        seen from the start pose still needs its look behind).
        """
        return 2 * self.n_clusters[1]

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
        expert_moves: The privileged expert's mean moves on this task's test split (the
            gate table of docs/env.md), or None: ``max_steps`` must leave it half again
            as many (the gate ``max_steps >= 1.5 x expert moves``).
    """

    name: str
    split: Split
    world: WorldGrid
    layout: LayoutConfig
    max_steps: int
    randomize: bool = False
    randomization: Randomization = field(default_factory=Randomization)
    tolerance: float = 0.045
    expert_moves: float | None = None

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
        self._check_fits()
        need = self.layout.min_moves()
        if self.expert_moves is not None:
            need = max(need, math.ceil(1.5 * self.expert_moves))
        if self.max_steps < need:
            raise ValueError(
                f"TaskConfig.max_steps ({self.max_steps}) is below what the task needs ({need}: "
                f"two moves per cluster, and 1.5x the expert's {self.expert_moves} moves): "
                "raise max_steps, or ask for fewer clusters"
            )

    def _check_fits(self) -> None:
        """Raise ValueError when the layout's sector or its poles cannot fit on the floor."""
        lay = self.layout
        side = min(self.world.width, self.world.height)
        if lay.kind == "room":
            side = min(side, lay.room_size[0])
        # The farthest a pole can lie from a start pose: corner to corner of the floor,
        # the start CLEARANCE and the pole EDGE_MARGIN in from the edges.
        reach = math.hypot(side - CLEARANCE - EDGE_MARGIN, side - CLEARANCE - EDGE_MARGIN)
        sectors = [("cluster_range", lay.cluster_range, lay.cluster_radius)]
        if lay.clutter_range is not None:
            sectors.append(("clutter_range", lay.clutter_range, 0.0))
        for name, (lo, hi), spread in sectors:
            if lo - spread > reach:
                raise ValueError(
                    f"LayoutConfig.{name} {(lo, hi)} m does not fit the {side:.2f} m floor of "
                    f"task {self.name!r}: no pole lies farther than {reach:.2f} m from a start "
                    f"pose; lower {name} or enlarge the world (or room_size)"
                )
            if hi + spread < CLEARANCE:
                raise ValueError(
                    f"LayoutConfig.{name} {(lo, hi)} m lies inside the {CLEARANCE} m kept clear "
                    f"around the start pose: raise {name}"
                )
        if lay.kind == "room":
            inner = lay.room_size[0] - 2 * EDGE_MARGIN
            fit = int(0.9069 * ((inner + lay.min_spacing) / lay.min_spacing) ** 2)
            if lay.poles[1] > fit:
                raise ValueError(
                    f"LayoutConfig.poles: at most {fit} poles fit in a {lay.room_size[0]} m room "
                    f"at {lay.min_spacing} m spacing; lower poles or raise room_size"
                )


def cluster_capacity(radius: float, spacing: float) -> int:
    """How many pole centres at least ``spacing`` apart fit in a disc of ``radius``, at most.

    Discs of radius ``spacing / 2`` about the centres lie in the disc of ``radius +
    spacing / 2`` and cover at most the hexagonal packing density (0.9069) of it.
    """
    return int(0.9069 * ((radius + spacing / 2) / (spacing / 2)) ** 2)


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


#: v2's test split: odometry noise of at most 0.5 cm and 1 deg (std) per move. Wheel
#: odometry errs by about 1-2% of the distance driven and a few percent of the angle turned
#: (Borenstein & Feng 1996, UMBmark): 1-2 mm on a 10 cm move, under 1 deg on a 15 deg turn;
#: 0.5 cm / 1 deg is that with a wide margin, v1's 1 cm / 2 deg several times it.
V2_TEST_RANDOMIZATION = Randomization(pose_noise_xy=(0.0, 0.005), pose_noise_heading_deg=(0.0, 1.0))
#: ``odometry="hard"``: v1's largest odometry noise, 1 cm and 2 deg (std) per move, as a named
#: stress setting on any task.
ODOMETRY_HARD = (0.01, 2.0)
Odometry = Literal["default", "none", "hard"]
Version = Literal["v1", "v2"]


def _task_v2(
    name: str,
    world: WorldGrid,
    max_steps: int,
    train: LayoutConfig,
    test: LayoutConfig,
    expert_moves: float | None = None,
) -> dict[str, TaskConfig]:
    return {
        "train": TaskConfig(name, "train", world, train, max_steps, randomize=False),
        "test": TaskConfig(
            name,
            "test",
            world,
            test,
            max_steps,
            randomize=True,
            randomization=V2_TEST_RANDOMIZATION,
            expert_moves=expert_moves,
        ),
    }


#: v2's multi layout (train split): two clusters and a clutter pole in one sector ahead.
_V2_MULTI = LayoutConfig(
    "multi",
    n_clusters=(2, 2),
    poles_per_cluster=(2, 3),
    cluster_bearing_deg=60.0,
    sector_clusters="all",
    clutter=(0, 1),
    clutter_range=(0.45, 0.75),
    clutter_bearing_deg=60.0,
)

#: ``expert_moves``: the planner's mean moves on the test split at its own noise (40
#: episodes, seed 123, ``sonar-env task-check``), which ``max_steps`` must exceed 1.5x.
#: The task families of SonarMapping-v2 (issue 22): every task a benchmark the privileged
#: planner passes and a fixed plan fails (the gates of ``sonar-env task-check``, docs/env.md).
#: Every cluster and the clutter lie where the step budget can reach them, and the test
#: split's odometry noise is at most 0.5 cm / 1 deg per move (``V2_TEST_RANDOMIZATION``).
TASKS_V2: dict[str, dict[str, TaskConfig]] = {
    # v1's cluster, its bearing widened from +-30 to +-60 deg: at +-30 a fixed plan of
    # orbits found on other episodes made 0.37 exact maps on 30 test episodes (seed 123),
    # over the 0.35 gate.
    "cluster": _task_v2(
        "cluster",
        WorldGrid(2.0, 2.0, 0.025),
        20,
        LayoutConfig("cluster", cluster_bearing_deg=60.0),
        LayoutConfig(
            "cluster",
            poles_per_cluster=(3, 5),
            pole_radius=(0.010, 0.016),
            cluster_bearing_deg=60.0,
        ),
        expert_moves=5.6,
    ),
    # Two clusters and a clutter pole, all in the sector 0.45-0.75 m and +-60 deg of the
    # start: v1's multi put them anywhere in 2.5 m, which 40 moves cannot survey.
    "multi": _task_v2(
        "multi",
        WorldGrid(2.5, 2.5, 0.025),
        40,
        _V2_MULTI,
        # The test split: the same sectors, poles and clutter of other radii.
        replace(_V2_MULTI, pole_radius=(0.010, 0.016), clutter_radius=(0.010, 0.016)),
        expert_moves=9.6,
    ),
    # A small walled room (1.2-1.5 m) with 3-5 poles and one box: v1's rooms of up to 3 m
    # held more than 60 moves can survey.
    "room": _task_v2(
        "room",
        WorldGrid(2.0, 2.0, 0.025),
        60,
        LayoutConfig("room", room_size=(1.2, 1.5), boxes=(1, 1), poles=(3, 4)),
        LayoutConfig(
            "room", room_size=(1.2, 1.5), boxes=(1, 1), poles=(3, 5), pole_radius=(0.010, 0.016)
        ),
        expert_moves=10.2,
    ),
}

#: Every version's task table.
TASK_TABLES: dict[str, dict[str, dict[str, TaskConfig]]] = {"v1": TASKS, "v2": TASKS_V2}


def get_task(name: str, split: str = "train", version: str = "v1") -> TaskConfig:
    """The configuration of task ``name`` in ``split`` of env ``version``.

    Args:
        name: The family: "cluster", "multi" or "room".
        split: "train" or "test".
        version: The task table: "v1" (``TASKS``) or "v2" (``TASKS_V2``).

    Raises:
        ValueError: On an unknown task, split or version, naming the known ones.
    """
    if version not in TASK_TABLES:
        raise ValueError(f"unknown version {version!r}; the task tables are {sorted(TASK_TABLES)}")
    table = TASK_TABLES[version]
    if name not in table:
        raise ValueError(f"unknown task {name!r}; the tasks are {sorted(table)}")
    if split not in table[name]:
        raise ValueError(f"unknown split {split!r}; the splits are 'train' and 'test'")
    return table[name][split]


#: Degrees to radians, for the heading-noise ranges.
DEG = math.pi / 180.0
