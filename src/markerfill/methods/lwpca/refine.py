"""lwpca's refined solver (docs/method.md): every gap piece filled by its own map.

Each piece's predictors are the markers observed through it; it learns from every training
and window row where they and its marker are observed, weighted by closeness in pose to the
piece's frames (:func:`_pose_weights`), in local frames fitted to the marker's most rigid
neighbours (an ensemble of them, :mod:`.local_frames`), and ramped to meet the observed
samples at the gap's edges.  Each filled frame gets an estimated error (:mod:`.confidence`).
"""

from __future__ import annotations

import math

import numpy as np

from ...constraints import observed_mask, ramp_weights
from ...gaps import runs
from . import confidence as _confidence_model
from . import kernels as _kernels
from .fallbacks import _no_map
from .local_frames import _BodyFrame, _RowFrames, _piece_frames
from .params import _Params
from .plan import _segments, _StackedRows
from .solve import _TINY_WEIGHT, _eigh_pairs, _mapping, reach_frames

_POSE_FRAMES = 50  # frames of a gap piece (evenly spaced) that pose distances are measured to



def _solve_own(m: np.ndarray, target: np.ndarray, chunks: list[tuple[np.ndarray, np.ndarray]],
               dist: np.ndarray, p: _Params, info: dict, confidence: np.ndarray | None = None,
               trial_rows: tuple[np.ndarray, int] | None = None, out: np.ndarray | None = None,
               out_row: int = 0, seen: np.ndarray | None = None, lean: bool = False) -> np.ndarray:
    """The refined solve of one window: every gap (or piece of a gap) filled by its own map.

    For a piece of a gap (marker j, rows a..b), the predictors are the markers observed through
    it; the training rows are every chunk row and every row of the window itself where j and
    those predictors are observed (observed entries only: nothing of the gap reaches it).  The
    rows are expressed in the piece's frame (``p.frame``), de-meaned, weighted by the mask
    (temporal distance to a..b, skeleton distance to j) and regressed through the eigenspaces
    as in Eq. 1-2; the fill is ramped to the observed edges.  Returns (L, n, 3), NaN elsewhere;
    ``confidence`` (L, n), if given, receives the estimated error of each filled entry (mm).
    ``trial_rows`` (the trial's positions, the window's first frame): where ``m`` and the
    trial's own chunks come from, so their rows are gathered from there, not copied
    (:class:`.plan._StackedRows`).  ``out`` (L, n, 3): the fill is written there instead of
    into a new array (the rows whose three coordinates are all filled, with their confidence:
    what a caller would copy; issue 15, memory) and returned.  ``out_row``: ``out`` and
    ``confidence`` hold the window's rows from this one on (as many as they have; every target
    row among them): the fill of the rows they do not hold is not written.  ``lean``: the
    acceptance step's re-run (beside the checks' context): on a short trial its pieces' rows are
    gathered again by each member and marker by marker rather than held (:meth:`.plan._StackedRows.short_gather`;
    a few ms, the same values).
    """
    L, n = m.shape[:2]
    direct = out is not None
    if not direct:
        out = np.full(m.shape, np.nan)
    miss = ~observed_mask(m)
    rs = []
    frames_per_row = []  # frames of training data each row stands for (thinned chunks: the step)
    for arr, idx in chunks:  # rows keep their window row: self chunks lie outside the window
        rs.append(idx)
        frames_per_row.append(np.full(idx.size, idx[1] - idx[0] if idx.size > 1 else 1))
    rs.append(np.arange(L))
    frames_per_row.append(np.ones(L, dtype=int))
    x_all = _StackedRows(chunks, m, trial_rows, seen)  # every chunk row, then the window's
    x_all.lean = lean
    r_all = np.concatenate(rs)
    n_frames_row = np.concatenate(frames_per_row)
    obs = x_all.observed()
    counts = _ColumnCounts(obs)
    rows_frames = _RowFrames(x_all, obs, x_all.shape[0] - L)
    for j, a, b in runs(miss.T):
        if not target[a: b + 1, j].any():
            continue
        pieces = _segments(miss, j, a, b, p.min_segment) if p.min_segment else [(j, a, b)]
        for _, a0, b0 in pieces:
            if not target[a0: b0 + 1, j].any():
                continue
            got = _fill_piece(m, miss, x_all, r_all, obs, n_frames_row, dist, p, j, a, b, a0, b0, rows_frames, info,
                              counts)
            if got is not None:
                vals, sd = got
                r0, r1 = max(a0, out_row), min(b0 + 1, out_row + out.shape[0])  # the rows out holds
                if r0 >= r1:
                    continue
                vals, sd = vals[r0 - a0: r1 - a0], sd[r0 - a0: r1 - a0]
                sel = target[r0: r1, j]
                if direct:
                    sel = sel & ~np.isnan(vals).any(axis=1)
                out[r0 - out_row: r1 - out_row, j][sel] = vals[sel]
                if confidence is not None:
                    confidence[r0 - out_row: r1 - out_row, j][sel] = sd[sel]
    return out



class _ColumnCounts:
    """How many of a set of rows each column of a boolean (rows, columns) mask is True in:
    ``among(rows)`` = ``np.count_nonzero(mask[rows], axis=0)``, exactly, from the mask packed 8
    rows to a byte once (a popcount per byte: ~10x faster than counting a gathered copy, and a
    sixty-fourth of its memory; issue 15, per-gap cost)."""

    def __init__(self, mask: np.ndarray):
        self.mask = mask
        self.packed = np.packbits(mask.T, axis=1) if hasattr(np, "bitwise_count") else None  # (numpy >= 2)

    def among(self, rows: np.ndarray) -> np.ndarray:
        if self.packed is None:
            return np.count_nonzero(self.mask[rows], axis=0)
        return np.bitwise_count(self.packed & np.packbits(rows)).sum(axis=1, dtype=np.int64)



def _edge_rows(miss, j, colsu, e0, side, limit):
    """Rows of the observed run of marker j next to a gap edge (from row ``e0`` going ``side``,
    stopping at its next missing sample or the window's end) where every column of ``colsu``
    is observed too: the first ``limit`` of them, nearest first."""
    L = miss.shape[0]
    found: list[int] = []
    span = 4 * limit
    while 0 <= e0 < L and len(found) < limit:
        e1 = min(e0 + span, L) if side > 0 else max(e0 - span, -1)
        rows = np.arange(e0, e1, side)
        stop = np.flatnonzero(miss[rows, j])
        if stop.size:
            rows = rows[: stop[0]]
        ok = rows[~miss[np.ix_(rows, colsu)].any(axis=1)]
        found += ok[: limit - len(found)].tolist()
        if stop.size:
            break
        e0, span = e1, 2 * span
    return found



def _fill_piece(m, miss, x_all, r_all, obs, n_frames_row, dist, p, j, a, b, a0, b0, rows_frames, info, counts):
    """Fill rows a0..b0 of marker j (a piece of the gap a..b): ((b0-a0+1, 3) mm, the estimated
    error of each row, mm) or None.

    The arithmetic of every value is fixed (fills are compared by hash across reorganisations,
    benchmarks/speed_hashes.py); what is arranged for speed is only how many arrays are built:
    the piece's training and test rows gathered in one pass, the masked coordinates of the pose
    weights reused by the residual, the members' ramps applied together."""
    L = m.shape[0]
    cand = ~miss[a0: b0 + 1].any(axis=0)  # predictors: observed through the whole piece
    cand[j] = False
    rj = obs[:, j]
    if math.isfinite(p.sigma_t):
        # the piece's training rows are those its temporal mask reaches (weight above _TINY_WEIGHT):
        # the others would never enter its Gram, and skipping them keeps its mean and pose scale local
        reach = reach_frames(p.sigma_t)
        rj = rj & (r_all > a0 - reach) & (r_all < b0 + reach)
    n_rj = int(np.count_nonzero(rj))
    if n_rj < 8 or not cand.any():
        return _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    # a predictor the training rows rarely show would cost most rows: kept where seen in at least
    # half of them (counts: 2 c >= n is the exact test of c / n >= 0.5)
    cand &= 2 * counts.among(rj) >= n_rj  # (counts: the window's _ColumnCounts of obs)
    sigma_s = p.sigma_s
    if p.sigma_s_rich is not None and n_frames_row[rj].sum() >= p.rich_rows:
        # enough training rows for the marker afford more predictors: a wider spatial mask
        sigma_s = p.sigma_s_rich
    if math.isfinite(sigma_s) and p.min_weight > 0:
        # markers whose spatial weight is negligible are left out (the mask zeroes them anyway):
        # fewer columns, a much smaller eigenproblem; the nearest 4 always stay
        near = np.exp(-(dist[j] / sigma_s) ** 2) >= p.min_weight
        order = np.argsort(np.where(cand, dist[j], np.inf), kind="stable")[:4]
        near[order] = True
        cand &= near
    cand[j] = True
    colsu = np.flatnonzero(cand)
    jp = int(np.searchsorted(colsu, j))
    rows = rj & obs[:, colsu].all(axis=1)
    n_x = int(np.count_nonzero(rows))
    if n_x < 8:
        cand[j] = False
        return _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    ridx = r_all[rows]
    # edge rows (observed j next to the gap) for the ramp: only at the gap's real edges
    edges = [(_edge_rows(miss, j, colsu, a0 - 1, -1, p.edge_frames) if a0 == a else [], a0 != a),
             (_edge_rows(miss, j, colsu, b0 + 1, 1, p.edge_frames) if b0 == b else [], b0 != b)]
    erows = edges[0][0] + edges[1][0]
    nt = b0 - a0 + 1
    # the training rows, then the piece's rows and its edge rows (the window m is x_all's tail),
    # gathered in one pass: (rows, markers, 3) mm
    start = x_all.shape[0] - L
    at = np.concatenate([np.flatnonzero(rows), np.arange(start + a0, start + b0 + 1),
                         np.asarray(erows, dtype=np.intp) + start])
    # (a C-ordered copy, as x_all[np.ix_(rows, colsu)] gives: the layout of what BLAS is handed
    # decides its rounding, so every array below keeps the layout it always had)
    both = x_all.gather(at, colsu)
    x, test = both[:n_x], both[n_x:]
    # (members' arrays above an eighth of the trial's positions are worked one at a time; the
    # pose weights' products in blocks of an eighth of the window's stacked rows)
    budget = x_all.shape[0] * x_all.shape[1] * 3 // 8
    # (members worked one at a time gather a short trial's rows again instead of holding them
    # between them: issue 15, memory; :meth:`.plan._StackedRows.short_gather`; members stacked up to a quarter of
    # the trial's positions: on a trial of 1 000 frames or more their arrays are not its peak, and
    # one call for all members costs less than one each)
    regather = ((lambda cols=None: x_all.gather(at, colsu if cols is None else colsu[cols]))
                if x_all.short_gather(both.size) else None)
    members = _piece_frames(x, test, nt, jp, colsu, p, info, both=both, lazy=True, regather=regather,
                            budget=max(budget, x_all.trial_values // 8), stacked=x_all.trial_values // 4)
    frames = members.frames
    del both, x, test

    nm = colsu.size
    d = 3 * nm
    n_members = members.count
    c3 = slice(3 * jp, 3 * jp + 3)
    keep = np.ones(d, dtype=bool)  # every coordinate but marker j's
    keep[c3] = False
    dt = np.maximum(np.maximum(a0 - ridx, ridx - b0), 0).astype(float)
    trow = np.exp(-(dt / p.sigma_t) ** 2) if math.isfinite(p.sigma_t) else np.ones(ridx.size)
    sm = np.exp(-(dist[j, colsu] / sigma_s) ** 2) if math.isfinite(sigma_s) else np.ones(nm)
    sw = np.repeat(sm, 3)
    # the members in groups (all at once, or one at a time where their arrays are large: issue
    # 15, memory), each (m, rows, 3 x markers) de-meaned in its own frame, in place; the pose
    # weights are measured in the first member's frame and shared by the others
    mus, tcs, t_edges, grams = [], [], [], []
    c0 = t2 = use = None
    n_use = 0
    whole = members.whole
    kern = None if whole is None else _kernels.get()  # (the compiled kernels made the members' rows)
    for g0, g1 in members.groups:
        xl, tl = members.rows(g0, g1)
        if g1 == members.count:
            members.rows = None  # the gathered rows and their frames, no longer needed (memory)
        t_edges.append(tl[:, nt:, jp].copy())  # the edge rows' observed marker j, in each frame
        if kern is not None:
            # the members' means (the same sums); their test rows and the first member's training
            # rows (the pose weights') de-meaned in place, the others' as they are weighed below
            flat = whole.reshape(n_members, -1, d)
            mu = np.empty((n_members, d))
            kern.center(flat, n_x, 1, mu)
            xc, tc = flat[:, :n_x], flat[:, n_x:]
        else:
            xc = xl.reshape(g1 - g0, -1, d)
            mu = xc.mean(axis=1)  # (m, d)
            xc -= mu[:, None]
            tc = tl.reshape(g1 - g0, -1, d) - mu[:, None]
        tc[:, :, c3] = 0.0
        del xl, tl
        if g0 == 0:
            if p.sigma_pose is not None:
                # measured in the first member's frame on the masked, weighted coordinates (the
                # weights folded into the test rows: no masked copy of the training rows)
                w2 = sw * sw * keep
                trow = trow * _pose_weights(xc[0], tc[0, :nt: max(1, nt // _POSE_FRAMES)], w2, p.sigma_pose, budget)
            use = trow > _TINY_WEIGHT
            n_use = int(np.count_nonzero(use))
            if n_use < 8:
                return None
            t1 = trow if n_use == use.size else trow[use]
            t2 = t1 ** 2
        if kern is not None:
            # the rows that count, de-meaned, scaled by their weight and moved to the front in
            # place, in one pass (the same operations; each row is read before any row after it
            # is written)
            shift = mu.copy()
            shift[0] = 0.0  # (the first member's rows: de-meaned already)
            kern.weighted_rows(xc, np.flatnonzero(use), t1, shift, xc)
            xu = xc[:, :n_use]
        elif n_use == use.size:
            xu = xc  # no copy when all rows count
        elif g1 - g0 == 1:
            # the rows that count, moved to the front in place (the same values and layout as
            # the copy xc[:, use], without a second array of that size)
            xc[0, :n_use] = xc[0][use]
            xu = xc[:, :n_use]
        else:
            xu = xc[:, use]
        del xc
        # Grams of A_w = T X S and Ã_w = T Z S (Z: X with marker j zeroed) from C = (T X)ᵀ (T X):
        # the rows scaled by their weight in place (no weighted copy: issue 15, memory), the
        # product of a matrix with its own transpose (BLAS syrk: half the work of a general one)
        if kern is None:
            xu *= t1[:, None]
        grams.append(np.stack([xk.T @ xk for xk in xu]) if xu.shape[0] > 1 else (xu[0].T @ xu[0])[None])
        if g0 == 0:
            c0 = grams[0][0].copy()  # the first member's Gram before the spatial weights (its residual)
        del xu
        mus.append(mu)
        tcs.append(tc)
    mu = np.concatenate(mus) if len(mus) > 1 else mus[0]
    tc = np.concatenate(tcs) if len(tcs) > 1 else tcs[0]
    t_edge = np.concatenate(t_edges) if len(t_edges) > 1 else t_edges[0]
    ga = np.concatenate(grams) if len(grams) > 1 else grams[0]
    del mus, tcs, t_edges, grams  # (the parts, once joined: a tiny trial's peak, issue 15)
    ga *= sw[:, None] * sw[None, :]
    tcw = tc  # the test rows weighted in place (the same products, no second array)
    tcw *= sw
    del tc
    if kern is not None:
        # the eigendecompositions as _mapping runs them, then every map and prediction compiled
        vals, vecs = _eigh_pairs(ga, ga * (keep[:, None] * keep[None, :]))
        rjs, pred = np.empty((n_members, d, 3)), np.empty((n_members, tcw.shape[1], 3))
        kern.regress(vals, vecs, ga, keep, 3 * jp, p.energy, tcw, mu, rjs, pred)
    else:
        maps = _mapping(ga, ga * (keep[:, None] * keep[None, :]), _KeptRows(ga, keep), p.energy)
        # the three columns of R = Ũ T Uᵀ that give marker j, and each member's prediction
        # (M, nt + edge rows, 3) in its own frame
        rjs = np.stack([ut @ (tmat @ u[c3].T) for u, ut, tmat in maps])
        pred = np.stack([tcw[k] @ rjs[k] + mu[k, c3] for k in range(n_members)])
    # the model's weighted error on its own training rows (for the confidence), first member:
    # T res = T X A with A = E_j - S_keep R_j (E_j: marker j's coordinates), so
    # Σ |T res|² = trace(Aᵀ C A) from the member's Gram C = (T X)ᵀ (T X): the rows need not
    # be kept until the map is known (issue 15, memory)
    amat = rjs[0] * -(sw * keep)[:, None]
    amat[c3] += np.eye(3)
    resid = float(np.sqrt(max(float(np.einsum("ij,ij->", amat, c0 @ amat)), 0.0) / t2.sum()))
    if kern is not None and p.ramp and frames is not None and frames[1] is not None:
        # the ramp, the frames turned back, the ensemble's mean and spread: one compiled pass
        n_b, n_a = len(edges[0][0]), len(edges[1][0])
        use_b, use_a = bool(n_b or edges[0][1]), bool(n_a or edges[1][1])
        wb, wa = ramp_weights(nt, use_b, use_a, p.ramp_decay)
        mean, spread = np.empty((nt, 3)), np.empty(nt)
        kern.finish(pred, t_edge, nt, n_b, n_a, wb, wa, use_b, use_a, frames[0], frames[1], mean, spread)
        return mean, _confidence_model._piece_confidence(spread, resid, _edge_distance(nt, edges))
    stack = pred[:, :nt]
    if p.ramp:
        offs = []
        pos = nt
        for er, inner in edges:
            if er:
                offs.append([(t_edge[k, pos - nt: pos - nt + len(er)] - pred[k, pos: pos + len(er)]).mean(axis=0)
                             for k in range(n_members)])
                pos += len(er)
            else:
                # a cut inside the gap: fade to 0 there; the trial's edge: one-sided
                offs.append(np.zeros((n_members, 3)) if inner else None)
        stack = _ramp_members(stack, offs[0], offs[1], p.ramp_decay)
    if frames is not None:
        c_t, rot = frames
        stack = stack[:, :, None, :]
        if rot is not None:
            stack = np.matmul(stack, rot[:, :nt].transpose(0, 1, 3, 2))
        stack = (stack + c_t[:, :nt])[:, :, 0]
    mean = stack.mean(axis=0)
    spread = np.sqrt(((stack - mean) ** 2).sum(axis=2).mean(axis=0))  # (nt,), 0 with one member
    return mean, _confidence_model._piece_confidence(spread, resid, _edge_distance(nt, edges))



def _edge_distance(nt: int, edges) -> np.ndarray:
    """(nt,) frames from each row of a piece to its nearest observed edge (inf: none)."""
    steps = np.arange(nt, dtype=float)
    tau = np.full(nt, np.inf)
    if edges[0][0]:
        tau = np.minimum(tau, steps + 1.0)
    if edges[1][0]:
        tau = np.minimum(tau, nt - steps)
    return tau



class _KeptRows:
    """``(g * keep[:, None])[i]`` of Grams ``g`` (M, d, d), made when read: the (d, d) product
    of one member at a time, after the eigendecompositions that :func:`.solve._mapping` runs
    first (not an (M, d, d) array beside them: a short trial's peak, issue 15); the same values
    and layout."""

    def __init__(self, g: np.ndarray, keep: np.ndarray):
        self._g, self._keep = g, keep[:, None]

    def __getitem__(self, i: int) -> np.ndarray:
        return self._g[i] * self._keep



def _ramp_members(values, before, after, decay):
    """:func:`markerfill.constraints.linear_ramp` of every member's fill at once: ``values``
    (M, rows, 3) mm, ``before`` / ``after`` one offset (3,) per member or None (that side
    unknown); the same arithmetic per element."""
    wb, wa = ramp_weights(values.shape[1], before is not None, after is not None, decay)
    out = values.copy()
    for wt, off in ((wb, before), (wa, after)):
        if off is not None:
            out += wt[None, :, None] * np.asarray(off, dtype=float)[:, None, :]
    return out



def _pose_weights(x: np.ndarray, tt: np.ndarray, w: np.ndarray, sigma: float, budget: int = 1 << 17) -> np.ndarray:
    """Locality in pose: each training row of ``x`` (rows, d) weighs exp(-d²/(σ² median d²)),
    d² = min over the piece's frames ``tt`` (frames, d) of Σ w (x - t)² (``w`` (d,): the squared
    spatial weights, 0 on the gap marker's coordinates).  ``budget``: float64 values of the
    (rows, frames) products held at once."""
    # Σ w (x - t)² = Σ w x² + (Σ w t² - 2 Σ w x t): the products in blocks of rows, so that the
    # (rows, frames) matrix stays small (issue 15, memory)
    tw = tt * w
    tt2 = np.einsum("ij,ij->i", tw, tt)
    near = np.empty(x.shape[0])
    block = x.shape[0] if x.shape[0] * tt.shape[0] <= budget else max(16, budget // max(tt.shape[0], 1))
    kern = _kernels.get() if tt.shape[0] else None
    for r0 in range(0, x.shape[0], block):
        if kern is not None:  # (the compiled pass: the minimum and Σ w x² at once, then d² below)
            kern.pose_distances(tw @ x[r0: r0 + block].T, tt2, x[r0: r0 + block], w, near[r0: r0 + block])
            continue
        g = x[r0: r0 + block] @ tw.T
        g *= -2.0
        g += tt2[None, :]
        near[r0: r0 + block] = g.min(axis=1)
    d2 = near if kern is not None else np.maximum(near + np.einsum("ij,j,ij->i", x, w, x), 0.0)
    return np.exp(-d2 / (max(_median(d2), 1e-12) * sigma ** 2))



def _median(v: np.ndarray) -> float:
    """``np.median`` of a finite 1-D array, its arithmetic (the middle value, or the mean of the
    two middle values) without its generic machinery: the same bits, a third of the time."""
    n = v.size
    lo, hi = (n - 1) // 2, n // 2
    part = np.partition(v, [lo, hi] if lo != hi else hi)
    return float(part[hi]) if lo == hi else float((part[lo] + part[hi]) / 2.0)
