"""The correlation Hn^H g by column blocks that skip H's all-zero rows.

A modelled sonar H is band-limited in time: a cell's echo lasts a few baseband samples, so
its column is non-zero on about 16 rows per channel, roughly a third of a range-gated H.
The dense product still reads every entry, and at 1.8 MB (the default ROI's H in
complex64) that read is no longer the product's own cost alone: it pushes the rest of an
env step out of a 2 MB L2, which then runs from slower caches. Measured on the env step,
the dense correlation cost about 210 us of a 500 us step, of which the product itself was
70 us.

:class:`ColumnBlocks` sorts the columns by their first non-zero row, cuts them into
equal-width blocks and keeps, per block, only the rows on which one of its columns is
non-zero. For the default ROI the stacked blocks hold about half of H's entries, and the
product is one stacked matmul. Skipped entries are exact zeros, so only the order of the
sums changes: the result equals the dense product to rounding, not bit for bit. An H with
no such structure (a measured one, say) keeps the dense product, bit for bit.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

#: Blocks are worth having only when they skip at least this fraction of H's entries.
MIN_SAVING = 0.2
#: What one more block costs (one more small product inside the one stacked matmul), as a
#: fraction of H's entries: a block must save more than this to be added.
BLOCK_COST = 0.005
#: Most blocks considered.
MAX_BLOCKS = 32


class ColumnBlocks:
    """``Hc @ g`` (``Hc`` = Hn^H, (n, m)) that reads only each column block's non-zero rows.

    The columns, sorted by their first non-zero row, are cut into ``k`` blocks of equal
    width; block ``b`` keeps the rows on which one of its columns is non-zero, padded with
    zeros to the widest block's count, so that all blocks stack into one (k, C, R) array
    and the product is one stacked matmul: a gather, the matmul and a take, whatever k is.

    Args:
        Hc: The conjugated, transposed, normalised sensing matrix (n, m).

    Attributes:
        blocks: The stacked blocks (k, C, R), or None when the dense product is kept.
        rows: Per block, the rows of ``g`` it reads (k, R); padding reads row 0 against a
            zero of ``blocks``, which adds an exact zero for a finite ``g``.
        slots: Where column j's result lies in the flattened (k * C) product.
        fraction: The fraction of ``Hc``'s entries the stacked blocks hold (1.0: dense).
    """

    def __init__(self, Hc: NDArray) -> None:
        self.Hc = Hc
        n, m = Hc.shape
        self.blocks: NDArray | None = None
        self.rows = np.zeros((0, 0), dtype=np.intp)
        self.slots = np.zeros(0, dtype=np.intp)
        self.fraction = 1.0
        nonzero = Hc != 0
        if n < 2 or nonzero.mean() > 1.0 - MIN_SAVING:
            return
        order = np.argsort(nonzero.argmax(axis=1), kind="stable")
        k, cuts, rows = _partition(nonzero[order])
        width, depth = max(np.diff(cuts)), max(r.size for r in rows)
        if k * width * depth > (1.0 - MIN_SAVING) * n * m:
            return
        blocks = np.zeros((k, width, depth), dtype=Hc.dtype)
        self.rows = np.zeros((k, depth), dtype=np.intp)
        self.slots = np.empty(n, dtype=np.intp)
        for b, (lo, hi) in enumerate(itertools.pairwise(cuts)):
            cols, r = order[lo:hi], rows[b]
            blocks[b, : hi - lo, : r.size] = Hc[np.ix_(cols, r)]
            self.rows[b, : r.size] = r
            self.slots[cols] = b * width + np.arange(hi - lo)
        self.blocks = blocks
        self.fraction = blocks.size / (n * m)

    def __call__(self, g: NDArray) -> NDArray:
        """``Hc @ g`` for one finite signal (m,)."""
        if self.blocks is None:
            return self.Hc @ g
        return np.matmul(self.blocks, g[self.rows][..., None]).reshape(-1).take(self.slots)

    def batch(self, A: NDArray) -> NDArray:
        """``A @ Hc.T`` for a batch of finite signals as rows, (B, m) -> (B, n)."""
        if self.blocks is None:
            return A @ self.Hc.T
        # (k, B, R) @ (k, R, C) -> (k, B, C), then columns back in H's order.
        out = np.matmul(A[:, self.rows].transpose(1, 0, 2), self.blocks.transpose(0, 2, 1))
        return out.transpose(1, 0, 2).reshape(A.shape[0], -1).take(self.slots, axis=1)


def _partition(nonzero: NDArray[np.bool_]) -> tuple[int, list[int], list[NDArray[np.intp]]]:
    """Cut the sorted columns (rows of ``nonzero``, (n, m)) into k equal-width blocks.

    Returns ``k``, the cut points and each block's rows; ``k`` minimises the stacked
    blocks' size plus ``BLOCK_COST`` of H per block.
    """
    n, m = nonzero.shape
    best: tuple[float, int, list[int], list[NDArray[np.intp]]] | None = None
    for k in range(1, min(MAX_BLOCKS, n) + 1):
        cuts = [round(b * n / k) for b in range(k + 1)]
        rows = [np.flatnonzero(nonzero[lo:hi].any(axis=0)) for lo, hi in itertools.pairwise(cuts)]
        size = k * max(np.diff(cuts)) * max(r.size for r in rows)
        score = size + BLOCK_COST * n * m * k
        if best is None or score < best[0]:
            best = (score, k, cuts, rows)
    assert best is not None  # n >= 2: k = 1 was tried
    return best[1], best[2], best[3]
