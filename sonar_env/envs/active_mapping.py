"""SonarMapping-v1 and -v2: find the obstacles, look behind them, say when the map is complete.

One class for both versions (``version`` picks the task table, ``sonar_env.tasks``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env._jit import jit
from sonar_env.acoustics import EchoSimulator, Medium, Rig, occlusion_simulator
from sonar_env.backends.base import AcquisitionBackend
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.deprecation import deprecated_aliases
from sonar_env.geometry import Pose, wrap_angle
from sonar_env.perception.alignment import PointAlignmentConfig, align_points
from sonar_env.perception.mapping import FusionConfig, OccupancyMap, WorldGrid
from sonar_env.perception.matching import MatchScore, blobs, infogain_counts, match, wall_segments
from sonar_env.perception.sensor import Reading, SonarSensor
from sonar_env.robot import Command, motion_cost, target_pose
from sonar_env.scenarios import check_scene
from sonar_env.scene import Scene
from sonar_env.sensing.model import default_sensing_matrix, simulated_background
from sonar_env.tasks import DEG, ODOMETRY_HARD, TASK_TABLES, V1_ROI, TaskConfig, get_task
from sonar_env.tasks.layouts import Layout, LayoutGenerator, Rect, rect_distance

RewardName = Literal["shadow", "infogain"]

#: The egocentric map window: 64 x 64 cells of 2.5 cm, from 0.4 m behind the bar to 1.2 m
#: ahead and 0.8 m to either side.
EGO_CELLS = 64
EGO_RESOLUTION = 0.025
EGO_BEHIND = 0.4
#: The bar's centre never comes closer to a pole (crosstalk dominates the first 0.3 m) ...
MIN_POLE_DISTANCE = 0.30
#: ... nor to a wall or a box face.
MIN_WALL_DISTANCE = 0.15


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the v1 rewards.

    Both rewards are potential-based: the reward of a step is the change of a value of the
    map, minus the cost of the step. The return of an episode is then its final value less
    its first and its costs, whichever limit ends it (STOP, ``max_steps``, Gymnasium's
    ``max_episode_steps`` or any TimeLimit wrapper): running out the clock never beats STOP.

    Attributes:
        resolve: "shadow": value of each resolved pole.
        shadowed_bonus: "shadow": extra value of a resolved pole that was shadowed at the start.
        unresolved: "shadow": (negative) value of each unresolved pole, charged from the first
            step on and refunded when the pole is resolved.
        false_positive: "shadow": (negative) value of each false-positive blob.
        exact: "shadow": value of an exact map (every pole matched, no false positive).
        near: "infogain": value of each observed cell within ``near_radius`` of a blob: cells
            around what was found, where something may hide behind it.
        near_radius: "infogain": radius of a blob's neighbourhood, metres.
        far: "infogain": value of any other observed cell (exploration).
        blob: "infogain": value of each blob found.
        step: Cost of a step that acquires.
        motion: Cost per metre travelled (0.1 m per radian turned).
        blocked: Cost of a refused move.
    """

    resolve: float = 1.0
    shadowed_bonus: float = 2.0
    unresolved: float = 2.0
    false_positive: float = 0.5
    exact: float = 1.0
    near: float = 0.01
    near_radius: float = 0.15
    far: float = 0.0005
    blob: float = 0.3
    step: float = 0.02
    motion: float = 0.2
    blocked: float = 0.1

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value >= 0:
                raise ValueError(
                    f"RewardConfig.{name} is a magnitude and must be >= 0, got {value}"
                )


@dataclass(frozen=True)
class EpisodeDraw:
    """The random part of an episode's start (:meth:`ActiveMappingEnv.draw_episode`).

    Attributes:
        layout: The scene and the start pose.
        simulator: The episode's simulator (None off the simulator).
        pose_noise: The episode's odometry noise std (metres, degrees).
    """

    layout: Layout
    simulator: EchoSimulator | None
    pose_noise: tuple[float, float]


class ActiveMappingEnv(gym.Env[dict[str, NDArray[Any]], int]):
    """## Description

    A bar of four 50 kHz transducers stands at a random pose in a world of thin poles
    (and, in the ``room`` task, walls and boxes). Each acquisition fires every transducer in
    turn and records on all four; OMP over the complex baseband sensing matrix (OMP-C, Ortiz
    et al., Sensors 2020) reconstructs the obstacles in the sensor's field of view, and the
    reading is fused into a log-odds map of the world. From one pose a pole behind another is
    *shadowed* and missed. The agent must first find the obstacles (they lie at a random
    range and bearing, often outside the field of view at the start), then pick the orbit
    whose pivot matches their range to look behind them, and say STOP when it believes the
    map complete. No action's geometry encodes where the obstacles are.

    Sensor: field of view 0.375-0.825 m ahead and +-0.125 m across (a 36 x 20 grid of
    1.25 cm cells, ``sonar_env.tasks.V1_ROI``); the record reaches 0.88 m.

    ## Action Space

    ``Discrete(14)`` (``sonar_env.robot.Command``):

    | Num | Action            | Effect                                                  |
    |-----|-------------------|---------------------------------------------------------|
    | 0   | STOP              | end the episode (no acquisition)                        |
    | 1   | ACQUIRE           | acquire again without moving                            |
    | 2   | FORWARD           | move 10 cm ahead, then acquire                          |
    | 3   | BACKWARD          | move 10 cm back, then acquire                           |
    | 4   | LEFT              | move 10 cm to the bar's left, then acquire              |
    | 5   | RIGHT             | move 10 cm to the bar's right, then acquire             |
    | 6   | TURN_LEFT         | turn 15 deg counter-clockwise, then acquire             |
    | 7   | TURN_RIGHT        | turn 15 deg clockwise, then acquire                     |
    | 8   | ORBIT_LEFT_NEAR   | orbit 15 deg ccw about the point 0.45 m ahead, acquire  |
    | 9   | ORBIT_RIGHT_NEAR  | orbit 15 deg cw about the point 0.45 m ahead, acquire   |
    | 10  | ORBIT_LEFT_MID    | the same about the point 0.60 m ahead                   |
    | 11  | ORBIT_RIGHT_MID   |                                                         |
    | 12  | ORBIT_LEFT_FAR    | the same about the point 0.75 m ahead                   |
    | 13  | ORBIT_RIGHT_FAR   |                                                         |

    A move that would bring the bar within 0.30 m of a pole, within 0.15 m of a wall or a
    box, or off the floor is refused: the bar stays, acquires, and pays ``blocked``.

    ## Observation Space

    A ``Dict`` (never ground truth), egocentric so that one policy serves every pose:

    | Key       | Space                          | Meaning                                                  |
    |-----------|--------------------------------|----------------------------------------------------------|
    | occupancy | Box(0, 255, (1, 64, 64), uint8) | occupancy probability x 255 around the bar; row r is     |
    |           |                                | 2.5 cm x (r + 0.5) - 0.4 m ahead, column c is            |
    |           |                                | 0.8 m - 2.5 cm x (c + 0.5) to the left; 255 off the map  |
    | observed  | Box(0, 255, (1, 64, 64), uint8) | views of each cell x 17, saturating at 15; 255 off map   |
    | pose      | Box(-1, 1, (4,), float32)       | estimated x, y scaled to the world; cos, sin of heading  |

    The map is fused at the estimated pose: odometry, corrected by aligning each reading
    with the map when the odometry is noisy (``sonar_env.perception.alignment``).

    ## Rewards

    ``reward="shadow"`` (privileged, simulation only), potential-based on the value
    ``1 x resolved + 2 x resolved-and-shadowed-at-start - 2 x unresolved - 0.5 x false
    positives + 1 x exact``, where poles and occupied blobs are matched one to one within the
    task's tolerance. The unresolved poles are charged from the first step and refunded when
    resolved, so every limit that ends an episode charges them. ``reward="infogain"``
    (ground-truth free, works on the board): potential-based on ``0.01 x observed cells within
    15 cm of a blob + 0.0005 x other observed cells + 0.3 x blobs``: it pays for looking around
    and behind what was found, and a little for exploring. Both pay 0.02 per acquisition,
    0.2 per metre moved (0.1 m per radian) and 0.1 per refused move.

    ## Starting State

    A layout drawn from ``self.np_random`` for the task (``sonar_env.TASKS``): a random
    start pose with a uniform heading, at least one pole shadowed from it. ``reset()``
    acquires once. ``reset(options={"scene": Scene, "pose": Pose})`` runs a fixed scene; a
    scene with poles off the floor or poles that overlap is refused.

    ## Episode End

    Terminated on STOP. Truncated after ``max_steps`` (the task's: cluster 20, multi 40,
    room 60). ``step()`` after the end raises ``RuntimeError``: call ``reset()``.

    ## Info

    With a simulated backend, every step:

    | Key                | Meaning                                                      |
    |--------------------|--------------------------------------------------------------|
    | n_poles            | poles in the scene                                            |
    | poles_resolved     | poles matched to a blob                                       |
    | shadowed_at_start  | poles shadowed from the start pose                            |
    | shadowed_resolved  | of those, resolved                                            |
    | false_positives    | blobs matched to no pole and lying on no wall                 |
    | exact_map          | every pole matched and no false positive                      |
    | true_pose          | the bar's true pose (x, y, heading)                           |

    and, with any backend (no ground truth): ``moves`` (moves carried out), ``path_length``
    (metres), ``blocked`` (the last move was refused), ``pose`` (estimated x, y, heading),
    ``blobs`` (blobs in the map).

    ## Arguments

    ```python
    gymnasium.make("sonar_env/SonarMapping-v1", task="cluster", split="train",
                   reward="shadow", randomize=None, pose_noise=None, max_steps=None)
    gymnasium.make("sonar_env/SonarMapping-v2", task="multi", split="test", odometry="none")
    ```

    * ``version``: the task table, ``"v1"`` (``sonar_env.TASKS``) or ``"v2"``
      (``sonar_env.TASKS_V2``); each registration sets its own.
    * ``odometry``: ``"default"`` (the split's own noise), ``"none"`` (exact odometry) or
      ``"hard"`` (1 cm / 2 deg per move, v1's largest, as a stress setting on any task);
      a named setting of ``pose_noise``, which it excludes.

    * ``task``: ``"cluster"``, ``"multi"`` or ``"room"``; or a ``TaskConfig`` as ``config``.
    * ``split``: ``"train"`` or ``"test"`` (what published numbers use).
    * ``reward``: ``"shadow"`` or ``"infogain"``.
    * ``randomize``: domain randomisation (air temperature and humidity, per-channel gains,
      noise level, odometry noise, drawn per episode; ranges in
      ``sonar_env.tasks.Randomization``); ``None``: the split's default (on in test).
    * ``pose_noise``: ``(metres, degrees)`` odometry error std per move, fixed (overrides
      the randomised one).
    * ``max_steps``: truncation length; ``None``: the task's.
    * ``backend``: an :class:`~sonar_env.backends.base.AcquisitionBackend` (a board, a
      recording); ``None``: the simulator. Without the simulator only ``reward="infogain"``.
    * ``sensing_matrix``: a :class:`recon.SensingMatrix` or a calibration file of the V1 ROI.
    * ``world``: the map's grid (a :class:`~sonar_env.perception.mapping.WorldGrid`); default: the
      task's, and on a board or a recording the same size laid with the start pose (the
      backend's frame origin) 0.3 m in from its -x edge, half-way across.
    * ``fusion``, ``rewards``, ``rig``, ``medium``, ``alignment``: configuration dataclasses.
      ``alignment`` is for the odometry noise of its ``odometry_xy`` / ``odometry_heading``
      and is rescaled each episode to that episode's noise (``for_odometry``): the
      estimator is configured with the odometry's spec, as a robot's would be, and the
      policy never sees it.

    ## Version History

    * v2 (issue 22; the same class, ``version="v2"``: ``sonar_env.tasks.TASKS_V2``): every
      task a benchmark that measures. On v1's test splits the privileged expert made 0.000
      exact maps on ``multi`` and 0.050 on ``room`` (40 episodes, seed 5000): their arenas
      cannot be surveyed in the step budget with this field of view, and 1 cm / 2 deg of
      odometry noise per move is several times what wheel odometry does. v2: ``cluster``
      is v1's with the bearing widened from +-30 to +-60 deg (at +-30 a fixed plan found on
      other episodes made 0.37 exact maps on 30 test episodes); ``multi`` is 2 clusters of 2-3 poles and 0-1
      clutter pole, all within 0.45-0.75 m and +-60 deg of the start
      (``LayoutConfig.sector_clusters="all"``, ``clutter_range``), 40 steps; ``room`` is a
      1.2-1.5 m room with 3-5 poles and one box, 60 steps; the test split's odometry noise
      is at most 0.5 cm / 1 deg per move (``V2_TEST_RANDOMIZATION``), and
      ``odometry="hard"`` gives v1's 1 cm / 2 deg on any task. The ceiling is a planner
      (``agents.expert.PlannerExpert``). Gates (``sonar-env task-check``, test split,
      60 episodes, seed 9001; table in docs/env.md): the planner makes >= 0.90 exact maps
      without odometry noise and >= 0.75 at the split's noise, the best of >= 100 fixed
      plans <= 0.35, and ``max_steps`` >= 1.5x the planner's moves, on every task. At 300
      test episodes (seed 4242), the planner's exact maps without / at the split's noise:
      cluster 0.970 / 0.960, multi 0.987 / 0.867, room 0.900 / 0.823; its moves 5.7, 11.0
      and 10.1 (of 20, 40, 60 steps); the best fixed plan 0.283, 0.167 and 0.160.
    * v1: supersedes v0. Task families with train/test splits (``sonar_env.TASKS``); random
      start poses and obstacles at random range and bearing (v0 put its cluster at the orbit
      pivot, so "orbit right three times, STOP" solved it); orbits about three pivots; a
      larger field of view (45 x 25 cm); an egocentric observation; one-to-one matching of
      blobs and poles (v0 counted any cell within 3.75 cm); the unresolved penalty charged
      whatever ends the episode (v0 charged it only at its own step limit); a ground-truth
      free reward that pays for looking behind detections; domain randomisation; odometry
      noise with scan-to-map alignment, its prior following the odometry's noise (fixed
      while v1 was developed, before any release); ``step()`` after the end raises; info
      without ground truth on non-simulated backends.
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}  # noqa: RUF012 (Gymnasium API)
    _spec: EnvSpec | None = None

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        task: str = "cluster",
        split: str = "train",
        version: str = "v1",
        odometry: str = "default",
        config: TaskConfig | None = None,
        reward: RewardName = "shadow",
        randomize: bool | None = None,
        pose_noise: tuple[float, float] | None = None,
        max_steps: int | None = None,
        backend: AcquisitionBackend | None = None,
        sensing_matrix: SensingMatrix | str | Path | None = None,
        background: NDArray[np.float64] | None = None,
        fusion: FusionConfig | None = None,
        rewards: RewardConfig | None = None,
        rig: Rig | None = None,
        medium: Medium | None = None,
        alignment: PointAlignmentConfig | None = None,
        world: WorldGrid | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        if reward not in ("shadow", "infogain"):
            raise ValueError(f"reward must be 'shadow' or 'infogain', got {reward!r}")
        if version not in TASK_TABLES:
            raise ValueError(f"version must be one of {sorted(TASK_TABLES)}, got {version!r}")
        self.version = version
        self.config = config if config is not None else get_task(task, split, version)
        if max_steps is not None and (int(max_steps) != max_steps or max_steps < 1):
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
        self.max_steps = int(max_steps) if max_steps is not None else self.config.max_steps
        self.randomize = self.config.randomize if randomize is None else bool(randomize)
        if pose_noise is not None:
            if len(pose_noise) != 2 or not all(math.isfinite(v) and v >= 0 for v in pose_noise):
                raise ValueError(
                    f"pose_noise must be (metres, degrees), both >= 0, got {pose_noise!r}"
                )
        if odometry not in ("default", "none", "hard"):
            raise ValueError(f"odometry must be 'default', 'none' or 'hard', got {odometry!r}")
        if odometry != "default" and pose_noise is not None:
            raise ValueError(
                f"give odometry={odometry!r} or pose_noise, not both: odometry names a setting "
                "of pose_noise"
            )
        self.odometry = odometry
        if odometry == "none":
            pose_noise = (0.0, 0.0)
        elif odometry == "hard":
            pose_noise = ODOMETRY_HARD
        self.pose_noise = (
            None if pose_noise is None else (float(pose_noise[0]), float(pose_noise[1]))
        )
        self.render_mode = render_mode
        self.reward_name = reward
        self.rewards = rewards or RewardConfig()
        self.backend = backend or SimulatedBackend(
            Scene(), rig=rig or Rig.paper(), medium=medium or Medium()
        )
        self._simulated = isinstance(self.backend, SimulatedBackend)
        # A recording of a known scene (the emulator's) carries its ground truth: a replay
        # is then scored as the simulator is. A board knows none.
        truth = None if self._simulated else getattr(self.backend, "scene", None)
        self._truth: Scene | None = truth if isinstance(truth, Scene) else None
        self._scored = self._simulated or self._truth is not None
        self.world: WorldGrid = world or self.config.world
        if world is None and not self._simulated:
            # A board or a recording starts at its own frame's origin, facing +x: the map is
            # laid with that pose 0.3 m in from its -x edge, half-way across.
            self.world = replace(self.world, origin=(-0.3, -self.world.height / 2))
        self.rig = rig or Rig.paper()
        self.medium = medium or Medium()
        self.alignment = alignment or PointAlignmentConfig()

        if isinstance(sensing_matrix, (str, Path)):
            sensing_matrix = SensingMatrix.load(sensing_matrix)
        self.sensing_matrix = sensing_matrix or default_sensing_matrix(
            V1_ROI, self.rig, self.medium
        )
        self.roi = self.sensing_matrix.grid
        if reward == "shadow" and not self._scored:
            raise ValueError(
                "reward='shadow' needs ground truth, which only the simulator (or a recording "
                "of a known scene) has: use reward='infogain' with the board"
            )
        check = getattr(self.backend, "check_sensing_matrix", None)
        if check is not None:  # a board checks its HELLO rig against H before any capture
            check(self.sensing_matrix)
        self._nominal_simulator = self.backend.simulator if self._simulated else None  # type: ignore[attr-defined]
        if background is None and self._simulated:
            background = simulated_background(self.rig, self.medium)
        self.sensor = SonarSensor(
            self.backend, self.sensing_matrix, "omp", None, background=background
        )
        self.map = OccupancyMap(self.world, self.roi, fusion, self.config.layout.max_radius)
        self._labeller = occlusion_simulator(self.rig, self.medium)
        x0, y0 = self.world.origin
        self.generator = LayoutGenerator(
            self.config.layout,
            (x0, y0, self.world.width, self.world.height),
            self._labeller.shadowed,
        )

        self.action_space: spaces.Space[int] = cast(
            spaces.Space[int], spaces.Discrete(len(Command))
        )
        ego = spaces.Box(0, 255, shape=(1, EGO_CELLS, EGO_CELLS), dtype=np.uint8)
        self.observation_space = cast(
            spaces.Space[dict[str, NDArray[Any]]],
            spaces.Dict(
                {
                    "occupancy": ego,
                    "observed": ego,
                    "pose": spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
                }
            ),
        )
        self._ego_grid = _ego_scalars(self.world)
        self.scene = Scene()
        self.layout: Layout | None = None
        self.bounds: Rect = (x0, y0, x0 + self.world.width, y0 + self.world.height)
        self.boxes: tuple[Rect, ...] = ()
        self.pose = Pose()  # estimated (odometry, aligned)
        self.true_pose = Pose()
        self.pose_noise_episode = (0.0, 0.0)
        self.last_reading: Reading | None = None
        self.shadowed_at_start = np.zeros(0, dtype=bool)
        self._walls = np.zeros((0, 4))
        self._points = np.zeros((0, 2))  # world points of the episode's detections
        self._corrected_at = 0
        self._alignment = self.alignment
        self._match: MatchScore | None = None
        self._potential = 0.0
        self._moves = 0
        self._path = 0.0
        self._steps = 0
        self._blocked = False
        self._done = True
        self._last_reward = 0.0
        self._renderer: Any = None

    @property
    def spec(self) -> EnvSpec | None:
        """The env's spec; ``nondeterministic`` is set when the backend is hardware."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        # gym.make sets the registered spec after construction; a board or any other
        # nondeterministic backend cannot give the same episode twice from one seed.
        if value is not None and getattr(self.backend, "nondeterministic", False):
            value = replace(value, nondeterministic=True)
        self._spec = value

    # ------------------------------------------------------------------ episode state
    # Read-only views of the episode's bookkeeping, for the batched env, the renderer, the
    # expert and the baselines: none of them reads the private attributes behind these.
    @property
    def steps(self) -> int:
        """Steps taken in the episode (STOP included)."""
        return self._steps

    @property
    def moves(self) -> int:
        """Moves carried out in the episode (refused ones and acquisitions in place not)."""
        return self._moves

    @property
    def path_length(self) -> float:
        """Metres the bar's estimated pose travelled in the episode."""
        return self._path

    @property
    def blocked(self) -> bool:
        """Whether the last move was refused."""
        return self._blocked

    @property
    def done(self) -> bool:
        """Whether the episode ended (terminated or truncated): ``step`` needs a ``reset``."""
        return self._done

    @property
    def last_reward(self) -> float:
        """The last step's reward (0 after a reset)."""
        return self._last_reward

    @property
    def walls(self) -> NDArray[np.float64]:
        """The scene's walls and box faces as segments ``(x0, y0, x1, y1)``, shape (w, 4)."""
        return self._walls

    @property
    def labeller(self) -> Any:
        """The occlusion model that labels which poles are shadowed from a pose."""
        return self._labeller

    @property
    def ego_grid(self) -> tuple[float, float, float, int, int]:
        """The egocentric window's scalars, as :func:`egocentric` takes them."""
        return self._ego_grid

    @property
    def nominal_simulator(self) -> EchoSimulator | None:
        """The simulator of an episode without randomisation (None off the simulator)."""
        return self._nominal_simulator

    @nominal_simulator.setter
    def nominal_simulator(self, simulator: EchoSimulator | None) -> None:
        # The batched env shares one nominal simulator (and its caches) among its sub-envs.
        self._nominal_simulator = simulator
        if simulator is not None and self._simulated:
            self.backend.simulator = simulator  # type: ignore[attr-defined]

    def score(self) -> MatchScore:
        """The map's blobs matched one to one with the scene's poles (cached until a fusion)."""
        return self._score()

    def move(self, action: int) -> None:
        """Carry out ``action``'s motion (no acquisition): the step's first template method."""
        self._move(action)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Start an episode: draw (or take) a layout, place the bar, acquire once."""
        super().reset(seed=seed)
        self.begin_episode(options or {})
        self._acquire_and_fuse()
        self._potential = self._value(initial=True)
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[Any]], float, bool, bool, dict[str, Any]]:
        """Move (or not), acquire, reconstruct, fuse, and score."""
        if self._done:
            raise RuntimeError(
                "step() called after the episode ended (terminated or truncated): call reset() first"
            )
        a = self._check_action(action)
        stop = a == Command.STOP
        reward = 0.0
        if not stop:
            before = self.pose
            self._move(a)
            # The commanded motion's cost (alignment may then correct the pose estimate).
            cost = motion_cost(before, self.pose)
            self._acquire_and_fuse()
            reward -= (
                self.rewards.step
                + self.rewards.motion * cost
                + self.rewards.blocked * self._blocked
            )
        self._steps += 1
        value = self._value()
        reward += value - self._potential
        self._potential = value
        truncated = not stop and self._steps >= self.max_steps
        self._done = stop or truncated
        self._last_reward = float(reward)
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), bool(stop), bool(truncated), self._info()

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the world: the map, the poles (shadowed ones ringed), the bar and its view."""
        from sonar_env.envs.rendering import ActiveMapRenderer

        if self.render_mode is None:
            gym.logger.warn(
                'render() was called without a render_mode; pass render_mode="rgb_array" to make()'
            )
            return None
        if self._renderer is None:
            self._renderer = ActiveMapRenderer(self.render_mode, self.metadata["render_fps"])
        return self._renderer.draw(self)

    def close(self) -> None:
        """Close the window (if any) and the backend."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.backend.close()

    # ------------------------------------------------------------------ planners' queries
    def allowed(self, pose: Pose) -> bool:
        """Whether the bar may stand at ``pose`` in this episode's world (floor, poles, boxes)."""
        return self._allowed(pose, self.scene, self.bounds, self.boxes)

    def allowed_positions(
        self, x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """:meth:`allowed` of many positions at once (the heading never matters), arrays."""
        x0, y0, x1, y1 = self.bounds
        m = MIN_WALL_DISTANCE
        ok = (x >= x0 + m) & (x <= x1 - m) & (y >= y0 + m) & (y <= y1 - m)
        for bx0, by0, bx1, by1 in self.boxes:
            dx = np.maximum(np.maximum(bx0 - x, 0.0), x - bx1)
            dy = np.maximum(np.maximum(by0 - y, 0.0), y - by1)
            ok &= np.hypot(dx, dy) >= m
        for o in self.scene.cylinders:
            ok &= np.hypot(o.x - x, o.y - y) >= MIN_POLE_DISTANCE
        return ok

    def shadowed_from(self, pose: Pose) -> NDArray[np.bool_]:
        """Per pole of the scene, whether the occlusion labeller calls it shadowed from ``pose``."""
        return np.asarray(self._labeller.shadowed(self.scene, pose), dtype=bool)

    def in_view(self, pose: Pose, margin: float = 0.0) -> NDArray[np.bool_]:
        """Per pole of the scene, whether its centre lies in the field of view from ``pose``.

        Args:
            pose: The bar's pose.
            margin: Distance inside the field of view's edges the centre must be, metres.
        """
        return in_field_of_view(self.roi, pose, self.scene.centers, margin)

    # ------------------------------------------------------------------ template methods
    def begin_episode(self, options: dict[str, Any]) -> None:
        """Everything of ``reset`` before the first acquisition (the batched env calls it).

        Raises:
            ValueError: On an unknown option, a scene or pose of the wrong type, a scene that
                cannot stand (poles off the floor, overlapping poles) or a start pose the bar
                cannot take.
        """
        self.start_episode(self.draw_episode(options))

    def draw_episode(self, options: dict[str, Any]) -> EpisodeDraw:
        """Every random number of :meth:`begin_episode`, drawn; the env is left as it was.

        ``start_episode(draw_episode(options))`` is ``begin_episode(options)``. The batched
        env draws the next episode of a sub-env before its last capture is fused, so that
        the next episode's first capture joins the same batch.

        Raises:
            ValueError: As :meth:`begin_episode`.
        """
        layout = self.layout_for(options)
        simulator, noise = self._draw_physics()
        return EpisodeDraw(layout, simulator, noise)

    def start_episode(self, draw: EpisodeDraw) -> None:
        """Start the episode ``draw`` holds: the rest of :meth:`begin_episode`, no draw."""
        layout = draw.layout
        self.layout = layout
        self.scene = layout.scene
        self.bounds, self.boxes = layout.bounds, layout.boxes
        self._walls = wall_segments(self.scene.walls)
        self.shadowed_at_start = layout.shadowed
        self.pose = self.true_pose = layout.start
        if draw.simulator is not None:
            self.backend.simulator = draw.simulator  # type: ignore[attr-defined]
        self.pose_noise_episode = draw.pose_noise
        if self._simulated:
            self.backend.scene = self.scene  # type: ignore[attr-defined]
        self.map.reset()
        self._points = np.zeros((0, 2))
        self._match = None
        self._moves, self._path, self._steps = 0, 0.0, 0
        self._corrected_at = 0  # the move count when the pose was last corrected
        # The robot knows its odometry's spec: the alignment's prior and window follow it.
        sxy, sdeg = self.pose_noise_episode
        self._alignment = self.alignment.for_odometry(sxy, sdeg * DEG)
        self._blocked = False
        self._done = False
        self._last_reward = 0.0

    def layout_for(self, options: dict[str, Any]) -> Layout:
        """The episode's layout: drawn from ``self.np_random``, or fixed by ``options``."""
        unknown = set(options) - {"scene", "pose"}
        if unknown:
            raise ValueError(f"reset options are 'scene' and 'pose'; unknown: {sorted(unknown)}")
        pose = options.get("pose")
        if pose is not None and not isinstance(pose, Pose):
            raise ValueError(f"options['pose'] must be a sonar_env.Pose, got {type(pose).__name__}")
        if "scene" in options:
            scene = options["scene"]
            if not isinstance(scene, Scene):
                raise ValueError(
                    f"options['scene'] must be a sonar_env.Scene, got {type(scene).__name__}"
                )
            x0, y0 = self.world.origin
            check_scene(scene, (x0, y0, self.world.width, self.world.height))
            start = pose or Pose(
                self.world.origin[0] + 0.3, self.world.origin[1] + self.world.height / 2, 0.0
            )
            layout = Layout(scene, start, self._labeller.shadowed(scene, start), self._world_rect())
        elif not self._simulated:
            # A board or a recording: the world is what it is; nothing is drawn. A recording
            # of a known scene is labelled from its truth.
            start = pose or Pose()
            if self._truth is None:
                return Layout(Scene(), start, np.zeros(0, dtype=bool), self._world_rect())
            return Layout(
                self._truth, start, self._labeller.shadowed(self._truth, start), self._world_rect()
            )
        else:
            layout = self.generator.sample(self.np_random)
            if pose is not None:
                layout = replace(
                    layout, start=pose, shadowed=self._labeller.shadowed(layout.scene, pose)
                )
        if not self._allowed(layout.start, layout.scene, layout.bounds, layout.boxes):
            raise ValueError(
                f"start pose {layout.start} is off the floor or closer than {MIN_POLE_DISTANCE} m "
                f"to a pole: the bar cannot stand there"
            )
        return layout

    def _world_rect(self) -> Rect:
        x0, y0 = self.world.origin
        return (x0, y0, x0 + self.world.width, y0 + self.world.height)

    def _draw_physics(self) -> tuple[EchoSimulator | None, tuple[float, float]]:
        """This episode's simulator (air and rig) and odometry noise (domain randomisation).

        Returns:
            The simulator (None off the simulator) and the odometry noise std (metres,
            degrees).
        """
        noise = self.pose_noise
        simulator: EchoSimulator | None = None
        if self.randomize and self._simulated:
            r, g = self.config.randomization, self.np_random
            medium = replace(
                self.medium,
                temperature_c=float(g.uniform(*r.temperature_c)),
                relative_humidity=float(g.uniform(*r.humidity_pct)),
            )
            n = self.rig.n_transducers
            rig = replace(
                self.rig,
                tx_gain_db=tuple(g.uniform(-r.gain_db, r.gain_db, n).tolist()),
                rx_gain_db=tuple(g.uniform(-r.gain_db, r.gain_db, n).tolist()),
                noise_lsb=float(self.rig.noise_lsb * g.uniform(*r.noise_scale)),
            )
            drawn = (
                float(g.uniform(*r.pose_noise_xy)),
                float(g.uniform(*r.pose_noise_heading_deg)),
            )
            noise = noise or drawn
            simulator = EchoSimulator(rig, medium, walls=True)
        elif self._simulated:
            simulator = self._nominal_simulator
        return simulator, noise or (0.0, 0.0)

    def _check_action(self, action: Any) -> int:
        if type(action) in (int, np.int64) and 0 <= action < len(Command):
            return int(action)
        a = np.asarray(action)
        if a.shape != () or a.dtype.kind not in "iu" or not 0 <= int(a) < len(Command):
            raise ValueError(
                f"action must be an integer in [0, {len(Command) - 1}] (see sonar_env.robot.Command), "
                f"got {action!r}"
            )
        return int(a)

    def _move(self, action: int) -> None:
        target = target_pose(self.pose, action)
        if target == self.pose:
            self._blocked = False
            return
        reached = self.true_pose.compose(*self.pose.relative(target))
        sxy, sdeg = self.pose_noise_episode
        if sxy > 0 or sdeg > 0:
            e = self.np_random.standard_normal(3)
            reached = Pose(
                reached.x + sxy * e[0],
                reached.y + sxy * e[1],
                wrap_angle(reached.heading + sdeg * DEG * e[2]),
            )
        self._blocked = not self._allowed(reached, self.scene, self.bounds, self.boxes)
        if not self._blocked:
            self._path += math.hypot(target.x - self.pose.x, target.y - self.pose.y)
            self.true_pose, self.pose = reached, target
            self._moves += 1

    @staticmethod
    def _allowed(pose: Pose, scene: Scene, bounds: Rect, boxes: tuple[Rect, ...]) -> bool:
        x0, y0, x1, y1 = bounds
        m = MIN_WALL_DISTANCE
        if not (x0 + m <= pose.x <= x1 - m and y0 + m <= pose.y <= y1 - m):
            return False
        if any(rect_distance(b, pose.x, pose.y) < m for b in boxes):
            return False
        return all(
            math.hypot(o.x - pose.x, o.y - pose.y) >= MIN_POLE_DISTANCE for o in scene.cylinders
        )

    def _acquire_and_fuse(self) -> None:
        reading = self.sensor.read(self.true_pose, self.np_random, believed=self.pose)
        detections = self.roi.centers[reading.detected]
        self._fuse(detections)
        self.last_reading = reading

    def _fuse(self, detections: NDArray[np.float64]) -> None:
        """Align the reading with earlier ones (when odometry is noisy), then fuse it."""
        self.pose = self.aligned(self.pose, detections)
        self.map.fuse_detections(self.pose, detections)
        self._match = None

    def aligned(self, pose: Pose, detections: NDArray[np.float64]) -> Pose:
        """The pose estimate of a reading, and its detections kept for the next alignment.

        With exact odometry it is ``pose``; otherwise the reading is aligned with the world
        points of every earlier detection (:meth:`align_with_map`).
        """
        if self.pose_noise_episode != (0.0, 0.0):
            pose = self.align_with_map(pose, detections)
        if len(detections):
            self._points = np.concatenate([self._points, pose.to_world(detections)])
        return pose

    def align_with_map(self, pose: Pose, detections: NDArray[np.float64]) -> Pose:
        """``pose`` aligned with the earlier detections (``sonar_env.perception.alignment.align_points``).

        The prior is the episode's alignment config, ``alignment.for_odometry`` of its
        odometry noise, widened for the moves since the pose was last corrected (a
        reading before the first move keeps its pose: the start pose is exact).

        Args:
            pose: The odometry pose of the reading.
            detections: Its detections in the bar frame, shape (k, 2).

        Returns:
            The corrected pose, or ``pose`` itself when nothing paired.
        """
        if self._moves == 0:
            return pose
        moved = self._moves - self._corrected_at
        aligned = align_points(pose, detections, self._points, self._alignment, moved)
        if aligned is not pose:
            self._corrected_at = self._moves
        return aligned

    def _score(self) -> MatchScore:
        if self._match is None:
            b = blobs(self.map.log_odds, self.world, self.map.config.occupied)
            self._match = match(b, self.scene.centers, self.config.tolerance, self._walls)
        return self._match

    def _value(self, initial: bool = False) -> float:
        """The potential of the map; ``initial``: the unresolved poles not yet charged."""
        cfg = self.rewards
        if self.reward_name == "infogain":
            m = self.map
            return float(
                infogain_values(
                    m.log_odds.reshape(1, -1),
                    m.views.reshape(1, -1),
                    self.world,
                    m.config.occupied,
                    cfg,
                )[0]
            )
        s = self._score()
        res = s.resolved.tolist()
        sh = self.shadowed_at_start.tolist()
        n_res = sum(res)
        value = (
            cfg.resolve * n_res
            + cfg.shadowed_bonus * sum(r and h for r, h in zip(res, sh, strict=True))
            - cfg.false_positive * s.false_positives
            + cfg.exact * s.exact
        )
        if not initial:
            value -= cfg.unresolved * (len(res) - n_res)
        return value

    def _observation(self) -> dict[str, NDArray[Any]]:
        occupancy = np.empty((1, EGO_CELLS, EGO_CELLS), np.uint8)
        observed = np.empty((1, EGO_CELLS, EGO_CELLS), np.uint8)
        p = self.pose
        egocentric(
            self.map.log_odds.reshape(-1),
            self.map.views.reshape(-1),
            p.x,
            p.y,
            math.cos(p.heading),
            math.sin(p.heading),
            self._ego_grid,
            occupancy.reshape(-1),
            observed.reshape(-1),
        )
        x0, y0 = self.world.origin
        pose = np.array(
            [
                min(max(2.0 * (p.x - x0) / self.world.width - 1.0, -1.0), 1.0),
                min(max(2.0 * (p.y - y0) / self.world.height - 1.0, -1.0), 1.0),
                math.cos(p.heading),
                math.sin(p.heading),
            ],
            dtype=np.float32,
        )
        return {"occupancy": occupancy, "observed": observed, "pose": pose}

    def _info(self) -> dict[str, Any]:
        s = self._score()
        info: dict[str, Any] = {
            "moves": self._moves,
            "path_length": self._path,
            "blocked": self._blocked,
            "pose": self.pose.as_array(),
            "blobs": len(s.blobs),
        }
        if self._scored:
            res, sh = s.resolved.tolist(), self.shadowed_at_start.tolist()
            info.update(
                n_poles=len(res),
                poles_resolved=sum(res),
                shadowed_at_start=sum(sh),
                shadowed_resolved=sum(r and h for r, h in zip(res, sh, strict=True)),
                false_positives=s.false_positives,
                exact_map=s.exact,
                true_pose=self.true_pose.as_array(),
            )
        return info


def in_field_of_view(
    roi: RoiGrid, pose: Pose, points: NDArray[np.float64], margin: float = 0.0
) -> NDArray[np.bool_]:
    """Per world point (n, 2), whether it lies in the ROI ``roi`` of a bar at ``pose``.

    Args:
        roi: The sensor's field of view (a :class:`recon.RoiGrid`, in the bar frame).
        pose: The bar's pose.
        points: World points, shape (n, 2).
        margin: Distance inside the ROI's edges a point must be, metres.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    half = roi.cols * roi.pitch / 2 - margin
    depth = roi.rows * roi.pitch / 2 - margin
    cx, cy = roi.center
    c, s = math.cos(pose.heading), math.sin(pose.heading)
    dx, dy = pts[:, 0] - pose.x, pts[:, 1] - pose.y
    bx, by = c * dx + s * dy, -s * dx + c * dy
    return (np.abs(bx - cx) <= depth) & (np.abs(by - cy) <= half)


def infogain_values(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    world: WorldGrid,
    occupied: float,
    cfg: RewardConfig,
) -> NDArray[np.float64]:
    """The ground-truth-free potential of each map of a batch (B, n_cells).

    What was observed within ``near_radius`` of a blob, what was observed elsewhere, and
    the blobs. Cells behind a detection stay unobserved from where it was seen (the fusion
    leaves a detection's shadow alone), so the near term grows only by looking at what was
    found from new directions: exactly where a shadowed pole hides. Re-acquiring from the
    same pose observes nothing new and earns nothing.
    """
    near, far, nb = infogain_counts(log_odds, views, world, occupied, cfg.near_radius)
    return cfg.near * near + cfg.far * far + cfg.blob * nb


def _ego_scalars(world: WorldGrid) -> tuple[float, float, float, int, int]:
    ny, nx = world.shape
    return (world.origin[0], world.origin[1], world.resolution, nx, ny)


@jit
def egocentric(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    px: float,
    py: float,
    cos_h: float,
    sin_h: float,
    grid: tuple[float, float, float, int, int],
    occupancy: NDArray[np.uint8],
    observed: NDArray[np.uint8],
) -> None:  # pragma: no cover (compiled)
    """The map around the bar in its frame, written into flat ``occupancy`` and ``observed``.

    Nearest world cell of each window cell's centre; probability x 255 (rounded half to
    even, as ``np.rint``) and views x 17 saturating at 15; 255 in both off the map.
    """
    x0, y0, res, nx, ny = grid
    inv = 1.0 / res
    # Along a row the window's cell centres step by one cell to the right (-y in the bar's
    # frame): a constant world step, added rather than recomputed.
    step_x, step_y = sin_h * EGO_RESOLUTION, -cos_h * EGO_RESOLUTION
    sx, sy = step_x * inv, step_y * inv
    by0 = EGO_CELLS * EGO_RESOLUTION / 2 - 0.5 * EGO_RESOLUTION
    # Two passes: first the world cell under each window cell (-1 off the map), a loop
    # without branches that the compiler vectorises; then the lookups. A third faster
    # than one pass that branches per cell, the same cells and values.
    cells = np.empty(EGO_CELLS * EGO_CELLS, dtype=np.int64)
    for r in range(EGO_CELLS):
        bx = (r + 0.5) * EGO_RESOLUTION - EGO_BEHIND
        wx = (px + cos_h * bx - sin_h * by0 - x0) * inv
        wy = (py + sin_h * bx + cos_h * by0 - y0) * inv
        for c in range(EGO_CELLS):
            ix = math.floor(wx + c * sx)
            iy = math.floor(wy + c * sy)
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
            cells[r * EGO_CELLS + c] = iy * nx + ix if inside else -1
    for k in range(EGO_CELLS * EGO_CELLS):
        j = cells[k]
        if j < 0:
            occupancy[k] = 255
            observed[k] = 255
            continue
        lo = log_odds[j]
        if lo == 0.0:
            occupancy[k] = 128
        else:
            occupancy[k] = np.uint8(np.rint(255.0 / (1.0 + np.exp(-lo))))
        observed[k] = np.uint8(min(views[j], 15) * 17)


@jit
def egocentric_batch(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    poses: NDArray[np.float64],
    grid: tuple[float, float, float, int, int],
    occupancy: NDArray[np.uint8],
    observed: NDArray[np.uint8],
) -> None:  # pragma: no cover (compiled)
    """:func:`egocentric` of every map of a batch: maps (B, n_cells), poses (B, 3) (x, y,
    heading), outputs (B, 1, 64, 64).
    """
    for b in range(log_odds.shape[0]):
        egocentric(
            log_odds[b],
            views[b],
            poses[b, 0],
            poses[b, 1],
            math.cos(poses[b, 2]),
            math.sin(poses[b, 2]),
            grid,
            occupancy[b].reshape(-1),
            observed[b].reshape(-1),
        )


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(
    __name__, {"RewardConfig": "RewardConfig", "RewardName": "RewardName"}
)
