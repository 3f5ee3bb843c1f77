"""`sonar-env board capture --out X.h5`: the echoes carry a checksum (issue 24)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from sonar_env.backends.base import Acquisition
from sonar_env.cli.board import save_capture
from sonar_env.geometry import Pose


def test_h5_capture_carries_a_checksum_that_catches_a_flipped_bit(tmp_path):
    echoes = np.arange(4 * 4 * 64, dtype=np.float64).reshape(4, 4, 64) - 512
    path = tmp_path / "cap.h5"
    save_capture(path, Acquisition(echoes, 200e3, pose=Pose(0.1, 0.0, 0.0)))
    with h5py.File(path, "r") as f:
        assert f["echoes"].fletcher32
        np.testing.assert_array_equal(f["echoes"][()], echoes.astype(np.int16))
    raw = bytearray(path.read_bytes())
    at = bytes(raw).find(echoes.astype(np.int16).tobytes()[:64])
    assert at >= 0
    raw[at + 100] ^= 0x04
    path.write_bytes(bytes(raw))
    with h5py.File(path, "r") as f, pytest.raises(OSError):
        f["echoes"][()]
