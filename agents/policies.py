"""`agents.load_policy`: any baseline, shipped model or saved model, by name or path.

Every object returned has stable-baselines3's
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.
The shipped files live in ``agents/policies/``: ``ppo_<task>`` (PPO on the shadow
reward), ``ppo_infogain_<task>`` (PPO on the ground-truth-free reward, the board's
policy), each a ``.safetensors`` of weights and a ``.policy.json`` that rebuilds the policy
around them (:mod:`agents.policy_files`: nothing is unpickled), ``openloop.json`` (the best
fixed plan per task) and a ``.run.json`` record beside each model. The ``.zip`` each was
converted from stays in the repository (the test that proves the same actions reads it) but
is not installed with the package.

A stable-baselines3 ``.zip`` of your own loads only with ``trusted=True`` (the command
line's ``--trust-policy``): SB3 unpickles the zip, so a crafted one runs any code it holds.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from agents.baselines import BASELINES_V1, OpenLoopPolicy
from agents.policy_files import CONFIG_SUFFIX, load_policy_file, untrusted_zip_error

POLICY_DIR = Path(__file__).parent / "policies"
OPENLOOP_PLANS = POLICY_DIR / "openloop.json"
#: The v0 policy, what ``load_policy("ppo")`` gives without a task.
V0_PPO = POLICY_DIR / f"ppo_sonar{CONFIG_SUFFIX}"
#: Every name :func:`load_policy` knows (besides the path of a policy file).
POLICY_NAMES = (*BASELINES_V1, "openloop", "ppo", "ppo_infogain")


def shipped_model(name: str, task: str | None, version: str = "v1") -> Path:
    """The shipped policy config (``.policy.json``) of ``"ppo"`` or ``"ppo_infogain"``.

    A policy trained on a later version's task (``ppo_v2_cluster``) is that version's; a
    version without its own falls back to v1's (``ppo_cluster``), whose files and actions
    are those the v1 numbers were published with. ``ppo_infogain`` of a task without its
    own is the cluster one.
    """
    if name == "ppo" and task is None:
        return V0_PPO
    if version != "v1":
        own = POLICY_DIR / f"{name}_{version}_{task or 'cluster'}{CONFIG_SUFFIX}"
        if own.exists():
            return own
        cluster = POLICY_DIR / f"{name}_{version}_cluster{CONFIG_SUFFIX}"
        if name == "ppo_infogain" and cluster.exists():
            return cluster  # as v1's: a task without an infogain policy plays cluster's
    path = POLICY_DIR / f"{name}_{task or 'cluster'}{CONFIG_SUFFIX}"
    if name == "ppo_infogain" and not path.exists():
        # Only cluster has an infogain policy of its own: the other tasks play it, as the
        # shipped ppo of multi and room is the cluster policy (docs/agents.md, Training).
        return POLICY_DIR / f"{name}_cluster{CONFIG_SUFFIX}"
    return path


def load_model_file(path: Path, trusted: bool = False) -> Any:
    """A saved policy by path: a ``.policy.json``/``.safetensors``, or an SB3 ``.zip``.

    Args:
        path: The file.
        trusted: Load an SB3 ``.zip``, which unpickles it (only a file you trust).

    Returns:
        The policy, with SB3's ``predict``.

    Raises:
        ValueError: If the file is missing or of another kind, or a ``.zip`` without
            ``trusted`` (:class:`agents.policy_files.PolicyFileError`).
    """
    if path.suffix == ".zip" and path.exists():
        if not trusted:
            raise untrusted_zip_error(path)
        from agents.sb3.models import load_model

        return load_model(path)
    if (path.name.endswith(CONFIG_SUFFIX) or path.suffix == ".safetensors") and path.exists():
        return load_policy_file(path)
    raise ValueError(
        f"policy {str(path)!r} is neither one of {', '.join(POLICY_NAMES)} nor an existing "
        f"{CONFIG_SUFFIX}, .safetensors or stable-baselines3 .zip, nor module:function"
    )


def openloop_plan(task: str) -> list[int]:
    """The shipped open-loop plan of ``task`` (searched on its train split).

    Raises:
        ValueError: If no plan is shipped for ``task``.
    """
    plans = json.loads(OPENLOOP_PLANS.read_text()) if OPENLOOP_PLANS.exists() else {}
    if task not in plans:
        raise ValueError(
            f"no open-loop plan for task {task!r} in {OPENLOOP_PLANS} "
            f"(has {sorted(plans)}): run `python -m agents.openloop --task {task}`"
        )
    return [int(a) for a in plans[task]["plan"]]


def load_policy(
    name_or_path: str | Path,
    task: str | None = None,
    seed: int = 0,
    trusted: bool = False,
    version: str = "v1",
) -> Any:
    """A policy with SB3's ``predict``, by name or by the path of a saved model.

    Args:
        name_or_path: static, random, heuristic, nbv, openloop, ppo, ppo_infogain, a
            ``.policy.json`` (or its ``.safetensors``) written by :mod:`agents.policy_files`,
            a ``.zip`` saved by stable-baselines3 (with ``trusted=True`` only), or a user's
            ``module:function`` (:func:`load_plugin`).
        task: The v1 task (cluster, multi, room): picks the shipped model and the open-loop
            plan. ``"ppo"`` without a task is v0's shipped PPO.
        seed: Seed of the random baseline.
        trusted: Allow an SB3 ``.zip``: loading one unpickles it, which runs any code a
            crafted file holds (the command line's ``--trust-policy``).
        version: The SonarMapping version the shipped ``ppo``/``ppo_infogain`` is for (a
            version's own policy where one is shipped, else v1's: :func:`shipped_model`).

    Returns:
        The policy (a baseline of :mod:`agents.baselines`, an SB3 policy, or with
        ``trusted`` an SB3 model).

    Raises:
        ValueError: If the name is unknown or its file is missing, with what to do instead;
            :class:`agents.policy_files.PolicyFileError` for an SB3 zip without ``trusted``
            or a malformed policy file.
    """
    name = str(name_or_path)
    if is_plugin(name):
        return load_plugin(name, task)
    if name in BASELINES_V1:
        return BASELINES_V1[name](seed=seed)
    if name == "openloop":
        if task is None:
            raise ValueError("load_policy('openloop') needs task= (cluster, multi or room)")
        return OpenLoopPolicy(openloop_plan(task))
    if name in ("ppo", "ppo_infogain"):
        path = shipped_model(name, task, version)
        if not path.exists():
            raise ValueError(
                f"no shipped {name} policy for task {task!r} ({path} is missing): train one "
                f"with `sonar-env train --env v1 --task {task or 'cluster'}"
                f"{' --reward infogain' if name == 'ppo_infogain' else ''} --out DIR`"
            )
        return load_policy_file(path)
    return load_model_file(Path(name), trusted=trusted)


#: ``package.module:function``: dotted identifiers, one colon, an identifier.
_PLUGIN = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")


def is_plugin(name: str) -> bool:
    """Whether ``name`` names a user's policy factory, ``module:function``."""
    return _PLUGIN.fullmatch(name) is not None


def load_plugin(spec: str, task: str | None) -> Any:
    """A user's policy: import ``module``, call ``function(task)``, check it has ``predict``.

    The module is found on ``sys.path`` (``PYTHONPATH``), as ``python -m`` finds one; it is
    the user's own code, named on their command line.

    Args:
        spec: ``module:function``, e.g. ``my_pkg.my_module:make_policy``.
        task: The task the policy plays, passed to ``function``.

    Returns:
        What ``function`` returned: anything with SB3's
        ``predict(obs, state, episode_start, deterministic) -> (action, state)``.

    Raises:
        ValueError: If the module cannot be imported, has no such function, or the object
            returned has no callable ``predict``.
    """
    import importlib

    module_name, func_name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ValueError(
            f"policy {spec!r}: cannot import {module_name!r} ({exc}); put its folder on PYTHONPATH"
        ) from None
    factory = getattr(module, func_name, None)
    if not callable(factory):
        raise ValueError(f"policy {spec!r}: {module_name} has no function {func_name!r}")
    policy = factory(task)
    if not callable(getattr(policy, "predict", None)):
        raise ValueError(
            f"policy {spec!r}: {func_name}({task!r}) returned {type(policy).__name__}, which "
            "has no predict(obs, state, episode_start, deterministic)"
        )
    return policy
