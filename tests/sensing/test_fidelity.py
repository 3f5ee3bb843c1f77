"""Rig identification: a perturbed emulator's gains, temperature and noise come back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sonar_env.acoustics.medium import Medium
from sonar_env.acoustics.rig import Rig
from sonar_env.backends.recording import RecordingBackend, RecordingWriter, read_recording
from sonar_env.board import BoardBackend
from sonar_env.board.emulator import BoardEmulator, EmulatedBoard
from sonar_env.cli import main
from sonar_env.cli.calibrate import hello_dict
from sonar_env.geometry import Pose
from sonar_env.motion import PositionedBackend, SimulatedMotion
from sonar_env.sensing.fidelity import fit_recording

POSES = [Pose(x, y, math.radians(h)) for x in (0.0, 0.05) for y in (-0.03, 0.03) for h in (-8, 8)]


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """Eight captures of the emulator's three poles, rx channel 3 +2 dB, 24 C."""
    path = tmp_path_factory.mktemp("fid") / "perturbed.h5"
    rig = Rig.paper(rx_gain_db=(0.0, 0.0, 0.0, 2.0), noise_lsb=4.0)
    board = EmulatedBoard(rig=rig, medium=Medium(24.0), seed=12)
    with BoardEmulator(board) as emu, BoardBackend(emu.port) as bb:
        writer = RecordingWriter(
            path,
            n_tx=4,
            n_rx=4,
            n_samples=1024,
            sample_rate=200e3,
            rig=hello_dict(bb),
            scene=bb.get_scene(),
        )
        backend = RecordingBackend(PositionedBackend(bb, SimulatedMotion()), writer)
        rng = np.random.default_rng(12)
        for p in POSES:
            backend.acquire(p, rng)
        writer.close()
    return path, rig


def test_fit_recovers_gains_temperature_and_noise(perturbed):
    path, rig = perturbed
    fit = fit_recording(read_recording(path))
    assert fit.medium.temperature_c == pytest.approx(24.0, abs=0.5)
    rx = np.array(fit.rig.rx_gain_db)
    tx = np.array(fit.rig.tx_gain_db)
    np.testing.assert_allclose(rx - rx[0], np.array(rig.rx_gain_db) - rig.rx_gain_db[0], atol=0.5)
    np.testing.assert_allclose(tx - tx[0], np.array(rig.tx_gain_db) - rig.tx_gain_db[0], atol=0.5)
    assert fit.rig.noise_lsb == pytest.approx(4.0, abs=0.5)
    # The fitted simulator explains the echoes; the default one (20 C, paper gains) does not.
    assert np.nanmean(fit.residual_fitted) < 0.2 < np.nanmean(fit.residual_default)
    t, c = zip(*fit.temperature_curve, strict=True)
    assert abs(t[int(np.argmin(c))] - 24.0) <= 0.5


def test_fit_needs_a_known_scene(tmp_path, perturbed):
    from sonar_env.backends.simulated import SimulatedBackend

    path = tmp_path / "noscene.h5"
    w = RecordingWriter(path, n_tx=4, n_rx=4, n_samples=1024, sample_rate=200e3)
    w.append(SimulatedBackend().acquire(Pose()))
    w.close()
    with pytest.raises(ValueError, match=r"no ground-truth scene.*--scene"):
        fit_recording(read_recording(path))


@pytest.mark.slow
def test_fidelity_cli_writes_rig_and_medium(tmp_path, perturbed):
    path, _ = perturbed
    out = tmp_path / "fit.json"
    assert main(["fidelity", "--recording", str(path), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert set(report["rig"]) >= {"tx_gain_db", "rx_gain_db", "noise_lsb", "positions"}
    assert report["medium"]["temperature_c"] == pytest.approx(24.0, abs=0.5)
    assert report["maps"]["jaccard_fitted"] >= report["maps"]["jaccard_default"]
    assert len(report["residual_per_channel"]["fitted"]) == 4
