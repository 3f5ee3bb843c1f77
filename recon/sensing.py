"""The sensing matrix H of g = H f + e, with its provenance and its file format."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from recon.analytic import analytic_signal
from recon.baseband import baseband_unchecked, to_baseband
from recon.gated import GatedTransform
from recon.grid import RoiGrid
from recon.hdf5_checks import (
    CHECKSUM,
    UnchecksummedDataWarning,
    read_checked,
    row_chunks,
)
from recon.retiming import retime_channels, speed_of_sound_dry

Provenance = Literal["model", "simulated-calibration", "measured"]
Representation = Literal["raw", "analytic", "baseband"]

#: Version of the saved file layout; bump it when the layout changes.
FORMAT_VERSION = 1
_FORMAT_NAME = "sonar-env/sensing-matrix"
_PROVENANCES = ("model", "simulated-calibration", "measured")
_REPRESENTATIONS = ("raw", "analytic", "baseband")
#: File suffixes saved as HDF5 (anything else is npz).
HDF5_SUFFIXES = (".h5", ".hdf5")
#: The first eight bytes of every HDF5 file.
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: How far an npz's entries may inflate past the file's size before load refuses it.
NPZ_MAX_EXPANSION = 4


@dataclass(frozen=True, eq=False)
class SensingMatrix:
    """H: one column per ROI cell, the 16-channel echo of a single obstacle there.

    Rows are the channels concatenated tx-major: ``H[:, j].reshape(n_tx, n_rx, -1)`` are
    the echoes of cell ``j`` for each transmitter and receiver; measurements g follow the
    same layout. ``representation`` says what has been done to the raw echoes ("raw",
    "analytic": a Hilbert transform per channel, "baseband": complex baseband decimated by
    ``decimation``) and :meth:`transform` applies exactly that to a raw measurement.

    Attributes:
        H: The matrix, shape (m, n), real or complex, m = n_tx*n_rx*n_samples/decimation.
        grid: The ROI grid; n = grid.n_cells.
        n_tx: Transmitters.
        n_rx: Receivers.
        n_samples: Raw samples per channel (before any decimation).
        sample_rate: Raw sample rate, Hz.
        temperature_c: Air temperature H was made or measured at, deg C.
        provenance: Where H comes from: "model", "simulated-calibration" or "measured".
        carrier_hz: Carrier frequency, Hz (needed for baseband), or None.
        representation: "raw", "analytic" or "baseband".
        decimation: Decimation factor of a baseband H (1 otherwise).
    """

    H: NDArray
    grid: RoiGrid
    n_tx: int = 4
    n_rx: int = 4
    n_samples: int = 1024
    sample_rate: float = 200_000.0
    temperature_c: float = 20.0
    provenance: Provenance = "model"
    carrier_hz: float | None = 50_000.0
    representation: Representation = "raw"
    decimation: int = 1
    # Per-matrix factorisations (Gram, SVD, OMP solvers), filled lazily by the solvers.
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def cache(self) -> dict[str, Any]:
        """Derived arrays of this H (Gram matrix, factorisations) the solvers keep across calls."""
        return self._cache

    def __post_init__(self) -> None:
        H = np.asarray(self.H)
        if H.ndim != 2:
            raise ValueError(f"SensingMatrix.H must be 2-D (m x n), got shape {H.shape}")
        if H.size == 0:
            raise ValueError(f"SensingMatrix.H is empty (shape {H.shape})")
        if not (np.issubdtype(H.dtype, np.floating) or np.issubdtype(H.dtype, np.complexfloating)):
            raise ValueError(f"SensingMatrix.H must be float or complex, got dtype {H.dtype}")
        if not np.isfinite(H).all():
            raise ValueError("SensingMatrix.H holds NaN or inf; every entry must be finite")
        if not isinstance(self.grid, RoiGrid):
            raise ValueError(
                f"SensingMatrix.grid must be a RoiGrid, got {type(self.grid).__name__}"
            )
        for name in ("n_tx", "n_rx", "n_samples", "decimation"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"SensingMatrix.{name} must be a positive integer, got {v}")
            object.__setattr__(self, name, int(v))
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(
                f"SensingMatrix.sample_rate must be positive Hz, got {self.sample_rate}"
            )
        if not np.isfinite(self.temperature_c):
            raise ValueError(
                f"SensingMatrix.temperature_c must be finite, got {self.temperature_c}"
            )
        if self.provenance not in _PROVENANCES:
            raise ValueError(
                f"SensingMatrix.provenance must be one of {_PROVENANCES}, got {self.provenance!r}"
            )
        if self.representation not in _REPRESENTATIONS:
            raise ValueError(
                f"SensingMatrix.representation must be one of {_REPRESENTATIONS}, "
                f"got {self.representation!r}"
            )
        if self.carrier_hz is not None and not (
            np.isfinite(self.carrier_hz) and 0 < self.carrier_hz < self.sample_rate / 2
        ):
            raise ValueError(
                f"SensingMatrix.carrier_hz must be in (0, sample_rate/2) or None, "
                f"got {self.carrier_hz}"
            )
        if self.representation != "baseband" and self.decimation != 1:
            raise ValueError(
                f"SensingMatrix.decimation must be 1 for a {self.representation} H, "
                f"got {self.decimation}"
            )
        if self.representation == "baseband" and self.carrier_hz is None:
            raise ValueError("SensingMatrix.carrier_hz is required for a baseband H")
        raw = self.n_tx * self.n_rx * self.n_samples
        if self.n_samples % self.decimation:
            raise ValueError(
                f"n_samples={self.n_samples} is not a multiple of decimation={self.decimation}"
            )
        if H.shape[0] != raw // self.decimation:
            raise ValueError(
                f"SensingMatrix.H has {H.shape[0]} rows but n_tx*n_rx*n_samples/decimation = "
                f"{self.n_tx}*{self.n_rx}*{self.n_samples}/{self.decimation} = "
                f"{raw // self.decimation}"
            )
        if H.shape[1] != self.grid.n_cells:
            raise ValueError(
                f"SensingMatrix.H has {H.shape[1]} columns but the "
                f"{self.grid.rows}x{self.grid.cols} "
                f"grid has {self.grid.n_cells} cells"
            )
        H = H.copy()
        H.setflags(write=False)  # cached factorisations stay valid only if H never changes
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "temperature_c", float(self.temperature_c))
        object.__setattr__(self, "sample_rate", float(self.sample_rate))
        if self.carrier_hz is not None:
            object.__setattr__(self, "carrier_hz", float(self.carrier_hz))

    def __getstate__(self) -> dict[str, Any]:
        # Vector envs pickle their factories: ship H, not the (rebuildable) factorisations.
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        self.H.setflags(write=False)  # unpickled arrays come back writeable

    @property
    def shape(self) -> tuple[int, int]:
        """``(m, n)``."""
        return self.H.shape

    @property
    def raw_length(self) -> int:
        """Length of one raw measurement, ``n_tx * n_rx * n_samples``."""
        return self.n_tx * self.n_rx * self.n_samples

    @property
    def is_complex(self) -> bool:
        """True for the paper's complex ("-C") model."""
        return bool(np.iscomplexobj(self.H))

    def analytic(self) -> SensingMatrix:
        """Return the complex model: each channel of each column replaced by its analytic signal.

        Raises:
            ValueError: If this H is not raw.
        """
        if self.representation != "raw":
            raise ValueError(f"analytic() needs a raw H, this one is {self.representation}")
        Ha = analytic_signal(self.H, self.n_samples, axis=0)
        return replace(self, H=Ha, representation="analytic")

    def baseband(self, decimation: int = 8) -> SensingMatrix:
        """Return the complex-baseband model at ``sample_rate / decimation``.

        Raises:
            ValueError: If this H is not raw or has no carrier frequency.
        """
        if self.representation != "raw":
            raise ValueError(f"baseband() needs a raw H, this one is {self.representation}")
        if self.carrier_hz is None:
            raise ValueError("baseband() needs carrier_hz; construct the SensingMatrix with it")
        Hb = to_baseband(
            self.H, self.n_samples, self.sample_rate, self.carrier_hz, decimation, axis=0
        )
        return replace(self, H=Hb, representation="baseband", decimation=int(decimation))

    def transform(self, g: NDArray) -> NDArray:
        """Apply to raw measurements exactly what was applied to this H's columns.

        Args:
            g: Raw measurements, shape ``(raw_length,)`` or ``(raw_length, B)``.

        Returns:
            ``g`` itself (raw H), its analytic signal, or its baseband, with H's row count.

        Raises:
            ValueError: If ``g`` does not have ``raw_length`` rows.
        """
        a = np.asarray(g)
        if a.ndim not in (1, 2) or a.shape[0] != self.raw_length:
            raise ValueError(
                f"g must be raw measurements of shape ({self.raw_length},) or "
                f"({self.raw_length}, B), "
                f"got {a.shape}"
            )
        if self.representation == "raw":
            return a
        if self.representation == "analytic":
            return analytic_signal(a, self.n_samples, axis=0)
        assert self.carrier_hz is not None  # checked in __post_init__
        # The parameters were validated once, in __post_init__ (this runs every env step).
        return baseband_unchecked(
            a, self.n_samples, self.sample_rate, self.carrier_hz, self.decimation, 0
        )

    def gated_transform(
        self,
        rows: NDArray[np.bool_] | None = None,
        background: NDArray | None = None,
        dtype: Any = None,
    ) -> GatedTransform:
        """A precomputed ``raw -> transform(raw - background)[rows].astype(dtype)``.

        The function a sensor applies to every capture before solving with ``H[rows]``;
        for a baseband H only the raw samples feeding ``rows`` are touched (see
        :mod:`recon.gated`). Its results are bit-identical to the literal chain.

        Args:
            rows: Boolean mask over H's rows to keep (a range gate), or None for all.
            background: Raw capture (``raw_length`` samples, any shape) to subtract, or None.
            dtype: Output dtype (e.g. ``np.complex64`` for a single-precision solver), or
                None to keep the transform's own.

        Raises:
            ValueError: If ``rows`` or ``background`` do not match H.
        """
        return GatedTransform(
            self.representation,
            self.raw_length,
            self.n_samples,
            self.sample_rate,
            self.carrier_hz,
            self.decimation,
            rows,
            background,
            dtype,
        )

    def normalized(self) -> tuple[SensingMatrix, NDArray[np.float64]]:
        """Return H with unit-norm columns and the original column norms.

        A solution ``fn`` of the normalised problem maps back as ``f = fn / norms``.

        Raises:
            ValueError: If a column of H is zero.
        """
        norms = np.linalg.norm(self.H, axis=0)
        if np.any(norms == 0):
            zero = np.flatnonzero(norms == 0)
            raise ValueError(
                f"H has {zero.size} zero columns (first {zero[:5].tolist()}), which cannot be "
                "normalised: shrink the ROI to cells the rig hears"
            )
        return replace(self, H=self.H / norms), norms

    def metadata(self) -> dict[str, Any]:
        """The JSON metadata saved beside H."""
        return {
            "format": _FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "shape": list(self.H.shape),
            "dtype": str(self.H.dtype),
            "grid": self.grid.to_dict(),
            "n_tx": self.n_tx,
            "n_rx": self.n_rx,
            "n_samples": self.n_samples,
            "sample_rate": self.sample_rate,
            "temperature_c": self.temperature_c,
            "provenance": self.provenance,
            "carrier_hz": self.carrier_hz,
            "representation": self.representation,
            "decimation": self.decimation,
        }

    def save(self, path: str | os.PathLike[str], overwrite: bool = False) -> Path:
        """Write H and its metadata to an ``.npz`` or HDF5 (``.h5``, ``.hdf5``) file, atomically.

        The file is written to a temporary name in the same folder, flushed to disk, then
        renamed over ``path``, so a crash never leaves a half-written calibration. An HDF5
        file holds the dataset ``H`` (uncompressed, with a Fletcher-32 checksum per chunk)
        and the JSON metadata as the root attribute ``metadata``, its SHA-256 beside it as
        ``metadata_sha256``, so a flipped bit in either is an error on load (h5py is
        imported only for it).

        Args:
            path: Destination file; its suffix picks the format (``.h5``/``.hdf5``: HDF5,
                anything else: npz).
            overwrite: Replace an existing file; without it an existing file is kept.

        Returns:
            The path written.

        Raises:
            FileExistsError: If ``path`` exists and ``overwrite`` is False.
        """
        p = Path(path)
        if p.exists() and not overwrite:
            raise FileExistsError(f"{p} exists; pass overwrite=True to replace it")
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        try:
            if p.suffix.lower() in HDF5_SUFFIXES:
                os.close(fd)
                self._write_hdf5(tmp)
            else:
                with os.fdopen(fd, "wb") as fh:
                    np.savez(fh, H=self.H, metadata=np.array(json.dumps(self.metadata())))
                    fh.flush()
                    os.fsync(fh.fileno())
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return p

    def _write_hdf5(self, path: str) -> None:
        h5py = _import_h5py()
        with h5py.File(path, "w") as f:
            text = json.dumps(self.metadata())
            f.attrs["format"] = _FORMAT_NAME
            f.attrs["metadata"] = text
            f.attrs["metadata_sha256"] = _sha256(text)
            chunks = row_chunks(self.H.shape, self.H.dtype.itemsize)
            f.create_dataset("H", data=self.H, chunks=chunks, **CHECKSUM)
        with open(path, "rb+") as fh:
            os.fsync(fh.fileno())

    def retimed(
        self,
        temperature_c: float,
        *,
        speed_of_sound: Callable[[float], float] | None = None,
        emission_time_s: float = 0.0,
    ) -> SensingMatrix:
        """H re-timed for air at ``temperature_c``: every delay scaled by c(T_old) / c(T_new).

        Each channel of each column is resampled (windowed sinc, :mod:`recon.retiming`) on
        a time axis scaled about the emission time, so a pole's echo moves to where the
        warmer or colder air puts it. Amplitudes (absorption changes by ~2% per metre and
        10 C) are left as they are.

        Args:
            temperature_c: The air temperature to re-time for, deg C.
            speed_of_sound: c(T) in m/s; default the dry-air ideal gas
                (:func:`recon.retiming.speed_of_sound_dry`). Pass the simulator's humid-air
                formula (``sonar_env.acoustics.medium.speed_of_sound``) to match its model.
            emission_time_s: Time of the emission in the record (delay zero), seconds.

        Returns:
            A new SensingMatrix with the same representation, shape and provenance, and
            ``temperature_c`` set.

        Raises:
            ValueError: For a baseband H (re-time the raw H, then call :meth:`baseband`),
                or a temperature that is not a finite number.
        """
        if self.representation == "baseband":
            raise ValueError(
                "retimed() needs a raw or analytic H: re-time the raw H, then call baseband()"
            )
        if not np.isfinite(temperature_c):
            raise ValueError(f"temperature_c must be a finite number, got {temperature_c}")
        c = speed_of_sound or speed_of_sound_dry
        scale = c(float(temperature_c)) / c(self.temperature_c)
        origin = float(emission_time_s) * self.sample_rate
        H = retime_channels(self.H, self.n_samples, scale, origin)
        return replace(self, H=H, temperature_c=float(temperature_c))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SensingMatrix:
        """Read a file written by :meth:`save`, checking everything in it.

        Raises:
            FileNotFoundError: If there is no such file.
            ValueError: If the file is truncated or corrupt (a failed checksum, a dataset
                larger than the file stores), of another format version, or its H
                disagrees with its metadata or holds NaN or inf.

        Warns:
            UnchecksummedDataWarning: For an HDF5 file written before H was checksummed.
        """
        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"no sensing-matrix file at {p}")
        with open(p, "rb") as fh:
            magic = fh.read(len(HDF5_SIGNATURE))
        if magic == HDF5_SIGNATURE:
            H, meta_text = _read_hdf5(p)
            return cls._from_contents(p, H, meta_text)
        if not zipfile.is_zipfile(p):  # else np.load would try to read it as a pickle
            raise ValueError(
                f"{p} is not a readable sensing-matrix file (truncated or corrupt: not an npz "
                "archive); re-save it from its source (model, simulation or calibration run)"
            )
        _check_npz_sizes(p)
        try:
            with np.load(p, allow_pickle=False) as z:
                names = set(z.files)
                if names != {"H", "metadata"}:
                    raise ValueError(
                        f"{p} holds entries {sorted(names)}, expected exactly ['H', 'metadata']: "
                        "it was not written by SensingMatrix.save"
                    )
                meta_text = str(z["metadata"][()])
                H = z["H"]
        except (zipfile.BadZipFile, EOFError, OSError, KeyError) as exc:
            raise ValueError(
                f"{p} is not a readable sensing-matrix file (truncated or corrupt: {exc}); "
                "re-save it from its source (model, simulation or calibration run)"
            ) from exc
        return cls._from_contents(p, H, meta_text)

    @classmethod
    def _from_contents(cls, p: Path, H: NDArray, meta_text: str) -> SensingMatrix:
        """Check a file's H against its JSON metadata and build the SensingMatrix."""
        try:
            meta = json.loads(meta_text)
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{p}: metadata is not valid JSON ({exc}); the file is corrupt"
            ) from exc
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT_NAME:
            raise ValueError(f"{p}: metadata does not name the format {_FORMAT_NAME!r}")
        version = meta.get("format_version")
        if version != FORMAT_VERSION:
            raise ValueError(
                f"{p}: format_version {version!r} is not supported (this code reads version "
                f"{FORMAT_VERSION}); re-save it with a matching sonar-env version"
            )
        if list(H.shape) != list(meta.get("shape", [])):
            raise ValueError(
                f"{p}: H has shape {list(H.shape)} but the metadata says {meta.get('shape')}"
            )
        if str(H.dtype) != meta.get("dtype"):
            raise ValueError(
                f"{p}: H has dtype {H.dtype} but the metadata says {meta.get('dtype')}"
            )
        if not np.isfinite(H).all():
            bad = int(np.count_nonzero(~np.isfinite(H)))
            raise ValueError(
                f"{p}: H holds {bad} NaN or inf entries; recalibrate or re-save a clean H"
            )
        try:
            return cls(
                H=H,
                grid=RoiGrid.from_dict(meta["grid"]),
                n_tx=meta["n_tx"],
                n_rx=meta["n_rx"],
                n_samples=meta["n_samples"],
                sample_rate=meta["sample_rate"],
                temperature_c=meta["temperature_c"],
                provenance=meta["provenance"],
                carrier_hz=meta["carrier_hz"],
                representation=meta["representation"],
                decimation=meta["decimation"],
            )
        except KeyError as exc:
            raise ValueError(
                f"{p}: metadata lacks the field {exc}; the file is incomplete"
            ) from exc
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: metadata is inconsistent: {exc}") from exc


def _import_h5py() -> Any:
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover (h5py is a dependency)
        raise ImportError(
            "HDF5 sensing-matrix files need h5py: pip install h5py (or pip install sonar-env)"
        ) from exc
    return h5py


def _read_hdf5(p: Path) -> tuple[NDArray, str]:
    """``(H, metadata JSON)`` of an HDF5 sensing-matrix file, opened read-only."""
    h5py = _import_h5py()
    try:
        with h5py.File(p, "r") as f:
            if "H" not in f:
                calib = f.get("calibration")
                if calib is not None and "column_done" in calib:
                    done = int(np.count_nonzero(calib["column_done"][()]))
                    raise ValueError(
                        f"{p} is an unfinished calibration ({done} of "
                        f"{calib['column_done'].shape[0]} columns measured): finish it with "
                        "`sonar-env calibrate ... --out FILE --resume`"
                    )
                raise ValueError(
                    f"{p} is an HDF5 file without a dataset 'H': it was not written by "
                    "SensingMatrix.save or `sonar-env calibrate`"
                )
            meta_text = f.attrs.get("metadata")
            if meta_text is None:
                raise ValueError(f"{p}: the HDF5 file has no 'metadata' attribute beside H")
            if isinstance(meta_text, bytes):
                meta_text = meta_text.decode()
            digest = f.attrs.get("metadata_sha256")
            if digest is None:
                warnings.warn(
                    f"{p}: the metadata has no checksum (written before sonar-env "
                    "checksummed its HDF5 files); re-save the file",
                    UnchecksummedDataWarning,
                    stacklevel=3,
                )
            elif _text(digest) != _sha256(str(meta_text)):
                raise ValueError(
                    f"{p}: the metadata fails its SHA-256 checksum: the file is corrupt; "
                    "re-save it from its source (model, simulation or calibration run)"
                )
            dset = f["H"]
            if dset.ndim != 2 or dset.dtype.kind not in "fc":
                raise ValueError(
                    f"{p}: H is {dset.ndim}-D {dset.dtype}, expected a 2-D float or complex "
                    "matrix: it was not written by SensingMatrix.save"
                )
            H = read_checked(dset, p, "the sensing matrix H")
    except OSError as exc:
        raise ValueError(
            f"{p} is not a readable sensing-matrix file (truncated or corrupt HDF5: {exc}); "
            "re-save it from its source (model, simulation or calibration run)"
        ) from exc
    return np.asarray(H), str(meta_text)


def _check_npz_sizes(p: Path) -> None:
    """Refuse an npz whose entries inflate far past the file (a deflate bomb)."""
    size = p.stat().st_size
    try:
        with zipfile.ZipFile(p) as z:
            inflated = sum(info.file_size for info in z.infolist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(
            f"{p} is not a readable sensing-matrix file (truncated or corrupt: {exc}); "
            "re-save it from its source (model, simulation or calibration run)"
        ) from exc
    # save() stores entries uncompressed; even a compressed float H shrinks far less.
    if inflated > NPZ_MAX_EXPANSION * size + (1 << 20):
        raise ValueError(
            f"{p}: its entries expand to {inflated:,} bytes from a {size:,}-byte file (more "
            f"than {NPZ_MAX_EXPANSION}x): not a sensing matrix SensingMatrix.save wrote"
        )


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
