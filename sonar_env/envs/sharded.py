"""The batched env split over processes: one batched shard per core (v0's or v1's).

A batched step is a few milliseconds of work per shard and its results pickle in about a
tenth of a millisecond, so the pipe costs little. The first shard runs in the calling
process, the others in worker processes, all at once. This is what
``gymnasium.make_vec(..., vectorization_mode="vector_entry_point", workers=W)`` returns for
``W > 1``; ``W = 1`` gives the in-process batched env.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import traceback
from multiprocessing.connection import Connection
from typing import Any, NamedTuple

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from sonar_env.envs.vector import VectorStep, reset_arguments


def _worker(conn: Connection, num_envs: int, kwargs: dict[str, Any], batched: Any) -> None:
    """Host one shard: answer ``(command, data)`` messages until "close".

    A failing command is answered with its error and the worker serves on, as the shard
    in the parent process does; only a failed construction ends it.
    """
    from sonar_env.blas import single_thread_blas

    single_thread_blas()  # one core per shard: BLAS threads would fight the other shards
    try:
        env = batched(num_envs, **kwargs)
    except Exception as error:
        conn.send(("error", _describe(error)))
        conn.close()
        return
    conn.send(("ok", None))  # ready
    try:
        while True:
            command, data = conn.recv()
            if command == "close":
                conn.send(("ok", None))
                break
            try:
                if command == "step":
                    answer: Any = _pack_final_obs(env.step(data))
                elif command == "reset":
                    answer = env.reset(**data)
                else:
                    raise ValueError(f"unknown command {command!r}")
            except Exception as error:  # reported; the parent raises it
                conn.send(("error", _describe(error)))
            else:
                conn.send(("ok", answer))
    except (KeyboardInterrupt, EOFError):
        pass  # the parent went away or is being interrupted: nothing to report to
    finally:
        env.close()
        conn.close()


def _describe(error: Exception) -> str:
    return f"{type(error).__name__}: {error}\n{traceback.format_exc()}"


class ShardedVectorEnv(VectorEnv):
    """``num_envs`` SonarMapping envs as ``workers`` batched shards, one process each.

    Shard 0 is stepped in this process while the other shards step in theirs.

    Sub-env ``i`` is the batched env's sub-env ``i``: ``reset(seed=s)`` seeds it ``s + i``
    whichever shard holds it, so the episodes are those of one
    :class:`~sonar_env.envs.v0.batched.BatchedSonarMappingEnv` of ``num_envs``, observations,
    rewards and infos concatenated in sub-env order: captures, supports, maps, rewards and
    infos bit for bit, the optional ``image`` to float32 rounding (the batched solve's
    BLAS products round by batch size; a support could differ only on a near tie, as
    between the batched env and a ``SyncVectorEnv``). Spaces, autoreset (``NEXT_STEP``)
    and arguments are the batched env's; ``workers`` must not exceed ``num_envs``. A
    SAME_STEP ``final_obs`` holds zeros in the rows ``_final_obs`` masks out (each shard
    sends its ended rows alone), as the batched v1 env writes it.

    ``batched`` is the class of a shard:
    :class:`~sonar_env.envs.active_batched.BatchedActiveMappingEnv` for SonarMapping-v1 and
    later (v0 passes its own batched env).

    Shard 0 uses this process's BLAS setting (:func:`sonar_env.blas.single_thread_blas`
    for one thread); the workers run BLAS on one thread each.

    Raises:
        ValueError: On bad ``num_envs``, ``workers`` or actions (checked before any shard
            steps).
        RuntimeError: When a worker fails (its traceback is in the message). A step that
            failed in some shards leaves them out of step with the others: the env then
            refuses to go on until it is closed and made anew.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (VectorEnv declares it so)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int,
        *,
        workers: int = 2,
        context: str | None = None,
        batched: Any,
        **kwargs: Any,
    ) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if int(workers) != workers or not 1 <= workers <= num_envs:
            raise ValueError(
                f"workers must be an integer in [1, num_envs={num_envs}], got {workers!r}"
            )
        workers = int(workers)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.closed = False
        self._broken: str | None = None
        # Shard w holds sub-envs bounds[w]:bounds[w + 1], as even as the split allows.
        self._bounds = [round(w * self.num_envs / workers) for w in range(workers + 1)]
        self._sizes = [hi - lo for lo, hi in itertools.pairwise(self._bounds)]
        ctx = mp.get_context(context)
        self._conns: list[Connection] = []
        self._processes: list[Any] = []
        try:
            for w in range(1, workers):
                parent, child = ctx.Pipe()
                size = self._bounds[w + 1] - self._bounds[w]
                process = ctx.Process(  # type: ignore[attr-defined]
                    target=_worker, args=(child, size, kwargs, batched), name=f"sonar-shard-{w}"
                )
                process.daemon = True
                self._conns.append(parent)
                self._processes.append(process)
                process.start()
                child.close()
            # Built while the workers build theirs; the workers' spaces are the same.
            self._local: Any = batched(self._bounds[1], **kwargs)
            self._receive_all()
        except BaseException:
            self.close_extras()
            self.closed = True
            raise
        # The shards' autoreset mode (v1's batched env also runs SAME_STEP).
        self.metadata = {**type(self).metadata, **getattr(self._local, "metadata", {})}
        self.single_observation_space = self._local.single_observation_space
        self.single_action_space = self._local.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``), as the batched env."""
        # Checked and split here, so that every shard resets or none does.
        seeds, mask, rest = reset_arguments(seed, options, self.num_envs)
        requests: list[dict[str, Any]] = [
            {"seed": seeds[lo:hi], "options": {**rest, "reset_mask": mask[lo:hi]}}
            for lo, hi in itertools.pairwise(self._bounds)
        ]
        return join_resets(self._run("reset", requests), self._sizes)

    def step(self, actions: NDArray[Any]) -> VectorStep:
        """Step every shard at once and concatenate the results in sub-env order."""
        # Checked here, before any shard steps: a shard refusing its slice would leave
        # the others a step ahead.
        actions = self._local.check_actions(actions, self.num_envs)
        try:
            results = self._run(
                "step", [actions[lo:hi] for lo, hi in itertools.pairwise(self._bounds)]
            )
        except BaseException as error:
            self._broken = f"a step failed ({type(error).__name__}: {error})"
            raise
        return join_steps(results, self._sizes)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the local shard and stop the workers (each closes its own)."""
        if getattr(self, "_local", None) is not None:
            self._local.close()
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass  # that worker is already gone
        for conn, process in zip(self._conns, self._processes, strict=True):
            try:
                if conn.poll(10):
                    conn.recv()
            except (EOFError, OSError):
                pass
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
            conn.close()

    def _run(self, command: str, requests: list[Any]) -> list[Any]:
        """Send each worker its request, run shard 0's here meanwhile, gather all answers."""
        if self._broken is not None:
            raise RuntimeError(
                f"this ShardedVectorEnv is out of step: {self._broken}; close it and make a new one"
            )
        for w, (conn, request) in enumerate(zip(self._conns, requests[1:], strict=True), 1):
            try:
                conn.send((command, request))
            except OSError:  # BrokenPipeError among them
                raise RuntimeError(
                    f"shard {w} (process {self._processes[w - 1].pid}) is gone: "
                    "close this env and make a new one"
                ) from None
        try:
            local: Any = (
                _pack_final_obs(self._local.step(requests[0]))
                if command == "step"
                else self._local.reset(**requests[0])
            )
        except BaseException:
            # Read the workers' answers anyway, or the next call would get these; a dead
            # worker must not hide the error being raised.
            for conn in self._conns:
                try:
                    conn.recv()
                except (EOFError, OSError):
                    pass
            raise
        return [local, *self._receive_all()]

    def _receive_all(self) -> list[Any]:
        """Every worker's answer, in shard order; a worker's error is raised here."""
        answers = []
        for w, conn in enumerate(self._conns, start=1):
            try:
                status, payload = conn.recv()
            except EOFError:
                raise RuntimeError(
                    f"shard {w} (process {self._processes[w - 1].pid}) died without answering"
                ) from None
            answers.append((status, payload))
        errors = [f"shard {w}: {p}" for w, (s, p) in enumerate(answers, start=1) if s == "error"]
        if errors:
            raise RuntimeError("a worker of ShardedVectorEnv failed:\n" + "\n".join(errors))
        return [payload for _, payload in answers]


class _Rows(NamedTuple):
    """Some rows of a shard's per-sub-env array; its other rows are zeros."""

    rows: NDArray[np.intp]
    values: NDArray[Any]


def _pack_final_obs(answer: VectorStep) -> VectorStep:
    """A shard's step answer with only the ended rows of ``info["final_obs"]``.

    A SAME_STEP ``final_obs`` is as large as the observation and holds zeros but in the
    rows ``_final_obs`` masks in (the batched v1 env writes it so), a few per step: sending
    those rows alone halves what goes through a worker's pipe, and :func:`_concat` then
    copies those rows alone into the zeros of the whole batch's ``final_obs``.
    """
    info = answer[4]
    if "final_obs" not in info or "_final_obs" not in info:
        return answer
    rows = np.flatnonzero(info["_final_obs"])

    def pack(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: pack(v) for k, v in value.items()}
        return _Rows(rows, np.asarray(value)[rows])

    return (*answer[:4], {**info, "final_obs": pack(info["final_obs"])})


def join_resets(
    results: list[tuple[dict[str, Any], dict[str, Any]]], sizes: list[int]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The shards' ``reset`` results, in sub-env order, as one vector env's."""
    return _concat([r[0] for r in results], sizes), _concat([r[1] for r in results], sizes)


def join_steps(results: list[Any], sizes: list[int]) -> VectorStep:
    """The shards' ``step`` results, in sub-env order, as one vector env's."""
    obs, reward, terminated, truncated, info = zip(*results, strict=True)
    return (
        _concat(list(obs), sizes),
        np.concatenate(reward),
        np.concatenate(terminated),
        np.concatenate(truncated),
        _concat(list(info), sizes),
    )


def _concat(parts: list[dict[str, Any]], sizes: list[int]) -> dict[str, Any]:
    """Concatenate the shards' dicts of per-sub-env arrays along the sub-env axis.

    A key that only some shards returned (a SAME_STEP ``final_obs``, nested dicts
    included) is filled with zeros for the others, whose ``_key`` mask is then False; so
    are the rows a shard sent as :class:`_Rows` did not name.
    """
    keys = list(dict.fromkeys(k for p in parts for k in p))
    out: dict[str, Any] = {}
    for key in keys:
        template = next(p[key] for p in parts if key in p)
        if isinstance(template, dict):
            out[key] = _concat([p.get(key, {}) for p in parts], sizes)
            continue
        if any(isinstance(p.get(key), _Rows) for p in parts):
            out[key] = _scatter([p.get(key) for p in parts], sizes)
            continue
        template = np.asarray(template)
        out[key] = np.concatenate(
            [
                p[key] if key in p else np.zeros((n, *template.shape[1:]), dtype=template.dtype)
                for p, n in zip(parts, sizes, strict=True)
            ]
        )
    return out


def _scatter(parts: list[Any], sizes: list[int]) -> NDArray[Any]:
    """The shards' arrays, whole or as :class:`_Rows` (None: all zeros), in one array."""
    template = next(
        p.values if isinstance(p, _Rows) else np.asarray(p) for p in parts if p is not None
    )
    out = np.zeros((sum(sizes), *template.shape[1:]), dtype=template.dtype)
    lo = 0
    for part, n in zip(parts, sizes, strict=True):
        if isinstance(part, _Rows):
            out[lo + part.rows] = part.values
        elif part is not None:
            out[lo : lo + n] = part
        lo += n
    return out
