"""`sonar-env bench env`: environment steps per second, one env and vectorised, v0 and v1.

Random actions from a seeded action space; episodes that end are reset inside the timed
loop, so the numbers include scene generation and the first acquisition of each episode.
The newest version's train and test splits are timed in alternation (issue 25: their
ratio is the target, and the shared machine's speed drifts between measurements).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_ID, ENV_ID_V1, NEWEST, env_id, register_envs
from sonar_env.tasks import TASKS

#: Sub-envs of the split, SB3 and profile measurements (the issue's 64, one batch).
SPLIT_ENVS = 64


def _time(step: Any, seconds: float) -> float:
    """Calls of ``step`` per second over at least ``seconds`` (after a warm-up)."""
    for _ in range(20):
        step()
    n, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        for _ in range(50):
            step()
        n += 50
    return n / elapsed


def single_steps_per_s(seconds: float, seed: int = 0, env_id: str = ENV_ID, **kwargs: Any) -> float:
    """Steps per second of one ``gym.make`` env (wrappers included)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    def step() -> None:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()

    rate = _time(step, seconds)
    env.close()
    return rate


def vector_steps_per_s(
    mode: str, n_envs: int, seconds: float, seed: int = 0, env_id: str = ENV_ID, **kwargs: Any
) -> float:
    """Env steps per second (summed over sub-envs) of ``gym.make_vec``; vector envs autoreset.

    ``kwargs`` go to the env (``workers=W`` for the sharded batched env).
    """
    vec = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode=mode, **kwargs)
    vec.reset(seed=seed)
    vec.action_space.seed(seed)
    rate = _time(lambda: vec.step(vec.action_space.sample()), seconds) * n_envs
    vec.close()
    return rate


def sb3_steps_per_s(
    env_id: str, n_envs: int, seconds: float, seed: int = 0, dummy: bool = False, **kwargs: Any
) -> float:
    """Env steps per second (summed over sub-envs) of an SB3 ``VecEnv``, random actions.

    ``dummy=False``: :func:`agents.make_vec_env`, the SB3 adapter of the batched env
    (``kwargs`` may hold ``workers=W``); ``dummy=True``: SB3's ``DummyVecEnv`` of
    ``n_envs`` ``gym.make`` envs, what SB3 users get without the adapter. SB3 auto-resets
    inside the step, so resets are timed too.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.sb3.vec_env import make_vec_env

    if dummy:
        kwargs.pop("workers", None)
        vec: Any = DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n_envs)])
        vec.seed(seed)
    else:
        vec = make_vec_env(env_id, n_envs, seed=seed, **kwargs)
    vec.reset()
    space = gym.vector.utils.batch_space(vec.action_space, n_envs)
    space.seed(seed)
    rate = _time(lambda: vec.step(space.sample()), seconds) * n_envs
    vec.close()
    return rate


def alternating_steps_per_s(
    steps: dict[str, Callable[[], None]], seconds: float, chunk: int = 5
) -> dict[str, float]:
    """Calls per second of each of ``steps``, timed in turns of ``chunk`` calls.

    Each callable runs until it has been timed for ``seconds``; turns alternate, so a
    change of the machine's speed meanwhile falls on all of them alike and their ratios
    hold (a sequential measurement of one then the other does not).
    """
    for step in steps.values():
        for _ in range(3):
            step()
    spent = dict.fromkeys(steps, 0.0)
    calls = dict.fromkeys(steps, 0)
    while min(spent.values()) < seconds:
        for name, step in steps.items():
            t0 = time.perf_counter()
            for _ in range(chunk):
                step()
            spent[name] += time.perf_counter() - t0
            calls[name] += chunk
    return {name: calls[name] / spent[name] for name in steps}


def split_steps_per_s(
    seconds: float,
    n_envs: int = 64,
    version: str = NEWEST,
    tasks: tuple[str, ...] | None = None,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """Vector steps/s of each task's train and test split, in ``make_vec``'s default form.

    The two splits of a task are timed in alternation (:func:`alternating_steps_per_s`).

    Returns:
        ``{"train": {task: steps/s}, "test": {task: steps/s}}``.
    """
    out: dict[str, dict[str, float]] = {"train": {}, "test": {}}
    for task in tasks or tuple(sorted(TASKS)):
        envs = {
            split: gym.make_vec(
                env_id(version),
                num_envs=n_envs,
                vectorization_mode="vector_entry_point",
                task=task,
                split=split,
            )
            for split in ("train", "test")
        }
        for vec in envs.values():
            vec.reset(seed=seed)
            vec.action_space.seed(seed)
        rates = alternating_steps_per_s(
            {split: _stepper(vec) for split, vec in envs.items()}, seconds
        )
        for split, vec in envs.items():
            out[split][task] = rates[split] * n_envs
            vec.close()
    return out


def _stepper(vec: Any) -> Callable[[], None]:
    def step() -> None:
        vec.step(vec.action_space.sample())

    return step


def profile_top(
    steps: int = 40, n_envs: int = 64, version: str = NEWEST, task: str = "cluster", top: int = 5
) -> list[dict[str, Any]]:
    """The ``top`` functions by own time (cProfile tottime) of batched steps on the test split.

    Returns:
        Per function: ``function`` (``file:line(name)``), ``calls`` and ``share`` of the
        profiled time.
    """
    vec = gym.make_vec(
        env_id(version),
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        task=task,
        split="test",
    )
    vec.reset(seed=0)
    vec.action_space.seed(0)
    for _ in range(5):
        vec.step(vec.action_space.sample())
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(steps):
        vec.step(vec.action_space.sample())
    profile.disable()
    vec.close()
    stats: dict[Any, Any] = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    total = sum(row[2] for row in stats.values()) or 1.0
    rows = sorted(stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    return [
        {
            "function": f"{Path(file).name}:{line}({name})",
            "calls": int(row[1]),
            "share": row[2] / total,
        }
        for (file, line, name), row in rows
    ]


def ppo_steps_per_s(seconds: float, task: str = "cluster") -> dict[str, Any]:
    """Timesteps per second of ``sonar-env train`` (PPO on the SB3 adapter), env and updates.

    The checked-in config without its behaviour-cloning warm start, for a whole number of
    PPO rollouts (about ``seconds`` of work on this machine or more: two at least).

    Returns:
        ``ppo_steps_per_s`` and the run's ``ppo_timesteps`` and ``ppo_wall_seconds``.
    """
    from agents.train import load_config, train

    cfg = load_config(None)
    cfg.pop("bc", None)
    rollout = int(cfg["n_envs"]) * int(cfg["hyperparameters"]["n_steps"])
    timesteps = rollout * max(2, round(seconds))
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "ppo.toml"
        config.write_text(_toml(cfg))
        t0 = time.perf_counter()
        train(task, Path(tmp) / "run", timesteps=timesteps, config=config, progress=False)
        wall = time.perf_counter() - t0
        record = json.loads((Path(tmp) / "run" / "run.json").read_text())
    # The run's own clock starts after the model is built (its learn, then the save).
    learn = float(record.get("wall_seconds") or wall)
    return {
        "ppo_steps_per_s": timesteps / max(learn, 1e-9),
        "ppo_timesteps": timesteps,
        "ppo_wall_seconds": learn,
    }


def _toml(cfg: dict[str, Any]) -> str:
    """``cfg`` (scalars, lists of scalars, one level of tables) as TOML."""
    lines = [f"{k} = {json.dumps(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    for name, table in cfg.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def peer_steps_per_s(seconds: float, n_envs: int = 256) -> dict[str, float] | None:
    """ap-gym's CircleSquare-v0 beside the newest cluster test split, both ``n_envs`` wide.

    ap-gym (the Gymnasium active-perception suite) is no dependency: None when it is not
    installed. Both are timed in alternation, random actions, in their vector forms.
    """
    try:
        import ap_gym  # noqa: F401  (registers its ids on import)
    except ImportError:
        return None
    peer = gym.make_vec("CircleSquare-v0", num_envs=n_envs)
    ours = gym.make_vec(
        env_id(NEWEST),
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        task="cluster",
        split="test",
    )
    for vec in (peer, ours):
        vec.reset(seed=0)
        vec.action_space.seed(0)
    rates = alternating_steps_per_s({"peer": _stepper(peer), "ours": _stepper(ours)}, seconds)
    peer.close()
    ours.close()
    return {
        f"ap_gym_circlesquare_{n_envs}_steps_per_s": rates["peer"] * n_envs,
        f"{NEWEST}_cluster_test_{n_envs}_steps_per_s": rates["ours"] * n_envs,
        f"ratio_to_ap_gym_{n_envs}": rates["ours"] / rates["peer"],
    }


def reference_calls_per_s(seconds: float) -> float:
    """Small numpy calls per second: how fast this machine is at what an env step is made of.

    The shared 2-core VM's speed drifts by up to 1.8x between hours; this number drifts with
    it, so ``steps_per_s_* / reference_calls_per_s`` compares runs made at different times.
    """
    a = np.ones(324, dtype=np.complex64)
    b = np.ones(324, dtype=np.complex64)

    def call() -> None:
        np.multiply(a, b, out=b)
        int(np.abs(b).argmax())

    return _time(call, seconds)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env bench env`."""
    parser.add_argument(
        "--json", type=Path, required=True, help="where to write the results (required)"
    )
    parser.add_argument(
        "--seconds", type=float, default=3.0, help="seconds per measurement (default: %(default)s)"
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and write JSON."""
    register_envs()
    single_thread_blas()
    single = single_steps_per_s(args.seconds)
    vector: dict[str, float] = {}
    for mode, n in (("sync", 8), ("async", 2), ("async", 4)):
        vector[f"{mode}_{n}"] = vector_steps_per_s(mode, n, args.seconds)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    cores = cores or os.cpu_count() or 1
    if gym.spec(ENV_ID).vector_entry_point is not None:
        for n in (16, 64):
            vector[f"vector_entry_point_{n}"] = vector_steps_per_s(
                "vector_entry_point", n, args.seconds
            )
        # The batched env sharded over the cores this process may use, one shard per
        # process (this one too).
        for n in (64, 128):
            workers = min(cores, n)
            if workers > 1:
                vector[f"vector_entry_point_workers{workers}_{n}"] = vector_steps_per_s(
                    "vector_entry_point", n, args.seconds, workers=workers
                )
    best = max(vector, key=vector.__getitem__)
    form, n_best = best.rsplit("_", 1)
    mode, _, workers_best = form.partition("_workers")
    reference = reference_calls_per_s(args.seconds)
    v1 = v1_rates(args.seconds, cores)
    splits = split_steps_per_s(args.seconds, n_envs=SPLIT_ENVS)
    # SB3's VecEnv on the newest version's cluster test split (what users train and publish
    # on): the adapter of the batched env in make_vec's default form, as many sub-envs as
    # the raw vector env above, and DummyVecEnv of as many single envs, in the same run
    # (their ratios are what the adapter is for).
    newest = env_id(NEWEST)
    sb3: dict[str, Any] = {
        "sb3_steps_per_s": sb3_steps_per_s(
            newest, SPLIT_ENVS, args.seconds, task="cluster", split="test"
        ),
        "sb3_dummy_steps_per_s": sb3_steps_per_s(
            newest, SPLIT_ENVS, args.seconds, dummy=True, task="cluster", split="test"
        ),
        "sb3_env": f"{newest} task=cluster split=test",
        "sb3_n_envs": SPLIT_ENVS,
        "sb3_workers": "make_vec default",
    }
    sb3["sb3_ratio_to_dummy"] = sb3["sb3_steps_per_s"] / sb3["sb3_dummy_steps_per_s"]
    sb3["sb3_ratio_to_raw"] = sb3["sb3_steps_per_s"] / splits["test"]["cluster"]
    throughput: dict[str, Any] = {
        f"{NEWEST}_train_vector_steps_per_s": splits["train"],
        f"{NEWEST}_test_vector_steps_per_s": splits["test"],
        f"{NEWEST}_test_to_train": {
            t: splits["test"][t] / splits["train"][t] for t in splits["test"]
        },
        f"{NEWEST}_vector_n_envs": SPLIT_ENVS,
        **ppo_steps_per_s(args.seconds),
        "test_profile_top5": profile_top(),
    }
    peer = peer_steps_per_s(args.seconds)
    if peer is not None:
        throughput.update(peer)
    out = {
        "steps_per_s_single": single,
        "steps_per_s_vector": vector[best],
        # The best form as make_vec takes it: vectorization_mode, num_envs and (for the
        # batched env sharded over the cores) workers.
        "vector_mode": mode,
        "n_envs": int(n_best),
        "workers": int(workers_best) if workers_best else 1,
        "vector_all": vector,
        "ratio_vector_to_single": vector[best] / single,
        "reference_calls_per_s": reference,
        "single_per_reference": single / reference,
        "vector_per_reference": vector[best] / reference,
        **sb3,
        **throughput,
        "v1": v1,
        "env": ENV_ID,
        "what": "random actions, resets inside the timed loop, default config (OMP-C, baseband H)",
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    print(
        json.dumps(
            {
                k: out[k]
                for k in (
                    "steps_per_s_single",
                    "steps_per_s_vector",
                    "vector_mode",
                    "n_envs",
                    "workers",
                    "sb3_steps_per_s",
                    "sb3_dummy_steps_per_s",
                    f"{NEWEST}_train_vector_steps_per_s",
                    f"{NEWEST}_test_vector_steps_per_s",
                    "ppo_steps_per_s",
                    "ratio_to_ap_gym_256",
                )
                if k in out
            }
            | {f"v1_{t}_steps_per_s_vector": r["steps_per_s_vector"] for t, r in v1.items()}
        )
    )
    return 0


def v1_rates(seconds: float, cores: int) -> dict[str, dict[str, Any]]:
    """SonarMapping-v1's steps per second per task (train split).

    One env, and the batched env in its best form: 64 sub-envs in this process, or 64 or
    128 sharded over the cores.
    """
    out: dict[str, dict[str, Any]] = {}
    for task in sorted(TASKS):
        forms = {
            (64, 1): vector_steps_per_s(
                "vector_entry_point", 64, seconds, env_id=ENV_ID_V1, task=task
            )
        }
        if cores > 1:
            for n in (64, 128):
                forms[(n, cores)] = vector_steps_per_s(
                    "vector_entry_point", n, seconds, env_id=ENV_ID_V1, workers=cores, task=task
                )
        (n, w), rate = max(forms.items(), key=lambda kv: kv[1])
        out[task] = {
            "steps_per_s_single": single_steps_per_s(seconds, env_id=ENV_ID_V1, task=task),
            "steps_per_s_vector": rate,
            "best": {"n_envs": n, "workers": w},
            "vector_all": {f"n{k[0]}_workers{k[1]}": v for k, v in forms.items()},
        }
    return out
