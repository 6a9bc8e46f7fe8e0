"""Iterative low-rank SVD imputation ("hard impute"), a standard matrix-completion baseline.

The trial, as a (frames, 3 x markers) matrix relative to a moving origin (the per-frame mean of
the markers present throughout), is assumed close to low rank (the markers move together).
Missing entries start from linear interpolation in time (nearest value at the trial's
edges), then alternate: centre the columns, truncate the SVD to the rank holding ``energy`` of the
squared singular values (at most ``max_rank``; re-picked every 10 passes, with one warm-started
subspace iteration in between), and put the reconstruction back into the missing
entries only, until they change by less than ``tol`` (relative) or ``max_iter`` passes.

Long trials are cut into local windows: each gap with ``context`` frames either side (at least
its own length), overlapping windows merged, and each window completed on its own, so the cost
grows linearly with the trial's length.  Markers absent from a whole window are left missing
there.  Deterministic (no random start).  Training trials are not used.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..gaps import Gap, gap_mask, runs
from ..trial import Trial
from .base import FillMethod, Filled, Interval, register

__all__ = ["LowRank"]

_RESTART = 10  # passes between full eigendecompositions (which also re-pick the rank)


@register
class LowRank(FillMethod):
    """Hard-impute low-rank completion in local windows.

    Parameters
    ----------
    energy : fraction of the squared singular values kept (sets the rank per iteration).
    max_rank : upper bound on the rank, or None.
    max_iter : most passes per window.
    tol : stop when the missing entries change by less than this fraction of their norm.
    context : observed frames taken either side of each gap (at least the gap's length), frames.
    """

    name = "lowrank"
    summary = "iterative low-rank SVD imputation (hard impute) in local windows"
    default_edge = "extrapolate"
    uses_training = False
    parameter_constraints = {
        "energy": Interval(float, 0, 1, closed="right"),
        "max_rank": Interval(int, 1, None, none_ok=True),
        "max_iter": Interval(int, 1, None),
        "tol": Interval(float, 0, None, closed="neither"),
        "context": Interval(int, 1, None),
    }

    def __init__(self, energy: float = 0.99, max_rank: int | None = None, max_iter: int = 100,
                 tol: float = 1e-3, context: int = 200):
        self.energy = energy
        self.max_rank = max_rank
        self.max_iter = max_iter
        self.tol = tol
        self.context = context

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        self.validate()
        out = Filled.empty(trial)
        if not gaps:
            return out
        n = trial.n_frames
        cols = np.flatnonzero(trial.fillable)
        wanted = gap_mask(gaps, (n, trial.n_markers))  # the requested gap samples
        reach = np.zeros(n + 1, dtype=int)  # difference array of the windows' coverage
        for g in gaps:
            pad = max(self.context, g.length)
            reach[max(g.first - pad, 0)] += 1
            reach[min(g.stop + pad, n)] -= 1
        cover = np.cumsum(reach[:-1]) > 0
        iters = []
        for a, b in runs(cover[None, :])[:, 1:]:
            block = trial.positions[a : b + 1][:, cols]  # (frames, markers, 3)
            seen = ~np.isnan(block).any(axis=2)
            ok = seen.any(axis=0)  # markers present somewhere in the window
            if not ok.any():
                continue
            filled, it = self._complete(block[:, ok])
            iters.append(it)
            rows = slice(a, b + 1)
            keep = wanted[rows][:, cols[ok]]  # return values at requested gap samples only
            part = out.positions[rows][:, cols[ok]]
            part[keep] = filled[keep]
            out.positions[rows, cols[ok]] = part
        if iters:
            out.info = {"lowrank": f"{len(iters)} window(s), at most {max(iters)} iterations"}
        return out

    def _complete(self, block: np.ndarray) -> tuple[np.ndarray, int]:
        """Complete a (frames, markers, 3) block with NaN gaps; returns (block, iterations)."""
        f, m, _ = block.shape
        origin = _moving_origin(block)
        x = (block - origin[:, None, :]).reshape(f, 3 * m)
        miss = np.isnan(x)
        z = _interpolate_columns(x, miss)
        if not miss.any():
            return z.reshape(f, m, 3) + origin[:, None, :], 0
        it = 0
        for it in range(1, self.max_iter + 1):
            mu = z.mean(axis=0)
            zc = z - mu
            if it % _RESTART == 1:
                # leading right singular vectors from the symmetric eigenproblem of the small
                # Gram matrix (3m x 3m); squaring the condition number only blurs components
                # below (1 - energy) of the total, which are discarded anyway.  Sets the rank.
                ev, vec = np.linalg.eigh(zc.T @ zc)
                ev, vec = np.clip(ev[::-1], 0.0, None), vec[:, ::-1]
                k = _rank(np.sqrt(ev), self.energy, self.max_rank)
                v = vec[:, :k]
            else:
                # between restarts, one warm-started subspace iteration (QR keeps it orthonormal)
                v, _ = np.linalg.qr(zc.T @ (zc @ v))
            low = (zc @ v) @ v.T + mu
            change = low[miss] - z[miss]
            z[miss] = low[miss]
            scale = np.linalg.norm(z[miss] - mu[np.nonzero(miss)[1]])
            if np.linalg.norm(change) <= self.tol * max(scale, 1e-12):
                break
        return z.reshape(f, m, 3) + origin[:, None, :], it


def _moving_origin(block: np.ndarray) -> np.ndarray:
    """Per-frame origin (frames, 3), mm: the mean of the markers present in every frame of the
    block; if there are none, the mean of the markers present in each frame, interpolated in
    time over frames where no marker is present.  Removing it takes the body's travel out of
    the matrix, which a low-rank fit would otherwise have to extrapolate across long gaps.
    """
    seen = ~np.isnan(block).any(axis=2)
    complete = seen.all(axis=0)
    if complete.any():
        return block[:, complete].mean(axis=1)
    count = seen.sum(axis=1)
    total = np.where(seen[:, :, None], block, 0.0).sum(axis=1)
    origin = np.full((block.shape[0], 3), np.nan)
    np.divide(total, count[:, None], out=origin, where=count[:, None] > 0)
    return _interpolate_columns(origin, np.isnan(origin))


def _rank(s: np.ndarray, energy: float, max_rank: int | None) -> int:
    """Rank holding ``energy`` of the squared singular values, within [1, max_rank]."""
    e = s**2
    total = e.sum()
    k = 1 if total <= 0 else int(np.searchsorted(np.cumsum(e) / total, energy - 1e-12) + 1)
    k = min(k, s.size)
    return max(1, min(k, max_rank) if max_rank else k)


def _interpolate_columns(x: np.ndarray, miss: np.ndarray) -> np.ndarray:
    """Linear interpolation in time of every column's NaNs (nearest value beyond its ends).

    One ``np.interp`` per column with gaps (a loop over columns, not frames).
    """
    z = x.copy()
    t = np.arange(x.shape[0], dtype=float)
    for c in np.flatnonzero(miss.any(axis=0)):
        ok = ~miss[:, c]
        z[miss[:, c], c] = np.interp(t[miss[:, c]], t[ok], x[ok, c])
    return z
