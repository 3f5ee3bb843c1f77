"""Train PPO on SonarMapping-v1: `sonar-env train --env v1 --task T [--reward R] ...`.

stable-baselines3 PPO on :func:`agents.make_vec_env` (the SB3 adapter of the batched env),
optionally warm-started by behaviour cloning of a baseline (``[bc]`` in the config): the
policy learns the teacher's actions and the value head its discounted returns on
``bc.transitions`` steps of the train split, then PPO fine-tunes. Every run writes
``DIR/model.zip`` (SB3's, for ``--init``), ``DIR/model.policy.json`` + ``.safetensors``
(the same policy, loaded without unpickling by ``--policy``), ``DIR/run.json`` (config,
seeds, wall time, steps, time to target) and ``DIR/curve.json`` (the training episodes'
exact-map and shadowed-resolved rates against timesteps, the learning curve).

The demonstrations scale with the budget (:func:`bc_transitions`): ``--timesteps 2048``
on a config of 60,000 PPO steps and 12,000 transitions clones on 410, so a tiny budget is a
tiny run (a newcomer's first try ran 7.5 minutes of cloning, issue 23). A ``[stop_aware]``
table wraps the training env in :class:`agents.sb3.stop_aware.StopAwareVecEnv`.
"""

from __future__ import annotations

import json
import platform
import sys
import time
import tomllib
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.cloning import behaviour_clone, discounted_returns
from sonar_env.deprecation import deprecated_aliases
from sonar_env.envs import NEWEST, env_id
from sonar_env.progress import progress_bar

#: The checked-in default config of `train --env v1`.
DEFAULT_CONFIG_V1 = Path(__file__).parent / "configs" / "ppo_v1.toml"


def load_config(path: Path | None) -> dict[str, Any]:
    """Read a v1 training config (TOML; the checked-in default when ``path`` is None).

    Raises:
        ValueError: If the file is missing or not TOML.
    """
    path = path or DEFAULT_CONFIG_V1
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--config {path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--config {path} is not valid TOML: {exc}") from None


def bc_transitions(cfg: dict[str, Any], timesteps: int, override: int | None = None) -> int:
    """How many teacher transitions to clone on for a run of ``timesteps`` PPO steps.

    The config's ``bc.transitions`` is for its own ``timesteps``; a smaller budget gets the
    same share of demonstrations (rounded up, never more than the config's), so
    ``--timesteps 0`` clones on none.

    Args:
        cfg: The training config (its ``timesteps`` and ``[bc]`` table).
        timesteps: This run's PPO steps.
        override: ``--bc-transitions``: this many, whatever the budget.

    Returns:
        The transitions to collect (0: no behaviour cloning).

    Raises:
        ValueError: If ``override`` is negative.
    """
    if override is not None:
        if override < 0:
            raise ValueError(f"--bc-transitions must be >= 0, got {override}")
        return int(override)
    full = int(cfg.get("bc", {}).get("transitions", 20_000))
    planned = int(cfg.get("timesteps", 100_000))
    if planned <= 0 or timesteps >= planned:
        return full
    return min(full, -(-full * timesteps // planned))


def collect_demonstrations(
    teacher: Any, venv: Any, transitions: int, gamma: float, progress: bool = False
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, dict[str, float]]:
    """Roll ``teacher`` out on ``venv`` (an SB3 VecEnv) for ``transitions`` steps.

    Steps go on past ``transitions`` until at least one episode has ended, so that a small
    budget still yields demonstrations.

    Args:
        teacher: A policy with SB3's ``predict``.
        venv: The SB3 VecEnv to roll it out on.
        transitions: Env steps to run (all sub-envs together).
        gamma: The discount of the returns.
        progress: Show a bar on stderr (on a terminal only).

    Returns:
        Observations, the teacher's actions, each step's discounted return to the end of
        its episode (steps of episodes cut off by the budget are dropped), and the
        teacher's episode stats.
    """
    n = venv.num_envs
    obs = venv.reset()
    start = np.ones(n, dtype=bool)
    per_env: list[list[tuple[dict[str, np.ndarray], int, float]]] = [[] for _ in range(n)]
    kept_obs: list[dict[str, np.ndarray]] = []
    kept_act: list[int] = []
    kept_ret: list[float] = []
    exact: list[float] = []
    steps = 0
    bar = progress_bar(total=transitions, desc="demonstrations", enabled=progress)
    while steps < transitions or not kept_act:
        actions, _ = teacher.predict(obs, episode_start=start)
        nxt, rewards, dones, infos = venv.step(actions)
        for i in range(n):
            per_env[i].append(
                ({k: v[i] for k, v in obs.items()}, int(actions[i]), float(rewards[i]))
            )
            if dones[i]:
                rets = discounted_returns([r for _, _, r in per_env[i]], gamma)
                for (o, a, _), g in zip(per_env[i], rets, strict=True):
                    kept_obs.append(o)
                    kept_act.append(a)
                    kept_ret.append(g)
                per_env[i] = []
                exact.append(float(bool(infos[i].get("exact_map"))))
        steps += n
        bar.update(n)
        start = dones
        obs = nxt
    bar.close()
    stacked = {k: np.stack([o[k] for o in kept_obs]) for k in kept_obs[0]}
    stats = {"teacher_episodes": len(exact), "teacher_exact_map_rate": float(np.mean(exact))}
    return stacked, np.asarray(kept_act), np.asarray(kept_ret, dtype=np.float32), stats


def _curve_callback(target: float, window: int) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeCurve(BaseCallback):
        """The training episodes' map quality against timesteps (rolling ``window``)."""

        def __init__(self) -> None:
            super().__init__()
            self.exact: deque[float] = deque(maxlen=window)
            self.shadow: deque[tuple[int, int]] = deque(maxlen=window)
            self.moves: deque[int] = deque(maxlen=window)
            self.points: list[dict[str, float]] = []
            self.time_to_target: dict[str, float] | None = None
            self.started = time.time()

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                if not done:
                    continue
                self.exact.append(float(bool(info.get("exact_map"))))
                self.shadow.append(
                    (int(info.get("shadowed_resolved", 0)), int(info.get("shadowed_at_start", 0)))
                )
                self.moves.append(int(info.get("moves", 0)))
            return True

        def _on_rollout_end(self) -> None:
            if len(self.exact) < window // 2:
                return
            sh = sum(b for _, b in self.shadow)
            point = {
                "timesteps": float(self.num_timesteps),
                "wall_seconds": round(time.time() - self.started, 1),
                "exact_map_rate": float(np.mean(self.exact)),
                "shadowed_resolved_rate": sum(a for a, _ in self.shadow) / sh if sh else 0.0,
                "moves_mean": float(np.mean(self.moves)),
            }
            self.points.append(point)
            self.logger.record("map/exact_map_rate", point["exact_map_rate"])
            self.logger.record("map/shadowed_resolved_rate", point["shadowed_resolved_rate"])
            if self.time_to_target is None and point["exact_map_rate"] >= target:
                self.time_to_target = {
                    "timesteps": point["timesteps"],
                    "wall_seconds": point["wall_seconds"],
                }

    return EpisodeCurve()


def train(
    task: str,
    out: Path,
    reward: str | None = None,
    timesteps: int | None = None,
    n_envs: int | None = None,
    config: Path | None = None,
    seed: int | None = None,
    workers: int | None = None,
    progress: bool = True,
    init: Path | None = None,
    demonstrations: int | None = None,
    version: str = NEWEST,
) -> Path:
    """Train PPO on ``task``'s train split; save ``out/model.zip`` and its run record.

    Args:
        task: The task (``sonar_env.TASKS``).
        out: The run directory.
        reward: The env's reward (None: the config's).
        timesteps: PPO steps (None: the config's); the demonstrations scale with it.
        n_envs: Sub-envs of the batched env (None: the config's).
        config: The TOML config (None: ``agents/configs/ppo_v1.toml``).
        seed: The run's seed (None: the config's).
        workers: Processes of the batched env (None: the config's).
        progress: Progress bars on stderr, drawn only when it is a terminal.
        init: A saved model to fine-tune instead of cloning a teacher.
        demonstrations: Teacher transitions to clone on, whatever the budget (None:
            :func:`bc_transitions`).
        version: The SonarMapping version to train on (v1 or later; `--env`).

    Returns:
        The path of the saved model.

    Raises:
        ValueError: On an unknown task or a bad config value.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    import sonar_env
    from agents.sb3.callbacks import ProgressBarCallback
    from agents.sb3.features import policy_kwargs
    from agents.sb3.vec_env import make_vec_env

    if task not in sonar_env.TASKS:
        raise ValueError(f"--task must be one of {sorted(sonar_env.TASKS)}, got {task!r}")
    if version == "v0":
        raise ValueError("SonarMapping-v0 has its own trainer: run it with --env v0")
    env = env_id(version)
    cfg = load_config(config)
    reward = reward or str(cfg.get("reward", "shadow"))
    timesteps = int(cfg.get("timesteps", 100_000) if timesteps is None else timesteps)
    n_envs = int(cfg.get("n_envs", 16) if n_envs is None else n_envs)
    workers = int(cfg.get("workers", 1) if workers is None else workers)
    seed = int(cfg.get("seed", 0) if seed is None else seed)
    if timesteps < 0 or n_envs < 1:
        raise ValueError("--timesteps must be >= 0 and --n-envs positive")
    threads = int(cfg.get("torch_threads", 1))
    torch.manual_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = {"task": task, "split": "train", "reward": reward, **cfg.get("env", {})}
    train_env: Any = make_vec_env(
        env, n_envs, seed=seed, workers=workers, torch_threads=threads, **env_kwargs
    )
    stop_aware = None
    if "stop_aware" in cfg:
        from agents.sb3.stop_aware import StopAwareConfig, StopAwareVecEnv

        # What the learner sees of the step limit; the env (and its episodes) is untouched.
        stop_aware = StopAwareConfig.from_table(cfg["stop_aware"])
        train_env = StopAwareVecEnv(train_env, stop_aware)
    venv = VecMonitor(train_env)
    pol = cfg.get("policy", {})
    model = PPO(
        "MultiInputPolicy",
        venv,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=str(out / "tb"),
        policy_kwargs=policy_kwargs(
            int(pol.get("features_dim", 128)), list(pol.get("net_arch", [128, 128]))
        ),
        **cfg.get("hyperparameters", {}),
    )
    if init is not None:
        # Fine-tune a saved model (its weights and optimiser; this run's hyper-parameters).
        model.set_parameters(str(init), exact_match=True, device="cpu")
    started = time.time()
    record: dict[str, Any] = {"bc": None, "init": str(init) if init else None}
    bc = cfg.get("bc", {})
    n_demos = bc_transitions(cfg, timesteps, demonstrations)
    if bc.get("teacher") and init is None and (n_demos > 0 or bc.get("demos")):
        from agents.policies import load_policy

        if bc.get("demos"):
            # Demonstrations saved by an earlier run (DIR/demonstrations.npz).
            with np.load(bc["demos"]) as d:
                obs = {k[4:]: d[k] for k in d.files if k.startswith("obs_")}
                acts, rets = d["actions"], d["returns"]
                stats = {"teacher_episodes": -1, "teacher_exact_map_rate": float("nan")}
        else:
            teacher = load_policy(str(bc["teacher"]), task=task)
            demo_env = make_vec_env(
                env, n_envs, seed=seed + 10_000, torch_threads=threads, **env_kwargs
            )
            obs, acts, rets, stats = collect_demonstrations(
                teacher, demo_env, n_demos, float(model.gamma), progress
            )
            demo_env.close()
            arrays: dict[str, Any] = {"actions": acts, "returns": rets}
            arrays.update({f"obs_{k}": v for k, v in obs.items()})
            np.savez_compressed(out / "demonstrations.npz", **arrays)
        losses = behaviour_clone(
            model,
            obs,
            acts,
            rets,
            int(bc.get("epochs", 10)),
            int(bc.get("batch_size", 256)),
            seed,
            float(bc.get("lr", 1e-3)),
            float(bc.get("value_weight", 0.05)),
        )
        model.save(out / "bc_model.zip")  # the cloned policy alone, before PPO
        record["bc"] = {
            **stats,
            "teacher": bc["teacher"],
            "transitions": len(acts),
            "transitions_asked": n_demos,
            "demo_seed": seed + 10_000,
            "epochs": [{k: round(v, 4) for k, v in e.items()} for e in losses],
            "wall_seconds": round(time.time() - started, 1),
        }
    if "dagger" in cfg:
        from agents.dagger import DaggerConfig, dagger, describe

        # Imitation of the privileged planner on the learner's own states, before PPO.
        dcfg = DaggerConfig.from_table(cfg["dagger"])
        dagger_started = time.time()
        history = dagger(model, env, version, env_kwargs, dcfg, seed + 20_000, progress)
        model.save(out / "dagger_model.zip")  # the imitation alone, before PPO
        record["dagger"] = {
            **describe(dcfg),
            "seed": seed + 20_000,
            "iterations": history,
            "wall_seconds": round(time.time() - dagger_started, 1),
        }
    curve = _curve_callback(float(cfg.get("target_exact_map_rate", 0.8)), 200)
    ppo_started = time.time()
    if timesteps > 0:
        # Our own bar: SB3's needs rich, which `make` does not install, and draws on any stderr.
        bar = ProgressBarCallback(timesteps, progress)
        model.learn(total_timesteps=timesteps, callback=CallbackList([curve, bar]))
    ppo_seconds = time.time() - ppo_started
    path = out / "model.zip"
    model.save(path)
    from agents.policy_files import save_policy

    # model.policy.json + .safetensors: evaluated with no --trust-policy (no unpickling).
    save_policy(model.policy, out / "model")
    record.update(
        {
            "algo": "ppo",
            "env": env,
            "task": task,
            "reward": reward,
            "timesteps": timesteps,
            "n_envs": n_envs,
            "workers": workers,
            "seed": seed,
            "train_env_seeds": f"sub-env i of the adapter: {seed} + i, then SB3 auto-resets",
            "env_kwargs": env_kwargs,
            "stop_aware": None if stop_aware is None else asdict(stop_aware),
            "config": cfg,
            "wall_seconds": round(time.time() - started, 1),
            # PPO alone (rollouts and updates; SB3 completes the last rollout past timesteps).
            "ppo_wall_seconds": round(ppo_seconds, 1),
            "ppo_steps_per_s": round(model.num_timesteps / ppo_seconds, 1) if timesteps else None,
            "time_to_target": curve.time_to_target,
            "target_exact_map_rate": float(cfg.get("target_exact_map_rate", 0.8)),
            "command": " ".join(["sonar-env", *sys.argv[1:]])
            if sys.argv and "sonar-env" in sys.argv[0]
            else None,
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
        }
    )
    (out / "run.json").write_text(json.dumps(record, indent=2))
    (out / "curve.json").write_text(json.dumps(curve.points, indent=2))
    path.with_suffix(".json").write_text(json.dumps({"algo": "ppo", "seed": seed}, indent=2))
    venv.close()
    return path


# The names of v1's first release, before versions became data (one version more).
__getattr__ = deprecated_aliases(__name__, {"train": "train", "load_config": "load_config"})
