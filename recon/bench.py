"""``sonar-env bench recon``: OMP-C throughput against a textbook baseline.

The test data are built here (recon never imports the simulator): each column of a raw H
is, for each of the 16 tx/rx channels of a 4-transducer bar (5 cm pitch), a 50 kHz
16-cycle Hann tone burst delayed by the round trip to one cell's centre, with spherical
spreading, at 200 kHz and 1024 samples per channel. Signals g are sums of 1-3 columns
plus noise. Headline keys time the pipeline the project uses: raw real echoes ->
``to_baseband`` (D = 8) -> Batch-OMP, the conversion inside the timed region.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recon._textbook import textbook_omp
from recon.analytic import analytic_signal
from recon.baseband import to_baseband
from recon.grid import RoiGrid
from recon.omp import OMPSolver
from recon.sensing import SensingMatrix

SAMPLE_RATE = 200_000.0
CARRIER = 50_000.0
N_SAMPLES = 1024
SOUND_SPEED = 343.2
CYCLES = 16
BATCH = 256
DECIMATION = 8
MAX_ATOMS = 10
NOVELTY = 0.1


def synthetic_raw_h(grid: RoiGrid) -> SensingMatrix:
    """A model raw H for a 4-transducer bar (5 cm pitch) looking at ``grid``."""
    bar_y = (np.arange(4) - 1.5) * 0.05
    cells = grid.centers
    t = np.arange(N_SAMPLES) / SAMPLE_RATE
    burst_len = CYCLES / CARRIER
    H = np.zeros((4, 4, N_SAMPLES, grid.n_cells))
    dist = np.hypot(cells[None, :, 0], cells[None, :, 1] - bar_y[:, None])  # (4, n)
    for tx in range(4):
        for rx in range(4):
            delay = (dist[tx] + dist[rx]) / SOUND_SPEED
            tau = t[:, None] - delay[None, :]
            inside = (tau >= 0) & (tau < burst_len)
            env = np.where(inside, np.sin(np.pi * tau / burst_len) ** 2, 0.0)
            H[tx, rx] = env * np.sin(2 * np.pi * CARRIER * tau) / (dist[tx] * dist[rx])
    return SensingMatrix(
        H.reshape(-1, grid.n_cells),
        grid,
        sample_rate=SAMPLE_RATE,
        carrier_hz=CARRIER,
        provenance="model",
    )


def sparse_signals(
    H: NDArray, count: int, rng: np.random.Generator, noise: float = 0.02
) -> tuple[NDArray, list[NDArray]]:
    """Raw signals (count, m) each the sum of 1-3 random columns plus white noise."""
    m, n = H.shape
    out = np.empty((count, m))
    truths = []
    scale = float(np.abs(H).max())
    for i in range(count):
        cells = np.sort(rng.choice(n, rng.integers(1, 4), replace=False))
        out[i] = H[:, cells] @ rng.uniform(0.5, 1.0, cells.size)
        out[i] += noise * scale * rng.standard_normal(m)
        truths.append(cells)
    return out, truths


def _rate(fn: Callable[[], Any], items: int, min_time: float) -> float:
    """Items per second of ``fn`` run repeatedly for at least ``min_time`` seconds."""
    calls, start = 0, time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time:
            return calls * items / elapsed


def interleaved_rates(
    jobs: dict[str, tuple[Callable[[], Any], int, bool]], repeats: int, min_time: float
) -> dict[str, float]:
    """Best-of-``repeats`` throughput of every job, the jobs taking turns within a repeat.

    Taking turns means a neighbour's load burst hits ours and the baseline alike, so the
    ratios stay fair on a shared machine.

    Args:
        jobs: name -> (function, items per call, run with one BLAS thread).
        repeats: Rounds; each job's best round is kept.
        min_time: Seconds per job per round.

    Returns:
        name -> items per second.
    """
    best = dict.fromkeys(jobs, 0.0)
    for fn, _, one_thread in jobs.values():  # warm caches and lazy factorisations
        with _one_blas_thread() if one_thread else nullcontext():
            fn()
    for _ in range(repeats):
        for name, (fn, items, one_thread) in jobs.items():
            with _one_blas_thread() if one_thread else nullcontext():
                best[name] = max(best[name], _rate(fn, items, min_time))
    return best


def _cycle(raw: NDArray) -> Callable[[], NDArray]:
    state = {"i": 0}

    def next_signal() -> NDArray:
        state["i"] = (state["i"] + 1) % raw.shape[0]
        return raw[state["i"]]

    return next_signal


def bench_grid(
    grid: RoiGrid, repeats: int, min_time: float, rng: np.random.Generator
) -> dict[str, Any]:
    """All throughput numbers and the agreement checks for one grid."""
    raw_h = synthetic_raw_h(grid)
    analytic_h = raw_h.analytic()
    base_h = raw_h.baseband(DECIMATION)
    raw, _ = sparse_signals(raw_h.H, 64, rng)
    batch = np.ascontiguousarray(np.resize(raw, (BATCH, raw.shape[1])))  # (B, m) env layout
    full = OMPSolver(analytic_h, MAX_ATOMS, NOVELTY)
    base = OMPSolver(base_h, MAX_ATOMS, NOVELTY)
    nxt = _cycle(raw)
    out: dict[str, Any] = {
        "n_cells": grid.n_cells,
        "m_fullrate": analytic_h.shape[0],
        "m_baseband": base_h.shape[0],
    }

    Ha, Hb = analytic_h.H, base_h.H

    def batched() -> object:
        return base.solve(to_baseband(batch, N_SAMPLES, SAMPLE_RATE, CARRIER, DECIMATION).T)

    def textbook_baseband() -> object:
        g = to_baseband(nxt(), N_SAMPLES, SAMPLE_RATE, CARRIER, DECIMATION)
        return textbook_omp(Hb, g, MAX_ATOMS, NOVELTY)

    # Single-signal jobs, ours and the baseline's alike, run with one BLAS thread.
    rates = interleaved_rates(
        {
            "single_baseband": (lambda: base.solve(nxt()), 1, True),
            "textbook_fullrate": (
                lambda: textbook_omp(Ha, analytic_signal(nxt(), N_SAMPLES), MAX_ATOMS, NOVELTY),
                1,
                True,
            ),
            "batched_baseband_blas_default": (batched, BATCH, False),
            "batched_baseband_blas1": (batched, BATCH, True),
            "single_fullrate": (lambda: full.solve(nxt()), 1, True),
            "batched_fullrate": (
                lambda: full.solve(analytic_signal(batch, N_SAMPLES).T),
                BATCH,
                False,
            ),
            "textbook_baseband": (textbook_baseband, 1, True),
        },
        repeats,
        min_time,
    )
    out.update(rates)
    # The thread count is a deployment choice: report both, headline the better one.
    out["batched_baseband"] = max(
        rates["batched_baseband_blas_default"], rates["batched_baseband_blas1"]
    )

    # Maps unchanged by baseband; batched == single; Batch-OMP == textbook.
    check_raw, check_truth = sparse_signals(raw_h.H, 200, rng)
    rec_full = full.solve(check_raw.T)
    rec_base = base.solve(check_raw.T)
    same = [np.array_equal(a, b) for a, b in zip(rec_full.support, rec_base.support, strict=True)]
    hits = [np.array_equal(s, t) for s, t in zip(rec_base.support, check_truth, strict=True)]
    singles = np.stack([base.solve(check_raw[i]).coef for i in range(20)], axis=1)
    tb = [
        textbook_omp(Hb, base_h.transform(check_raw[i]), MAX_ATOMS, NOVELTY)[1] for i in range(20)
    ]
    out["baseband_support_agreement"] = float(np.mean(same))
    out["baseband_exact_support_rate"] = float(np.mean(hits))
    out["batched_vs_single_max_abs_diff"] = float(np.abs(singles - rec_base.coef[:, :20]).max())
    out["textbook_support_agreement"] = float(
        np.mean([np.array_equal(a, b) for a, b in zip(tb, rec_base.support[:20], strict=True)])
    )
    return out


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Limit BLAS to one thread (a no-op without threadpoolctl).

    OpenBLAS threading an (n x m) gemv for one signal costs far more than it gains on a
    small machine, and one-signal-per-step callers run like this.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(1):
        yield


def _threadpools() -> Any:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "threadpoolctl not installed"
    return [
        {k: d.get(k) for k in ("user_api", "internal_api", "num_threads", "version")}
        for d in threadpool_info()
    ]


DESCRIPTIONS = {
    "omp_c_single_per_s": "HEADLINE, paper grid: one raw real capture -> to_baseband (D=8) -> "
    "Batch-OMP (OMPSolver.solve), reconstructions per second",
    "omp_c_batched_per_s": "HEADLINE, paper grid: a raw (B, m) batch -> to_baseband -> batched "
    "Batch-OMP vectorised over B, reconstructions per second",
    "textbook_omp_c_single_per_s": "BASELINE, paper grid: raw capture -> analytic_signal (full "
    "rate, the paper's complex model) -> textbook OMP (normalise, correlate, lstsq per iteration)",
    "*_fullrate": "same, but the full-rate analytic model (m = 16 x 1024); the conversion "
    "(analytic_signal) is inside the timed region",
    "*_baseband": "same, the baseband model (m = 16 x 128)",
    "textbook_omp_c_single_per_s_baseband": "textbook OMP on the baseband model (same "
    "representation as the headline: isolates the algorithmic speed-up)",
    "*_large": "the same on a 20 x 20 ROI (n = 400)",
    "threads": "single-signal measurements (ours and the textbook's) run with BLAS limited "
    "to 1 thread (threadpoolctl); batched ones with the default thread pools listed below, "
    "except *_blas1 (1 thread); the headline batched key is the better of the two, because "
    "a threaded OpenBLAS collapses (10-40x) when a neighbour steals a core of a 2-core VM",
    "speedup_vs_textbook": "headline single / textbook baseline (full rate, the paper's pipeline)",
    "speedup_vs_textbook_same_representation": "headline single / textbook on baseband",
    "baseband_support_agreement": "fraction of 200 sparse signals whose OMP-C support is identical "
    "from full-rate analytic and from baseband",
}


def run_benchmark(repeats: int = 5, min_time: float = 0.5) -> dict[str, Any]:
    """Run every measurement and return the JSON-ready report."""
    rng = np.random.default_rng(2020)
    report: dict[str, Any] = {
        "B": BATCH,
        "decimation": DECIMATION,
        "max_atoms": MAX_ATOMS,
        "novelty": NOVELTY,
        "repeats": repeats,
        "min_seconds_per_measurement": min_time,
        "numpy_version": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "threadpools": _threadpools(),
        "descriptions": DESCRIPTIONS,
    }
    for suffix, grid in (("", RoiGrid.paper()), ("_large", RoiGrid(20, 20, 0.02, (0.55, 0.0)))):
        r = bench_grid(grid, repeats, min_time, rng)
        report[f"n_cells{suffix}"] = r["n_cells"]
        report[f"m_fullrate{suffix}"] = r["m_fullrate"]
        report[f"m_baseband{suffix}"] = r["m_baseband"]
        report[f"m{suffix}"] = r["m_baseband"]
        report[f"omp_c_single_per_s{suffix}"] = r["single_baseband"]
        report[f"omp_c_batched_per_s{suffix}"] = r["batched_baseband"]
        report[f"omp_c_single_per_s_baseband{suffix}"] = r["single_baseband"]
        report[f"omp_c_batched_per_s_baseband{suffix}"] = r["batched_baseband"]
        report[f"omp_c_batched_per_s_baseband_blas1{suffix}"] = r["batched_baseband_blas1"]
        report[f"omp_c_batched_per_s_baseband_blas_default{suffix}"] = r[
            "batched_baseband_blas_default"
        ]
        report[f"omp_c_single_per_s_fullrate{suffix}"] = r["single_fullrate"]
        report[f"omp_c_batched_per_s_fullrate{suffix}"] = r["batched_fullrate"]
        report[f"textbook_omp_c_single_per_s{suffix}"] = r["textbook_fullrate"]
        report[f"textbook_omp_c_single_per_s_fullrate{suffix}"] = r["textbook_fullrate"]
        report[f"textbook_omp_c_single_per_s_baseband{suffix}"] = r["textbook_baseband"]
        report[f"speedup_vs_textbook{suffix}"] = r["single_baseband"] / r["textbook_fullrate"]
        report[f"speedup_vs_textbook_same_representation{suffix}"] = (
            r["single_baseband"] / r["textbook_baseband"]
        )
        report[f"speedup_fullrate_vs_textbook_fullrate{suffix}"] = (
            r["single_fullrate"] / r["textbook_fullrate"]
        )
        for key in (
            "baseband_support_agreement",
            "baseband_exact_support_rate",
            "batched_vs_single_max_abs_diff",
            "textbook_support_agreement",
        ):
            report[f"{key}{suffix}"] = r[key]
    return report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the benchmark's options to its subcommand parser."""
    parser.add_argument(
        "--json", type=Path, required=True, metavar="PATH", help="write results here (required)"
    )
    # Best of 5 rather than 3: on a shared 2-core machine a neighbour's burst can slow a
    # threaded BLAS call tenfold, and the best repeat is the one that measures our code.
    parser.add_argument("--repeats", type=int, default=5, help="best-of-N repeats (default: 5)")
    parser.add_argument(
        "--min-time",
        type=float,
        default=0.5,
        help="seconds per repeat of each measurement (default: 0.5)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, write the JSON and print the headline numbers."""
    if args.repeats < 1 or args.min_time <= 0:
        raise SystemExit("--repeats must be >= 1 and --min-time > 0")
    report = run_benchmark(args.repeats, args.min_time)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    for suffix in ("", "_large"):
        r = {k.removesuffix(suffix): v for k, v in report.items() if k.endswith(suffix)}
        print(
            f"n={r['n_cells']}: OMP-C single {r['omp_c_single_per_s']:.0f}/s, "
            f"batched {r['omp_c_batched_per_s']:.0f}/s, textbook "
            f"{r['textbook_omp_c_single_per_s']:.0f}/s ({r['speedup_vs_textbook']:.0f}x; same "
            f"representation {r['speedup_vs_textbook_same_representation']:.0f}x), full-rate "
            f"single {r['omp_c_single_per_s_fullrate']:.0f}/s batched "
            f"{r['omp_c_batched_per_s_fullrate']:.0f}/s, baseband support agreement "
            f"{r['baseband_support_agreement']:.3f}"
        )
    print(f"wrote {args.json}")
    return 0
