"""Whole-frame gaps: the paper's Gram-matrix (frame-correlation) regressor, Eq. 11-14.

When no labelled marker is seen in a run of frames, no other marker can predict the missing
ones; what is left is the correlation between *frames*.  Every coordinate trajectory (one
marker, one axis) cut to a short window around the run is a sample vector over frames; training
windows of clean motion give the frame Gram matrix ``A Aᵀ`` (window frames × window frames), its
eigenvectors ``V`` are a learned temporal basis, and the missing frames of a trajectory follow
from its observed frames by least squares in that basis (Eq. 11-12)::

    P2 = V2 (V1ᵀ V1)⁻¹ V1ᵀ P1,    V1 ≈ Ṽ1 T

with ``Ṽ`` the eigenvectors of the gap-applied training set and ``T = Ṽᵀ V`` the k×k mapping
between the two eigenspaces.  As in the paper each missing frame ``g`` is its own "gap": the
temporal mask of Eq. 7 (without the marker index), ``Q^g_t = exp(-(t - g)² / σ_t²)``, weights
the rows of both training sets before the eigendecomposition, giving ``V^g``, ``Ṽ^g``, ``T^g``
and one predictor per missing frame; the coefficients α combining them come from weighted
least squares over the training residuals with ``W`` from the eigenvalues of ``B Bᵀ`` (Eq. 13),
and Eq. 14 gives the fill.

One refinement, measured (docs/frames.md): the coefficients in the basis carry a Tikhonov term
weighted by the inverse eigenvalues (``ridge``).  Without it (``ridge=0``, the faithful form)
the fit extrapolates wildly along small-eigenvalue directions, worse than PCHIP in many cells;
with it, and every eigenvector kept, the predictor is the best linear predictor of the missing
frames under the learned frame covariance, computed by one Cholesky solve.

Everything the regression needs from the training samples is the window Gram matrix, built per
run from lagged products of the training trajectories; the masked Gram matrices are ``Q G Q``,
and the α least squares runs on a square-root factor ``F Fᵀ = G`` instead of the (many) sample
columns, so the cost per run after the Gram matrix does not depend on the number of samples.

Units: frames for every length and scale parameter, millimetres for positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from ..gaps import Gap, gap_mask, runs as _runs
from ..hermite import pchip_at
from ..trial import Trial, finite_mask, missing_mask
from .base import FillMethod, Filled, Interval, Options, register
from .interpolate import Pchip

__all__ = ["fill_whole_frames", "FrameRegressor", "FRAME_DEFAULTS"]

#: Defaults of :func:`fill_whole_frames` (chosen by measurement, see docs/frames.md).
FRAME_DEFAULTS = dict(
    sigma=8.0,  # temporal mask width σ_t, frames
    margin=24,  # observed frames taken each side of the run into the local window
    energy=1.0,  # fraction of the (masked) Gram eigenvalue sum kept -> k (1.0: every positive one)
    k=None,  # fixed number of eigenvectors instead of the energy rule
    ridge=1e-8,  # Tikhonov weight on the coefficients, relative, by inverse eigenvalue; 0 = paper
    mask="frame",  # "frame": one mask and predictor per missing frame (paper); "span": one per run
    threshold=1e-6,  # eigenvalues of B Bᵀ below threshold × largest are raised to it (W)
    alpha="wls",  # "wls" (Eq. 13), "uniform" (1/G), or "own" (each frame from its own predictor)
    use_self=True,  # take training windows from the gappy trial itself too
    self_weight=4.0,  # weight of the trial's own samples relative to all training samples together
    reach=400,  # training window starts within ± reach frames of the run's position
)

_MIN_COLUMNS = 8  # fewer complete training columns than this: regression ill-posed -> bridge
_MAX_FRAME_MASKS = 24  # more missing frames in one window: one span mask (bounded cost, same accuracy)
_BRIDGE_BLOCK = 1 << 13  # values per block of the PCHIP bridge's temporaries, at most (memory)


@dataclass
class _Group:
    """One local problem: window rows lo..hi (inclusive), the missing rows inside it."""

    lo: int
    hi: int
    missing: np.ndarray  # bool (L,), True at whole-frame rows inside the window
    info: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return self.hi - self.lo + 1


def _groups(whole: np.ndarray, runs: Sequence[tuple[int, int]], margin: int) -> list[_Group]:
    """Local windows around the runs; runs whose windows overlap share one window."""
    n = whole.size
    spans = sorted((max(0, a - margin), min(n - 1, b + margin)) for a, b in runs)
    merged: list[list[int]] = []
    for lo, hi in spans:
        if merged and lo <= merged[-1][1] + 1:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return [_Group(lo, hi, whole[lo : hi + 1].copy()) for lo, hi in merged]


def _columns(trial: Trial) -> tuple[np.ndarray, np.ndarray]:
    """(frames, 3·markers) coordinate matrix of the labelled markers and their indices; a view
    of every marker (all indices) where the others hold no sample (a caller's copy with them
    NaN: columns never observed, as good as absent; no second copy, issue 15: memory)."""
    markers = np.flatnonzero(trial.fillable)
    if markers.size == trial.n_markers or trial.carried_empty():
        return trial.positions.reshape(trial.n_frames, -1), np.arange(trial.n_markers)
    data = trial.positions.take(markers, axis=1).reshape(trial.n_frames, -1)  # (C-ordered: one copy)
    return data, markers


def _start_range(n_frames: int, length: int, centre: int, reach: int) -> tuple[int, int] | None:
    """First and last start of training windows of ``length`` frames within ± reach of ``centre``."""
    if n_frames < length:
        return None
    first = max(0, min(centre, n_frames - length) - reach)
    last = min(n_frames - length, max(centre, 0) + reach)
    return (first, last) if last >= first else None


def _source_gram(src: np.ndarray, length: int, first: int, last: int,
                 hidden: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
    """Sum of a aᵀ over every complete coordinate column ``a`` of every window (starts first..last).

    Columns observed wherever any column is (the usual case: only whole frames missing) share the
    windows' validity, and their sum is built from lagged products in O(length·frames·columns)
    instead of O(length²·windows·columns).  Columns with gaps of their own are cut into windows
    explicitly; a column with one missing sample is dropped from that window alone.  ``hidden``
    (src's rows,): rows read as missing whatever ``src`` holds there (the trial's own whole
    frames: no masked copy of it; issue 15, memory).  (None, 0) where no window is complete.
    """
    seg = src[first : last + length]
    finite = np.isfinite(seg)
    if hidden is not None:
        finite &= ~hidden[first : last + length, None]
    seen_row = finite.any(axis=1)
    regular = (finite == seen_row[:, None]).all(axis=0)
    del finite
    n_starts = last - first + 1
    # the Gram is made when a first window is found (none: None, no such matrix for a window the
    # regression cannot use; :func:`_zero_gram`)
    gram = None
    n_cols = 0
    budget = max(1 << 12, min(1 << 16, src.size // 8))  # values per temporary block (memory)
    holes = np.concatenate([[0], np.cumsum(~seen_row)])
    valid = (holes[length : length + n_starts] - holes[:n_starts] == 0).astype(float)
    if regular.any() and valid.any():
        # the regular columns with their missing rows zeroed, padded with length - 1 zero rows,
        # a block of columns at a time (the band is a sum over columns), and for each a block
        # of lags at a time: the temporaries are blocks, not (frames, columns) or (frames,
        # length) arrays (issue 15, memory; take's "clip" mode writes into ``out`` directly,
        # "raise" through a buffer of its size)
        cols_r = np.flatnonzero(regular)
        rows_pad = seg.shape[0] + length - 1
        n_cols += int(valid.sum()) * int(regular.sum())
        gram, buf = _zero_gram(length)
        band = _strided(buf, (length, length), (length + 1, 1))
        width = max(1, min(cols_r.size, budget // rows_pad))
        step = max(1, min(length, budget // max(seg.shape[0], 1)))
        prods: dict = {}
        for c0 in range(0, cols_r.size, width):
            at = cols_r[c0: c0 + width]
            if c0 == 0 or at.size < width:
                xpad = np.zeros((rows_pad, at.size))  # (its padding rows stay zero)
            x = xpad[: seg.shape[0]]
            np.take(seg, at, axis=1, out=x, mode="clip")
            x[~seen_row] = 0.0
            lagged = _windows(xpad, length)  # (frames, columns, lag)
            for l0 in range(0, length, step):
                n = min(step, length - l0)
                if n not in prods:  # (a buffer and its windows per block width: one or two)
                    buf_n = np.empty((seg.shape[0], 1, n))
                    prods[n] = (buf_n, _windows(buf_n.reshape(seg.shape[0], n), n_starts))
                prod, windows = prods[n]
                # lagged products prod[t, lag] = Σ_c x[t, c] x[t + lag, c] over the block's columns
                np.matmul(x[:, None, :], lagged[:, :, l0: l0 + n], out=prod)
                # band[i, lag] += Σ_s valid[s] · prod[s + i, lag]  (i, lag, start) · (start,)
                band[:, l0: l0 + n] += windows @ valid
        del xpad, x, lagged, prods
        _mirror_upper(gram, budget)
    if not regular.all():
        # the complete windows (start, column), a block of columns and then of windows at a time,
        # each block's (windows, length) matrix gathered straight from the windows' view and
        # added to the Gram: the trial's windows are never held at once (issue 15: memory; the
        # same sum, in another order, so equal up to rounding)
        irregular = np.flatnonzero(~regular)
        per_col = max(1, budget // max(3 * seg.shape[0], 1))  # (its window starts: two int64 each)
        per_row = max(64, budget // length)
        for c0 in range(0, irregular.size, per_col):
            part = np.take(seg, irregular[c0: c0 + per_col], axis=1)  # (C-ordered, as _windows needs)
            holes = np.zeros((part.shape[0] + 1, part.shape[1]), dtype=np.int32)
            gone = ~np.isfinite(part)
            if hidden is not None:
                gone |= hidden[first : last + length, None]
            np.cumsum(gone, axis=0, out=holes[1:])
            del gone
            starts, which = np.nonzero(holes[length:] - holes[: holes.shape[0] - length] == 0)
            del holes
            views = _windows(part, length)  # (starts, columns, length), a view
            if starts.size and gram is None:
                gram, _ = _zero_gram(length)
            for r0 in range(0, starts.size, per_row):
                cols = views[starts[r0: r0 + per_row], which[r0: r0 + per_row]]  # C-ordered
                gram += cols.T @ cols
            n_cols += starts.size
    return gram, n_cols


def _zero_gram(length: int) -> tuple[np.ndarray, np.ndarray]:
    """A zero (length, length) Gram and the buffer it is the start of: its rows and one spare
    row, so that the band ``band[i, lag] = G[i, i + lag]`` can be written through a view with a
    row stride one longer (entries with i + lag >= length land in the lower triangle, mirrored
    over afterwards, or in the spare row): no (length, length) index arrays (memory)."""
    buf = np.zeros(length * (length + 1))
    return buf[: length * length].reshape(length, length), buf


def _strided(base: np.ndarray, shape: tuple, strides: tuple) -> np.ndarray:
    """A view of C-contiguous ``base``'s buffer with ``strides`` in items, bounds checked by
    numpy.  (numpy's ``as_strided`` and ``sliding_window_view``, and setting a view's
    ``writeable`` flag, leave a little memory behind on every call: thousands of calls on a
    short trial added a third of its positions to the peak; issue 15.)"""
    if not base.flags.c_contiguous:  # (the buffer is read as laid out: strides of another order would mislead)
        raise ValueError("_strided needs a C-contiguous array")
    item = base.itemsize
    return np.ndarray(shape, dtype=base.dtype, buffer=base, strides=tuple(k * item for k in strides))


def _windows(a: np.ndarray, length: int) -> np.ndarray:
    """The (rows - length + 1, columns, length) view of C-contiguous 2-D ``a`` whose [t, c, k]
    is a[t + k, c]: ``sliding_window_view(a, length, axis=0)``'s values (writeable: read it
    only, its windows overlap)."""
    rows, cols = a.shape
    return _strided(a, (rows - length + 1, cols, length), (cols, 1, cols))


def _mirror_upper(a: np.ndarray, budget: int) -> None:
    """The lower triangle of square ``a`` set to its upper triangle's transpose, in place, a
    block of rows at a time (temporaries of a block's size: memory)."""
    n = a.shape[0]
    step = max(1, min(n, budget // max(n, 1)))
    for r0 in range(0, n, step):
        r1 = min(n, r0 + step)
        a[r0:r1, :r0] = a[:r0, r0:r1].T
        block = a[r0:r1, r0:r1]
        low = np.tril_indices(r1 - r0, -1)
        block[low] = block.T[low]


def _top_eigen(gram: np.ndarray, energy: float, k: int | None, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """Leading eigenvalues and eigenvectors of a symmetric PSD matrix (eigh: exact symmetry, stable)."""
    vals, vecs = np.linalg.eigh(gram)
    vals, vecs = np.clip(vals[::-1], 0.0, None), vecs[:, ::-1]
    if vals.size == 0 or vals[0] <= 0:
        return vals[:0], vecs[:, :0]
    positive = int((vals > vals[0] * 1e-13).sum())
    if k is None:
        keep = int(np.searchsorted(np.cumsum(vals) / vals.sum(), energy * (1 - 1e-12)) + 1)
    else:
        keep = k
    keep = max(1, min(keep, positive, limit))
    return vals[:keep], vecs[:, :keep]


def _predictor(gram, w, obs, miss, p) -> np.ndarray:
    """Missing-frame predictor (n_missing × n_observed) for one temporal mask ``w`` (Eq. 11-12).

    V from the masked Gram matrix ``Q G Q``, Ṽ1 from its gap-applied part (the rows of Ṽ at the
    missing frames vanish, so ``Ṽ2 T`` is carried as V2), ``T = Ṽ1ᵀ V1``; a trajectory's
    coefficients c solve ``min ‖Ṽ1 T c − Q1 P1‖² + ridge·s·Σ c_j²/λ_j`` (``ridge = 0``: the
    paper's ``H = T (Tᵀ Ṽ1ᵀ Ṽ1 T)⁻¹ Tᵀ``; ``s`` = mean observed diagonal of ``Q G Q``), solved
    by lstsq on the stacked system, never by normal equations; the result is unmasked by 1/Q2.
    """
    n_obs = int(obs.sum())
    ridge = float(p["ridge"])
    if ridge > 0 and p["k"] is None and p["energy"] >= 1.0:
        try:
            return _predictor_all(gram, w, obs, miss, ridge)
        except np.linalg.LinAlgError:  # ridge too small to make it positive definite: eigh path
            pass
    gm = gram * np.outer(w, w)
    vals, v = _top_eigen(gm, p["energy"], p["k"], limit=n_obs)
    if v.shape[1] == 0:
        return np.zeros((int(miss.sum()), n_obs))
    _, vt1 = _top_eigen(gm[np.ix_(obs, obs)], p["energy"], v.shape[1], limit=n_obs)
    keep = vt1.shape[1]
    vals, v = vals[:keep], v[:, :keep]
    t = vt1.T @ v[obs]  # k×k mapping between the eigenspaces of the full and gap-applied sets
    basis = vt1 @ t  # ≈ V1
    rhs = np.eye(n_obs)
    if ridge > 0:
        scale = ridge * np.trace(gm[np.ix_(obs, obs)]) / n_obs
        prior = np.diag(np.sqrt(scale / np.maximum(vals, vals[0] * 1e-13)))
        basis = np.vstack([basis, prior])
        rhs = np.vstack([rhs, np.zeros((keep, n_obs))])
    # least squares by SVD (lstsq): the coefficient map for every observed-frame vector at once
    coef, *_ = np.linalg.lstsq(basis, rhs, rcond=None)
    pred = v[miss] @ coef  # masked missing rows from masked observed rows
    return pred * (1.0 / w[miss])[:, None] * w[obs][None, :]


def _predictor_all(gram, w, obs, miss, ridge) -> np.ndarray:
    """The same predictor when every eigenvector is kept (``energy = 1``, ``k = None``).

    Then Ṽ1 spans the observed frames, Ṽ1 T = V1, and the regularised coefficients give, by the
    push-through identity, ``V2 Λ V1ᵀ (V1 Λ V1ᵀ + s I)⁻¹ = (QGQ)21 ((QGQ)11 + s I)⁻¹``: one
    Cholesky solve of a matrix made positive definite by the ridge, instead of two eigh and a lstsq.
    Only the two blocks of the masked Gram ``Q G Q`` it reads are formed (the same products).
    """
    g11 = gram[np.ix_(obs, obs)] * np.outer(w[obs], w[obs])
    scale = ridge * np.trace(g11) / g11.shape[0]
    if not scale > 0:
        return np.zeros((int(miss.sum()), g11.shape[0]))
    factor = cho_factor(g11 + scale * np.eye(g11.shape[0]))  # Cholesky: SPD by the ridge
    pred = cho_solve(factor, gram[np.ix_(obs, miss)] * np.outer(w[obs], w[miss])).T
    return pred * (1.0 / w[miss])[:, None] * w[obs][None, :]


def _sqrt_factor(gram: np.ndarray) -> np.ndarray:
    """F with F Fᵀ = gram (eigh; clipped at 0): stands in for the sample columns in sums of squares."""
    vals, vecs = np.linalg.eigh(gram)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[None, :]


def _solve_group(gram: np.ndarray, g: _Group, p: dict) -> np.ndarray:
    """The combined predictor (n_missing × n_observed) of one window (Eq. 13-14)."""
    miss = g.missing
    obs = ~miss
    rows = np.arange(g.length)
    miss_rows = rows[miss]
    sigma = float(p["sigma"])
    if p["mask"] == "frame" and miss_rows.size > _MAX_FRAME_MASKS:
        g.info["mask"] = f"span ({miss_rows.size} missing frames > {_MAX_FRAME_MASKS})"
    if p["mask"] == "frame" and miss_rows.size <= _MAX_FRAME_MASKS:
        # one temporal mask per missing frame (Eq. 7 without the marker index)
        dist = np.abs(rows[None, :] - miss_rows[:, None])
    else:
        # one mask for the whole run: distance to the nearest missing frame, 0 inside (the
        # missing rows either side of each row found by searchsorted: no (rows, missing) table)
        right = np.minimum(np.searchsorted(miss_rows, rows), miss_rows.size - 1)
        left = np.maximum(right - 1, 0)
        dist = np.minimum(np.abs(rows - miss_rows[left]), np.abs(rows - miss_rows[right]))[None, :]
    masks = np.maximum(np.exp(-(dist**2) / sigma**2), 1e-8)  # floor keeps 1/Q finite
    preds = np.empty((masks.shape[0], miss_rows.size, rows.size - miss_rows.size))
    for k, w in enumerate(masks):  # (written in place: no list of them beside the stack; memory)
        preds[k] = _predictor(gram, w, obs, miss, p)
    n = preds.shape[0]
    if n == 1:
        g.info["alpha"] = [1.0]
        return preds[0]
    if p["alpha"] == "own":
        g.info["alpha"] = "own"
        return np.einsum("ggj->gj", preds)  # row g from predictor g
    alpha = np.full(n, 1.0 / n)
    if p["alpha"] == "wls" and n > 1:
        f = _sqrt_factor(gram)
        f1, f2 = f[obs], f[miss]
        base = np.tensordot(alpha, preds, axes=1)
        resid = f2 - base @ f1  # B of Eq. 12 on the factor: B Bᵀ is the residual covariance
        dvals, dvecs = np.linalg.eigh(resid @ resid.T)
        floor = max(dvals.max(), 0.0) * float(p["threshold"])
        if floor > 0:
            dvals = np.maximum(dvals, floor)
            whiten = dvecs.T / np.sqrt(dvals)[:, None]  # W = whitenᵀ whiten
            design = np.empty((whiten.shape[0] * f1.shape[1], n))
            for k, pg in enumerate(preds):  # (column by column: no list beside it; memory)
                design[:, k] = (whiten @ (pg @ f1)).ravel()
            target = (whiten @ f2).ravel()
            # weighted least squares by lstsq (SVD), not normal equations: the predictors are collinear
            sol, *_ = np.linalg.lstsq(design, target, rcond=1e-8)
            if np.isfinite(sol).all():
                alpha = sol
    g.info["alpha"] = np.round(alpha, 4).tolist()
    return np.tensordot(alpha, preds, axes=1)


def _bridge(data: np.ndarray, rows: np.ndarray, columns: np.ndarray | None = None,
            hidden: np.ndarray | None = None) -> np.ndarray:
    """PCHIP through each column's observed samples at ``rows``, holding the first/last observed
    sample beyond them (PCHIP's cubic extrapolation runs off); NaN for a column with none.
    ``columns``: only these columns of ``data``, one result column each (read in place, not
    copied out first: issue 15, memory).  ``hidden`` (data's rows,): rows read as missing."""
    src = np.arange(data.shape[1]) if columns is None else np.asarray(columns)
    out = np.full((rows.size, src.size), np.nan)
    seen = np.isfinite(data) if columns is None else np.isfinite(data)[:, src]
    if hidden is not None:
        seen &= ~hidden[:, None]
    # one interpolator per set of columns observed at the same rows (a marker's x, y, z; markers
    # missing together), not per column: PCHIP works column by column on a 2-D y, same values
    # (on the patterns packed 8 rows to a byte: the same groups, in the same order, from a
    # sixty-fourth of the trial's size)
    _, group = np.unique(np.packbits(seen.T, axis=1), axis=0, return_inverse=True)
    for k in range(int(group.max(initial=-1)) + 1):
        cols = np.flatnonzero(group.ravel() == k)
        at = src[cols]
        ok = np.flatnonzero(seen[:, cols[0]])
        if ok.size == 1:
            out[:, cols] = data[ok[0], at]
        elif ok.size >= 2:
            # only the observed rows around ``rows``' span enter: PCHIP's value between two
            # knots depends on them and one knot beyond each (the slopes there), so the values are
            # those of the whole column's interpolator, without its copy (issue 15: memory)
            k0 = max(int(np.searchsorted(ok, rows.min(), "right")) - 2, 0) if rows.size else 0
            k1 = min(int(np.searchsorted(ok, rows.max(), "left")) + 2, ok.size) if rows.size else ok.size
            near = ok[k0: max(k1, k0 + 2)]
            knots = data[np.ix_(near, at)]
            # a block of rows at a time, of a 64th of the data at most: PCHIP's temporaries are
            # (rows, columns) each, a dozen at once (a short trial's peak memory: issue 15);
            # each value depends on the knots and its own row alone
            step = max(1, min(_BRIDGE_BLOCK, max(256, data.size // 64)) // at.size)
            for r0 in range(0, rows.size, step):
                q = rows[r0: r0 + step]
                inside = pchip_at(near, knots, q)  # (scipy's PCHIP, bit for bit)
                before, after = (q < ok[0])[:, None], (q > ok[-1])[:, None]
                out[r0: r0 + step, cols] = np.where(before, data[ok[0], at],
                                                    np.where(after, data[ok[-1], at], inside))
    return out


def _prefill(data: np.ndarray, lo: int, hi: int, obs_rows: np.ndarray, columns: np.ndarray,
             hidden: np.ndarray | None = None) -> np.ndarray:
    """The window's observed rows of ``data``'s ``columns`` (indices) with any other missing
    sample bridged from its own column (the window's rows taken first: no copy of the columns)."""
    block = data[lo + obs_rows][:, columns]
    bad = np.flatnonzero(~np.isfinite(block).all(axis=0))
    if bad.size:
        block[:, bad] = _bridge(data, lo + obs_rows, columns[bad], hidden)
    return block


def fill_whole_frames(
    trial_mm: Trial, runs: list[tuple[int, int]], training: Sequence[Trial] = (), **params
) -> np.ndarray:
    """Estimate the whole-frame runs of ``trial_mm`` by the Gram-matrix regressor (Eq. 11-14).

    Parameters
    ----------
    trial_mm : the gappy trial, millimetres.
    runs : (first, last) rows, 0-based inclusive, where no labelled marker is observed.
    training : other trials in mm with the same marker columns as ``trial_mm`` (as
        :func:`markerfill.filling.align_training` gives them); a training column with a missing
        sample inside a window is dropped alone.
    **params : see :data:`FRAME_DEFAULTS` (``sigma``, ``margin``, ``reach`` in frames).

    Returns
    -------
    ndarray (frames, markers, 3), mm: estimates at the rows of ``runs`` for every labelled marker
    that is observed somewhere in the trial, NaN elsewhere.  Where the regression is ill-posed
    (too few complete training columns, too few observed frames in the window) the run is bridged
    by PCHIP through each coordinate's observed samples instead (the method's ``Filled.info``
    says where and why).
    """
    out, _ = _fill_whole_frames(trial_mm, runs, training, **params)
    return out


def _fill_whole_frames(trial_mm, runs, training=(), out=None, **params):
    """:func:`fill_whole_frames` and its info; ``out`` (frames, markers, 3): the estimates are
    written there (the rows of ``runs``, the labelled markers; nothing else is touched) instead
    of into a new trial-sized array (issue 15: memory)."""
    unknown = set(params) - set(FRAME_DEFAULTS)
    if unknown:
        raise TypeError(f"fill_whole_frames: unknown parameter(s) {', '.join(sorted(unknown))}")
    p = {**FRAME_DEFAULTS, **params}
    if out is None:
        out = np.full(trial_mm.positions.shape, np.nan)
    runs = [(int(a), int(b)) for a, b in runs]
    for a, b in runs:
        if not 0 <= a <= b < trial_mm.n_frames:
            raise ValueError(f"run ({a}, {b}) is not 0 <= first <= last < {trial_mm.n_frames} (0-based rows)")
    info: dict = {"groups": 0, "bridged": 0}
    if not runs or trial_mm.n_frames == 0:
        return out, info
    data, markers = _columns(trial_mm)
    finite = np.isfinite(data)
    unseen = ~finite.any(axis=1)  # rows where data has no finite value at all
    alive = finite.any(axis=0)  # columns never observed stay NaN: nothing to fill from
    del finite
    target = np.zeros(trial_mm.n_frames, dtype=bool)
    for a, b in runs:
        target[a : b + 1] = True
    # every whole-frame row inside a window is part of its pattern (requested or not)
    whole = unseen | target
    # (source, rows read as missing): the trial itself with its whole-frame rows hidden, not a
    # copy with them NaN (issue 15: memory); a whole-frame row's partial samples (a coordinate
    # or a point of a marker) are no observation
    sources = [(_columns(tr)[0], None) for tr in training]
    if p["use_self"]:
        sources.append((data, whole))
    # every window reads the whole-frame rows as missing (hidden), so ``out`` may be the very
    # array ``data`` views (a caller's own copy: no other), written window by window
    labelled = trial_mm.fillable[markers]
    for g in _groups(whole, runs, int(p["margin"])):
        info["groups"] += 1
        miss_rows = np.flatnonzero(g.missing)
        want = target[g.lo + miss_rows]
        est = _estimate_group(data, alive, sources, g, p, len(training), want, info, whole)
        rows = g.lo + miss_rows[want]
        out[rows[:, None], markers[labelled][None, :]] = est[want].reshape(rows.size, markers.size, 3)[:, labelled]
        del est  # (before the next window's arrays: a window's arrays go with its function's frame)
    return out, info


def _estimate_group(data, alive, sources, g: _Group, p: dict, n_train: int, want: np.ndarray,
                    info: dict, whole: np.ndarray) -> np.ndarray:
    """One window's estimates (missing rows, columns) mm: the regression (Eq. 11-14) where it
    is well posed and finite, each column guarded by its PCHIP bridge, else the bridge."""
    obs_rows = np.flatnonzero(~g.missing)
    miss_rows = np.flatnonzero(g.missing)
    reason = "fewer than 2 observed frames in the window"
    if obs_rows.size >= 2:
        gram, n_cols = _gram(sources, g, p, n_train)
        reason = f"{n_cols} complete training columns (< {_MIN_COLUMNS})"
        if n_cols >= _MIN_COLUMNS and gram is not None:
            pred = _solve_group(gram, g, p)
            del gram
            block = _prefill(data, g.lo, g.hi, obs_rows, np.flatnonzero(alive), whole)
            mean = block.mean(axis=0)
            vals = pred @ (block - mean)
            vals += mean
            del pred
            if alive.all():  # (no copy into a NaN array where every column is alive)
                est = vals
            else:
                est = np.full((miss_rows.size, data.shape[1]), np.nan)
                est[:, alive] = vals
            del vals
            reason = "non-finite regression output"
            if np.isfinite(est[want][:, alive]).all():
                # guard: a column whose estimate strays from its own PCHIP bridge by more
                # than 3x the column's excursion over the window (>= 10 mm) takes the bridge;
                # this catches blow-ups where the column's own gaps had to be prefilled
                bridge = _bridge(data, g.lo + miss_rows, hidden=whole)
                excursion = 3.0 * np.maximum(np.ptp(block, axis=0), 10.0)
                # (by blocks of rows against every column, dead ones at an infinite excursion
                # and NaN estimates: no column copies; the same comparisons)
                limit = np.full(data.shape[1], np.inf)
                limit[alive] = excursion
                stray = np.zeros(data.shape[1], dtype=bool)
                step = max(1, (1 << 12) // data.shape[1])
                for r0 in range(0, est.shape[0], step):
                    off = est[r0: r0 + step] - bridge[r0: r0 + step]
                    stray |= (np.abs(off, out=off) > limit).any(axis=0)
                stray &= alive
                if stray.any():
                    est[:, stray] = bridge[:, stray]
                    info["guarded_columns"] = info.get("guarded_columns", 0) + int(stray.sum())
                info.setdefault("alpha", []).append(g.info.get("alpha"))
                return est
    info["bridged"] += 1
    info.setdefault("bridge_reasons", []).append(f"rows {g.lo}-{g.hi}: {reason}")
    return _bridge(data, g.lo + miss_rows, hidden=whole)


def _gram(sources, g: _Group, p: dict, n_train: int) -> tuple[np.ndarray | None, int]:
    """Window Gram matrix over the complete columns of the training sources, each column
    de-meaned by its mean over the window's observed frames (as the test column is); (None, 0)
    where no column is complete.

    ``sources[:n_train]`` are training trials, the rest the gappy trial itself; each group is
    averaged over its columns and the trial's own group weighs ``self_weight`` times the
    training group (the same motion, next to the gap, is the better teacher: docs/frames.md).
    """
    length = g.length
    obs = ~g.missing
    # the two groups' sums, each made when its first source comes (a (length, length) matrix
    # weighs more than a short trial's positions: no zero matrices beside them; issue 15, memory)
    parts: list[np.ndarray | None] = [None, None]
    counts = [0, 0]
    for i, (src, hidden) in enumerate(sources):
        span = _start_range(src.shape[0], length, g.lo, int(p["reach"]))
        if span is None:
            continue
        part, count = _source_gram(src, length, *span, hidden=hidden)
        if part is None:
            continue
        k = int(i >= n_train)
        if parts[k] is None:
            parts[k] = part  # (0 + part: the same values)
        else:
            parts[k] += part
        counts[k] += count
        del part
    weights = [1.0, float(p["self_weight"])]
    if counts[1] and not weights[1] and not (counts[0] and parts[0].any()):
        gram = parts[1]  # self_weight = 0 and no training columns: the trial's own, unweighted
        gram /= counts[1]
    else:  # Σ part · weight / count, scaled in place (the same products and sum as into zeros)
        scaled = []
        for part, count, weight in zip(parts, counts, weights):
            if count and part is not None:
                part *= weight / count
                scaled.append(part)
        if not scaled:  # no complete window anywhere: nothing to regress on (the caller bridges)
            return None, 0
        gram = scaled[0]
        if len(scaled) == 2:
            gram += scaled[1]
        del scaled
    del parts
    # de-meaning is linear, a -> P a with P = I - 1 wᵀ (w = observed rows / their count), so
    # P G Pᵀ = G - (u 1ᵀ + 1 uᵀ) + (wᵀ u) 1 1ᵀ with u = G w: written over G a block of rows at a
    # time, (u_i + u_j) the same both ways (exactly symmetric), instead of two dense products
    # with P (three more such matrices: a short trial's peak memory; issue 15)
    w = obs / obs.sum()
    u = gram @ w
    c = float(w @ u)
    step = max(1, (1 << 10) // length)  # (rows per block: a block's temporary, not the Gram's size)
    for r0 in range(0, length, step):
        rows = gram[r0: r0 + step]
        rows -= u[r0: r0 + step, None] + u[None, :]
        rows += c
    return gram, counts[0] + counts[1]


@register
class FrameRegressor(FillMethod):
    """Whole-frame gaps by the Gram-matrix regressor (Eq. 11-14); other gaps by a fallback.

    Parameters (frames for lengths): see :data:`FRAME_DEFAULTS`; ``other`` says what happens to
    requested gaps, or parts of gaps, outside whole-frame runs: ``"pchip"`` (default) bridges
    them by PCHIP after the whole frames are filled (so the whole-frame estimates anchor it),
    ``"leave"`` returns them NaN (left missing).
    """

    name = "lwpca-frames"
    summary = "whole-frame gaps by the paper's Gram-matrix frame regressor (Eq. 11-14); PCHIP elsewhere"
    default_edge = "extrapolate"
    uses_training = True
    parameter_constraints = {
        "sigma": Interval(float, 0, None, closed="neither"),
        "margin": Interval(int, 1, None),
        "energy": Interval(float, 0, 1, closed="right"),
        "k": Interval(int, 1, None, none_ok=True),
        "ridge": Interval(float, 0, None),
        "mask": Options("frame", "span"),
        "threshold": Interval(float, 0, 1, closed="right"),
        "alpha": Options("wls", "uniform", "own"),
        "use_self": Options(True, False),
        "self_weight": Interval(float, 0, None),
        "reach": Interval(int, 0, None),
        "other": Options("pchip", "leave"),
    }

    def __init__(
        self,
        sigma=FRAME_DEFAULTS["sigma"],
        margin=FRAME_DEFAULTS["margin"],
        energy=FRAME_DEFAULTS["energy"],
        k=FRAME_DEFAULTS["k"],
        ridge=FRAME_DEFAULTS["ridge"],
        mask=FRAME_DEFAULTS["mask"],
        threshold=FRAME_DEFAULTS["threshold"],
        alpha=FRAME_DEFAULTS["alpha"],
        use_self=FRAME_DEFAULTS["use_self"],
        self_weight=FRAME_DEFAULTS["self_weight"],
        reach=FRAME_DEFAULTS["reach"],
        other="pchip",
    ):
        self.sigma = sigma
        self.margin = margin
        self.energy = energy
        self.k = k
        self.ridge = ridge
        self.mask = mask
        self.threshold = threshold
        self.alpha = alpha
        self.use_self = use_self
        self.self_weight = self_weight
        self.reach = reach
        self.other = other

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        self.validate()
        out = Filled.empty(trial)
        if not gaps:
            return out
        requested = gap_mask(gaps, trial.missing.shape)
        fillable = trial.fillable
        whole = trial.missing[:, fillable].all(axis=1) if fillable.any() else np.zeros(trial.n_frames, bool)
        runs = [(int(a), int(b)) for a, b in _runs(whole) if requested[a : b + 1].any()]
        params = {key: getattr(self, key) for key in FRAME_DEFAULTS}
        info: dict = {"whole-frame runs": len(runs)}
        if runs:
            est, detail = _fill_whole_frames(trial, runs, training, **params)
            take = requested & finite_mask(est)
            out.positions[take] = est[take]
            if detail["bridged"]:
                info["whole-frame runs bridged by PCHIP"] = "; ".join(detail["bridge_reasons"])
        rest = requested & missing_mask(out.positions)
        if rest.any() and self.other == "pchip":
            staged = trial.copy()
            staged.positions[np.isfinite(out.positions)] = out.positions[np.isfinite(out.positions)]
            pieces = [Gap(int(m), int(a), int(b), trial.labels[m]) for m, a, b in _runs(rest.T)]
            bridged = Pchip().fill(staged, pieces).positions
            # a piece at the trial's start or end holds its nearest observed sample: PCHIP's
            # extrapolation over a long edge gap runs off by metres
            n = trial.n_frames
            for piece in pieces:
                if piece.touches_edge(n) and piece.length < n:
                    src = piece.held_row()
                    bridged[piece.first : piece.stop, piece.marker] = staged.positions[src, piece.marker]
            out.positions[rest] = bridged[rest]
            info["other gaps"] = (
                f"{len(pieces)} gap piece(s) outside whole-frame runs bridged by PCHIP (held at the trial's edges)"
            )
        elif rest.any():
            info["other gaps"] = "gap samples outside whole-frame runs left missing (other='leave')"
        out.info = info
        return out
