"""What a fill did, drawn: the filled markers' x, y, z over the trial (matplotlib, ``plot`` extra).

Observed samples in black, filled samples in colour with a band of ± the method's estimated
error where it gives one (``FillReport.confidence``), every gap shaded — so a technician can
see at a glance which fills to check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .filling import FillReport
from .gaps import runs
from .trial import Trial

__all__ = ["require_matplotlib", "fill_plot"]


def require_matplotlib():
    """The pyplot module (Agg backend), or an ImportError that says how to install it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ImportError(
            "plots need matplotlib, which is not installed: pip install 'markerfill[plot]'"
        ) from exc
    return plt


def fill_plot(original: Trial, filled: Trial, report: FillReport, path, *, max_markers: int = 6) -> Path | None:
    """Draw the markers with the most filled frames (up to ``max_markers``), one column each,
    rows x / y / z in the trial's unit against frame numbers, each column zoomed on its marker's
    filled frames; write ``path`` (PNG, SVG, PDF by suffix).  Returns the path, or None when
    nothing was filled."""
    plt = require_matplotlib()
    filled_mask = original.missing & ~filled.missing
    counts = filled_mask.sum(axis=0)
    cols = [int(c) for c in np.argsort(-counts, kind="stable")[:max_markers] if counts[c] > 0]
    if not cols:
        return None
    frames = np.arange(original.n_frames) + original.first_frame
    conf = report.confidence
    scale = 1.0 / filled.mm_per_unit  # the estimate is in mm; the axes in the trial's unit
    fig, axes = plt.subplots(3, len(cols), figsize=(3.2 * len(cols) + 1.0, 6.5), sharex="col", squeeze=False)
    for i, col in enumerate(cols):
        obs = ~original.missing[:, col]
        fill_rows = filled_mask[:, col]
        rows = np.flatnonzero(fill_rows)
        pad = max(30, int(0.3 * (rows[-1] - rows[0])))
        view = slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, original.n_frames))
        for k in range(3):
            ax = axes[k, i]
            ax.plot(frames, np.where(obs, original.positions[:, col, k], np.nan), color="black", lw=1.0,
                    label="observed")
            y = np.where(fill_rows, filled.positions[:, col, k], np.nan)
            ax.plot(frames, y, color="tab:red", lw=1.2, label=f"filled ({report.method})")
            if conf is not None and np.isfinite(conf[:, col]).any():
                band = np.where(fill_rows, conf[:, col] * scale, np.nan)
                ax.fill_between(frames, y - band, y + band, color="tab:red", alpha=0.25, lw=0,
                                label="± estimated 3-D error")
            for first, last in runs(original.missing[:, col]):
                ax.axvspan(frames[first], frames[last], color="0.9", zorder=0)
            seen = np.concatenate([original.positions[view, col, k], y[view]])
            seen = seen[np.isfinite(seen)]
            if seen.size:
                lo, hi = seen.min(), seen.max()
                margin = 0.1 * (hi - lo) + 1e-3
                ax.set_ylim(lo - margin, hi + margin)
            ax.set_xlim(frames[view.start], frames[view.stop - 1])
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_ylabel(f"{'xyz'[k]} ({original.unit})")
        est = report.per_marker().get(original.labels[col], {}).get("expected_error_mm")
        title = original.names[col] + (f"\nest. error {est:.1f} mm" if est is not None else "")
        axes[0, i].set_title(title, fontsize=9)
        axes[-1, i].set_xlabel("frame")
    axes[0, 0].legend(fontsize=7, loc="best")
    where = f" {original.source}" if original.source else ""
    fig.suptitle(f"filled{where}: the {len(cols)} markers with the most filled frames (each zoomed on its "
                 f"fills), gaps shaded", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path

