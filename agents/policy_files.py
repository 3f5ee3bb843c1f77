"""Policy files that load without running code: weights in safetensors, the rest in JSON.

A stable-baselines3 ``.zip`` keeps its policy class, spaces and schedules as cloudpickle
in its ``data`` entry, and ``PPO.load`` unpickles them: a crafted zip runs any code it
holds (issue 24). The shipped policies are therefore stored as two files instead:

- ``NAME.safetensors``: the policy's state dict (safetensors is a JSON header and raw
  tensor bytes, no pickle);
- ``NAME.policy.json``: what rebuilds the policy object around those weights: its class,
  its observation and action spaces, ``net_arch``, the activation and the features
  extractor with its kwargs, each class named from a fixed list, never imported by name
  from the file, plus the weights' SHA-256.

Usage::

    from agents.policy_files import load_policy_file
    policy = load_policy_file("agents/policies/ppo_cluster.policy.json")
    action, _ = policy.predict(obs, deterministic=True)

Convert a zip you trust (this unpickles it, so only one you made or checked)::

    python -m agents.policy_files agents/policies/ppo_cluster.zip [MORE.zip ...]

which writes ``ppo_cluster.safetensors`` and ``ppo_cluster.policy.json`` beside it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sonar_env.errors import SonarEnvError

#: The ``format`` key of a ``.policy.json``, and the version this module writes and reads.
FORMAT = "sonar-env-policy"
FORMAT_VERSION = 1
#: The suffix of a policy's JSON config (its weights: the same stem, ``.safetensors``).
CONFIG_SUFFIX = ".policy.json"


class PolicyFileError(SonarEnvError, ValueError):
    """A policy file that is malformed, or that would run code if loaded."""


def untrusted_zip_error(path: Path, flag: str = "--trust-policy") -> PolicyFileError:
    """The refusal of a stable-baselines3 ``.zip`` loaded without ``trusted=True``.

    Args:
        path: The zip that was asked for.
        flag: How the caller opts in (``--trust-policy`` on the command line).

    Returns:
        The error to raise, whose message says why and what to do.
    """
    return PolicyFileError(
        f"{path} is a stable-baselines3 zip, and loading one unpickles it: a crafted zip "
        f"runs any code it holds. Load it only if you made it or trust its source, with "
        f"{flag} (load_policy(path, trusted=True)), or convert it once with "
        f"`python -m agents.policy_files {path}` and load the {CONFIG_SUFFIX} it writes"
    )


def add_trust_argument(parser: argparse.ArgumentParser) -> None:
    """The ``--trust-policy`` flag of the commands that take a policy path."""
    parser.add_argument(
        "--trust-policy",
        action="store_true",
        help="allow a stable-baselines3 .zip policy: loading one unpickles it, which runs any "
        "code a crafted file holds, so only a file you made or trust (default: refused; "
        "shipped policies and .policy.json files need no flag)",
    )


def _policy_classes() -> dict[str, type]:
    from stable_baselines3.common.policies import (
        ActorCriticCnnPolicy,
        ActorCriticPolicy,
        MultiInputActorCriticPolicy,
    )

    return {
        c.__name__: c
        for c in (ActorCriticPolicy, ActorCriticCnnPolicy, MultiInputActorCriticPolicy)
    }


def _features_extractors() -> dict[str, type]:
    from stable_baselines3.common.torch_layers import (
        CombinedExtractor,
        FlattenExtractor,
        NatureCNN,
    )

    from agents.sb3.features import MapFeatures

    return {c.__name__: c for c in (MapFeatures, CombinedExtractor, FlattenExtractor, NatureCNN)}


def _activations() -> dict[str, type]:
    from torch import nn

    return {c.__name__: c for c in (nn.Tanh, nn.ReLU, nn.ELU, nn.LeakyReLU, nn.GELU, nn.SiLU)}


def _lookup(table: dict[str, type], name: Any, what: str, path: Path) -> type:
    if not isinstance(name, str) or name not in table:
        raise PolicyFileError(
            f"{path}: {what} {name!r} is not one this loader rebuilds ({', '.join(table)})"
        )
    return table[name]


def space_to_json(space: gym.Space) -> dict[str, Any]:
    """A Box, Discrete or Dict space as plain JSON (a Dict keeps its key order).

    Args:
        space: The space.

    Returns:
        Its JSON form, read back by :func:`space_from_json`.

    Raises:
        PolicyFileError: On another kind of space.
    """
    if isinstance(space, gym.spaces.Dict):
        return {"type": "Dict", "spaces": [[k, space_to_json(s)] for k, s in space.spaces.items()]}
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        # Exact float values: JSON floats round-trip float64, and so float32, bit for bit.
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": _bound(space.low),
            "high": _bound(space.high),
        }
    raise PolicyFileError(f"cannot store a {type(space).__name__} space in a policy file")


def _bound(values: np.ndarray) -> float | list[Any]:
    # One number when every element is equal (an image's 0..255), so the config stays small.
    flat = values.astype(np.float64)
    if flat.size and np.all(flat == flat.flat[0]):
        return float(flat.flat[0])
    return list(flat.tolist())


def space_from_json(obj: Any, path: Path) -> gym.Space:
    """The space :func:`space_to_json` wrote.

    Args:
        obj: The JSON value.
        path: The file it came from (for the message).

    Returns:
        The space.

    Raises:
        PolicyFileError: If the value is not a space this module writes.
    """
    kind = obj.get("type") if isinstance(obj, dict) else None
    try:
        if kind == "Dict":
            # A list of pairs, not a mapping: gym.spaces.Dict sorts a mapping's keys, and the
            # features extractor's input order must stay the trained one.
            return gym.spaces.Dict([(str(k), space_from_json(s, path)) for k, s in obj["spaces"]])
        if kind == "Discrete":
            return gym.spaces.Discrete(_int(obj["n"]), start=_int(obj["start"]))
        if kind == "Box":
            dtype = np.dtype(obj["dtype"])
            if dtype.kind not in "fiu":
                raise ValueError(f"dtype {dtype} is not numeric")
            shape = tuple(_int(n) for n in obj["shape"])
            low = np.broadcast_to(np.asarray(obj["low"], dtype=np.float64), shape).astype(dtype)
            high = np.broadcast_to(np.asarray(obj["high"], dtype=np.float64), shape).astype(dtype)
            return gym.spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyFileError(f"{path}: a bad {kind} space ({exc})") from None
    raise PolicyFileError(f"{path}: unknown space type {kind!r} (Box, Discrete or Dict)")


def _int(value: Any) -> int:
    # bool is an int to Python; a space size of `true` is a broken file, not 1.
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"expected an integer, got {value!r}")
    return value


def policy_config(policy: Any) -> dict[str, Any]:
    """The JSON config that rebuilds ``policy`` (an SB3 actor-critic policy) around weights.

    Args:
        policy: The policy (``model.policy`` of a PPO or A2C model).

    Returns:
        The config, without the weights' file name and hash.

    Raises:
        PolicyFileError: If the policy uses a class or setting this loader cannot rebuild.
    """
    # The constructor's arguments, as the policy keeps them in public attributes.
    cls = type(policy).__name__
    fx = policy.features_extractor_class.__name__
    act = policy.activation_fn.__name__
    for table, name, what in (
        (_policy_classes(), cls, "policy class"),
        (_features_extractors(), fx, "features extractor"),
        (_activations(), act, "activation"),
    ):
        if name not in table:
            raise PolicyFileError(f"{what} {name} is not one this loader rebuilds")
    if policy.use_sde:
        raise PolicyFileError("a gSDE policy (use_sde=True) is not supported")
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "policy_class": cls,
        "observation_space": space_to_json(policy.observation_space),
        "action_space": space_to_json(policy.action_space),
        "net_arch": policy.net_arch,
        "activation_fn": act,
        "ortho_init": bool(policy.ortho_init),
        "normalize_images": bool(policy.normalize_images),
        "share_features_extractor": bool(policy.share_features_extractor),
        "features_extractor_class": fx,
        "features_extractor_kwargs": dict(policy.features_extractor_kwargs or {}),
    }


def export_policy(zip_path: str | Path, out_stem: str | Path | None = None) -> Path:
    """Convert a stable-baselines3 zip you trust into ``.safetensors`` + ``.policy.json``.

    This unpickles the zip (that is what SB3's loader does): run it only on a file you
    made or checked. The optimizer state is dropped; the policy acts as the zip's does.

    Args:
        zip_path: The SB3 model (PPO).
        out_stem: Where to write, without suffix (default: beside the zip, same stem).

    Returns:
        The path of the ``.policy.json`` written.
    """
    from agents.sb3.models import load_model

    zip_path = Path(zip_path)
    stem = Path(out_stem) if out_stem is not None else zip_path.with_suffix("")
    return save_policy(load_model(zip_path).policy, stem)


def save_policy(policy: Any, stem: str | Path) -> Path:
    """Write ``policy`` as ``STEM.safetensors`` + ``STEM.policy.json``.

    Args:
        policy: An SB3 actor-critic policy (``model.policy`` of a PPO model).
        stem: The path without suffix.

    Returns:
        The path of the ``.policy.json`` written.

    Raises:
        PolicyFileError: If the policy uses a class this loader cannot rebuild.
    """
    from safetensors.torch import save

    stem = Path(stem)
    config = policy_config(policy)
    weights = stem.with_name(stem.name + ".safetensors")
    # A shared features extractor is one tensor under three names, which safetensors
    # refuses: keep the first name of each tensor (the loader fills in the aliases).
    tensors: dict[str, Any] = {}
    seen: set[int] = set()
    for key, tensor in policy.state_dict().items():
        if tensor.data_ptr() not in seen:
            seen.add(tensor.data_ptr())
            tensors[key] = tensor.contiguous()
    blob = save(tensors, metadata={"format": FORMAT})
    weights.write_bytes(blob)  # write_bytes: the user's umask (safetensors' writer uses 0600)
    config["weights"] = weights.name
    config["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    out = stem.with_name(stem.name + CONFIG_SUFFIX)
    out.write_text(json.dumps(config, indent=1) + "\n")
    return out


def load_policy_file(path: str | Path) -> Any:
    """The SB3 policy stored by :func:`export_policy`, rebuilt with no unpickling.

    Args:
        path: The ``.policy.json`` (or its ``.safetensors``: the config beside it is read).

    Returns:
        The policy (an SB3 ``ActorCriticPolicy``, on the CPU, in eval mode), with SB3's
        ``predict(obs, state=None, episode_start=None, deterministic=False)``.

    Raises:
        PolicyFileError: If a file is missing or malformed, names a class this loader does
            not rebuild, or the weights do not match the config's hash or shapes.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load

    path = Path(path)
    if path.suffix == ".safetensors":
        path = path.with_name(path.name.removesuffix(".safetensors") + CONFIG_SUFFIX)
    try:
        cfg = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyFileError(f"cannot read the policy config {path}: {exc}") from None
    if not isinstance(cfg, dict) or cfg.get("format") != FORMAT:
        raise PolicyFileError(f"{path} is not a sonar-env policy config (no format {FORMAT!r})")
    if cfg.get("version") != FORMAT_VERSION:
        raise PolicyFileError(
            f"{path} is policy format version {cfg.get('version')!r}; this sonar-env reads "
            f"version {FORMAT_VERSION}"
        )
    cls: Callable[..., Any] = _lookup(_policy_classes(), cfg.get("policy_class"), "policy", path)
    fx = _lookup(_features_extractors(), cfg.get("features_extractor_class"), "extractor", path)
    act = _lookup(_activations(), cfg.get("activation_fn"), "activation", path)
    name = cfg.get("weights")
    # A bare file name: a config must not point the loader at a file elsewhere.
    if not isinstance(name, str) or Path(name).name != name or not name.endswith(".safetensors"):
        raise PolicyFileError(f"{path}: weights must name a .safetensors file beside it")
    weights = path.with_name(name)
    try:
        blob = weights.read_bytes()
    except OSError as exc:
        raise PolicyFileError(f"cannot read the policy weights {weights}: {exc}") from None
    if hashlib.sha256(blob).hexdigest() != cfg.get("weights_sha256"):
        raise PolicyFileError(
            f"{weights} does not match the SHA-256 in {path}: the weights were changed or "
            "belong to another policy; export the policy again"
        )
    fx_kwargs = cfg.get("features_extractor_kwargs", {})
    net_arch = cfg.get("net_arch")
    if not isinstance(fx_kwargs, dict) or not isinstance(net_arch, list | dict):
        raise PolicyFileError(f"{path}: features_extractor_kwargs or net_arch is malformed")
    try:
        policy = cls(
            space_from_json(cfg.get("observation_space"), path),
            space_from_json(cfg.get("action_space"), path),
            lambda _: 0.0,  # an inference-only policy: its optimizer never steps
            net_arch=net_arch,
            activation_fn=act,
            ortho_init=bool(cfg.get("ortho_init", True)),
            normalize_images=bool(cfg.get("normalize_images", True)),
            share_features_extractor=bool(cfg.get("share_features_extractor", True)),
            features_extractor_class=fx,
            features_extractor_kwargs=fx_kwargs,
        )
        # Parsed from the bytes just hashed, so the file cannot change in between.
        state = load(blob)
        result = policy.load_state_dict(state, strict=False)
    except (SafetensorError, RuntimeError, TypeError, ValueError, KeyError) as exc:
        raise PolicyFileError(
            f"{path}: the weights do not fit the policy it describes: {exc}"
        ) from None
    own = policy.state_dict()
    loaded = {own[k].data_ptr() for k in state}
    # A key left out is fine only as an alias of a loaded tensor (the shared extractor).
    missing = [k for k in result.missing_keys if own[k].data_ptr() not in loaded]
    if missing or result.unexpected_keys:
        raise PolicyFileError(
            f"{path}: the weights do not fit the policy it describes (missing {missing}, "
            f"unexpected {result.unexpected_keys})"
        )
    policy.set_training_mode(False)
    return policy


def main(argv: Sequence[str] | None = None) -> int:
    """Convert SB3 zips you trust (``python -m agents.policy_files ZIP...``)."""
    parser = argparse.ArgumentParser(
        prog="python -m agents.policy_files",
        description="Convert stable-baselines3 zips (which unpickle on load: only ones you "
        "trust) into .safetensors + .policy.json files that load without running code.",
    )
    parser.add_argument("zips", nargs="+", type=Path, help="the SB3 .zip files")
    for z in parser.parse_args(argv).zips:
        print(export_policy(z))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
