"""Continuity at gap edges: measure the jump where a fill meets the observed samples, remove it.

A model fill (PCA regression, ...) predicts each gap sample from the other markers; nothing
ties its first and last samples to the marker's own observed neighbours, so the trajectory
can jump at the gap's edges.  :func:`edge_jumps` measures that jump, :func:`linear_ramp`
removes it: the offset between observation and model at the frame before the gap fades
linearly into the offset at the frame after it (one-sided, a constant offset, where the gap
touches the trial's start or end).  All lengths are in mm, positions in frames (rows).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .gaps import Gap

__all__ = ["edge_jumps", "linear_ramp", "ramp_weights"]


def edge_jumps(observed: np.ndarray, filled: np.ndarray, gaps: Sequence[Gap]) -> np.ndarray:
    """Step (mm) at each edge of each gap: distance between the fill's first (last) sample and
    the observed sample just before (after) the gap.

    ``observed`` is the gappy trial (frames, markers, 3), ``filled`` the filled one.  Returns an
    array (n_gaps, 2): step into the gap and step out of it; NaN where the gap touches the
    trial's start or end.  Compare with the marker's typical frame-to-frame step (a few mm at
    100-120 Hz) to judge whether a jump is noticeable.
    """
    n = observed.shape[0]
    out = np.full((len(gaps), 2), np.nan)
    for i, g in enumerate(gaps):
        if g.first > 0:
            out[i, 0] = np.linalg.norm(filled[g.first, g.marker] - observed[g.first - 1, g.marker])
        if g.last < n - 1:
            out[i, 1] = np.linalg.norm(filled[g.last, g.marker] - observed[g.last + 1, g.marker])
    return out


def ramp_weights(length: int, before: bool, after: bool, decay: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weights (length,) of the offset before and after a gap of ``length`` frames.

    Both sides known: the before-weight falls linearly from 1 towards 0 across the gap, the
    after-weight rises (the offsets sit one frame outside the gap, so neither weight reaches 0
    or 1 inside it).  One side known: that side's weight is 1 throughout (constant offset).
    """
    if before and after:
        frac = np.arange(1, length + 1, dtype=float) / (length + 1)
        wb, wa = 1.0 - frac, frac
    else:
        wb, wa = np.full(length, 1.0 if before else 0.0), np.full(length, 1.0 if after else 0.0)
    if decay is not None:  # each offset also fades with distance from its edge (frames)
        k = np.arange(1, length + 1, dtype=float)
        wb = wb * np.exp(-k / decay)
        wa = wa * np.exp(-k[::-1] / decay)
    return wb, wa


def linear_ramp(values: np.ndarray, before: np.ndarray | None, after: np.ndarray | None,
                decay: float | None = None) -> np.ndarray:
    """``values`` (length, 3) mm of one gap, shifted so the fill meets the observations.

    ``before`` / ``after``: offset (3,) mm = observed minus model at the frame just before /
    after the gap, or None where that frame is not observed (gap at the trial's edge).  With
    neither known the values are returned unchanged.  ``decay``: see :func:`ramp_weights`.
    Returns a new array.
    """
    values = np.asarray(values, dtype=float)
    wb, wa = ramp_weights(values.shape[0], before is not None, after is not None, decay)
    out = values.copy()
    if before is not None:
        out += wb[:, None] * np.asarray(before, dtype=float)[None, :]
    if after is not None:
        out += wa[:, None] * np.asarray(after, dtype=float)[None, :]
    return out
