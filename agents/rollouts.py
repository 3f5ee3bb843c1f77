"""Playing a v1 policy for one episode per seed, and the benchmark's metrics over episodes.

Shared by `sonar-env benchmark`, `sonar-env evaluate --env v1` and the Ray workers
(:mod:`agents.distributed`), which is why it is a module of its own.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.deprecation import deprecated_aliases
from sonar_env.progress import progress_bar


@dataclass
class Episode:
    """One v1 episode's end state (from the last step's info) and its cost."""

    seed: int
    n_poles: int
    poles_resolved: int
    shadowed_at_start: int
    shadowed_resolved: int
    false_positives: int
    exact_map: bool
    moves: int
    path_length: float
    steps: int
    reward: float
    actions: list[int] = field(default_factory=list)

    @classmethod
    def from_info(
        cls, seed: int, info: dict[str, Any], reward: float, actions: list[int]
    ) -> Episode:
        """The episode ending with ``info`` (the last step's), its return and its actions."""
        return cls(
            int(seed),
            int(info["n_poles"]),
            int(info["poles_resolved"]),
            int(info["shadowed_at_start"]),
            int(info["shadowed_resolved"]),
            int(info["false_positives"]),
            bool(info["exact_map"]),
            int(info["moves"]),
            float(info["path_length"]),
            len(actions),
            reward,
            actions,
        )

    @property
    def truncated(self) -> bool:
        """Whether the step limit ended the episode: its last action is not STOP.

        SonarMapping terminates on STOP only, so any other end is the limit. A property, not
        a field: ``per_episode`` keeps the keys that the seeded references compare.
        """
        return bool(self.actions) and self.actions[-1] != 0  # 0: Command.STOP


#: ``--odometry``'s modes. v2's env takes ``odometry=`` itself; for an env without that
#: keyword (v1) they stand in as fixed odometry noise per move (metres, degrees):
#: ``none`` exact, ``hard`` the 1 cm / 2 deg of the pose-noise target.
ODOMETRY = ("default", "none", "hard")
V1_ODOMETRY_POSE_NOISE = {"none": (0.0, 0.0), "hard": (0.01, 2.0)}


def odometry_kwargs(mode: str, version: str) -> dict[str, Any]:
    """The env keywords of ``--odometry mode`` for SonarMapping ``version``.

    ``default`` adds nothing (the split's own odometry, v1's episodes unchanged). An env
    whose constructor takes ``odometry`` gets it as is; one that does not (v1) gets
    :data:`V1_ODOMETRY_POSE_NOISE`'s ``pose_noise`` instead.

    Raises:
        ValueError: On an unknown mode.
    """
    if mode not in ODOMETRY:
        raise ValueError(f"--odometry must be one of {', '.join(ODOMETRY)}, got {mode!r}")
    if mode == "default":
        return {}
    import inspect

    import gymnasium as gym

    from sonar_env.envs import env_id, register_envs

    register_envs()
    entry = gym.spec(env_id(version)).entry_point
    creator: Any = (
        gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
    )
    if creator is not None and "odometry" in inspect.signature(creator).parameters:
        return {"odometry": mode}
    return {"pose_noise": V1_ODOMETRY_POSE_NOISE[mode]}


def backend_kwargs(spec: str) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``--backend``'s env keywords and reset options: ``sim``, or ``replay:RUN.h5``.

    Raises:
        ValueError: On any other text.
    """
    if spec.startswith("replay:"):
        from sonar_env.envs.replay import replay_env_kwargs

        return replay_env_kwargs(spec[len("replay:") :])
    if spec != "sim":
        raise ValueError(f"--backend must be 'sim' or 'replay:RUN.h5', got {spec!r}")
    return {}, None


def parse_pose_noise(text: str | None) -> tuple[float, float] | None:
    """``"METRES,DEGREES"`` as a tuple (None stays None).

    Raises:
        ValueError: If the text is not two non-negative numbers.
    """
    if text is None:
        return None
    try:
        m, d = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(
            f"--pose-noise must be METRES,DEGREES such as 0.01,2; got {text!r}"
        ) from None
    if m < 0 or d < 0:
        raise ValueError(f"--pose-noise values must be >= 0, got {text!r}")
    return (m, d)


def run_episodes(
    policy: str,
    task: str,
    seeds: list[int],
    split: str = "test",
    env_kwargs: dict[str, Any] | None = None,
    reset_options: dict[str, Any] | None = None,
    version: str = "v1",
    trusted: bool = False,
    progress: bool = False,
) -> list[Episode]:
    """Play ``policy`` on ``task``'s ``split`` for one episode per reset seed.

    ``reset_options`` go to every ``reset`` (a replay's recorded start pose); ``version``
    is the SonarMapping version (v1 or later); ``trusted`` allows a stable-baselines3
    ``.zip`` policy (``--trust-policy``: it is unpickled); ``progress`` draws a bar of
    episodes on stderr when it is a terminal.
    """
    import gymnasium as gym

    from agents.policies import load_policy
    from sonar_env.backends.simulated import SimulatedBackend
    from sonar_env.envs import env_id, register_envs

    register_envs()
    if version == "v0":
        raise ValueError("SonarMapping-v0 has its own evaluation: run it with --env v0 alone")
    env = gym.make(env_id(version), task=task, split=split, **(env_kwargs or {}))
    expert = None
    if policy == "expert":
        # The privileged ceiling: it plans from the simulator's ground truth (v1: the
        # published v1 expert; v2 and later: the planner).
        from agents.expert import make_expert

        if not isinstance(getattr(env.unwrapped, "backend", None), SimulatedBackend):
            env.close()
            raise ValueError(
                "--policy expert reads the simulator's ground truth: it runs on the simulator "
                "only (use --backend sim)"
            )
        expert = make_expert(version)
    else:
        pol = load_policy(policy, task=task, trusted=trusted, version=version)
        if hasattr(pol, "policy") or hasattr(pol, "features_extractor"):
            # an SB3 model or policy: one small forward pass per step
            import torch

            torch.set_num_threads(1)  # more threads only spin against the env on 2 cores
    out = []
    try:
        for s in progress_bar(seeds, desc=f"{task}: {policy}", enabled=progress):
            obs, info = env.reset(seed=int(s), options=reset_options)
            start, total, actions = True, 0.0, []
            while True:
                if expert is not None:
                    action = expert.act(env.unwrapped)
                else:
                    a, _ = pol.predict(obs, episode_start=np.array([start]), deterministic=True)
                    action = int(np.asarray(a).item())
                start = False
                actions.append(action)
                obs, r, term, trunc, info = env.step(action)
                total += float(r)
                if term or trunc:
                    break
            out.append(Episode.from_info(s, info, total, actions))
    finally:
        env.close()
    return out


def bootstrap_ci(values: list[float], seed: int = 0) -> list[float]:
    """95% bootstrap CI of the mean (scipy.stats.bootstrap, BCa; percentile when BCa fails)."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float)
    if len(x) < 2 or np.all(x == x[0]):
        v = float(x.mean()) if len(x) else float("nan")
        return [v, v]
    rng = np.random.default_rng(seed)
    for method in ("BCa", "percentile"):
        res = bootstrap(
            (x,), np.mean, confidence_level=0.95, n_resamples=2000, method=method, rng=rng
        )
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(lo) and np.isfinite(hi):
            return [lo, hi]
    return [float("nan"), float("nan")]


def ratio_ci(num: list[float], den: list[float], seed: int = 0) -> list[float]:
    """95% bootstrap CI of sum(num) / sum(den) over episodes (resampled in pairs).

    The pooled rate the benchmark reports (shadowed poles resolved over shadowed poles);
    a CI of the per-episode ratios' mean would not bracket it.
    """
    from scipy.stats import bootstrap

    n, d = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if len(n) < 2 or d.sum() == 0:
        v = float(n.sum() / d.sum()) if d.sum() else float("nan")
        return [v, v]
    if np.all(n * d.sum() == d * n.sum()):  # every episode at the pooled rate: no spread
        v = float(n.sum() / d.sum())
        return [v, v]

    def pooled(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.asarray(a.sum(axis=axis) / np.maximum(b.sum(axis=axis), 1e-12))

    rng = np.random.default_rng(seed)
    for method in ("BCa", "percentile"):
        res = bootstrap(
            (n, d),
            pooled,
            paired=True,
            vectorized=True,
            confidence_level=0.95,
            n_resamples=2000,
            method=method,
            rng=rng,
        )
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(lo) and np.isfinite(hi):
            return [lo, hi]
    return [float("nan"), float("nan")]


def summarise(episodes: list[Episode], seed: int = 0) -> dict[str, Any]:
    """The benchmark's metrics over episodes.

    ``f1`` is pole-level, micro-averaged over episodes: TP matched poles, FN unmatched
    poles, FP unmatched blobs (one-to-one matching). Rates are over poles shadowed from
    the start pose (``shadowed_resolved_rate``) and over episodes (``exact_map_rate``,
    ``truncated_rate``: episodes the step limit ended instead of STOP).
    """
    n = len(episodes)
    tp = sum(e.poles_resolved for e in episodes)
    fn = sum(e.n_poles - e.poles_resolved for e in episodes)
    fp = sum(e.false_positives for e in episodes)
    shadowed = sum(e.shadowed_at_start for e in episodes)
    exact = [float(e.exact_map) for e in episodes]
    nan = float("nan")
    return {
        "episodes": n,
        "shadowed_resolved_rate": sum(e.shadowed_resolved for e in episodes) / shadowed
        if shadowed
        else nan,
        "shadowed_resolved_ci": ratio_ci(
            [e.shadowed_resolved for e in episodes], [e.shadowed_at_start for e in episodes], seed
        ),
        "resolved_rate": tp / (tp + fn) if tp + fn else nan,
        "exact_map_rate": float(np.mean(exact)) if n else nan,
        "exact_map_ci": bootstrap_ci(exact, seed),
        "f1": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else nan,
        "fp_per_episode": fp / n if n else nan,
        "moves_mean": float(np.mean([e.moves for e in episodes])) if n else nan,
        "path_length_mean": float(np.mean([e.path_length for e in episodes])) if n else nan,
        "steps_mean": float(np.mean([e.steps for e in episodes])) if n else nan,
        "truncated_rate": float(np.mean([e.truncated for e in episodes])) if n else nan,
        "reward_mean": float(np.mean([e.reward for e in episodes])) if n else nan,
        "shadowed_at_start": shadowed,
    }


#: The summary keys `sonar-env evaluate` prints, v0 and v1 alike (those it has).
PRINTED = (
    "episodes",
    "shadowed_resolved_rate",
    "exact_map_rate",
    "f1",
    "fp_per_episode",
    "moves_mean",
    "truncated_rate",
)


def summary_line(out: dict[str, Any]) -> str:
    """An evaluation's summary on one line, each rate with its 95% interval beside it.

    ``exact_map_rate=0.450 [0.250, 0.650]``: the interval is the summary's ``<name>_ci``
    (``exact_map_ci`` of ``exact_map_rate``), where it has one.
    """
    parts = []
    for k in PRINTED:
        if k not in out:
            continue
        v = out[k]
        text = f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
        ci = out.get(k.removesuffix("_rate") + "_ci")
        if k.endswith("_rate") and isinstance(ci, (list, tuple)) and len(ci) == 2:
            text += f" [{ci[0]:.3f}, {ci[1]:.3f}]"
        parts.append(text)
    return "  ".join(parts)


def report(out: dict[str, Any], json_path: Path | None) -> None:
    """Print an evaluation's summary on one line and write its JSON, if asked."""
    print(summary_line(out))
    if json_path:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(out, indent=2))


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(
    __name__,
    {"Episode": "Episode", "run_episodes": "run_episodes", "summarise": "summarise"},
)
