"""Past one machine, with Ray: benchmark jobs as Ray tasks, and PPO with RLlib on the v1 env.

Optional: ``pip install -e ".[ray]"``. A cluster is ``ray start --head`` on one machine and
``ray start --address HEAD:6379`` on the others; then ``--ray auto`` (or ``--ray-address
auto``) on the head, or ``ray://HEAD:10001`` from elsewhere. ``local`` starts a Ray of
this machine's cores inside the command.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

INSTALL_HINT = 'Ray is not installed: pip install -e ".[ray]" (or pip install "ray[rllib]")'


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SystemExit(f"sonar-env: error: {INSTALL_HINT}") from None
    return ray


def connect(address: str, num_cpus: int | None = None) -> Any:
    """``ray.init`` for ``address`` (``"local"``: a fresh local Ray); already connected: as is."""
    ray = _ray()
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    return ray


def _episodes_job(
    task: str, policy: str, seeds: list[int], env_kwargs: dict[str, Any], trusted: bool
) -> list[Any]:
    from agents.rollouts import run_episodes_v1
    from sonar_env.blas import single_thread_blas

    single_thread_blas()
    return run_episodes_v1(policy, task, seeds, env_kwargs=env_kwargs, trusted=trusted)


def ray_map(
    jobs: list[tuple[str, str, list[int]]],
    env_kwargs: dict[str, Any],
    address: str,
    trusted: bool = False,
) -> list[list[Any]]:
    """Run benchmark jobs (task, policy, seeds) as Ray tasks; results in job order.

    Each job is deterministic in its seeds, so the results are those of a local run.
    ``trusted`` allows stable-baselines3 ``.zip`` policies (``--trust-policy``).
    """
    ray = connect(address)
    remote = ray.remote(num_cpus=1)(_episodes_job)
    refs = [remote.remote(t, p, s, env_kwargs, trusted) for t, p, s in jobs]
    return list(ray.get(refs))


def train_rllib(
    task: str,
    out: Path,
    reward: str = "shadow",
    iterations: int = 10,
    address: str | None = None,
    seed: int = 0,
    num_env_runners: int = 1,
    train_batch_size: int = 512,
) -> dict[str, Any]:
    """PPO with RLlib on ``task``'s train split, ``iterations`` training iterations.

    RLlib samples with its own env runners (one ``gym.make`` env each, on the cluster's
    cores); the checkpoint goes to ``out/rllib_checkpoint``.

    Returns:
        The run record (also written to ``out/run.json``).
    """
    import json

    ray = connect(address or "local", num_cpus=None if address else num_env_runners + 1)
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    def creator(cfg: dict[str, Any]) -> Any:
        import gymnasium as gym
        from gymnasium.wrappers import FlattenObservation

        import sonar_env  # noqa: F401  (registers the ids in the runner process)

        env = gym.make(
            "sonar_env/SonarMapping-v1", task=cfg["task"], split="train", reward=cfg["reward"]
        )
        # RLlib's default encoders take flat Box observations; the maps are 64 x 64 bytes.
        return FlattenObservation(env)

    register_env("sonar_v1", creator)
    config = (
        PPOConfig()
        .environment("sonar_v1", env_config={"task": task, "reward": reward})
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners, rollout_fragment_length="auto")
        .training(train_batch_size=train_batch_size, minibatch_size=128, num_epochs=2, lr=3e-4)
        .debugging(seed=seed)
    )
    algo = config.build_algo() if hasattr(config, "build_algo") else config.build()
    started = time.time()
    history = []
    for i in range(iterations):
        result = algo.train()
        runners = result.get("env_runners", {})
        history.append(
            {
                "iteration": i + 1,
                "episode_return_mean": runners.get("episode_return_mean"),
                "env_steps": result.get("num_env_steps_sampled_lifetime")
                or runners.get("num_env_steps_sampled_lifetime"),
            }
        )
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = algo.save(str((out / "rllib_checkpoint").resolve()))
    algo.stop()
    record = {
        "algo": "rllib-ppo",
        "task": task,
        "reward": reward,
        "iterations": iterations,
        "seed": seed,
        "num_env_runners": num_env_runners,
        "train_batch_size": train_batch_size,
        "ray_address": address,
        "ray_version": ray.__version__,
        "wall_seconds": round(time.time() - started, 1),
        "history": history,
        "checkpoint": str(getattr(checkpoint, "checkpoint", checkpoint)),
    }
    (out / "run.json").write_text(json.dumps(record, indent=2, default=str))
    return record
