"""DAgger: the policy network imitates the privileged planner on the states it visits itself.

Behaviour cloning (:func:`agents.cloning.behaviour_clone`) fits the teacher's actions on the
teacher's own trajectories; a learner that errs once is then in states nobody showed it
(on v2 it ended in turns in place until the step limit). DAgger (Ross, Gordon and Bagnell,
2011) rolls out a mixture instead: with probability ``beta`` the teacher's action, else the
learner's, ``beta`` decaying per iteration; every visited state is labelled with the
teacher's action there, the data set is aggregated, and the learner is refitted on all of
it. The teacher is the planner of :mod:`agents.expert` (``expert``): it reads the
simulator's ground truth, the learner sees only its observation (the ego maps and pose),
so what the learner can copy is what the map shows. Where the truth is not in the map (a
pole in a sector never looked at), it learns the planner's average behaviour there.

Everything random (reset seeds, the mixture's coin) comes from one seeded generator.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agents.seeding import episode_seeds


@dataclass(frozen=True)
class DaggerConfig:
    """The ``[dagger]`` table of a training config.

    Attributes:
        iterations: Roll-out and refit rounds (the first is the teacher alone: ``beta`` 1).
        episodes: Episodes rolled out per iteration.
        beta_decay: ``beta`` of iteration ``i >= 1`` is ``beta_decay ** i``.
        epochs: Passes over the aggregated data set per refit.
        batch_size: Minibatch size of the refit.
        lr: Adam's learning rate.
        value_weight: Weight of the value head's loss on the rolled-out returns (the PPO
            that may follow starts from a value head that is not noise).
        n_envs: Single envs rolled out side by side (one batched forward pass for all).
    """

    iterations: int = 6
    episodes: int = 400
    beta_decay: float = 0.5
    epochs: int = 4
    batch_size: int = 256
    lr: float = 5e-4
    value_weight: float = 0.05
    n_envs: int = 16

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> DaggerConfig:
        """The config of a TOML table; unknown keys and bad values raise ValueError."""
        known = set(cls.__dataclass_fields__)
        extra = set(table) - known - {"teacher"}
        if extra:
            raise ValueError(f"[dagger] has unknown keys {sorted(extra)}; known: {sorted(known)}")
        cfg = cls(**{k: v for k, v in table.items() if k in known})
        if cfg.iterations < 1 or cfg.episodes < 1 or cfg.epochs < 0 or cfg.n_envs < 1:
            raise ValueError("[dagger] iterations, episodes, n_envs >= 1 and epochs >= 0")
        if not 0.0 <= cfg.beta_decay <= 1.0:
            raise ValueError(f"[dagger] beta_decay must be in [0, 1], got {cfg.beta_decay}")
        return cfg


def rollout(
    model: Any,
    env_id: str,
    version: str,
    env_kwargs: dict[str, Any],
    seeds: list[int],
    beta: float,
    rng: np.random.Generator,
    n_envs: int,
    gamma: float,
) -> tuple[list[dict[str, np.ndarray]], list[int], list[float], dict[str, Any]]:
    """Roll out the beta-mixture on one episode per seed; label every state with the teacher.

    Returns:
        Observations, the teacher's action at each, each step's discounted return (of the
        mixture's trajectory), and stats: episodes, the mixture's exact-map rate, its
        truncated rate and the learner's agreement with the teacher on its own steps.
    """
    import gymnasium as gym

    from agents.cloning import discounted_returns
    from agents.expert import make_expert

    envs = [gym.make(env_id, **env_kwargs) for _ in range(min(n_envs, len(seeds)))]
    experts = [make_expert(version) for _ in envs]
    queue = list(seeds)
    obs: list[dict[str, np.ndarray] | None] = [None] * len(envs)
    traj: list[list[tuple[dict[str, np.ndarray], int, float]]] = [[] for _ in envs]
    out_obs: list[dict[str, np.ndarray]] = []
    out_act: list[int] = []
    out_ret: list[float] = []
    exact: list[float] = []
    truncated: list[float] = []
    agree = learner_steps = 0
    for i, env in enumerate(envs):
        obs[i], _ = env.reset(seed=int(queue.pop(0)))
    while any(o is not None for o in obs):
        held = {i: o for i, o in enumerate(obs) if o is not None}
        live = list(held)
        batch = {k: np.stack([held[i][k] for i in live]) for k in held[live[0]]}
        learner, _ = model.predict(batch, deterministic=True)
        for j, i in enumerate(live):
            env = envs[i]
            teacher = int(experts[i].act(env.unwrapped))
            own = int(learner[j])
            if rng.random() >= beta:
                action = own
                learner_steps += 1
                agree += int(own == teacher)
            else:
                action = teacher
            o = obs[i]
            nxt, r, term, trunc, info = env.step(action)
            traj[i].append((o, teacher, float(r)))  # type: ignore[arg-type]
            if term or trunc:
                rets = discounted_returns([rr for _, _, rr in traj[i]], gamma)
                for (ob, a, _), g in zip(traj[i], rets, strict=True):
                    out_obs.append(ob)
                    out_act.append(a)
                    out_ret.append(g)
                traj[i] = []
                exact.append(float(bool(info.get("exact_map"))))
                truncated.append(float(bool(trunc) and not term))
                obs[i] = env.reset(seed=int(queue.pop(0)))[0] if queue else None
            else:
                obs[i] = nxt
    for env in envs:
        env.close()
    stats = {
        "episodes": len(exact),
        "exact_map_rate": float(np.mean(exact)),
        "truncated_rate": float(np.mean(truncated)),
        "learner_agreement": agree / learner_steps if learner_steps else None,
    }
    return out_obs, out_act, out_ret, stats


def dagger(
    model: Any,
    env_id: str,
    version: str,
    env_kwargs: dict[str, Any],
    cfg: DaggerConfig,
    seed: int,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Train ``model``'s policy by DAgger from the privileged planner of ``version``.

    Args:
        model: An SB3 PPO model (its policy is fitted in place).
        env_id: The Gymnasium id to roll out on.
        version: The SonarMapping version (its planner is the teacher).
        env_kwargs: The env's keywords (task, split, reward, randomize...).
        cfg: The ``[dagger]`` table.
        seed: Seeds the reset seeds, the mixture's coin and the minibatches.
        progress: A bar per iteration on stderr (on a terminal only).

    Returns:
        One record per iteration: beta, the roll-out's stats, the data set's size and the
        refit's loss and accuracy.
    """
    from agents.cloning import behaviour_clone
    from sonar_env.progress import progress_bar

    rng = np.random.default_rng(seed)
    seeds = episode_seeds(seed, cfg.iterations * cfg.episodes)
    data: dict[str, np.ndarray] = {}
    data_act: list[int] = []
    data_ret: list[float] = []
    history = []
    bar = progress_bar(total=cfg.iterations, desc="dagger", enabled=progress)
    for it in range(cfg.iterations):
        started = time.time()
        beta = 1.0 if it == 0 else cfg.beta_decay**it
        chunk = seeds[it * cfg.episodes : (it + 1) * cfg.episodes]
        o, a, g, stats = rollout(
            model, env_id, version, env_kwargs, chunk, beta, rng, cfg.n_envs, float(model.gamma)
        )
        # Each round's states are stacked once and appended to the set of all rounds.
        states = {k: np.stack([x[k] for x in o]) for k in o[0]}
        data = {k: np.concatenate([data[k], v]) if data else v for k, v in states.items()}
        data_act += a
        data_ret += g
        fits = behaviour_clone(
            model,
            data,
            np.asarray(data_act),
            np.asarray(data_ret, dtype=np.float32),
            cfg.epochs,
            cfg.batch_size,
            int(rng.integers(2**31)),
            cfg.lr,
            cfg.value_weight,
        )
        last = fits[-1] if fits else {}
        record: dict[str, Any] = {"iteration": it, "beta": beta}
        for k, v in stats.items():
            record[f"rollout_{k}"] = None if v is None else round(v, 4)
        record["transitions"] = len(data_act)
        record.update({k: round(v, 4) for k, v in last.items()})
        record["wall_seconds"] = round(time.time() - started, 1)
        history.append(record)
        bar.update(1)
        h = history[-1]
        # One line per round on any stderr: a run of many minutes says where it is.
        print(
            f"dagger {it + 1}/{cfg.iterations}: beta {beta:.3f}, roll-out exact maps "
            f"{h['rollout_exact_map_rate']:.3f}, {h['transitions']} transitions, "
            f"fit accuracy {h.get('accuracy', float('nan')):.3f} ({h['wall_seconds']} s)",
            file=sys.stderr,
            flush=True,
        )
    bar.close()
    return history


def describe(cfg: DaggerConfig) -> dict[str, Any]:
    """The table as the run record stores it."""
    return {"teacher": "expert", **asdict(cfg)}
