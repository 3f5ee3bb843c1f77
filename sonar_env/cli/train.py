"""`sonar-env train`: a repositioning policy trained with stable-baselines3 (or RLlib)."""

from __future__ import annotations

import argparse
from pathlib import Path

from sonar_env.blas import single_thread_blas
from sonar_env.envs import ENV_IDS, NEWEST
from sonar_env.progress import add_progress_argument

#: SonarMapping-v0's algorithms (``agents.v0.train.ALGORITHMS``).
ALGORITHMS = ("ppo", "dqn")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """CLI arguments of `sonar-env train`."""
    parser.add_argument(
        "--algo",
        choices=[*ALGORITHMS, "rllib-ppo"],
        default="ppo",
        help="algorithm; rllib-ppo: RLlib's PPO on the v1 env, needs .[ray] (default: %(default)s)",
    )
    parser.add_argument(
        "--env",
        choices=sorted(ENV_IDS),
        default=NEWEST,
        help="which SonarMapping version; v1 and later train one --task (default: %(default)s)",
    )
    parser.add_argument(
        "--task", default="cluster", help="v1 task: cluster, multi or room (default: %(default)s)"
    )
    parser.add_argument(
        "--reward",
        choices=["shadow", "infogain"],
        help="v1 reward (default: the config's, shadow)",
    )
    parser.add_argument(
        "--workers", type=int, help="v1: processes of the batched env (default: the config's)"
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="rllib-ppo: Ray cluster address, e.g. auto (default: a local Ray on this machine, "
        "on 127.0.0.1 only, with token authentication)",
    )
    parser.add_argument(
        "--iterations", type=int, default=10, help="rllib-ppo: training iterations (default: 10)"
    )
    parser.add_argument(
        "--init",
        type=Path,
        default=None,
        help="v1: fine-tune this saved model instead of cloning a teacher (default: none)",
    )
    parser.add_argument(
        "--timesteps", type=int, help="total environment steps (default: the config's)"
    )
    parser.add_argument("--n-envs", type=int, help="parallel envs (default: the config's)")
    parser.add_argument(
        "--bc-transitions",
        type=int,
        default=None,
        help="v1: teacher transitions to clone on before PPO, 0 for none (default: the "
        "config's, scaled by --timesteps over the config's timesteps)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        help="run directory for the model, checkpoints and logs (required)",
    )
    parser.add_argument(
        "--config", type=Path, help="TOML hyper-parameters (default: agents/configs/ALGO.toml)"
    )
    parser.add_argument(
        "--seed", type=int, help="override the config's seed (default: the config's)"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue from the newest checkpoint in --out (default: off)",
    )
    add_progress_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Run `sonar-env train`."""
    single_thread_blas()
    if args.algo == "rllib-ppo":
        from agents.distributed import train_rllib

        record = train_rllib(
            args.task,
            args.out,
            args.reward or "shadow",
            args.iterations,
            args.ray_address,
            0 if args.seed is None else args.seed,
        )
        print(f"saved {record['checkpoint']}")
        return 0
    if args.env != "v0":
        from agents.train import train

        path = train(
            args.task,
            args.out,
            args.reward,
            args.timesteps,
            args.n_envs,
            args.config,
            args.seed,
            args.workers,
            not args.no_progress,
            args.init,
            args.bc_transitions,
            args.env,
        )
        print(f"saved {path}")
        return 0
    from agents.v0.train import train as train_v0

    path = train_v0(
        args.algo,
        args.timesteps,
        args.n_envs,
        args.out,
        args.config,
        args.resume,
        args.seed,
        not args.no_progress,
    )
    print(f"saved {path}")
    return 0
