"""Calibration that never loses a column: resume after interruption and SIGKILL, bit for bit;
SensingMatrix in HDF5; retiming H for another temperature against the model."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from recon import RoiGrid, SensingMatrix
from sonar_env.acoustics.medium import Medium, speed_of_sound
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.board import BoardBackend
from sonar_env.board.emulator import BoardEmulator, EmulatedBoard
from sonar_env.cli.calibrate import board_physics, hello_dict
from sonar_env.geometry import Pose
from sonar_env.scene import Cylinder, Scene
from sonar_env.sensing.calibration import calibrate, model_sensing_matrix
from sonar_env.sensing.calibration_run import (
    CalibrationError,
    CalibrationSettings,
    emission_time_s,
    load_background,
    run_calibration,
)

GRID = RoiGrid(2, 3, 0.0125, (0.6, 0.0))


def _sim(temperature=23.0):
    return SimulatedBackend(Scene(), medium=Medium(temperature))


def _placer(backend, fail_at=None):
    def place(cell, xy):
        if cell is not None and cell == fail_at:
            raise KeyboardInterrupt
        scene = Scene() if xy is None else Scene([Cylinder(*xy)])
        if isinstance(backend, BoardBackend):
            backend.set_scene(scene)
        else:
            backend.scene = scene

    return place


def _settings(grid=GRID, repeats=2):
    return CalibrationSettings(grid, repeats, Pose(), 4, 4, 1024, 200e3)


def test_calibration_equals_the_paper_procedure_and_is_tagged_measured(tmp_path):
    sim = _sim()
    out = tmp_path / "H.h5"
    result = run_calibration(sim, out, _settings(), _placer(sim), progress=False)
    sim2 = _sim()
    ref = calibrate(sim2, GRID, _placer(sim2), repeats=2, progress=False)
    loaded = SensingMatrix.load(out)
    np.testing.assert_array_equal(loaded.H, ref.H)
    assert loaded.provenance == "measured" and loaded.temperature_c == 23.0
    assert result.measured == GRID.n_cells + 1 and result.resumed == 0
    np.testing.assert_array_equal(load_background(out), sim2.acquire(Pose()).echoes)
    with h5py.File(out, "r") as f:
        np.testing.assert_array_equal(f["calibration/column_temperature_c"][()], 23.0)


def test_interrupted_calibration_resumes_bit_for_bit(tmp_path):
    sim = _sim()
    full = run_calibration(sim, tmp_path / "full.h5", _settings(), _placer(sim), progress=False)
    part = tmp_path / "part.h5"
    for fail_at in (2, 4):
        with pytest.raises(KeyboardInterrupt):
            run_calibration(
                sim, part, _settings(), _placer(sim, fail_at), resume=part.exists(), progress=False
            )
        with pytest.raises(ValueError, match=rf"unfinished calibration \({fail_at} of 6.*--resume"):
            SensingMatrix.load(part)
    with pytest.raises(FileExistsError, match="--resume"):
        run_calibration(sim, part, _settings(), _placer(sim), progress=False)
    with pytest.raises(CalibrationError, match="repeats"):
        run_calibration(sim, part, _settings(repeats=3), _placer(sim), resume=True, progress=False)
    done = run_calibration(sim, part, _settings(), _placer(sim), resume=True, progress=False)
    assert done.resumed == 4 and done.measured == 2
    np.testing.assert_array_equal(SensingMatrix.load(part).H, full.sensing_matrix.H)
    again = run_calibration(sim, part, _settings(), _placer(sim), resume=True, progress=False)
    assert again.measured == 0  # already finished: nothing redone


def test_sigkilled_cli_calibration_resumes_bit_for_bit(tmp_path):
    """`sonar-env calibrate` against a noise-free emulator over a real pty, SIGKILLed."""
    grid_arg = "10,10,0.0125,0.6,0"
    grid = RoiGrid(10, 10, 0.0125, (0.6, 0.0))
    part = tmp_path / "part.h5"
    exe = [sys.executable, "-m", "sonar_env.cli", "calibrate", "--motion", "sim"]
    with BoardEmulator(EmulatedBoard(noise_free=True, seed=5)) as emu:
        cmd = [*exe, "--port", emu.port, "--repeats", "2", "--roi", grid_arg, "--out", str(part)]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                # The writer holds the file's lock; a monitor reads without one.
                with h5py.File(part, "r", locking=False) as f:
                    done = int(f["calibration/column_done"][()].sum())
            except (OSError, KeyError):
                done = 0
            if done >= 3:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert 3 <= done < grid.n_cells, "the kill came too late to test a resume"
        r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert "resumed" in r.stdout
        with BoardBackend(emu.port) as board:
            place = _board_placer(board)
            ref = calibrate(board, grid, place, repeats=2, progress=False)
    got = SensingMatrix.load(part)
    np.testing.assert_array_equal(got.H, ref.H)
    assert got.provenance == "measured" and got.temperature_c == 20.0


def _board_placer(board):
    def place(cell, xy):
        board.set_scene(Scene() if xy is None else Scene([Cylinder(*xy)]))

    return place


def test_no_temperature_needs_one_given(tmp_path):
    class Silent(SimulatedBackend):
        def acquire(self, pose, rng=None):
            from dataclasses import replace

            return replace(super().acquire(pose, rng), temperature_c=None)

    sim = Silent()
    grid = RoiGrid(1, 2, 0.0125, (0.6, 0.0))
    with pytest.raises(CalibrationError, match="--temperature"):
        run_calibration(sim, tmp_path / "a.h5", _settings(grid), _placer(sim), progress=False)
    r = run_calibration(
        sim,
        tmp_path / "a.h5",
        _settings(grid),
        _placer(sim),
        resume=True,
        temperature_c=21.5,
        progress=False,
    )
    assert r.sensing_matrix.temperature_c == 21.5 and r.measured == 0


def test_sensing_matrix_hdf5_round_trip_and_refusals(tmp_path):
    sm = model_sensing_matrix(RoiGrid(2, 2, 0.025, (0.6, 0.0))).baseband(8)
    for name in ("H.h5", "H.npz"):
        sm.save(tmp_path / name)
        back = SensingMatrix.load(tmp_path / name)
        np.testing.assert_array_equal(back.H, sm.H)
        assert back.metadata() == sm.metadata()
    (tmp_path / "bad.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(300))
    with pytest.raises(ValueError, match="not a readable sensing-matrix file"):
        SensingMatrix.load(tmp_path / "bad.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(2)
    with pytest.raises(ValueError, match="without a dataset 'H'"):
        SensingMatrix.load(tmp_path / "other.h5")


def test_retimed_matches_the_model_at_the_new_temperature():
    grid = RoiGrid(2, 3, 0.05, (0.6, 0.0))
    h20 = model_sensing_matrix(grid, medium=Medium(20.0))
    h25 = model_sensing_matrix(grid, medium=Medium(25.0))

    def corr(a, b):
        return np.sum(a * b, axis=0) / np.linalg.norm(a, axis=0) / np.linalg.norm(b, axis=0)

    rt = h20.retimed(
        25.0,
        speed_of_sound=lambda t: speed_of_sound(t, 50.0),
        emission_time_s=emission_time_s(),
    )
    assert rt.temperature_c == 25.0 and rt.H.shape == h20.H.shape
    assert rt.provenance == h20.provenance
    assert corr(h20.H, h25.H).max() < 0.0  # 5 C: the stale H is out of phase
    assert corr(rt.H, h25.H).min() > 0.95
    # Back again is (nearly) the identity; the complex model re-times the same way.
    back = rt.retimed(
        20.0, speed_of_sound=lambda t: speed_of_sound(t, 50.0), emission_time_s=emission_time_s()
    )
    assert corr(back.H, h20.H).min() > 0.999
    art = h20.analytic().retimed(
        25.0, speed_of_sound=lambda t: speed_of_sound(t, 50.0), emission_time_s=emission_time_s()
    )
    np.testing.assert_allclose(
        art.H.real, rt.H, atol=1e-6 * np.abs(rt.H).max() + 0.02 * np.abs(rt.H).max()
    )
    with pytest.raises(ValueError, match="baseband"):
        h20.baseband(8).retimed(25.0)


# ----------------------------------------------------------------------------- integrity
HELLO_A = {"board_id": "00000000000000aa", "firmware": [1, 0, 0], "adc_bits": 14, "url": "/a"}


def _rigged(rig=HELLO_A, **changes):
    base = {"grid": GRID, "repeats": 2, "pose": Pose(), "n_tx": 4, "n_rx": 4}
    base.update(n_samples=1024, sample_rate=200e3, rig=rig, physics={"config": {"gain": 0}})
    base.update(changes)
    return CalibrationSettings(**base)


def _interrupted(tmp_path, settings, fail_at=3):
    sim = _sim()
    part = tmp_path / "part.h5"
    with pytest.raises(KeyboardInterrupt):
        run_calibration(sim, part, settings, _placer(sim, fail_at), progress=False)
    return sim, part


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"rig": {**HELLO_A, "board_id": "00000000000000bb"}}, "board_id"),
        ({"rig": {**HELLO_A, "firmware": [1, 1, 0]}}, "firmware"),
        ({"rig": {**HELLO_A, "adc_bits": 12}}, r"rig\.adc_bits"),
        ({"pose": Pose(0.0, 0.0, 0.1)}, "pose"),
        ({"physics": {"config": {"gain": 600}}}, r"physics\.config\.gain"),
        ({"repeats": 3}, "repeats"),
        ({"grid": RoiGrid(2, 3, 0.0125, (0.61, 0.0))}, r"grid\.center"),
    ],
)
def test_resume_refuses_a_file_from_other_settings_naming_the_field(tmp_path, changes, field):
    sim, part = _interrupted(tmp_path, _rigged())
    with pytest.raises(CalibrationError, match=rf"other settings \({field}: .* in the file, "):
        run_calibration(sim, part, _rigged(**changes), _placer(sim), resume=True, progress=False)
    # The port's name is not the board: the same board on another pty resumes.
    moved = _rigged(rig={**HELLO_A, "url": "/dev/pts/9", "baud": 115200})
    done = run_calibration(sim, part, moved, _placer(sim), resume=True, progress=False)
    assert done.resumed == 3 and done.measured == GRID.n_cells - 3


def test_a_finished_file_is_checked_as_strictly(tmp_path):
    sim = _sim()
    out = tmp_path / "H.h5"
    run_calibration(sim, out, _rigged(), _placer(sim), progress=False)
    before = out.read_bytes()
    with pytest.raises(CalibrationError, match=r"repeats: 2 in the file, 3 now"):
        run_calibration(sim, out, _rigged(repeats=3), _placer(sim), resume=True, progress=False)
    other = _rigged(rig={**HELLO_A, "board_id": "00000000000000bb"})
    with pytest.raises(CalibrationError, match="board_id"):
        run_calibration(sim, out, other, _placer(sim), resume=True, progress=False)
    again = run_calibration(sim, out, _rigged(), _placer(sim), resume=True, progress=False)
    assert again.finished_before and again.measured == 0
    assert out.read_bytes() == before  # nothing rewritten


def test_a_flipped_column_or_a_fake_done_flag_is_caught(tmp_path):
    sim, part = _interrupted(tmp_path, _rigged(), fail_at=4)
    pristine = part.read_bytes()
    with h5py.File(part, "r+") as f:
        f["calibration/column_sums"][1, 100] += 2.0**-20  # one flipped mantissa bit
    with pytest.raises(CalibrationError, match=r"column 1 marked measured fail their checksum"):
        run_calibration(sim, part, _rigged(), _placer(sim), resume=True, progress=False)
    part.write_bytes(pristine)
    with h5py.File(part, "r+") as f:
        f["calibration/column_done"][5] = 1  # never measured
    with pytest.raises(CalibrationError, match="column 5 marked measured"):
        run_calibration(sim, part, _rigged(), _placer(sim), resume=True, progress=False)
    part.write_bytes(pristine)
    with h5py.File(part, "r+") as f:
        f["calibration/background_sum"][7] = 1.0
    with pytest.raises(CalibrationError, match="the background"):
        run_calibration(sim, part, _rigged(), _placer(sim), resume=True, progress=False)
    part.write_bytes(pristine)
    done = run_calibration(sim, part, _rigged(), _placer(sim), resume=True, progress=False)
    assert done.resumed == 4


def test_orphan_temporaries_are_removed_and_files_get_the_umask(tmp_path):
    out = tmp_path / "H.h5"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    orphans = [
        tmp_path / f".H.h5.{dead.stdout.strip()}.abcd1234.h5",  # killed in the final write
        tmp_path / f".H.h5.{dead.stdout.strip()}.efgh5678.tmp",  # killed creating the file
        tmp_path / ".H.h5.ijkl9012.h5",  # an older sonar-env's (no pid)
        tmp_path / f"..H.h5.{dead.stdout.strip()}.abcd1234.h5.qrst5678.tmp",  # H's own save
    ]
    live = tmp_path / f".H.h5.{os.getppid()}.mnop3456.h5"  # a writer that still runs
    unrelated = tmp_path / ".H.h5.notes.txt"
    for p in [*orphans, live, unrelated]:
        p.write_bytes(b"x" * 1000)
    sim = _sim()
    old = os.umask(0o027)
    try:
        said = []
        run_calibration(sim, out, _rigged(), _placer(sim), progress=False, log=said.append)
    finally:
        os.umask(old)
    assert not any(p.exists() for p in orphans) and live.exists() and unrelated.exists()
    assert sum("removed" in line for line in said) == 4
    assert out.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["H.h5", live.name, unrelated.name])


def _cli_calibrate(port, out, *extra):
    cmd = [sys.executable, "-m", "sonar_env.cli", "calibrate", "--motion", "sim", "--port", port]
    cmd += ["--repeats", "2", "--roi", "2,2,0.0125,0.6,0", "--no-progress", "--out", str(out)]
    return subprocess.run([*cmd, *extra], capture_output=True, text=True, timeout=300)


def test_cli_resume_on_another_board_is_one_line_and_the_scene_comes_back(tmp_path):
    scene = Scene([Cylinder(0.5, 0.1), Cylinder(0.7, -0.1)])
    part = tmp_path / "H.h5"
    with BoardEmulator(EmulatedBoard(noise_free=True, seed=5, scene=scene)) as a:
        with BoardBackend(a.port) as board:
            # What `calibrate` measures with, cut short at cell 2.
            settings = CalibrationSettings(
                RoiGrid(2, 2, 0.0125, (0.6, 0.0)),
                2,
                Pose(),
                4,
                4,
                1024,
                200e3,
                rig=hello_dict(board),
                physics=board_physics(board),
            )
            with pytest.raises(KeyboardInterrupt):
                run_calibration(board, part, settings, _placer(board, 2), progress=False)
        with BoardEmulator(EmulatedBoard(noise_free=True, seed=5, board_id=0x1234)) as b:
            r = _cli_calibrate(b.port, part, "--resume")
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "board_id" in lines[0] and '"0000000000001234" now' in lines[0]
        fresh = tmp_path / "fresh.h5"
        a.board.scene = scene  # the interrupted run above left its pole
        r = _cli_calibrate(a.port, fresh)
        assert r.returncode == 0, r.stderr
        assert a.board.scene == scene  # calibration put the user's scene back
        r = _cli_calibrate(a.port, fresh, "--resume", "--repeats", "3")
        assert r.returncode == 2 and "repeats: 2 in the file, 3 now" in r.stderr
        assert "wrote" not in r.stdout
        r = _cli_calibrate(a.port, fresh, "--resume")
        assert r.returncode == 0 and "already a finished calibration" in r.stdout


def test_cli_resume_on_an_emulator_of_other_physics_is_refused(tmp_path):
    """Same seed, same board id, same HELLO: only the emulator's setup tells them apart."""
    from sonar_env.acoustics.physics import PhysicsModel
    from sonar_env.acoustics.rig import Rig

    part = tmp_path / "H.h5"
    with BoardEmulator(EmulatedBoard(noise_free=True, seed=5)) as a, BoardBackend(a.port) as board:
        settings = CalibrationSettings(
            RoiGrid(2, 2, 0.0125, (0.6, 0.0)),
            2,
            Pose(),
            4,
            4,
            1024,
            200e3,
            rig=hello_dict(board),
            physics=board_physics(board),
        )
        assert settings.physics["emulator"]["physics"] == {
            "directivity": "specular",
            "noise": "white",
        }
        with pytest.raises(KeyboardInterrupt):
            run_calibration(board, part, settings, _placer(board, 2), progress=False)
    others = [
        ({"physics": PhysicsModel.legacy()}, "physics.emulator.physics."),
        ({"rig": Rig.paper(rx_gain_db=(0, 0, 0, 6))}, "physics.emulator.rig.rx_gain_db"),
        ({"medium": Medium(24.0)}, "physics.emulator.medium.temperature_c"),
    ]
    for kwargs, field in others:
        with BoardEmulator(EmulatedBoard(noise_free=True, seed=5, **kwargs)) as b:
            r = _cli_calibrate(b.port, part, "--resume")
        assert r.returncode == 2 and field in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "board_id" not in r.stderr
    with BoardEmulator(EmulatedBoard(noise_free=True, seed=5)) as same:
        r = _cli_calibrate(same.port, part, "--resume")
    assert r.returncode == 0 and "2 resumed" in r.stdout, r.stderr


def test_a_kill_in_the_final_write_leaves_nothing_after_the_next_run(tmp_path):
    """A child process dies (os._exit) with H written to its temporary, before the rename."""
    out = tmp_path / "H.h5"
    child = f"""
import os
from recon import RoiGrid
from sonar_env.sensing import calibration_run as cr
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose
from sonar_env.scene import Cylinder, Scene

sim = SimulatedBackend(Scene())
def place(cell, xy):
    sim.scene = Scene() if xy is None else Scene([Cylinder(*xy)])
real = cr._publish
def publish(tmp, path):
    if str(tmp).endswith(".h5"):  # H's temporary (not the progress file's)
        os._exit(9)  # the kill, between the write and the rename
    real(tmp, path)
cr._publish = publish
settings = cr.CalibrationSettings(RoiGrid(2, 3, 0.0125, (0.6, 0.0)), 2, Pose(), 4, 4, 1024, 200e3)
cr.run_calibration(sim, {str(out)!r}, settings, place, progress=False)
"""
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=300)
    assert r.returncode == 9, r.stderr
    left = sorted(p.name for p in tmp_path.iterdir() if p.name != "H.h5")
    assert len(left) == 1 and left[0].startswith(".H.h5.") and left[0].endswith(".h5")
    assert (tmp_path / left[0]).stat().st_size > 6 * 16384 * 8  # H was in it
    sim = SimulatedBackend(Scene())
    settings = CalibrationSettings(GRID, 2, Pose(), 4, 4, 1024, 200e3)
    said = []
    done = run_calibration(
        sim, out, settings, _placer(sim), resume=True, progress=False, log=said.append
    )
    assert done.resumed == GRID.n_cells and done.measured == 0 and not done.finished_before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["H.h5"]
    assert any(left[0] in line for line in said)


def test_a_simulator_of_other_physics_does_not_resume_its_calibration(tmp_path):
    part = tmp_path / "part.h5"
    sim = _sim(23.0)
    with pytest.raises(KeyboardInterrupt):
        run_calibration(sim, part, _settings(), _placer(sim, 3), progress=False)
    warmer = _sim(25.0)
    with pytest.raises(CalibrationError, match=r"physics\.simulator\.medium\.temperature_c: 23"):
        run_calibration(warmer, part, _settings(), _placer(warmer), resume=True, progress=False)
    done = run_calibration(sim, part, _settings(), _placer(sim), resume=True, progress=False)
    assert done.resumed == 3


def test_a_flipped_bit_in_the_background_of_a_calibration_file_is_an_error(tmp_path):
    """The final file's background carries Fletcher-32: a flip is refused, not another H."""
    sim = _sim()
    out = tmp_path / "H.h5"
    run_calibration(sim, out, _settings(), _placer(sim), progress=False)
    good = load_background(out)
    assert good is not None
    raw = bytearray(out.read_bytes())
    at = bytes(raw).find(np.ascontiguousarray(good, dtype="<f8").tobytes()[:64])
    assert at >= 0  # stored uncompressed, so the bytes are there to flip
    raw[at + 37] ^= 0x10
    bad = tmp_path / "flipped.h5"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="background"):
        load_background(bad)
