"""The gate of a task (issue 22): the privileged planner passes it, no fixed plan does.

`sonar-env task-check [--env v2] --task T [--split test] [--odometry default|none|hard]
[--episodes N] [--seed S] [--plans P] [--search-episodes E] --json PATH`

Two things are measured on the same ``N`` scored episodes (reset seeds
``agents.seeding.episode_seeds(S, N)``):

* **The ceiling.** The privileged expert (``agents.expert.make_expert``: v2's planner)
  plays every episode. Its misses are split in two: poles never seen unshadowed inside the
  field of view from any pose a reading was taken at (``never_in_view_rate``: coverage, the
  planner's or the budget's) and poles seen but left unresolved (``in_view_unresolved_rate``:
  the sensing, the fusion or the odometry).
* **The open-loop ceiling.** A search over fixed plans (actions chosen without looking,
  then STOP), on ``E`` *other* episodes (seeds ``episode_seeds(S + 7919, E)``, any that
  coincide with a scored one dropped): every one of the 12 moves repeated for several
  lengths up to the step budget (``repeat_lengths``), the task's shipped open-loop plan
  where there is one, and random move sequences of uniformly random length up to the
  budget (from a generator seeded with ``S``) until ``P`` plans. Plans are played in
  batches through the batched env. The plan with the most exact maps on the search
  episodes (shadowed poles resolved break ties) is then played on the scored episodes:
  ``openloop_best_exact_map_rate`` is that out-of-sample rate.

The gates (``gates`` in the JSON; every v2 task passes them on its test split):
expert >= 0.90 exact maps with ``--odometry none`` and >= 0.75 at the split's own noise
(``default``); the best open-loop plan <= 0.35; ``max_steps`` >= 1.5x the expert's mean
moves. ``--strict`` exits 1 when a gate fails.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.seeding import episode_seeds

#: Gate thresholds (issue 22).
EXPERT_EXACT_NOISE_FREE = 0.90
EXPERT_EXACT_SPLIT_NOISE = 0.75
OPENLOOP_EXACT_MAX = 0.35
BUDGET_FACTOR = 1.5
#: Rows of the batched env that plays open-loop plans (plans x search episodes per batch).
BATCH_ROWS = 128


def seen_unshadowed(env: Any, pose: Any, margin: float = 0.02) -> NDArray[np.bool_]:
    """Per pole, whether it lies inside the field of view from ``pose`` and is not shadowed.

    Args:
        env: The unwrapped v1/v2 env (its public ``in_view`` and ``shadowed_from``).
        pose: The bar's true pose of a reading.
        margin: Distance inside the field of view's edges the pole's centre must be, metres.
    """
    inside = env.in_view(pose, margin)
    if not inside.any():
        return inside
    return np.asarray(inside & ~env.shadowed_from(pose), dtype=bool)


def play_expert(
    task: str, split: str, version: str, odometry: str, seeds: list[int]
) -> dict[str, Any]:
    """The expert's scores over one episode per seed, its misses split by coverage."""
    import gymnasium as gym

    from agents.expert import make_expert
    from sonar_env.envs import ENV_IDS, register_envs
    from sonar_env.robot import Command

    register_envs()
    env = gym.make(ENV_IDS[version], task=task, split=split, odometry=odometry)
    u: Any = env.unwrapped
    expert = make_expert(version)
    exact, moves, truncated, fps = [], [], [], []
    poles = never = seen_unresolved = shadowed = shadowed_resolved = 0
    try:
        for s in seeds:
            env.reset(seed=int(s))
            seen = seen_unshadowed(u, u.true_pose)
            while True:
                action = expert.act(u)
                _, _, term, trunc, info = env.step(action)
                if action != Command.STOP:  # every other action ends with a reading
                    seen = seen | seen_unshadowed(u, u.true_pose)
                if term or trunc:
                    break
            resolved = u.score().resolved
            poles += len(seen)
            never += int((~seen).sum())
            seen_unresolved += int((seen & ~resolved).sum())
            shadowed += int(info["shadowed_at_start"])
            shadowed_resolved += int(info["shadowed_resolved"])
            exact.append(bool(info["exact_map"]))
            moves.append(int(info["moves"]))
            truncated.append(bool(trunc))
            fps.append(int(info["false_positives"]))
        max_steps = int(u.max_steps)
    finally:
        env.close()
    return {
        "expert_exact_map_rate": float(np.mean(exact)),
        "expert_shadowed_resolved_rate": shadowed_resolved / shadowed if shadowed else math.nan,
        "expert_moves_mean": float(np.mean(moves)),
        "expert_truncated_rate": float(np.mean(truncated)),
        "expert_fp_per_episode": float(np.mean(fps)),
        "never_in_view_rate": never / poles if poles else math.nan,
        "in_view_unresolved_rate": seen_unresolved / poles if poles else math.nan,
        "max_steps": max_steps,
    }


def repeat_lengths(max_steps: int) -> list[int]:
    """The lengths each move is repeated for: 1 to the budget, about evenly on a log scale."""
    top = max(max_steps - 1, 1)
    return sorted({int(v) for v in np.unique(np.round(np.geomspace(1, top, 6)))})


def candidate_plans(
    task: str, version: str, max_steps: int, plans: int, rng: np.random.Generator
) -> list[list[int]]:
    """The open-loop plans searched (see the module docstring), at least ``plans`` of them."""
    from sonar_env.robot import Command

    moves = [int(a) for a in Command if a > Command.ACQUIRE]
    out = [[a] * n for a in moves for n in repeat_lengths(max_steps)]
    try:
        from agents.policies import openloop_plan

        shipped = openloop_plan(task)[: max_steps - 1]
        if shipped and shipped not in out:
            out.append(shipped)
    except ValueError:
        pass  # no shipped plan for this task
    while len(out) < plans:
        n = int(rng.integers(1, max(max_steps - 1, 1) + 1))
        out.append([int(a) for a in rng.choice(moves, size=n)])
    return out


def score_plans(
    plans: list[list[int]],
    task: str,
    split: str,
    version: str,
    odometry: str,
    seeds: list[int],
) -> list[tuple[float, float]]:
    """(exact-map rate, shadowed-resolved rate) of each plan over the episodes of ``seeds``.

    Plans of similar length share a batch of the batched env (``BATCH_ROWS`` rows, one per
    plan and episode), so the rows of a batch end at about the same step.
    """
    import gymnasium as gym

    from agents.openloop import play_rows
    from sonar_env.envs import ENV_IDS, register_envs

    register_envs()
    e = len(seeds)
    per = max(1, BATCH_ROWS // e)
    order = sorted(range(len(plans)), key=lambda i: len(plans[i]))
    rows = per * e if len(plans) > 1 else e
    venv = gym.make_vec(
        ENV_IDS[version],
        num_envs=rows,
        vectorization_mode="vector_entry_point",
        task=task,
        split=split,
        odometry=odometry,
    )
    scores: list[tuple[float, float]] = [(0.0, 0.0)] * len(plans)
    try:
        for b in range(0, len(order), per):
            chunk = order[b : b + per]
            batch = [plans[i] for i in chunk]
            while len(batch) * e < rows:  # pad the last batch
                batch.append(batch[-1])
            # The batched env takes one seed per row (Gymnasium's VectorEnv types an int).
            venv.reset(seed=[int(s) for _ in batch for s in seeds])  # type: ignore[arg-type]
            exact, res, sh = play_rows(venv, [p for p in batch for _ in seeds])
            for j, i in enumerate(chunk):
                rs = slice(j * e, (j + 1) * e)
                scores[i] = (float(exact[rs].mean()), float(res[rs].sum() / max(sh[rs].sum(), 1)))
    finally:
        venv.close()
    return scores


def task_check(
    task: str,
    split: str = "test",
    version: str = "v2",
    odometry: str = "default",
    episodes: int = 60,
    seed: int = 9001,
    plans: int = 120,
    search_episodes: int = 16,
) -> dict[str, Any]:
    """Play the expert and the open-loop search on a task; the gate's numbers (JSON-ready).

    Raises:
        ValueError: On an unknown version, task, split or odometry setting, or counts below 1.
    """
    from sonar_env.envs import ENV_IDS
    from sonar_env.tasks import get_task

    if version not in ("v1", "v2"):
        raise ValueError(
            f"--env must be v1 or v2 for task-check (v0 has no tasks), got {version!r}"
        )
    if odometry not in ("default", "none", "hard"):
        raise ValueError(f"--odometry must be default, none or hard, got {odometry!r}")
    if episodes < 1 or plans < 1 or search_episodes < 1:
        raise ValueError("--episodes, --plans and --search-episodes must be at least 1")
    config = get_task(task, split, version)
    started = time.time()
    scored = episode_seeds(seed, episodes)
    search = [s for s in episode_seeds(seed + 7919, search_episodes) if s not in set(scored)]
    out: dict[str, Any] = {
        "env": ENV_IDS[version],
        "task": task,
        "split": split,
        "odometry": odometry,
        "episodes": episodes,
        "seed": seed,
    }
    out.update(play_expert(task, split, version, odometry, scored))
    rng = np.random.default_rng([seed, 0x0BE2])
    candidates = candidate_plans(task, version, config.max_steps, plans, rng)
    found = score_plans(candidates, task, split, version, odometry, search)
    best = max(range(len(candidates)), key=lambda i: found[i])
    rate, shadowed = score_plans([candidates[best]], task, split, version, odometry, scored)[0]
    from sonar_env.robot import Command

    out.update(
        openloop_best_exact_map_rate=rate,
        openloop_best_shadowed_resolved_rate=shadowed,
        openloop_best_search_exact_map_rate=found[best][0],
        openloop_best_plan=[Command(a).name for a in candidates[best]],
        openloop_plans_searched=len(candidates),
        openloop_search_episodes=len(search),
    )
    out["gates"] = gates(out)
    out["passed"] = all(g["pass"] for g in out["gates"].values())
    out["wall_seconds"] = round(time.time() - started, 1)
    return out


def gates(out: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The gates that apply to a run: the expert's threshold depends on its odometry."""
    g: dict[str, dict[str, Any]] = {}
    expert = {"none": EXPERT_EXACT_NOISE_FREE, "default": EXPERT_EXACT_SPLIT_NOISE}
    if out["odometry"] in expert:
        need = expert[out["odometry"]]
        v = out["expert_exact_map_rate"]
        g["expert_exact_map_rate"] = {"value": v, "min": need, "pass": v >= need}
    v = out["openloop_best_exact_map_rate"]
    g["openloop_best_exact_map_rate"] = {
        "value": v,
        "max": OPENLOOP_EXACT_MAX,
        "pass": v <= OPENLOOP_EXACT_MAX,
    }
    need = BUDGET_FACTOR * out["expert_moves_mean"]
    g["max_steps"] = {"value": out["max_steps"], "min": need, "pass": out["max_steps"] >= need}
    return g


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env task-check`."""
    from sonar_env.envs import NEWEST, VERSIONS

    parser.add_argument(
        "--env", choices=sorted(VERSIONS), default=NEWEST, help="env version (default: %(default)s)"
    )
    parser.add_argument("--task", required=True, help="cluster, multi or room (required)")
    parser.add_argument(
        "--split", choices=("train", "test"), default="test", help="(default: %(default)s)"
    )
    parser.add_argument(
        "--odometry",
        choices=("default", "none", "hard"),
        default="default",
        help="the split's own odometry noise, none, or v1's 1 cm / 2 deg (default: %(default)s)",
    )
    parser.add_argument(
        "--episodes", type=int, default=60, help="scored episodes (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=9001, help="scene seed (default: %(default)s)")
    parser.add_argument(
        "--plans", type=int, default=120, help="open-loop plans searched (default: %(default)s)"
    )
    parser.add_argument(
        "--search-episodes",
        type=int,
        default=16,
        help="episodes the open-loop plans are searched on (default: %(default)s)",
    )
    parser.add_argument("--json", type=Path, required=True, help="where to write the results")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a gate fails")


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env task-check`."""
    from sonar_env.blas import single_thread_blas

    single_thread_blas()
    out = task_check(
        args.task,
        args.split,
        args.env,
        args.odometry,
        args.episodes,
        args.seed,
        args.plans,
        args.search_episodes,
    )
    out["command"] = " ".join(["sonar-env", *sys.argv[1:]]) if sys.argv else None
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    for name, g in out["gates"].items():
        bound = f">= {g['min']:.2f}" if "min" in g else f"<= {g['max']:.2f}"
        print(f"{'ok  ' if g['pass'] else 'FAIL'} {name} {g['value']:.3f} {bound}")
    print(
        f"{out['env']} {args.task}/{args.split} odometry={args.odometry}: expert "
        f"{out['expert_exact_map_rate']:.3f} exact, {out['expert_moves_mean']:.1f} moves, never in "
        f"view {out['never_in_view_rate']:.3f}; best of {out['openloop_plans_searched']} plans "
        f"{out['openloop_best_exact_map_rate']:.3f} ({out['wall_seconds']} s); {args.json}"
    )
    return 1 if args.strict and not out["passed"] else 0
