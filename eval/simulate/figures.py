"""The paper's Figures 5 to 9 and the Grunert comparison of section 5.4 (Rieck) as PNGs, drawn
with matplotlib from the study's binned curves (distances and errors in R, rates in %)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from track.tracker.paper import CLOSE

from .config import BAND, PAPER_LOOSE_LOCK_FAR_PCT, PAPER_LOOSE_LOCK_NEAR_PCT


# Mathematica's default plot colours (the paper's figures were made with it).
_COLOURS = ("#5e81b5", "#e19c24", "#8fb032", "#eb6235", "#8778b3", "#c56e1a")


def _axes_style(ax):
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.tick_params(direction="out", labelsize=8)


def _centres(edges):
    e = np.asarray(edges)
    return 0.5 * (e[:-1] + e[1:])


def plot_figures(curves: dict, out_dir) -> list[str]:
    """The paper's Figures 5 to 9 and the Grunert comparison as PNGs in out_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    files = []

    def save(fig, name, caption):
        fig.text(0.5, 0.01, caption, ha="center", va="bottom", fontsize=9)
        fig.tight_layout(rect=(0, 0.06, 1, 1))
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(str(p))

    # Figure 5
    f5 = curves["fig5"]
    x = _centres(f5["x_edges"])
    fig, ax = plt.subplots(figsize=(6.8, 3.9))
    for (name, s), col in zip(f5["series"].items(), _COLOURS):
        ax.plot(x, s["percent"], "o-", color=col, ms=4, lw=1.4, label=name)
    ax.plot([x[0], x[-1]], [PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_LOCK_FAR_PCT], "s",
            mfc="none", mec="black", ms=7, label="paper's reported values, COSTOL = 5e-4")
    ax.set_xlim(0, BAND)
    ax.set_ylim(0, 105)
    ax.set_xlabel("distance of the camera to the cylinder (R)", fontsize=9)
    ax.set_ylabel("% lockings", fontsize=9)
    ax.legend(fontsize=7, frameon=False, loc="lower left")
    _axes_style(ax)
    save(fig, "fig5_lockings.png", "Figure 5: % lockings based on distance to cylinder "
                                   f"(previous estimate within {CLOSE} R)")

    def error_figure(key, name, caption, xlabel, series_label):
        f = curves[key]
        x = _centres(f["x_edges"])
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.7), sharey=True)
        for ax, who in zip(axes, ("paper", "default tracker")):
            mean = np.asarray(f[who]["mean"], dtype=float)
            for i, (row, col) in enumerate(zip(mean, _COLOURS)):
                lo, hi = f["y_edges"][i], f["y_edges"][i + 1]
                ax.plot(x, row, "o-", color=col, ms=3.5, lw=1.3,
                        label=f"{series_label} {lo:.2f}-{hi:.2f}")
            ax.set_yscale("log")
            ax.set_xlabel(xlabel, fontsize=9)
            ax.set_title("paper's algorithm" if who == "paper" else "our default tracker",
                         fontsize=9)
            _axes_style(ax)
        axes[0].set_ylabel("average error (R)", fontsize=9)
        axes[0].legend(fontsize=7, frameon=False, loc="best")
        save(fig, name, caption)

    prev = "distance of the previous estimate to the cylinder (R)"
    error_figure("fig6", "fig6_unlocked.png", "Figure 6: Average errors in unlocked cases",
                 prev, "camera")
    error_figure("fig7", "fig7_two_iterations.png",
                 "Figure 7: Average errors after two iterations (camera stopped)", prev, "camera")
    error_figure("fig8", "fig8_locked.png", "Figure 8: Average errors in locked cases", prev,
                 "camera")
    error_figure("fig9", "fig9_exit.png",
                 "Figure 9: Average errors after leaving cylinder (oracle choice)",
                 "distance of the camera when the track locked (R)", "moved camera")

    # Grunert with and without locking
    g = curves["grunert"]
    x = _centres(g["x_edges"])
    fig, ax = plt.subplots(figsize=(6.8, 3.9))
    for (name, col) in zip(("Grunert", "Grunert with locking"), _COLOURS):
        ax.plot(x, g[name]["mean"], "o-", color=col, ms=4, lw=1.4, label=name)
    ax.set_xlim(0, BAND)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("distance of the camera to the cylinder (R)", fontsize=9)
    ax.set_ylabel("average error (R)", fontsize=9)
    ax.legend(fontsize=8, frameon=False, loc="upper left")
    _axes_style(ax)
    save(fig, "grunert_locking.png", "Grunert with and without locking (previous estimate "
                                     "within 0.01 R, moves within 0.5 R)")
    return files
