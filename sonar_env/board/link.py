"""The board's link layer: the serial port, its frames and sequence numbers, reopening it.

As pyserial keeps the transport apart from its ``Packetizer``, this module knows bytes and
frames and nothing of what a request means: :class:`SerialLink` opens the port (exclusively),
writes a frame under the next sequence number, and returns the next good frame the board
sent before a deadline (corrupt ones are dropped by the CRC and counted). The request layer,
:class:`sonar_env.board.driver.BoardBackend`, builds the protocol on it: the handshake and
its session, requests and their retries, captures and their lost chunks.
"""

from __future__ import annotations

import os
import select
import time
from collections import deque
from dataclasses import dataclass

import serial

from sonar_env.board.protocol import (
    MAX_PAYLOAD,
    Frame,
    FrameDecoder,
    MessageType,
    encode,
    from_board,
)

#: The LaunchPad UART's rate (the CDC port ignores it; a real UART needs it).
DEFAULT_BAUD = 921_600
#: How long one read may block before the deadline is checked again.
_POLL_S = 0.01
#: Longest wait for more bytes of a trickling reply before decoding what has come.
_BATCH_S = 0.02
#: Reads below this many bytes mean the line trickles: wait for more before reading.
_SMALL_READ = 512


class Unplugged(Exception):
    """The port failed under a read or write (the request layer turns it into a reconnect)."""


@dataclass
class LinkStats:
    """Counters of one :class:`BoardBackend` (reset with ``stats = LinkStats()``).

    Attributes:
        requests: Request frames sent (retries included).
        retries: Requests sent again after no (or an incomplete) answer.
        chunks_reread: DATA chunks asked for again with READ.
        stale_frames: Good frames dropped for a foreign sequence number or capture.
        reconnects: Times the port was reopened after failing.
        board_resets: READY frames seen after the handshake (the board restarted).
        bytes_received: Bytes read from the port.
        bytes_sent: Bytes written to the port.
        wait_s: Seconds spent blocked waiting for bytes (the rest of a call is host work).
        last_write_at: ``time.perf_counter()`` when the last request was written.
        last_read_at: ``time.perf_counter()`` when bytes last arrived.
    """

    requests: int = 0
    retries: int = 0
    chunks_reread: int = 0
    stale_frames: int = 0
    reconnects: int = 0
    board_resets: int = 0
    bytes_received: int = 0
    bytes_sent: int = 0
    wait_s: float = 0.0
    last_write_at: float = 0.0
    last_read_at: float = 0.0


class SerialLink:
    """One serial port carrying protocol frames: open, write a frame, read the next one.

    Args:
        url: Anything ``serial.serial_for_url`` opens (a device path, ``loop://``, a pty,
            ``socket://host:port``).
        baud: UART rate (a USB CDC port ignores it).
        write_timeout: Seconds a write may block before :class:`serial.SerialTimeoutException`.
        exclusive: Lock the port (POSIX ``flock``) so that no second program shares it.
        max_payload: Longest frame payload accepted (bounds the receive buffer).
        stats: The counters to update (the request layer's :class:`LinkStats`).

    Attributes:
        decoder: The frame decoder: its ``session`` (the CRC key of this connection's
            frames), ``plain`` (types accepted unkeyed) and ``rejected`` count.
        seq: The sequence number of the last frame written (0 before any).
    """

    def __init__(
        self,
        url: str,
        *,
        baud: int = DEFAULT_BAUD,
        write_timeout: float = 2.0,
        exclusive: bool = True,
        max_payload: int = MAX_PAYLOAD,
        stats: LinkStats | None = None,
    ) -> None:
        self.url = url
        self.baud = int(baud)
        self.write_timeout = float(write_timeout)
        self.exclusive = exclusive
        self.stats = stats if stats is not None else LinkStats()
        self.decoder = FrameDecoder(max_payload)
        self.seq = 0
        self._pending: deque[Frame] = deque()
        self._port: serial.SerialBase | None = None
        self._fd: int | None = None
        self._trickling = False

    @property
    def is_open(self) -> bool:
        """Whether the port is open."""
        return self._port is not None

    def open(self) -> None:
        """Open the port; its input starts empty (pyserial flushes it), the decoder too.

        Raises:
            serial.SerialException, OSError: If the port cannot be opened
                (:func:`open_hint` says why in the user's words).
        """
        port = serial.serial_for_url(
            self.url,
            baudrate=self.baud,
            timeout=_POLL_S,
            write_timeout=self.write_timeout,
            exclusive=self.exclusive,
            do_not_open=True,
        )
        port.open()
        self._port = port
        # POSIX ports are read on their descriptor (see _read_some); pyserial keeps it
        # non-blocking.
        self._fd = port.fileno() if os.name == "posix" and isinstance(port, serial.Serial) else None
        self.decoder.clear()
        self._pending.clear()

    def close(self) -> None:
        """Close the port (idempotent; a port already gone is closed quietly)."""
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass  # closing a port that is already gone

    def pulse_dtr(self) -> None:
        """DTR low then high: the LaunchPad-style reset line restarts the firmware."""
        assert self._port is not None
        try:
            self._port.dtr = False
            time.sleep(0.01)
            self._port.dtr = True
        except (serial.SerialException, OSError, ValueError):
            pass  # a pty or a socket has no DTR line

    def next_seq(self) -> int:
        """The next sequence number: 1..65535 (0 is the board's unsolicited READY)."""
        self.seq = self.seq % 0xFFFF + 1
        return self.seq

    def send(self, kind: MessageType, payload: bytes, session: int | None) -> int:
        """Write one frame under the next sequence number; return the number.

        Args:
            kind: The frame's type.
            payload: Its payload.
            session: The CRC key of this connection (None: the plain CRC).

        Raises:
            serial.SerialTimeoutException: If the write blocked for ``write_timeout``.
            Unplugged: If the port failed.
        """
        assert self._port is not None
        seq = self.next_seq()
        data = encode(Frame(kind, seq, payload), session)
        try:
            self._port.write(data)
        except serial.SerialTimeoutException:
            raise
        except (serial.SerialException, OSError) as exc:
            raise Unplugged(exc) from exc
        self.stats.requests += 1
        self.stats.bytes_sent += len(data)
        self.stats.last_write_at = time.perf_counter()
        return seq

    def next_frame(self, deadline: float, owed: int = 0) -> Frame | None:
        """The next good frame from the board, or None at ``deadline`` (monotonic).

        Args:
            deadline: When to give up, ``time.monotonic()`` seconds.
            owed: Bytes the board still owes in the reply under way (0: none known).

        Raises:
            Unplugged: If the port failed.
        """
        pending = self._pending
        while not pending:
            now = time.monotonic()
            if now >= deadline:
                return None
            try:
                data = self._read_some(deadline - now, owed)
            except (serial.SerialException, OSError) as exc:
                raise Unplugged(exc) from exc
            if data:
                self.stats.bytes_received += len(data)
                self.stats.last_read_at = time.perf_counter()
                pending.extend(f for f in self.decoder.feed(data) if from_board(f.type))
        return pending.popleft()

    def _read_some(self, timeout_s: float, owed: int) -> bytes:
        """What the port has, waiting up to ``min(timeout_s, _POLL_S)`` for a first byte.

        A POSIX port is read with ``select`` and ``os.read`` on its descriptor: a few
        microseconds per wake-up, where pyserial's ``read`` costs tens. While a reply is
        under way (``owed``), a small read waits up to ``_BATCH_S`` for company, so a link
        that delivers a USB packet at a time costs fewer wake-ups. Time spent waiting is
        added to ``stats.wait_s``.
        """
        port = self._port
        assert port is not None
        fd = self._fd
        if fd is None:  # loop://, socket://, Windows: pyserial's portable calls
            n = port.in_waiting
            if n:
                return bytes(port.read(n))
            t0 = time.perf_counter()
            first = bytes(port.read(1))
            if first:
                first += port.read(port.in_waiting)
            self.stats.wait_s += time.perf_counter() - t0
            return first
        # pyserial sets VMIN = VTIME = 0: an empty read is "nothing yet" (select tells a
        # gone device: readable, yet empty). After a short read the line is trickling, so
        # wait first rather than read for nothing.
        data = b""
        if not self._trickling:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                pass
            if data:
                self._trickling = len(data) < _SMALL_READ
                return data
        t0 = time.perf_counter()
        ready, _, _ = select.select([fd], [], [], min(timeout_s, _POLL_S))
        if not ready:
            self.stats.wait_s += time.perf_counter() - t0
            return b""
        data = os.read(fd, 65536)
        if not data:
            raise serial.SerialException(
                "the port reports readiness to read but returned no data (device disconnected)"
            )
        if owed and len(data) < _SMALL_READ:
            # The line trickles (a USB packet or a UART FIFO at a time): sleep while up to
            # _BATCH_S of the owed bytes arrive, rather than wake per packet; never past
            # the reply's end at the line rate.
            time.sleep(min(_BATCH_S, owed * 10 / self.baud))
            try:
                data += os.read(fd, 65536)
            except BlockingIOError:
                pass
        self.stats.wait_s += time.perf_counter() - t0
        self._trickling = len(data) < _SMALL_READ
        return data


def open_hint(url: str, exc: BaseException) -> str:
    """Why ``url`` did not open, and what to do, in one line."""
    text = str(exc)
    lowered = text.lower()
    if "permission" in lowered or "errno 13" in lowered:
        hint = (
            "add your user to the port's group (Linux: sudo usermod -aG dialout $USER, "
            "then log in again)"
        )
    elif "lock" in lowered or "busy" in lowered or "errno 16" in lowered:
        hint = "another program holds the port: close it (or pass exclusive=False to share it)"
    elif "no such file" in lowered or "errno 2" in lowered or "could not open" in lowered:
        hint = (
            "check the cable and the port name (Linux: ls /dev/serial/by-id/; macOS: ls /dev/cu.*)"
        )
    else:
        hint = "check the cable, the port name and its permissions"
    return f"cannot open the board's port {url}: {text}: {hint}"
