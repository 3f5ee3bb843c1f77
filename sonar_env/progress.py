"""Progress bars on stderr, shown only where someone watches: a terminal.

A bar redrawn into a log file or a CI job is thousands of carriage-return lines; every
bar of the project goes through :func:`progress_bar`, which turns itself off when stderr is
not a TTY (or when the caller asks for no bar).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from typing import Any, TypeVar

T = TypeVar("T")


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-progress``, the flag of every command that draws a bar."""
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (default: a bar when stderr is a terminal)",
    )


def progress_enabled(requested: bool = True) -> bool:
    """Whether a progress bar should be drawn.

    Args:
        requested: The caller's wish (a ``--no-progress`` or ``--quiet`` flag turned off).

    Returns:
        True when ``requested`` and stderr is a terminal.
    """
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(requested and isatty is not None and isatty())


def progress_bar(
    iterable: Iterable[T] | None = None,
    *,
    desc: str | None = None,
    total: int | None = None,
    enabled: bool = True,
    leave: bool = False,
) -> Any:
    """A tqdm bar on stderr over ``iterable``, disabled unless :func:`progress_enabled`.

    Args:
        iterable: What to iterate over; None for a bar updated by hand (``bar.update(n)``).
        desc: The bar's label.
        total: The number of items, when ``iterable`` has no ``len``.
        enabled: The caller's wish; the bar is drawn only if stderr is a terminal too.
        leave: Keep the finished bar on screen.

    Returns:
        A ``tqdm`` object: iterate over it, or call ``update`` and ``close``.
    """
    from tqdm import tqdm

    return tqdm(
        iterable,
        desc=desc,
        total=total,
        file=sys.stderr,
        leave=leave,
        disable=not progress_enabled(enabled),
    )
