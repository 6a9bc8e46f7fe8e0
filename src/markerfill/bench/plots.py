"""Pictures of a benchmark run, as the paper has them (matplotlib, the ``plot`` extra).

- :func:`box_plots`: per-trial e3d per method and scenario, one figure per training setting
  (the paper's Fig. 3), log scale since errors span 0.1 mm to 1 m;
- :func:`trajectory_plot`: one benchmark trial rebuilt from its seed, the gappy marker's x, y, z
  over the test window, ground truth in black, each method's fill in colour, the gap shaded
  (the paper's Figs. 2 and 4).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import filling
from ..gaps import find_gaps
from ..plotting import require_matplotlib
from . import protocol
from .runner import BenchResult, _uses_training, rebuild_case

__all__ = ["require_matplotlib", "box_plots", "trajectory_plot", "draw_all"]


def box_plots(result: BenchResult, out_dir: Path) -> list[Path]:
    """One PNG per setting: a panel per scenario, a box of per-trial e3d per method."""
    plt = require_matplotlib()
    out_dir = Path(out_dir)
    written = []
    methods = result.methods
    colours = plt.get_cmap("tab10")
    for setting in result.settings:
        rows = [r for r in result.rows if r["setting"] == setting]
        scenarios = [s for s in protocol.SCENARIOS if any(r["scenario"] == s for r in rows)]
        if not scenarios:
            continue
        ncol = min(3, len(scenarios))
        nrow = int(np.ceil(len(scenarios) / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
        for ax, sc in zip(axes.ravel(), scenarios):
            data, labels = [], []
            for m in methods:
                v = np.array([r["e3d"] for r in rows if r["scenario"] == sc and r["method"] == m], float)
                data.append(v[np.isfinite(v)])
                labels.append(m)
            shown = [(d, lab, i) for i, (d, lab) in enumerate(zip(data, labels)) if d.size]
            if shown:
                box = ax.boxplot([d for d, _, _ in shown], patch_artist=True, widths=0.6,
                                 flierprops={"markersize": 2})
                for patch, (_, _, i) in zip(box["boxes"], shown):
                    patch.set_facecolor(colours(i % 10))
                    patch.set_alpha(0.6)
                ax.set_xticks(range(1, len(shown) + 1), [lab for _, lab, _ in shown], rotation=40,
                              ha="right", fontsize=8)
                ax.set_yscale("log")
            missing = [lab for d, lab in zip(data, labels) if not d.size]
            title = f"{sc}" + (f"  (no fill: {', '.join(missing)})" if missing else "")
            ax.set_title(title, fontsize=9)
            ax.set_ylabel("e3d per trial (mm)", fontsize=8)
            ax.grid(axis="y", which="both", alpha=0.3)
        for ax in axes.ravel()[len(scenarios):]:
            ax.axis("off")
        files = sorted({r["file"] for r in rows})
        fig.suptitle(f"markerfill bench: per-trial 3-D error, setting '{setting}', {len(files)} file(s), "
                     f"{result.trials} trials per cell, seed {result.seed}", fontsize=10)
        fig.tight_layout()
        path = out_dir / f"box_e3d_{setting}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _pick_row(result: BenchResult) -> dict | None:
    """A representative trial: S1 (else M3, else any) on a CMU file if there is one, not cross."""
    rows = [r for r in result.rows if r["setting"] != "cross"] or list(result.rows)
    for scenario in ("S1", "M3", *protocol.SCENARIOS):
        cands = [r for r in rows if r["scenario"] == scenario]
        if cands:
            cmu = [r for r in cands if r["file"].startswith("cmu/")]
            return (cmu or cands)[0]
    return None


def trajectory_plot(result: BenchResult, out_dir: Path, row: dict | None = None,
                    marker: str | None = None) -> Path | None:
    """Rebuild one trial, refill it with every method, draw x/y/z of one gappy marker."""
    plt = require_matplotlib()
    row = row or _pick_row(result)
    if row is None:
        return None
    case = rebuild_case(result, row)
    gaps = find_gaps(case.gappy)
    scored = case.mask.any(axis=0)
    if marker is None:
        col = int(np.flatnonzero(scored)[0]) if scored.any() else gaps.gaps[0].marker
    else:
        col = case.gappy.index(marker)
    frames = np.arange(case.gappy.n_frames) + case.window[0]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    colours = plt.get_cmap("tab10")
    fills = {}
    for label, m, options in result.specs:
        train = case.training if _uses_training(m) else []
        try:
            filled, _ = filling.fill(case.gappy, method=m, train=train, **options)
            fills[label] = filled.positions[:, col]
        except Exception:  # noqa: BLE001 - a method that fails here is simply not drawn
            continue
    gap_rows = case.gappy.missing[:, col]
    off_axes = set()
    for k, ax in enumerate(axes):
        ref = case.truth[:, col, k]
        lo, hi = np.nanmin(ref), np.nanmax(ref)
        pad = max(0.5 * (hi - lo), 100.0)  # mm: fills far off the truth leave the axes
        ax.plot(frames, ref, color="black", lw=2.0, label="ground truth")
        for i, (label, pos) in enumerate(fills.items()):
            y = np.where(gap_rows, pos[:, k], np.nan)
            if np.nanmax(np.abs(np.clip(y, lo - pad, hi + pad) - y), initial=0.0) > 0:
                off_axes.add(label)
            ax.plot(frames, y, color=colours(i % 10), lw=1.2, label=label)
        ax.set_ylim(lo - pad, hi + pad)
        for g in gaps.gaps:
            if g.marker == col:
                ax.axvspan(frames[g.first], frames[g.last], color="0.85", zorder=0)
        ax.set_ylabel(f"{'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    labels = [f"{lab} (leaves the axes)" if lab in off_axes else lab for lab in labels]
    axes[0].legend(handles, labels, fontsize=7, ncol=4, loc="best")
    axes[-1].set_xlabel("frame (0-based row of the trial)")
    name = case.gappy.names[col]
    fig.suptitle(f"{row['file']} {row['scenario']} {row['setting']} trial {row['trial']} (seed {row['seed']}): "
                 f"marker {name}, gap shaded", fontsize=10)
    fig.tight_layout()
    stem = row["file"].replace("/", "_").rsplit(".", 1)[0]
    path = Path(out_dir) / f"trajectory_{stem}_{row['scenario']}_{row['setting']}_{row['trial']}_{name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_all(result: BenchResult, out_dir: Path, data=None) -> list[Path]:
    """Box plots for every setting and one trajectory figure; returns the paths written."""
    require_matplotlib()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = box_plots(result, out_dir)
    path = trajectory_plot(result, out_dir)
    if path is not None:
        written.append(path)
    return written
