"""Acquisition backends: the interface, the simulator, and a recording replayed."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sonar_env.backends.replay import ReplayBackend, ReplayMismatch

__all__ = ["ReplayBackend", "ReplayMismatch"]


def __getattr__(name: str) -> Any:
    # Imported on first use: `import sonar_env` need not load the recording machinery.
    if name in ("ReplayBackend", "ReplayMismatch"):
        from sonar_env.backends import replay

        return getattr(replay, name)
    raise AttributeError(f"module 'sonar_env.backends' has no attribute {name!r}")
