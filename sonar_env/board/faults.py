"""Fault injection on the emulator's transmit side: what a bad cable or a crashed board does.

``--faults corrupt=P,drop=P,insert=P,delay_ms=D,silence_after=N,disconnect_after=N``:

* ``corrupt=P``: each byte sent has one random bit flipped with probability P;
* ``drop=P``: each byte sent is lost with probability P;
* ``insert=P``: after each byte sent, a random byte is inserted with probability P;
* ``delay_ms=D``: every frame leaves D milliseconds late;
* ``silence_after=N``: the first N frames are sent, then nothing more (a hung board);
* ``disconnect_after=N``: the first N frames are sent, then half of the next one, and the
  port goes away (an unplug mid-frame).

Every draw comes from the generator handed in (the emulator seeds it from ``--seed``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum

import numpy as np


@dataclass(frozen=True)
class FaultSpec:
    """What goes wrong on the line.

    Attributes:
        corrupt: Probability per byte of a flipped bit.
        drop: Probability per byte of its loss.
        insert: Probability per byte of a random byte inserted after it.
        delay_ms: Delay before each frame, milliseconds.
        silence_after: Frames sent before the board falls silent (None: never).
        disconnect_after: Frames sent before the port goes away mid-frame (None: never).
    """

    corrupt: float = 0.0
    drop: float = 0.0
    insert: float = 0.0
    delay_ms: float = 0.0
    silence_after: int | None = None
    disconnect_after: int | None = None

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "insert"):
            p = getattr(self, name)
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ValueError(f"fault {name}={p}: a probability per byte must lie in [0, 1]")
        if not (math.isfinite(self.delay_ms) and self.delay_ms >= 0):
            raise ValueError(f"fault delay_ms={self.delay_ms} must be a non-negative number")
        for name in ("silence_after", "disconnect_after"):
            n = getattr(self, name)
            if n is not None and (int(n) != n or n < 0):
                raise ValueError(f"fault {name}={n} must be a non-negative number of frames")

    @property
    def any(self) -> bool:
        """True when some fault is set."""
        return self != FaultSpec()


def parse_faults(spec: str) -> FaultSpec:
    """Parse ``"corrupt=1e-5,drop=1e-5"`` (the ``--faults`` grammar; empty: no faults).

    Raises:
        ValueError: On an unknown key, a missing ``=`` or a bad number, saying which.
    """
    known = {f.name for f in fields(FaultSpec)}
    values: dict[str, float | int] = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"fault {item!r} needs a value: write KEY=VALUE")
        if key not in known:
            raise ValueError(f"unknown fault {key!r}; known faults: {', '.join(sorted(known))}")
        try:
            number = float(text)
        except ValueError:
            raise ValueError(f"fault {key}={text!r}: the value must be a number") from None
        if key.endswith("_after"):
            if not number.is_integer():
                raise ValueError(f"fault {key}={text}: a number of frames must be an integer")
            values[key] = int(number)
        else:
            values[key] = number
    return FaultSpec(**values)  # type: ignore[arg-type]


class FrameFate(Enum):
    """What happens to the next frame."""

    SEND = "send"
    SILENT = "silent"
    DISCONNECT = "disconnect"


class FaultInjector:
    """Applies a :class:`FaultSpec` to the frames the emulator sends.

    Attributes:
        spec: The faults.
        frames: Frames offered so far.
        corrupted: Bits flipped so far.
        dropped: Bytes dropped so far.
        inserted: Bytes inserted so far.
    """

    def __init__(self, spec: FaultSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.frames = 0
        self.corrupted = self.dropped = self.inserted = 0

    def fate(self) -> FrameFate:
        """Count one more frame and say whether it is sent, swallowed or cut by an unplug."""
        self.frames += 1
        s = self.spec
        if s.disconnect_after is not None and self.frames > s.disconnect_after:
            return FrameFate.DISCONNECT
        if s.silence_after is not None and self.frames > s.silence_after:
            return FrameFate.SILENT
        return FrameFate.SEND

    def mangle(self, data: bytes) -> bytes:
        """``data`` after the per-byte faults (corrupt, then insert, then drop)."""
        s = self.spec
        if not (s.corrupt or s.drop or s.insert):
            return data
        n = len(data)
        rng = self.rng
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        if s.corrupt:
            k = int(rng.binomial(n, s.corrupt))
            if k:
                where = rng.integers(0, n, k)
                bits = rng.integers(0, 8, k).astype(np.uint8)
                np.bitwise_xor.at(arr, where, np.left_shift(np.uint8(1), bits))
                self.corrupted += k
        if s.insert:
            k = int(rng.binomial(n, s.insert))
            if k:
                where = np.sort(rng.integers(1, n + 1, k))
                arr = np.insert(arr, where, rng.integers(0, 256, k).astype(np.uint8))
                self.inserted += k
        if s.drop:
            k = int(rng.binomial(arr.size, s.drop))
            if k:
                where = np.unique(rng.integers(0, arr.size, k))
                arr = np.delete(arr, where)
                self.dropped += where.size
        return arr.tobytes()
