"""Recordings: every acquisition of a session in one append-safe HDF5 file.

An ultrasound lab never loses a measurement and always knows where and when it was taken
(issue 13). So each record holds the raw int16 echoes, the commanded and the measured pose,
the monotonic and wall-clock times, the air temperature and the backend's extras; the file
holds the rig the board described (HELLO), an optional ground-truth scene and its own
format version. Layout (format version 1)::

    /                  attrs: format, format_version, created_wall_s, rig (JSON),
                              scene (JSON or ""), meta (JSON), n_tx, n_rx, n_samples,
                              sample_rate
    /echoes            int16 (N, n_tx, n_rx, n_samples), one chunk per record
    /records           compound (N,): commanded and measured pose, times, temperature,
                       sample rate, episode, step, sequence, crc32
    /meta              variable-length UTF-8 JSON (N,), the acquisition's extras

Each record is written and the file flushed before :meth:`RecordingWriter.append`
returns, the ``records`` row (with the CRC-32 over the echoes, the row and, in a file whose
root attribute ``crc_covers_meta`` is 1, the extras' JSON) last. ``echoes`` and
``records`` also carry HDF5's Fletcher-32 filter (HDF5 allows none on ``meta``'s strings).
A file written before either (no ``crc_covers_meta``) still loads, with
:class:`recon.hdf5_checks.UnchecksummedDataWarning`. The reader checks the header against
the datasets (shape, types, a finite sample rate) and reads no more records than the file
stores bytes for, so a small file cannot declare a huge one. HDF5
metadata is aggregated in 64 KiB blocks, so a file cut short (a killed copy, a full disk)
keeps the metadata of its early records: :func:`read_recording` pads a private copy back
to its stored length, reads records until the first whose CRC fails, and warns with
:class:`RecordingTruncatedWarning`. Reading never writes to the file.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
import time
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recon.hdf5_checks import CHECKSUM, UnchecksummedDataWarning
from sonar_env.backends.base import Acquisition, AcquisitionBackend
from sonar_env.errors import SonarEnvError
from sonar_env.geometry import Pose
from sonar_env.scene import Scene
from sonar_env.scene_io import scene_from_dict, scene_to_dict

#: The ``format`` attribute of a recording.
RECORDING_FORMAT = "sonar-env/recording"
#: Version of the layout above; bump it when the layout changes.
RECORDING_VERSION = 1
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# Metadata aggregation block: the early records' metadata sits before their data.
_META_BLOCK = 1 << 16
_SMALL_CHUNK = 64

RECORD_DTYPE = np.dtype(
    [
        ("commanded_pose", "<f8", (3,)),
        ("measured_pose", "<f8", (3,)),
        ("monotonic_s", "<f8"),
        ("wall_time_s", "<f8"),
        ("temperature_c", "<f8"),
        ("sample_rate", "<f8"),
        ("episode", "<i8"),
        ("step", "<i8"),
        ("sequence", "<i8"),
        ("crc32", "<u4"),
    ]
)
_CHECKED_FIELDS = [name for name in RECORD_DTYPE.names or () if name != "crc32"]


class RecordingError(SonarEnvError, ValueError):
    """A file that is not a readable recording (garbage, another format, a newer version)."""


class RecordingTruncatedWarning(UserWarning):
    """A recording ended early: the complete records are returned, the rest is lost."""


@dataclass(frozen=True)
class Record:
    """One recorded acquisition.

    Attributes:
        index: Position in the recording, from 0.
        echoes: Raw ADC counts, int16, shape (n_tx, n_rx, n_samples).
        commanded_pose: The pose the bar was sent to, or None.
        measured_pose: The pose the motion backend reported reaching, or None.
        monotonic_s: ``time.monotonic()`` of the recording host at capture.
        wall_time_s: Seconds since the epoch at capture.
        temperature_c: Air temperature the board reported, or None.
        sample_rate: Samples per second.
        episode: Episode number in a policy recording (-1 if none).
        step: Step within the episode (-1 if none).
        sequence: The backend's sequence number (-1 if none).
        meta: The acquisition's extras (board id, frame sequence numbers, ...).
    """

    index: int
    echoes: NDArray[np.int16]
    commanded_pose: Pose | None
    measured_pose: Pose | None
    monotonic_s: float
    wall_time_s: float
    temperature_c: float | None
    sample_rate: float
    episode: int = -1
    step: int = -1
    sequence: int = -1
    meta: dict[str, Any] = field(default_factory=dict)

    def acquisition(self) -> Acquisition:
        """The record as the :class:`Acquisition` it was (echoes as float64 counts)."""
        meta = {**self.meta, "record": self.index}
        return Acquisition(
            echoes=self.echoes.astype(np.float64),
            sample_rate=self.sample_rate,
            pose=self.measured_pose or self.commanded_pose,
            temperature_c=self.temperature_c,
            timestamp=self.wall_time_s,
            meta=meta,
        )


@dataclass(frozen=True)
class Recording:
    """A recording read back: its header and its complete records.

    Attributes:
        path: The file.
        format_version: The file's layout version.
        rig: The rig the board described (its parsed HELLO), as saved.
        scene: The ground-truth scene, when one was known (an emulator), else None.
        meta: Free-form session metadata (command line, seed, policy, ...).
        n_tx: Transmitters.
        n_rx: Receivers.
        n_samples: Samples per channel.
        sample_rate: Samples per second.
        records: The complete records, in order.
        truncated: True when the file ended before its last record (see ``lost``).
        lost: Records the file announced that could not be read back.
    """

    path: Path
    format_version: int
    rig: dict[str, Any]
    scene: Scene | None
    meta: dict[str, Any]
    n_tx: int
    n_rx: int
    n_samples: int
    sample_rate: float
    records: tuple[Record, ...]
    truncated: bool = False
    lost: int = 0

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[Record]:
        return iter(self.records)

    def __getitem__(self, i: int) -> Record:
        return self.records[i]


def _pose_array(pose: Pose | None) -> NDArray[np.float64]:
    return np.full(3, np.nan) if pose is None else np.array([pose.x, pose.y, pose.heading])


def _pose(a: NDArray[np.float64]) -> Pose | None:
    return None if not np.all(np.isfinite(a)) else Pose(float(a[0]), float(a[1]), float(a[2]))


def _crc(echoes: NDArray[np.int16], row: NDArray[Any], meta_text: bytes | None = None) -> int:
    fields = np.concatenate(
        [np.asarray(row[name], dtype="<f8").ravel() for name in _CHECKED_FIELDS]
    )
    crc = zlib.crc32(fields.tobytes(), zlib.crc32(np.asarray(echoes, dtype="<i2").tobytes()))
    # The extras' JSON too (files with crc_covers_meta): HDF5 keeps the strings in a heap
    # that no dataset filter covers.
    return crc if meta_text is None else zlib.crc32(meta_text, crc)


def import_h5py() -> Any:
    """h5py, imported when first needed (``import sonar_env`` stays light)."""
    import h5py

    return h5py


class RecordingWriter:
    """Appends acquisitions to a new recording, each one on disk before ``append`` returns.

    Args:
        path: The file to create (``*.h5``).
        n_tx: Transmitters.
        n_rx: Receivers.
        n_samples: Samples per channel.
        sample_rate: Samples per second.
        rig: The rig description to keep (the board's HELLO), JSON-ready.
        scene: The ground-truth scene, if known.
        meta: Session metadata, JSON-ready.
        overwrite: Replace an existing file; by default an existing recording is never
            touched.

    Raises:
        FileExistsError: If ``path`` exists and ``overwrite`` is False.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        n_tx: int,
        n_rx: int,
        n_samples: int,
        sample_rate: float,
        rig: dict[str, Any] | None = None,
        scene: Scene | None = None,
        meta: dict[str, Any] | None = None,
        overwrite: bool = False,
    ) -> None:
        h5py = import_h5py()
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"{self.path} exists; a recording is never overwritten: choose another --out "
                "or delete the file first"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.shape = (int(n_tx), int(n_rx), int(n_samples))
        self.sample_rate = float(sample_rate)
        self._file = h5py.File(self.path, "w", meta_block_size=_META_BLOCK)
        f = self._file
        f.attrs["format"] = RECORDING_FORMAT
        f.attrs["format_version"] = RECORDING_VERSION
        f.attrs["created_wall_s"] = time.time()
        f.attrs["rig"] = json.dumps(rig or {})
        f.attrs["scene"] = json.dumps(scene_to_dict(scene)) if scene is not None else ""
        f.attrs["meta"] = json.dumps(meta or {})
        f.attrs["n_tx"], f.attrs["n_rx"], f.attrs["n_samples"] = self.shape
        f.attrs["sample_rate"] = self.sample_rate
        f.attrs["crc_covers_meta"] = 1
        self._echoes = f.create_dataset(
            "echoes",
            shape=(0, *self.shape),
            maxshape=(None, *self.shape),
            chunks=(1, *self.shape),
            dtype="<i2",
            **CHECKSUM,
        )
        self._records = f.create_dataset(
            "records",
            shape=(0,),
            maxshape=(None,),
            chunks=(_SMALL_CHUNK,),
            dtype=RECORD_DTYPE,
            **CHECKSUM,
        )
        self._meta = f.create_dataset(
            "meta",
            shape=(0,),
            maxshape=(None,),
            chunks=(_SMALL_CHUNK,),
            # HDF5 refuses filters on variable-length data: the row's CRC-32 covers it.
            dtype=h5py.string_dtype(),
        )
        f.flush()
        self.count = 0

    def append(
        self,
        acquisition: Acquisition,
        *,
        commanded: Pose | None = None,
        measured: Pose | None = None,
        episode: int = -1,
        step: int = -1,
        monotonic_s: float | None = None,
    ) -> int:
        """Write one acquisition and flush it to disk.

        Args:
            acquisition: The capture (integer ADC counts).
            commanded: The pose the bar was sent to.
            measured: The pose it reported reaching (default: the acquisition's pose).
            episode: Episode number, or -1.
            step: Step in the episode, or -1.
            monotonic_s: The host's monotonic clock at capture (default: now).

        Returns:
            The record's index.

        Raises:
            ValueError: If the echoes are not whole ADC counts of the recording's shape
                within int16.
        """
        if self._file is None:
            raise ValueError(f"the recording {self.path} is closed")
        echoes = np.asarray(acquisition.echoes)
        if echoes.shape != self.shape:
            raise ValueError(
                f"acquisition has shape {echoes.shape}, the recording holds {self.shape}"
            )
        if not np.all(np.isfinite(echoes)) or np.any(echoes != np.round(echoes)):
            raise ValueError(
                "a recording stores raw ADC counts: the echoes must be whole numbers "
                "(record the capture, not an average or a transformed signal)"
            )
        if echoes.min(initial=0) < -32768 or echoes.max(initial=0) > 32767:
            raise ValueError("echoes exceed int16: these are not raw counts of a <=16-bit ADC")
        raw = echoes.astype("<i2")
        meta = dict(acquisition.meta)
        row = np.zeros((), dtype=RECORD_DTYPE)
        row["commanded_pose"] = _pose_array(commanded)
        row["measured_pose"] = _pose_array(measured if measured is not None else acquisition.pose)
        row["monotonic_s"] = time.monotonic() if monotonic_s is None else monotonic_s
        row["wall_time_s"] = acquisition.timestamp or time.time()
        temp = acquisition.temperature_c
        row["temperature_c"] = np.nan if temp is None else temp
        row["sample_rate"] = acquisition.sample_rate
        row["episode"], row["step"] = episode, step
        seq = meta.get("sequence", -1)
        row["sequence"] = int(seq) if isinstance(seq, (int, np.integer)) else -1
        meta_text = json.dumps(meta, default=_json_default)
        row["crc32"] = _crc(raw, row, meta_text.encode())
        i = self.count
        # Echoes and extras first, the CRC-carrying row last: a row on disk means a record.
        self._echoes.resize(i + 1, axis=0)
        self._echoes[i] = raw
        self._meta.resize(i + 1, axis=0)
        self._meta[i] = meta_text
        self._records.resize(i + 1, axis=0)
        self._records[i] = row
        self._file.flush()
        self.count = i + 1
        return i

    def set_scene(self, scene: Scene | None) -> None:
        """Store (or clear) the ground-truth scene."""
        if self._file is not None:
            self._file.attrs["scene"] = json.dumps(scene_to_dict(scene)) if scene else ""
            self._file.flush()

    def close(self) -> None:
        """Close the file (every record is already on disk)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Pose):
        return [obj.x, obj.y, obj.heading]
    if isinstance(obj, (bytes, bytearray)):
        return obj.hex()
    return str(obj)


class RecordingBackend(AcquisitionBackend):
    """A backend that writes every acquisition of another one to a :class:`RecordingWriter`.

    The env (or a calibration) talks to it as to the board; each capture goes to disk, with
    the pose commanded by the caller and the one the capture reports (a motion backend's
    measured pose, see :class:`sonar_env.motion.PositionedBackend`). ``episode`` and
    ``step`` are the caller's bookkeeping, stored with each record.
    """

    def __init__(self, backend: AcquisitionBackend, writer: RecordingWriter) -> None:
        self.backend = backend
        self.writer = writer
        self.n_tx, self.n_rx = backend.n_tx, backend.n_rx
        self.n_samples, self.sample_rate = backend.n_samples, backend.sample_rate
        self.nondeterministic = backend.nondeterministic
        self.episode = -1
        self.step = -1

    def acquire(self, pose: Pose, rng: np.random.Generator | None = None) -> Acquisition:
        """Acquire from the wrapped backend and record the capture before returning it."""
        t = time.monotonic()
        acq = self.backend.acquire(pose, rng)
        self.writer.append(
            acq,
            commanded=pose,
            measured=acq.pose,
            episode=self.episode,
            step=self.step,
            monotonic_s=t,
        )
        return acq

    def close(self) -> None:
        """Close the recording and the wrapped backend."""
        self.writer.close()
        self.backend.close()


# ---------------------------------------------------------------------------- reading
def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording: its header and every complete record. Never writes to the file.

    Raises:
        FileNotFoundError: If there is no such file.
        RecordingError: If the file is not a recording (not HDF5, garbage, another format
            or a newer format version), or so short that no header survives.

    Warns:
        RecordingTruncatedWarning: If the file ends early; the complete records are returned.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no recording at {p}")
    size = p.stat().st_size
    with open(p, "rb") as fh:
        magic = fh.read(len(_HDF5_SIGNATURE))
    if magic != _HDF5_SIGNATURE:
        raise RecordingError(
            f"{p} is not a recording: it does not start with the HDF5 signature (garbage, "
            "or another kind of file); record one with `sonar-env record`"
        )
    h5py = import_h5py()
    with tempfile.TemporaryDirectory(prefix="sonar-env-recording-") as tmp:
        try:
            f = h5py.File(p, "r")
            short = 0
        except OSError as exc:
            stored = re.search(r"stored_eof\s*=\s*(\d+)", str(exc))
            if stored is None or int(stored.group(1)) <= size:
                raise RecordingError(
                    f"{p} is not a readable recording (corrupt HDF5: {exc}); nothing can be "
                    "recovered from it"
                ) from exc
            # A file cut short: open a private copy padded to its stored length instead.
            short = int(stored.group(1)) - size
            copy = Path(tmp) / "padded.h5"
            shutil.copyfile(p, copy)
            with open(copy, "r+b") as fh:
                fh.truncate(int(stored.group(1)))
            try:
                f = h5py.File(copy, "r")
            except OSError as exc2:
                raise RecordingError(
                    f"{p} is truncated ({size} of {size + short} bytes) before its header: "
                    f"no record can be recovered ({exc2})"
                ) from exc2
        try:
            with f:
                recording = _read_open(p, f, size + short)
        except (OSError, KeyError, RuntimeError) as exc:
            # A header cut or damaged in a way h5py reports only when it is read.
            raise RecordingError(
                f"{p} is not a readable recording (its header is cut short or corrupt: "
                f"{exc}); nothing can be recovered from it"
            ) from exc
    if short or recording.truncated:
        warnings.warn(
            f"{p} is truncated"
            + (f" ({size} of {size + short} bytes)" if short else "")
            + f": read {len(recording)} complete records, {recording.lost} more were "
            "announced but are lost",
            RecordingTruncatedWarning,
            stacklevel=2,
        )
        if short and not recording.truncated:
            object.__setattr__(recording, "truncated", True)
    return recording


def _shown(value: Any) -> Any:
    # 4.0, not np.float64(4.0), in a message.
    return value.item() if isinstance(value, np.generic) else value


def _positive_int(p: Path, name: str, value: Any) -> int:
    # Strict: an HDF5 integer only, so a float 1024.7, a bool or a string is refused.
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise RecordingError(f"{p}: header {name}={_shown(value)!r} is not an integer")
    if value < 1:
        raise RecordingError(f"{p}: header {name}={_shown(value)!r} is not positive")
    return int(value)


def _sample_rate(p: Path, where: str, value: Any) -> float:
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(
        value, (bool, np.bool_)
    ):
        raise RecordingError(f"{p}: {where} sample_rate={_shown(value)!r} is not a number")
    if not (math.isfinite(float(value)) and float(value) > 0):
        raise RecordingError(
            f"{p}: {where} sample_rate={_shown(value)!r} is not a finite positive rate; the "
            "file is corrupt or was not written by sonar-env"
        )
    return float(value)


def _json_object(p: Path, name: str, text: str) -> dict[str, Any]:
    value = json.loads(text or "{}")
    if not isinstance(value, dict):
        raise RecordingError(f"{p}: header {name} is {type(value).__name__}, not a JSON object")
    return value


def _stored_items(p: Path, ds: Any, item_bytes: int) -> int:
    """How many items along axis 0 the file stores bytes for (not how many it declares)."""
    if ds.compression is not None:
        raise RecordingError(
            f"{p}: /{ds.name.lstrip('/')} is compressed ({ds.compression}), which sonar-env "
            "never writes: not a recording it made"
        )
    return int(ds.id.get_storage_size()) // max(item_bytes, 1)


# The file form of one variable-length string: its length, heap address and index.
_VLEN_ITEM_BYTES = 16


def _read_open(p: Path, f: Any, size: int) -> Recording:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != RECORDING_FORMAT:
        raise RecordingError(
            f"{p} is an HDF5 file but not a recording (format {fmt!r}, expected "
            f"{RECORDING_FORMAT!r})"
        )
    version = f.attrs.get("format_version", -1)
    if not isinstance(version, (int, np.integer)) or isinstance(version, (bool, np.bool_)):
        raise RecordingError(f"{p}: header format_version={_shown(version)!r} is not an integer")
    version = int(version)
    if version != RECORDING_VERSION:
        raise RecordingError(
            f"{p}: recording format_version {version} is not supported (this code reads "
            f"version {RECORDING_VERSION}); use a matching sonar-env version"
        )
    try:
        rig = _json_object(p, "rig", _text(f.attrs["rig"]))
        scene_text = _text(f.attrs["scene"])
        scene = scene_from_dict(json.loads(scene_text)) if scene_text else None
        meta = _json_object(p, "meta", _text(f.attrs["meta"]))
        n_tx, n_rx, n_samples = (
            _positive_int(p, k, f.attrs[k]) for k in ("n_tx", "n_rx", "n_samples")
        )
        shape = (n_tx, n_rx, n_samples)
        sample_rate = _sample_rate(p, "header", f.attrs["sample_rate"])
        echoes_ds, rows_ds, meta_ds = f["echoes"], f["records"], f["meta"]
        meta_in_crc = int(f.attrs.get("crc_covers_meta", 0)) == 1
    except (KeyError, ValueError, OSError, TypeError) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(
            f"{p}: the recording's header is incomplete or corrupt ({exc})"
        ) from exc
    if echoes_ds.ndim != 4 or tuple(echoes_ds.shape[1:]) != shape or echoes_ds.dtype != "<i2":
        raise RecordingError(
            f"{p}: the header says (n_tx, n_rx, n_samples) = {shape} but /echoes is "
            f"{echoes_ds.dtype} {tuple(echoes_ds.shape[1:])} per record: the header does not "
            "match its echoes"
        )
    if rows_ds.dtype != RECORD_DTYPE or meta_ds.dtype.kind != "O":
        raise RecordingError(f"{p}: /records or /meta is not of the recording's types")
    if not (meta_in_crc and echoes_ds.fletcher32 and rows_ds.fletcher32):
        warnings.warn(
            f"{p} was written before recordings checksummed every dataset: a flipped bit in "
            "its records' extras (meta) goes unseen (echoes and poses keep their CRC-32)",
            UnchecksummedDataWarning,
            stacklevel=3,
        )
    announced = max(echoes_ds.shape[0], rows_ds.shape[0], meta_ds.shape[0])
    # Only records whose bytes the file stores: a small file that declares 40,000 records
    # must not allocate 40,000 (unallocated chunks read back as zeros).
    per_echo = int(np.prod(shape)) * 2
    stored = (
        _stored_items(p, echoes_ds, per_echo) * per_echo
        + _stored_items(p, rows_ds, 1) // RECORD_DTYPE.itemsize * RECORD_DTYPE.itemsize
        + _stored_items(p, meta_ds, 1)
    )
    if stored > size:
        raise RecordingError(
            f"{p}: its datasets claim {stored:,} stored bytes in a {size:,}-byte file: corrupt"
        )
    n = min(
        echoes_ds.shape[0],
        rows_ds.shape[0],
        meta_ds.shape[0],
        _stored_items(p, echoes_ds, per_echo),
        _stored_items(p, rows_ds, RECORD_DTYPE.itemsize),
        _stored_items(p, meta_ds, _VLEN_ITEM_BYTES),
    )
    records: list[Record] = []
    try:  # one bulk read when the file is whole; record by record after a failure
        echoes_all, rows_all, metas_all = echoes_ds[:n], rows_ds[:n], meta_ds[:n]
    except (OSError, ValueError, RuntimeError):
        echoes_all = rows_all = metas_all = None
    for i in range(n):
        try:
            if echoes_all is not None:
                echoes, row, meta_text = echoes_all[i], rows_all[i], metas_all[i]
            else:
                echoes, row, meta_text = echoes_ds[i], rows_ds[i], meta_ds[i]
            raw_meta = meta_text if isinstance(meta_text, bytes) else str(meta_text).encode()
            if _crc(echoes, row, raw_meta if meta_in_crc else None) != int(row["crc32"]):
                break
            extras = json.loads(_text(meta_text))
        except (OSError, ValueError, RuntimeError, UnicodeDecodeError):
            break
        _sample_rate(p, f"record {i}", float(row["sample_rate"]))
        temp = float(row["temperature_c"])
        records.append(
            Record(
                index=i,
                echoes=np.asarray(echoes, dtype=np.int16),
                commanded_pose=_pose(row["commanded_pose"]),
                measured_pose=_pose(row["measured_pose"]),
                monotonic_s=float(row["monotonic_s"]),
                wall_time_s=float(row["wall_time_s"]),
                temperature_c=None if math.isnan(temp) else temp,
                sample_rate=float(row["sample_rate"]),
                episode=int(row["episode"]),
                step=int(row["step"]),
                sequence=int(row["sequence"]),
                meta=extras,
            )
        )
    lost = announced - len(records)
    return Recording(
        p,
        version,
        rig,
        scene,
        meta,
        *shape,
        sample_rate,
        tuple(records),
        truncated=lost > 0,
        lost=lost,
    )


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
