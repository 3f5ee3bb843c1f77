"""Old public names kept for one version: a module ``__getattr__`` that warns and forwards."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from typing import Any


def deprecated_aliases(module: str, aliases: dict[str, str]) -> Callable[[str], Any]:
    """A module-level ``__getattr__`` serving ``aliases`` (old name -> new name) with a warning.

    Python calls a module's ``__getattr__`` only for names the module does not define, so
    the new names cost nothing; an old one warns once per call site and returns the object
    the new name holds.

    Args:
        module: The module's ``__name__``.
        aliases: Old name -> the name that replaced it in the same module.

    Returns:
        The function to assign to the module's ``__getattr__``.
    """

    def __getattr__(name: str) -> Any:
        if name in aliases:
            new = aliases[name]
            warnings.warn(
                f"{module}.{name} is deprecated and will be removed: use {module}.{new}",
                DeprecationWarning,
                stacklevel=2,
            )
            return getattr(sys.modules[module], new)
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__
