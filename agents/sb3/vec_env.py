"""stable-baselines3's ``VecEnv`` on top of a Gymnasium vector env (the batched sonar envs).

SB3 does not take a Gymnasium ``VectorEnv``: its ``DummyVecEnv`` of single envs runs each
sub-env's acquisition, solve and fusion one at a time, while the batched env does them in
one call for all. :class:`GymnasiumVecEnvAdapter` gives SB3 the batched env with SB3's
own semantics:

* auto-reset in the same step: the Gymnasium env autoresets ``NEXT_STEP`` (the step after
  an episode ends resets it), SB3 wants the reset observation returned by the step that
  ended the episode. The adapter resets the sub-envs that ended right away, with
  ``reset(options={"reset_mask": done})``, which clears their pending autoreset;
* ``infos`` as a list of one dict per sub-env, with ``"TimeLimit.truncated"`` at every step
  and ``"terminal_observation"`` at an episode's end, as ``DummyVecEnv`` writes them;
* ``seed(s)`` seeds sub-env ``i`` with ``s + i`` at the next ``reset()``, as SB3's
  ``make_vec_env``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from sonar_env.envs import ENV_IDS, VERSIONS


def _info_list(info: dict[str, Any], n: int, rows: list[int] | None = None) -> list[dict[str, Any]]:
    """A vector env's batched info (arrays with ``_key`` masks) as one dict per sub-env.

    ``rows``: only these sub-envs, in this order (None: all ``n``).
    """
    rows = list(range(n)) if rows is None else rows
    keys: list[str] = []
    columns: list[list[Any]] = []
    masks: list[list[bool] | None] = []
    for key, value in info.items():
        if key.startswith("_") and key[1:] in info:
            continue
        mask = info.get(f"_{key}")
        if isinstance(value, dict):
            nested = _info_list(value, n, rows)
            items: list[Any] = [None] * n
            for i, sub in zip(rows, nested, strict=True):
                items[i] = sub
        else:
            # tolist() turns a numeric array into Python numbers in one call; object arrays
            # (tuples of masks) and other values are taken item by item.
            arr = np.asarray(value) if not isinstance(value, np.ndarray) else value
            items = arr.tolist() if arr.dtype != object else list(arr)
        keys.append(key)
        columns.append(items)
        # A mask that keeps every row (the batched envs' usual info) needs no test per row.
        kept = None if mask is None else np.asarray(mask, dtype=bool)
        masks.append(None if kept is None or kept.all() else kept.tolist())
    if all(m is None for m in masks):
        # One dict per row from the columns' items, in the info's key order.
        if len(rows) == n and rows == list(range(n)):
            return [dict(zip(keys, values, strict=True)) for values in zip(*columns, strict=True)]
        return [dict(zip(keys, [c[i] for c in columns], strict=True)) for i in rows]
    out: list[dict[str, Any]] = [{} for _ in rows]
    for key, items, keep in zip(keys, columns, masks, strict=True):
        for j, i in enumerate(rows):
            if keep is None or keep[i]:
                out[j][key] = items[i]
    return out


class GymnasiumVecEnvAdapter(VecEnv):
    """A Gymnasium ``VectorEnv`` (autoreset ``NEXT_STEP``, ``reset_mask``) as an SB3 ``VecEnv``.

    Args:
        venv: A vector env whose ``reset`` takes ``options={"reset_mask": mask}``, such as
            ``gym.make_vec("sonar_env/SonarMapping-v0", num_envs=N,
            vectorization_mode="vector_entry_point")``.

    Raises:
        ValueError: If ``venv`` does not autoreset ``NEXT_STEP`` (the only mode whose
            pending reset a masked reset can take over).
    """

    def __init__(self, venv: VectorEnv) -> None:
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"the adapter needs a vector env that autoresets NEXT_STEP or SAME_STEP, got "
                f"{mode}: make it with vectorization_mode='vector_entry_point'"
            )
        self.venv = venv
        self._same_step = mode == AutoresetMode.SAME_STEP
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: NDArray[Any] | None = None
        self._keys = (
            list(venv.single_observation_space.spaces)
            if isinstance(venv.single_observation_space, gym.spaces.Dict)
            else None
        )

    # ------------------------------------------------------------------ SB3 VecEnv API
    def reset(self) -> Any:
        """Reset every sub-env, with the seeds and options given since the last reset."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options and self._options[0] else None
        if any(o != self._options[0] for o in self._options):
            raise ValueError("the batched env takes one options dict for all its sub-envs")
        # The batched envs take one seed per sub-env (VectorEnv's annotation says int only).
        obs, info = self.venv.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self.reset_infos = _info_list(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        """Remember the actions for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step the batch; the sub-envs that ended are reset at once (SB3's auto-reset)."""
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(): call step(actions)")
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = np.logical_or(terminated, truncated)
        final_keys = ("final_obs", "_final_obs", "final_info", "_final_info")
        cut = truncated & ~terminated
        step_info = {k: v for k, v in info.items() if k not in final_keys}
        # SB3's key, last in each dict as DummyVecEnv adds it, on every row.
        step_info.pop("TimeLimit.truncated", None)
        step_info.pop("_TimeLimit.truncated", None)
        step_info["TimeLimit.truncated"] = cut
        infos = _info_list(step_info, self.num_envs)
        time_limit = cut.tolist()
        if dones.any() and self._same_step:
            # The env reset them inside its step: the info rows are the new episodes' reset
            # infos, the ended episodes' last observation and info are in final_obs/info.
            rows = np.flatnonzero(dones).tolist()
            final = _info_list(info["final_info"], self.num_envs, rows)
            for j, sub in zip(rows, final, strict=True):
                self.reset_infos[j] = infos[j]
                sub["TimeLimit.truncated"] = time_limit[j]
                sub["terminal_observation"] = self._sub_obs(info["final_obs"], j)
                infos[j] = sub
        elif dones.any():
            for j in np.flatnonzero(dones).tolist():
                infos[j]["terminal_observation"] = self._sub_obs(obs, j)
            obs, reset_info = self.venv.reset(options={"reset_mask": dones.astype(bool)})
            rows = np.flatnonzero(dones).tolist()
            for j, sub in zip(rows, _info_list(reset_info, self.num_envs, rows), strict=True):
                self.reset_infos[j] = sub
        return obs, np.asarray(reward, dtype=np.float32), dones, infos

    def close(self) -> None:
        """Close the vector env (its worker processes, if sharded)."""
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each sub-env, or of the vector env where sub-envs are not at hand."""
        idx = self._get_indices(indices)
        subs = getattr(self.venv, "envs", None)
        if subs is not None and not hasattr(self.venv, attr_name):
            return [getattr(subs[i], attr_name) for i in idx]
        return [getattr(self.venv, attr_name) for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the vector env (its sub-envs share one configuration)."""
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of each sub-env held in this process.

        Raises:
            AttributeError: If the vector env keeps no sub-envs in this process (sharded).
        """
        subs = getattr(self.venv, "envs", None)
        if subs is None:
            raise AttributeError(
                f"env_method({method_name!r}): {type(self.venv).__name__} keeps no sub-envs "
                "in this process; use workers=1"
            )
        return [
            getattr(subs[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """The batched sub-envs carry no Gymnasium wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The batched env does not render."""
        return [None for _ in range(self.num_envs)]

    # ------------------------------------------------------------------ helpers
    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def _sub_obs(self, obs: Any, i: int) -> Any:
        if self._keys is None:
            return np.array(obs[i])
        return {k: np.array(obs[k][i]) for k in self._keys}


def make_vec_env(
    env_id: str,
    n_envs: int,
    seed: int | None = 0,
    workers: int = 1,
    torch_threads: int | None = 1,
    **env_kwargs: Any,
) -> GymnasiumVecEnvAdapter:
    """An SB3 ``VecEnv`` of ``n_envs`` sub-envs stepped as one batch (and sharded).

    Backed by ``gym.make_vec(env_id, num_envs=n_envs,
    vectorization_mode="vector_entry_point", workers=workers, **env_kwargs)``. Sub-env
    ``i``'s first episode is seeded ``seed + i``, as SB3's ``make_vec_env`` seeds its
    ranks; episodes, rewards and dones are those of a ``DummyVecEnv`` of ``gym.make``
    envs seeded the same way.

    It also sets torch to ``torch_threads`` intra-op threads (one by default), since a plain
    ``PPO("MultiInputPolicy", env)`` on it is what users write first: with torch's default
    of a thread per core, its threads spin against the env on a small machine, and on the
    shared 2-core one it trained 10x slower (2.5 against 26 env steps/s, issue 23).

    Args:
        env_id: A registered id with a ``vector_entry_point`` (``sonar_env/SonarMapping-v0``
            or ``-v1``).
        n_envs: Number of sub-envs.
        seed: Seed of sub-env 0 (None: unseeded).
        workers: Processes to shard the batch over, this one included (1: in-process).
        torch_threads: ``torch.set_num_threads`` of this process (None: leave torch as it is).
        **env_kwargs: Keywords of the env (``task=``, ``split=``, ``reward=``, ...).

    Returns:
        The adapter, not yet reset (SB3 resets it when learning starts).

    Raises:
        ValueError: If ``env_id`` has no vector entry point, or ``n_envs``/``workers`` are
            not positive integers.
    """
    import sonar_env  # noqa: F401  (registers the sonar_env/ ids)

    if int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    if torch_threads is not None:
        if int(torch_threads) != torch_threads or torch_threads < 1:
            raise ValueError(
                f"torch_threads must be a positive integer or None, got {torch_threads!r}"
            )
        import torch

        torch.set_num_threads(int(torch_threads))
    spec = gym.spec(env_id)
    if spec.vector_entry_point is None:
        raise ValueError(
            f"{env_id} has no vector_entry_point: use SB3's make_vec_env (DummyVecEnv) for it"
        )
    kwargs = dict(env_kwargs)
    if workers != 1:
        kwargs["workers"] = workers
    if env_id in {ENV_IDS[v] for v in VERSIONS}:
        # The batched env (v1 and later) resets ended episodes inside the step, as SB3 wants: one
        # batched step per SB3 step instead of a step and a masked reset.
        kwargs.setdefault("autoreset_mode", AutoresetMode.SAME_STEP)
    venv = gym.make_vec(
        env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point", **kwargs
    )
    adapter = GymnasiumVecEnvAdapter(venv)
    if seed is not None:
        adapter.seed(int(seed))
    return adapter
