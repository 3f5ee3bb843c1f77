"""The open-loop ceiling: the best fixed action sequence of a task, found on its train split.

`python -m agents.openloop --task T [--episodes N] [--length L] [--beam B]` runs a beam
search over plans (sequences of non-STOP actions, then STOP), scoring each by its
exact-map rate on N train episodes (shadowed-resolved rate breaks ties), and stores the
best in ``agents/policies/openloop.json``. A policy that never looks at its observation
can do no better than this on scenes like the train split's.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.robot import Command


def play_rows(
    venv: Any, plans: Sequence[Sequence[int]]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Play ``plans[i]`` open loop in row ``i`` of a freshly reset batched env, then STOP.

    Args:
        venv: The batched env (one row per plan), just reset.
        plans: One action sequence per row (STOP is appended).

    Returns:
        Per row, at the end of its episode: exact map, shadowed poles resolved, shadowed
        poles at the start.
    """
    rows = len(plans)
    ended = np.zeros(rows, dtype=bool)
    exact, res, sh = np.zeros(rows), np.zeros(rows), np.zeros(rows)
    for t in range(max(len(p) for p in plans) + 1):
        actions = np.array([p[t] if t < len(p) else int(Command.STOP) for p in plans])
        _, _, term, trunc, info = venv.step(actions)
        now = (term | trunc) & ~ended
        exact[now] = info["exact_map"][now]
        res[now] = info["shadowed_resolved"][now]
        sh[now] = info["shadowed_at_start"][now]
        ended |= now
        if ended.all():
            break
    return exact, res, sh


def plan_scores(
    plans: list[list[int]], task: str, episodes: int, seed: int, split: str = "train"
) -> list[tuple[float, float]]:
    """(exact-map rate, shadowed-resolved rate) of each plan over the same ``episodes`` scenes."""
    import gymnasium as gym

    from sonar_env.envs import ENV_ID_V1, register_envs

    register_envs()
    venv = gym.make_vec(
        ENV_ID_V1,
        num_envs=episodes,
        vectorization_mode="vector_entry_point",
        task=task,
        split=split,
    )
    out = []
    try:
        for plan in plans:
            venv.reset(seed=seed)
            exact, res, sh = play_rows(venv, [plan] * episodes)
            out.append((float(exact.mean()), float(res.sum() / max(sh.sum(), 1))))
    finally:
        venv.close()
    return out


def search(
    task: str, episodes: int = 32, length: int = 6, beam: int = 3, seed: int = 0
) -> dict[str, Any]:
    """Beam search for the best plan of at most ``length`` moves on ``task``'s train split."""
    moves = [int(a) for a in Command if a != Command.STOP]
    started = time.time()
    frontier: list[list[int]] = [[]]
    best_plan: list[int] = []
    best = plan_scores([[]], task, episodes, seed)[0]
    for _ in range(length):
        candidates = [[*p, a] for p in frontier for a in moves]
        scores = plan_scores(candidates, task, episodes, seed)
        order = sorted(range(len(candidates)), key=lambda i: scores[i], reverse=True)
        frontier = [candidates[i] for i in order[:beam]]
        if scores[order[0]] > best:
            best, best_plan = scores[order[0]], candidates[order[0]]
    return {
        "plan": best_plan,
        "plan_names": [Command(a).name for a in best_plan],
        "train_exact_map_rate": best[0],
        "train_shadowed_resolved_rate": best[1],
        "episodes": episodes,
        "seed": seed,
        "search": f"beam {beam}, up to {length} moves, all {len(moves)} non-STOP actions",
        "wall_seconds": round(time.time() - started, 1),
    }


def main(argv: list[str] | None = None) -> int:
    """Search one task's plan and store it in ``agents/policies/openloop.json``."""
    from agents.policies import OPENLOOP_PLANS
    from sonar_env.blas import single_thread_blas

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, help="cluster, multi or room (required)")
    parser.add_argument("--episodes", type=int, default=32, help="train scenes (default: 32)")
    parser.add_argument("--length", type=int, default=6, help="most moves (default: 6)")
    parser.add_argument("--beam", type=int, default=3, help="beam width (default: 3)")
    parser.add_argument("--seed", type=int, default=0, help="train scene seed (default: 0)")
    parser.add_argument("--out", type=Path, default=OPENLOOP_PLANS, help="plans file")
    args = parser.parse_args(argv)
    single_thread_blas()
    found = search(args.task, args.episodes, args.length, args.beam, args.seed)
    plans = json.loads(args.out.read_text()) if args.out.exists() else {}
    plans[args.task] = found
    args.out.write_text(json.dumps(plans, indent=2))
    print(json.dumps(found))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
