"""Plain stable-baselines3 on the env, against `sonar-env train`, in env steps per second.

The README's first training snippet is :func:`plain_sb3`: SB3's own
``PPO("MultiInputPolicy", ...)`` on :func:`agents.make_vec_env`, with PPO's rollout and
update sized for a small machine and the extractor of `sonar-env train`. This script times
it and the CLI's PPO phase (``run.json``'s ``ppo_steps_per_s``, cloning off) in one
process, alternating, so that a noisy shared machine weighs on both alike::

    .venv/bin/python examples/plain_sb3.py --timesteps 4096 --repeats 2

``--sb3-defaults`` adds SB3's defaults on the same env (``n_steps=2048``: a first
``learn`` collects 2048 x n_envs steps, whatever ``total_timesteps`` asks, and 10 epochs of
64-sample batches over them), run for one rollout of ``--defaults-n-steps`` steps per env.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

ENV_ID = "sonar_env/SonarMapping-v1"


def plain_sb3(n_envs: int = 16, seed: int = 0) -> Any:
    """The README's snippet: plain SB3 PPO on the batched env, ready to ``learn``."""
    from stable_baselines3 import PPO

    import agents

    # make_vec_env also sets one torch thread: more only spin against the env on 2 cores.
    env = agents.make_vec_env(ENV_ID, n_envs, seed=seed, task="cluster")
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=64,  # SB3's 2048 x 16 envs would be 32,768 steps before the first update
        batch_size=256,
        n_epochs=4,
        policy_kwargs=agents.policy_kwargs(),  # the CLI's CNN over both maps
        seed=seed,
        device="cpu",
    )
    return model


def _timed(fn: Any) -> tuple[Any, float]:
    started = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - started


def sb3_defaults(n_steps: int, n_envs: int, threads: int | None) -> float:
    """SB3's default PPO on the env (its NatureCNNs, 10 epochs of 64); env steps per second.

    ``threads``: torch threads (None: torch's default, a thread per core).
    """
    from stable_baselines3 import PPO

    import agents

    env = agents.make_vec_env(ENV_ID, n_envs, seed=0, torch_threads=threads, task="cluster")
    if threads is None:
        import os

        import torch

        torch.set_num_threads(os.cpu_count() or 1)  # what a fresh process has
    model = PPO("MultiInputPolicy", env, n_steps=n_steps, seed=0, device="cpu")
    _, seconds = _timed(lambda: model.learn(total_timesteps=1))
    return model.num_timesteps / seconds


def main() -> None:
    """Time both, alternating; print JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=4096, help="PPO steps of each run")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each, alternating")
    parser.add_argument("--sb3-defaults", action="store_true", help="also SB3's defaults")
    parser.add_argument("--defaults-n-steps", type=int, default=64, help="their rollout")
    args = parser.parse_args()

    from agents.train import train
    from sonar_env.blas import single_thread_blas

    single_thread_blas()
    cli, plain = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            train("cluster", Path(tmp), timesteps=args.timesteps, demonstrations=0)
            run = json.loads((Path(tmp) / "run.json").read_text())
            cli.append(float(run["ppo_steps_per_s"]))
        model = plain_sb3()
        # As run.json's ppo_steps_per_s: learn alone, its rollouts and updates.
        started = time.perf_counter()
        model.learn(total_timesteps=args.timesteps)
        seconds = time.perf_counter() - started
        plain.append(model.num_timesteps / seconds)
        model.get_env().close()
    out: dict[str, Any] = {
        "timesteps": args.timesteps,
        "sonar_env_train_ppo_steps_per_s": cli,
        "plain_sb3_steps_per_s": plain,
        "ratio_plain_over_cli": round(sum(plain) / sum(cli), 3),
    }
    if args.sb3_defaults:
        out["sb3_defaults_steps_per_s"] = {
            "one torch thread": sb3_defaults(args.defaults_n_steps, 8, 1),
            "torch's default threads": sb3_defaults(args.defaults_n_steps, 8, None),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
