"""An emulated board on a pseudo-terminal, backed by the acoustic simulator.

:class:`EmulatedBoard` is the firmware's logic (docs/board-protocol.md, section 4): one
request frame in, reply frames out, captures from :class:`SimulatedBackend`.
:class:`BoardEmulator` serves it on a pty, in a thread (tests) or in the foreground
(``sonar-env board emulate``), with fault injection and an optional baud-rate throttle.

Noise: a capture draws exactly what ``SimulatedBackend.acquire(pose, rng)`` draws, from a
generator seeded with ``seed`` (or, when the host sends a noise key with ACQUIRE, from that
key), so the same seed gives the same echoes through the simulator and through the pty.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import select
import termios
import threading
import time
import tty
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from sonar_env import geometry
from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.physics import PhysicsModel
from sonar_env.acoustics.rig import Rig
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.board import messages as msg
from sonar_env.board.errors import FrameError
from sonar_env.board.faults import FaultInjector, FaultSpec, FrameFate
from sonar_env.board.messages import ErrorCode, HelloFlags
from sonar_env.board.protocol import (
    PROTOCOL_MINOR,
    PROTOCOL_VERSION,
    UNSOLICITED,
    Frame,
    FrameDecoder,
    MessageType,
    encode,
    from_board,
)
from sonar_env.geometry import Pose
from sonar_env.scene import Scene
from sonar_env.scene_io import scene_from_json, scene_to_json

#: The emulator's scene when none is given: three 2.5 cm poles ahead of the origin pose
#: (facing +x), the one at 0.68 m hidden behind the one at 0.60 m.
DEFAULT_SCENE = Scene([(0.60, 0.00), (0.68, 0.00), (0.57, 0.07)])
#: Nominal UART rate the emulator reports in HELLO (the LaunchPad's).
NOMINAL_BAUD = 921_600
#: Firmware version the emulator reports.
EMULATOR_FIRMWARE = (1, 0, 0)
#: Samples per DATA frame: one channel of the paper's 1024 samples.
CHUNK_SAMPLES = 1024
#: The MSP432 ADC14's fastest conversion rate, samples per second.
MAX_SAMPLE_RATE = 1_000_000


class _KeyedNoise:
    """Stands in for a generator whose one draw is ``key``.

    The simulator draws exactly one raw 64-bit word per capture
    (:func:`sonar_env.acoustics.simulator.noise_key`); a host that sends that word with
    ACQUIRE gets the capture its own generator would have given in the simulator.
    """

    def __init__(self, key: int) -> None:
        self._key = key
        self.bit_generator = self

    def random_raw(self) -> int:
        return self._key


class EmulatedBoard:
    """The firmware's side of the protocol, with the simulator for transducers.

    Attributes:
        backend: The simulator (its ``scene`` is the emulated world).
        pose: The emulated bar's pose in that world.
        rig: The rig as configured now (CONFIGURE changes samples, rate, cycles, gain).
        board_id: The 64-bit identity reported in HELLO.
        firmware_mode: Behave as real firmware: no EMULATOR flag, emulator-only commands
            refused with ERROR UNSUPPORTED (to test a host against what a board does).
        physics: The simulator's physics (default: the current model;
            ``PhysicsModel.legacy()`` matches SonarMapping-v0's simulated captures).
    """

    def __init__(
        self,
        scene: Scene | None = None,
        pose: Pose | None = None,
        rig: Rig | None = None,
        medium: Medium | None = None,
        *,
        seed: int | None = None,
        noise_free: bool = False,
        board_id: int | None = None,
        firmware_mode: bool = False,
        chunk_samples: int = CHUNK_SAMPLES,
        physics: PhysicsModel | None = None,
    ) -> None:
        rig = rig if rig is not None else Rig.paper()
        if rig.adc_bits > 16:
            raise ValueError(
                f"the wire carries int16 samples; a {rig.adc_bits}-bit ADC does not fit "
                "(use adc_bits <= 16 in the rig)"
            )
        if rig.n_transducers > 16:
            raise ValueError(
                f"the protocol addresses up to 16 transducers, got {rig.n_transducers}"
            )
        if not 1 <= chunk_samples <= 4096:
            raise ValueError(f"chunk_samples must lie in 1..4096, got {chunk_samples}")
        self._nominal_rig = rig
        self.rig = rig
        self.medium = medium if medium is not None else Medium()
        self.physics = physics
        self.backend = SimulatedBackend(
            DEFAULT_SCENE if scene is None else scene,
            rig=rig,
            medium=self.medium,
            physics=physics,
        )
        self.pose = pose if pose is not None else Pose()
        self.noise_free = noise_free
        self.rng = None if noise_free else np.random.default_rng(seed)
        self.board_id = (
            board_id if board_id is not None else 0x454D_5500_0000_0000 | ((seed or 0) & 0xFFFFFFFF)
        )
        self.firmware_mode = firmware_mode
        self.chunk_samples = chunk_samples
        self.max_samples = max(1024, rig.n_samples)
        self._boot = time.monotonic()
        self.reset()
        # Compile (or load) the simulator's kernels now, not on the first ACQUIRE.
        self.backend.acquire(self.pose, None)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """What a reset does: configuration back to defaults, capture counters to zero."""
        if self.rig != self._nominal_rig:
            self._set_rig(self._nominal_rig)
        self.tx_order = tuple(range(self.rig.n_transducers))
        self.gain_centidb = 0
        self.captures = 0
        self.bad_frames = 0
        # A reset ends the connection's session: READY and the next HELLO are plain.
        self.session: int | None = None
        self._held: tuple[int, int, int, NDArray[np.int16]] | None = None  # id, tx, n_tx, samples
        self._boot = time.monotonic()

    def _set_rig(self, rig: Rig) -> None:
        self.rig = rig
        self.backend = SimulatedBackend(
            self.backend.scene, rig=rig, medium=self.medium, physics=self.physics
        )

    @property
    def scene(self) -> Scene:
        """The emulated world."""
        return self.backend.scene

    @scene.setter
    def scene(self, scene: Scene) -> None:
        self.backend.scene = scene

    def ready(self) -> Frame:
        """The READY frame sent after a (re)start."""
        cause = msg.ResetCause.RESET_PIN
        return Frame(
            MessageType.READY,
            UNSOLICITED,
            msg.Ready(PROTOCOL_VERSION, PROTOCOL_MINOR, cause).pack(),
        )

    def hello(self) -> msg.Hello:
        """The HELLO reply for the current configuration."""
        flags = HelloFlags.TEMPERATURE | (0 if self.firmware_mode else HelloFlags.EMULATOR)
        return msg.Hello(
            protocol_major=PROTOCOL_VERSION,
            protocol_minor=PROTOCOL_MINOR,
            firmware=EMULATOR_FIRMWARE,
            board_id=self.board_id,
            flags=int(flags),
            adc_bits=self.rig.adc_bits,
            sample_rate_hz=round(self.rig.sample_rate),
            n_samples=self.rig.n_samples,
            max_samples=self.max_samples,
            carrier_hz=round(self.rig.center_frequency_hz),
            burst_cycles=self.rig.burst_cycles,
            chunk_samples=self.chunk_samples,
            baud=NOMINAL_BAUD,
            positions_um=tuple((round(x * 1e6), round(y * 1e6)) for x, y in self.rig.positions),
        )

    def config(self) -> msg.Config:
        """The configuration applied now."""
        return msg.Config(
            self.tx_order,
            self.rig.burst_cycles,
            round(self.rig.sample_rate),
            self.rig.n_samples,
            self.gain_centidb,
        )

    # ------------------------------------------------------------------ requests
    def handle(self, frame: Frame) -> list[Frame]:
        """Reply frames to one received frame (none for frames a host does not send)."""
        if from_board(frame.type):
            return []  # a board's own frame echoed back (loop-back wiring): ignore
        try:
            kind = MessageType(frame.type)
        except ValueError:
            return [self._error(frame, ErrorCode.UNKNOWN_TYPE, f"unknown type 0x{frame.type:02x}")]
        handler = _HANDLERS.get(kind)
        if handler is None:
            return [self._error(frame, ErrorCode.UNKNOWN_TYPE, f"{kind.name} is not a request")]
        try:
            return getattr(self, handler)(frame)
        except FrameError as exc:
            return [self._error(frame, ErrorCode.BAD_LENGTH, str(exc))]
        except Exception as exc:
            # The reference firmware never dies of a frame: whatever one does is answered
            # with an ERROR, and the next is served.
            return [self._error(frame, ErrorCode.BAD_VALUE, f"{type(exc).__name__}: {exc}")]

    def _error(self, frame: Frame, code: ErrorCode, text: str) -> Frame:
        return Frame(MessageType.ERROR, frame.seq, msg.ErrorReply(code, frame.type, text).pack())

    def _ack(self, frame: Frame) -> list[Frame]:
        return [Frame(MessageType.ACK, frame.seq, bytes([frame.type]))]

    def _on_hello(self, frame: Frame) -> list[Frame]:
        # 1.1: a 4-byte nonce starts this connection's session (the reply is keyed with it);
        # an empty HELLO is a 1.0 host's: no session, plain CRCs.
        if len(frame.payload) not in (0, msg.HELLO_NONCE_SIZE):
            raise FrameError(
                f"HELLO payload must be empty or a {msg.HELLO_NONCE_SIZE}-byte nonce, got "
                f"{len(frame.payload)} bytes"
            )
        self.session = msg.unpack_nonce(frame.payload) if frame.payload else None
        return [Frame(MessageType.HELLO_REPLY, frame.seq, self.hello().pack())]

    def _on_configure(self, frame: Frame) -> list[Frame]:
        if frame.payload:
            c = msg.Config.unpack(frame.payload)
            n = self.rig.n_transducers
            problem = None
            if sorted(c.tx_order) != list(range(n)):
                problem = f"tx_order must be a permutation of 0..{n - 1}, got {list(c.tx_order)}"
            elif not 1 <= c.burst_cycles <= 255:
                problem = f"burst_cycles must lie in 1..255, got {c.burst_cycles}"
            elif not 2 * self.rig.center_frequency_hz < c.sample_rate_hz <= MAX_SAMPLE_RATE:
                problem = (
                    f"sample_rate_hz must lie above {2 * self.rig.center_frequency_hz:g} "
                    f"and at most {MAX_SAMPLE_RATE}, got {c.sample_rate_hz}"
                )
            elif not 16 <= c.n_samples <= self.max_samples:
                problem = f"n_samples must lie in 16..{self.max_samples}, got {c.n_samples}"
            elif not -2000 <= c.gain_centidb <= 4000:
                problem = f"gain must lie in -20..40 dB, got {c.gain_centidb / 100:g}"
            if problem:
                return [self._error(frame, ErrorCode.BAD_VALUE, problem)]
            gain = 10.0 ** (c.gain_centidb / 2000.0)
            self._set_rig(
                dataclasses.replace(
                    self._nominal_rig,
                    burst_cycles=c.burst_cycles,
                    sample_rate=float(c.sample_rate_hz),
                    n_samples=c.n_samples,
                    # The emulated receive gain scales the echoes (crosstalk is set in counts).
                    source_counts=self._nominal_rig.source_counts * gain,
                )
            )
            self.tx_order = c.tx_order
            self.gain_centidb = c.gain_centidb
            self._held = None
        return [Frame(MessageType.CONFIG, frame.seq, self.config().pack())]

    def _on_acquire(self, frame: Frame) -> list[Frame]:
        a = msg.Acquire.unpack(frame.payload)
        n = self.rig.n_transducers
        if a.tx != msg.FULL_MATRIX and a.tx >= n:
            return [self._error(frame, ErrorCode.BAD_VALUE, f"tx {a.tx} is not in 0..{n - 1}")]
        if a.noise_key is not None and self.firmware_mode:
            return [self._error(frame, ErrorCode.UNSUPPORTED, "ACQUIRE noise key: emulator only")]
        rng: Any = self.rng if a.noise_key is None else _KeyedNoise(a.noise_key)
        if self.noise_free:
            rng = None
        echoes = self.backend.simulator.acquire(self.scene, self.pose, cast(Any, rng))
        if a.tx != msg.FULL_MATRIX:
            echoes = echoes[a.tx : a.tx + 1]
        samples = echoes.astype(np.int16)
        self.captures += 1
        self._held = (self.captures, a.tx, samples.shape[0], samples.reshape(-1))
        return self._chunks(frame.seq, 0, None)

    def _chunks(self, seq: int, first: int, count: int | None) -> list[Frame]:
        assert self._held is not None
        capture_id, tx, n_tx, flat = self._held
        total = -(-flat.size // self.chunk_samples)
        last = total if count is None else min(total, first + count)
        temperature = msg.centi(self.medium.temperature_c)
        full = 1 << (self.rig.adc_bits - 1)
        frames = []
        for i in range(first, last):
            part = flat[i * self.chunk_samples : (i + 1) * self.chunk_samples]
            clipped = int(part.min() <= -full or part.max() >= full - 1)
            head = msg.DataHeader(
                capture_id, i, total, tx, n_tx, self.rig.n_samples, temperature, clipped
            )
            frames.append(Frame(MessageType.DATA, seq, head.pack() + part.astype("<i2").tobytes()))
        return frames

    def _on_read(self, frame: Frame) -> list[Frame]:
        r = msg.Read.unpack(frame.payload)
        if self._held is None or self._held[0] != r.capture_id:
            held = self._held[0] if self._held else 0
            return [
                self._error(
                    frame, ErrorCode.NO_CAPTURE, f"capture {r.capture_id} not held (holding {held})"
                )
            ]
        total = -(-self._held[3].size // self.chunk_samples)
        if r.count < 1 or r.first + r.count > total:
            return [
                self._error(frame, ErrorCode.BAD_VALUE, f"chunks {r.first}+{r.count} of {total}")
            ]
        return self._chunks(frame.seq, r.first, r.count)

    def _on_status(self, frame: Frame) -> list[Frame]:
        status = msg.Status(
            uptime_ms=int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF,
            temperature_centi=msg.centi(self.medium.temperature_c),
            flags=0,
            captures=self.captures,
            bad_frames=self.bad_frames,
            last_capture_id=self._held[0] if self._held else 0,
        )
        return [Frame(MessageType.STATUS_REPLY, frame.seq, status.pack())]

    def _emulator_only(self, frame: Frame) -> Frame | None:
        if self.firmware_mode:
            name = MessageType(frame.type).name
            return self._error(frame, ErrorCode.UNSUPPORTED, f"{name} is emulator-only")
        return None

    def _on_set_pose(self, frame: Frame) -> list[Frame]:
        if (refused := self._emulator_only(frame)) is not None:
            return [refused]
        p = msg.SetPose.unpack(frame.payload)
        try:
            self.pose = Pose(p.x, p.y, p.heading)
        except ValueError as exc:
            return [self._error(frame, ErrorCode.BAD_VALUE, str(exc))]
        return self._ack(frame)

    def _on_set_scene(self, frame: Frame) -> list[Frame]:
        if (refused := self._emulator_only(frame)) is not None:
            return [refused]
        try:
            self.scene = scene_from_json(frame.payload.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            return [self._error(frame, ErrorCode.BAD_SCENE, str(exc))]
        self._held = None
        return self._ack(frame)

    def _on_get_scene(self, frame: Frame) -> list[Frame]:
        if (refused := self._emulator_only(frame)) is not None:
            return [refused]
        return [Frame(MessageType.SCENE, frame.seq, scene_to_json(self.scene).encode())]

    def setup(self) -> dict[str, Any]:
        """What shapes the emulator's echoes beyond its HELLO: physics, rig, air, noise."""
        return {
            "physics": dataclasses.asdict(self.physics or PhysicsModel()),
            "rig": dataclasses.asdict(self._nominal_rig),
            "medium": dataclasses.asdict(self.medium),
            "noise_free": self.noise_free,
        }

    def _on_get_setup(self, frame: Frame) -> list[Frame]:
        if (refused := self._emulator_only(frame)) is not None:
            return [refused]
        text = json.dumps(self.setup(), sort_keys=True, separators=(",", ":"))
        return [Frame(MessageType.SETUP, frame.seq, text.encode())]


_HANDLERS = {
    MessageType.HELLO: "_on_hello",
    MessageType.CONFIGURE: "_on_configure",
    MessageType.ACQUIRE: "_on_acquire",
    MessageType.READ: "_on_read",
    MessageType.STATUS: "_on_status",
    MessageType.SET_POSE: "_on_set_pose",
    MessageType.SET_SCENE: "_on_set_scene",
    MessageType.GET_SCENE: "_on_get_scene",
    MessageType.GET_SETUP: "_on_get_setup",
}


class BoardEmulator:
    """Serves an :class:`EmulatedBoard` on a pseudo-terminal.

    The host opening the pty's slave side is taken as the DTR reset: the board resets and
    sends READY after ``boot_delay``; the host closing it resets the board again.

    Example:
        >>> with BoardEmulator(EmulatedBoard(noise_free=True)) as emu:  # doctest: +SKIP
        ...     with BoardBackend(emu.port) as bb:
        ...         bb.acquire(Pose())

    Attributes:
        board: The emulated firmware.
        faults: The fault injector on the transmit side.
        baud: Throttle on bytes sent (None: as fast as the pty takes them).
        port: The slave device path once started.
    """

    def __init__(
        self,
        board: EmulatedBoard | None = None,
        *,
        faults: FaultSpec | None = None,
        fault_seed: int | None = None,
        baud: int | None = None,
        boot_delay: float = 0.05,
    ) -> None:
        if baud is not None and baud <= 0:
            raise ValueError(f"baud must be a positive rate, got {baud}")
        self.board = board if board is not None else EmulatedBoard()
        # Faults draw from their own stream so that they never shift the noise.
        seeds = np.random.SeedSequence(fault_seed)
        self.faults = FaultInjector(faults or FaultSpec(), np.random.default_rng(seeds))
        self.baud = baud
        self.boot_delay = boot_delay
        self.port = ""
        self.frames_sent = 0
        self.bytes_sent = 0
        self._master = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._gone = False
        self._line_free = 0.0

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> str:
        """Open the pty (raw mode) and return the slave device path."""
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        self.port = os.ttyname(slave)
        # The slave is not held open here, so the master sees POLLHUP while no host has it.
        os.close(slave)
        os.set_blocking(master, False)
        self._master = master
        return self.port

    def start(self) -> str:
        """Open the pty and serve it in a daemon thread; return the device path."""
        port = self.open()
        self._thread = threading.Thread(target=self.serve, name="board-emulator", daemon=True)
        self._thread.start()
        return port

    def request_stop(self) -> None:
        """Ask :meth:`serve` to return (safe from a signal handler: it only sets a flag)."""
        self._stop.set()

    def stop(self) -> None:
        """Stop serving and close the pty (the device path goes away)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._close_master()

    def unplug(self) -> None:
        """Close the pty now, as pulling the USB cable would."""
        self._gone = True
        self._close_master()

    def __enter__(self) -> BoardEmulator:
        if self._master < 0:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close_master(self) -> None:
        if self._master >= 0:
            fd, self._master = self._master, -1
            os.close(fd)

    # ------------------------------------------------------------------ serving
    def serve(self) -> None:
        """Serve until :meth:`stop` (or a ``disconnect_after`` fault); call after :meth:`open`."""
        decoder = FrameDecoder()
        decoder.plain = frozenset({MessageType.HELLO})  # a host may start a session anew
        poller = select.poll()
        poller.register(self._master, select.POLLIN)
        connected = False
        while not self._stop.is_set() and not self._gone and self._master >= 0:
            events = poller.poll(50)
            hup = any(ev & (select.POLLHUP | select.POLLERR) for _, ev in events)
            if hup:
                if connected:  # the host closed the port: DTR drops, the board resets
                    connected = False
                    self.board.reset()
                    decoder.clear()
                time.sleep(0.005)
                continue
            if not connected:
                connected = True
                self.board.reset()
                time.sleep(self.boot_delay)
                self._send(self.board.ready())
            if not events:
                continue
            try:
                data = os.read(self._master, 65536)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EINTR):
                    continue
                if exc.errno == errno.EIO:
                    continue  # the host went away between poll and read
                raise
            bad_before = decoder.rejected
            for packet in decoder.packets(data):
                # Each packet under the session its predecessor (a HELLO) left.
                decoder.session = self.board.session
                frame = decoder.take(packet)
                if frame is None:
                    continue
                for reply in self.board.handle(frame):
                    if not self._send(reply):
                        break
            self.board.bad_frames += decoder.rejected - bad_before
        if self._gone:
            self._close_master()

    def _send(self, frame: Frame) -> bool:
        """Send one frame through the faults; False once the port is gone."""
        fate = self.faults.fate()
        if fate is FrameFate.SILENT:
            return True
        session = None if frame.type == MessageType.READY else self.board.session
        data = self.faults.mangle(encode(frame, session))
        if fate is FrameFate.DISCONNECT:
            self._write(data[: len(data) // 2])
            self.unplug()
            return False
        if self.faults.spec.delay_ms:
            time.sleep(self.faults.spec.delay_ms / 1e3)
        self._write(data)
        self.frames_sent += 1
        return True

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        # The UART's line: a frame starts when the previous one has left (a FIFO in front
        # of it lets the firmware prepare the next frame meanwhile).
        start = max(time.monotonic(), self._line_free)
        self._line_free = start + len(data) * 10.0 / self.baud if self.baud else 0.0
        sent = 0
        stalled_since: float | None = None
        while sent < len(view) and self._master >= 0:
            piece = view[sent : sent + 256] if self.baud else view[sent:]
            if self.baud:
                # Bytes leave at baud / 10 per second (8N1), as on the UART.
                due = start + sent * 10.0 / self.baud
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            try:
                n = os.write(self._master, piece)
            except BlockingIOError:
                n = 0
            except OSError:
                return  # the host went away
            if n:
                sent += n
                self.bytes_sent += n
                stalled_since = None
                continue
            # The pty buffer is full: the host is not reading. A UART would drop bytes; give
            # a reader a second, then drop the rest of the frame.
            now = time.monotonic()
            stalled_since = stalled_since or now
            if now - stalled_since > 1.0 or self._stop.is_set():
                return
            select.select([], [self._master], [], 0.05)


def parse_pose(text: str) -> Pose:
    """Parse ``"X,Y,HEADING"``: metres, metres, degrees, as on every sonar-env command.

    The heading was radians here before; ``1.5708rad`` is still taken (with a warning).

    Raises:
        ValueError: If it is not three finite numbers.
    """
    return geometry.parse_pose(text, "--pose")
