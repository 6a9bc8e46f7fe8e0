"""The paper's solve (Kieu et al. 2022, Eq. 7-10) of one local window.

For each gap g a linear map R^g = Ũ^g T^g U^gᵀ (3n x 3n) from a row with the gap zeroed to
the full row is learnt from the training rows weighted by the mask Q^g (a Gaussian of the
temporal distance to the gap, ``sigma_t`` frames, and of the skeleton distance to the gap's
marker, ``sigma_s`` mm); the maps are blended with the α of Eq. 9 and applied to the gappy
window (Eq. 10).  :func:`_mapping` (Eq. 1-2) is shared with the refined solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...constraints import linear_ramp
from ...gaps import runs
from .local_frames import _BodyFrame, _neighbours, _rigid_subset
from .params import _Params
from .plan import _segments

_TINY_WEIGHT = 1e-8  # training rows whose temporal weight is below this are skipped


def reach_frames(sigma_t: float) -> float:
    """Frames from a gap within which the temporal weight exp(-(dt/sigma_t)²) stays above
    :data:`_TINY_WEIGHT` (4.3 sigma_t for 1e-8): rows further away never train it."""
    return sigma_t * math.sqrt(math.log(1.0 / _TINY_WEIGHT))


# -- eigenspaces -------------------------------------------------------------------------------
def _principal(gram: np.ndarray, energy: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Eigenvectors and eigenvalues of a Gram matrix (3n x 3n), descending, and the k whose
    eigenvalues reach ``energy`` of their sum.

    The eigen-decomposition of the small symmetric Gram matrix (LAPACK syevd) rather than an SVD
    of the tall data: only the leading, well-separated directions are kept, so the squared
    conditioning does not reach them, and it is several times faster.
    """
    vals, vecs = np.linalg.eigh(gram)  # LAPACK syevd, with less call overhead than scipy's
    return _descending(vals, vecs, energy)


def _descending(vals: np.ndarray, vecs: np.ndarray, energy: float) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`_principal` from ``eigh``'s ascending result."""
    vals, vecs = np.clip(vals[::-1], 0.0, None), vecs[:, ::-1]
    total = vals.sum()
    if total <= 0:
        return vecs, vals, 0
    k = int(np.searchsorted(np.cumsum(vals) / total, energy - 1e-12) + 1)
    return vecs, vals, min(k, vals.size)



def _eigh_pairs(ga: np.ndarray, gz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``eigh`` of the Grams ``ga`` (M, d, d) and ``gz`` (M, d, d) in one LAPACK loop: (values
    (2M, d) ascending, vectors (2M, d, d)), ``ga``'s first.  Every map's eigendecompositions go
    through here (what ``bench.speed.floor`` records the shapes of)."""
    return np.linalg.eigh(np.concatenate([ga, gz]))



def _mapping(ga: np.ndarray, gz: np.ndarray, gza: np.ndarray, energy: float):
    """Eigenspaces U (of ``ga`` = AᵀA) and Ũ (of ``gz`` = ÃᵀÃ), the same k for both, and the
    k x k map T = argmin ||Ã Ũ T - A U|| (Eq. 2), from ``gza`` = ÃᵀA: (U, Ũ, T).

    The columns of Ã Ũ are orthogonal with squared norms λ̃, so the least-squares solution is a
    diagonal division (pseudo-inverse below 1e-12 λ̃_max): exact and as stable as lstsq.
    Stacked Grams (M, d, d) give a list of M maps, every ``eigh`` in one LAPACK loop.
    """
    if ga.ndim == 2:
        return _mapping(ga[None], gz[None], gza[None], energy)[0]
    m = ga.shape[0]
    vals, vecs = _eigh_pairs(ga, gz)
    # :func:`_descending` of all 2M at once (the same values: a row's sum and cumsum are the 1-D
    # ones, and counting the fractions below ``energy`` is searchsorted on a sorted row)
    lam = np.clip(vals[:, ::-1], 0.0, None)
    vecs = vecs[:, :, ::-1]
    total = lam.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        below = np.cumsum(lam, axis=1) / total[:, None] < energy - 1e-12
    ks = np.where(total > 0, np.minimum(np.count_nonzero(below, axis=1) + 1, lam.shape[1]), 0).tolist()
    maps = []
    for i in range(m):
        k = max(ks[i], ks[m + i], 1)
        u, ut, lam_z = vecs[i][:, :k], vecs[m + i][:, :k], lam[m + i][:k]
        inv = np.where(lam_z > 1e-12 * max(lam_z[0], 1e-300), 1.0 / np.maximum(lam_z, 1e-300), 0.0)
        maps.append((u, ut, inv[:, None] * (ut.T @ gza[i] @ u)))
    return maps



def _assemble(m: np.ndarray, miss: np.ndarray, chunks):
    """Training rows (N, n_kept, 3) mm, the window row each stands for, and the kept markers.

    Rows: every chunk row, plus the window's own complete rows.  Kept markers: those observed
    in at least half of these rows; rows lacking one of them are dropped (rows, not chunks).
    None when fewer than 8 rows remain.
    """
    L = m.shape[0]
    rows_x, rows_i = [], []
    for arr, idx in chunks:
        keep = (idx >= 0) & (idx < L)
        rows_x.append(arr[keep])
        rows_i.append(idx[keep])
    own = ~miss[:, ~miss.all(axis=0)].any(axis=1)  # complete, ignoring markers never seen here
    rows_x.append(m[own])
    rows_i.append(np.flatnonzero(own))
    x = np.concatenate(rows_x)
    ridx = np.concatenate(rows_i)
    if x.shape[0] == 0:
        return None
    seen = ~np.isnan(x).any(axis=2)
    avail = seen.mean(axis=0) >= 0.5
    good = seen[:, avail].all(axis=1)
    if good.sum() < 8 or not avail.any():
        return None
    cols = np.flatnonzero(avail)
    return x[good][:, cols], ridx[good], cols



def _solve_window(m: np.ndarray, target: np.ndarray, chunks: list[tuple[np.ndarray, int]],
                  dist: np.ndarray, p: _Params, info: dict, assembled=None) -> np.ndarray:
    """Fill the ``target`` entries (L, n) of one local window ``m`` (L, n, 3) mm, NaN = missing.

    ``chunks``: training arrays (L_c, n, 3) mm with the window row their row 0 stands for.
    The window's own complete rows are added as training rows.  Returns (L, n, 3), NaN where
    not filled.
    """
    L, n = m.shape[:2]
    out = np.full(m.shape, np.nan)
    miss = np.isnan(m).any(axis=2)
    if assembled is None:
        assembled = _assemble(m, miss, chunks)
        if assembled is None:
            return out
    if p.frame == "local" and p.focus is None:
        # one solve per target marker, each in a frame fitted to that marker's rigid neighbours
        for j in np.flatnonzero(target.any(axis=0)):
            tj = np.zeros_like(target)
            tj[:, j] = target[:, j]
            vals = _solve_window(m, tj, chunks, dist, dataclasses.replace(p, focus=int(j)), info, assembled)
            out[:, j] = vals[:, j]
        return out
    x, ridx, cols = assembled
    nm = cols.size
    mw = m[:, cols]
    mmiss = miss[:, cols]
    tgt = target[:, cols]
    # frame of reference
    frame_t = frame_x = None
    if p.frame != "global":
        ref = ~mmiss.any(axis=0)
        need = 1 if p.frame == "centroid" else 3
        if p.frame == "local":
            fj = int(np.searchsorted(cols, p.focus))
            if fj < nm and cols[fj] == p.focus:
                ref = _neighbours(x, ref, fj, p.ref_markers or 4)
        elif p.ref_markers is not None and ref.sum() > p.ref_markers:
            ref = _rigid_subset(mw, ref, p.ref_markers)
        if ref.sum() >= need:
            bf = _BodyFrame(p.frame, ref, np.where(np.isnan(mw), 0.0, mw))
            frame_t = bf.fit(np.where(np.isnan(mw), 0.0, mw))
            frame_x = bf.fit(x)
            mw = bf.to_local(mw, frame_t)
            x = bf.to_local(x, frame_x)
        else:
            info.setdefault("frame", []).append("too few markers observed throughout: global frame")

    d = nm * 3
    xf = x.reshape(-1, d)
    mu = xf.mean(axis=0)
    xc = xf - mu
    mc = np.where(np.repeat(mmiss, 3, axis=1), 0.0, mw.reshape(L, d) - mu)
    pat_rows = np.repeat(mmiss[ridx], 3, axis=1)  # the window's missing pattern at each row

    # gaps inside the window (runs of missing per marker); only those that matter
    found = runs(mmiss.T)
    if p.alpha == "own":
        found = [g for g in found if tgt[g[1]: g[2] + 1, g[0]].any()]
        if p.pattern == "span" and p.min_segment:
            found = [seg for g in found for seg in _segments(mmiss, *g, p.min_segment)]
    if len(found) == 0:
        return out
    rr = np.arange(L)
    dd = dist[np.ix_(cols, cols)]
    models = []
    for j, a, b in found:
        dt = np.maximum(np.maximum(a - rr, rr - b), 0).astype(float)
        tw = np.exp(-(dt / p.sigma_t) ** 2) if math.isfinite(p.sigma_t) else np.ones(L)
        sm = np.exp(-(dd[j] / p.sigma_s) ** 2) if math.isfinite(p.sigma_s) else np.ones(nm)
        sw = np.repeat(sm, 3)
        trow = tw[ridx]
        use = trow > _TINY_WEIGHT
        xu, t2 = xc[use], trow[use] ** 2
        # every product below comes from the weighted Gram matrix C = Xᵀ diag(t²) X (3n x 3n):
        # with S = diag(s), A_w = T X S and Ã_w = T Z S, where Z zeroes columns of X
        c = (xu * t2[:, None]).T @ xu
        ga = c * sw[:, None] * sw[None, :]                      # A_wᵀ A_w
        span_miss = np.repeat(mmiss[a: b + 1].any(axis=0), 3)  # markers missing in the gap's rows
        if p.pattern == "span":  # every training row gets the markers missing in the gap's rows
            keep = ~span_miss
            gz = ga * keep[:, None] * keep[None, :]            # Ã_wᵀ Ã_w
            gza = ga * keep[:, None]                           # Ã_wᵀ A_w
        else:  # the paper: only this gap applied, to the training rows inside its frame span
            inside = (ridx[use] >= a) & (ridx[use] <= b)
            xi = xu[inside]
            cin = ((xi * t2[inside, None]).T @ xi) * sw[:, None] * sw[None, :]
            hit = np.zeros(d, dtype=bool)
            hit[3 * j: 3 * j + 3] = True
            gz = ga - cin * (hit[:, None] | hit[None, :])
            gza = ga - cin * hit[:, None]
        u, ut, tmat = _mapping(ga, gz, gza, p.energy)
        models.append((j, a, b, tw, sw, ut @ tmat @ u.T, span_miss))

    if p.alpha == "eq9":
        alpha = _alpha_eq9(xc, ridx, pat_rows, models, p.threshold)
        fill_c = np.zeros((L, d))
        qsum = np.zeros((L, d))
        for (j, a, b, tw, sw, rg, _), al in zip(models, alpha):
            q = tw[:, None] * sw[None, :]
            fill_c += al * ((q * mc) @ rg)
            qsum += q
        est = fill_c / np.maximum(qsum, 1e-300)  # Q̄ >= 1 at every gap entry (its own Q is 1)
    else:
        est = np.full((L, d), np.nan)
        for j, a, b, tw, sw, rg, span_miss in models:
            c3 = slice(3 * j, 3 * j + 3)
            xin = mc[a: b + 1] * ~span_miss[None, :] if p.pattern == "span" else mc[a: b + 1]
            est[a: b + 1, c3] = (xin * sw[None, :]) @ rg[:, c3]

    est = est + mu
    local = est.reshape(L, nm, 3)
    if p.ramp:
        for j, a, b, tw, sw, rg, span_miss in models:
            c3 = slice(3 * j, 3 * j + 3)
            offsets = []
            # offset = observed minus model, averaged over the observed frames next to each
            # edge (up to ``edge_frames``, stopping at the next missing sample)
            for side in (-1, 1):
                e = a - 1 if side < 0 else b + 1
                rows = []
                while 0 <= e < L and not mmiss[e, j] and len(rows) < p.edge_frames:
                    rows.append(e)
                    e += side
                if not rows:
                    # inside the same gap (a segment boundary): fade to the neighbour, 0 offset
                    inner = 0 <= e < L and mmiss[e, j]
                    offsets.append(np.zeros(3) if inner else None)
                    continue
                xin = mc[rows].copy()
                xin[:, c3] = 0.0
                if p.pattern == "span":
                    xin[:, span_miss] = 0.0
                if p.alpha == "eq9":
                    pred = sum(al * ((tw_[rows, None] * xin * sw_) @ rg_[:, c3])
                               for (_, _, _, tw_, sw_, rg_, _), al in zip(models, alpha))
                    pred = pred / sum(tw_[rows, None] * sw_[c3] for (_, _, _, tw_, sw_, _, _) in models)
                else:
                    pred = (xin * sw) @ rg[:, c3]
                offsets.append(((mw[rows, j] - mu[c3]) - pred).mean(axis=0))
            local[a: b + 1, j] = linear_ramp(local[a: b + 1, j], offsets[0], offsets[1])
    if frame_t is not None:
        local = _BodyFrame.to_global(local, frame_t)
    res = np.full((L, nm, 3), np.nan)
    res[tgt] = local[tgt]
    out[:, cols] = res
    return out



def _alpha_eq9(xc, ridx, pat_rows, models, threshold):
    """α of Eq. 9: weighted least squares over the training residuals with the mask Q̄ and W.

    Every gap applied to the training rows (Ã, Eq. 4).  Map g works in masked coordinates: its
    prediction P_g = (Q^g ∘ Ã) R^g estimates Q^g ∘ A, so Σ α_g P_g is compared with Q̄ ∘ A,
    Q̄ = Σ_g Q^g (and the fill divides by Q̄: a mask-weighted blend of the gaps' maps, which
    is α = 1 when every map is exact).  W: inverse eigenvalues of the covariance of the Eq. 8
    residual B = Σ_g (Q^g ∘ A - P_g), floored at ``threshold`` times the largest.  Solved by
    lstsq on the stacked, whitened residual columns (no normal equations).
    """
    z = np.where(pat_rows, 0.0, xc)
    n_rows, d = xc.shape
    qbar = np.zeros((n_rows, d))
    preds = []
    resid = np.zeros((n_rows, d))
    for j, a, b, tw, sw, rg, _ in models:
        q = tw[ridx][:, None] * sw[None, :]
        qbar += q
        pg = (q * z) @ rg
        preds.append(pg)
        resid += q * xc - pg
    vals, vecs = np.linalg.eigh(resid.T @ resid)
    vals = np.maximum(vals, threshold * max(vals.max(), 1e-300))
    w_half = (vecs / np.sqrt(vals)) @ vecs.T
    y = ((xc * qbar) @ w_half).ravel()
    design = np.stack([(pg @ w_half).ravel() for pg in preds], axis=1)
    # lstsq on unit-norm columns, singular values below 1e-6 of the largest cut: a gap whose
    # model barely touches the training residual gets no wild coefficient
    scale = np.linalg.norm(design, axis=0)
    scale[scale == 0] = 1.0
    return np.linalg.lstsq(design / scale, y, rcond=1e-6)[0] / scale
