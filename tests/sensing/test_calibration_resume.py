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
        backend.scene = Scene() if xy is None else Scene([Cylinder(*xy)])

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
