"""lwpca's refined solver (docs/method.md): every gap piece filled by its own map.

Each piece's predictors are the markers observed through it; it learns from every training
and window row where they and its marker are observed, weighted by closeness in pose to the
piece's frames (:func:`_pose_weights`), in local frames fitted to the marker's most rigid
neighbours (an ensemble of them, :mod:`.local_frames`), and ramped to meet the observed
samples at the gap's edges.  Each filled frame gets an estimated error (:mod:`.confidence`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...constraints import linear_ramp
from ...gaps import runs
from . import confidence as _confidence_model
from .fallbacks import _no_map
from .local_frames import _BodyFrame, _RowFrames, _piece_frames
from .params import _Params
from .plan import _segments
from .solve import _TINY_WEIGHT, _mapping, reach_frames

_POSE_FRAMES = 50  # frames of a gap piece (evenly spaced) that pose distances are measured to



def _solve_own(m: np.ndarray, target: np.ndarray, chunks: list[tuple[np.ndarray, np.ndarray]],
               dist: np.ndarray, p: _Params, info: dict, confidence: np.ndarray | None = None) -> np.ndarray:
    """The refined solve of one window: every gap (or piece of a gap) filled by its own map.

    For a piece of a gap (marker j, rows a..b), the predictors are the markers observed through
    it; the training rows are every chunk row and every row of the window itself where j and
    those predictors are observed (observed entries only: nothing of the gap reaches it).  The
    rows are expressed in the piece's frame (``p.frame``), de-meaned, weighted by the mask
    (temporal distance to a..b, skeleton distance to j) and regressed through the eigenspaces
    as in Eq. 1-2; the fill is ramped to the observed edges.  Returns (L, n, 3), NaN elsewhere;
    ``confidence`` (L, n), if given, receives the estimated error of each filled entry (mm).
    """
    L, n = m.shape[:2]
    out = np.full(m.shape, np.nan)
    miss = np.isnan(m).any(axis=2)
    xs, rs = [], []
    frames_per_row = []  # frames of training data each row stands for (thinned chunks: the step)
    for arr, idx in chunks:  # rows keep their window row: self chunks lie outside the window
        xs.append(arr)
        rs.append(idx)
        frames_per_row.append(np.full(idx.size, idx[1] - idx[0] if idx.size > 1 else 1))
    xs.append(m)
    rs.append(np.arange(L))
    frames_per_row.append(np.ones(L, dtype=int))
    x_all = np.concatenate(xs)
    r_all = np.concatenate(rs)
    n_frames_row = np.concatenate(frames_per_row)
    obs = ~np.isnan(x_all).any(axis=2)
    rows_frames = _RowFrames(x_all, obs, x_all.shape[0] - L)
    for j, a, b in runs(miss.T):
        if not target[a: b + 1, j].any():
            continue
        pieces = _segments(miss, j, a, b, p.min_segment) if p.min_segment else [(j, a, b)]
        for _, a0, b0 in pieces:
            if not target[a0: b0 + 1, j].any():
                continue
            got = _fill_piece(m, miss, x_all, r_all, obs, n_frames_row, dist, p, j, a, b, a0, b0, rows_frames, info)
            if got is not None:
                vals, sd = got
                sel = target[a0: b0 + 1, j]
                out[a0: b0 + 1, j][sel] = vals[sel]
                if confidence is not None:
                    confidence[a0: b0 + 1, j][sel] = sd[sel]
    return out



def _fill_piece(m, miss, x_all, r_all, obs, n_frames_row, dist, p, j, a, b, a0, b0, rows_frames, info):
    """Fill rows a0..b0 of marker j (a piece of the gap a..b): ((b0-a0+1, 3) mm, the estimated
    error of each row, mm) or None."""
    L = m.shape[0]
    cand = ~miss[a0: b0 + 1].any(axis=0)  # predictors: observed through the whole piece
    cand[j] = False
    rj = obs[:, j]
    if math.isfinite(p.sigma_t):
        # the piece's training rows are those its temporal mask reaches (weight above _TINY_WEIGHT):
        # the others would never enter its Gram, and skipping them keeps its mean and pose scale local
        reach = reach_frames(p.sigma_t)
        rj = rj & (r_all > a0 - reach) & (r_all < b0 + reach)
    if rj.sum() < 8 or not cand.any():
        return _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    frac = obs[rj].mean(axis=0)
    cand &= frac >= 0.5  # a predictor the training rows rarely show would cost most rows
    if p.sigma_s_rich is not None and n_frames_row[rj].sum() >= p.rich_rows:
        # enough training rows for the marker afford more predictors: a wider spatial mask
        p = dataclasses.replace(p, sigma_s=p.sigma_s_rich)
    if math.isfinite(p.sigma_s) and p.min_weight > 0:
        # markers whose spatial weight is negligible are left out (the mask zeroes them anyway):
        # fewer columns, a much smaller eigenproblem; the nearest 4 always stay
        near = np.exp(-(dist[j] / p.sigma_s) ** 2) >= p.min_weight
        order = np.argsort(np.where(cand, dist[j], np.inf), kind="stable")[:4]
        near[order] = True
        cand &= near
    colsu = np.flatnonzero(cand | (np.arange(cand.size) == j))
    jp = int(np.searchsorted(colsu, j))
    rows = rj & obs[:, colsu].all(axis=1)
    if rows.sum() < 8:
        return _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    x = x_all[np.ix_(np.flatnonzero(rows), colsu)]
    ridx = r_all[rows]
    seg = m[a0: b0 + 1, colsu]
    # edge rows (observed j next to the gap) for the ramp: only at the gap's real edges
    edges = []
    for side, e0, at_edge in ((-1, a0 - 1, a0 == a), (1, b0 + 1, b0 == b)):
        er = []
        e = e0
        while at_edge and 0 <= e < L and not miss[e, j] and len(er) < p.edge_frames:
            if not miss[e, colsu].any():
                er.append(e)
            e += side
        edges.append((er, not at_edge))  # not at_edge: a cut inside the gap
    erows = edges[0][0] + edges[1][0]
    test = np.concatenate([seg, m[erows][:, colsu]]) if erows else seg
    nt = seg.shape[0]

    xl, tl, frames = _piece_frames(x, test, nt, jp, colsu, p, info)

    nm = colsu.size
    d = 3 * nm
    n_members = xl.shape[0]
    c3 = slice(3 * jp, 3 * jp + 3)
    keep = np.ones(d, dtype=bool)  # every coordinate but marker j's
    keep[c3] = False
    dt = np.maximum(np.maximum(a0 - ridx, ridx - b0), 0).astype(float)
    trow = np.exp(-(dt / p.sigma_t) ** 2) if math.isfinite(p.sigma_t) else np.ones(ridx.size)
    sm = np.exp(-(dist[j, colsu] / p.sigma_s) ** 2) if math.isfinite(p.sigma_s) else np.ones(nm)
    sw = np.repeat(sm, 3)
    # every member at once: (M, rows, 3 x markers), de-meaned in its own frame
    xf = xl.reshape(n_members, -1, d)
    mu = xf.mean(axis=1)  # (M, d)
    xc = xf - mu[:, None]
    tc = tl.reshape(n_members, -1, d) - mu[:, None]
    tc[:, :, c3] = 0.0
    if p.sigma_pose is not None:  # measured in the first member's frame, shared by the others
        trow = trow * _pose_weights((xc[0] * sw)[:, keep], (tc[0, :nt: max(1, nt // _POSE_FRAMES)] * sw)[:, keep], p.sigma_pose)
    use = trow > _TINY_WEIGHT
    if use.sum() < 8:
        return None
    xu, t2 = (xc, trow ** 2) if use.all() else (xc[:, use], trow[use] ** 2)  # no copy when all rows count
    # Grams of A_w = T X S and Ã_w = T Z S (Z: X with marker j zeroed) from C = Xᵀ T² X, per member
    ga = np.matmul((xu * t2[:, None]).transpose(0, 2, 1), xu)
    ga *= sw[:, None] * sw[None, :]
    fills = []
    resid = np.nan
    maps = _mapping(ga, ga * (keep[:, None] * keep[None, :]), ga * keep[:, None], p.energy)
    for k, (u, ut, tmat) in enumerate(maps):
        rj = ut @ (tmat @ u[c3].T)  # the three columns of R = Ũ T Uᵀ that give marker j
        pred = (tc[k] * sw[None, :]) @ rj + mu[k, c3]
        vals = pred[:nt]
        if k == 0:  # the model's weighted error on its own training rows (for the confidence)
            res = xu[0][:, c3] - (xu[0][:, keep] * sw[keep]) @ rj[keep]
            resid = float(np.sqrt((t2 @ np.einsum("ij,ij->i", res, res)) / t2.sum()))
        if p.ramp:
            offs = []
            pos = nt
            for er, inner in edges:
                if er:
                    obs_local = tl[k, pos: pos + len(er), jp]
                    offs.append((obs_local - pred[pos: pos + len(er)]).mean(axis=0))
                    pos += len(er)
                else:
                    # a cut inside the gap: fade to 0 there; the trial's edge: one-sided
                    offs.append(np.zeros(3) if inner else None)
            vals = linear_ramp(vals, offs[0], offs[1], p.ramp_decay)
        fills.append(vals)
    stack = np.stack(fills)  # (M, nt, 3) in each member's frame
    if frames is not None:
        c_t, rot = frames
        stack = stack[:, :, None, :]
        if rot is not None:
            stack = np.matmul(stack, rot[:, :nt].transpose(0, 1, 3, 2))
        stack = (stack + c_t[:, :nt])[:, :, 0]
    mean = stack.mean(axis=0)
    spread = np.sqrt(((stack - mean) ** 2).sum(axis=2).mean(axis=0))  # (nt,), 0 with one member
    rows = np.arange(nt, dtype=float)
    tau = np.full(nt, np.inf)  # frames to the nearest observed edge of the piece
    if edges[0][0]:
        tau = np.minimum(tau, rows + 1.0)
    if edges[1][0]:
        tau = np.minimum(tau, nt - rows)
    return mean, _confidence_model._piece_confidence(spread, resid, tau)



def _pose_weights(xt: np.ndarray, tt: np.ndarray, sigma: float) -> np.ndarray:
    """Locality in pose: each training row (``xt``, masked, weighted coordinates) weighs
    exp(-d²/(σ² median d²)), d = its distance to the nearest frame of the piece (``tt``)."""
    # min over the piece's frames of |x - t|² = |x|² + min(|t|² - 2 x·t), one pass over (rows, frames)
    g = xt @ tt.T
    g *= -2.0
    g += np.einsum("ij,ij->i", tt, tt)[None, :]
    d2 = np.maximum(g.min(axis=1) + np.einsum("ij,ij->i", xt, xt), 0.0)
    return np.exp(-d2 / (max(float(np.median(d2)), 1e-12) * sigma ** 2))
