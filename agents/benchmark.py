"""The benchmark: every task's test split against every policy, with confidence intervals.

`sonar-env benchmark [--env v1|v2] [--tasks cluster,multi,room] [--policies ...]
[--episodes N] [--seed S] --json P [--out DIR] [--ray ADDR]`

``--env`` picks the version (v2, the default, or v1; v0 has ``sonar-env evaluate --env
v0``): the same env class with that version's task table; the JSON names it (``env``).

Every policy plays the same episodes (one list of reset seeds per task, drawn from ``S`` by
:func:`agents.seeding.episode_seeds`), so the comparison is paired. Writes JSON
``results[task][policy]`` (:func:`summarise`), ``DIR/leaderboard.md`` and the figures
``DIR/rates.png`` (exact-map and shadowed-resolved rates with 95% bootstrap CIs),
``DIR/exact_vs_moves.png`` and ``DIR/strip_<task>.png`` (one episode per task). With
``--ray ADDR`` the (task, policy, seed chunk) jobs run as Ray tasks; the JSON is the same.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.rollouts import (
    Episode,
    odometry_kwargs,
    run_episodes,
    summarise,
)
from agents.seeding import episode_seeds
from sonar_env.blas import single_thread_blas
from sonar_env.progress import add_progress_argument, progress_bar

TASK_NAMES = ("cluster", "multi", "room")
DEFAULT_POLICIES = ("static", "random", "heuristic", "nbv", "openloop", "ppo")
#: Episodes per Ray task: large enough that building the env (about a second) is amortised.
CHUNK = 25


def _chunks(seeds: list[int], size: int) -> list[list[int]]:
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def run_jobs(
    jobs: list[tuple[str, str, list[int]]],
    env_kwargs: dict[str, Any],
    ray_address: str | None,
    version: str = "v1",
    trusted: bool = False,
    progress: bool = False,
) -> list[list[Episode]]:
    """Run (task, policy, seeds) jobs here, or as Ray tasks on the cluster at ``ray_address``.

    ``trusted`` allows stable-baselines3 ``.zip`` policies (``--trust-policy``);
    ``progress``: here, a bar of episodes on stderr when it is a terminal.
    """
    if ray_address is None:
        bar = progress_bar(
            total=sum(len(s) for _, _, s in jobs), desc="benchmark", enabled=progress
        )
        done = []
        for t, p, s in jobs:
            done.append(
                run_episodes(p, t, s, env_kwargs=env_kwargs, version=version, trusted=trusted)
            )
            bar.update(len(s))
        bar.close()
        return done
    from agents.distributed import ray_map

    return ray_map(jobs, env_kwargs, ray_address, version=version, trusted=trusted)


def benchmark(
    tasks: list[str],
    policies: list[str],
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    ray_address: str | None = None,
    version: str = "v1",
    trusted: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the benchmark on SonarMapping ``version``; the JSON-ready ``results[task][policy]``.

    A policy is a name :func:`agents.policies.load_policy` knows, ``expert``, a policy file
    or a user's ``module:function`` (its row is keyed by that text).

    Args:
        tasks: Task names of ``version``'s table.
        policies: Policy names, policy files or ``module:function`` specs (``expert``: the
            privileged ceiling).
        episodes: Test episodes per task and policy.
        seed: Scene seed.
        env_kwargs: More keywords of the env.
        ray_address: A Ray cluster to run on, or None.
        version: "v1" or "v2".
        trusted: Allow stable-baselines3 ``.zip`` policies (``--trust-policy``).
        progress: Draw a progress bar on stderr when it is a terminal.

    Raises:
        ValueError: On an unknown version, task or policy, or fewer than one episode.
    """
    from agents.policies import POLICY_NAMES, is_plugin
    from sonar_env.tasks import TASK_TABLES

    if version not in TASK_TABLES:
        raise ValueError(
            f"--env must be one of {', '.join(sorted(TASK_TABLES))} for the benchmark, got "
            f"{version!r} (v0: sonar-env evaluate --env v0)"
        )
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    table = TASK_TABLES[version]
    unknown = [t for t in tasks if t not in table]
    if unknown:
        raise ValueError(f"--tasks: unknown {unknown}; known: {', '.join(sorted(table))}")
    known = (*POLICY_NAMES, "expert")
    files = (".zip", ".policy.json", ".safetensors")
    bad = [p for p in policies if p not in known and not p.endswith(files) and not is_plugin(p)]
    if bad:
        raise ValueError(
            f"--policies: unknown {bad}; known: {', '.join(known)}, a policy file "
            f"({', '.join(files)}) or module:function"
        )
    if not trusted and any(p.endswith(".zip") for p in policies):
        from agents.policy_files import untrusted_zip_error

        raise untrusted_zip_error(Path(next(p for p in policies if p.endswith(".zip"))))
    kwargs = env_kwargs or {}
    seeds = {t: episode_seeds(seed + i, episodes) for i, t in enumerate(TASK_NAMES) if t in tasks}
    for t in tasks:
        seeds.setdefault(t, episode_seeds(seed + 1000, episodes))
    jobs = [(t, p, c) for t in tasks for p in policies for c in _chunks(seeds[t], CHUNK)]
    started = time.time()
    done = run_jobs(jobs, kwargs, ray_address, version=version, trusted=trusted, progress=progress)
    per: dict[str, dict[str, list[Episode]]] = {t: {p: [] for p in policies} for t in tasks}
    for (t, p, _), eps in zip(jobs, done, strict=True):
        per[t][p].extend(eps)
    results = {t: {p: summarise(per[t][p], seed) for p in policies} for t in tasks}
    from sonar_env.envs import env_id

    return {
        "env": env_id(version),
        "results": results,
        "tasks": tasks,
        "policies": policies,
        "episodes": episodes,
        "seed": seed,
        "split": "test",
        "env_kwargs": {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()},
        "ray_address": ray_address,
        "wall_seconds": round(time.time() - started, 1),
        "per_episode": {t: {p: [asdict(e) for e in per[t][p]] for p in policies} for t in tasks},
    }


# ---------------------------------------------------------------------- reporting
def leaderboard(out: dict[str, Any]) -> str:
    """The Markdown leaderboard: one table per task, policies by exact-map rate."""
    lines = [
        f"Test splits, {out['episodes']} episodes per task and policy (seed {out['seed']}); "
        "95% bootstrap CIs.",
        "",
    ]
    for task, rows in out["results"].items():
        lines += [
            f"**{task}**",
            "",
            "| policy | exact map | 95% CI | shadowed resolved | F1 | FP/episode | moves "
            "| path (m) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, r in sorted(rows.items(), key=lambda kv: -kv[1]["exact_map_rate"]):
            lo, hi = r["exact_map_ci"]
            label = "expert (privileged: the ceiling)" if name == "expert" else name
            lines.append(
                f"| {label} | {r['exact_map_rate']:.3f} | [{lo:.3f}, {hi:.3f}] | "
                f"{r['shadowed_resolved_rate']:.3f} | {r['f1']:.3f} | {r['fp_per_episode']:.2f} | "
                f"{r['moves_mean']:.2f} | {r['path_length_mean']:.2f} |"
            )
        lines.append("")
    return "\n".join(lines)


def plot_rates(out: dict[str, Any], path: Path) -> None:
    """Exact-map and shadowed-resolved rates per task and policy, with 95% CIs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(out["results"])
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        rows = out["results"][task]
        names = list(rows)
        x = np.arange(len(names))
        for j, (key, ci, label) in enumerate(
            (
                ("exact_map_rate", "exact_map_ci", "exact map"),
                ("shadowed_resolved_rate", "shadowed_resolved_ci", "shadowed resolved"),
            )
        ):
            v = np.array([rows[n][key] for n in names])
            lo = np.array([rows[n][ci][0] for n in names])
            hi = np.array([rows[n][ci][1] for n in names])
            err = np.clip(np.stack([v - lo, hi - v]), 0, None)
            ax.bar(x + (j - 0.5) * 0.38, v, 0.38, yerr=err, capsize=3, label=label)
        ax.set_xticks(x, names, rotation=35, ha="right")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{task} (test split)")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("rate (95% bootstrap CI)")
    axes[0][0].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_exact_vs_moves(out: dict[str, Any], path: Path) -> None:
    """Exact-map rate against mean moves, one marker per policy, one colour per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.2, 4.2))
    markers = "osD^vP*X"
    for ti, (task, rows) in enumerate(out["results"].items()):
        for pi, (name, r) in enumerate(rows.items()):
            lo, hi = r["exact_map_ci"]
            ax.errorbar(
                r["moves_mean"],
                r["exact_map_rate"],
                yerr=[[max(r["exact_map_rate"] - lo, 0)], [max(hi - r["exact_map_rate"], 0)]],
                fmt=markers[pi % len(markers)],
                color=f"C{ti}",
                capsize=2,
                label=f"{task}: {name}",
            )
    ax.set_xlabel("moves per episode (mean)")
    ax.set_ylabel("exact-map rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("exact maps against cost (test splits)")
    ax.legend(fontsize=6, ncol=2, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_strip(
    task: str,
    policy: str,
    seed: int,
    path: Path,
    frames: int = 6,
    trusted: bool = False,
    env_id: str | None = None,
) -> None:
    """One test episode of ``policy`` on ``task``: the map after each step (up to ``frames``).

    ``trusted`` allows a stable-baselines3 ``.zip`` policy (``--trust-policy``); ``env_id``:
    the registered env to play (default: v1's).
    """
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.policies import load_policy
    from sonar_env.envs import ENV_ID_V1
    from sonar_env.envs.rendering import draw_axes
    from sonar_env.robot import Command

    version = (env_id or ENV_ID_V1).rsplit("-", 1)[-1]  # "sonar_env/SonarMapping-v2" -> "v2"
    pol = load_policy(policy, task=task, trusted=trusted, version=version)
    env = gym.make(env_id or ENV_ID_V1, task=task, split="test")
    obs, info = env.reset(seed=seed)
    u: Any = env.unwrapped
    shots: list[tuple[str, Any]] = []
    # A cluster task's world is mostly empty floor: show the poles and the start, 1 m wide.
    pts = np.vstack([u.scene.centers, [[u.pose.x, u.pose.y]]])
    cx, cy = pts.mean(axis=0)
    half = max(0.5, float(np.abs(pts - [cx, cy]).max()) + 0.25)
    view = (cx - half, cy - half, cx + half, cy + half)

    def snap(title: str) -> None:
        fig = plt.figure(figsize=(3.2, 3.2))
        ax = fig.add_subplot()
        draw_axes(ax, u, title, view=view)
        fig.canvas.draw()
        canvas: Any = fig.canvas  # Agg: has buffer_rgba
        shots.append((title, np.asarray(canvas.buffer_rgba())[..., :3].copy()))
        plt.close(fig)

    snap("reset")
    start, t = True, 0
    while True:
        a, _ = pol.predict(obs, episode_start=np.array([start]), deterministic=True)
        start, t = False, t + 1
        action = int(np.asarray(a).item())
        obs, _, term, trunc, info = env.step(action)
        snap(f"{t}: {Command(action).name}")
        if term or trunc:
            break
    env.close()
    if len(shots) > frames:
        keep = np.linspace(0, len(shots) - 1, frames).round().astype(int)
        shots = [shots[i] for i in keep]
    fig, axes = plt.subplots(1, len(shots), figsize=(3.0 * len(shots), 3.3))
    for ax, (_title, img) in zip(np.atleast_1d(axes), shots, strict=True):
        ax.imshow(img)
        ax.set_axis_off()
    fig.suptitle(
        f"{task}/test, {policy}, seed {seed}: exact map {bool(info['exact_map'])}, "
        f"{info['poles_resolved']}/{info['n_poles']} poles, {info['moves']} moves",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_learning_curves(out: dict[str, Any], path: Path) -> bool:
    """The shipped PPOs' training curves (exact maps, train split) with the baselines' lines.

    Reads ``agents/policies/ppo_<task>.curve.json``; the horizontal lines are the
    benchmark's test-split exact-map rates of the other policies. False if no curve exists.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    from agents.policies import POLICY_DIR

    tasks = [t for t in out["results"] if (POLICY_DIR / f"ppo_{t}.curve.json").exists()]
    if not tasks:
        return False
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.0 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        points = json.loads((POLICY_DIR / f"ppo_{task}.curve.json").read_text())
        t = [p["timesteps"] for p in points]
        ax.plot(t, [p["exact_map_rate"] for p in points], color="k", label="PPO (train episodes)")
        second = [p["timesteps"] for p in points if p.get("stage", 1) > 1]
        if second:  # a model trained in stages: where the last one (other settings) began
            ax.axvline(second[0], color="0.5", lw=0.8, ls=":", label="last stage starts")
        for i, (name, r) in enumerate(out["results"][task].items()):
            if name.startswith("ppo"):
                continue
            ax.axhline(r["exact_map_rate"], color=f"C{i}", ls="--", lw=1, label=f"{name} (test)")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:.0f}k"))
        ax.set_xlabel("PPO timesteps (after behaviour cloning)")
        ax.set_ylabel("exact-map rate")
        ax.set_ylim(0, 1)
        ax.set_title(task)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_report(
    out: dict[str, Any], directory: Path, strips: bool = True, trusted: bool = False
) -> list[Path]:
    """Leaderboard and figures into ``directory``; the paths written.

    ``trusted`` allows stable-baselines3 ``.zip`` policies in the strips (``--trust-policy``).
    """
    directory.mkdir(parents=True, exist_ok=True)
    written = [
        directory / "leaderboard.md",
        directory / "rates.png",
        directory / "exact_vs_moves.png",
    ]
    written[0].write_text(leaderboard(out))
    plot_rates(out, written[1])
    plot_exact_vs_moves(out, written[2])
    if plot_learning_curves(out, directory / "learning_curves.png"):
        written.append(directory / "learning_curves.png")
    if strips:
        for task, rows in out["results"].items():
            # The best policy's first test episode that ends in an exact map (what solving
            # the task looks like), else its first; the title says which.
            # (The privileged expert is a reference, not a policy a user can load.)
            playable = [p for p in rows if p != "expert"]
            if not playable:
                continue
            best = max(playable, key=lambda p: rows[p]["exact_map_rate"])
            eps = out["per_episode"][task][best]
            seed = next((e["seed"] for e in eps if e["exact_map"]), eps[0]["seed"])
            path = directory / f"strip_{task}.png"
            plot_strip(task, best, seed, path, trusted=trusted, env_id=out.get("env"))
            written.append(path)
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env benchmark`."""
    from agents.evaluate import add_odometry_argument
    from sonar_env.envs import NEWEST, VERSIONS

    parser.add_argument(
        "--env",
        choices=sorted(VERSIONS),
        default=NEWEST,
        help="the SonarMapping version: its task table and its expert (default: %(default)s)",
    )
    parser.add_argument(
        "--tasks", default=",".join(TASK_NAMES), help="comma-separated tasks (default: %(default)s)"
    )
    parser.add_argument(
        "--policies",
        default=",".join(DEFAULT_POLICIES),
        help="comma-separated policies, .zip paths or module:function (a function of the "
        "task that returns an object with SB3's predict); `expert` adds the privileged "
        "ceiling (default: %(default)s)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=300,
        help="test episodes per task and policy (default: %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=4242, help="scene seed (default: %(default)s)")
    parser.add_argument(
        "--json", type=Path, required=True, help="where to write the results (required)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="directory for the leaderboard and figures (default: beside --json, benchmark/)",
    )
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDR",
        help="run on the Ray cluster at ADDR ('auto', 'ray://host:10001', or 'local' for a "
        "Ray of this machine on 127.0.0.1 only, with token authentication; a cluster you name "
        "should use RAY_AUTH_MODE=token, see docs/agents.md) (default: no Ray, this process)",
    )
    parser.add_argument(
        "--no-strips", action="store_true", help="skip the episode strips (default: drawn)"
    )
    from agents.policy_files import add_trust_argument

    add_trust_argument(parser)
    add_odometry_argument(parser)
    add_progress_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env benchmark`."""
    single_thread_blas()
    tasks = [t for t in args.tasks.split(",") if t]
    policies = [p for p in args.policies.split(",") if p]
    out = benchmark(
        tasks,
        policies,
        args.episodes,
        args.seed,
        odometry_kwargs(args.odometry, args.env),
        ray_address=args.ray,
        version=args.env,
        trusted=args.trust_policy,
        progress=not args.no_progress,
    )
    out["odometry"] = args.odometry
    out["command"] = " ".join(["sonar-env", *sys.argv[1:]]) if sys.argv else None
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    directory = args.out or args.json.parent / "benchmark"
    write_report(out, directory, strips=not args.no_strips, trusted=args.trust_policy)
    print(leaderboard(out))
    print(f"results in {args.json}; leaderboard and figures in {directory}/")
    return 0
