"""Checksummed HDF5 datasets, read back only as far as the file really stores them.

Writing: every dataset that holds data gets HDF5's Fletcher-32 filter (:data:`CHECKSUM`),
one checksum per chunk that the library verifies on every read, so a flipped bit is an
error and not another value (issue 24). The filter needs a chunked layout; no compression
is used, so the bytes stay as they are in the file.

Reading: :func:`read_checked` refuses a dataset whose declared size exceeds the bytes the
file stores for it (a 6 KB file must not declare a 2 GB dataset of unallocated chunks, read
back as fill values), and turns a failed checksum into a ``ValueError`` that says so.

h5py is never imported here: the functions take h5py objects (recon stays numpy/scipy).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

#: ``create_dataset`` keywords that add the per-chunk checksum.
CHECKSUM: dict[str, Any] = {"fletcher32": True}
# A chunk of at most this many bytes: whole rows, so a row's bytes stay contiguous.
_CHUNK_BYTES = 4 << 20


class UnchecksummedDataWarning(UserWarning):
    """A file written before datasets carried checksums: a flipped bit there goes unseen."""


def row_chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    """Chunks of whole rows (first axis), at most 4 MiB each, for a dataset of ``shape``.

    Args:
        shape: The dataset's shape (at least one axis, none empty).
        itemsize: Bytes per element.

    Returns:
        The chunk shape.
    """
    row = int(np.prod(shape[1:], dtype=np.int64)) * itemsize
    rows = max(1, min(int(shape[0]), _CHUNK_BYTES // max(row, 1)))
    return (rows, *shape[1:])


def is_checksummed(dataset: Any) -> bool:
    """Whether an h5py dataset carries the Fletcher-32 filter."""
    return bool(dataset.fletcher32)


def check_stored(dataset: Any, path: Path, what: str, error: type[ValueError] = ValueError) -> None:
    """Refuse a dataset whose declared size is more than the file stores for it.

    Args:
        dataset: The h5py dataset.
        path: Its file (for the message).
        what: What the dataset is, in the user's words.
        error: The ``ValueError`` subclass to raise.

    Raises:
        ValueError: (``error``) If the dataset is compressed or its declared bytes are not
            all stored in the file.
    """
    declared = int(dataset.size) * int(dataset.dtype.itemsize)
    stored = int(dataset.id.get_storage_size())
    if dataset.compression is not None:
        raise error(
            f"{path}: {what} is stored compressed ({dataset.compression}), which sonar-env "
            "never writes: re-save the file with sonar-env"
        )
    if declared > stored:
        raise error(
            f"{path}: {what} declares {tuple(dataset.shape)} {dataset.dtype} "
            f"({declared:,} bytes) but the file stores {stored:,} bytes of it: the file is "
            "truncated or crafted; re-save it from its source"
        )


def read_checked(
    dataset: Any,
    path: Path,
    what: str,
    error: type[ValueError] = ValueError,
    selection: Any = (),
) -> np.ndarray:
    """Read an h5py dataset after :func:`check_stored`, verifying its checksum.

    A dataset without the checksum (a file written before it) is read with an
    :class:`UnchecksummedDataWarning`.

    Args:
        dataset: The h5py dataset.
        path: Its file (for the messages).
        what: What the dataset is, in the user's words.
        error: The ``ValueError`` subclass to raise.
        selection: What to read (default: all of it).

    Returns:
        The data.

    Raises:
        ValueError: (``error``) If the declared size is not stored, or a checksum fails.
    """
    check_stored(dataset, path, what, error)
    if not is_checksummed(dataset):
        warnings.warn(
            f"{path}: {what} has no checksum (written before sonar-env checksummed its "
            "HDF5 data): a flipped bit in it cannot be detected; re-save the file",
            UnchecksummedDataWarning,
            stacklevel=3,
        )
    try:
        return np.asarray(dataset[selection])
    except OSError as exc:
        raise error(
            f"{path}: {what} fails its Fletcher-32 checksum or cannot be read ({exc}): the "
            "file is corrupt; re-save it from its source"
        ) from exc
