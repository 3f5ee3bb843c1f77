"""A calibration that never loses a column: the paper's procedure, resumable after a kill.

Paper section 3.2: the empty scene first (the background: crosstalk and feedthrough), then
one pole in each ROI cell in turn, ``repeats`` captures each; a column of H is the mean
capture minus the background. Here every column is on disk before the next one starts:

* the output file is created (atomically) with every dataset allocated up front, so a
  column is written into space that already exists and no HDF5 metadata changes while
  columns are added;
* a column's sum, temperature and times are written and flushed, and only then its
  ``column_done`` flag (flushed again): a SIGKILL at any moment leaves either a finished
  column or one that ``--resume`` measures again;
* sums of integer ADC counts are exact in float64, so a resumed run's H equals an
  uninterrupted run's bit for bit on a noise-free emulator;
* when the last column is in, the SensingMatrix file (provenance "measured", the mean
  temperature the board reported) is written beside it and renamed over it, keeping the
  per-column record in its ``calibration`` group.

What a resume trusts (``tests/sensing/test_calibration_resume.py``):

* every field that shapes H is compared with the file's, in progress or finished: ROI,
  repeats, pose, the capture's shape, the board id, the firmware, the rest of the board's
  HELLO (rig) and its configuration (gain, firing order), an emulator's or a simulator's
  physics, rig and air; a mismatch is one
  :class:`CalibrationError` naming the field, the file's value and this run's;
* each done column (and the background) carries a CRC-32 of its index, sum, temperature
  and times, written before its done flag: a flipped bit, or a flag set on a column
  never measured, is refused;
* temporaries a kill left (``.NAME.PID.*.h5`` / ``.tmp``) are removed by the next run;
  the files are created with the user's umask.

Layout while in progress (``format`` attribute ``sonar-env/calibration``)::

    /calibration  attrs: settings (JSON: grid, repeats, pose, rig, physics, n_tx, n_rx,
                         n_samples, sample_rate, carrier_hz, started)
        background_sum (m,) f8, background_done (1,) u1, background_temperature_c (1,) f8,
        background_crc (1,) u4
        column_sums (n, m) f8, column_done (n,) u1, column_temperature_c (n,) f8,
        column_time (n, 2) f8 (monotonic, wall), column_crc (n,) u4
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import struct
import tempfile
import time
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recon import RoiGrid, SensingMatrix
from recon.hdf5_checks import CHECKSUM, read_checked
from sonar_env.backends.base import AcquisitionBackend
from sonar_env.backends.recording import import_h5py
from sonar_env.errors import SonarEnvError
from sonar_env.geometry import Pose
from sonar_env.progress import progress_bar

#: ``format`` attribute of a calibration file still in progress.
CALIBRATION_FORMAT = "sonar-env/calibration"
_GROUP = "calibration"

#: ``place(cell, xy_bar)``: put the pole in that cell (bar frame); ``(None, None)``: clear.
PlacePole = Callable[[int | None, tuple[float, float] | None], None]


class CalibrationError(SonarEnvError):
    """A calibration cannot start or go on (a file from other settings, no temperature)."""


@dataclass(frozen=True)
class CalibrationSettings:
    """What a calibration measures; a resumed run must match the one it continues.

    Attributes:
        grid: The ROI grid (bar frame).
        repeats: Captures averaged per column and for the background.
        pose: The bar's pose while the pole is placed in the cells.
        n_tx: Transmitters.
        n_rx: Receivers.
        n_samples: Samples per channel.
        sample_rate: Samples per second.
        carrier_hz: The burst's frequency.
        rig: The rig the board described (HELLO), kept with H; its board id and
            firmware are compared on their own.
        physics: What else shapes the echoes: the board's configuration (CONFIGURE: gain,
            firing order, burst) or a simulator's physics, medium and rig.
    """

    grid: RoiGrid
    repeats: int
    pose: Pose
    n_tx: int
    n_rx: int
    n_samples: int
    sample_rate: float
    carrier_hz: float = 50e3
    rig: dict[str, Any] = field(default_factory=dict)
    physics: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if int(self.repeats) != self.repeats or self.repeats < 1:
            raise ValueError(f"--repeats must be a positive integer, got {self.repeats}")

    @property
    def rows(self) -> int:
        """Rows of H, n_tx * n_rx * n_samples."""
        return self.n_tx * self.n_rx * self.n_samples

    def record(self) -> dict[str, Any]:
        """The JSON-ready settings a calibration file keeps (its ``settings`` attribute)."""
        return {
            "grid": self.grid.to_dict(),
            "repeats": int(self.repeats),
            "pose": [self.pose.x, self.pose.y, self.pose.heading],
            "n_tx": self.n_tx,
            "n_rx": self.n_rx,
            "n_samples": self.n_samples,
            "sample_rate": float(self.sample_rate),
            "carrier_hz": float(self.carrier_hz),
            "rig": self.rig,
            "physics": self.physics,
        }

    def key(self) -> dict[str, Any]:
        """The fields a resumed run must share with the file (see :func:`settings_key`)."""
        return settings_key(json.loads(json.dumps(self.record())))


#: HELLO fields that do not shape H: where the port is, the link's framing and rate, the
#: protocol's minor version (a host or firmware update that adds messages only).
_RIG_IGNORED = frozenset({"url", "protocol_minor", "chunk_samples", "baud"})


def settings_key(record: dict[str, Any]) -> dict[str, Any]:
    """Everything in a settings record that shapes H, flat, so a mismatch names its field.

    ``board_id`` and ``firmware`` come out of the rig (the board's HELLO) on their own; the
    rest of the HELLO stays under ``rig``. ``physics`` is None in a file written before
    it was recorded.

    Args:
        record: A :meth:`CalibrationSettings.record` as stored (after JSON).
    """
    rig = dict(record.get("rig") or {})
    key = {
        name: record.get(name)
        for name in (
            "grid",
            "repeats",
            "pose",
            "n_tx",
            "n_rx",
            "n_samples",
            "sample_rate",
            "carrier_hz",
        )
    }
    key["board_id"] = rig.pop("board_id", None)
    key["firmware"] = rig.pop("firmware", None)
    key["rig"] = {k: v for k, v in rig.items() if k not in _RIG_IGNORED}
    key["physics"] = record.get("physics")
    return key


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def _umask() -> int:
    # os.umask can only be read by setting it: set it back at once.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _publish(tmp: Path, path: Path) -> None:
    """Give ``tmp`` the user's umask (mkstemp makes it 0600), flush it, rename it over."""
    os.chmod(tmp, 0o666 & ~_umask())
    _fsync(tmp)
    os.replace(tmp, path)


def _temporary(path: Path, suffix: str) -> Path:
    """A new temporary beside ``path``, named ``.NAME.PID.XXXXXXXX.SUFFIX`` (see orphans)."""
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.{os.getpid()}.", suffix=suffix, dir=path.parent
    )
    os.close(fd)
    return Path(tmp)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process: alive, and not ours to judge
    return True


def remove_orphans(path: str | os.PathLike[str]) -> list[Path]:
    """Delete temporaries a killed calibration left beside ``path``; return them.

    A kill during the final write (or the creation of the file) leaves ``.NAME.PID.*.h5``
    or ``.tmp`` beside it, and ``SensingMatrix.save``'s own ``..NAME.PID.*.h5.*.tmp``, up
    to the size of H. One whose writer (PID) still runs is kept: that is another
    calibration writing now. Names without a PID (older sonar-env) go too.
    """
    p = Path(path)
    if not p.parent.is_dir():
        return []
    name = re.escape(p.name)
    ours = re.compile(rf"\.{name}\.(?:(\d+)\.)?{_MKSTEMP}\.(?:tmp|h5)")
    # SensingMatrix.save writes through its own temporary beside ours.
    saved = re.compile(rf"\.\.{name}\.(?:(\d+)\.)?{_MKSTEMP}\.h5\.{_MKSTEMP}\.tmp")
    removed = []
    for tmp in p.parent.iterdir():
        m = ours.fullmatch(tmp.name) or saved.fullmatch(tmp.name)
        if m is None or not tmp.is_file():
            continue
        pid = int(m.group(1)) if m.group(1) else None
        if pid is not None and pid != os.getpid() and _alive(pid):
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


#: The random part of a ``tempfile.mkstemp`` name.
_MKSTEMP = "[a-z0-9_]{8}"


def _column_crc(index: int, total: NDArray[np.float64], temperature: float, times: Any) -> int:
    """CRC-32 of one column's record: its index, exact sum, temperature and times."""
    crc = zlib.crc32(struct.pack("<I", index & 0xFFFFFFFF))
    crc = zlib.crc32(np.ascontiguousarray(total, dtype="<f8").tobytes(), crc)
    crc = zlib.crc32(struct.pack("<d", temperature), crc)
    return zlib.crc32(np.ascontiguousarray(times, dtype="<f8").tobytes(), crc)


#: The background's index in :func:`_column_crc` (no column has it).
_BACKGROUND = 0xFFFFFFFF


def create_progress_file(path: Path, settings: CalibrationSettings) -> None:
    """Create the in-progress file with every dataset allocated, atomically."""
    h5py = import_h5py()
    n, m = settings.grid.n_cells, settings.rows
    tmp = _temporary(path, ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = CALIBRATION_FORMAT
            g = f.create_group(_GROUP)
            g.attrs["settings"] = json.dumps({**settings.record(), "started_wall_s": time.time()})
            # Written with data: contiguous and allocated now, never resized later.
            g.create_dataset("background_sum", data=np.zeros(m))
            g.create_dataset("background_done", data=np.zeros(1, np.uint8))
            g.create_dataset("background_temperature_c", data=np.full(1, np.nan))
            g.create_dataset("background_crc", data=np.zeros(1, np.uint32))
            g.create_dataset("column_sums", data=np.zeros((n, m)))
            g.create_dataset("column_done", data=np.zeros(n, np.uint8))
            g.create_dataset("column_temperature_c", data=np.full(n, np.nan))
            g.create_dataset("column_time", data=np.full((n, 2), np.nan))
            # A column's CRC is written with it, before its done flag: a flipped bit in
            # its sum, or a done flag set on a column never measured, fails it.
            g.create_dataset("column_crc", data=np.zeros(n, np.uint32))
        _publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _stored_settings(path: Path, f: Any) -> dict[str, Any]:
    g = f.get(_GROUP)
    if g is None or "settings" not in g.attrs:
        raise CalibrationError(
            f"{path} is not a calibration sonar-env measured (no calibration settings in it); "
            "choose another --out, or drop --resume after moving it away"
        )
    try:
        stored = json.loads(g.attrs["settings"])
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: its calibration settings are unreadable ({exc})") from exc
    if not isinstance(stored, dict):
        raise CalibrationError(f"{path}: its calibration settings are not a JSON object")
    return stored


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 60 else text[:57] + "..."


def check_settings(path: Path, stored: dict[str, Any], settings: CalibrationSettings) -> None:
    """Refuse to go on with ``path`` unless every field that shapes H is the file's.

    Raises:
        CalibrationError: Naming each field that differs, the file's value and this run's.
    """
    have, want = settings_key(stored), settings.key()
    if have["physics"] is None:
        # Written by a sonar-env that did not record it: what cannot be compared is said.
        warnings.warn(
            f"{path} does not record the board's configuration (an older sonar-env wrote "
            "it): the gain and firing order are not compared",
            stacklevel=3,
        )
        have["physics"] = want["physics"]
    diff = [k for k in want if have.get(k) != want[k]]
    if not diff:
        return
    parts = [
        f"{name}: {_short(a)} in the file, {_short(b)} now"
        for k in diff
        for name, a, b in _differences(k, have.get(k), want[k])
    ]
    raise CalibrationError(
        f"{path} was measured with other settings ({'; '.join(parts)}): resume with the same "
        "board, --roi, --repeats and --pose, or start a new --out"
    )


def _differences(name: str, a: Any, b: Any) -> list[tuple[str, Any, Any]]:
    """The leaves where ``a`` and ``b`` differ, named ``rig.positions_um`` and the like."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [
            d
            for x in sorted(set(a) | set(b))
            if a.get(x) != b.get(x)
            for d in _differences(f"{name}.{x}", a.get(x), b.get(x))
        ]
    return [(name, a, b)]


def _check_columns(path: Path, g: Any) -> None:
    """Refuse a file whose done columns (or background) fail their CRC."""
    if "column_crc" not in g:
        warnings.warn(
            f"{path} has no per-column checksums (an older sonar-env wrote it): its measured "
            "columns are taken as they are",
            stacklevel=3,
        )
        return
    done = np.flatnonzero(np.asarray(g["column_done"][()], dtype=bool)).tolist()
    crcs = np.asarray(g["column_crc"][()])
    temps = np.asarray(g["column_temperature_c"][()])
    times = np.asarray(g["column_time"][()])
    bad = [
        i
        for i in done
        if _column_crc(i, g["column_sums"][i], float(temps[i]), times[i]) != int(crcs[i])
    ]
    if g["background_done"][0]:
        bg = _column_crc(
            _BACKGROUND, g["background_sum"][()], float(g["background_temperature_c"][0]), []
        )
        if bg != int(g["background_crc"][0]):
            bad.insert(0, -1)
    if bad:
        names = ", ".join("the background" if i < 0 else f"column {i}" for i in bad[:5])
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise CalibrationError(
            f"{path}: {names}{more} marked measured fail their checksum (a flipped bit, or a "
            "done flag set on a column never measured): the file cannot be resumed; move it "
            "away and calibrate into a new --out"
        )


def _check_resumable(path: Path, f: Any, settings: CalibrationSettings) -> None:
    if f.attrs.get("format") != CALIBRATION_FORMAT or _GROUP not in f:
        raise CalibrationError(
            f"{path} is not a calibration in progress; choose another --out, or drop --resume "
            "after moving it away"
        )
    check_settings(path, _stored_settings(path, f), settings)
    _check_columns(path, f[_GROUP])


@dataclass
class CalibrationResult:
    """What :func:`run_calibration` did.

    Attributes:
        sensing_matrix: The measured H.
        measured: Columns (and background) measured in this run.
        resumed: Columns found already done in the file.
        temperature_c: The temperature H is tagged with (mean over the columns).
        finished_before: ``out`` was a finished calibration of the same settings already:
            nothing was measured or written.
    """

    sensing_matrix: SensingMatrix
    measured: int
    resumed: int
    temperature_c: float
    finished_before: bool = False


def run_calibration(
    backend: AcquisitionBackend,
    out: str | os.PathLike[str],
    settings: CalibrationSettings,
    place: PlacePole,
    *,
    resume: bool = False,
    temperature_c: float | None = None,
    rng: np.random.Generator | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> CalibrationResult:
    """Measure H into ``out``, column by column, resumable (see the module docstring).

    Args:
        backend: Where captures come from (the board; the simulator in tests).
        out: The HDF5 file (``*.h5``): in progress, then the SensingMatrix.
        settings: ROI, repeats, pose and the capture's shape.
        place: Puts the pole in a cell (prompt, emulator command or stage move).
        resume: Continue the calibration already in ``out``.
        temperature_c: Tag H with this temperature when the board reports none.
        rng: Noise source for a simulated backend.
        progress: Show a progress bar (on a terminal).
        log: Where one-line status messages go (default: nowhere).

    Returns:
        The result, with the SensingMatrix that ``out`` now holds.

    Raises:
        FileExistsError: If ``out`` exists and ``resume`` is False.
        CalibrationError: If ``out`` is from other settings, or no temperature is known.
    """
    h5py = import_h5py()
    say = log or (lambda _text: None)
    path = Path(out)
    settings = _with_simulator_physics(settings, backend)
    if path.exists() and not resume:
        raise FileExistsError(
            f"{path} exists: pass --resume to continue that calibration, or choose another "
            "--out (a measured calibration is never overwritten)"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    for orphan in remove_orphans(path):
        say(f"removed {orphan.name}, left by a calibration killed while writing {path.name}")
    if resume and path.exists():
        try:
            done_sm = SensingMatrix.load(path)
        except ValueError:
            done_sm = None
        if done_sm is not None:
            # A finished file is checked as strictly as one in progress: "nothing to do"
            # is true only of a calibration with these very settings.
            with h5py.File(path, "r") as f:
                check_settings(path, _stored_settings(path, f), settings)
            say(f"{path} is already a finished calibration of these settings; nothing to do")
            return CalibrationResult(
                done_sm, 0, settings.grid.n_cells, done_sm.temperature_c, finished_before=True
            )
    else:
        create_progress_file(path, settings)
    n, repeats = settings.grid.n_cells, settings.repeats
    shape = (settings.n_tx, settings.n_rx, settings.n_samples)
    measured = 0
    with h5py.File(path, "r+") as f:
        _check_resumable(path, f, settings)
        g = f[_GROUP]
        has_crc = "column_crc" in g
        done = np.asarray(g["column_done"][()], dtype=bool)
        resumed = int(done.sum())
        if resume:
            say(f"resuming {path}: {resumed} of {n} columns already measured")
        if not g["background_done"][0]:
            say("background: the empty scene (remove every pole)")
            place(None, None)
            total, temps, times = _captures(backend, settings.pose, repeats, rng, shape)
            g["background_sum"][:] = total
            g["background_temperature_c"][0] = _mean_or_nan(temps)
            if has_crc:
                g["background_crc"][0] = _column_crc(_BACKGROUND, total, _mean_or_nan(temps), [])
            f.flush()
            g["background_done"][0] = 1
            f.flush()
            measured += 1
        bar = progress_bar(total=n, desc="calibrating", enabled=progress)
        bar.update(resumed)
        try:
            for i in np.flatnonzero(~done).tolist():
                x, y = settings.grid.centers[i]
                place(i, (float(x), float(y)))
                total, temps, times = _captures(backend, settings.pose, repeats, rng, shape)
                g["column_sums"][i] = total
                g["column_temperature_c"][i] = _mean_or_nan(temps)
                g["column_time"][i] = times
                if has_crc:
                    g["column_crc"][i] = _column_crc(i, total, _mean_or_nan(temps), times)
                f.flush()
                g["column_done"][i] = 1  # after the column itself is on disk
                f.flush()
                measured += 1
                bar.update(1)
                t = _mean_or_nan(temps)
                bar.set_postfix_str(f"cell {i} T={t:.2f} C" if math.isfinite(t) else f"cell {i}")
        finally:
            bar.close()
        place(None, None)
        sums = g["column_sums"][()]
        background = g["background_sum"][()]
        col_temps = g["column_temperature_c"][()]
        bg_temp = float(g["background_temperature_c"][0])
        settings_text = str(g.attrs["settings"])
        col_times = g["column_time"][()]
    temps_all = np.append(col_temps, bg_temp)
    if np.isfinite(temps_all).any():
        temperature = float(np.nanmean(temps_all))
    elif temperature_c is not None:
        temperature = float(temperature_c)
    else:
        raise CalibrationError(
            "the board reported no temperature with any capture: pass --temperature C "
            f"(the room's, measured) to tag H; the columns are kept in {path}, rerun with "
            "--resume --temperature C"
        )
    # Exact integer sums divided once: the same bits whichever runs measured the columns.
    H = (sums / repeats - background / repeats).T
    sm = SensingMatrix(
        H=np.ascontiguousarray(H),
        grid=settings.grid,
        n_tx=settings.n_tx,
        n_rx=settings.n_rx,
        n_samples=settings.n_samples,
        sample_rate=settings.sample_rate,
        temperature_c=temperature,
        provenance="measured",
        carrier_hz=settings.carrier_hz,
        representation="raw",
        decimation=1,
    )
    _finish(path, sm, background / repeats, col_temps, col_times, bg_temp, settings_text)
    return CalibrationResult(sm, measured, resumed, temperature)


def _with_simulator_physics(
    settings: CalibrationSettings, backend: AcquisitionBackend
) -> CalibrationSettings:
    """Settings that record a simulator's physics, rig and air, when the caller gave none.

    A board's come from the caller (its configuration, an emulator's setup); a simulator
    knows its own, and two simulators of other physics must not share a calibration.
    """
    simulator = getattr(backend, "simulator", None)
    if settings.physics or simulator is None or backend.nondeterministic:
        return settings
    physics = {
        "simulator": {
            "physics": dataclasses.asdict(simulator.physics),
            "rig": dataclasses.asdict(simulator.rig),
            "medium": dataclasses.asdict(simulator.medium),
        }
    }
    return dataclasses.replace(settings, physics=json.loads(json.dumps(physics)))


def _finish(
    path: Path,
    sm: SensingMatrix,
    background: NDArray[np.float64],
    col_temps: NDArray[np.float64],
    col_times: NDArray[np.float64],
    bg_temp: float,
    settings_text: str,
) -> None:
    """Write the SensingMatrix with the calibration record beside it, then rename it over."""
    h5py = import_h5py()
    tmp = _temporary(path, ".h5")
    try:
        sm.save(tmp, overwrite=True)
        with h5py.File(tmp, "r+") as f:
            g = f.create_group(_GROUP)
            g.attrs["settings"] = settings_text
            g.create_dataset(
                "background", data=background.reshape(sm.n_tx, sm.n_rx, -1), **CHECKSUM
            )
            g.create_dataset("background_temperature_c", data=np.array([bg_temp]), **CHECKSUM)
            g.create_dataset("column_temperature_c", data=col_temps, **CHECKSUM)
            g.create_dataset("column_time", data=col_times, **CHECKSUM)
        _publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_calibration_settings(path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The settings a calibration file records (its rig, ROI, ...), or None if it has none."""
    p = Path(path)
    if p.suffix.lower() not in (".h5", ".hdf5"):
        return None
    h5py = import_h5py()
    with h5py.File(p, "r") as f:
        g = f.get(_GROUP)
        if g is None or "settings" not in g.attrs:
            return None
        return _stored_settings(p, f)


def load_background(path: str | os.PathLike[str]) -> NDArray[np.float64] | None:
    """The empty-scene capture kept with a calibration file, or None if it has none."""
    p = Path(path)
    if p.suffix.lower() not in (".h5", ".hdf5"):
        return None
    h5py = import_h5py()
    with h5py.File(p, "r") as f:
        g = f.get(_GROUP)
        if g is None or "background" not in g:
            return None
        # Checksummed (Fletcher-32) since files carry it; older files load with a warning.
        data = read_checked(g["background"], p, "the background capture")
        return np.asarray(data, dtype=float)


def _captures(
    backend: AcquisitionBackend,
    pose: Pose,
    repeats: int,
    rng: np.random.Generator | None,
    shape: tuple[int, int, int],
) -> tuple[NDArray[np.float64], list[float], NDArray[np.float64]]:
    """Sum of ``repeats`` captures (exact: integer counts), their temperatures, the times."""
    total = np.zeros(int(np.prod(shape)))
    temps: list[float] = []
    t0, w0 = time.monotonic(), time.time()
    for _ in range(repeats):
        acq = backend.acquire(pose, rng)
        echoes = np.asarray(acq.echoes, dtype=float)
        if echoes.shape != shape:
            raise CalibrationError(
                f"the board sent a capture of shape {echoes.shape}, the calibration expects "
                f"{shape}; restart without --resume or check the board's configuration"
            )
        total += echoes.reshape(-1)
        if acq.temperature_c is not None and math.isfinite(acq.temperature_c):
            temps.append(float(acq.temperature_c))
    return total, temps, np.array([t0, w0])


def _mean_or_nan(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def emission_time_s(rig: Any = None) -> float:
    """The time origin to re-time an H about: the energy centroid of the two-way pulse.

    ``SensingMatrix.retimed`` scales the time axis about one instant; an echo is a pulse
    hundreds of microseconds long whose delay is counted from its start, so scaling about
    the pulse's centre keeps each echo's centre where the new air puts it (about 0.2 ms
    for the paper's 16-cycle burst and Q = 3 transducers).

    Args:
        rig: A :class:`sonar_env.acoustics.Rig` (the paper's by default).
    """
    from sonar_env.acoustics.pulse import two_way_pulse
    from sonar_env.acoustics.rig import Rig

    r = rig if rig is not None else Rig.paper()
    dt = 1.0 / (8.0 * r.sample_rate)
    energy = two_way_pulse(r, dt) ** 2
    return float(np.sum(np.arange(energy.size) * dt * energy) / np.sum(energy))
