"""Payload layouts of the board's messages (docs/board-protocol.md, section 3).

Every multi-byte field is little-endian. Each payload is a frozen dataclass with ``pack()``
and ``unpack(payload)``; ``unpack`` raises :class:`FrameError` on a payload of the wrong
size, so a frame that passed its CRC but carries a foreign layout is still refused.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar

from sonar_env.board.errors import FrameError

#: ACQUIRE's ``tx`` for the full matrix (every transmitter in the configured order).
FULL_MATRIX = 0xFF
#: Temperature field value meaning "this board has no sensor".
NO_TEMPERATURE = -32768


class ErrorCode(IntEnum):
    """Codes of an ERROR reply."""

    UNKNOWN_TYPE = 1  #: the board does not know this message type
    BAD_LENGTH = 2  #: the payload has the wrong size for its type
    BAD_VALUE = 3  #: a field is out of range (sample rate, samples, tx index, ...)
    UNSUPPORTED = 4  #: known but not served here (emulator-only commands on real firmware)
    BUSY = 5  #: a capture is running; retry
    NO_CAPTURE = 6  #: READ of a capture that is no longer held
    VERSION = 7  #: the request's protocol version is not spoken
    HARDWARE = 8  #: ADC overrun, transmitter fault
    BAD_SCENE = 9  #: SET_SCENE's JSON is not a scene


class HelloFlags(IntFlag):
    """HELLO's flag bits."""

    EMULATOR = 0x0001  #: the emulator: serves SET_POSE / SET_SCENE / GET_SCENE / GET_SETUP
    TEMPERATURE = 0x0002  #: the board reports the air temperature


class ResetCause(IntEnum):
    """Why the board (re)started, in READY."""

    POWER_ON = 1
    RESET_PIN = 2  #: the reset line, e.g. DTR through the debug probe
    WATCHDOG = 3
    SOFTWARE = 4


#: Bytes of the nonce a 1.1 host sends in HELLO (u32, little-endian).
HELLO_NONCE_SIZE = 4


def pack_nonce(nonce: int) -> bytes:
    """HELLO's request payload in protocol 1.1: the connection's u32 nonce."""
    return struct.pack("<I", nonce)


def unpack_nonce(payload: bytes) -> int:
    """The nonce of a 1.1 HELLO request.

    Raises:
        FrameError: If the payload is not four bytes.
    """
    _check_size("HELLO request", payload, HELLO_NONCE_SIZE)
    return int(struct.unpack("<I", payload)[0])


def _check_size(name: str, payload: bytes, size: int) -> None:
    if len(payload) != size:
        raise FrameError(f"{name} payload must be {size} bytes, got {len(payload)}")


def _centi(t: float | None) -> int:
    return NO_TEMPERATURE if t is None else max(-32767, min(32767, round(t * 100)))


def _from_centi(v: int) -> float | None:
    return None if v == NO_TEMPERATURE else v / 100.0


@dataclass(frozen=True)
class Ready:
    """READY: sent once after every (re)start, unsolicited, sequence number 0."""

    protocol_major: int
    protocol_minor: int
    cause: int = ResetCause.POWER_ON
    _S: ClassVar[struct.Struct] = struct.Struct("<BBB")

    def pack(self) -> bytes:
        """The payload bytes."""
        return self._S.pack(self.protocol_major, self.protocol_minor, self.cause)

    @classmethod
    def unpack(cls, payload: bytes) -> Ready:
        """Parse a payload."""
        _check_size("READY", payload, cls._S.size)
        return cls(*cls._S.unpack(payload))


@dataclass(frozen=True)
class Hello:
    """HELLO reply: versions, identity and the rig as the board is configured now.

    Attributes:
        protocol_major: Protocol major version (1).
        protocol_minor: Protocol minor version.
        firmware: Firmware version (major, minor, patch).
        board_id: 64-bit board identity (the MSP432's device ID, or the emulator's).
        flags: :class:`HelloFlags`.
        adc_bits: ADC resolution (14 on the MSP432).
        sample_rate_hz: Configured sample rate, Hz.
        n_samples: Configured samples per channel.
        max_samples: Most samples per channel the board can hold.
        carrier_hz: Transducer centre frequency, Hz.
        burst_cycles: Configured cycles per burst.
        chunk_samples: Samples per DATA frame (the last one of a capture may hold fewer).
        baud: Nominal UART rate, baud.
        positions_um: Transducer centres (x, y) in the bar frame, micrometres (integers).
    """

    protocol_major: int
    protocol_minor: int
    firmware: tuple[int, int, int]
    board_id: int
    flags: int
    adc_bits: int
    sample_rate_hz: int
    n_samples: int
    max_samples: int
    carrier_hz: int
    burst_cycles: int
    chunk_samples: int
    baud: int
    positions_um: tuple[tuple[int, int], ...] = field(default_factory=tuple)
    _S: ClassVar[struct.Struct] = struct.Struct("<BBBBHQHBBIHHIHHI")

    def pack(self) -> bytes:
        """The payload bytes."""
        head = self._S.pack(
            self.protocol_major,
            self.protocol_minor,
            *self.firmware,
            self.board_id,
            self.flags,
            len(self.positions_um),
            self.adc_bits,
            self.sample_rate_hz,
            self.n_samples,
            self.max_samples,
            self.carrier_hz,
            self.burst_cycles,
            self.chunk_samples,
            self.baud,
        )
        return head + b"".join(struct.pack("<ii", x, y) for x, y in self.positions_um)

    @classmethod
    def unpack(cls, payload: bytes) -> Hello:
        """Parse a payload."""
        if len(payload) < cls._S.size:
            raise FrameError(f"HELLO payload of {len(payload)} bytes is shorter than {cls._S.size}")
        f = cls._S.unpack_from(payload)
        n = f[7]
        _check_size("HELLO", payload, cls._S.size + 8 * n)
        pos = tuple(struct.unpack_from("<ii", payload, cls._S.size + 8 * i) for i in range(n))
        return cls(
            protocol_major=f[0],
            protocol_minor=f[1],
            firmware=(f[2], f[3], f[4]),
            board_id=f[5],
            flags=f[6],
            adc_bits=f[8],
            sample_rate_hz=f[9],
            n_samples=f[10],
            max_samples=f[11],
            carrier_hz=f[12],
            burst_cycles=f[13],
            chunk_samples=f[14],
            baud=f[15],
            positions_um=tuple((int(x), int(y)) for x, y in pos),
        )

    @property
    def n_transducers(self) -> int:
        """Transducers on the bar (each fires and records)."""
        return len(self.positions_um)

    @property
    def positions(self) -> tuple[tuple[float, float], ...]:
        """Transducer centres in metres."""
        return tuple((x / 1e6, y / 1e6) for x, y in self.positions_um)

    @property
    def is_emulator(self) -> bool:
        """True when the EMULATOR flag is set."""
        return bool(self.flags & HelloFlags.EMULATOR)

    @property
    def has_temperature(self) -> bool:
        """True when the board reports the air temperature."""
        return bool(self.flags & HelloFlags.TEMPERATURE)

    def describe(self) -> str:
        """A few lines for a person: what `sonar-env board info` prints."""
        fw = ".".join(map(str, self.firmware))
        kind = "emulator" if self.is_emulator else "board"
        pos = ", ".join(f"({x * 100:.1f}, {y * 100:.1f})" for x, y in self.positions)
        return "\n".join(
            [
                f"{kind} {self.board_id:016x}: protocol {self.protocol_major}."
                f"{self.protocol_minor}, firmware {fw}",
                f"rig: {self.n_transducers} transducers at {pos} cm, carrier "
                f"{self.carrier_hz / 1e3:g} kHz, {self.burst_cycles}-cycle bursts",
                f"capture: {self.n_samples} samples at {self.sample_rate_hz / 1e3:g} kHz "
                f"(max {self.max_samples}), {self.adc_bits}-bit ADC, "
                f"{self.chunk_samples} samples per frame",
                f"link: {self.baud} baud nominal; temperature "
                f"{'reported' if self.has_temperature else 'not reported'}",
            ]
        )


@dataclass(frozen=True)
class Config:
    """CONFIGURE request and CONFIG reply (the configuration applied).

    An empty CONFIGURE payload asks for the current configuration without changing it.

    Attributes:
        tx_order: Order in which the transmitters fire (a permutation of 0..n-1). The
            capture's rows stay in transducer order whatever the firing order.
        burst_cycles: Cycles per burst.
        sample_rate_hz: Sample rate, Hz.
        n_samples: Samples per channel.
        gain_centidb: Receive gain, hundredths of a dB (0: the board's nominal gain).
    """

    tx_order: tuple[int, ...]
    burst_cycles: int
    sample_rate_hz: int
    n_samples: int
    gain_centidb: int = 0
    _S: ClassVar[struct.Struct] = struct.Struct("<HIHh")

    def pack(self) -> bytes:
        """The payload bytes."""
        order = bytes([len(self.tx_order), *self.tx_order])
        return order + self._S.pack(
            self.burst_cycles, self.sample_rate_hz, self.n_samples, self.gain_centidb
        )

    @classmethod
    def unpack(cls, payload: bytes) -> Config:
        """Parse a payload."""
        if not payload:
            raise FrameError("CONFIG payload is empty")
        n = payload[0]
        _check_size("CONFIG", payload, 1 + n + cls._S.size)
        return cls(tuple(payload[1 : 1 + n]), *cls._S.unpack_from(payload, 1 + n))


@dataclass(frozen=True)
class Acquire:
    """ACQUIRE: fire one transmitter (index) or the full matrix (:data:`FULL_MATRIX`).

    Attributes:
        tx: Transmitter index, or FULL_MATRIX.
        noise_key: Emulator-only extension: the 64-bit key of the capture's simulated noise
            (the one draw a simulator makes from its generator); None on real firmware.
    """

    tx: int = FULL_MATRIX
    noise_key: int | None = None

    def pack(self) -> bytes:
        """The payload bytes."""
        if self.noise_key is None:
            return bytes([self.tx])
        return struct.pack("<BQ", self.tx, self.noise_key)

    @classmethod
    def unpack(cls, payload: bytes) -> Acquire:
        """Parse a payload."""
        if len(payload) == 1:
            return cls(payload[0])
        _check_size("ACQUIRE", payload, 9)
        tx, key = struct.unpack("<BQ", payload)
        return cls(tx, key)


@dataclass(frozen=True)
class DataHeader:
    """The 16 bytes before the int16 samples of a DATA frame.

    Attributes:
        capture_id: Number of the capture, counted by the board from 1 after each reset.
        index: This chunk's index, 0 .. count-1.
        count: Chunks in the capture.
        tx: The ACQUIRE's tx (an index or FULL_MATRIX).
        n_tx: Rows (transmitters) in the capture: 1 or n.
        n_samples: Samples per channel.
        temperature_centi: Air temperature at capture time, hundredths of a deg C, or
            NO_TEMPERATURE.
        flags: Bit 0: a sample clipped; bit 1: ADC overrun (samples lost).
    """

    capture_id: int
    index: int
    count: int
    tx: int
    n_tx: int
    n_samples: int
    temperature_centi: int = NO_TEMPERATURE
    flags: int = 0
    _S: ClassVar[struct.Struct] = struct.Struct("<IHHBBHhH")
    SIZE: ClassVar[int] = 16

    def pack(self) -> bytes:
        """The header bytes."""
        return self._S.pack(
            self.capture_id,
            self.index,
            self.count,
            self.tx,
            self.n_tx,
            self.n_samples,
            self.temperature_centi,
            self.flags,
        )

    @classmethod
    def unpack(cls, payload: bytes) -> DataHeader:
        """Parse the first 16 bytes of a DATA payload."""
        if len(payload) < cls.SIZE or (len(payload) - cls.SIZE) % 2:
            raise FrameError(
                f"DATA payload must be 16 header bytes and int16 samples, got {len(payload)} bytes"
            )
        return cls(*cls._S.unpack_from(payload))

    @property
    def temperature_c(self) -> float | None:
        """Temperature in deg C, or None."""
        return _from_centi(self.temperature_centi)


@dataclass(frozen=True)
class Read:
    """READ: send chunks ``first .. first+count-1`` of a held capture again (no new firing)."""

    capture_id: int
    first: int
    count: int
    _S: ClassVar[struct.Struct] = struct.Struct("<IHH")

    def pack(self) -> bytes:
        """The payload bytes."""
        return self._S.pack(self.capture_id, self.first, self.count)

    @classmethod
    def unpack(cls, payload: bytes) -> Read:
        """Parse a payload."""
        _check_size("READ", payload, cls._S.size)
        return cls(*cls._S.unpack(payload))


@dataclass(frozen=True)
class Status:
    """STATUS reply.

    Attributes:
        uptime_ms: Milliseconds since the last reset (wraps).
        temperature_centi: Air temperature, hundredths of a deg C, or NO_TEMPERATURE.
        flags: Bit 0: ADC overrun since the last STATUS; bit 1: transmitter fault.
        captures: Captures fired since reset.
        bad_frames: Received frames the board dropped (CRC, COBS, length).
        last_capture_id: The capture held for READ (0: none).
    """

    uptime_ms: int
    temperature_centi: int
    flags: int
    captures: int
    bad_frames: int
    last_capture_id: int
    _S: ClassVar[struct.Struct] = struct.Struct("<IhHIII")

    def pack(self) -> bytes:
        """The payload bytes."""
        return self._S.pack(
            self.uptime_ms,
            self.temperature_centi,
            self.flags,
            self.captures,
            self.bad_frames,
            self.last_capture_id,
        )

    @classmethod
    def unpack(cls, payload: bytes) -> Status:
        """Parse a payload."""
        _check_size("STATUS", payload, cls._S.size)
        return cls(*cls._S.unpack(payload))

    @property
    def temperature_c(self) -> float | None:
        """Temperature in deg C, or None."""
        return _from_centi(self.temperature_centi)


@dataclass(frozen=True)
class SetPose:
    """SET_POSE (emulator only): the emulated bar's pose in its world, float64 x, y, heading."""

    x: float
    y: float
    heading: float
    _S: ClassVar[struct.Struct] = struct.Struct("<ddd")

    def pack(self) -> bytes:
        """The payload bytes."""
        return self._S.pack(self.x, self.y, self.heading)

    @classmethod
    def unpack(cls, payload: bytes) -> SetPose:
        """Parse a payload."""
        _check_size("SET_POSE", payload, cls._S.size)
        return cls(*cls._S.unpack(payload))


@dataclass(frozen=True)
class ErrorReply:
    """ERROR reply: a code, the refused request's type and a short UTF-8 explanation."""

    code: int
    request: int
    message: str = ""
    _S: ClassVar[struct.Struct] = struct.Struct("<HB")

    def pack(self) -> bytes:
        """The payload bytes (the message cut to 200 bytes)."""
        return self._S.pack(self.code, self.request) + self.message.encode()[:200]

    @classmethod
    def unpack(cls, payload: bytes) -> ErrorReply:
        """Parse a payload."""
        if len(payload) < cls._S.size:
            raise FrameError(f"ERROR payload of {len(payload)} bytes is shorter than 3")
        code, request = cls._S.unpack_from(payload)
        return cls(code, request, payload[cls._S.size :].decode("utf-8", "replace"))


def centi(temperature_c: float | None) -> int:
    """A temperature as the wire's hundredths of a degree (NO_TEMPERATURE for None)."""
    return _centi(temperature_c)
