"""How much of the pose-noise loss a better pose estimator could win back.

Plays a v1 policy on cluster/test with odometry noise (1 cm / 2 deg per move by default),
keeps each reading's detections, commanded motion and true pose, then rebuilds each
episode's map from the *same* detections at other poses and scores it as the env does:

* ``env``: the env's own estimate, odometry corrected by scan alignment
  (``sonar_env.perception.alignment``): what the policy mapped with;
* ``previous``: the alignment as it was at commit 38a1e12, before its prior followed the
  odometry and widened with the moves since the last correction: a fixed prior of
  1.5 cm / 3 deg and a window of 2 cm / 8 deg. Its row is off-policy: the actions were
  chosen on the current estimator's maps;
* ``odometry``: dead reckoning alone;
* ``anchored``: the true poses, moved rigidly by the drift accumulated up to the first
  reading that detects anything. No estimator can correct that drift from the sonar alone
  (nothing was in view), so this is what a perfect SLAM after the first sighting gives;
* ``true``: the true poses of the same noisy trajectory, known exactly.

The actions are the ones the policy took with the env's estimate, so the rows are paired:
their differences are the estimator's alone. Add your own estimator to ``ESTIMATORS`` (a
function of an :class:`Episode` returning one pose per reading) to compare it.

Run: ``.venv/bin/python examples/pose_noise_ceiling.py [--policy ppo] [--episodes 100]
[--seed 4242]`` (about 40 s for 100 episodes). ``--policy expert`` replays the privileged
expert's episodes: what looking in exactly the right place leaves to the estimator.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import sonar_env  # noqa: F401  (registers the envs)
from agents import load_policy
from agents.expert import PrivilegedExpert
from agents.seeding import episode_seeds
from sonar_env import Pose
from sonar_env.perception.alignment import PointAlignmentConfig, align_points
from sonar_env.perception.matching import blobs, match, wall_segments
from sonar_env.robot import target_pose


@dataclass
class Episode:
    """One episode's readings: what any estimator may use, and the truth to score with."""

    seed: int
    motions: list[tuple[float, float, float]] = field(default_factory=list)  # commanded
    detections: list[NDArray[np.float64]] = field(default_factory=list)  # bar frame
    estimate: list[Pose] = field(default_factory=list)  # the env's
    truth: list[Pose] = field(default_factory=list)


def record(env: gym.Env, policy: object, seed: int) -> Episode:
    """Play one episode and keep every reading (the first at the start pose)."""
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    ep = Episode(seed)

    def keep(motion: tuple[float, float, float]) -> None:
        ep.motions.append(motion)
        ep.detections.append(u.roi.centers[u.last_reading.detected].copy())
        ep.estimate.append(u.pose)
        ep.truth.append(u.true_pose)

    keep((0.0, 0.0, 0.0))
    while True:
        action = int(np.asarray(policy.predict(obs, deterministic=True)[0]).item())  # type: ignore[attr-defined]
        before, moves = u.pose, info["moves"]
        obs, _, terminated, truncated, info = env.step(action)
        if action == 0:  # STOP acquires nothing
            break
        moved = info["moves"] > moves  # a refused move leaves the bar where it was
        keep(before.relative(target_pose(before, action)) if moved else (0.0, 0.0, 0.0))
        if terminated or truncated:
            break
    return ep


class Expert:
    """The privileged expert (``agents.expert``) behind SB3's ``predict``: it reads ``env``."""

    def __init__(self, env: gym.Env) -> None:
        self.env = env
        self.expert = PrivilegedExpert()

    def predict(self, obs: object, deterministic: bool = True) -> tuple[int, None]:
        """The expert's action for the env's current state (``obs`` is not needed)."""
        return self.expert.act(self.env.unwrapped), None


def odometry(ep: Episode) -> list[Pose]:
    """Dead reckoning from the start pose."""
    poses = [ep.truth[0]]  # the start pose is known exactly
    for m in ep.motions[1:]:
        poses.append(poses[-1].compose(*m))
    return poses


def anchored(ep: Episode) -> list[Pose]:
    """The truth, moved rigidly by the drift of dead reckoning up to the first sighting."""
    first = next((k for k, d in enumerate(ep.detections) if len(d)), 0)
    odo, true = odometry(ep)[first], ep.truth[first]
    turn = odo.heading - true.heading
    c, s = math.cos(turn), math.sin(turn)
    out = []
    for t in ep.truth:
        dx, dy = t.x - true.x, t.y - true.y
        out.append(Pose(odo.x + c * dx - s * dy, odo.y + s * dx + c * dy, t.heading + turn))
    return out


#: The alignment before its prior followed the odometry (commit 38a1e12): a fixed prior.
PREVIOUS = PointAlignmentConfig(
    search_xy=0.02,
    search_heading=math.radians(8.0),
    search_sigma=0.015,
    sigma_xy=0.015,
    sigma_heading=math.radians(3.0),
)


def realigned(ep: Episode, config: PointAlignmentConfig = PREVIOUS) -> list[Pose]:
    """Odometry aligned reading by reading with ``config``, its prior never widened.

    As the env did: every reading after the first move is aligned, a refused move's too.
    """
    poses = [ep.truth[0]]
    points = [poses[0].to_world(ep.detections[0])]
    moved = False
    for motion, det in zip(ep.motions[1:], ep.detections[1:], strict=True):
        pose = poses[-1].compose(*motion)
        moved = moved or any(motion)
        if moved:
            pose = align_points(pose, det, np.concatenate(points), config)
        poses.append(pose)
        points.append(pose.to_world(det))
    return poses


ESTIMATORS: dict[str, Callable[[Episode], list[Pose]]] = {
    "env": lambda ep: ep.estimate,
    "previous": realigned,
    "odometry": odometry,
    "anchored": anchored,
    "true": lambda ep: ep.truth,
}


def score(env: gym.Env, ep: Episode, poses: list[Pose]) -> tuple[int, int, bool]:
    """Shadowed poles resolved, shadowed poles, exact map: the map rebuilt at ``poses``."""
    u = env.unwrapped
    env.reset(seed=ep.seed)  # the same scene (and the same shadowed poles)
    u.map.reset()
    for pose, det in zip(poses, ep.detections, strict=True):
        u.map.fuse_detections(pose, det)
    found = blobs(u.map.log_odds, u.world, u.map.config.occupied)
    s = match(found, u.scene.centers, u.config.tolerance, wall_segments(u.scene.walls))
    shadowed = u.shadowed_at_start
    return int((s.resolved & shadowed).sum()), int(shadowed.sum()), bool(s.exact)


def main() -> None:
    """Record the episodes, then score each estimator's map."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="ppo", help="any name agents.load_policy takes, or expert")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--pose-noise", default="0.01,2", help="METRES,DEGREES per move")
    args = ap.parse_args()
    noise = tuple(float(v) for v in args.pose_noise.split(","))
    kw = {"task": "cluster", "split": "test", "pose_noise": noise}
    env = gym.make("sonar_env/SonarMapping-v1", **kw)
    policy = Expert(env) if args.policy == "expert" else load_policy(args.policy, task="cluster")
    episodes = [record(env, policy, s) for s in episode_seeds(args.seed, args.episodes)]
    print(
        f"{args.policy} on cluster/test, {args.episodes} episodes (seed {args.seed}), "
        f"odometry noise {noise[0]} m / {noise[1]} deg per move"
    )
    print(f"{'poses':<10} {'shadowed resolved':>18} {'exact maps':>11}")
    for name, estimate in ESTIMATORS.items():
        rows = [score(env, ep, estimate(ep)) for ep in episodes]
        resolved, shadowed = sum(r[0] for r in rows), sum(r[1] for r in rows)
        exact = np.mean([r[2] for r in rows])
        print(f"{name:<10} {resolved / max(shadowed, 1):>18.3f} {exact:>11.3f}")


if __name__ == "__main__":
    main()
