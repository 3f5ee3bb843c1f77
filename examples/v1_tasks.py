"""Draw the first frame of a seeded episode of every SonarMapping-v1 task and split.

    .venv/bin/python examples/v1_tasks.py --out docs/figures/v1_tasks.png

Each panel is the world after ``reset()``: the poles (shadowed ones from the start pose in
orange), walls and boxes, the bar and its field of view, and the map of the first reading.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import sonar_env
from sonar_env.envs.rendering import draw_axes


def main() -> None:
    """Write the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("docs/figures/v1_tasks.png"),
        help="PNG to write (default: %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=1, help="episode seed (default: %(default)s)")
    args = parser.parse_args()
    tasks = sorted(sonar_env.TASKS)
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.2 * len(tasks), 8.4))
    for col, task in enumerate(tasks):
        for row, split in enumerate(("train", "test")):
            env = gym.make(sonar_env.ENV_ID_V1, task=task, split=split).unwrapped
            _, info = env.reset(seed=args.seed)
            title = (
                f"{task}/{split}: {info['n_poles']} poles, {info['shadowed_at_start']} shadowed, "
                f"{len(env.boxes)} boxes"
            )
            draw_axes(axes[row, col], env, title=title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
