"""Train a repositioning policy: `sonar-env train --algo ppo --timesteps N --n-envs K --out DIR`.

stable-baselines3 on vectorised copies of ``sonar_env/SonarMapping-v0``, with held-out
evaluation during training, checkpoints (and ``--resume``), TensorBoard logs, a progress
bar, and every seed written to ``DIR/run.json`` so that a run can be repeated.
"""

from __future__ import annotations

import json
import platform
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

from agents.sb3.models import load_model
from agents.seeding import episode_seeds
from sonar_env.progress import progress_bar, progress_enabled

#: Algorithms by name, one dict (SB3's ``policy_aliases`` style).
ALGORITHMS = ("ppo", "dqn")
DEFAULT_CONFIGS = {a: Path(__file__).parent.parent / "configs" / f"{a}.toml" for a in ALGORITHMS}


def load_config(path: Path | None, algo: str) -> dict[str, Any]:
    """Read a TOML training config (the algorithm's checked-in default when ``path`` is None)."""
    path = path or DEFAULT_CONFIGS[algo]
    try:
        cfg = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--config {path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--config {path} is not valid TOML: {exc}") from None
    if cfg.get("algo", algo) != algo:
        raise ValueError(f"--config {path} is for algo {cfg['algo']!r}, not {algo!r}")
    return cfg


def make_vec_env(n_envs: int, seed: int, env_kwargs: dict[str, Any], kind: str = "dummy") -> Any:
    """SB3 vector env of ``n_envs`` monitored copies, env ``i`` seeded ``seed + i``."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from sonar_env.envs import ENV_ID, register_envs

    register_envs()
    if kind not in ("dummy", "subproc"):
        raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {kind!r}")
    cls: type[DummyVecEnv] | type[SubprocVecEnv] = DummyVecEnv if kind == "dummy" else SubprocVecEnv
    return sb3_make_vec_env(
        ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=cls
    )


def _held_out_eval_callback() -> Any:
    from stable_baselines3.common.callbacks import EvalCallback

    class HeldOutEvalCallback(EvalCallback):
        """EvalCallback on the same held-out scenes at every evaluation (a fair curve)."""

        def __init__(self, eval_env: Any, scene_seed: int, **kwargs: Any) -> None:
            super().__init__(eval_env, **kwargs)
            self.scene_seed = scene_seed

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(self.scene_seed)
            return super()._on_step()

    return HeldOutEvalCallback


def _progress_callback(total: int) -> Any:
    """A plain tqdm bar of timesteps (SB3's own needs rich), off when stderr is no terminal."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressCallback(BaseCallback):
        """Advances one bar by the vector env's width at every step."""

        def _on_training_start(self) -> None:
            self.bar = progress_bar(total=total, desc="training", leave=True)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return ProgressCallback()


def build_model(algo: str, env: Any, cfg: dict[str, Any], out: Path, seed: int) -> Any:
    """A fresh SB3 model for ``algo`` with the config's hyper-parameters."""
    from stable_baselines3 import DQN, PPO

    from agents.sb3.features import MapFeatures

    pol = cfg.get("policy", {})
    policy_kwargs = {
        "features_extractor_class": MapFeatures,
        "features_extractor_kwargs": {"features_dim": int(pol.get("features_dim", 128))},
        "net_arch": list(pol.get("net_arch", [128, 128])),
    }
    cls: type[PPO] | type[DQN] = DQN if algo == "dqn" else PPO
    return cls(
        "MultiInputPolicy",
        env,
        seed=seed,
        verbose=0,
        tensorboard_log=str(out / "tb"),
        policy_kwargs=policy_kwargs,
        device="cpu",
        **cfg.get("hyperparameters", {}),
    )


def latest_checkpoint(out: Path) -> Path | None:
    """The newest checkpoint in ``out/checkpoints``, if any."""
    ckpts = sorted(
        (out / "checkpoints").glob("model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1])
    )
    return ckpts[-1] if ckpts else None


def train(
    algo: str,
    timesteps: int | None,
    n_envs: int | None,
    out: Path,
    config: Path | None = None,
    resume: bool = False,
    seed: int | None = None,
    progress: bool = True,
) -> Path:
    """Train and save ``out/model.zip``; return its path."""
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    HeldOutEvalCallback = _held_out_eval_callback()

    if algo not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {ALGORITHMS}, got {algo!r}")
    cfg = load_config(config, algo)
    timesteps = int(cfg.get("timesteps", 100_000) if timesteps is None else timesteps)
    n_envs = int(cfg.get("n_envs", 8) if n_envs is None else n_envs)
    seed = int(cfg.get("seed", 0) if seed is None else seed)
    if timesteps < 1 or n_envs < 1:
        raise ValueError("--timesteps and --n-envs must be positive")
    env_kwargs = dict(cfg.get("env", {}))
    out.mkdir(parents=True, exist_ok=True)
    import torch

    # One intra-op thread by default: the networks are small, and two OpenMP threads
    # spin-waiting against the envs on a 2-core machine ran PPO at 45 instead of 380 fps.
    torch.set_num_threads(int(cfg.get("torch_threads", 1)))

    env = make_vec_env(n_envs, seed, env_kwargs, cfg.get("vec_env", "dummy"))
    # Held-out scenes during training: the eval env's seed is far from the training seeds.
    eval_seed = int(cfg.get("eval_seed", 777))
    eval_scene_seed = episode_seeds(eval_seed, 1)[0]
    eval_env = make_vec_env(1, eval_scene_seed, env_kwargs)
    ckpt = latest_checkpoint(out) if resume else None
    if resume and ckpt is None:
        raise ValueError(
            f"--resume: no checkpoint in {out / 'checkpoints'}; train without --resume first"
        )
    model = load_model(ckpt, env) if ckpt else build_model(algo, env, cfg, out, seed)
    every = max(int(cfg.get("eval_every", 20_000)) // n_envs, 1)
    callbacks = CallbackList(
        [
            CheckpointCallback(
                max(int(cfg.get("checkpoint_every", 50_000)) // n_envs, 1),
                str(out / "checkpoints"),
                "model",
            ),
            HeldOutEvalCallback(
                eval_env,
                eval_scene_seed,
                n_eval_episodes=int(cfg.get("eval_episodes", 50)),
                eval_freq=every,
                log_path=str(out / "eval"),
                best_model_save_path=str(out / "best"),
                deterministic=True,
                verbose=0,
            ),
        ]
    )
    started = time.time()
    # SB3 counts total_timesteps from where a resumed model stands: train up to the total.
    remaining = timesteps - (model.num_timesteps if ckpt else 0)
    if remaining < 1:
        raise ValueError(
            f"--resume: the checkpoint is at {model.num_timesteps} steps, already >= --timesteps "
            f"{timesteps}; ask for a larger total"
        )
    if progress_enabled(progress):
        callbacks.callbacks.append(_progress_callback(remaining))
    model.learn(
        total_timesteps=remaining,
        callback=callbacks,
        progress_bar=False,
        reset_num_timesteps=not resume,
        tb_log_name=algo,
    )
    path = out / "model.zip"
    model.save(path)
    if algo == "ppo":
        from agents.policy_files import save_policy

        # model.policy.json + .safetensors: evaluated with no --trust-policy (no unpickling).
        save_policy(model.policy, out / "model")
    record = {
        "algo": algo,
        "timesteps": timesteps,
        "n_envs": n_envs,
        "seed": seed,
        "train_env_seeds": [seed + i for i in range(n_envs)],
        "eval_seed": eval_seed,
        "env_kwargs": env_kwargs,
        "config": cfg,
        "wall_seconds": round(time.time() - started, 1),
        "resumed_from": str(ckpt) if ckpt else None,
        "command": " ".join(["sonar-env", *sys.argv[1:]])
        if sys.argv and "sonar-env" in sys.argv[0]
        else None,
        "python": platform.python_version(),
    }
    (out / "run.json").write_text(json.dumps(record, indent=2))
    path.with_suffix(".json").write_text(json.dumps({"algo": algo, "seed": seed}, indent=2))
    env.close()
    eval_env.close()
    return path
