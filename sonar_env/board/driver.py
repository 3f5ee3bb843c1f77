"""The board as an acquisition backend: the request layer of docs/board-protocol.md.

The link layer (:mod:`sonar_env.board.link`: the port, frames, sequence numbers) carries
the frames; this module gives them their meaning.

:class:`BoardBackend` opens the port (exclusively), lets the board reset on DTR and waits
for its READY, reads its HELLO (the rig), then serves :meth:`~BoardBackend.acquire` with
full-matrix captures. Every wait is on the monotonic clock; corrupt frames are dropped by
the CRC and counted; lost chunks of a capture are read again (READ, no new firing); an
unanswered request is sent again up to ``retries`` times; an unplugged port is reopened
with back-off. A capture is returned only when every chunk arrived, under the request's
sequence number and one capture id: never a stale or mixed one.
"""

from __future__ import annotations

import json
import math
import secrets
import time
import warnings
from typing import Any, NoReturn, SupportsIndex, cast

import numpy as np
import serial
from numpy.typing import NDArray

from sonar_env.acoustics.simulator import noise_key
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.board import messages as msg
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
from sonar_env.board.link import (
    DEFAULT_BAUD,
    LinkStats,
    SerialLink,
    Unplugged,
    open_hint,
)
from sonar_env.board.messages import ErrorCode
from sonar_env.board.protocol import (
    MAX_PAYLOAD,
    PROTOCOL_VERSION,
    Frame,
    MessageType,
)
from sonar_env.geometry import Pose
from sonar_env.scene import Scene
from sonar_env.scene_io import scene_from_json, scene_to_json


class BoardBackend(AcquisitionBackend):
    """Full-matrix captures from the MSP432 sonar board (or its emulator) over serial.

    Example:
        >>> with BoardBackend("/dev/ttyACM0") as bb:  # doctest: +SKIP
        ...     bb.check_sensing_matrix(H)
        ...     echoes = bb.acquire(Pose()).echoes  # (4, 4, 1024) ADC counts

    Args:
        url: Anything ``serial.serial_for_url`` opens: a device path (``/dev/ttyACM0``,
            ``COM3``), ``hwgrep://VID:PID``, ``loop://``, a pty, ``socket://host:port``.
        timeout: Seconds to wait for the first frame of a reply before sending the
            request again (a silent board raises :class:`BoardTimeout` after
            ``(retries + 1) * timeout``).
        retries: Requests sent again per call after a timeout or a lost chunk.
        baud: UART rate; the board's is 921,600 (a USB CDC port ignores it).
        exclusive: Lock the port (POSIX ``flock``) so that no second program shares it.
        reset: Pulse DTR on open (boards wired for it restart) and wait for READY.
        ready_timeout: Seconds to wait for READY after reopening an unplugged port (the
            first open does not wait: HELLO is sent at once, and again after a READY).
        reconnect_timeout: Seconds to keep reopening an unplugged port (default:
            ``timeout``); a reopened port must send READY before anything is written to it.
        max_payload: Longest frame payload accepted (bounds the receive buffer).

    Attributes:
        url: The port's URL.
        hello: The board's HELLO (versions, identity, rig) from the handshake.
        stats: Link counters (:class:`LinkStats`).

    Raises:
        BoardDisconnected: If the port cannot be opened (the message says why: missing,
            busy, permissions).
        BoardTimeout: If the board does not answer HELLO.
        BoardProtocolError: If it speaks another protocol version.
    """

    nondeterministic = True

    def __init__(
        self,
        url: str,
        *,
        timeout: float = 2.0,
        retries: int = 3,
        baud: int = DEFAULT_BAUD,
        exclusive: bool = True,
        reset: bool = True,
        ready_timeout: float = 0.5,
        reconnect_timeout: float | None = None,
        max_payload: int = MAX_PAYLOAD,
    ) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout}")
        if int(retries) != retries or retries < 0:
            raise ValueError(f"retries must be a non-negative integer, got {retries}")
        if int(baud) != baud or baud <= 0:
            raise ValueError(f"baud must be a positive integer, got {baud}")
        if not (math.isfinite(ready_timeout) and ready_timeout >= 0):
            raise ValueError(f"ready_timeout must be >= 0 seconds, got {ready_timeout}")
        self.url = url
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.baud = int(baud)
        self.exclusive = exclusive
        self.reset = reset
        self.ready_timeout = float(ready_timeout)
        self.reconnect_timeout = float(timeout if reconnect_timeout is None else reconnect_timeout)
        self.stats = LinkStats()
        self._link = SerialLink(
            url,
            baud=self.baud,
            write_timeout=self.timeout,
            exclusive=exclusive,
            max_payload=max_payload,
            stats=self.stats,
        )
        self._session: int | None = None  # this connection's HELLO nonce (protocol 1.1)
        self._last_capture_id = 0
        self._pose_sent: Pose | None = None
        self._config_set: msg.Config | None = None
        self._restarted = False
        self.hello: msg.Hello
        self._open_port()
        try:
            self._handshake(require_ready=False)
        except Unplugged as exc:
            self._close_port()
            raise BoardDisconnected(
                f"the board on {url} went away during the handshake ({exc.__cause__ or exc}): "
                "check the USB cable and the port name"
            ) from exc
        except BaseException:
            self._close_port()
            raise

    # ------------------------------------------------------------------ rig
    @property
    def is_emulator(self) -> bool:
        """True when the HELLO says this is the emulator (SET_POSE etc. are served)."""
        return self.hello.is_emulator

    @property
    def rejected_frames(self) -> int:
        """Frames received and dropped since open: corrupt, or of an earlier connection.

        A frame of another session fails this one's CRC, as a corrupt one does.
        """
        return self._link.decoder.rejected

    @property
    def board_id(self) -> str:
        """The board's 64-bit identity as 16 hex digits."""
        return f"{self.hello.board_id:016x}"

    def _apply_hello(self, hello: msg.Hello) -> None:
        self.hello = hello
        self.n_tx = self.n_rx = hello.n_transducers
        self.n_samples = hello.n_samples
        self.sample_rate = float(hello.sample_rate_hz)

    def check_sensing_matrix(self, H: Any) -> None:
        """Refuse a sensing matrix made for another rig, before any acquisition.

        Args:
            H: A :class:`recon.SensingMatrix` (anything with ``n_tx``, ``n_rx``,
                ``n_samples``, ``sample_rate``).

        Raises:
            BoardRigMismatch: On a channel, sample-count or sample-rate mismatch, saying
                what the board does and how to make the two agree.
        """
        problems = []
        if (H.n_tx, H.n_rx) != (self.n_tx, self.n_rx):
            problems.append(
                f"channels: board {self.n_tx} tx x {self.n_rx} rx, matrix {H.n_tx} x {H.n_rx}"
            )
        if H.n_samples != self.n_samples:
            problems.append(f"samples: board {self.n_samples}, matrix {H.n_samples}")
        if not math.isclose(float(H.sample_rate), self.sample_rate, rel_tol=1e-9):
            problems.append(
                f"sample rate: board {self.sample_rate:g} Hz, matrix {float(H.sample_rate):g} Hz"
            )
        if problems:
            raise BoardRigMismatch(
                f"the sensing matrix does not fit board {self.board_id} on {self.url} ("
                + "; ".join(problems)
                + "): configure the board to match (BoardBackend.configure) or calibrate a "
                "matrix on this board"
            )

    # ------------------------------------------------------------------ port
    def _open_port(self) -> None:
        try:
            self._link.open()
        except (serial.SerialException, OSError) as exc:
            raise BoardDisconnected(open_hint(self.url, exc)) from exc

    def _close_port(self) -> None:
        self._link.close()

    def close(self) -> None:
        """Close the port (idempotent)."""
        self._close_port()

    def __enter__(self) -> BoardBackend:
        return self

    def _not_shareable(self) -> TypeError:
        return TypeError(
            f"a BoardBackend cannot be pickled or copied: it owns the open port {self.url} "
            "(its file descriptor means another file in another process, and a copy would "
            "share and close this one's); pass the URL and open a new BoardBackend(url) where "
            "it is needed, one per port"
        )

    def __reduce_ex__(self, protocol: SupportsIndex) -> NoReturn:
        """Refuse pickling: the port (a file descriptor) means nothing in another process."""
        raise self._not_shareable()

    def __copy__(self) -> NoReturn:
        """Refuse a copy: two objects closing one port would break each other."""
        raise self._not_shareable()

    def __deepcopy__(self, memo: dict[int, Any]) -> BoardBackend:
        """This same object: a port has one owner, so a deep copy never makes a second.

        Gymnasium deep-copies an env's spec, whose kwargs hold the backend; a second
        object on the fd would close the port under this one when it is collected.
        """
        return self

    def _handshake(self, *, require_ready: bool, expect_id: int | None = None) -> None:
        """Reset (DTR), read HELLO (again after READY); check the version and (on reconnect) id.

        HELLO goes out at once: a board that does not restart on DTR answers it; one that
        restarts may lose it while booting, so after its READY the request is sent again
        (without spending a retry). After a reconnect nothing is written before READY, so a
        recycled device name (another pty) is never written to.
        """
        assert self._link.is_open
        if self.reset or require_ready:
            # pyserial's open() flushed the input already; what arrives from here on is the
            # reset's (garbage, then READY), which the framer sorts out.
            self._link.pulse_dtr()
        if require_ready and not self._wait_ready(time.monotonic() + self.ready_timeout):
            raise BoardTimeout(f"no READY from the board on {self.url} after reopening it")
        hello = msg.Hello.unpack(self._hello_exchange())
        if hello.protocol_major != PROTOCOL_VERSION:
            raise BoardProtocolError(
                f"the board on {self.url} speaks protocol v{hello.protocol_major}, this driver "
                f"v{PROTOCOL_VERSION}: update the firmware or sonar-env so that they match"
            )
        if expect_id is not None and hello.board_id != expect_id:
            raise BoardProtocolError(
                f"a different board ({hello.board_id:016x}, not {expect_id:016x}) answered on "
                f"{self.url} after reconnecting: check which board is plugged in, then open a "
                "new BoardBackend"
            )
        if hello.baud != self.baud and not hasattr(self, "hello"):
            # A USB CDC port ignores the rate, a real UART garbles every frame: say which.
            warnings.warn(
                f"the port {self.url} was opened at {self.baud} baud, the board reports "
                f"{hello.baud}: on a real UART nothing will get through (pass "
                f"--baud {hello.baud}); a USB CDC port or a pty ignores the rate",
                BoardProtocolWarning,
                stacklevel=3,
            )
        self._apply_hello(hello)
        self._after_reset()

    def _restart_session(self) -> None:
        """After the board's READY: a new session (the reset ended it), then the configuration."""
        hello = msg.Hello.unpack(self._hello_exchange())
        if hello.board_id != self.hello.board_id:
            raise BoardProtocolError(
                f"a different board ({hello.board_id:016x}, not {self.hello.board_id:016x}) "
                f"answered on {self.url} after a reset: check which board is plugged in, then "
                "open a new BoardBackend"
            )
        self._apply_hello(hello)
        self._after_reset()

    def _after_reset(self) -> None:
        """Forget what a board reset lost; put the user's configuration back."""
        self._restarted = False
        self._last_capture_id = 0
        self._pose_sent = None
        if self._config_set is not None:
            self._apply_config(self._config_set)

    def _hello_payload(self) -> bytes:
        return b"" if self._session is None else msg.pack_nonce(self._session)

    def _hello_exchange(self) -> bytes:
        """HELLO with a fresh nonce: this connection's session (protocol 1.1, section 5.1).

        Until the reply, the decoder takes the session's frames and, with the plain CRC,
        READY, HELLO_REPLY and ERROR: a 1.0 board answers plain. A plain reply of a 1.1
        board cannot be an answer to this HELLO (those are keyed): it is stale.
        """
        self._session = secrets.randbits(32)
        self._link.decoder.session = self._session
        self._link.decoder.plain = frozenset(
            {MessageType.READY, MessageType.HELLO_REPLY, MessageType.ERROR}
        )
        seqs = {self._send(MessageType.HELLO, self._hello_payload())}
        deadline = time.monotonic() + self.timeout
        tries, free_resend = 1, False
        while True:
            frame = self._next_frame(deadline)
            if frame is None:
                if not free_resend:
                    if tries > self.retries:
                        raise self._timeout(MessageType.HELLO, tries)
                    tries += 1
                    self.stats.retries += 1
                free_resend = False
                seqs.add(self._send(MessageType.HELLO, self._hello_payload()))
                deadline = time.monotonic() + self.timeout
                continue
            if frame.type == MessageType.READY:
                self._check_ready(frame)
                # The board (re)booted: a HELLO sent during its boot may be lost. A reply to
                # any of our HELLOs that follows READY is the booted board's.
                free_resend = True
                deadline = min(deadline, time.monotonic() + 0.25)
                continue
            if frame.seq not in seqs:
                self.stats.stale_frames += 1
                continue
            if frame.type == MessageType.ERROR:
                if not frame.keyed and self._session is not None:
                    err = msg.ErrorReply.unpack(frame.payload)
                    if err.code == ErrorCode.BAD_LENGTH and err.request == MessageType.HELLO:
                        # Firmware 1.0 with exact payload sizes: HELLO as 1.0 knows it.
                        self._legacy_session()
                        seqs.add(self._send(MessageType.HELLO, b""))
                        continue
                self._raise_error(frame, MessageType.HELLO)
            if frame.type == MessageType.HELLO_REPLY:
                if frame.keyed or self._session is None:
                    break
                if msg.Hello.unpack(frame.payload).protocol_minor == 0:
                    self._legacy_session()  # a 1.0 board ignores the nonce
                    break
                self.stats.stale_frames += 1
                continue
            self.stats.stale_frames += 1
        # From here on only READY (sent after a reset, before any session) may be plain.
        self._link.decoder.plain = frozenset({MessageType.READY})
        return frame.payload

    def _legacy_session(self) -> None:
        """Talk to a protocol 1.0 board: no session, so no defence against old frames."""
        warnings.warn(
            f"the board on {self.url} speaks protocol 1.0: frames from an earlier connection "
            "cannot be told from this one's; update the firmware to 1.1",
            BoardProtocolWarning,
            stacklevel=4,
        )
        self._session = None
        self._link.decoder.session = None

    def _check_ready(self, frame: Frame) -> None:
        try:
            ready = msg.Ready.unpack(frame.payload)
        except FrameError:
            return
        if ready.protocol_major != PROTOCOL_VERSION:
            raise BoardProtocolError(
                f"the board on {self.url} speaks protocol v{ready.protocol_major}, this "
                f"driver v{PROTOCOL_VERSION}: update the firmware or sonar-env"
            )

    def _wait_ready(self, deadline: float) -> bool:
        while (frame := self._next_frame(deadline)) is not None:
            if frame.type == MessageType.READY:
                self._check_ready(frame)
                return True
            self.stats.stale_frames += 1
        return False

    def _reconnect(self, cause: BaseException) -> None:
        """Reopen the port with back-off until it answers, or raise BoardDisconnected."""
        self._close_port()
        expect = self.hello.board_id
        deadline = time.monotonic() + self.reconnect_timeout
        delay = 0.05
        last: BaseException = cause
        while True:
            try:
                self._open_port()
                self._handshake(require_ready=True, expect_id=expect)
            except BoardProtocolError:
                self._close_port()
                raise
            except (BoardError, Unplugged) as exc:
                last = exc
                self._close_port()
            else:
                self.stats.reconnects += 1
                return
            if time.monotonic() + delay > deadline:
                raise BoardDisconnected(
                    f"the board on {self.url} went away ({cause}) and did not come back within "
                    f"{self.reconnect_timeout:g} s ({last}): check the USB cable and the port "
                    "name (ls /dev/serial/by-id/), then open a new BoardBackend"
                ) from cause
            time.sleep(delay)
            delay = min(2 * delay, 0.5)

    def _reconnecting(self, call: Any, *args: Any) -> Any:
        """Run ``call``; if the port fails under it, reconnect once and run it again."""
        if not self._link.is_open:
            raise BoardDisconnected(f"the port {self.url} is closed: open a new BoardBackend")
        try:
            return call(*args)
        except Unplugged as exc:
            self._reconnect(exc.__cause__ or exc)
        try:
            return call(*args)
        except Unplugged as exc:
            self._close_port()
            raise BoardDisconnected(
                f"the board on {self.url} went away again right after reconnecting "
                f"({exc.__cause__ or exc}): check the USB cable and power"
            ) from exc

    # ------------------------------------------------------------------ frames
    def _send(self, kind: MessageType, payload: bytes) -> int:
        # HELLO starts (or restates) the session, so the board can read it with any key.
        session = None if kind == MessageType.HELLO else self._session
        try:
            return self._link.send(kind, payload, session)
        except serial.SerialTimeoutException as exc:
            raise BoardTimeout(
                f"writing to {self.url} blocked for {self.timeout:g} s: check the flow control "
                "and that the board reads its UART"
            ) from exc

    def _next_frame(self, deadline: float, owed: int = 0) -> Frame | None:
        """The link's next frame; a READY after the handshake marks the board restarted."""
        frame = self._link.next_frame(deadline, owed)
        if frame is not None and frame.type == MessageType.READY and hasattr(self, "hello"):
            # The board restarted under us: its configuration and held capture are gone.
            self.stats.board_resets += 1
            self._restarted = True
        return frame

    def _raise_error(self, frame: Frame, kind: MessageType) -> None:
        err = msg.ErrorReply.unpack(frame.payload)
        try:
            name = ErrorCode(err.code).name
        except ValueError:
            name = f"code {err.code}"
        text = f"the board refused {kind.name} ({name}: {err.message})"
        if err.code == ErrorCode.UNSUPPORTED:
            raise BoardUnsupported(
                text + ": this request is served by the emulator only, or needs newer firmware",
                err.code,
                err.request,
            )
        hints = {
            ErrorCode.BAD_VALUE: ": check the values against the board's HELLO",
            ErrorCode.VERSION: ": update the firmware or sonar-env so that they match",
            ErrorCode.HARDWARE: ": check the transducer wiring and the board's supply",
            ErrorCode.UNKNOWN_TYPE: ": the firmware is older than this driver; update it",
        }
        hint = hints.get(err.code, "")  # type: ignore[call-overload]
        raise BoardCommandError(text + hint, err.code, err.request)

    def _timeout(self, kind: MessageType, tries: int) -> BoardTimeout:
        bad = self._link.decoder.rejected
        noisy = (
            f"; {bad} corrupt frames were dropped so far: check the baud rate ({self.baud}) "
            "and the cable"
            if bad
            else ""
        )
        return BoardTimeout(
            f"no {kind.name} reply from the board on {self.url} within {self.timeout:g} s "
            f"({tries} tries): check that the firmware runs (reset the board), that the port is "
            f"the board's and that the baud rate is {self.baud}{noisy}"
        )

    def _request(self, kind: MessageType, payload: bytes, reply: MessageType) -> bytes:
        """Send an idempotent request; return its reply's payload (retrying on timeout)."""
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retries += 1
            if self._restarted and kind != MessageType.HELLO:
                self._restart_session()  # the board reset: its session is gone
            seq = self._send(kind, payload)
            deadline = time.monotonic() + self.timeout
            while (frame := self._next_frame(deadline)) is not None:
                if self._restarted and kind != MessageType.HELLO:
                    break  # a READY: the request died with the session; send it again
                if frame.seq != seq:
                    self.stats.stale_frames += 1
                    continue
                if frame.type == MessageType.ERROR:
                    if msg.ErrorReply.unpack(frame.payload).code == ErrorCode.BUSY:
                        break
                    self._raise_error(frame, kind)
                if frame.type == reply:
                    return frame.payload
                self.stats.stale_frames += 1
        raise self._timeout(kind, self.retries + 1)

    def request(self, kind: MessageType, payload: bytes, reply: MessageType) -> bytes:
        """Send one idempotent request and return the payload of its reply.

        Args:
            kind: The request type.
            payload: Its payload (see :mod:`sonar_env.board.messages`).
            reply: The reply type expected.

        Returns:
            The reply's payload.

        Raises:
            BoardTimeout: If no reply came after the retries.
            BoardCommandError: If the board answered ERROR (BoardUnsupported for UNSUPPORTED).
            BoardDisconnected: If the port went away and did not come back.
        """
        return cast(bytes, self._reconnecting(self._request, kind, payload, reply))

    # ------------------------------------------------------------------ commands
    def status(self) -> msg.Status:
        """The board's STATUS (uptime, temperature, counters)."""
        return msg.Status.unpack(self.request(MessageType.STATUS, b"", MessageType.STATUS_REPLY))

    def configuration(self) -> msg.Config:
        """The configuration the board applies now (an empty CONFIGURE)."""
        return msg.Config.unpack(self.request(MessageType.CONFIGURE, b"", MessageType.CONFIG))

    def configure(
        self,
        *,
        tx_order: tuple[int, ...] | None = None,
        burst_cycles: int | None = None,
        sample_rate: float | None = None,
        n_samples: int | None = None,
        gain_db: float | None = None,
    ) -> msg.Config:
        """Change the capture configuration (fields left None keep their value).

        The configuration is put back after a reconnect (the reset restores defaults).

        Returns:
            The configuration applied, as the board reports it.

        Raises:
            BoardCommandError: If the board refuses a value (BAD_VALUE, with the range).
        """
        now = self.configuration()
        wanted = msg.Config(
            tuple(tx_order) if tx_order is not None else now.tx_order,
            int(burst_cycles) if burst_cycles is not None else now.burst_cycles,
            round(sample_rate) if sample_rate is not None else now.sample_rate_hz,
            int(n_samples) if n_samples is not None else now.n_samples,
            round(gain_db * 100) if gain_db is not None else now.gain_centidb,
        )
        applied = cast(msg.Config, self._reconnecting(self._apply_config, wanted))
        self._config_set = wanted
        return applied

    def _apply_config(self, config: msg.Config) -> msg.Config:
        applied = msg.Config.unpack(
            self._request(MessageType.CONFIGURE, config.pack(), MessageType.CONFIG)
        )
        hello = msg.Hello.unpack(
            self._request(MessageType.HELLO, self._hello_payload(), MessageType.HELLO_REPLY)
        )
        self._apply_hello(hello)
        return applied

    def set_pose(self, pose: Pose) -> None:
        """Put the emulated bar at ``pose`` (SET_POSE; emulator only).

        Raises:
            BoardUnsupported: On a real board (its bar is moved by hand or by a robot).
        """
        self.request(
            MessageType.SET_POSE,
            msg.SetPose(pose.x, pose.y, pose.heading).pack(),
            MessageType.ACK,
        )
        self._pose_sent = pose

    def set_scene(self, scene: Scene) -> None:
        """Replace the emulated world (SET_SCENE; emulator only; empty: background capture).

        Raises:
            BoardUnsupported: On a real board.
        """
        self.request(MessageType.SET_SCENE, scene_to_json(scene).encode(), MessageType.ACK)

    def emulator_setup(self) -> dict[str, Any] | None:
        """What shapes an emulator's echoes beyond its HELLO (physics, rig, air); else None.

        An emulator started with another ``--physics``, ``--rig`` or ``--temperature`` has
        the same HELLO; a calibration tells them apart by this (GET_SETUP, protocol 1.1).
        None on a real board and on an emulator older than 1.1.
        """
        if not self.is_emulator:
            return None
        try:
            payload = self.request(MessageType.GET_SETUP, b"", MessageType.SETUP)
        except BoardCommandError as exc:
            if exc.code == ErrorCode.UNKNOWN_TYPE:
                return None
            raise
        try:
            setup = json.loads(payload)
        except ValueError as exc:
            raise BoardProtocolError(f"the emulator's SETUP is not JSON ({exc})") from None
        if not isinstance(setup, dict):
            raise BoardProtocolError("the emulator's SETUP is not a JSON object")
        return setup

    def get_scene(self) -> Scene | None:
        """The emulated world (the ground truth of an emulator recording); None on a board."""
        if not self.is_emulator:
            return None
        return scene_from_json(self.request(MessageType.GET_SCENE, b"", MessageType.SCENE))

    # ------------------------------------------------------------------ captures
    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """One full-matrix capture, in ADC counts.

        On the emulator, the bar is first moved to ``pose`` (SET_POSE, when it changed), and
        ``rng``, if given, supplies the capture's noise exactly as the simulator draws it
        (one 64-bit word), so the emulator and :class:`SimulatedBackend` agree bit for bit.
        On a real board ``pose`` is bookkeeping and ``rng`` is ignored.

        Raises:
            BoardTimeout: If the board does not answer after the retries.
            BoardDisconnected: If the port went away and did not come back.
            BoardProtocolError: If the board sends a capture of the wrong shape.
        """
        key = noise_key(rng) if rng is not None and self.is_emulator else None
        return cast(Acquisition, self._reconnecting(self._acquire, pose, msg.FULL_MATRIX, key))

    def capture(self, pose: Pose | None = None, *, tx: int | None = None) -> Acquisition:
        """One capture without a commanded pose (``None``: the bar stays), or of one tx.

        Args:
            pose: As for :meth:`acquire`; None leaves the emulated bar where it is.
            tx: Fire only this transmitter (echoes of shape (1, n_rx, n_samples)); None:
                the full matrix.
        """
        if tx is not None and not 0 <= tx < self.n_tx:
            raise ValueError(f"tx must be a transmitter index in 0..{self.n_tx - 1}, got {tx}")
        code = msg.FULL_MATRIX if tx is None else tx
        return cast(Acquisition, self._reconnecting(self._acquire, pose, code, None))

    def _acquire(self, pose: Pose | None, tx: int, key: int | None) -> Acquisition:
        if self._restarted:
            self._restart_session()
        if pose is not None and self.is_emulator and pose != self._pose_sent:
            self.request(
                MessageType.SET_POSE,
                msg.SetPose(pose.x, pose.y, pose.heading).pack(),
                MessageType.ACK,
            )
            self._pose_sent = pose
        stamp = time.time()
        header, samples, retries = self._capture(tx, key)
        n_tx = self.n_tx if tx == msg.FULL_MATRIX else 1
        echoes = samples.astype(np.float64).reshape(n_tx, self.n_rx, self.n_samples)
        return Acquisition(
            echoes=echoes,
            sample_rate=self.sample_rate,
            pose=pose,
            temperature_c=header.temperature_c if self.hello.has_temperature else None,
            timestamp=stamp,
            meta={
                "backend": "board",
                "board_id": self.board_id,
                "emulator": self.is_emulator,
                "url": self.url,
                "capture_id": header.capture_id,
                "seq": self._link.seq,
                "tx": tx,
                "retries": retries,
                "clipped": bool(header.flags & 1),
            },
        )

    def _gap_timeout(self) -> float:
        # Chunks of one reply follow back to back (spec: at most 20 ms of idle line), so a
        # lost chunk is declared after a few frame times, not after the full timeout.
        frame_bytes = msg.DataHeader.SIZE + 2 * self.hello.chunk_samples + 16
        return min(self.timeout, 0.1 + 3 * frame_bytes * 10 / self.baud)

    def _capture(self, tx: int, key: int | None) -> tuple[msg.DataHeader, NDArray[np.int16], int]:
        """ACQUIRE, collect the chunks, READ the lost ones; retries bounded by ``retries``."""
        n_tx = self.n_tx if tx == msg.FULL_MATRIX else 1
        expected = n_tx * self.n_rx * self.n_samples
        count = -(-expected // self.hello.chunk_samples)
        payload = msg.Acquire(tx, key).pack()
        budget = self.retries
        used = 0
        gap = self._gap_timeout()
        frame_bytes = msg.DataHeader.SIZE + 2 * self.hello.chunk_samples + 16
        while True:
            seqs = {self._send(MessageType.ACQUIRE, payload)}
            kind = MessageType.ACQUIRE
            header: msg.DataHeader | None = None
            chunks: dict[int, bytes] = {}
            reply_end = count - 1  # index of the last chunk the current request returns
            deadline = time.monotonic() + self.timeout
            while len(chunks) < count:
                owed = max(1, count - len(chunks)) * frame_bytes
                frame = self._next_frame(deadline, owed)
                if self._restarted:
                    # The board reset under the capture (READY): it lost the request, the
                    # session and its configuration. Put them back and fire again.
                    self._restart_session()
                    header = None
                    break
                if frame is not None:
                    if frame.seq not in seqs:
                        self.stats.stale_frames += 1
                        continue
                    if frame.type == MessageType.ERROR:
                        code = msg.ErrorReply.unpack(frame.payload).code
                        if code in (ErrorCode.NO_CAPTURE, ErrorCode.BUSY):
                            header = None  # the capture is gone: fire again
                            break
                        self._raise_error(frame, kind)
                    if frame.type != MessageType.DATA:
                        self.stats.stale_frames += 1
                        continue
                    header, index = self._take_chunk(frame, header, chunks, count, tx, n_tx)
                    if len(chunks) == count:
                        break
                    if index != reply_end:
                        deadline = time.monotonic() + gap
                        continue
                # The reply ended (or stopped) with chunks missing.
                if header is None or budget == 0:
                    break
                # Read the lost chunks of the held capture again: no new firing.
                missing = [i for i in range(count) if i not in chunks]
                budget -= 1
                used += 1
                self.stats.retries += 1
                self.stats.chunks_reread += len(missing)
                kind, reply_end = MessageType.READ, missing[-1]
                read = msg.Read(header.capture_id, missing[0], missing[-1] - missing[0] + 1)
                seqs.add(self._send(MessageType.READ, read.pack()))
                deadline = time.monotonic() + self.timeout
            if header is not None and len(chunks) == count:
                self._last_capture_id = header.capture_id
                data = b"".join(chunks[i] for i in range(count))
                samples = np.frombuffer(data, dtype="<i2")
                if samples.size != expected:
                    raise BoardProtocolError(
                        f"capture {header.capture_id} holds {samples.size} samples, the HELLO "
                        f"promises {expected}: the firmware's chunking is wrong; update it"
                    )
                return header, samples, used
            if budget == 0:
                raise self._timeout(MessageType.ACQUIRE, used + 1)
            budget -= 1
            used += 1
            self.stats.retries += 1

    def _take_chunk(
        self,
        frame: Frame,
        header: msg.DataHeader | None,
        chunks: dict[int, bytes],
        count: int,
        tx: int,
        n_tx: int,
    ) -> tuple[msg.DataHeader | None, int]:
        """Check one DATA frame against the capture being collected and keep its samples.

        Returns:
            The capture's header and the chunk's index (-1 for a frame not taken).
        """
        try:
            h = msg.DataHeader.unpack(frame.payload)
        except FrameError:
            self.stats.stale_frames += 1
            return header, -1
        if h.capture_id == self._last_capture_id and h.capture_id != 0:
            self.stats.stale_frames += 1  # the previous capture, answered late
            return header, -1
        shape = (h.count, h.tx, h.n_tx, h.n_samples)
        if shape != (count, tx, n_tx, self.n_samples):
            raise BoardProtocolError(
                f"the board sent a capture of {h.n_tx} tx x {h.n_samples} samples in {h.count} "
                f"chunks (tx {h.tx}) for a request of {n_tx} x {self.n_samples} in {count} "
                "(tx {tx}): the board's configuration changed under the driver; reopen it"
            )
        if header is not None and h.capture_id != header.capture_id:
            raise BoardProtocolError(
                f"chunks of captures {header.capture_id} and {h.capture_id} under one request: "
                "the firmware mixes captures; update it"
            )
        if h.index >= count:
            raise BoardProtocolError(f"chunk index {h.index} of a {count}-chunk capture")
        per = self.hello.chunk_samples
        want = 2 * min(per, n_tx * self.n_rx * self.n_samples - h.index * per)
        if len(frame.payload) - msg.DataHeader.SIZE != want:
            raise BoardProtocolError(
                f"chunk {h.index} carries {len(frame.payload) - msg.DataHeader.SIZE} sample "
                f"bytes, not {want}: the firmware's chunking is wrong; update it"
            )
        chunks.setdefault(h.index, frame.payload[msg.DataHeader.SIZE :])
        return header or h, h.index
