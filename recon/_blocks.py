"""The correlation Hn^H g by column blocks that skip H's all-zero rows.

A modelled sonar H is band-limited in time: a cell's echo lasts a few baseband samples, so
its column is non-zero on about 16 rows per channel, roughly a third of a range-gated H.
The dense product still reads every entry, and at 1.8 MB (the default ROI's H in
complex64) that read is no longer the product's own cost alone: it pushes the rest of an
env step out of a 2 MB L2, which then runs from slower caches. Measured on the env step,
the dense correlation cost about 210 us of a 500 us step, of which the product itself was
70 us.

:class:`ColumnBlocks` sorts the columns by their first non-zero row, cuts them into a few
contiguous blocks and keeps, per block, only the rows on which one of its columns is
non-zero. The product then reads about 46% of H's entries for the default ROI, in one small
matrix product per block. Skipped entries are exact zeros, so only the order of the sums
changes: the result equals the dense product to rounding, not bit for bit. An H with no
such structure (a measured one, say) keeps the dense product, bit for bit.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

#: Blocks are worth having only when they skip at least this fraction of H's entries.
MIN_SAVING = 0.2
#: What one more block costs (a gather and a matrix product call), as a fraction of H's
#: entries: a block must skip more than this to be added.
BLOCK_COST = 0.01
#: Most blocks considered.
MAX_BLOCKS = 16
#: Above this many columns the partition is not searched (its cost grows as columns^2).
MAX_COLUMNS = 2048


class ColumnBlocks:
    """``Hc @ g`` (``Hc`` = Hn^H, (n, m)) that reads only each column block's non-zero rows.

    Args:
        Hc: The conjugated, transposed, normalised sensing matrix (n, m).

    Attributes:
        blocks: Per block, ``(start, stop, rows, Hb)``: the block is columns
            ``order[start:stop]`` and ``Hb = Hc[order[start:stop]][:, rows]``; empty when
            the dense product is kept.
        fraction: The fraction of ``Hc``'s entries the blocked product reads (1.0: dense).
    """

    def __init__(self, Hc: NDArray) -> None:
        self.Hc = Hc
        n, m = Hc.shape
        self.blocks: list[tuple[int, int, NDArray[np.intp] | slice, NDArray]] = []
        self.fraction = 1.0
        self._order: NDArray[np.intp] | None = None
        self._inverse: NDArray[np.intp] | None = None
        nonzero = Hc != 0
        if n < 2 or n > MAX_COLUMNS or nonzero.mean() > 1.0 - MIN_SAVING:
            return
        order = np.argsort(nonzero.argmax(axis=1), kind="stable")
        cuts, cost = _partition(nonzero[order])
        if cost > (1.0 - MIN_SAVING) * n * m:
            return
        for start, stop in itertools.pairwise(cuts):
            rows = np.flatnonzero(nonzero[order[start:stop]].any(axis=0))
            # A contiguous run of rows is a view of g, not a gather.
            contiguous = rows[-1] - rows[0] + 1 == rows.size
            index: NDArray[np.intp] | slice = (
                slice(int(rows[0]), int(rows[-1]) + 1) if contiguous else rows
            )
            block = np.ascontiguousarray(Hc[order[start:stop]][:, rows])
            self.blocks.append((start, stop, index, block))
        self.fraction = sum(b[3].size for b in self.blocks) / (n * m)
        self._order = order
        self._inverse = np.argsort(order)

    def __call__(self, g: NDArray) -> NDArray:
        """``Hc @ g`` for one signal (m,)."""
        if self._inverse is None:
            return self.Hc @ g
        out = np.empty(self.Hc.shape[0], np.result_type(self.Hc.dtype, g.dtype))
        for start, stop, rows, block in self.blocks:
            # np.dot: less dispatch than the matmul gufunc, and out is a contiguous slice.
            np.dot(block, g[rows], out=out[start:stop])
        return out.take(self._inverse)

    def batch(self, A: NDArray) -> NDArray:
        """``A @ Hc.T`` for a batch of signals as rows, (B, m) -> (B, n)."""
        if self._inverse is None:
            return A @ self.Hc.T
        out = np.empty((A.shape[0], self.Hc.shape[0]), np.result_type(self.Hc.dtype, A.dtype))
        for start, stop, rows, block in self.blocks:
            np.matmul(A[:, rows], block.T, out=out[:, start:stop])
        return out.take(self._inverse, axis=1)


def _partition(nonzero: NDArray[np.bool_]) -> tuple[list[int], float]:
    """Cut the (sorted) columns into contiguous blocks: the cuts and entries read.

    Minimises entries read plus ``BLOCK_COST`` of H per block, by dynamic programming over
    the cut points. ``nonzero`` is (n, m): column j of H is row j here.
    """
    n, m = nonzero.shape
    # first[i, r]: the first column >= i that is non-zero in row r (n if none), so a block
    # i..j-1 reads row r when first[i, r] < j.
    first = np.full((n + 1, m), n, dtype=np.intp)
    for i in range(n - 1, -1, -1):
        first[i] = np.where(nonzero[i], i, first[i + 1])
    # read[i, j]: entries the block of columns i..j-1 reads (j > i).
    read = np.full((n + 1, n + 1), np.inf)
    span = np.arange(n + 1)
    for i in range(n):
        rows_by_j = np.bincount(first[i], minlength=n + 1)[:n].cumsum()  # rows read, j = k + 1
        read[i, i + 1 :] = (span[i + 1 :] - i) * rows_by_j[i:]
    cost_per_block = BLOCK_COST * n * m
    best = np.full((MAX_BLOCKS + 1, n + 1), np.inf)
    best[0, 0] = 0.0
    back = np.zeros((MAX_BLOCKS + 1, n + 1), dtype=np.intp)
    for k in range(1, MAX_BLOCKS + 1):
        totals = best[k - 1][:, None] + read  # (from i, to j)
        back[k] = totals.argmin(axis=0)
        best[k] = totals[back[k], span]
    scores = best[1:, n] + cost_per_block * np.arange(1, MAX_BLOCKS + 1)
    k = int(scores.argmin()) + 1
    cuts = [n]
    for level in range(k, 0, -1):
        cuts.append(int(back[level, cuts[-1]]))
    return cuts[::-1], float(best[k, n])
