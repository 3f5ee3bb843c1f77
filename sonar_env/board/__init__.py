"""The sonar board as a backend: wire protocol, pyserial driver, pty emulator, faults.

``from sonar_env.board import BoardBackend`` and the typed errors are all a user needs;
:mod:`~sonar_env.board.protocol` (framing) and :mod:`~sonar_env.board.messages` (payloads)
are the wire format of docs/board-protocol.md; :mod:`~sonar_env.board.emulator` serves it
on a pty, backed by the simulator.
"""

from sonar_env.board.driver import BoardBackend, LinkStats
from sonar_env.board.errors import (
    BoardCommandError,
    BoardDisconnected,
    BoardError,
    BoardProtocolError,
    BoardProtocolWarning,
    BoardRigMismatch,
    BoardTimeout,
    BoardUnsupported,
    FrameError,
)

__all__ = [
    "BoardBackend",
    "BoardCommandError",
    "BoardDisconnected",
    "BoardError",
    "BoardProtocolError",
    "BoardProtocolWarning",
    "BoardRigMismatch",
    "BoardTimeout",
    "BoardUnsupported",
    "FrameError",
    "LinkStats",
]
