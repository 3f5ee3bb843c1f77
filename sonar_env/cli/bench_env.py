"""`sonar-env bench env`: environment steps per second, one env and vectorised, v0 and v1.

Random actions from a seeded action space; episodes that end are reset inside the timed
loop, so the numbers include scene generation and the first acquisition of each episode.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_ID, ENV_ID_V1, register_envs
from sonar_env.tasks import TASKS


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
    # SB3's VecEnv on SonarMapping-v1's cluster task (what `sonar-env train --env v1` feeds
    # PPO): the adapter of the batched env in its best form, and DummyVecEnv of as many
    # single envs, in the same run (their ratio is what the adapter is for).
    form1 = v1["cluster"]["best"]
    n_sb3, w_sb3 = int(form1["n_envs"]), int(form1["workers"])
    sb3: dict[str, Any] = {
        "sb3_steps_per_s": sb3_steps_per_s(
            ENV_ID_V1, n_sb3, args.seconds, workers=w_sb3, task="cluster"
        ),
        "sb3_dummy_steps_per_s": sb3_steps_per_s(
            ENV_ID_V1, n_sb3, args.seconds, dummy=True, task="cluster"
        ),
        "sb3_env": f"{ENV_ID_V1} task=cluster",
        "sb3_n_envs": n_sb3,
        "sb3_workers": w_sb3,
    }
    sb3["sb3_ratio_to_dummy"] = sb3["sb3_steps_per_s"] / sb3["sb3_dummy_steps_per_s"]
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
