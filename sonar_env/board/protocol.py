"""The board's wire framing, as pure functions over bytes (docs/board-protocol.md, section 2).

A frame on the wire is ``0x00 COBS(header | payload | crc32) 0x00``:

======  ====  ==========================================================
offset  size  field (little-endian)
======  ====  ==========================================================
0       1     version (bits 7-6, = 1) and message type (bits 5-0)
1       2     sequence number (u16): the request's, echoed by every reply
3       2     payload length in bytes (u16)
5       n     payload
5+n     4     CRC-32 (``zlib.crc32``, the IEEE 802.3 polynomial) of bytes 0 .. 5+n-1
======  ====  ==========================================================

COBS removes every zero byte from the frame, so a zero always delimits; it detects
nothing, hence the CRC, the length and the sequence number (a stale or repeated frame is
never taken for a new one). A zero is sent before and after each frame: garbage on the line
then ends at the next frame's leading zero and costs no frame.

Sessions (protocol 1.1): the host's HELLO carries a 32-bit nonce, new for every
connection; from then on both sides seed every frame's CRC-32 with it (the CRC of the
nonce's four bytes, then the frame). A frame of an earlier connection, whose sequence
number and capture id may well repeat this one's, then fails the CRC and is dropped like a
corrupt one. READY (sent before any session) and HELLO (which starts one) keep the plain
CRC. :func:`session_seed` gives the seed; ``encode``/``unframe`` take the session.

:func:`decode` is the framer: ``decode(buffer) -> (frame | None, consumed)``, as pymodbus'
framers are, so it is tested whole, split, byte by byte, with garbage around and inside.
:class:`FrameDecoder` keeps the receive buffer (bounded) and counts what it drops.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from sonar_env._jit import jit
from sonar_env.board.errors import FrameError

#: Protocol major version carried in every frame's first byte (bits 7-6).
PROTOCOL_VERSION = 1
#: Minor version, reported in HELLO and READY: additions that old hosts can ignore
#: (1: the HELLO nonce and the session-seeded CRC, docs/board-protocol.md section 5.1).
PROTOCOL_MINOR = 1
#: Largest payload either side sends (a DATA chunk is 16 + 2 x 1024 bytes by default).
MAX_PAYLOAD = 16384
#: Bytes of header before the payload: version/type, sequence, length.
HEADER_SIZE = 5
#: Bytes of CRC after the payload.
CRC_SIZE = 4
#: Sequence number of frames the board sends on its own (READY); hosts never use it.
UNSOLICITED = 0

_HEADER = struct.Struct("<BHH")
_CRC = struct.Struct("<I")


class MessageType(IntEnum):
    """Message types (bits 5-0 of a frame's first byte); bit 5 set: board to host."""

    HELLO = 0x01
    CONFIGURE = 0x02
    ACQUIRE = 0x03
    READ = 0x04
    STATUS = 0x05
    # Emulator-only: real firmware answers ERROR UNSUPPORTED.
    SET_POSE = 0x10
    SET_SCENE = 0x11
    GET_SCENE = 0x12
    GET_SETUP = 0x13  # 1.1
    # Board to host.
    READY = 0x20
    HELLO_REPLY = 0x21
    CONFIG = 0x22
    DATA = 0x23
    STATUS_REPLY = 0x25
    ACK = 0x30
    SCENE = 0x32
    SETUP = 0x33  # 1.1
    ERROR = 0x3F


#: Requests only the emulator serves.
EMULATOR_ONLY = frozenset(
    {MessageType.SET_POSE, MessageType.SET_SCENE, MessageType.GET_SCENE, MessageType.GET_SETUP}
)


def from_board(message_type: int) -> bool:
    """True for a type the board sends (bit 5 set), False for a host request."""
    return bool(message_type & 0x20)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame.

    Attributes:
        type: The message type (a :class:`MessageType` value, or an unknown id as an int).
        seq: Sequence number, 0..65535.
        payload: The payload bytes.
        keyed: Set on a decoded frame whose CRC was seeded with the session's nonce
            (False for one with the plain CRC); not part of equality.
    """

    type: int
    seq: int
    payload: bytes = b""
    keyed: bool = field(default=False, compare=False)

    def __post_init__(self) -> None:
        if not 0 <= self.type < 0x40:
            raise ValueError(f"Frame.type must be a 6-bit message type, got {self.type}")
        if not 0 <= self.seq <= 0xFFFF:
            raise ValueError(f"Frame.seq must be a u16 (0..65535), got {self.seq}")
        if len(self.payload) > MAX_PAYLOAD:
            raise ValueError(f"Frame payload of {len(self.payload)} bytes exceeds {MAX_PAYLOAD}")


def max_encoded_size(max_payload: int = MAX_PAYLOAD) -> int:
    """Bytes of the longest COBS packet (without delimiters) of a frame of ``max_payload``."""
    raw = HEADER_SIZE + max_payload + CRC_SIZE
    return raw + raw // 254 + 1


# ----------------------------------------------------------------------------- COBS
@jit
def _cobs_encode(data: NDArray[np.uint8], out: NDArray[np.uint8]) -> int:  # pragma: no cover
    # Cheshire & Baker (1999): each block is a code byte (its length + 1) and up to 254
    # non-zero bytes; a code below 0xFF stands for a zero after its block.
    code_pos, o, code = 0, 1, 1
    for b in data:
        if b == 0:
            out[code_pos] = code
            code_pos, o, code = o, o + 1, 1
        else:
            out[o] = b
            o += 1
            code += 1
            if code == 0xFF:
                out[code_pos] = code
                code_pos, o, code = o, o + 1, 1
    out[code_pos] = code
    return o


@jit
def _cobs_decode(enc: NDArray[np.uint8], out: NDArray[np.uint8]) -> int:  # pragma: no cover
    # Returns the decoded length, or -1 (a zero inside) / -2 (a block runs past the end).
    n, i, o = enc.size, 0, 0
    while i < n:
        code = enc[i]
        if code == 0:
            return -1
        j = i + code
        if j > n:
            return -2
        for k in range(i + 1, j):
            b = enc[k]
            if b == 0:
                return -1
            out[o] = b
            o += 1
        i = j
        if code != 0xFF and i < n:
            out[o] = 0
            o += 1
    return o


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``: the result holds no zero byte and is at most 1 + n + n/254 long."""
    src = np.frombuffer(data, dtype=np.uint8)
    out = np.empty(src.size + src.size // 254 + 2, dtype=np.uint8)
    return out[: _cobs_encode(src, out)].tobytes()


def cobs_decode(packet: bytes) -> bytes:
    """Invert :func:`cobs_encode`.

    Raises:
        FrameError: If ``packet`` holds a zero or a block runs past its end.
    """
    src = np.frombuffer(packet, dtype=np.uint8)
    out = np.empty(src.size, dtype=np.uint8)
    n = _cobs_decode(src, out)
    if n < 0:
        raise FrameError("COBS packet holds a zero byte" if n == -1 else "COBS packet is truncated")
    return out[:n].tobytes()


# ----------------------------------------------------------------------------- frames
def session_seed(nonce: int) -> int:
    """The CRC-32 every frame of the session with ``nonce`` starts from.

    Equal to the CRC of the nonce's four little-endian bytes followed by the frame, so the
    firmware computes it by feeding those bytes first (docs/board-protocol.md, 5.1).

    Raises:
        ValueError: If ``nonce`` is not a u32.
    """
    if not 0 <= nonce <= 0xFFFFFFFF:
        raise ValueError(f"a session nonce is a u32, got {nonce}")
    return zlib.crc32(struct.pack("<I", nonce))


def encode(frame: Frame, session: int | None = None) -> bytes:
    """The bytes of ``frame`` on the wire, delimiters included.

    Args:
        frame: The frame.
        session: The session's nonce (its CRC is seeded with it); None: the plain CRC.
    """
    raw = _HEADER.pack((PROTOCOL_VERSION << 6) | frame.type, frame.seq, len(frame.payload))
    raw += frame.payload
    raw += _CRC.pack(zlib.crc32(raw, 0 if session is None else session_seed(session)))
    return b"\x00" + cobs_encode(raw) + b"\x00"


def unframe(
    packet: bytes, session: int | None = None, plain: frozenset[int] = frozenset()
) -> Frame:
    """Parse one COBS packet (the bytes between two zeros) into a frame.

    Args:
        packet: The bytes between two zeros.
        session: The session's nonce: the CRC must be seeded with it. None: the plain CRC.
        plain: Message types also taken with the plain CRC in a session (READY, HELLO).

    Raises:
        FrameError: On bad COBS, a short frame, a length that disagrees, a CRC mismatch
            (corruption, or a frame of another session) or another protocol version; the
            message says which.
    """
    raw = cobs_decode(packet)
    if len(raw) < HEADER_SIZE + CRC_SIZE:
        raise FrameError(f"frame of {len(raw)} bytes is shorter than header + CRC (9)")
    (crc,) = _CRC.unpack_from(raw, len(raw) - CRC_SIZE)
    body = memoryview(raw)[: len(raw) - CRC_SIZE]
    keyed = session is not None and zlib.crc32(body, session_seed(session)) == crc
    # In a session only the types in ``plain`` may carry the plain CRC (READY, HELLO).
    allowed = session is None or raw[0] & 0x3F in plain
    if not keyed and not (allowed and zlib.crc32(body) == crc):
        raise FrameError(
            "CRC-32 mismatch" if session is None else "CRC-32 mismatch (or another session's frame)"
        )
    version_type, seq, length = _HEADER.unpack_from(raw)
    if length != len(raw) - HEADER_SIZE - CRC_SIZE:
        raise FrameError(
            f"length field says {length} bytes, frame carries {len(raw) - HEADER_SIZE - CRC_SIZE}"
        )
    if version_type >> 6 != PROTOCOL_VERSION:
        raise FrameError(
            f"frame of protocol version {version_type >> 6}, this side speaks {PROTOCOL_VERSION}"
        )
    return Frame(version_type & 0x3F, seq, raw[HEADER_SIZE : len(raw) - CRC_SIZE], keyed)


def decode(
    buffer: bytes | bytearray, *, max_payload: int = MAX_PAYLOAD
) -> tuple[Frame | None, int]:
    """Take the first frame off the front of ``buffer``.

    Args:
        buffer: Received bytes, oldest first.
        max_payload: Longest payload accepted; a run without delimiter longer than a frame
            of that payload is garbage and is dropped (the buffer stays bounded).

    Returns:
        ``(frame, consumed)``: a frame and the bytes it took; ``(None, consumed > 0)``:
        that many bytes were garbage (a bad frame, an empty packet, an over-long run) and
        are to be dropped; ``(None, 0)``: the frame is incomplete, read more bytes.
    """
    end = buffer.find(0)
    if end < 0:
        return None, (len(buffer) if len(buffer) > max_encoded_size(max_payload) else 0)
    if end == 0:
        return None, 1
    try:
        frame = unframe(bytes(buffer[:end]))
    except FrameError:
        return None, end + 1
    if len(frame.payload) > max_payload:
        return None, end + 1
    return frame, end + 1


class FrameDecoder:
    """Receive buffer plus :func:`decode`: feed it bytes, get the good frames out.

    Attributes:
        max_payload: Longest payload accepted (sets the buffer bound).
        session: The session's nonce once a HELLO set one (frames' CRCs are seeded with
            it); None: the plain CRC (before HELLO, or a 1.0 peer).
        plain: Message types taken with the plain CRC during a session.
        frames: Good frames decoded so far.
        rejected: Packets dropped as malformed (COBS, length, CRC, version).
        dropped_bytes: Bytes dropped, in rejected packets and over-long runs.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD) -> None:
        self.max_payload = max_payload
        self.session: int | None = None
        self.plain: frozenset[int] = frozenset()
        self._limit = max_encoded_size(max_payload)
        self._buffer = bytearray()
        self.frames = 0
        self.rejected = 0
        self.dropped_bytes = 0

    @property
    def buffered(self) -> int:
        """Bytes held waiting for a delimiter (never more than one frame's worth)."""
        return len(self._buffer)

    def clear(self) -> None:
        """Drop what is buffered (after a reconnect: those bytes came from another session)."""
        self._buffer.clear()

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the frames they complete, in order."""
        return [f for f in map(self.take, self.packets(data)) if f is not None]

    def packets(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the packets they complete, for :meth:`take` in order.

        A receiver whose session changes with a frame (HELLO) takes each packet after
        acting on the one before, so the next is checked against the new session.
        """
        buf = self._buffer
        buf += data
        out: list[bytes] = []
        start = 0
        while True:
            end = buf.find(0, start)
            if end < 0:
                break
            if end > start:
                out.append(bytes(buf[start:end]))
            start = end + 1
        del buf[:start]
        if len(buf) > self._limit:
            # Hunting: no delimiter within a frame's length, so none of it can be a frame.
            self.dropped_bytes += len(buf)
            buf.clear()
        return out

    def take(self, packet: bytes) -> Frame | None:
        """The frame in one packet under the current session, or None (counted) if bad."""
        try:
            frame = unframe(packet, self.session, self.plain)
        except FrameError:
            self.rejected += 1
            self.dropped_bytes += len(packet)
            return None
        if len(frame.payload) > self.max_payload:
            self.rejected += 1
            return None
        self.frames += 1
        return frame
