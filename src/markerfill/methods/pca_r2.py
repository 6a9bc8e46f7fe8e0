"""PCA_R2: Gløersen & Federolf 2016, "Predicting missing marker trajectories in human
motion data using marker intercorrelations", PLOS ONE 11(3), rebuilt from its description.

For each marker with gaps, a weighted PCA of the frames where it and its predictor markers are
all present maps the predictors onto the missing marker:

1. moving origin: per frame, the mean of the markers that have no gap in the trial (if every
   marker has a gap somewhere, no origin is subtracted);
2. predictors: every marker without gaps, plus the other gappy markers that are no farther than
   ``distal`` x the mean distance from the gappy marker to all others and that are present
   wherever the gappy marker is to be filled;
3. weights ``exp(-d² / (2 width²))`` per predictor (d = mean distance to the gappy marker, mm),
   ``own_weight`` for the gappy marker; columns z-scored with the training rows' mean and std;
4. SVD of the training rows N and of N with the gappy marker's columns zeroed (N0); k = the
   larger of the two ranks whose cumulative singular values reach ``energy``; the zeroed target
   rows are projected on N0's first k components and mapped to N's (see ``_reconstruct``).
   N is factorised by blocks of rows (QR of each block stacked under the R so far: linear in
   frames, never held whole), and predictors whose weight is below 1e-16 (beyond ~1.7 m at the
   default width) are left out: they change nothing but the cost (issue 15).

Samples where no predictor is present (whole-frame gaps) cannot be predicted and are left
missing; so are markers with fewer than two training frames.  No continuity is enforced at the
gap edges (as published).  Training trials are not used (the published method fills from the
trial itself).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..constraints import column_counts, distances_to
from ..gaps import Gap
from ..trial import Trial
from .base import FillMethod, Filled, Interval, Options, register

__all__ = ["PCAR2"]


def _rank(s: np.ndarray, energy: float) -> int:
    """Smallest k whose cumulative singular values reach ``energy`` of their sum."""
    total = s.sum()
    if total <= 0:
        return 0
    return int(np.searchsorted(np.cumsum(s) / total, energy - 1e-12) + 1)


@register
class PCAR2(FillMethod):
    """PCA_R2 (Gløersen & Federolf 2016) with its published defaults.

    Parameters
    ----------
    width : Gaussian weight width, mm (200).
    own_weight : weight of the missing marker's own columns (0.02).
    distal : gappy predictors farther than ``distal`` x the mean inter-marker distance are
        dropped (0.5).
    energy : cumulative singular-value fraction that sets the number of components (0.99).
    origin : subtract the moving origin of step 1 (True, as published); False only to compare
        with ports that skip it.
    """

    name = "pca-r2"
    summary = "PCA_R2 (Gløersen & Federolf 2016): weighted PCA of marker inter-correlations"
    default_edge = "extrapolate"
    uses_training = False
    parameter_constraints = {
        "width": Interval(float, 0, None, closed="neither"),
        "own_weight": Interval(float, 0, None, closed="neither"),
        "distal": Interval(float, 0, None, closed="neither"),
        "energy": Interval(float, 0, 1, closed="right"),
        "origin": Options(True, False),
    }

    def __init__(self, width: float = 200.0, own_weight: float = 0.02, distal: float = 0.5,
                 energy: float = 0.99, origin: bool = True):
        self.width = width
        self.own_weight = own_weight
        self.distal = distal
        self.energy = energy
        self.origin = origin

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        out = Filled.empty(trial)

        def write(j, rows, values):
            out.positions[rows, j] = values

        out.info = self._fill(trial, gaps, write)
        return out

    def fill_pieces(self, trial: Trial, gaps: Sequence[Gap],
                    training: Sequence[Trial] = (), *, scratch: bool = False) -> tuple[list[np.ndarray], None]:
        """The fill of the gaps alone, as :meth:`fill` gives it there: per gap its values
        (length, 3) mm, NaN where not filled (no estimated error: None).  No trial-sized result
        (the acceptance step's re-run of a few failed pieces, issue 15: memory).  ``scratch``:
        as lwpca's (this method writes nothing into the trial)."""
        values = [np.full((g.length, 3), np.nan) for g in gaps]

        def write(j, rows, vals):
            for g, v in zip(gaps, values):
                if g.marker == j:
                    inside = (rows >= g.first) & (rows < g.stop)
                    v[rows[inside] - g.first] = vals[inside]

        self._fill(trial, gaps, write)
        return values, None

    def _fill(self, trial: Trial, gaps: Sequence[Gap], write) -> dict | None:
        """Fill ``gaps``: ``write(marker, rows, values (rows, 3) mm)`` per marker; the info notes."""
        self.validate()
        pos = trial.positions  # mm; read only
        missing = trial.missing
        usable = trial.fillable & ~missing.all(axis=0)
        gappy = usable & missing.any(axis=0)
        complete = usable & ~gappy
        origin = None
        if self.origin and complete.any():
            origin = np.zeros((trial.n_frames, 3))
            for c in np.flatnonzero(complete):  # a running sum: no (frames, markers, 3) copy
                origin += pos[:, c]
            origin /= complete.sum()

        targets: dict[int, np.ndarray] = {}
        for g in gaps:
            targets.setdefault(g.marker, np.zeros(trial.n_frames, dtype=bool))[g.first : g.stop] = True
        left = 0
        for j, rows in targets.items():
            rows = rows & missing[:, j]
            if not usable[j] or not rows.any():
                continue
            d = _mean_distances(pos, missing, j)  # (markers,) mm, inf where never seen together
            others = usable.copy()
            others[j] = False
            finite = others & np.isfinite(d)
            limit = self.distal * d[finite].mean() if finite.any() else np.inf
            keep_gappy = gappy & others & (d <= limit) & ~(missing[rows].any(axis=0))
            predictors = (complete | keep_gappy) & others & np.isfinite(d)
            # a predictor whose weight is below float64's resolution (1e-16 of the nearest
            # predictors' ~1) changes nothing but the cost (a second subject 2 m away: 1e-22)
            predictors &= np.exp(-(np.where(np.isfinite(d), d, 0.0) ** 2) / (2.0 * self.width**2)) >= _MIN_WEIGHT
            if not predictors.any():
                left += int(rows.sum())
                continue
            cols = np.concatenate([[j], np.flatnonzero(predictors)])
            train = np.flatnonzero(~missing[:, cols].any(axis=1))
            if train.size < 2:
                left += int(rows.sum())
                continue
            w = np.exp(-(d[cols] ** 2) / (2.0 * self.width**2))
            w[0] = self.own_weight
            fill_rows = np.flatnonzero(rows)
            est = self._reconstruct(pos, origin, train, cols, fill_rows, np.repeat(w, 3))
            write(j, fill_rows, est if origin is None else est + origin[fill_rows])
        if left:
            return {"pca-r2": f"{left} samples left missing: no predictor marker present (or < 2 training frames)"}
        return None

    def _reconstruct(self, pos, origin, train: np.ndarray, cols: np.ndarray, fill_rows: np.ndarray,
                     w: np.ndarray) -> np.ndarray:
        """Positions (rows, 3) of the gappy marker ``cols[0]`` for the target rows.

        The training matrix N is the rows ``train`` of the markers ``cols`` (3 columns each, gappy
        marker first, minus the moving origin), read in blocks of :data:`_BLOCK` rows: never held
        whole.  ``fill_rows``: the rows to fill (read once R is known: memory); ``w``: per-column
        weights.
        """
        blocks = [train[i : i + _BLOCK] for i in range(0, train.size, _BLOCK)]
        total = np.zeros(w.size)
        for rows in blocks:
            total += _block(pos, origin, rows, cols).sum(axis=0)
        mean_n = total / train.size
        sq = np.zeros(w.size)
        for rows in blocks:
            dev = _block(pos, origin, rows, cols)
            dev -= mean_n  # (in place: one block-sized array at a time, issue 15: memory)
            sq += np.einsum("ij,ij->j", dev, dev)
            del dev
        std = np.sqrt(sq / train.size)
        std[std == 0] = 1.0
        scale = w / std
        # R of Ns = QR (z-scored, weighted N), one block at a time (R stacked on the next block:
        # the same R up to signs, linear in frames and cache-sized).  N0 scaled is Ns with the
        # gappy marker's columns zeroed (they are 0 - 0), so N0 = Q (R with those columns zeroed):
        # R and R0 have the singular values and right vectors of Ns and N0s.  SVD, not the
        # covariance's eigendecomposition: stable for rank-deficient data.
        r = None
        for rows in blocks:
            ns = _block(pos, origin, rows, cols)
            ns -= mean_n
            ns *= scale
            r = np.linalg.qr(ns if r is None else np.concatenate([r, ns]), mode="r")
            del ns
        m0s = _block(pos, origin, fill_rows, cols)  # (the rows to fill; their first three columns are zeroed)
        m0s -= mean_n
        m0s *= scale
        m0s[:, :3] = 0.0
        s, vt = np.linalg.svd(r, full_matrices=False)[1:]  # (U dropped at once: memory)
        r0 = r  # (R with the gappy marker's columns zeroed, in place: no copy of R, which on a
        r0[:, :3] = 0.0  # short trial is as large as N itself; issue 15, memory)
        del r
        s0, vt0 = np.linalg.svd(r0, full_matrices=False)[1:]
        del r0
        k = max(_rank(s, self.energy), _rank(s0, self.energy), 1)
        v, v0 = vt[:k].T, vt0[:k].T
        # scores on N0's components, mapped to N's components by T = V0' V (rows are frames:
        # the transpose of the column-vector form T = V' V0), then back to coordinates
        t = v0.T @ v
        rec = m0s @ v0 @ t @ v.T
        return (rec[:, :3] / w[:3]) * std[:3] + mean_n[:3]


#: training rows read (and factorised) at a time: QR of a cache-sized block stacked under R
_BLOCK = 2048

#: predictors weighing less than this are left out (see :meth:`PCAR2.fill`)
_MIN_WEIGHT = 1e-16


def _block(pos: np.ndarray, origin: np.ndarray | None, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(rows, 3 * cols) positions of ``cols`` at ``rows`` minus the moving origin: one copy."""
    out = pos[rows[:, None], cols[None, :]]  # (rows, cols, 3)
    if origin is not None:
        at = origin[rows]
        if out.size >= 1 << 16:
            out -= at[:, None, :]
        else:  # a short trial's block column by column: numpy buffers a broadcast operand whole
            for k in range(cols.size):  # (up to 64 KiB, a third of a tiny trial's positions)
                np.subtract(out[:, k], at, out=out[:, k])
    return out.reshape(rows.size, -1)


def _mean_distances(pos: np.ndarray, missing: np.ndarray, j: int) -> np.ndarray:
    """Mean over frames of the distance from marker ``j`` to every marker (mm), where both are
    present; inf where they never are together.  By blocks of frames: small buffers only."""
    total = np.zeros(pos.shape[1])
    count = np.zeros(pos.shape[1], dtype=np.int64)
    for start in range(0, pos.shape[0], 4 * _BLOCK):
        d = distances_to(pos[start : start + 4 * _BLOCK], j)  # (its scratch arrays a fraction of the block)
        valid = ~missing[start : start + 4 * _BLOCK]
        valid &= valid[:, j : j + 1].copy()
        np.copyto(d, 0.0, where=~valid)
        total += d.sum(axis=0)
        count += column_counts(valid)
    out = np.full(pos.shape[1], np.inf)
    np.divide(total, count, out=out, where=count > 0)
    return out
