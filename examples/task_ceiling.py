"""What limits a v1 task: the privileged expert's scores, and whether it ever saw what it missed.

Plays ``agents.expert.PrivilegedExpert`` (it reads the ground truth) on a task's split
and splits its misses in two:

* poles that never came into view unshadowed from any pose a reading was taken at (the
  occlusion labeller's verdict, the pole's centre inside the field of view): coverage,
  the planner's or the step budget's;
* poles that did and were still not resolved: the sensing, the fusion or the odometry.

Check a task (or a variant of one, with ``--max-steps`` and ``--pose-noise``) this way
before training on it: a target the expert cannot reach is no target for a policy.

Run: ``.venv/bin/python examples/task_ceiling.py --task multi [--max-steps 100]
[--pose-noise 0,0] [--episodes 40] [--seed 5000]`` (a few seconds for 40 multi episodes).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import sonar_env  # noqa: F401  (registers the envs)
from agents.expert import PrivilegedExpert
from sonar_env.robot import Command


def main() -> None:
    """Play the expert and print its scores and what its misses were."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="multi", help="cluster, multi or room")
    ap.add_argument("--split", default="test", choices=("train", "test"))
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=5000, help="episode k is seeded seed + k")
    ap.add_argument("--max-steps", type=int, default=None, help="default: the task's")
    ap.add_argument(
        "--pose-noise", default=None, help="METRES,DEGREES per move (default: the split's)"
    )
    args = ap.parse_args()
    kw: dict[str, object] = {"task": args.task, "split": args.split}
    if args.max_steps is not None:
        kw["max_steps"] = args.max_steps
    if args.pose_noise is not None:
        metres, degrees = (float(v) for v in args.pose_noise.split(","))
        kw["pose_noise"] = (metres, degrees)
    env = gym.make("sonar_env/SonarMapping-v1", **kw)
    u = env.unwrapped
    expert = PrivilegedExpert()
    exact, fps, moves = [], [], []
    poles = seen_n = resolved_n = seen_resolved = 0
    for k in range(args.episodes):
        env.reset(seed=args.seed + k)
        views = [u.true_pose]  # the start reading, then one per move or ACQUIRE
        while True:
            action = expert.act(u)
            _, _, terminated, truncated, info = env.step(action)
            if action != Command.STOP:  # every other action ends with a reading
                views.append(u.true_pose)
            if terminated or truncated:
                break
        centers = u.scene.centers
        seen = np.zeros(len(centers), dtype=bool)
        for q in views:
            seen[expert._seen(u, q, np.arange(len(centers)), centers)] = True
        resolved = u._score().resolved
        poles += len(centers)
        seen_n += int(seen.sum())
        resolved_n += int(resolved.sum())
        seen_resolved += int((seen & resolved).sum())
        exact.append(info["exact_map"])
        fps.append(info["false_positives"])
        moves.append(info["moves"])
    print(
        f"expert on {args.task}/{args.split}, {args.episodes} episodes (seed {args.seed}+), "
        f"max_steps {u.max_steps}, odometry noise {args.pose_noise or 'as the split has it'}"
    )
    print(f"exact maps                         {np.mean(exact):.3f}")
    print(f"false positives / episode          {np.mean(fps):.2f}")
    print(f"moves / episode                    {np.mean(moves):.1f}")
    print(f"poles resolved                     {resolved_n / poles:.3f} of {poles}")
    print(f"poles never in view unshadowed     {1 - seen_n / poles:.3f}")
    print(f"resolved of those in view          {seen_resolved / max(seen_n, 1):.3f}")


if __name__ == "__main__":
    main()
