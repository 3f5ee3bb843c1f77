"""Past one machine, with Ray: benchmark jobs as Ray tasks, and PPO with RLlib on the v1 env.

Optional: ``pip install -e ".[ray]"``. ``local`` (the default of ``train --algo
rllib-ppo``) starts a Ray of this machine's cores inside the command that listens on the
loopback interface only, with Ray's token authentication on and a token made for this
run: nothing on the network can reach it, and another user of the machine needs the token.

A cluster of several machines is the user's to start and to name: ``ray start --head`` on
one machine and ``ray start --address HEAD:6379`` on the others, on a private network, with
``RAY_AUTH_MODE=token`` and one token on every node (docs/agents.md); then ``--ray auto``
(or ``--ray-address auto``) on the head, or ``ray://HEAD:10001`` from elsewhere. A Ray
cluster runs any code a client that reaches it sends, which is why none is started open.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import time
import warnings
from pathlib import Path
from typing import Any

INSTALL_HINT = 'Ray is not installed: pip install -e ".[ray]" (or pip install "ray[rllib]")'
# Ray's switch that makes a node take the loopback address as its own (its default on
# Windows and macOS); every gRPC server of a node on 127.0.0.1 binds 127.0.0.1 only.
_LOOPBACK_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SystemExit(f"sonar-env: error: {INSTALL_HINT}") from None
    return ray


def connect(address: str, num_cpus: int | None = None) -> Any:
    """``ray.init`` for ``address``; already connected: as is.

    Args:
        address: ``"local"``: a fresh Ray on this machine, on the loopback interface only and
            with token authentication (:func:`start_local`); anything else (``auto``,
            ``HOST:PORT``, ``ray://HOST:10001``): the cluster the user named. Ray's own
            ``RAY_ADDRESS`` never turns ``local`` into a remote cluster.
        num_cpus: CPUs of a local Ray (default: all).

    Returns:
        The ``ray`` module, connected.
    """
    ray = _ray()
    if not ray.is_initialized():
        if address == "local":
            start_local(num_cpus)
        else:
            if os.environ.get("RAY_AUTH_MODE", "disabled") != "token":
                warnings.warn(
                    f"connecting to the Ray cluster at {address} without token authentication "
                    "(RAY_AUTH_MODE is not 'token'): anyone who reaches its ports can run code "
                    "on it; see docs/agents.md, 'Ray on a private network'",
                    stacklevel=2,
                )
            ray.init(address=address, log_to_driver=False)
    return ray


def start_local(num_cpus: int | None = None) -> None:
    """Start a Ray on this machine that listens on 127.0.0.1 only, with token authentication.

    Every Ray server process (GCS, raylet, workers, agents) binds the loopback interface, so
    no other machine can connect, and a client on this machine needs the run's token: Ray's
    ``RAY_AUTH_TOKEN`` if the user set one, else a random one made here (kept in this
    process's environment, which the Ray processes inherit; nothing is written to disk).
    No dashboard is started.

    Args:
        num_cpus: CPUs (default: all).

    Raises:
        RuntimeError: If Ray still chose a non-loopback address for the node.
    """
    os.environ[_LOOPBACK_SWITCH] = "0"
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    if os.environ["RAY_AUTH_MODE"] == "token" and not (
        os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")
    ):
        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    ray = _ray()
    # Ray reads the switch once, on import: an earlier `import ray` (RLlib, a test) missed it.
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False
    # address="local": always a new Ray, never one that RAY_ADDRESS or `ray start` names.
    ray.init(
        address="local",
        num_cpus=num_cpus,
        include_dashboard=False,
        log_to_driver=False,
    )
    from ray.util import get_node_ip_address

    node_ip = get_node_ip_address()
    if not ipaddress.ip_address(node_ip).is_loopback:
        ray.shutdown()
        raise RuntimeError(
            f"the local Ray took the address {node_ip}, not the loopback one: it would listen "
            "on the network; start a cluster yourself (docs/agents.md) and pass --ray ADDR"
        )


def _episodes_job(
    task: str,
    policy: str,
    seeds: list[int],
    env_kwargs: dict[str, Any],
    version: str = "v1",
    trusted: bool = False,
) -> list[Any]:
    from agents.rollouts import run_episodes
    from sonar_env.blas import single_thread_blas

    single_thread_blas()
    return run_episodes(
        policy, task, seeds, env_kwargs=env_kwargs, version=version, trusted=trusted
    )


def ray_map(
    jobs: list[tuple[str, str, list[int]]],
    env_kwargs: dict[str, Any],
    address: str,
    version: str = "v1",
    trusted: bool = False,
) -> list[list[Any]]:
    """Run benchmark jobs (task, policy, seeds) as Ray tasks; results in job order.

    Each job is deterministic in its seeds, so the results are those of a local run.
    ``trusted`` allows stable-baselines3 ``.zip`` policies (``--trust-policy``).
    """
    ray = connect(address)
    remote = ray.remote(num_cpus=1)(_episodes_job)
    refs = [remote.remote(t, p, s, env_kwargs, version, trusted) for t, p, s in jobs]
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
