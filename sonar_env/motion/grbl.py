"""A GRBL G-code stage: an XY gantry with a rotary A axis carrying the bar, over serial.

GRBL 1.1's line protocol (https://github.com/gnea/grbl/wiki/Grbl-v1.1-Interface): each
line sent is answered ``ok`` or ``error:N``; ``?`` (a real-time byte, no newline) asks for
a status report ``<Idle|MPos:x,y,z,a|...>``; ``ALARM:N`` arrives unsolicited when a limit
trips, and the machine then refuses motion until ``$X`` or a reset. A move is
``G90 G1 X.. Y.. A.. F..`` (absolute, millimetres and degrees); it returns ``ok`` when
*queued*, so :meth:`GrblMotion.move_to` polls ``?`` until the state is ``Idle``.

The bar's pose maps to the machine as ``x = origin.x + X / 1000``, ``y = origin.y + Y /
1000`` and ``heading = origin.heading + radians(A)``; the rotary axis takes the shorter
way round. URL grammar: ``grbl:PORT`` where PORT is anything ``serial.serial_for_url``
opens (a device, a pty, ``loop://``).
"""

from __future__ import annotations

import math
import re
import time
from typing import Any

from sonar_env.geometry import Pose, wrap_angle
from sonar_env.motion.base import (
    MotionAlarm,
    MotionBackend,
    MotionCommandError,
    MotionError,
    MotionTimeout,
)

#: GRBL 1.1 alarm codes (grbl/doc/csv/alarm_codes_en_US.csv) with what to check.
ALARMS: dict[int, str] = {
    1: "hard limit triggered: a limit switch closed during motion; position is lost, "
    "re-home ($H) after checking the travel",
    2: "soft limit: the target is outside the machine travel; command a pose inside the "
    "stage's range",
    3: "reset while in motion: position may be lost, re-home ($H)",
    4: "probe fail: the probe was not in the expected state",
    5: "probe fail: the probe did not contact",
    6: "homing fail: the cycle was reset",
    7: "homing fail: the safety door opened during homing",
    8: "homing fail: pull-off did not clear the limit switch; check $27 and the switches",
    9: "homing fail: no limit switch found within the search distance; check wiring and $130-$132",
    10: "homing fail: second dual-axis limit switch not found",
    11: "homing required: run the homing cycle ($H) before moving",
}

#: GRBL 1.1 error codes (grbl/doc/csv/error_codes_en_US.csv), the ones a stage meets.
ERRORS: dict[int, str] = {
    1: "a G-code word has no letter",
    2: "a numeric value is malformed",
    3: "unsupported '$' system command",
    8: "'$' command only valid when idle",
    9: "G-code locked out during alarm or jog state: clear the alarm ($X) or re-home ($H)",
    10: "soft limits need homing enabled",
    15: "jog target exceeds machine travel",
    17: "laser mode requires PWM output",
    20: "unsupported or invalid G-code command",
    22: "feed rate has not been set",
    33: "the motion target is invalid",
}

_STATUS = re.compile(r"<([A-Za-z]+)(?::\d+)?\|([^>]*)>")
#: Status fields that are numbers (GRBL 1.1 interface, "Real-time Status Reports"); the
#: others (``Pn:XZ``, ``A:SF``) are letters and are kept as empty lists.
_NUMERIC_FIELDS = frozenset({"MPos", "WPos", "WCO", "Bf", "Ln", "F", "FS", "Ov"})
#: Position fields: the axes the bar's pose is read from.
_POSITION_FIELDS = ("MPos", "WPos", "WCO")


class GrblStatusError(MotionError, ValueError):
    """A GRBL status report that does not parse: never taken for a position."""


def parse_status(line: str) -> tuple[str, dict[str, list[float]]]:
    """``<Idle|MPos:1,2,3,4|FS:0,0>`` -> ``("Idle", {"MPos": [1, 2, 3, 4], "FS": [0, 0]})``.

    Raises:
        GrblStatusError: If ``line`` is not a status report, or a numeric field (``MPos``,
            ``WPos``, ``WCO``, ``FS``, ...) holds something other than finite numbers, or a
            position has fewer than three axes: a garbled report is never a position.
    """
    m = _STATUS.fullmatch(line.strip())
    if m is None:
        raise GrblStatusError(f"not a GRBL status report: {line!r}")
    fields: dict[str, list[float]] = {}
    for part in m.group(2).split("|"):
        key, _, value = part.partition(":")
        if key not in _NUMERIC_FIELDS:
            fields[key] = []
            continue
        try:
            numbers = [float(v) for v in value.split(",")]
        except ValueError:
            numbers = []
        if not numbers or not all(math.isfinite(v) for v in numbers):
            raise GrblStatusError(
                f"GRBL status field {key}:{value} is not a list of numbers ({line.strip()!r}): "
                "check the stage's baud rate and cable, or that it runs GRBL 1.1"
            )
        if key in _POSITION_FIELDS and len(numbers) < 3:
            raise GrblStatusError(
                f"GRBL status field {key} has {len(numbers)} axes, the stage needs X, Y and the "
                f"rotary ({line.strip()!r}): configure GRBL to report at least three axes"
            )
        fields[key] = numbers
    return m.group(1), fields


class GrblMotion(MotionBackend):
    """A GRBL XY + A stage over pyserial.

    Args:
        url: The serial port (device path, pty, ``loop://``; anything ``serial_for_url`` takes).
        baudrate: GRBL's default is 115200.
        feed_mm_min: Feed of the G1 moves, mm/min (the A axis shares it, in deg/min).
        timeout: Seconds to wait for one reply.
        banner_timeout: Seconds to wait for the start-up banner before a soft reset (``^X``).
        move_timeout: Seconds a move may take before :class:`MotionTimeout`.
        poll_s: Interval of the ``?`` status polls while moving.
        origin: The world pose of machine zero (after homing).
        home_on_open: Run ``$H`` when the port opens (a stage with homing switches).
        axes: The G-code letters of the x, y and heading axes.
        serial_factory: ``serial.serial_for_url`` by default (tests may pass another opener).

    Raises:
        MotionTimeout: If the controller does not greet or answer.
        MotionError: If the port cannot be opened (the message says what to check).
    """

    name = "grbl"

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        feed_mm_min: float = 3000.0,
        timeout: float = 2.0,
        banner_timeout: float = 1.5,
        move_timeout: float = 120.0,
        poll_s: float = 0.02,
        origin: Pose | None = None,
        home_on_open: bool = True,
        axes: str = "XYA",
        serial_factory: Any = None,
    ) -> None:
        import serial

        if not feed_mm_min > 0:
            raise ValueError(f"feed_mm_min must be positive, got {feed_mm_min}")
        if len(axes) != 3 or not axes.isalpha():
            raise ValueError(f"axes must be three G-code letters (x, y, heading), got {axes!r}")
        self.url = url
        self.feed = float(feed_mm_min)
        self.timeout = float(timeout)
        self.banner_timeout = float(banner_timeout)
        self.move_timeout = float(move_timeout)
        self.poll_s = float(poll_s)
        self.origin = origin or Pose()
        self.axes = axes.upper()
        opener = serial_factory or serial.serial_for_url
        try:
            self._port = opener(url, baudrate=baudrate, timeout=0.05, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise MotionError(
                f"cannot open the GRBL stage at {url!r} ({exc}): check the cable, the port "
                "name, its permissions (dialout group) and that nothing else holds it"
            ) from exc
        self._buffer = b""
        self._machine: dict[str, float] = {}
        self._wco: list[float] | None = None
        self.version = ""
        try:
            self._greet()
            if home_on_open:
                self.home()
            else:
                self._status()
        except BaseException:
            self._port.close()
            raise

    # ------------------------------------------------------------------ interface
    def move_to(self, pose: Pose) -> Pose:
        """Move to ``pose`` (G90 G1) and wait until the stage is Idle there.

        Raises:
            MotionAlarm: If an alarm trips (soft or hard limit).
            MotionCommandError: If GRBL refuses the move.
            MotionTimeout: If it does not come to rest within ``move_timeout``.
        """
        x_mm = (pose.x - self.origin.x) * 1000.0
        y_mm = (pose.y - self.origin.y) * 1000.0
        a_now = self._machine.get(self.axes[2], 0.0)
        # The shorter way round from where the rotary axis is (no cable wind-up beyond 180).
        delta = wrap_angle(pose.heading - self.origin.heading - math.radians(a_now))
        a_deg = a_now + math.degrees(delta)
        x, y, a = self.axes[0], self.axes[1], self.axes[2]
        self.command(f"G90 G1 {x}{x_mm:.3f} {y}{y_mm:.3f} {a}{a_deg:.3f} F{self.feed:.0f}")
        return self._wait_idle(self.move_timeout)

    def pose(self) -> Pose:
        """The pose the stage reports now (a ``?`` status query)."""
        self._status()
        return self._world()

    def home(self) -> Pose:
        """Run the homing cycle (``$H``); GRBL answers ``ok`` when it is done."""
        self.command("$H", timeout=self.move_timeout)
        return self._wait_idle(self.move_timeout)

    def unlock(self) -> None:
        """Clear an alarm without homing (``$X``); position may be off: prefer :meth:`home`."""
        self.command("$X")

    def close(self) -> None:
        """Close the serial port."""
        if self._port is not None and self._port.is_open:
            self._port.close()

    # ------------------------------------------------------------------ protocol
    def command(self, line: str, timeout: float | None = None) -> None:
        """Send one G-code or ``$`` line and wait for its ``ok``.

        Raises:
            MotionCommandError: On ``error:N``.
            MotionAlarm: On ``ALARM:N``.
            MotionTimeout: Without an answer in ``timeout`` seconds.
        """
        self._port.write(line.encode("ascii") + b"\n")
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            reply = self._readline(deadline, f"the reply to {line!r}")
            if reply == "ok":
                return
            if reply.startswith("error:"):
                code = _code(reply)
                why = ERRORS.get(code, "see the GRBL error code table")
                raise MotionCommandError(f"GRBL refused {line!r}: error:{code} ({why})")
            self._handle_async(reply)

    def _greet(self) -> None:
        # A port open may reset the board (DTR): wait for the banner, else soft-reset (^X).
        deadline = time.monotonic() + self.banner_timeout
        for attempt in range(2):
            try:
                while True:
                    line = self._readline(deadline, "the GRBL start-up banner")
                    if line.startswith("Grbl"):
                        self.version = line
                        return
            except MotionTimeout:
                if attempt == 1:
                    raise MotionTimeout(
                        f"no GRBL banner from {self.url!r} within {self.banner_timeout:.1f} s, "
                        "even after a soft reset: check the port, the baud rate (115200) and that "
                        "the controller runs GRBL"
                    ) from None
                self._port.write(b"\x18")
                deadline = time.monotonic() + self.banner_timeout

    def _status(self) -> str:
        self._port.write(b"?")
        deadline = time.monotonic() + self.timeout
        while True:
            line = self._readline(deadline, "a status report")
            if line.startswith("<"):
                state, fields = parse_status(line)
                if "WCO" in fields:
                    self._wco = fields["WCO"]
                pos = fields.get("WPos") or fields.get("MPos")
                if pos is not None:
                    if "MPos" in fields and "WPos" not in fields and self._wco:
                        pos = [p - w for p, w in zip(pos, self._wco, strict=False)]
                    self._machine = dict(zip("XYZABC"[: len(pos)], pos, strict=False))
                    if self.axes[2] not in self._machine and len(pos) == 3:
                        # A three-axis report: the rotary is wired as Z.
                        self._machine[self.axes[2]] = pos[2]
                if state.startswith("Alarm"):
                    raise MotionAlarm(
                        "the GRBL stage is in alarm state: clear it with home() ($H) after "
                        "checking the travel and the limit switches"
                    )
                return state
            self._handle_async(line)

    def _wait_idle(self, timeout: float) -> Pose:
        deadline = time.monotonic() + timeout
        while True:
            if self._status() == "Idle":
                return self._world()
            if time.monotonic() > deadline:
                raise MotionTimeout(
                    f"the GRBL stage did not come to rest within {timeout:.0f} s "
                    "(still moving or held): check the feed rate and for a feed hold or door"
                )
            time.sleep(self.poll_s)

    def _world(self) -> Pose:
        missing = [k for k in self.axes if k not in self._machine]
        if missing:
            # Never a default of 0: a stage that did not say where it is has not arrived.
            raise GrblStatusError(
                f"the GRBL stage reported no position for axes {', '.join(missing)}: set $10 "
                "so that status reports carry MPos or WPos, with the rotary axis"
            )
        x, y, a = (self._machine[k] for k in self.axes)
        return Pose(
            self.origin.x + x / 1000.0,
            self.origin.y + y / 1000.0,
            wrap_angle(self.origin.heading + math.radians(a)),
        )

    def _handle_async(self, line: str) -> None:
        if line.startswith("ALARM:"):
            code = _code(line)
            raise MotionAlarm(f"GRBL ALARM:{code}: {ALARMS.get(code, 'see the GRBL alarm table')}")
        # [MSG:...], [GC:...], the banner after a reset: informational.

    def _readline(self, deadline: float, what: str) -> str:
        while True:
            nl = self._buffer.find(b"\n")
            if nl >= 0:
                line, self._buffer = self._buffer[:nl], self._buffer[nl + 1 :]
                text = line.decode("ascii", "replace").strip()
                if text:
                    return text
                continue
            if time.monotonic() > deadline:
                raise MotionTimeout(
                    f"GRBL stage at {self.url!r}: no {what} in time; check the cable and "
                    "that the controller is powered"
                )
            chunk = self._port.read(max(1, self._port.in_waiting))
            if chunk:
                self._buffer += chunk
                if len(self._buffer) > 1 << 16:  # a stage never sends this much unanswered
                    self._buffer = self._buffer[-1024:]


def _code(line: str) -> int:
    try:
        return int(line.split(":", 1)[1])
    except (IndexError, ValueError):
        return -1
