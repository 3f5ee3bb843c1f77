"""agents: baselines, training, evaluation and comparison of repositioning policies."""

from importlib import metadata as _metadata

try:  # the installed distribution's version, one number for recon, sonar_env and agents
    __version__ = _metadata.version("sonar-env")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__", "load_policy", "make_vec_env"]


def __getattr__(name: str) -> object:
    # Lazy: both pull in stable-baselines3 (and torch), which `import agents` should not.
    if name == "make_vec_env":
        from agents.sb3.vec_env import make_vec_env

        return make_vec_env
    if name == "load_policy":
        from agents.policies import load_policy

        return load_policy
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
