"""Compare policies on held-out scenes; write a table and plots.

`sonar-env compare --policies static,heuristic,ppo --episodes N --seed S --out DIR`

Writes ``DIR/comparison.json``, ``DIR/comparison.md`` (the table), ``DIR/policies.png``
(per-policy bars), ``DIR/learning_curve.png`` (from a training run's evaluations, if given)
and ``DIR/episode.png`` (a strip of one episode's maps under the first learned policy).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.v0.baselines import BASELINES
from agents.v0.evaluate import evaluate, make_policy
from sonar_env.blas import single_thread_blas

COLUMNS = ["shadowed_resolved_rate", "exact_map_rate", "f1", "fp_per_episode", "moves_mean"]


def table(results: dict[str, dict[str, Any]]) -> str:
    """A Markdown table of the headline metrics, one row per policy."""
    lines = ["| policy | " + " | ".join(COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(f"{r[c]:.3f}" for c in COLUMNS) + " |")
    return "\n".join(lines)


def plot_bars(results: dict[str, dict[str, Any]], path: Path) -> None:
    """Per-policy bars of the rate metrics and the mean number of moves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 1]})
    rates = ["shadowed_resolved_rate", "exact_map_rate", "f1"]
    x = np.arange(len(names))
    for i, key in enumerate(rates):
        axes[0].bar(
            x + (i - 1) * 0.27, [results[n][key] for n in names], 0.27, label=key.replace("_", " ")
        )
    axes[0].set_xticks(x, names)
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[0].set_title("mapping under occlusion (held-out scenes)")
    axes[1].bar(x, [results[n]["moves_mean"] for n in names], color="grey")
    axes[1].set_xticks(x, names, rotation=45, ha="right")
    axes[1].set_title("moves per episode")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_learning_curve(run_dir: Path, path: Path) -> bool:
    """Mean held-out episode reward against timesteps, from SB3's ``eval/evaluations.npz``."""
    f = run_dir / "eval" / "evaluations.npz"
    if not f.exists():
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.load(f)
    t, r = d["timesteps"], d["results"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, r.mean(axis=1), marker="o")
    ax.fill_between(t, r.mean(axis=1) - r.std(axis=1), r.mean(axis=1) + r.std(axis=1), alpha=0.25)
    ax.set_xlabel("timesteps")
    ax.set_ylabel("held-out episode reward")
    ax.set_title(f"learning curve ({run_dir.name})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def episode_strip(
    policy: str, seed: int, path: Path, max_frames: int = 6, trusted: bool = False
) -> None:
    """Frames of one held-out episode, side by side, with the action taken under each.

    ``trusted`` allows a stable-baselines3 ``.zip`` policy (``--trust-policy``).
    """
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from agents.seeding import episode_seeds
    from sonar_env.envs import ENV_ID, register_envs
    from sonar_env.robot import Action

    register_envs()
    env = gym.make(ENV_ID, render_mode="rgb_array")
    pol = make_policy(policy, trusted=trusted)
    ep_seed = episode_seeds(seed, 1)[0]
    obs, info = env.reset(seed=ep_seed)
    pol.reset(env.unwrapped, np.random.default_rng(ep_seed))  # type: ignore[arg-type]
    frames, labels, done = [env.render()], ["start"], False
    while not done:
        a = pol(obs)
        obs, _, term, trunc, info = env.step(a)
        done = term or trunc
        if a != Action.STOP:
            frames.append(env.render())
            labels.append(Action(a).name)
    env.close()
    if len(frames) > max_frames:
        keep = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
        frames, labels = [frames[i] for i in keep], [labels[i] for i in keep]
    fig, axes = plt.subplots(1, len(frames), figsize=(2.6 * len(frames), 2.9))
    for ax, fr, lab in zip(np.atleast_1d(axes), frames, labels, strict=True):
        ax.imshow(fr)
        ax.set_title(lab, fontsize=9)
        ax.set_axis_off()
    fig.suptitle(
        f"{policy}: resolved {info['resolved']}/{info['n_obstacles']} "
        f"(shadowed at start {info['shadowed_resolved']}/{info['shadowed_at_start']}), "
        f"false positives {info['false_positives']}",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def compare(
    policies: list[str],
    episodes: int,
    seed: int,
    out: Path,
    run_dir: Path | None = None,
    trusted: bool = False,
) -> dict[str, Any]:
    """Evaluate each policy, write the table and the plots, return the results.

    ``trusted`` allows stable-baselines3 ``.zip`` policies (``--trust-policy``).
    """
    if not policies:
        raise ValueError(
            "--policies is empty: name at least one (static, random, heuristic, nbv, ppo or a path)"
        )
    for p in policies:
        make_policy(p, trusted=trusted)  # fail on a bad name before hours of evaluation, not after
    out.mkdir(parents=True, exist_ok=True)
    results = {p: evaluate(p, episodes, seed, trusted=trusted) for p in policies}
    for r in results.values():
        r.pop("per_episode", None)
    (out / "comparison.json").write_text(json.dumps(results, indent=2))
    md = table(results)
    (out / "comparison.md").write_text(md + "\n")
    plot_bars(results, out / "policies.png")
    if run_dir is not None:
        plot_learning_curve(run_dir, out / "learning_curve.png")
    learned = [p for p in policies if p not in BASELINES]
    episode_strip(
        learned[0] if learned else policies[-1], seed, out / "episode.png", trusted=trusted
    )
    print(md)
    return results


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env compare --env v0`."""
    single_thread_blas()
    results = compare(
        [p.strip() for p in args.policies.split(",") if p.strip()],
        args.episodes,
        args.seed,
        args.out,
        args.run,
        trusted=args.trust_policy,
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0
