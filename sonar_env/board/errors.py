"""Typed errors of the board link, each saying what to check.

Every error the driver raises is a :class:`BoardError`; catch that to handle "the board did
not give a capture" in one place, or a subclass to tell a cable from a firmware problem.
"""

from __future__ import annotations

from sonar_env.errors import SonarEnvError


class BoardError(SonarEnvError):
    """Something went wrong talking to the sonar board."""


class BoardTimeout(BoardError, TimeoutError):
    """The board did not answer in time (after the allowed retries)."""


class BoardDisconnected(BoardError, ConnectionError):
    """The port could not be opened, or went away (unplugged, emulator stopped)."""


class BoardProtocolError(BoardError):
    """The board sent something this driver cannot accept (version, layout, sequence)."""


class FrameError(BoardProtocolError):
    """One received frame is malformed: bad COBS, length, CRC or version.

    Raised by the pure framing functions; the driver counts and drops such frames (a
    corrupted frame is expected on a noisy line) rather than passing this on.
    """


class BoardCommandError(BoardError):
    """The board answered a request with an ERROR reply.

    Attributes:
        code: The protocol's error code (:class:`~sonar_env.board.messages.ErrorCode`).
        request: The message type of the refused request.
    """

    def __init__(self, message: str, code: int, request: int) -> None:
        super().__init__(message)
        self.code = code
        self.request = request


class BoardUnsupported(BoardCommandError):
    """The board does not implement the request (an emulator-only command on real firmware)."""


class BoardRigMismatch(BoardError, ValueError):
    """The board's rig (HELLO) does not match the sensing matrix or configuration in use."""


class BoardProtocolWarning(UserWarning):
    """The board speaks an older minor version: the link works with less protection."""
