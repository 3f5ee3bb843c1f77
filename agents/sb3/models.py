"""Saved stable-baselines3 models: which algorithm a file holds, and loading it."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any


def model_algo(path: Path) -> str:
    """The algorithm of a saved SB3 model: from its ``.json`` beside it, else from the zip.

    Args:
        path: The model's ``.zip``.

    Returns:
        ``"ppo"`` or ``"dqn"``.

    Raises:
        ValueError: If the file is not a stable-baselines3 model.
    """
    meta = path.with_suffix(".json")
    if meta.exists():
        return str(json.loads(meta.read_text()).get("algo", "ppo"))
    try:
        with zipfile.ZipFile(path) as z:
            data = z.read("data").decode()
    except (OSError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a stable-baselines3 model file: {exc}") from None
    # The policy class is serialised with its module path (stable_baselines3.dqn.policies).
    return "dqn" if "stable_baselines3.dqn" in data else "ppo"


def load_model(path: Path, env: Any = None) -> Any:
    """Load a saved SB3 model (PPO or DQN, told apart by :func:`model_algo`).

    Args:
        path: The model's ``.zip``.
        env: The env to attach (for further training), or None.

    Returns:
        The loaded ``PPO`` or ``DQN`` model, on the CPU.
    """
    import sys

    from stable_baselines3 import DQN, PPO

    from agents.sb3 import features

    # A zip pickles its features extractor by module path: models saved before the
    # extractors moved into agents.sb3 name agents.features.
    sys.modules.setdefault("agents.features", features)
    cls: type[PPO] | type[DQN] = DQN if model_algo(path) == "dqn" else PPO
    return cls.load(path, env=env, device="cpu")
