"""SonarMapping: move a sonar bar to resolve obstacles that hide behind others."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from sonar_env._jit import jit
from sonar_env.acoustics import Medium, PhysicsModel, Rig, occlusion_simulator
from sonar_env.backends.base import AcquisitionBackend
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.envs.v0.rewards import RewardConfig, RewardName, infogain_reward, shadow_reward
from sonar_env.geometry import Pose
from sonar_env.perception.mapping import FusionConfig, OccupancyMap, WorldGrid
from sonar_env.perception.sensor import Reading, SolverName, SonarSensor
from sonar_env.robot import Action, MotionConfig, Robot, motion_cost
from sonar_env.scenarios import (
    DIFFICULTIES,
    Scenario,
    ScenarioConfig,
    ScenarioGenerator,
    check_scene,
)
from sonar_env.scene import Scene
from sonar_env.sensing.model import ARENA_ROI, default_sensing_matrix, simulated_background

Geometry = Literal["arena", "paper"]
#: SB3's NatureCNN needs at least 36 x 36 pixels; smaller maps are observed as flat vectors.
MIN_IMAGE_SIDE = 36
#: v0 simulates with the physics of its published episodes (centre directivity, white
#: noise; issue 15), for its captures and its default H alike.
V0_PHYSICS = PhysicsModel.legacy()


@dataclass(frozen=True)
class GeometryPreset:
    """World, ROI and scenario defaults of a named geometry."""

    world: WorldGrid
    roi: RoiGrid
    scenario: ScenarioConfig


GEOMETRIES: dict[str, GeometryPreset] = {
    # A 1 m x 1 m arena and a 22.5 cm ROI 60 cm ahead: the cluster of obstacles stays in view
    # from every pose that faces it. H is sampled at half the map's pitch (1.25 cm): off-grid
    # poles then leave little residual, which on a 2.5 cm H spawned ghost atoms 4-9 cm away
    # (heuristic policy, 60 held-out episodes: 0.93 false-positive cells per episode on the
    # 2.5 cm H, 0.00 on the 1.25 cm H).
    "arena": GeometryPreset(WorldGrid(1.0, 1.0, 0.025), ARENA_ROI, DIFFICULTIES["medium"]),
    # The paper's floor (125 cm long, 30 cm wide) and its 5 x 5 ROI of 2.5 cm cells.
    "paper": GeometryPreset(
        WorldGrid(1.25, 0.30, 0.025),
        RoiGrid.paper(),
        replace(
            DIFFICULTIES["medium"], cluster_radius=0.05, n_obstacles=(2, 3), start_jitter_xy=0.01
        ),
    ),
}


class SonarMappingEnv(gym.Env[dict[str, NDArray[Any]], Any]):
    """## Description

    A bar of four 50 kHz transducers stands on the floor of an arena with vertical
    cylinders (2.5 cm poles). Each acquisition fires every transducer in turn and records on
    all four (16 channels); Orthogonal Matching Pursuit over the complex (analytic, baseband)
    sensing matrix H (OMP-C, Ortiz et al., Sensors 2020) reconstructs the obstacles on a
    grid in the bar's frame, and the reading is fused into a log-odds map of the world.
    From one pose, an obstacle behind another on the line of sight is *shadowed* and missed;
    the agent moves the bar (translations, turns, orbits about the point it looks at) to see
    behind the obstacles it has found, and says STOP when it believes the map complete.

    ## Action Space

    ``Discrete(10)`` by default (``action_type="discrete"``):

    | Num | Action      | Effect                                                      |
    |-----|-------------|-------------------------------------------------------------|
    | 0   | STOP        | end the episode (no acquisition)                            |
    | 1   | ACQUIRE     | acquire again without moving                                |
    | 2   | FORWARD     | move 5 cm along the bar's heading, then acquire             |
    | 3   | BACKWARD    | move 5 cm backwards, then acquire                           |
    | 4   | LEFT        | move 5 cm to the bar's left, then acquire                   |
    | 5   | RIGHT       | move 5 cm to the bar's right, then acquire                  |
    | 6   | TURN_LEFT   | turn 10 deg counter-clockwise, then acquire                 |
    | 7   | TURN_RIGHT  | turn 10 deg clockwise, then acquire                         |
    | 8   | ORBIT_LEFT  | orbit 15 deg counter-clockwise about the point 60 cm ahead   |
    | 9   | ORBIT_RIGHT | orbit 15 deg clockwise about the point 60 cm ahead           |

    With ``action_type="continuous"``: ``Box(-1, 1, (3,), float32)``, (dx, dy, dheading) in
    the bar's frame scaled by 10 cm, 10 cm and 20 deg; every step acquires and there is no
    STOP (episodes end by truncation). A move into a wall or within 30 cm of an obstacle is
    refused: the bar stays, acquires, and pays the ``blocked`` penalty.

    ## Observation Space

    A ``Dict`` (never ground truth):

    | Key         | Space                                   | Meaning                                           |
    |-------------|-----------------------------------------|---------------------------------------------------|
    | occupancy   | Box(0, 255, (1, ny, nx), uint8)         | occupancy probability of each world cell x 255    |
    | observed    | Box(0, 255, (1, ny, nx), uint8)         | times each cell was observed (hit or free), x 17, |
    |             |                                         | saturating at 15; shadowed cells stay at 0        |
    | pose        | Box(-1, 1, (4,), float32)               | x, y scaled to the arena, cos and sin of heading  |
    | image       | Box(0, 1, (rows * cols,), float32)      | optional (``observe_image``): last bar-frame map  |
    | echoes      | Box(-1, 1, (16 * n_samples,), float32)  | optional (``observe_echoes``): last raw capture   |

    ``ny, nx`` is 40 x 40 in the default arena. Maps smaller than 36 x 36 (the "paper"
    geometry) are flat ``float32`` vectors in [0, 1] instead, as SB3's CNN needs 36 pixels.

    ## Rewards

    ``reward="shadow"`` (privileged, simulation only): +1 per obstacle newly resolved (an
    occupied cell within 3.75 cm), +2 more if it was shadowed at the start, the same taken
    back if lost; -0.25 per false-positive cell that appears (refunded when it goes); on
    STOP (or when the step limit truncates the episode), -2 per obstacle still unresolved. ``reward="infogain"`` (no ground truth, works on
    the board): 0.01 per bit of map entropy removed. Both pay 0.02 per acquisition, 0.2 per
    metre moved (0.1 m per radian turned) and 0.1 for a refused move. The weights
    (``rewards=RewardConfig(...)``) make a missed shadowed pole (-5) cost as much as about
    ninety 15-degree orbits: a policy keeps looking while something may still hide.

    ## Starting State

    A scenario drawn from ``self.np_random``: 2-4 cylinders placed off-grid within 9 cm of a
    point 60 cm ahead of the start pose, at least one of them shadowed from it ("occluded"
    mode); the bar starts near the middle of the arena's -x edge facing +x (+-3 cm, +-5 deg).
    ``reset()`` acquires once from there. ``reset(options={"scene": Scene, "pose": Pose})``
    runs a fixed scene; every pole must lie inside the arena and no two may overlap
    (``ValueError`` otherwise).

    ## Episode End

    Terminated on STOP. Truncated after ``max_steps`` = 20 steps, by the env itself (so that
    the unresolved penalty is charged then too); ``max_episode_steps`` on the spec says the
    same for Gymnasium's TimeLimit. ``info`` holds the episode's scores against ground truth
    (``n_obstacles``, ``resolved``, ``shadowed_at_start``, ``shadowed_resolved``,
    ``false_positives``, ``exact_map`` and the masks) only with the simulator; with a
    recording or the board it holds ``moves``, ``blocked`` and ``pose``.

    ## Arguments

    ```python
    gymnasium.make("sonar_env/SonarMapping-v0", render_mode=None, action_type="discrete",
                   reward="shadow", geometry="arena", difficulty="medium")
    ```

    * ``action_type``: ``"discrete"`` or ``"continuous"``.
    * ``reward``: ``"shadow"`` or ``"infogain"``.
    * ``geometry``: ``"arena"`` (1 m x 1 m; ROI of 18 x 18 cells of 1.25 cm, 60 cm ahead) or
      ``"paper"`` (the paper's 125 x 30 cm floor and 5 x 5 ROI of 2.5 cm; on a floor 30 cm
      wide most orbits leave it and are refused).
    * ``difficulty``: ``"easy"``, ``"medium"``, ``"hard"``; or pass ``scenario=ScenarioConfig``.
    * ``solver``, ``solver_options``: any recon solver (OMP-C by default, 10 atoms).
    * ``sensing_matrix``: a :class:`recon.SensingMatrix` or the path of a calibration file;
      default: the model H of the ROI in complex baseband.
    * ``background``: the empty-scene capture measured with the calibration; for the
      simulator it is measured on the simulated rig.
    * ``backend``: an :class:`~sonar_env.backends.base.AcquisitionBackend`; default: the
      simulator. Without a simulated backend only ``reward="infogain"`` is possible.
    * ``motion``, ``fusion``, ``rewards``, ``rig``, ``medium``: configuration dataclasses.
    * ``observe_image``, ``observe_echoes``: add those keys to the observation.
    * ``max_steps``: steps before the env truncates the episode (20).

    ## Version History

    * v1 (``sonar_env/SonarMapping-v1``, :class:`~sonar_env.envs.active_mapping.ActiveMappingEnv`)
      supersedes v0: v0's cluster sits at its orbit pivot, so the open-loop plan "orbit
      right three times, STOP" solves it. v0 stays registered with its episodes bit for bit
      (published numbers use them); Gymnasium's ``make`` says so with its "out of date"
      notice.
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}  # noqa: RUF012 (Gymnasium API)

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        action_type: Literal["discrete", "continuous"] = "discrete",
        reward: RewardName = "shadow",
        geometry: Geometry = "arena",
        difficulty: Literal["easy", "medium", "hard"] = "medium",
        scenario: ScenarioConfig | None = None,
        solver: SolverName = "omp",
        solver_options: dict[str, Any] | None = None,
        sensing_matrix: SensingMatrix | str | Path | None = None,
        backend: AcquisitionBackend | None = None,
        background: NDArray[np.float64] | None = None,
        motion: MotionConfig | None = None,
        fusion: FusionConfig | None = None,
        rewards: RewardConfig | None = None,
        rig: Rig | None = None,
        medium: Medium | None = None,
        observe_image: bool = False,
        observe_echoes: bool = False,
        resolve_tolerance: float = 0.0375,
        max_steps: int = 20,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        if action_type not in ("discrete", "continuous"):
            raise ValueError(f"action_type must be 'discrete' or 'continuous', got {action_type!r}")
        if reward not in ("shadow", "infogain"):
            raise ValueError(f"reward must be 'shadow' or 'infogain', got {reward!r}")
        if geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {sorted(GEOMETRIES)}, got {geometry!r}")
        if difficulty not in DIFFICULTIES:
            raise ValueError(
                f"difficulty must be one of {sorted(DIFFICULTIES)}, got {difficulty!r}"
            )
        preset = GEOMETRIES[geometry]
        self.render_mode = render_mode
        self.action_type = action_type
        self.reward_name = reward
        self.world = preset.world
        self.rig = rig or Rig.paper()
        self.medium = medium or Medium()
        if scenario is None:
            scenario = (
                preset.scenario
                if difficulty == "medium"
                else _fit(DIFFICULTIES[difficulty], preset.scenario)
            )
        self.scenario_config = scenario
        self.robot = Robot(motion)
        self.rewards = rewards or RewardConfig()
        self.resolve_tolerance = resolve_tolerance
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps}")
        self.max_steps = int(max_steps)
        self.observe_image = observe_image
        self.observe_echoes = observe_echoes

        if isinstance(sensing_matrix, (str, Path)):
            sensing_matrix = SensingMatrix.load(sensing_matrix)
        # v0's episodes are bit for bit those of before issue 15: the legacy physics.
        self.sensing_matrix = sensing_matrix or default_sensing_matrix(
            preset.roi, self.rig, self.medium, V0_PHYSICS
        )
        self.roi = self.sensing_matrix.grid
        self.backend = backend or SimulatedBackend(
            Scene(), rig=self.rig, medium=self.medium, physics=V0_PHYSICS
        )
        self._simulated = isinstance(self.backend, SimulatedBackend)
        if reward == "shadow" and not self._simulated:
            raise ValueError(
                "reward='shadow' needs ground truth, which only the simulator has: "
                "use reward='infogain' with a recording or the board"
            )
        if background is None and self._simulated:
            background = simulated_background(self.rig, self.medium)
        self.sensor = SonarSensor(
            self.backend, self.sensing_matrix, solver, solver_options, background=background
        )
        self.map = OccupancyMap(self.world, self.roi, fusion, self.scenario_config.radius)
        self._labeller = occlusion_simulator(self.rig, self.medium)
        x0, y0 = self.world.origin
        self.generator = ScenarioGenerator(
            self.scenario_config, (x0, y0, self.world.width, self.world.height), self._shadowed
        )

        self.action_space: spaces.Space[Any] = (
            spaces.Discrete(len(Action))
            if action_type == "discrete"
            else spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        )
        ny, nx = self.world.shape
        self._as_image = min(ny, nx) >= MIN_IMAGE_SIDE
        map_space = (
            spaces.Box(0, 255, shape=(1, ny, nx), dtype=np.uint8)
            if self._as_image
            else spaces.Box(0.0, 1.0, shape=(ny * nx,), dtype=np.float32)
        )
        obs_spaces: dict[str, spaces.Space[Any]] = {
            "occupancy": map_space,
            "observed": map_space,
            "pose": spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32),
        }
        if observe_image:
            obs_spaces["image"] = spaces.Box(0.0, 1.0, shape=(self.roi.n_cells,), dtype=np.float32)
        if observe_echoes:
            n = self.rig.n_tx * self.rig.n_rx * self.rig.n_samples
            obs_spaces["echoes"] = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.observation_space = cast(
            spaces.Space[dict[str, NDArray[Any]]], spaces.Dict(obs_spaces)
        )

        self.scene = Scene()
        self.pose = Pose()  # believed pose (odometry)
        self.true_pose = Pose()
        self.last_reading: Reading | None = None
        self.shadowed_at_start = np.zeros(0, dtype=bool)
        self._resolved = np.zeros(0, dtype=bool)
        self._false_positives = 0
        self._moves = 0
        self._steps = 0
        self._blocked = False
        self._renderer: Any = None

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Start an episode: draw (or take) a scene, place the bar, acquire once."""
        super().reset(seed=seed)
        scenario = self.scenario(options or {})
        self.scene = scenario.scene
        if self._simulated:
            self.backend.scene = self.scene  # type: ignore[attr-defined]
        self.pose = self.true_pose = scenario.start
        self.map.reset()
        self.shadowed_at_start = (
            scenario.shadowed
            if scenario.shadowed is not None
            else self._shadowed(self.scene, self.true_pose)
        )
        self._resolved = np.zeros(len(self.scene), dtype=bool)
        self._false_positives = 0
        self._moves = 0
        self._steps = 0
        self._blocked = False
        self._acquire_and_fuse()
        self._resolved, self._false_positives = self._score()
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info()

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[Any]], float, bool, bool, dict[str, Any]]:
        """Move (or not), acquire, reconstruct, fuse, and score."""
        action = self._check_action(action)
        stop = self.action_type == "discrete" and action == Action.STOP
        before, entropy_before = (
            self.pose,
            self.map.entropy() if self.reward_name == "infogain" else 0.0,
        )
        reward = 0.0
        if not stop:
            target = self._target(action)
            # The robot moves from where it truly is by the commanded step (plus odometry
            # error); the map is built at the believed pose, as on a real robot.
            reached = self.true_pose
            if target != self.pose:
                reached = self.robot.execute(
                    self.true_pose.compose(*self.pose.relative(target)), self.np_random
                )
            self._blocked = not self.robot.allowed(reached, self.scene, self.world)
            if not self._blocked and target != self.pose:
                self.true_pose, self.pose = reached, target
                self._moves += 1
            self._acquire_and_fuse()
            reward -= self.rewards.step + self.rewards.motion * motion_cost(before, self.pose)
            reward -= self.rewards.blocked * self._blocked
        self._steps += 1
        # The env truncates itself at max_steps (the spec's max_episode_steps says the same)
        # and charges what is left unresolved then too: running out the clock must not beat
        # an honest STOP.
        truncated = not stop and self._steps >= self.max_steps
        reward += self._mapping_reward(stop or truncated, entropy_before)
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), bool(stop), bool(truncated), self._info()

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the arena: the map, obstacles (shadowed ones ringed), the bar and its beam."""
        from sonar_env.envs.v0.rendering import MapRenderer

        if self.render_mode is None:
            gym.logger.warn(
                'render() was called without a render_mode; pass render_mode="rgb_array" to make()'
            )
            return None
        if self._renderer is None:
            self._renderer = MapRenderer(
                self.world, self.roi, self.render_mode, self.metadata["render_fps"]
            )
        return self._renderer.draw(self)

    def close(self) -> None:
        """Close the window (if any) and the backend."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.backend.close()

    # ------------------------------------------------------------------ template methods
    def scenario(self, options: dict[str, Any]) -> Scenario:
        """The episode's scenario: drawn from ``self.np_random``, or fixed by ``options``.

        Raises:
            ValueError: On an unknown option, or a scene or pose of the wrong type.
        """
        unknown = set(options) - {"scene", "pose"}
        if unknown:
            raise ValueError(f"reset options are 'scene' and 'pose'; unknown: {sorted(unknown)}")
        if "scene" in options:
            scene = options["scene"]
            if not isinstance(scene, Scene):
                raise ValueError(
                    f"options['scene'] must be a sonar_env.Scene, got {type(scene).__name__}"
                )
            check_scene(scene, self.generator.arena)
            scenario = Scenario(
                scene, options.get("pose") or self.generator.start_pose(self.np_random)
            )
        elif not self._simulated:
            # Hardware or a recording: the world is what it is; nothing is drawn or labelled.
            start = options.get("pose") or self.generator.start_pose(self.np_random)
            scenario = Scenario(Scene(), start, np.zeros(0, dtype=bool))
        else:
            scenario = self.generator.sample(self.np_random)
            if "pose" in options:
                scenario = Scenario(scenario.scene, options["pose"])
        if not isinstance(scenario.start, Pose):
            raise ValueError(
                f"options['pose'] must be a sonar_env.Pose, got {type(scenario.start).__name__}"
            )
        if not self.robot.allowed(scenario.start, scenario.scene, self.world):
            raise ValueError(
                f"start pose {scenario.start} is outside the arena or closer than "
                f"{self.robot.config.min_obstacle_distance} m to an obstacle: "
                "the robot cannot stand there"
            )
        return scenario

    def _check_action(self, action: Any) -> Any:
        if self.action_type == "continuous":
            return np.asarray(action, dtype=float)
        if type(action) in (int, np.int64) and 0 <= action < len(Action):
            return int(action)  # what Discrete.sample and SB3 give: no array round trip
        a = np.asarray(action)
        if a.shape != () or a.dtype.kind not in "iu" or not 0 <= int(a) < len(Action):
            raise ValueError(
                f"action must be an integer in [0, {len(Action) - 1}] (see sonar_env.robot.Action), "
                f"got {action!r}"
            )
        return int(a)

    def _target(self, action: Any) -> Pose:
        if self.action_type == "discrete":
            return self.robot.target(self.pose, action)
        return self.robot.target_continuous(self.pose, action)

    def _acquire_and_fuse(self) -> None:
        # Without the echoes observation only the range gate's samples are simulated.
        self.last_reading = self.sensor.read(
            self.true_pose, self.np_random, believed=self.pose, keep_capture=self.observe_echoes
        )
        self.map.fuse(self.pose, self.last_reading.detected)

    @property
    def as_image(self) -> bool:
        """Whether the maps are observed as images (both sides >= 36 cells) or flat."""
        return self._as_image

    def shadowed(self, scene: Scene, pose: Pose) -> NDArray[np.bool_]:
        """Which poles of ``scene`` are shadowed from ``pose``."""
        return self._shadowed(scene, pose)

    def _shadowed(self, scene: Scene, pose: Pose) -> NDArray[np.bool_]:
        # The labeller of sonar_env.acoustics.occlusion (walls, first order), held rather
        # than looked up in its cache at every candidate scene.
        return self._labeller.shadowed(scene, pose)

    def _score(self) -> tuple[NDArray[np.bool_], int]:
        s = self.map.score(self.scene.centers, self.resolve_tolerance)
        return s.resolved, s.false_positive_cells

    def _mapping_reward(self, final: bool, entropy_before: float) -> float:
        resolved, fps = self._score()
        if self.reward_name == "infogain":
            # After STOP nothing was acquired: the entropy is unchanged and the gain is 0.
            value = infogain_reward(self.rewards, entropy_before, self.map.entropy())
        else:
            # A handful of obstacles: Python counts beat numpy's per-call overhead.
            now, before = resolved.tolist(), self._resolved.tolist()
            sh = self.shadowed_at_start.tolist()
            new = [a and not b for a, b in zip(now, before, strict=True)]
            lost = [b and not a for a, b in zip(now, before, strict=True)]
            value = shadow_reward(
                self.rewards,
                sum(new),
                sum(n and s for n, s in zip(new, sh, strict=True)),
                sum(lost),
                sum(n and s for n, s in zip(lost, sh, strict=True)),
                fps - self._false_positives,
            )
            if final:
                value -= self.rewards.unresolved_at_stop * now.count(False)
        self._resolved, self._false_positives = resolved, fps
        return value

    def _observation(self) -> dict[str, NDArray[Any]]:
        if self._as_image:
            ny, nx = self.world.shape
            occupancy = np.empty((1, ny, nx), np.uint8)
            observed = np.empty((1, ny, nx), np.uint8)
            encode_maps(
                self.map.log_odds.reshape(-1),
                self.map.views.reshape(-1),
                occupancy.reshape(-1),
                observed.reshape(-1),
            )
            obs: dict[str, NDArray[Any]] = {"occupancy": occupancy, "observed": observed}
        else:
            occ = self.map.probability
            seen = np.minimum(self.map.views, 15)
            obs = {
                "occupancy": occ.astype(np.float32).reshape(-1),
                "observed": (seen / 15.0).astype(np.float32).reshape(-1),
            }
        x0, y0 = self.world.origin
        p = self.pose
        obs["pose"] = np.array(
            [
                min(max(2.0 * (p.x - x0) / self.world.width - 1.0, -1.0), 1.0),
                min(max(2.0 * (p.y - y0) / self.world.height - 1.0, -1.0), 1.0),
                math.cos(p.heading),
                math.sin(p.heading),
            ],
            dtype=np.float32,
        )
        reading = self.last_reading
        if self.observe_image:
            img = np.zeros(self.roi.n_cells, dtype=np.float32)
            if reading is not None:
                flat = reading.image.reshape(-1)
                peak = float(flat.max(initial=0.0))
                img = (flat / peak if peak > 0 else flat).astype(np.float32)
            obs["image"] = np.clip(img, 0.0, 1.0)
        if self.observe_echoes:
            full_scale = float(2 ** (self.rig.adc_bits - 1))
            raw = (
                reading.acquisition.echoes.reshape(-1)
                if reading is not None and reading.acquisition is not None
                else 0.0
            )
            obs["echoes"] = np.clip(
                np.asarray(raw, dtype=np.float32) / full_scale, -1.0, 1.0
            ) * np.ones(self.rig.n_tx * self.rig.n_rx * self.rig.n_samples, dtype=np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        if not self._simulated:
            # A recording or the board: no ground truth, so no key that would pretend to
            # score against it (an empty "true" scene gave n_obstacles 0, exact_map False).
            return {"moves": self._moves, "blocked": self._blocked, "pose": self.pose.as_array()}
        # Tuples, not arrays: obstacle counts differ between the sub-envs of a vector env.
        sh, res = tuple(self.shadowed_at_start.tolist()), tuple(self._resolved.tolist())
        return {
            "n_obstacles": len(self.scene),
            "resolved": sum(res),
            "shadowed_at_start": sum(sh),
            "shadowed_resolved": sum(r and s for r, s in zip(res, sh, strict=True)),
            "false_positives": self._false_positives,
            "exact_map": all(res) and self._false_positives == 0,
            "moves": self._moves,
            "blocked": self._blocked,
            "shadowed_start_mask": sh,
            "resolved_mask": res,
            "pose": self.pose.as_array(),
        }


def _fit(difficulty: ScenarioConfig, preset: ScenarioConfig) -> ScenarioConfig:
    """A difficulty level placed in a geometry (the geometry keeps its cluster size).

    A small cluster holds fewer obstacles: the count and the planted pairs are capped to
    what fits at the level's spacing (the paper's 12.5 cm ROI takes three 4-5 cm apart).
    """
    fits = max(2, int((2 * preset.cluster_radius / difficulty.min_spacing) ** 2 * 0.6))
    lo, hi = difficulty.n_obstacles
    n = (min(lo, fits), min(hi, fits))
    shadowed = min(difficulty.min_shadowed, n[0] // 2)
    return replace(
        difficulty,
        cluster_radius=preset.cluster_radius,
        start_jitter_xy=preset.start_jitter_xy,
        n_obstacles=n,
        min_shadowed=shadowed,
    )


@jit
def encode_maps(
    log_odds: NDArray[np.float64],
    views: NDArray[np.int32],
    occupancy: NDArray[np.uint8],
    observed: NDArray[np.uint8],
) -> None:  # pragma: no cover (compiled)
    """The image observation of flat maps, written into ``occupancy`` and ``observed``.

    Occupancy probability times 255, rounded half to even as ``np.rint``; views times 17,
    saturating at 15 views (255). The batched env passes its whole stack of maps at once.

    Args:
        log_odds: Log-odds of the cells, flat (n_cells,).
        views: Views of the cells, flat int32.
        occupancy: Output, flat uint8 of the same length.
        observed: Output, flat uint8 of the same length.
    """
    for i in range(log_odds.size):
        if log_odds[i] == 0.0:
            occupancy[i] = 128  # unknown, most of the map: rint(0.5 * 255) without the exp
        else:
            p = 1.0 / (1.0 + np.exp(-log_odds[i]))  # OccupancyMap.probability
            occupancy[i] = np.uint8(np.rint(p * 255.0))
        observed[i] = np.uint8(min(views[i], 15) * 17)
