"""Fixtures shared by the test folders, which mirror the packages (tests/recon/ for recon/, ...).

``_compare`` (bit-for-bit comparison of episodes) sits beside this file; the folder is put on
``sys.path`` so that a test in any subfolder imports it as ``from _compare import same``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from sonar_env.board.emulator import BoardEmulator, EmulatedBoard

#: The board id the emulators of the tests report (``BoardBackend.board_id``).
BOARD_ID = 0x5EED_0000_0000_0001


@pytest.fixture
def make_emulator() -> Iterator[Callable[..., BoardEmulator]]:
    """A factory of started board emulators on real pseudo-terminals, stopped at teardown.

    ``make_emulator(faults=None, seed=0, **board)`` takes :class:`EmulatedBoard`'s keywords.
    """
    started: list[BoardEmulator] = []

    def make(faults: Any = None, seed: int | None = 0, **board: Any) -> BoardEmulator:
        board.setdefault("board_id", BOARD_ID)
        emu = BoardEmulator(EmulatedBoard(seed=seed, **board), faults=faults, fault_seed=seed)
        emu.start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


@pytest.fixture
def emulator(make_emulator: Callable[..., BoardEmulator]) -> BoardEmulator:
    """A started, noise-free board emulator."""
    return make_emulator(noise_free=True)
