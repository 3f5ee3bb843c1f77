"""BoardBackend over real pyserial on a real pty, against the emulator (in a thread).

Covers the issue's reliability figures at CI size: identical noise-free captures, bit
identity with the simulator, recovery through a faulty line, a typed timeout on a silent
board within +-50 ms, a typed error on an unplug mid-frame, reconnect after a replug, the
emulator-only commands, CONFIGURE and the sensing-matrix check, and the v0 env on a board.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from recon import RoiGrid, SensingMatrix
from sonar_env import Medium, Pose, Rig, Scene, SimulatedBackend
from sonar_env.board import (
    BoardBackend,
    BoardCommandError,
    BoardDisconnected,
    BoardError,
    BoardProtocolError,
    BoardRigMismatch,
    BoardTimeout,
    BoardUnsupported,
)
from sonar_env.board.emulator import DEFAULT_SCENE, BoardEmulator, EmulatedBoard
from sonar_env.board.faults import FaultSpec
from sonar_env.board.messages import ErrorCode
from sonar_env.board.protocol import Frame, MessageType

BOARD_ID = 0x5EED_0000_0000_0001


def start(faults: FaultSpec | None = None, seed: int | None = 0, **board: object) -> BoardEmulator:
    emu = BoardEmulator(
        EmulatedBoard(board_id=BOARD_ID, seed=seed, **board),  # type: ignore[arg-type]
        faults=faults,
        fault_seed=seed,
    )
    emu.start()
    return emu


def test_hello_and_noise_free_captures(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port, timeout=2.0) as bb:
        assert bb.is_emulator and bb.board_id == f"{BOARD_ID:016x}"
        assert (bb.n_tx, bb.n_rx, bb.n_samples, bb.sample_rate) == (4, 4, 1024, 200e3)
        assert bb.hello.positions == Rig.paper().positions
        a = bb.acquire(Pose())
        b = bb.acquire(Pose())
        assert a.echoes.shape == (4, 4, 1024) and a.echoes.dtype == np.float64
        assert np.abs(a.echoes).max() > 0 and np.array_equal(a.echoes, b.echoes)
        assert a.temperature_c == 20.0 and a.sample_rate == 200e3
        assert a.meta["capture_id"] + 1 == b.meta["capture_id"]
        assert a.meta["board_id"] == bb.board_id and a.meta["retries"] == 0
        expected = SimulatedBackend(DEFAULT_SCENE, Rig.paper()).acquire(Pose()).echoes
        assert np.array_equal(a.echoes, expected)
        one = bb.capture(tx=2)
        assert np.array_equal(one.echoes[0], a.echoes[2])
        assert bb.status().captures == 3


def test_same_seed_bit_identical_to_the_simulator() -> None:
    emu = start(seed=11)
    try:
        with BoardBackend(emu.port) as bb:
            sim = SimulatedBackend(DEFAULT_SCENE, Rig.paper())
            own = np.random.default_rng(11)  # the emulator's --seed stream
            for pose in (Pose(), Pose(0.02, -0.01, 0.1), Pose(0.02, -0.01, 0.1)):
                assert np.array_equal(bb.acquire(pose).echoes, sim.acquire(pose, own).echoes)
            # A generator handed to acquire() drives the emulator's noise as it would the
            # simulator's, and advances the same.
            r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
            got = bb.acquire(Pose(0.01, 0.0, 0.0), r1).echoes
            assert np.array_equal(got, sim.acquire(Pose(0.01, 0.0, 0.0), r2).echoes)
            assert r1.integers(1 << 62) == r2.integers(1 << 62)
    finally:
        emu.stop()


def test_faulty_line_returns_only_clean_captures(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port) as bb:
        clean = bb.acquire(Pose()).echoes
    emu = start(FaultSpec(corrupt=3e-5, drop=3e-5, insert=1e-5), seed=2, noise_free=True)
    try:
        got, errors = 0, 0
        with BoardBackend(emu.port, timeout=1.0) as bb:
            for _ in range(25):
                try:
                    assert np.array_equal(bb.acquire(Pose()).echoes, clean)
                    got += 1
                except BoardError:
                    errors += 1
            assert got >= 24, f"{got}/25 returned, {errors} errors"
            assert bb.stats.retries > 0 and bb.stats.chunks_reread > 0
            assert bb.rejected_frames > 0
    finally:
        emu.stop()


def test_silent_board_times_out_on_time() -> None:
    emu = start(FaultSpec(silence_after=2), noise_free=True)  # READY and HELLO, then nothing
    try:
        with BoardBackend(emu.port, timeout=0.4, retries=0) as bb:
            t0 = time.monotonic()
            with pytest.raises(BoardTimeout, match="no ACQUIRE reply") as info:
                bb.capture()  # no pose: nothing but the ACQUIRE goes out
            assert abs(time.monotonic() - t0 - 0.4) < 0.05
            assert "baud rate" in str(info.value)
    finally:
        emu.stop()


def test_loop_url_is_a_silent_board() -> None:
    # loop:// echoes the host's own requests back; they are not board frames.
    t0 = time.monotonic()
    with pytest.raises(BoardTimeout, match="no HELLO reply"):
        BoardBackend("loop://", timeout=0.2, retries=1)
    assert abs(time.monotonic() - t0 - 0.4) < 0.1


def test_unplug_mid_frame_raises_disconnected_quickly() -> None:
    emu = start(FaultSpec(disconnect_after=6), noise_free=True)  # READY, HELLO, 4 chunks
    try:
        bb = BoardBackend(emu.port, timeout=1.0, retries=0, reconnect_timeout=0.3)
        t0 = time.monotonic()
        with pytest.raises(BoardDisconnected, match="went away"):
            bb.acquire(Pose())
        assert time.monotonic() - t0 < 2.0
        bb.close()
        with pytest.raises(BoardDisconnected, match="closed"):
            bb.acquire(Pose())
    finally:
        emu.stop()


def test_reconnect_after_a_replug(tmp_path: Path) -> None:
    link = tmp_path / "ttyBOARD"  # what /dev/serial/by-id/ gives a real board
    first = start(noise_free=True)
    os.symlink(first.port, link)
    second = None
    try:
        with BoardBackend(str(link), timeout=1.0, reconnect_timeout=3.0) as bb:
            bb.configure(n_samples=512)
            before = bb.acquire(Pose()).echoes
            first.unplug()
            second = start(noise_free=True)
            link.unlink()
            os.symlink(second.port, link)
            after = bb.acquire(Pose())
            assert bb.stats.reconnects == 1
            # The replugged board was reset; the driver put its configuration back.
            assert after.echoes.shape == (4, 4, 512) and np.array_equal(after.echoes, before)
            assert after.meta["capture_id"] == 1
    finally:
        first.stop()
        if second is not None:
            second.stop()


def test_reconnect_to_another_board_is_refused(tmp_path: Path) -> None:
    link = tmp_path / "ttyBOARD"
    first = start(noise_free=True)
    os.symlink(first.port, link)
    other = BoardEmulator(EmulatedBoard(board_id=7, noise_free=True))
    try:
        bb = BoardBackend(str(link), timeout=1.0, reconnect_timeout=3.0)
        first.unplug()
        other.start()
        link.unlink()
        os.symlink(other.port, link)
        with pytest.raises(BoardProtocolError, match="different board"):
            bb.acquire(Pose())
        bb.close()
    finally:
        first.stop()
        other.stop()


def test_port_is_exclusive(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port):
        with pytest.raises(BoardDisconnected, match="another program holds the port"):
            BoardBackend(emulator.port)


def test_missing_port_says_what_to_check() -> None:
    with pytest.raises(BoardDisconnected, match="port name"):
        BoardBackend("/dev/ttyNO_SUCH_BOARD")
    with pytest.raises(ValueError, match="timeout"):
        BoardBackend("loop://", timeout=0)


def test_emulator_only_commands(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port) as bb:
        assert bb.get_scene() == DEFAULT_SCENE
        scene = Scene([(0.5, 0.05)])
        bb.set_scene(scene)
        assert bb.get_scene() == scene and emulator.board.scene == scene
        bb.acquire(Pose(0.1, 0.0, 0.2))
        assert emulator.board.pose == Pose(0.1, 0.0, 0.2)  # acquire() moved the bar
        empty = bb.set_scene(Scene()) or bb.acquire(Pose(0.1, 0.0, 0.2)).echoes
        sim = SimulatedBackend(Scene(), Rig.paper()).acquire(Pose(0.1, 0.0, 0.2)).echoes
        assert np.array_equal(empty, sim)  # an empty scene is the background capture


def test_real_firmware_refuses_emulator_commands() -> None:
    emu = start(noise_free=True, firmware_mode=True)
    try:
        with BoardBackend(emu.port) as bb:
            assert not bb.is_emulator and bb.get_scene() is None
            with pytest.raises(BoardUnsupported, match="SET_POSE"):
                bb.set_pose(Pose(0.1, 0.0, 0.0))
            with pytest.raises(BoardUnsupported):
                bb.set_scene(Scene())
            bb.acquire(Pose(0.3, 0.0, 0.0), np.random.default_rng(0))  # pose: bookkeeping only
            assert emu.board.pose == Pose()
    finally:
        emu.stop()


def _matrix(n_samples: int = 1024, sample_rate: float = 200e3, n_tx: int = 4) -> SensingMatrix:
    H = np.ones((n_tx * 4 * n_samples, 1))
    return SensingMatrix(H, RoiGrid(1, 1), n_tx=n_tx, n_samples=n_samples, sample_rate=sample_rate)


def test_configure_and_the_sensing_matrix_check(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port) as bb:
        bb.check_sensing_matrix(_matrix())
        with pytest.raises(BoardRigMismatch, match="samples: board 1024, matrix 512"):
            bb.check_sensing_matrix(_matrix(512))
        with pytest.raises(BoardRigMismatch, match="sample rate"):
            bb.check_sensing_matrix(_matrix(sample_rate=250e3))
        with pytest.raises(BoardRigMismatch, match="channels"):
            bb.check_sensing_matrix(_matrix(n_tx=2))
        applied = bb.configure(n_samples=512, tx_order=(3, 2, 1, 0))
        assert applied.n_samples == 512 and applied.tx_order == (3, 2, 1, 0)
        bb.check_sensing_matrix(_matrix(512))
        assert bb.acquire(Pose()).echoes.shape == (4, 4, 512)
        with pytest.raises(BoardCommandError, match=r"BAD_VALUE.*n_samples"):
            bb.configure(n_samples=5000)
        with pytest.raises(BoardCommandError, match=r"BAD_VALUE.*permutation"):
            bb.configure(tx_order=(0, 0, 1, 2))


def test_v0_env_on_the_emulator_matches_the_simulator() -> None:
    from sonar_env import SonarMappingEnv
    from sonar_env.acoustics.physics import PhysicsModel
    from sonar_env.sensing.model import simulated_background

    rig = Rig.paper()
    scene = Scene([(0.72, 0.5), (0.80, 0.5), (0.70, 0.58)])
    start_pose = Pose(0.1, 0.5, 0.0)
    # v0 simulates with the legacy physics; the emulator is told to do the same.
    emu = start(seed=None, scene=scene, rig=rig, physics=PhysicsModel.legacy())
    try:
        with BoardBackend(emu.port) as bb:
            board_env = SonarMappingEnv(
                backend=bb, reward="infogain", background=simulated_background(rig, Medium())
            )
            sim_env = SonarMappingEnv(reward="infogain")
            opts = {"scene": scene, "pose": start_pose}
            obs_b, _ = board_env.reset(seed=3, options=opts)
            obs_s, _ = sim_env.reset(seed=3, options=opts)
            for action in (None, 1, 4, 2):
                if action is not None:
                    obs_b, rb, *_ = board_env.step(action)
                    obs_s, rs, *_ = sim_env.step(action)
                    assert rb == rs
                for key in obs_s:
                    assert np.array_equal(obs_b[key], obs_s[key]), key
            assert emu.board.pose == sim_env.true_pose
    finally:
        emu.stop()


@pytest.mark.slow
def test_cli_emulate_info_acquire(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "sonar_env.cli"]
    proc = subprocess.Popen(
        [*exe, "board", "emulate", "--noise-free", "--seed", "1"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/")
        info = subprocess.run(
            [*exe, "board", "info", "--port", port], capture_output=True, text=True
        )
        assert info.returncode == 0 and "1024 samples" in info.stdout
        out = tmp_path / "cap.npz"
        run = subprocess.run(
            [*exe, "board", "acquire", "--port", port, "--out", str(out)], capture_output=True
        )
        assert run.returncode == 0
        assert np.load(out)["echoes"].shape == (4, 4, 1024)
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0


def test_bench_measure_reports_its_keys(emulator: BoardEmulator) -> None:
    from sonar_env.board.bench import measure

    with BoardBackend(emulator.port) as bb:
        out = measure(bb, 5, warmup=1)
    assert out["acquisitions_per_s"] > 0 and out["host_overhead_ms"] >= 0
    # 16 DATA frames of 2,064-byte payloads plus framing, and the ACQUIRE request.
    assert 33_000 < out["bytes_per_acquisition"] < 34_000
    assert out["wire_ms"] == pytest.approx(out["bytes_per_acquisition"] * 10 / 921_600 * 1e3)


def test_cli_parsers_refuse_bad_input(tmp_path: Path) -> None:
    import math
    import warnings

    from sonar_env.board.emulator import parse_pose
    from sonar_env.cli.board import load_rig
    from sonar_env.cli.calibrate import parse_pose as calibrate_pose
    from sonar_env.geometry import RadiansWarning

    # One unit for headings on every command: degrees (board emulate took radians once).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert parse_pose("0.1,-0.2,90") == Pose(0.1, -0.2, math.radians(90))
        assert parse_pose("0,0,45deg") == calibrate_pose("0,0,45") == Pose(0, 0, math.pi / 4)
        assert parse_pose("0,0,2.5").heading == math.radians(2.5)
    with pytest.warns(RadiansWarning, match="taken as 90 degrees"):
        assert parse_pose("0,0,1.5707963267948966rad") == Pose(0, 0, math.pi / 2)
    with pytest.warns(RadiansWarning, match="read in degrees.*write 180"):
        assert parse_pose("0,0,3.1416").heading == math.radians(3.1416)
    with pytest.raises(ValueError, match="X,Y,HEADING"):
        parse_pose("1,2")
    # --rig takes the JSON itself or a path.
    assert load_rig('{"rx_gain_db": [0, 0, 0, 6]}').rx_gain_db == (0.0, 0.0, 0.0, 6.0)
    with pytest.raises(ValueError, match="no such file; give a path, or the JSON itself"):
        load_rig(str(tmp_path / "missing.json"))
    with pytest.raises(ValueError, match="--rig: not valid JSON"):
        load_rig("{rx_gain_db: 1}")
    rig_file = tmp_path / "rig.json"
    rig_file.write_text('{"noise_lsb": 0.5, "rx_gain_db": [0, 0, 0, 0]}')
    rig = load_rig(rig_file)
    assert rig.noise_lsb == 0.5 and rig.rx_gain_db == (0.0, 0.0, 0.0, 0.0)
    assert rig.tx_gain_db == Rig.paper().tx_gain_db
    rig_file.write_text('{"noise": 1}')
    with pytest.raises(ValueError, match="unknown Rig fields"):
        load_rig(rig_file)
    with pytest.raises(ValueError, match="int16"):
        EmulatedBoard(rig=Rig.paper(adc_bits=18))


@pytest.mark.slow
def test_thousand_acquisitions_through_a_faulty_line() -> None:
    """The issue's figure: corrupt=1e-5,drop=1e-5, 1,000 acquisitions, all clean, >= 95%."""
    exe = [sys.executable, "-m", "sonar_env.cli", "board", "emulate", "--noise-free"]
    clean_emu = start(noise_free=True, seed=3)
    with BoardBackend(clean_emu.port) as bb:
        clean = bb.acquire(Pose()).echoes
    clean_emu.stop()
    proc = subprocess.Popen(
        [*exe, "--seed", "3", "--faults", "corrupt=1e-5,drop=1e-5"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        got = wrong = errors = needed_retries = 0
        with BoardBackend(port) as bb:
            for _ in range(1000):
                try:
                    acq = bb.acquire(Pose())
                except BoardError:
                    errors += 1
                    continue
                got += 1
                wrong += not np.array_equal(acq.echoes, clean)
                needed_retries += acq.meta["retries"] > 0
            stats = bb.stats
        print(
            f"faults: {got}/1000 returned, {wrong} wrong, {errors} errors, {needed_retries} "
            f"needed retries ({stats.retries} re-sends, {stats.chunks_reread} chunks re-read, "
            f"{bb.rejected_frames} corrupt frames dropped)"
        )
        assert wrong == 0 and got >= 950
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_unplug_during_the_handshake_is_typed() -> None:
    emu = start(FaultSpec(disconnect_after=1), noise_free=True)  # READY, then half a HELLO
    try:
        with pytest.raises(BoardDisconnected, match="handshake"):
            BoardBackend(emu.port, timeout=1.0)
    finally:
        emu.stop()


def test_a_board_reset_mid_session_is_recovered(emulator: BoardEmulator) -> None:
    with BoardBackend(emulator.port) as bb:
        bb.configure(n_samples=256)
        before = bb.acquire(Pose()).echoes
        # A brown-out: the board restarts on its own and says READY.
        emulator.board.reset()
        emulator._send(emulator.board.ready())
        after = bb.acquire(Pose())
        assert bb.stats.board_resets == 1
        assert after.echoes.shape == (4, 4, 256) and np.array_equal(after.echoes, before)
        # Capture 1 may have been fired before the driver read READY; it is discarded.
        assert after.meta["capture_id"] in (1, 2)


def test_a_board_backend_refuses_pickle_and_copy(emulator: BoardEmulator) -> None:
    import copy
    import pickle

    import gymnasium as gym

    import sonar_env

    with BoardBackend(emulator.port) as bb:
        for share in (pickle.dumps, copy.copy):
            with pytest.raises(
                TypeError, match=r"cannot be pickled or copied.*BoardBackend\(url\)"
            ):
                share(bb)
        # A deep copy (gymnasium copies specs) is the backend itself: one owner per port.
        assert copy.deepcopy(bb) is bb and copy.deepcopy({"backend": bb})["backend"] is bb
        # Nothing was shared or closed: the original still captures.
        assert bb.acquire(Pose()).echoes.shape == (4, 4, 1024)
        env = gym.make(sonar_env.ENV_ID_V1, backend=bb, reward="infogain", randomize=False)
        with pytest.raises(TypeError, match=f"BoardBackend cannot be pickled.*{emulator.port}"):
            pickle.dumps(env)


class _Replayer(BoardEmulator):
    """Keeps the DATA frames of one connection and sends them again, verbatim, before the
    fresh reply on a later one: a stale buffer, or a line that echoes an old session."""

    def __init__(self, board: EmulatedBoard) -> None:
        super().__init__(board)
        self.kept: list[bytes] = []
        self.replay = False
        self._keep = False

    def _send(self, frame: Frame) -> bool:
        if self.replay and frame.type == MessageType.DATA and self.kept:
            for data in self.kept:
                self._write(data)
            self.kept = []
        self._keep = not self.replay and frame.type == MessageType.DATA
        return super()._send(frame)

    def _write(self, data: bytes) -> None:
        if self._keep:
            self.kept.append(data)
        super()._write(data)


def test_frames_of_an_earlier_connection_are_refused() -> None:
    emu = _Replayer(EmulatedBoard(board_id=BOARD_ID, noise_free=True, scene=Scene([(0.6, 0.0)])))
    emu.start()
    try:
        with BoardBackend(emulator_port := emu.port) as bb:
            first = bb.acquire(Pose()).echoes
        assert len(emu.kept) == 16  # one capture's chunks, as they went on the wire
        emu.board.scene = Scene([(0.5, 0.1)])
        emu.replay = True
        with BoardBackend(emulator_port) as bb:
            # Same requests, same sequence numbers, capture id 1 again: only the session
            # (the HELLO nonce seeding every CRC) tells the old chunks from the new.
            got = bb.acquire(Pose())
            assert bb.rejected_frames >= 16
        fresh = SimulatedBackend(Scene([(0.5, 0.1)])).acquire(Pose()).echoes
        assert np.array_equal(got.echoes, fresh) and not np.array_equal(got.echoes, first)
    finally:
        emu.stop()


def test_a_hostile_set_scene_is_refused_and_the_emulator_serves_on(
    emulator: BoardEmulator,
) -> None:
    with BoardBackend(emulator.port) as bb:
        deep = ("[" * 5000 + "]" * 5000).encode()  # a RecursionError once, in serve()
        with pytest.raises(BoardCommandError, match=r"BAD_SCENE.*nests deeper") as err:
            bb.request(MessageType.SET_SCENE, deep, MessageType.ACK)
        assert err.value.code == ErrorCode.BAD_SCENE
        with pytest.raises(BoardCommandError, match=r"BAD_SCENE.*JSON number"):
            bb.request(MessageType.SET_SCENE, b'{"poles": [[true, 0]]}', MessageType.ACK)
        assert bb.get_scene() == DEFAULT_SCENE
        assert bb.acquire(Pose()).echoes.shape == (4, 4, 1024)


def test_a_baud_rate_other_than_the_boards_is_warned(emulator: BoardEmulator) -> None:
    from sonar_env.board import BoardProtocolWarning

    with pytest.warns(
        BoardProtocolWarning, match="opened at 115200 baud, the board reports 921600"
    ):
        BoardBackend(emulator.port, baud=115200).close()
    cmd = [sys.executable, "-m", "sonar_env.cli", "board", "info", "--port", emulator.port]
    r = subprocess.run(
        [*cmd, "--baud", "115200"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0
    assert r.stderr.startswith("sonar-env: warning: the port") and r.stderr.count("\n") == 1


def test_a_1_0_board_still_works_with_a_warning() -> None:
    """Firmware 1.0 ignores the HELLO nonce and answers with plain CRCs."""
    import dataclasses

    from sonar_env.board import BoardProtocolWarning

    class Board10(EmulatedBoard):
        def handle(self, frame: Frame) -> list[Frame]:
            if frame.type == MessageType.HELLO:
                old = dataclasses.replace(self.hello(), protocol_minor=0)
                return [Frame(MessageType.HELLO_REPLY, frame.seq, old.pack())]
            return super().handle(frame)

    emu = BoardEmulator(Board10(noise_free=True, scene=Scene([(0.6, 0.0)])))
    emu.start()
    try:
        with pytest.warns(BoardProtocolWarning, match="protocol 1.0"):
            bb = BoardBackend(emu.port)
        with bb:
            got = bb.acquire(Pose()).echoes
        assert np.array_equal(got, SimulatedBackend(Scene([(0.6, 0.0)])).acquire(Pose()).echoes)
    finally:
        emu.stop()


def test_the_emulator_reports_its_setup_and_real_firmware_does_not() -> None:
    from sonar_env.acoustics.physics import PhysicsModel

    emu = start(noise_free=True, physics=PhysicsModel.legacy(), medium=Medium(24.0))
    try:
        with BoardBackend(emu.port) as bb:
            setup = bb.emulator_setup()
        assert setup is not None and setup["medium"]["temperature_c"] == 24.0
        assert setup["physics"] == dataclasses.asdict(PhysicsModel.legacy())
        assert setup["rig"]["positions"] == [list(p) for p in Rig.paper().positions]
    finally:
        emu.stop()
    emu = start(firmware_mode=True)
    try:
        with BoardBackend(emu.port) as bb:
            assert bb.emulator_setup() is None
            with pytest.raises(BoardUnsupported):
                bb.request(MessageType.GET_SETUP, b"", MessageType.SETUP)
    finally:
        emu.stop()
