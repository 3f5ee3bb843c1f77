"""A GRBL 1.1 controller emulated on a pseudo-terminal, for tests and for trying the stage.

It speaks the subset a positioning stage uses: the start-up banner (again after ``^X``),
``$H`` homing, ``$X`` unlock, ``G90``/``G91``, ``G21``, ``G0``/``G1`` with X, Y, A and F,
the real-time ``?`` status report ``<State|MPos:x,y,z,a|FS:f,0>``, soft limits (``ALARM:2``),
an injectable hard limit (``ALARM:1``) and ``error:N`` for what it does not know. Moves
take ``distance / speed`` of wall time, interpolated in the status reports.

Run ``python -m sonar_env.motion.grbl_emulator`` to get one: it prints its pty path and
serves until interrupted.
"""

from __future__ import annotations

import math
import os
import re
import select
import threading
import time
import tty

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


class GrblEmulator:
    """A GRBL controller on a pty (see the module docstring).

    Args:
        speed_mm_s: Speed of every move, mm/s (degrees/s on A); high values make tests fast.
        travel_mm: Soft-limit travel of X and Y: machine positions must stay in [0, travel].
        require_homing: Start in the alarm state until ``$H`` (or ``$X``), as GRBL with
            homing enabled does.
        homing_s: Duration of the homing cycle, seconds.
    """

    def __init__(
        self,
        speed_mm_s: float = 2000.0,
        travel_mm: tuple[float, float] = (1000.0, 1000.0),
        require_homing: bool = True,
        homing_s: float = 0.05,
    ) -> None:
        self.speed = float(speed_mm_s)
        self.travel = (float(travel_mm[0]), float(travel_mm[1]))
        self.require_homing = require_homing
        self.homing_s = float(homing_s)
        self.position = {"X": 0.0, "Y": 0.0, "Z": 0.0, "A": 0.0}
        self.lines: list[str] = []  # every line received, for tests
        self._from = dict(self.position)
        self._to = dict(self.position)
        self._t0 = self._t1 = 0.0
        self._absolute = True
        self._feed = 0.0
        self.state = "Alarm" if require_homing else "Idle"
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="grbl-emulator", daemon=True)
        self._pending = b""

    def start(self) -> str:
        """Start serving; returns the pty path to open."""
        self._send(BANNER)
        self._thread.start()
        return self.path

    def close(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> GrblEmulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def trip_hard_limit(self) -> None:
        """A limit switch closes: ``ALARM:1``, motion stops where it is."""
        with self._lock:
            self._freeze()
            self.state = "Alarm"
        self._send(b"ALARM:1\r\n")

    # ------------------------------------------------------------------ serving
    def _send(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError:
            pass

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                time.sleep(0.01)
                continue
            self._pending += data
            self._process()

    def _process(self) -> None:
        out = bytearray()
        buf = self._pending
        i = 0
        keep = bytearray()
        while i < len(buf):
            b = buf[i]
            if b == 0x3F:  # '?': real time, answered at once, never part of a line
                out += self._status_report()
            elif b == 0x18:  # ^X soft reset
                with self._lock:
                    if self.state in ("Run", "Home"):
                        self._freeze()
                    self.state = "Alarm" if self.require_homing else "Idle"
                keep.clear()
                out += BANNER
            elif b in (0x0A, 0x0D):
                line = keep.decode("ascii", "replace").strip()
                keep.clear()
                if line:
                    out += self._line(line)
            else:
                keep.append(b)
            i += 1
        self._pending = bytes(keep)
        if out:
            self._send(bytes(out))

    def _now_position(self) -> dict[str, float]:
        if self.state not in ("Run", "Home"):
            return dict(self.position)
        t = time.monotonic()
        if t >= self._t1:
            self.position = dict(self._to)
            self.state = "Idle"
            return dict(self.position)
        f = (t - self._t0) / max(self._t1 - self._t0, 1e-9)
        return {k: self._from[k] + f * (self._to[k] - self._from[k]) for k in self.position}

    def _freeze(self) -> None:
        self.position = self._now_position()
        self._to = dict(self.position)
        self._t1 = time.monotonic()

    def _status_report(self) -> bytes:
        with self._lock:
            pos = self._now_position()
            state = "Run" if self.state == "Home" else self.state
            text = ",".join(f"{pos[k]:.3f}" for k in "XYZA")
            return f"<{state}|MPos:{text}|FS:{self._feed:.0f},0>\r\n".encode()

    def _line(self, line: str) -> bytes:
        self.lines.append(line)
        upper = line.upper().replace(" ", "")
        with self._lock:
            self._now_position()
            if upper == "$H":
                self._start_motion({"X": 0.0, "Y": 0.0, "A": 0.0}, self.homing_s, "Home")
                # GRBL answers $H only when the cycle is done.
                while self.state == "Home":
                    self._lock.release()
                    time.sleep(0.005)
                    self._lock.acquire()
                    self._now_position()
                return b"ok\r\n"
            if upper == "$X":
                if self.state == "Alarm":
                    self.state = "Idle"
                return b"[MSG:Caution: Unlocked]\r\nok\r\n"
            if upper.startswith("$"):
                return b"error:3\r\n"
            words = _WORD.findall(upper)
            if not words or "".join(f"{k}{v}" for k, v in words) != upper:
                return b"error:20\r\n"
            if self.state == "Alarm":
                return b"error:9\r\n"
            target = dict(self.position if self.state != "Run" else self._to)
            motion = False
            for letter, value in words:
                v = float(value)
                if letter == "G":
                    if v == 90:
                        self._absolute = True
                    elif v == 91:
                        self._absolute = False
                    elif v in (0, 1):
                        motion = True
                    elif v != 21:
                        return b"error:20\r\n"
                elif letter == "F":
                    self._feed = v
                elif letter in ("X", "Y", "Z", "A"):
                    motion = True
                    target[letter] = v if self._absolute else target[letter] + v
                else:
                    return b"error:20\r\n"
            if not motion:
                return b"ok\r\n"
            if not (0.0 <= target["X"] <= self.travel[0] and 0.0 <= target["Y"] <= self.travel[1]):
                self._freeze()
                self.state = "Alarm"
                return b"ALARM:2\r\n"
            start = self._now_position()
            dist = max(abs(target[k] - start[k]) for k in "XYZA")
            self._start_motion(target, dist / self.speed, "Run")
            return b"ok\r\n"

    def _start_motion(self, target: dict[str, float], duration: float, state: str) -> None:
        self.position = self._now_position()
        self._from = dict(self.position)
        self._to = {**self.position, **target}
        self._t0 = time.monotonic()
        self._t1 = self._t0 + max(duration, 0.0)
        if math.isclose(duration, 0.0):
            self.position = dict(self._to)
            self.state = "Idle"
        else:
            self.state = state


def main() -> int:  # pragma: no cover (interactive)
    """Serve an emulated GRBL stage until interrupted; print its pty path first."""
    emu = GrblEmulator()
    print(emu.start(), flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
