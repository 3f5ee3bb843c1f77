"""HDF5 recordings: every field kept, append-safe, truncated and garbage files handled."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings

import h5py
import numpy as np
import pytest

from sonar_env.backends.recording import (
    RECORDING_VERSION,
    RecordingBackend,
    RecordingError,
    RecordingTruncatedWarning,
    RecordingWriter,
    read_recording,
)
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose
from sonar_env.scene import Scene

SCENE = Scene([(0.6, 0.0), (0.68, 0.02)])


def _record(path, n, rng_seed=0):
    sim = SimulatedBackend(SCENE)
    writer = RecordingWriter(
        path,
        n_tx=4,
        n_rx=4,
        n_samples=1024,
        sample_rate=200e3,
        rig={"board_id": "abc", "adc_bits": 14},
        scene=SCENE,
        meta={"seed": rng_seed},
    )
    backend = RecordingBackend(sim, writer)
    rng = np.random.default_rng(rng_seed)
    acqs = []
    for i in range(n):
        backend.episode, backend.step = i // 5, i % 5
        acqs.append(backend.acquire(Pose(0.01 * i, 0.0, 0.02 * i), rng))
    backend.close()
    return acqs


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_round_trip_keeps_every_field(tmp_path):
    path = tmp_path / "run.h5"
    acqs = _record(path, 7)
    rec = read_recording(path)
    assert len(rec) == 7 and not rec.truncated and rec.format_version == RECORDING_VERSION
    assert rec.rig == {"board_id": "abc", "adc_bits": 14} and rec.meta == {"seed": 0}
    assert rec.scene == SCENE and (rec.n_tx, rec.n_rx, rec.n_samples) == (4, 4, 1024)
    for i, (r, a) in enumerate(zip(rec, acqs, strict=True)):
        assert r.echoes.dtype == np.int16
        np.testing.assert_array_equal(r.echoes, a.echoes)
        assert r.commanded_pose == Pose(0.01 * i, 0.0, 0.02 * i) == r.measured_pose
        assert r.temperature_c == 20.0 and r.sample_rate == 200e3
        assert (r.episode, r.step, r.sequence) == (i // 5, i % 5, i + 1)
        assert r.meta["backend"] == "simulated" and r.wall_time_s == a.timestamp
    times = [r.monotonic_s for r in rec]
    assert times == sorted(times) and len(set(times)) == len(times)
    np.testing.assert_array_equal(rec[3].acquisition().echoes, acqs[3].echoes)


def test_truncated_file_gives_every_complete_record_and_a_warning(tmp_path):
    path = tmp_path / "run.h5"
    acqs = _record(path, 30)
    blob = path.read_bytes()
    for frac in (0.2, 0.5, 2 / 3, 0.95):
        cut = tmp_path / f"cut{frac:.2f}.h5"
        cut.write_bytes(blob[: int(len(blob) * frac)])
        before = _digest(cut)
        with pytest.warns(RecordingTruncatedWarning, match="truncated .* complete records"):
            rec = read_recording(cut)
        assert _digest(cut) == before  # reading never writes
        # Everything whose bytes survived comes back (32 KiB of echoes per record).
        assert len(rec) >= int(len(blob) * frac) // 34_000 - 2 and rec.truncated
        assert rec.lost == 30 - len(rec)
        for r, a in zip(rec, acqs, strict=False):
            np.testing.assert_array_equal(r.echoes, a.echoes)


def test_killed_writer_leaves_every_flushed_record(tmp_path):
    path = tmp_path / "killed.h5"
    code = f"""
import os, signal, numpy as np
from sonar_env.backends.simulated import SimulatedBackend
from sonar_env.geometry import Pose
from sonar_env.backends.recording import RecordingWriter, RecordingBackend
w = RecordingWriter({str(path)!r}, n_tx=4, n_rx=4, n_samples=1024, sample_rate=200e3)
b = RecordingBackend(SimulatedBackend(), w)
for i in range(6):
    b.acquire(Pose(0.01 * i, 0, 0))
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert proc.returncode == -9
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every record was flushed: nothing is lost
        rec = read_recording(path)
    assert len(rec) == 6 and rec[5].commanded_pose == Pose(0.05, 0.0, 0.0)


def test_garbage_and_foreign_files_are_refused_clearly(tmp_path):
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(RecordingError, match=r"not a recording.*HDF5 signature"):
        read_recording(garbage)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(RecordingError, match="not a recording"):
        read_recording(foreign)
    newer = tmp_path / "newer.h5"
    _record(newer, 1)
    with h5py.File(newer, "r+") as f:
        f.attrs["format_version"] = RECORDING_VERSION + 1
    with pytest.raises(RecordingError, match="format_version 2 is not supported"):
        read_recording(newer)
    header_only = tmp_path / "header.h5"
    header_only.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))  # a signature, no file
    with pytest.raises(RecordingError):
        read_recording(header_only)
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "missing.h5")


def test_writer_refuses_what_is_not_a_raw_capture(tmp_path):
    path = tmp_path / "run.h5"
    _record(path, 1)
    with pytest.raises(FileExistsError, match="never overwritten"):
        RecordingWriter(path, n_tx=4, n_rx=4, n_samples=1024, sample_rate=200e3)
    w = RecordingWriter(tmp_path / "b.h5", n_tx=4, n_rx=4, n_samples=1024, sample_rate=200e3)
    acq = SimulatedBackend().acquire(Pose())
    from dataclasses import replace

    with pytest.raises(ValueError, match="whole numbers"):
        w.append(replace(acq, echoes=acq.echoes + 0.5))
    with pytest.raises(ValueError, match="shape"):
        w.append(replace(acq, echoes=acq.echoes[:2]))
    w.append(acq, commanded=None)
    w.close()
    rec = read_recording(tmp_path / "b.h5")
    assert len(rec) == 1 and rec[0].commanded_pose is None and rec[0].measured_pose == Pose()
    assert json.loads(json.dumps(rec[0].meta)) == rec[0].meta


# ---------------------------------------------------------------- integrity (issue 24)
def _edit_attrs(path, **attrs):
    with h5py.File(path, "r+") as f:
        for k, v in attrs.items():
            f.attrs[k] = v


@pytest.mark.parametrize(
    ("attrs", "match"),
    [
        ({"n_samples": 32}, "does not match its echoes"),
        ({"sample_rate": float("nan")}, "sample_rate=nan"),
        ({"sample_rate": -200e3}, "finite positive"),
        ({"sample_rate": "200e3"}, "not a number"),
        ({"n_tx": 4.0}, "n_tx=4.0 is not an integer"),
        ({"n_rx": "4"}, "not an integer"),
        ({"n_tx": 0}, "not positive"),
        ({"format_version": 1.0}, "format_version"),
        ({"rig": "[1, 2]"}, "rig is list"),
    ],
)
def test_header_is_checked_strictly_against_the_echoes(tmp_path, attrs, match):
    path = tmp_path / "run.h5"
    _record(path, 2)
    _edit_attrs(path, **attrs)
    with pytest.raises(RecordingError, match=match) as err:
        read_recording(path)
    assert isinstance(err.value, ValueError)


def test_declared_records_beyond_the_file_allocate_nothing(tmp_path):
    import tracemalloc

    path = tmp_path / "run.h5"
    _record(path, 3)
    with h5py.File(path, "r+") as f:  # 40,000 records announced, 3 stored
        for name in ("echoes", "records", "meta"):
            f[name].resize(40_000, axis=0)
    size = path.stat().st_size
    assert size < 400_000
    tracemalloc.start()
    try:
        with pytest.warns(RecordingTruncatedWarning):
            rec = read_recording(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(rec) == 3 and rec.lost == 40_000 - 3
    assert peak < 4 * size + (4 << 20), f"{peak:,} bytes for a {size:,}-byte file"


def test_cut_in_the_first_64_kib_is_a_recording_error(tmp_path):
    path = tmp_path / "run.h5"
    _record(path, 3)
    blob = path.read_bytes()
    cut = tmp_path / "cut.h5"
    for n in range(8, 65536, 1021):
        cut.write_bytes(blob[:n])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RecordingTruncatedWarning)
            try:
                read_recording(cut)
            except RecordingError:
                pass  # what is wanted: never a raw OSError or KeyError


def test_a_flipped_bit_in_a_records_extras_is_caught(tmp_path):
    path = tmp_path / "run.h5"
    _record(path, 3)
    blob = bytearray(path.read_bytes())
    at = blob.find(b'"backend": "simulated"')
    assert at > 0
    blob[at + 3] ^= 0x01  # "backend" -> "bacKend"-like: still valid JSON
    path.write_bytes(bytes(blob))
    with pytest.warns(RecordingTruncatedWarning):
        rec = read_recording(path)
    assert len(rec) < 3  # the record whose extras changed is not returned as if whole


def test_recording_written_before_checksums_loads_with_a_warning(tmp_path):
    from recon.hdf5_checks import UnchecksummedDataWarning
    from sonar_env.backends.recording import RECORD_DTYPE, _crc

    path = tmp_path / "old.h5"
    echoes = np.arange(4 * 4 * 64, dtype="<i2").reshape(1, 4, 4, 64)
    row = np.zeros(1, RECORD_DTYPE)
    row["commanded_pose"] = row["measured_pose"] = [0.1, 0.0, 0.0]
    row["sample_rate"] = 200e3
    row["crc32"] = _crc(echoes[0], row[0])  # the CRC of before: echoes and row only
    with h5py.File(path, "w") as f:  # the layout of format version 1 before issue 24
        f.attrs.update(
            format="sonar-env/recording",
            format_version=1,
            created_wall_s=0.0,
            rig="{}",
            scene="",
            meta="{}",
            n_tx=4,
            n_rx=4,
            n_samples=64,
            sample_rate=200e3,
        )
        f.create_dataset("echoes", data=echoes, maxshape=(None, 4, 4, 64), chunks=(1, 4, 4, 64))
        f.create_dataset("records", data=row, maxshape=(None,), chunks=(64,))
        meta = f.create_dataset(
            "meta", (1,), maxshape=(None,), chunks=(64,), dtype=h5py.string_dtype()
        )
        meta[0] = "{}"
    with pytest.warns(UnchecksummedDataWarning, match="written before"):
        rec = read_recording(path)
    assert len(rec) == 1 and rec[0].commanded_pose == Pose(0.1, 0.0, 0.0)


def test_new_recordings_carry_checksums(tmp_path):
    path = tmp_path / "run.h5"
    _record(path, 1)
    with h5py.File(path, "r") as f:
        assert f["echoes"].fletcher32 and f["records"].fletcher32
        assert f.attrs["crc_covers_meta"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(read_recording(path)) == 1
