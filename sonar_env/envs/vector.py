"""What every batched env shares: its step's type and the checks of its arguments."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sonar_env.robot import Action

#: What a vector env's step returns: observations, rewards, terminated, truncated, infos.
VectorStep = tuple[
    dict[str, NDArray[Any]],
    NDArray[np.float64],
    NDArray[np.bool_],
    NDArray[np.bool_],
    dict[str, Any],
]


def check_actions(actions: Any, num_envs: int, discrete: bool) -> NDArray[Any]:
    """``actions`` as an array, checked before anything is stepped.

    Raises:
        ValueError: If there is not one action per sub-env, or a discrete one is not an
            integer in the action range.
    """
    a = np.asarray(actions)
    if a.shape[:1] != (num_envs,):
        raise ValueError(
            f"actions must have a leading axis of num_envs={num_envs}, got shape {a.shape}"
        )
    if discrete and not np.all((a >= 0) & (a < len(Action)) & (a == np.rint(a))):
        raise ValueError(f"actions must be integers in [0, {len(Action) - 1}], got {actions!r}")
    return a


def reset_arguments(
    seed: int | list[int | None] | None, options: dict[str, Any] | None, num_envs: int
) -> tuple[list[int | None], NDArray[np.bool_], dict[str, Any]]:
    """``reset``'s arguments per sub-env: seeds, the reset mask, and the other options.

    Sub-env ``i`` of an int ``seed`` gets ``seed + i``, as in ``SyncVectorEnv``; no
    ``reset_mask`` resets every sub-env.

    Raises:
        ValueError: If a seed list or the mask does not have one entry per sub-env.
    """
    if seed is None:
        seeds: list[int | None] = [None] * num_envs
    elif isinstance(seed, int):
        seeds = [seed + i for i in range(num_envs)]
    else:
        seeds = list(seed)
        if len(seeds) != num_envs:
            raise ValueError(
                f"seed as a list needs one seed per sub-env ({num_envs}), got {len(seeds)}"
            )
    options = dict(options or {})
    mask = options.pop("reset_mask", None)
    if mask is None:
        mask = np.ones(num_envs, dtype=bool)
    elif not (
        isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (num_envs,)
    ):
        raise ValueError(f"options['reset_mask'] must be a bool array of shape ({num_envs},)")
    return seeds, mask, options


def check_batch_arguments(
    name: str, num_envs: int, max_episode_steps: int | None, kwargs: dict[str, Any]
) -> None:
    """The checks every batched env makes of its arguments before building anything.

    Raises:
        ValueError: On a bad ``num_envs`` or ``max_episode_steps``, a ``render_mode`` (a
            batch does not render) or a ``backend`` (a batch is simulated).
    """
    if int(num_envs) != num_envs or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if max_episode_steps is not None and (
        int(max_episode_steps) != max_episode_steps or max_episode_steps < 1
    ):
        raise ValueError(
            f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}"
        )
    if kwargs.get("render_mode") is not None:
        raise ValueError(f"{name} does not render: use vectorization_mode='sync' to render")
    if kwargs.get("backend") is not None:
        raise ValueError(
            f"{name} simulates its captures: a backend needs vectorization_mode='sync'"
        )
