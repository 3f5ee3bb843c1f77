"""Motion backends: simulated kinematics, operator prompts, a GRBL stage over a real pty."""

from __future__ import annotations

import io
import math
import os
import threading
import time

import numpy as np
import pytest

from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose
from sonar_env.motion import (
    MotionAlarm,
    MotionCommandError,
    MotionError,
    MotionTimeout,
    OperatorMotion,
    PositionedBackend,
    SimulatedMotion,
    motion_from_spec,
)
from sonar_env.motion.grbl import GrblMotion, GrblStatusError, parse_status
from sonar_env.motion.grbl_emulator import GrblEmulator
from sonar_env.robot import MotionConfig
from sonar_env.scene import Scene


def test_simulated_motion_exact_and_noisy():
    m = SimulatedMotion()
    target = Pose(0.1, 0.2, 0.3)
    assert m.move_to(target) == target and m.pose() == target
    noisy = MotionConfig(pose_noise_xy=0.01, pose_noise_heading=0.01)
    with pytest.raises(ValueError, match="rng"):
        SimulatedMotion(noisy)
    a = SimulatedMotion(noisy, np.random.default_rng(3)).move_to(target)
    b = SimulatedMotion(noisy, np.random.default_rng(3)).move_to(target)
    assert a == b and a != target and math.hypot(a.x - 0.1, a.y - 0.2) < 0.05


def test_operator_motion_prompts_and_reads_the_measured_pose():
    out = io.StringIO()
    m = OperatorMotion(io.StringIO("\n0.11 0.2 10\nnonsense\n\n"), out)
    assert m.move_to(Pose(0.1, 0.0, 0.0)) == Pose(0.1, 0.0, 0.0)
    assert "x=0.100 m" in out.getvalue() and "Enter" in out.getvalue()
    reached = m.move_to(Pose(0.1, 0.2, 0.0))
    assert reached.x == pytest.approx(0.11) and reached.heading == pytest.approx(math.radians(10))
    assert m.move_to(reached) == reached  # no move, no prompt
    m.move_to(Pose(0.0, 0.0, 0.0))  # "nonsense" is refused, then Enter
    assert "could not read" in out.getvalue()
    with pytest.raises(MotionError, match="input closed"):
        m.move_to(Pose(1.0, 1.0, 0.0))


def test_motion_from_spec():
    assert isinstance(motion_from_spec("sim"), SimulatedMotion)
    assert isinstance(motion_from_spec("operator"), OperatorMotion)
    for bad in ("grbl:", "robot", ""):
        with pytest.raises(ValueError, match="grbl:URL"):
            motion_from_spec(bad)


def test_positioned_backend_fires_where_the_bar_went():
    motion = SimulatedMotion(
        MotionConfig(pose_noise_xy=0.005), np.random.default_rng(1), start=Pose()
    )
    scene = Scene([(0.6, 0.0)])
    pb = PositionedBackend(SimulatedBackend(scene), motion)
    acq = pb.acquire(Pose(0.05, 0.0, 0.0))
    assert acq.pose == motion.pose() and acq.pose != Pose(0.05, 0.0, 0.0)
    assert acq.meta["commanded_pose"] == [0.05, 0.0, 0.0] and acq.meta["motion"] == "sim"
    direct = SimulatedBackend(scene).acquire(acq.pose)
    np.testing.assert_array_equal(acq.echoes, direct.echoes)


def test_parse_status():
    state, fields = parse_status("<Idle|MPos:1.000,2.500,0.000,90.000|FS:0,0>")
    assert state == "Idle" and fields["MPos"] == [1.0, 2.5, 0.0, 90.0]
    assert parse_status("<Hold:0|WPos:0,0,0>")[0] == "Hold"
    with pytest.raises(ValueError, match="status"):
        parse_status("ok")


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("<Idle|MPos:zz|FS:0,0>", "MPos:zz"),
        ("<Idle|MPos:zz,0,0,0|FS:0,0>", "MPos:zz,0,0,0"),
        ("<Idle|MPos:1,2,nan,0>", "MPos"),
        ("<Idle|WPos:1,2>", "2 axes"),
        ("<Idle|MPos:>", "MPos"),
        ("<Idle|MPos:1,2,3,4|WCO:x,0,0,0>", "WCO"),
        ("<Idle|MPos:1,2,3,4|FS:fast,0>", "FS"),
    ],
)
def test_a_garbled_grbl_status_is_an_error_never_a_position(line, reason):
    with pytest.raises(GrblStatusError, match=reason) as err:
        parse_status(line)
    assert isinstance(err.value, MotionError) and isinstance(err.value, ValueError)
    # Letter fields are GRBL's own: pins and accessories parse (and are not positions).
    assert parse_status("<Idle|MPos:1,2,3,4|Pn:XZ|A:SF>")[1]["Pn"] == []


class _GarbledGrbl(GrblEmulator):
    """A GRBL whose status reports turn to noise on demand (a bad cable, a wrong baud)."""

    garbled = False

    def _status_report(self) -> bytes:
        if self.garbled:
            return b"<Idle|MPos:zz|FS:0,0>\r\n"
        return super()._status_report()


def test_grbl_stage_refuses_a_garbled_status_over_a_pty():
    with _GarbledGrbl(speed_mm_s=5000.0, travel_mm=(500.0, 500.0)) as emu:
        stage = GrblMotion(emu.path, banner_timeout=0.2, timeout=1.0, move_timeout=5.0)
        try:
            assert stage.move_to(Pose(0.1, 0.0, 0.0)).x == pytest.approx(0.1)
            emu.garbled = True
            with pytest.raises(GrblStatusError, match="MPos:zz"):
                stage.move_to(Pose(0.2, 0.0, 0.0))
            with pytest.raises(GrblStatusError):
                stage.pose()
        finally:
            stage.close()


@pytest.fixture
def grbl():
    with GrblEmulator(speed_mm_s=5000.0, travel_mm=(500.0, 500.0)) as emu:
        stage = GrblMotion(emu.path, banner_timeout=0.2, timeout=1.0, move_timeout=5.0)
        yield emu, stage
        stage.close()


def test_grbl_homes_moves_and_takes_the_short_way_round(grbl):
    emu, stage = grbl
    assert stage.version.startswith("Grbl 1.1") and emu.lines[0] == "$H"
    reached = stage.move_to(Pose(0.1, 0.2, math.radians(170)))
    assert reached.x == pytest.approx(0.1) and reached.y == pytest.approx(0.2)
    assert reached.heading == pytest.approx(math.radians(170), abs=1e-4)
    assert emu.state == "Idle" and emu.position["X"] == pytest.approx(100.0)
    # 170 deg -> -170 deg is 20 deg further on, not 340 back.
    stage.move_to(Pose(0.1, 0.2, math.radians(-170)))
    assert emu.position["A"] == pytest.approx(190.0)
    assert stage.pose().heading == pytest.approx(math.radians(-170), abs=1e-4)
    assert emu.lines[-1].startswith("G90 G1 X100.000 Y200.000 A190.000")


def test_grbl_alarms_and_errors_are_typed(grbl):
    emu, stage = grbl
    with pytest.raises(MotionAlarm, match=r"ALARM:2.*soft limit"):
        stage.move_to(Pose(-0.1, 0.0, 0.0))
    with pytest.raises(MotionCommandError, match=r"error:9.*alarm"):
        stage.move_to(Pose(0.1, 0.0, 0.0))
    assert stage.home() == Pose()
    with pytest.raises(MotionCommandError, match="error:20"):
        stage.command("M3 S1000")
    # A limit switch trips during a slow move.
    emu.speed = 100.0
    threading.Timer(0.1, emu.trip_hard_limit).start()
    with pytest.raises(MotionAlarm, match=r"ALARM:1|alarm state"):
        stage.move_to(Pose(0.3, 0.3, 0.0))
    assert 0.0 < emu.position["X"] < 300.0


def test_grbl_silent_port_times_out():
    master, slave = os.openpty()
    try:
        t = time.monotonic()
        with pytest.raises(MotionTimeout, match="banner"):
            GrblMotion(os.ttyname(slave), banner_timeout=0.2)
        assert time.monotonic() - t < 2.0
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(MotionError, match="cannot open"):
        GrblMotion("/dev/does-not-exist-grbl")
