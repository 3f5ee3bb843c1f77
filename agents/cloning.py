"""Behaviour cloning: fit a policy network to a teacher's actions (and weakly its returns).

Used by :mod:`agents.train` (cloning a baseline's demonstrations before PPO) and
:mod:`agents.dagger` (refitting on the aggregated, teacher-labelled states).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def discounted_returns(rewards: list[float], gamma: float) -> list[float]:
    """Each step's discounted return to the end of its episode, in step order."""
    ret, out = 0.0, []
    for r in reversed(rewards):
        ret = r + gamma * ret
        out.append(ret)
    return out[::-1]


def behaviour_clone(
    model: Any,
    obs: dict[str, np.ndarray],
    actions: np.ndarray,
    returns: np.ndarray,
    epochs: int,
    batch_size: int,
    seed: int,
    lr: float = 1e-3,
    value_weight: float = 0.05,
) -> list[dict[str, float]]:
    """Fit the policy to the teacher's actions, and (weakly) the value head to its returns.

    The value term is kept small: the features are shared, and a value loss on returns of
    several units would otherwise drown the cross-entropy (a first try did: the cloned
    policy played one action whatever it saw).

    Returns:
        Per epoch: the mean cross-entropy, value loss and action accuracy.
    """
    import torch
    from stable_baselines3.common.utils import obs_as_tensor

    policy = model.policy
    optimiser = torch.optim.Adam(policy.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    history = []
    n = len(actions)
    for _ in range(epochs):
        order = rng.permutation(n)
        ce_sum = v_sum = hits = 0.0
        for lo in range(0, n, batch_size):
            idx = order[lo : lo + batch_size]
            batch = obs_as_tensor({k: v[idx] for k, v in obs.items()}, policy.device)
            act = torch.as_tensor(actions[idx], device=policy.device)
            ret = torch.as_tensor(returns[idx], device=policy.device)
            dist = policy.get_distribution(batch)
            ce = -dist.log_prob(act).mean()
            value = policy.predict_values(batch).flatten()
            vloss = torch.nn.functional.mse_loss(value, ret)
            loss = ce + value_weight * vloss
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
            optimiser.step()
            ce_sum += ce.item() * len(idx)
            v_sum += vloss.item() * len(idx)
            hits += float((dist.distribution.probs.argmax(dim=1) == act).sum())
        history.append({"cross_entropy": ce_sum / n, "value_loss": v_sum / n, "accuracy": hits / n})
    return history
