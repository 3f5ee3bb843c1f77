"""Raw capture -> solver input in one precomputed step: background, transform, gate, cast.

``SensingMatrix.transform(raw - background)[rows].astype(dtype)`` is what a sensor feeds
its solver every step. Done literally it is five passes and five temporaries over the whole
capture, most of which the gate then throws away. For a baseband H the gate selects whole
blocks of ``decimation`` raw samples (one output row is one block), so the raw samples that
feed the kept rows are known in advance: :class:`GatedTransform` gathers only those,
subtracts their background and folds them with one small matmul (or takes them already
picked, from a backend's ``acquire_samples``). Every output element is computed by the same
operations in the same order as the literal chain, so the results are bit-identical to it
(the tests check this).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from recon.analytic import analytic_signal
from recon.baseband import _polyphase, baseband_unchecked


class GatedTransform:
    """``transform(raw - background)[rows].astype(dtype)`` for one H, precomputed.

    Build it with :meth:`recon.SensingMatrix.gated_transform`.

    Args:
        representation: H's representation ("raw", "analytic" or "baseband").
        raw_length: Samples of one raw capture (all channels).
        n_samples: Raw samples per channel.
        sample_rate: Raw sample rate, Hz.
        carrier_hz: Demodulation frequency of a baseband H, Hz (None otherwise).
        decimation: Decimation of a baseband H (1 otherwise).
        rows: Boolean mask over H's rows of the rows to keep, or None for all of them.
        background: Raw capture (``raw_length``,) subtracted first, or None.
        dtype: The output dtype (the solver's), or None to keep the transform's own.

    Raises:
        ValueError: If ``rows`` or ``background`` do not match H.
    """

    def __init__(
        self,
        representation: str,
        raw_length: int,
        n_samples: int,
        sample_rate: float,
        carrier_hz: float | None,
        decimation: int,
        rows: NDArray[np.bool_] | None = None,
        background: NDArray | None = None,
        dtype: Any = None,
    ) -> None:
        self.representation = representation
        self.raw_length = raw_length
        self.n_samples = n_samples
        self.sample_rate = sample_rate
        self.carrier_hz = carrier_hz
        self.decimation = decimation
        self.dtype = None if dtype is None else np.dtype(dtype)
        self._to_complex64 = self.dtype == np.complex64
        m = raw_length // decimation
        self.rows = None if rows is None else np.asarray(rows, dtype=bool)
        if self.rows is not None and self.rows.shape != (m,):
            raise ValueError(f"rows must be a boolean mask of H's {m} rows, got {self.rows.shape}")
        self.background = None if background is None else np.asarray(background).reshape(-1)
        if self.background is not None and self.background.shape != (raw_length,):
            raise ValueError(
                f"background must hold one raw capture ({raw_length} samples), "
                f"got {self.background.shape}"
            )
        # What __call__ reads of a capture: the kept rows' blocks of D raw samples (a raw H
        # has D = 1); None when every row is kept.
        self._blocks: NDArray[np.intp] | None = None
        self._taps: NDArray[np.float64] | None = None
        self._phase: NDArray[np.complex128] | None = None
        self._bg: NDArray | None = None
        self._bg_rows = slice(0, 0)
        self._bg_dtype = None if self.background is None else self.background.dtype
        self._samples: NDArray[np.intp] | None = None
        if representation == "analytic":
            return  # the Hilbert transform mixes a whole channel: nothing to gate early
        d = decimation  # 1 for a raw H: one row is one sample
        if self.rows is not None:
            self._blocks = np.flatnonzero(self.rows)
            self._samples = (self._blocks[:, None] * d + np.arange(d)).reshape(-1)
            self._samples.setflags(write=False)
        if representation == "baseband":
            assert carrier_hz is not None  # a baseband SensingMatrix always has one
            self._taps, _, phase = _polyphase(n_samples, sample_rate, carrier_hz, d)
            if phase is not None:
                block = np.arange(m) if self._blocks is None else self._blocks
                self._phase = phase[block % (n_samples // d)]
        if self.background is not None:
            bg = self.background.reshape(m, d)
            if self._blocks is not None:
                bg = bg[self._blocks]
            # x - (+0.0) is x bit for bit (even for -0.0, inf and NaN), so only the block
            # rows between the first and last background sample that is not +0.0 need the
            # subtraction; the simulator's crosstalk ends before the ROI's gate, leaving none.
            live = np.flatnonzero(((bg != 0) | np.signbit(bg)).any(axis=1))
            if live.size:
                self._bg_rows = slice(int(live[0]), int(live[-1]) + 1)
                self._bg = np.ascontiguousarray(bg[self._bg_rows])

    @property
    def samples(self) -> NDArray[np.intp] | None:
        """Flat indices of the raw samples a capture is read at, or None for all of them.

        A backend that can deliver just these (``acquire_samples``) saves producing the
        rest; :meth:`from_samples` then takes them in this order.
        """
        return self._samples

    def from_samples(self, x: NDArray) -> NDArray:
        """The solver's input from ``raw[self.samples]`` alone (bit-identical to ``self(raw)``).

        Args:
            x: The gated samples of one capture, shape ``(len(samples),)``, or of a batch of
                captures, ``(B, len(samples))`` (the result is then ``(B, rows)``).

        Raises:
            ValueError: If there is no gate to read by (``samples`` is None) or ``x`` does
                not hold one value per sample.
        """
        if self._samples is None:
            raise ValueError("this transform reads whole captures: call it with the capture")
        a = x if isinstance(x, np.ndarray) else np.asarray(x)
        if a.ndim not in (1, 2) or a.shape[-1:] != self._samples.shape:
            raise ValueError(
                f"expected the {self._samples.size} gated samples of one capture, or a batch "
                f"(B, {self._samples.size}), got shape {a.shape}"
            )
        if a.dtype.kind == "c":
            raise ValueError("raw samples are real ADC counts, got a complex array")
        return self._fold(a.reshape(*a.shape[:-1], -1, self.decimation), borrowed=True)

    def __call__(self, raw: NDArray) -> NDArray:
        """Transform one raw capture (``raw_length``,) into the solver's input.

        Raises:
            ValueError: If ``raw`` is not one capture of ``raw_length`` samples.
        """
        a = raw if isinstance(raw, np.ndarray) else np.asarray(raw)
        if a.shape != (self.raw_length,):
            raise ValueError(f"a raw capture must have shape ({self.raw_length},), got {a.shape}")
        if self.representation == "analytic" or a.dtype.kind == "c":
            return self._literal(a)
        blocks = a.reshape(-1, self.decimation)
        if self._blocks is None:
            return self._fold(blocks, borrowed=True)
        # take() on whole blocks copies D samples per index: faster than a flat gather.
        return self._fold(blocks.take(self._blocks, axis=0), borrowed=False)

    def _fold(self, x: NDArray, borrowed: bool) -> NDArray:
        """Subtract the background, fold the blocks ``x`` ([B,] rows, D) and cast.

        ``borrowed``: ``x`` is (a view of) the caller's array and must not be written to.
        """
        lead = x.shape[:-2]  # () for one capture, (B,) for a batch
        if self.background is not None and (self._bg is not None or x.dtype != self._bg_dtype):
            # raw - background has the promoted dtype even where the background is zero.
            want = np.result_type(x.dtype, self._bg_dtype)
            if borrowed or x.dtype != want:
                x = x.astype(want)  # our own copy: never write into the caller's capture
            if self._bg is not None:
                x[..., self._bg_rows, :] -= self._bg
        if self._taps is None:  # raw H: gathering was the whole transform
            g = x.reshape(*lead, -1)
            return g if self.dtype is None else g.astype(self.dtype)
        out = x @ self._taps  # ([B,] rows, 2): (re, im) pairs
        if self._phase is None:
            if self._to_complex64:
                # Round each component to float32: what complex128 -> complex64 does.
                return out.astype(np.float32).view(np.complex64).reshape(*lead, -1)
            g = out.view(np.complex128).reshape(*lead, -1)
        else:
            g = out.view(np.complex128).reshape(*lead, -1) * self._phase
        return g if self.dtype is None else g.astype(self.dtype)

    def _literal(self, a: NDArray) -> NDArray:
        """The chain as written: subtract, transform everything, gate, cast."""
        x = a if self.background is None else a - self.background
        if self.representation == "analytic":
            g = analytic_signal(x, self.n_samples)
        elif self.representation == "baseband":
            assert self.carrier_hz is not None
            g = baseband_unchecked(
                x, self.n_samples, self.sample_rate, self.carrier_hz, self.decimation, -1
            )
        else:
            g = x
        if self.rows is not None:
            g = g[self.rows]
        return g if self.dtype is None else g.astype(self.dtype)
