"""agents: baselines, training, evaluation and comparison of repositioning policies."""

from importlib import metadata as _metadata
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # their types for mypy; at run time they load lazily (__getattr__)
    from agents.policies import load_policy
    from agents.sb3.features import policy_kwargs
    from agents.sb3.vec_env import make_vec_env

try:  # the installed distribution's version, one number for recon, sonar_env and agents
    __version__ = _metadata.version("sonar-env")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", "load_policy", "make_vec_env", "policy_kwargs"]


def __getattr__(name: str) -> object:
    # Lazy: they pull in stable-baselines3 (and torch), which `import agents` should not.
    if name == "make_vec_env":
        from agents.sb3.vec_env import make_vec_env

        return make_vec_env
    if name == "policy_kwargs":
        from agents.sb3.features import policy_kwargs

        return policy_kwargs
    if name == "load_policy":
        from agents.policies import load_policy

        return load_policy
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
