"""Figures of the paper's experiment (Figs. 4, 6, 7-12, 13-15, 17-19), as PNG files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sonar_env.experiments.paper_table import ALGORITHMS, SETS

#: Configuration shown per set in the reconstruction figures (the paper's Figs. 7-9 show a
#: pole at 60 cm, the centre plus position 1, and a three-pole case): index into the set.
EXAMPLES = {"one": 12, "two": 0, "three": 3}
_TITLES = {"one": "one obstacle", "two": "two obstacles", "three": "three obstacles"}


def write_figures(report: dict[str, Any], extras: dict[str, Any], folder: Path) -> list[str]:
    """Write every figure into ``folder``; return the file names.

    Args:
        report: The JSON report of :func:`sonar_env.experiments.paper.run_experiment`.
        extras: Its arrays (experiment, draws, scored images).
        folder: Output folder, created if needed.

    Returns:
        The PNG file names written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    exp, scored = extras["experiment"], extras["scored"]
    written: list[str] = []

    def save(fig: Any, name: str) -> None:
        fig.savefig(folder / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(name)

    # Fig. 4: H for transmitter S1, the 300 samples around the ROI's echoes, every cell.
    H = exp.H.H.reshape(exp.H.n_tx, exp.H.n_rx, exp.H.n_samples, -1)
    c = exp.setup.medium.speed_of_sound
    start = int(2 * (exp.grid.center[0] - 0.1) / c * exp.H.sample_rate)
    window = H[0, 0, start : start + 300, :]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    lim = np.abs(window).max()
    im = ax.imshow(
        window,
        aspect="auto",
        cmap="RdBu_r",
        vmin=-lim,
        vmax=lim,
        extent=(-0.5, window.shape[1] - 0.5, start + 300, start),
    )
    ax.set_xlabel("column of H (ROI cell, row-major from the bar)")
    ax.set_ylabel("sample (tx S1 -> rx S1)")
    ax.set_title(f"Fig. 4: calibrated H, S1 channel ({exp.H.provenance})")
    fig.colorbar(im, ax=ax, label="ADC counts")
    save(fig, "fig04_sensing_matrix.png")

    # Fig. 6: novelty (residual-norm drop) per iteration, training draw, real and complex.
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, kind in zip(axes, ("R", "C"), strict=True):
        for drops in exp.novelty_curves[kind]:
            it = np.arange(1, len(drops) + 1)
            ax.semilogy(it, np.maximum(drops, 1e-6), color="0.4", alpha=0.35, lw=1)
        eps = exp.novelty[kind]
        ax.axhline(eps, color="red", lw=1.5, label=f"chosen eps = {eps:.3f}")
        ax.set_xlabel("OMP iteration")
        ax.set_title(
            f"Fig. 6{'ab'[kind == 'C']}: novelty, {'complex' if kind == 'C' else 'real'} model"
        )
        ax.set_ylim(1e-4, 1.5)
        ax.legend(loc="upper right")
    axes[0].set_ylabel("drop of the normalised residual norm")
    save(fig, "fig06_novelty.png")

    # Figs. 7-12: reconstructions before and after thresholding.
    for s, fig_before, fig_after in (("one", 7, 10), ("two", 8, 11), ("three", 9, 12)):
        b = EXAMPLES[s]
        cells = exp.sets[s][b]
        for after, num in ((False, fig_before), (True, fig_after)):
            fig, axes = plt.subplots(2, 3, figsize=(9, 6.8), layout="constrained")
            for ax, alg in zip(axes.ravel(), ALGORITHMS, strict=True):
                image, det = scored["examples"][s][alg]
                img = (
                    det[..., b].astype(float)
                    if after
                    else image[..., b] / max(image[..., b].max(), 1e-12)
                )
                ax.imshow(img, cmap="gray_r", vmin=0, vmax=1)
                for r, cc in cells:
                    ax.add_patch(plt.Circle((cc, r), 0.42, fill=False, color="tab:red", lw=1.5))
                ax.set_title(alg)
                ax.set_xticks(range(exp.grid.cols))
                ax.set_yticks(range(exp.grid.rows))
                ax.set_xlabel("column (lateral)")
                ax.set_ylabel("row (range; 0 nearest)")
            kind = "after thresholding" if after else "normalised |f|"
            fig.suptitle(f"Fig. {num}: {_TITLES[s]}, {kind} (red: true poles)")
            save(fig, f"fig{num:02d}_{s}_{'thresholded' if after else 'reconstruction'}.png")

    # Fig. 16: a same-axis shadow seen by OMP-C, and the same scene from the second pose.
    cases = report["second_pose"].get("cases", [])
    if cases:
        case = cases[0]
        fig, axes = plt.subplots(1, 2, figsize=(8, 4), layout="constrained")
        m = next(
            m
            for m in report["misses"]
            if m["algorithm"] == "OMP-C" and m["obstacles"] == case["obstacles"]
        )
        _, det = scored["examples"][m["set"]]["OMP-C"]
        found2 = np.zeros(exp.grid.shape)
        for r, cc in case["found"]:
            found2[r, cc] = 1.0
        views = (
            (det[..., m["config"]].astype(float), "first pose: shadowed"),
            (found2, "second pose (orbit), in world cells"),
        )
        for ax, (img, title) in zip(axes, views, strict=True):
            ax.imshow(img, cmap="gray_r", vmin=0, vmax=1)
            for r, cc in case["obstacles"]:
                colour = "tab:orange" if [r, cc] in case["missed"] else "tab:red"
                ax.add_patch(plt.Circle((cc, r), 0.42, fill=False, color=colour, lw=2))
            ax.set_title(title)
            ax.set_xlabel("column (lateral)")
            ax.set_ylabel("row (range; 0 nearest)")
        fig.suptitle("Fig. 16: OMP-C misses the pole behind (orange); a second look finds it")
        save(fig, "fig16_shadow_second_pose.png")

    # Figs. 13-15: exact reconstruction scores.
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, s in zip(axes, SETS, strict=True):
        scores = [report["algorithms"][a][s]["score"] for a in ALGORITHMS]
        n = report["algorithms"][ALGORITHMS[0]][s]["n"]
        ax.bar(range(len(ALGORITHMS)), scores, color=["tab:orange"] * 3 + ["tab:blue"] * 3)
        ax.axhline(n, color="red", lw=1.5)
        ax.set_xticks(range(len(ALGORITHMS)), ALGORITHMS, rotation=45)
        ax.set_ylim(0, n + 1)
        ax.set_title(f"Fig. {13 + SETS.index(s)}: score, {_TITLES[s]}")
    axes[0].set_ylabel("exact reconstructions")
    fig.tight_layout()
    save(fig, "fig13_15_scores.png")

    # Figs. 17-19: Euclidean distance box plots.
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, s in zip(axes, SETS, strict=True):
        data = [scored["euclid"][s][a] for a in ALGORITHMS]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(ALGORITHMS) + 1), ALGORITHMS, rotation=45)
        kw = report["kruskal_wallis"][s]
        ax.set_title(f"Fig. {17 + SETS.index(s)}: {_TITLES[s]} (KW p = {kw['p']:.2g})")
    axes[0].set_ylabel("Euclidean distance (pixels)")
    fig.tight_layout()
    save(fig, "fig17_19_euclidean.png")
    return written
