"""Locally weighted PCA regression (Kieu et al. 2022, Eq. 7-10) for marker gaps.

The motion matrix has one row per frame and 3 columns per marker (mm).  For each gap g (one
marker, a run of frames) the paper learns, from training data with the same gap applied, a
linear map R^g = Ũ^g T^g U^gᵀ (3n x 3n) from a row with the gap zeroed to the full row, after
weighting the training data by a mask Q^g that is largest at the gap: a Gaussian of the
temporal distance (frames from a row to the gap's frame span, 0 inside it, scale ``sigma_t``
frames) and the spatial distance (shortest path on the skeleton graph between the row's
marker and the gap's marker, scale ``sigma_s`` mm).  The gaps' maps are combined with
coefficients α from a weighted least squares (Eq. 9) and applied to the gappy matrix (Eq. 10).

Real trials are solved window by window: gap samples within ``flank`` frames of each other
form a cluster, a cluster is cut into pieces of at most ``window`` frames, and each piece is
solved in its own local window (the piece plus ``flank`` frames each side) with training
chunks of the same length, so the cost grows linearly with trial length and number of gaps.

``refine=False`` is the paper's method as written (global coordinates, each gap's map learnt
with only that gap applied, maps blended by α from Eq. 9).  ``refine=True`` (default) adds the
measured refinements documented in docs/method.md: each gap (cut where the set of other
missing markers changes) filled by its own map, learnt from every training row and window row
where its predictors are observed (weighted by closeness in pose to the gap's frames), in a
local frame fitted to the gap marker's three most rigid neighbours, and ramped to meet the
observed samples at the gap's edges.
"""

from __future__ import annotations

import itertools
import math
import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..bodyframe import rotations_onto
from ..constraints import linear_ramp
from ..gaps import Gap, runs
from ..skeleton import skeleton_for
from ..trial import Trial
from .base import FillMethod, Filled, Interval, Options, register

__all__ = ["LWPCA", "marker_distances"]

_TINY_WEIGHT = 1e-8  # training rows whose temporal weight is below this are skipped
_UNREACHABLE = 1e5  # mm: skeleton distances from this on mean "no path"
_POSE_FRAMES = 50  # frames of a gap piece (evenly spaced) that pose distances are measured to


# -- spatial distances ------------------------------------------------------------------------
def marker_distances(trial: Trial, training: Sequence[Trial] = ()) -> np.ndarray:
    """(markers, markers) mm: shortest-path distances on the trial's skeleton graph.

    Uses :func:`markerfill.skeleton.skeleton_for`, with the training trials for the marker
    pairs the trial never shows together (a marker missing throughout gets its edges from
    them).  Unreachable pairs get a huge distance (weight 0).
    """
    return np.array(skeleton_for(trial, training=training).distances(), dtype=float)


# -- body frames ------------------------------------------------------------------------------
def _rigid_order(x: np.ndarray, ref: np.ndarray, j: int) -> np.ndarray:
    """Reference markers (indices into ``ref``) by how little their distance to marker ``j``
    varies over the training rows ``x`` (F, n, 3), most rigid first: j's own segment first."""
    idx = np.flatnonzero(ref & (np.arange(ref.size) != j))
    step = max(1, x.shape[0] // 400)
    dist = np.linalg.norm(x[::step, idx] - x[::step, j: j + 1], axis=2)
    return idx[np.argsort(dist.std(axis=0), kind="stable")]


def _neighbours(x: np.ndarray, ref: np.ndarray, j: int, count: int) -> np.ndarray:
    """Mask of the ``count`` most rigid reference markers of marker ``j`` (:func:`_rigid_order`)."""
    out = np.zeros_like(ref)
    out[_rigid_order(x, ref, j)[:count]] = True
    return out


def _rigid_subset(pos: np.ndarray, ref: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` reference markers most rigidly tied together (mask over markers).

    Seed: the marker whose distances to all others vary least over the frames (the trunk);
    then the markers whose distance to the seed varies least.
    """
    idx = np.flatnonzero(ref)
    step = max(1, pos.shape[0] // 100)
    p = pos[::step, idx]
    dist = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
    spread = dist.std(axis=0)
    seed = int(np.argmin(spread.mean(axis=1)))
    chosen = idx[np.argsort(spread[seed], kind="stable")[:count]]
    out = np.zeros_like(ref)
    out[chosen] = True
    return out


class _RowFrames:
    """Local frames of every training and window row (``x_all``), fitted once per set of
    reference markers and shared by every gap piece that uses the same set.

    A frame depends only on its row and its reference markers, so the pieces of one gap, and
    gaps whose markers share neighbours, reuse one fit instead of refitting their rows.  The
    template (any fixed shape of the set: its first complete row) only fixes a constant
    rotation of the frame, which the regression is invariant to.
    """

    def __init__(self, x_all: np.ndarray, obs: np.ndarray, window_start: int):
        self.x_all, self.obs, self.window_start = x_all, obs, window_start
        self._cache: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def frames(self, markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centroids (N, 1, 3), rotations (N, 3, 3)) of all rows on ``markers`` (indices);
        NaN on rows where one of them is missing."""
        key = tuple(int(k) for k in markers)
        if key not in self._cache:
            pts = self.x_all[:, list(key)]
            ok = self.obs[:, list(key)].all(axis=1)
            c = np.full((pts.shape[0], 1, 3), np.nan)
            rot = np.full((pts.shape[0], 3, 3), np.nan)
            if ok.any():
                p = pts[ok]
                cc = (sum(p[:, k] for k in range(p.shape[1])) / p.shape[1])[:, None]  # (mean: slow on small axes)
                c[ok] = cc
                rot[ok] = rotations_onto(p - cc, p[0] - cc[0])
            self._cache[key] = (c, rot)
        return self._cache[key]


class _BodyFrame:
    """Per-frame origin and rotation fitted to reference markers (observed in every row).

    ``mode``: "centroid" (origin only) or "body" (origin and Kabsch rotation onto the
    reference shape of the test window's first frame).  ``to_local`` / ``to_global`` act on (F, n, 3).
    """

    def __init__(self, mode: str, ref: np.ndarray, test: np.ndarray):
        self.mode, self.ref = mode, ref
        pts = test[:, ref]
        c = pts.mean(axis=1, keepdims=True)
        self.template = None
        if mode != "centroid":
            # any fixed reference shape defines the same frame up to one constant rotation:
            # the window's first frame (observed there, by construction)
            self.template = (pts - c)[0]

    def fit(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        pts = pos[:, self.ref]
        c = pts.mean(axis=1, keepdims=True)
        if self.template is None:
            return c, None
        return c, rotations_onto(pts - c, self.template)

    @staticmethod
    def to_local(pos: np.ndarray, frame) -> np.ndarray:
        c, rot = frame
        out = pos - c
        return out if rot is None else np.matmul(out, rot)

    @staticmethod
    def to_global(local: np.ndarray, frame) -> np.ndarray:
        c, rot = frame
        out = local if rot is None else np.matmul(local, rot.transpose(0, 2, 1))
        return out + c


# -- eigenspaces -------------------------------------------------------------------------------
def _principal(gram: np.ndarray, energy: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Eigenvectors and eigenvalues of a Gram matrix (3n x 3n), descending, and the k whose
    eigenvalues reach ``energy`` of their sum.

    The eigen-decomposition of the small symmetric Gram matrix (LAPACK syevd) rather than an SVD
    of the tall data: only the leading, well-separated directions are kept, so the squared
    conditioning does not reach them, and it is several times faster.
    """
    vals, vecs = np.linalg.eigh(gram)  # LAPACK syevd, with less call overhead than scipy's
    vals, vecs = np.clip(vals[::-1], 0.0, None), vecs[:, ::-1]
    total = vals.sum()
    if total <= 0:
        return vecs, vals, 0
    k = int(np.searchsorted(np.cumsum(vals) / total, energy - 1e-12) + 1)
    return vecs, vals, min(k, vals.size)


def _mapping(ga: np.ndarray, gz: np.ndarray, gza: np.ndarray, energy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenspaces U (of ``ga`` = AᵀA) and Ũ (of ``gz`` = ÃᵀÃ), the same k for both, and the
    k x k map T = argmin ||Ã Ũ T - A U|| (Eq. 2), from ``gza`` = ÃᵀA.

    The columns of Ã Ũ are orthogonal with squared norms λ̃, so the least-squares solution is a
    diagonal division (pseudo-inverse below 1e-12 λ̃_max): exact and as stable as lstsq.
    """
    u, _, ka = _principal(ga, energy)
    ut, lam_z, kt = _principal(gz, energy)
    k = max(ka, kt, 1)
    u, ut, lam_z = u[:, :k], ut[:, :k], lam_z[:k]
    inv = np.where(lam_z > 1e-12 * max(lam_z[0], 1e-300), 1.0 / np.maximum(lam_z, 1e-300), 0.0)
    return u, ut, inv[:, None] * (ut.T @ gza @ u)


@dataclass
class _Params:
    sigma_t: float
    sigma_s: float
    energy: float
    threshold: float
    frame: str
    alpha: str
    pattern: str
    ramp: bool
    edge_frames: int = 1
    ref_markers: int | None = None
    min_segment: int = 0
    ensemble: int = 1
    min_weight: float = 0.0
    sigma_pose: float | None = None
    ramp_decay: float | None = None
    focus: int | None = None  # frame "local": the marker whose neighbours define the frame
    sigma_s_rich: float | None = None
    rich_rows: int = 0
    train_step: int = 1
    rigid_fallback: bool = False


def _segments(mmiss: np.ndarray, j: int, a: int, b: int, min_len: int) -> list[tuple[int, int, int]]:
    """Cut the gap (marker j, rows a..b) where the set of other missing markers changes.

    Each piece gets a model that uses every marker observed through it, instead of only those
    observed through the whole gap.  Pieces shorter than ``min_len`` frames are merged into a
    neighbour (their missing sets are united), shortest first.
    """
    pat = mmiss[a: b + 1]
    change = np.flatnonzero((pat[1:] != pat[:-1]).any(axis=1)) + 1  # first row of a new piece
    cuts = [0, *change.tolist(), b - a + 1]
    while len(cuts) > 2:
        lengths = np.diff(cuts)
        i = int(np.argmin(lengths))
        if lengths[i] >= min_len:
            break
        # drop the cut shared with the shorter neighbour
        if i == 0:
            del cuts[1]
        elif i == len(lengths) - 1:
            del cuts[-2]
        else:
            del cuts[i if lengths[i - 1] <= lengths[i + 1] else i + 1]
    return [(j, a + c0, a + c1 - 1) for c0, c1 in zip(cuts[:-1], cuts[1:])]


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

    x_rows = np.flatnonzero(rows)
    t_rows = np.concatenate([np.arange(a0, b0 + 1), np.asarray(erows, dtype=int)])
    members = _piece_frames(x, test, nt, jp, colsu, x_rows, t_rows, rows_frames, p, info)

    nm = colsu.size
    d = 3 * nm
    c3 = slice(3 * jp, 3 * jp + 3)
    keep = np.ones(d, dtype=bool)  # every coordinate but marker j's
    keep[c3] = False
    dt = np.maximum(np.maximum(a0 - ridx, ridx - b0), 0).astype(float)
    trow_t = np.exp(-(dt / p.sigma_t) ** 2) if math.isfinite(p.sigma_t) else np.ones(ridx.size)
    sm = np.exp(-(dist[j, colsu] / p.sigma_s) ** 2) if math.isfinite(p.sigma_s) else np.ones(nm)
    sw = np.repeat(sm, 3)
    fills = []
    resid = np.nan
    pose_w = None
    for x_l, test_l, frame in members:
        xf = x_l.reshape(-1, d)
        mu = xf.mean(axis=0)
        xc = xf - mu
        tc = test_l.reshape(-1, d) - mu
        tc[:, c3] = 0.0
        trow = trow_t
        if p.sigma_pose is not None:
            if pose_w is None:  # measured in the first member's frame, shared by the others
                pose_w = _pose_weights((xc * sw)[:, keep], (tc[:nt: max(1, nt // _POSE_FRAMES)] * sw)[:, keep], p.sigma_pose)
            trow = trow_t * pose_w
        use = trow > _TINY_WEIGHT
        if use.sum() < 8:
            continue
        xu, t2 = xc[use], trow[use] ** 2
        # Grams of A_w = T X S and Ã_w = T Z S (Z: X with marker j zeroed) from C = Xᵀ T² X
        c = (xu * t2[:, None]).T @ xu
        ga = c * sw[:, None] * sw[None, :]
        gz = ga * keep[:, None] * keep[None, :]
        gza = ga * keep[:, None]
        u, ut, tmat = _mapping(ga, gz, gza, p.energy)
        rj = ut @ (tmat @ u[c3].T)  # the three columns of R = Ũ T Uᵀ that give marker j
        pred = (tc * sw[None, :]) @ rj + mu[c3]
        vals = pred[:nt]
        if not fills:  # the model's weighted error on its own training rows (for the confidence)
            res = xu[:, c3] - (xu[:, keep] * sw[keep]) @ rj[keep]
            resid = float(np.sqrt((t2 @ np.einsum("ij,ij->i", res, res)) / t2.sum()))
        if p.ramp:
            offs = []
            pos = nt
            for er, inner in edges:
                if er:
                    obs_local = test_l[pos: pos + len(er), jp]
                    offs.append((obs_local - pred[pos: pos + len(er)]).mean(axis=0))
                    pos += len(er)
                else:
                    # a cut inside the gap: fade to 0 there; the trial's edge: one-sided
                    offs.append(np.zeros(3) if inner else None)
            vals = linear_ramp(vals, offs[0], offs[1], p.ramp_decay)
        if frame is not None:
            c_t, rot = frame
            vals = _BodyFrame.to_global(vals[:, None, :], (c_t[:nt], None if rot is None else rot[:nt]))[:, 0]
        fills.append(vals)
    if not fills:
        return None
    stack = np.stack(fills)
    mean = stack.mean(axis=0)
    spread = np.sqrt(((stack - mean) ** 2).sum(axis=2).mean(axis=0))  # (nt,), 0 with one member
    rows = np.arange(nt, dtype=float)
    tau = np.full(nt, np.inf)  # frames to the nearest observed edge of the piece
    if edges[0][0]:
        tau = np.minimum(tau, rows + 1.0)
    if edges[1][0]:
        tau = np.minimum(tau, nt - rows)
    return mean, _piece_confidence(spread, resid, tau)


def _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info):
    """A piece that no map can be learnt for (under 8 training rows): the rigid-body fill if
    ``p.rigid_fallback``, else left, saying what would fill it."""
    if p.rigid_fallback:
        return _rigid_fallback(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    info.setdefault("left", []).append(
        "gap pieces whose marker fewer than 8 training frames show (with the markers seen "
        "through the piece) were left: give training trials that have it (--train), or "
        "--option rigid_fallback=true for a rigid-body fill")
    return None


def _rigid_fallback(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info):
    """A piece with too few training rows for a map (under 8): carry marker j rigidly with the
    3 markers nearest to it on the skeleton that are observed through the piece and seen with
    it somewhere, at its mean position in their frame over the rows where all four are seen
    (the classic rigid-body fill), ramped to the observed edges.  ((rows, 3) mm, NaN: no error
    estimate) or None when no such 3 markers exist."""
    L = m.shape[0]
    common = obs[:, j].copy()
    chosen: list[int] = []
    for k in np.flatnonzero(cand)[np.argsort(dist[j, cand], kind="stable")]:
        both = common & obs[:, k]
        if both.any():
            common = both
            chosen.append(int(k))
            if len(chosen) == 3:
                break
    if len(chosen) < 3:
        return None
    markers = np.array(sorted(chosen))
    c_all, rot_all = rows_frames.frames(markers)
    seen = np.flatnonzero(common & np.isfinite(rot_all).all(axis=(1, 2)))
    if seen.size == 0:
        return None
    local = _BodyFrame.to_local(x_all[seen][:, [j]], (c_all[seen], rot_all[seen]))
    shape = local.mean(axis=0)  # (1, 3): the marker in its neighbours' frame

    def carried(rows: np.ndarray) -> np.ndarray:
        at = rows + rows_frames.window_start
        return _BodyFrame.to_global(np.broadcast_to(shape, (rows.size, 1, 3)), (c_all[at], rot_all[at]))[:, 0]

    vals = carried(np.arange(a0, b0 + 1))
    offs = []
    for e, at_edge in ((a0 - 1, a0 == a), (b0 + 1, b0 == b)):
        if not at_edge:
            offs.append(np.zeros(3))  # a cut inside the gap: fade to 0 there
        elif 0 <= e < L and obs[e + rows_frames.window_start, j]:
            offs.append(m[e, j] - carried(np.array([e]))[0])
        else:
            offs.append(None)  # the trial's edge: one-sided
    offs = [None if o is not None and not np.isfinite(o).all() else o for o in offs]
    vals = linear_ramp(vals, offs[0], offs[1], p.ramp_decay) if p.ramp else vals
    if not np.isfinite(vals).all():
        return None
    info.setdefault("fallback", []).append(
        "rigid-body fill (marker carried with its 3 nearest neighbours) where fewer than 8 "
        "training frames show the marker; no error estimate there")
    return vals, np.full(vals.shape[0], np.nan)


def _confidence_features(spread, resid, tau) -> np.ndarray:
    """The inputs of :func:`_piece_confidence` as one row per gap frame (for calibration):
    spread, resid, tau."""
    return np.column_stack([spread, np.full(spread.size, resid), tau])


#: the confidence model's coefficients: log sd = c0 + c1 log(spread + 0.5) + c2 log(resid + 0.5)
#: + c3 log(1 - exp(-tau / 20) + 0.02) + c4 [no observed edge]; fitted by least squares on
#: log errors (each gap weighted equally, then scaled so that the median gap's RMS error equals
#: its RMS estimate) on seed 7 by
#: ``python benchmarks/confidence.py`` (docs/confidence.md: its check on other seeds)
_CONFIDENCE = (0.362, 0.711, 0.54, 0.27, 0.348)
_CONFIDENCE_EDGE_FRAMES = 20.0


def _piece_confidence(spread, resid, tau) -> np.ndarray:
    """Estimated 3-D error (mm, RMS) of each frame of a piece's fill.

    An empirical model of three things the fill knows: how much the ensemble's local frames
    disagree at that frame (``spread``, mm), how well the map fits its own training rows
    (``resid``, mm), and how far the frame is from an observed edge of the piece (``tau``,
    frames; the ramp pins the fill there).  The edge offsets' size and the gap length were tried
    as inputs and added nothing (seed 7, benchmarks/confidence.py).
    """
    c0, c1, c2, c3, c4 = _CONFIDENCE
    near = 1.0 - np.exp(-tau / _CONFIDENCE_EDGE_FRAMES)  # 1 where tau is inf
    log_sd = (c0 + c1 * np.log(spread + 0.5) + c2 * np.log(resid + 0.5) + c3 * np.log(near + 0.02)
              + c4 * np.isinf(tau))
    return np.exp(log_sd)


def _pose_weights(xt: np.ndarray, tt: np.ndarray, sigma: float) -> np.ndarray:
    """Locality in pose: each training row (``xt``, masked, weighted coordinates) weighs
    exp(-d²/(σ² median d²)), d = its distance to the nearest frame of the piece (``tt``)."""
    # min over the piece's frames of |x - t|² = |x|² + min(|t|² - 2 x·t), one pass over (rows, frames)
    g = xt @ tt.T
    g *= -2.0
    g += np.einsum("ij,ij->i", tt, tt)[None, :]
    d2 = np.maximum(g.min(axis=1) + np.einsum("ij,ij->i", xt, xt), 0.0)
    return np.exp(-d2 / (max(float(np.median(d2)), 1e-12) * sigma ** 2))


def _subsets(available: int, size: int, count: int) -> list[tuple[int, ...]]:
    """The first ``count`` sets of ``size`` ranks out of ``available``, most rigid first:
    (0, 1, 2), then the sets that add rank 3 ((0, 1, 3), (0, 2, 3), (1, 2, 3)), then rank 4, ..."""
    out: list[tuple[int, ...]] = []
    for top in range(size - 1, available):
        for rest in itertools.combinations(range(top), size - 1):
            out.append((*rest, top))
            if len(out) == count:
                return out
    return out


def _piece_frames(x, test, nt, jp, colsu, x_rows, t_rows, rows_frames, p, info):
    """The members of a piece's fill: [(training rows, test rows, frame of the test rows)],
    rows (F, markers, 3) in the member's frame.  One member per frame: the global frame, the
    "body" or "centroid" frame, or, for "local", one per set of the gap marker's rigid
    neighbours (``p.ref_markers`` of them; ``p.ensemble`` sets, see :func:`_subsets`)."""
    if p.frame == "global":
        return [(x, test, None)]
    ref = np.arange(colsu.size) != jp
    if p.frame == "local":
        order = _rigid_order(x, ref, jp)
        size = p.ref_markers or 3
        members = []
        for ranks in _subsets(order.size, size, p.ensemble):
            markers = colsu[np.sort(order[list(ranks)])]
            c_all, rot_all = rows_frames.frames(markers)
            frame = (c_all[t_rows + rows_frames.window_start], rot_all[t_rows + rows_frames.window_start])
            members.append((_BodyFrame.to_local(x, (c_all[x_rows], rot_all[x_rows])),
                            _BodyFrame.to_local(test, frame), frame))
        if members:
            return members
    else:
        need = 1 if p.frame == "centroid" else 3
        if p.ref_markers is not None and ref.sum() > p.ref_markers:
            ref = _rigid_subset(np.where(np.isnan(test[:nt]), 0.0, test[:nt]), ref, p.ref_markers)
        if ref.sum() >= need:
            bf = _BodyFrame("centroid" if p.frame == "centroid" else "body", ref, test[:nt])
            frame = bf.fit(test)
            return [(bf.to_local(x, bf.fit(x)), bf.to_local(test, frame), frame)]
    info.setdefault("frame", []).append("too few predictors for a body frame: global frame")
    return [(x, test, None)]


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


# -- planning ----------------------------------------------------------------------------------
def _plan(target: np.ndarray, flank: int, window: int) -> list[tuple[int, int, int, int]]:
    """Local windows (w0, w1, p0, p1): solve rows w0:w1, keep the fill of target rows p0:p1.

    Target rows of all markers are merged when their flanks overlap; a merged run longer than
    ``window`` frames is cut into pieces of at most ``window`` frames.
    """
    n = target.shape[0]
    rows = target.any(axis=1)
    if not rows.any():
        return []
    grown = np.zeros(n + 1, dtype=int)
    for a, b in runs(rows):
        grown[max(a - flank, 0)] += 1
        grown[min(b + flank + 1, n)] -= 1
    cover = np.cumsum(grown)[:n] > 0
    plan = []
    for c0, c1 in runs(cover):
        # the target rows inside the cluster, cut into pieces
        t_rows = np.flatnonzero(rows[c0: c1 + 1]) + c0
        lo, hi = int(t_rows[0]), int(t_rows[-1]) + 1
        n_pieces = max(1, math.ceil((hi - lo) / window))
        edges = np.linspace(lo, hi, n_pieces + 1).round().astype(int)
        for p0, p1 in zip(edges[:-1], edges[1:]):
            plan.append((max(p0 - flank, 0), min(p1 + flank, n), int(p0), int(p1)))
    return plan


def _chunks_for(length: int, w0: int, w1: int, sources: list[np.ndarray], self_pos: np.ndarray | None,
                cols_needed: np.ndarray, n_chunks: int, true_offsets: bool,
                step: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Training chunks (array, the window row each of its rows stands for) for rows w0:w1.

    Training trials: consecutive chunks of ``length`` frames (a shorter trial whole), the
    ``n_chunks`` where the window's target markers are observed most often, placed on the
    window's rows as the paper places its training samples (offset 0).  The gappy trial itself:
    the ``n_chunks`` chunks nearest to the window on either side, never overlapping it, placed
    at their true frame offset (``true_offsets``, so the temporal mask weighs real time) or at 0.
    """
    cands = []
    for order, pos in enumerate(sources):
        f = pos.shape[0]
        starts = [0] if f <= length else list(range(0, f - length + 1, length))
        if f > length and starts[-1] != f - length:
            starts.append(f - length)
        for st in starts:
            arr = pos[st: st + length]
            score = float((~np.isnan(arr[:, cols_needed]).any(axis=2)).mean())
            if score > 0:
                cands.append((-score, order, st, arr))
    cands.sort(key=lambda c: c[:3])
    # every ``step``-th frame of a training trial's chunk (consecutive frames are near copies)
    out = [(arr[::step], np.arange(0, arr.shape[0], step)) for *_, arr in cands[:n_chunks]]
    if self_pos is not None:
        f = self_pos.shape[0]
        near = []
        for k in range(1, n_chunks + 1):
            for st, en in ((w0 - k * length, w0 - (k - 1) * length), (w1 + (k - 1) * length, w1 + k * length)):
                st, en = max(st, 0), min(en, f)
                if en - st >= 8:
                    near.append((k, st, en))
        for _, st, en in sorted(near)[:n_chunks]:
            out.append((self_pos[st:en], np.arange(en - st) + (st - w0 if true_offsets else 0)))
    return out


def _fill_whole_frames(trial: Trial, frame_runs, training, info) -> np.ndarray | None:
    """Whole-frame gaps: handed to ``methods.frames.fill_whole_frames`` when it exists."""
    try:
        from .frames import fill_whole_frames  # noqa: PLC0415 (lands separately)
    except ImportError:
        fill_whole_frames = None
    if fill_whole_frames is not None:
        try:
            info["whole frames"] = "lwpca-frames (Eq. 11-14)"
            return np.asarray(fill_whole_frames(trial, list(frame_runs), list(training)), dtype=float)
        except Exception as exc:  # noqa: BLE001 - fall back rather than fail the whole fill
            info["whole frames"] = f"lwpca-frames failed ({exc}); linear interpolation instead"
    else:
        info["whole frames"] = "lwpca-frames not available: linear interpolation instead"
    pos = trial.positions
    out = np.full(pos.shape, np.nan)
    rows = np.concatenate([np.arange(a, b + 1) for a, b in frame_runs])
    obs = ~np.isnan(pos).any(axis=2)
    for j in range(pos.shape[1]):
        seen = np.flatnonzero(obs[:, j])
        if seen.size >= 2:
            for c in range(3):
                out[rows, j, c] = np.interp(rows, seen, pos[seen, j, c])
    return out


_PRESETS = {
    True: dict(frame="local", alpha="own", pattern="span", ramp=True),
    False: dict(frame="global", alpha="eq9", pattern="gap", ramp=False),
}


@register
class LWPCA(FillMethod):
    """Locally weighted PCA regression (Kieu et al. 2022, Eq. 7-10) for marker gaps.

    Parameters
    ----------
    sigma_t : temporal scale of the mask, frames (inf = no temporal term).
    sigma_s : spatial scale of the mask, mm of skeleton path (inf = no spatial term).
    energy : fraction of the eigenvalue sum kept by the principal subspaces (chooses k).
    threshold : eigenvalues of the residual covariance below ``threshold`` x the largest are
        raised to it before W = inverse eigenvalues (Eq. 9).
    window : longest run of gap frames solved in one local window, frames.
    n_chunks : most training chunks (of the local window's length) per window, from the
        training trials and, as many again, from the trial itself.

    Defaults were chosen on the benchmark protocol (tables in docs/method.md).
    self_train : also train from the gappy trial itself (its observed rows and chunks).
    refine : True = the measured refinements (local frame, own map per gap piece, continuity
        ramp); False = the paper's method as written (global frame, α of Eq. 9, no ramp).
    frame, alpha, pattern, ramp : override one part of the preset chosen by ``refine``:
        frame "global" | "centroid" | "body" | "local"; alpha "eq9" | "own"; pattern "gap" |
        "span" ("own" with "span" is the refined solver); ramp True | False.  None = preset.
    edge_frames : observed frames next to a gap edge whose model offsets the ramp averages.
    ref_markers : frame "local": fitted to this many neighbours of the gap marker (those whose
        distance to it varies least); frame "body": to this many of the most rigidly connected
        markers seen throughout the window (None = all of them).
    min_segment : a gap is cut where the set of other missing markers changes, into pieces of
        at least this many frames, each with its own model (0 = one model per gap).
    flank : frames either side of the gaps in a local window (None = 3 sigma_t); rows beyond
        it still train through the trial's own chunks, weighted by their true distance.
    ensemble : with frame "local", average the fills of this many local frames, each on a set
        of ``ref_markers`` of the gap marker's most rigid neighbours (ranks (0, 1, 2), then
        (0, 1, 3), (0, 2, 3), ...); the pose weights are shared, the rest costs that many solves.
    min_weight : refined solver: predictors whose spatial mask weight is below this are left
        out of the regression (speed; the 4 nearest always stay).  0 = keep all.
    sigma_pose : refined solver: weight training rows by exp(-d²/(σ² median d²)), d = distance
        of a row's predictors to the nearest frame of the gap (locality in pose); None = off.
    sigma_s_rich : refined solver: the spatial scale (mm) used instead of ``sigma_s`` for a gap
        whose marker is observed in at least ``rich_rows`` training rows (training trials and
        the trial itself): more data affords more predictors; a few rows want few.  None =
        ``sigma_s`` throughout.
    rich_rows : see ``sigma_s_rich`` (counted in frames of training data).
    train_step : refined solver: every ``train_step``-th frame of the training trials' chunks
        trains (frames, not seconds; the gappy trial's own rows are all kept).  Consecutive
        frames are near copies: thinning them lets the window's own rows weigh more and
        cuts the cost; 1 = every frame.
    rigid_fallback : refined solver: a gap piece whose marker fewer than 8 training frames
        show (no map can be learnt) is filled by carrying the marker rigidly with its 3 nearest
        markers instead of being left missing.  Off by default: on the gait trial's scenario R
        it fills the 20 % of samples left missing at a mean error of about 85 mm.
    ramp_decay : refined solver: the ramp's edge offsets also fade with distance from their
        edge, exp(-frames / ramp_decay); None = a plain linear ramp.
    """

    name = "lwpca"
    summary = "locally weighted PCA regression (Kieu et al. 2022) from training trials and the trial itself"
    uses_training = True
    default_edge = "extrapolate"
    parameter_constraints = {
        "sigma_t": Interval(float, 0, None, closed="neither"),
        "sigma_s": Interval(float, 0, None, closed="neither"),
        "energy": Interval(float, 0, 1, closed="right"),
        "threshold": Interval(float, 0, 1, closed="right"),
        "window": Interval(int, 10, None),
        "n_chunks": Interval(int, 0, None),
        "self_train": Options(True, False),
        "refine": Options(True, False),
        "frame": Options(None, "global", "centroid", "body", "local"),
        "alpha": Options(None, "eq9", "own"),
        "pattern": Options(None, "gap", "span"),
        "ramp": Options(None, True, False),
        "edge_frames": Interval(int, 1, None),
        "ref_markers": Interval(int, 3, None, none_ok=True),
        "min_segment": Interval(int, 0, None),
        "flank": Interval(int, 0, None, none_ok=True),
        "ensemble": Interval(int, 1, 8),
        "min_weight": Interval(float, 0, 1),
        "sigma_pose": Interval(float, 0, None, closed="neither", none_ok=True),
        "ramp_decay": Interval(float, 0, None, closed="neither", none_ok=True),
        "sigma_s_rich": Interval(float, 0, None, closed="neither", none_ok=True),
        "rich_rows": Interval(int, 0, None),
        "train_step": Interval(int, 1, None),
        "rigid_fallback": Options(True, False),
    }

    def __init__(self, sigma_t=400.0, sigma_s=150.0, energy=0.99999, threshold=1e-3, window=1000,
                 n_chunks=8, self_train=True, refine=True, frame=None, alpha=None, pattern=None,
                 ramp=None, edge_frames=5, ref_markers=3, min_segment=30, flank=60, ensemble=3,
                 min_weight=1e-3, sigma_pose=1.0, ramp_decay=100.0, sigma_s_rich=250.0, rich_rows=400,
                 train_step=4, rigid_fallback=False):
        self.sigma_t = sigma_t
        self.sigma_s = sigma_s
        self.energy = energy
        self.threshold = threshold
        self.window = window
        self.n_chunks = n_chunks
        self.self_train = self_train
        self.refine = refine
        self.frame = frame
        self.alpha = alpha
        self.pattern = pattern
        self.ramp = ramp
        self.edge_frames = edge_frames
        self.ref_markers = ref_markers
        self.min_segment = min_segment
        self.flank = flank
        self.ensemble = ensemble
        self.min_weight = min_weight
        self.sigma_pose = sigma_pose
        self.ramp_decay = ramp_decay
        self.sigma_s_rich = sigma_s_rich
        self.rich_rows = rich_rows
        self.train_step = train_step
        self.rigid_fallback = rigid_fallback

    def validate(self) -> None:
        # accept integers where floats are asked for (sigma_t=30)
        for pname in ("sigma_t", "sigma_s", "energy", "threshold", "min_weight", "sigma_s_rich"):
            v = getattr(self, pname)
            if isinstance(v, int) and not isinstance(v, bool):
                setattr(self, pname, float(v))
        super().validate()

    def _params(self) -> _Params:
        preset = dict(_PRESETS[self.refine])
        for key in preset:
            if getattr(self, key) is not None:
                preset[key] = getattr(self, key)
        return _Params(float(self.sigma_t), float(self.sigma_s), float(self.energy),
                       float(self.threshold), **preset, edge_frames=int(self.edge_frames),
                       ref_markers=self.ref_markers, min_segment=int(self.min_segment),
                       ensemble=int(self.ensemble), min_weight=float(self.min_weight),
                       sigma_pose=None if self.sigma_pose is None else float(self.sigma_pose),
                       ramp_decay=None if self.ramp_decay is None else float(self.ramp_decay),
                       sigma_s_rich=None if self.sigma_s_rich is None else float(self.sigma_s_rich),
                       rich_rows=int(self.rich_rows), train_step=int(self.train_step),
                       rigid_fallback=bool(self.rigid_fallback))

    def _flank(self) -> int:
        if self.flank is not None:
            return int(self.flank)
        return int(math.ceil(3 * self.sigma_t)) if math.isfinite(self.sigma_t) else 60

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        self.validate()
        p = self._params()
        info: dict = {}
        pos = trial.positions.copy()
        n_frames, n_markers = pos.shape[:2]
        out = Filled.empty(trial)
        confidence = np.full((n_frames, n_markers), np.nan)
        target = np.zeros((n_frames, n_markers), dtype=bool)
        for g in gaps:
            target[g.first: g.stop, g.marker] = True
        if not target.any():
            return out
        fillable = trial.fillable
        pos[:, ~fillable] = np.nan  # unlabelled points never serve as predictors

        # whole frames (no labelled marker observed): the frame regressor, first
        miss = np.isnan(pos).any(axis=2)
        whole = miss[:, fillable].all(axis=1) if fillable.any() else np.zeros(n_frames, bool)
        if whole.any() and not whole.all():
            frame_runs = [(int(a), int(b)) for a, b in runs(whole)]
            vals = _fill_whole_frames(trial, frame_runs, training, info)
            if vals is not None:
                wt = target & whole[:, None]
                out.positions[wt] = vals[wt]
                ok = whole[:, None] & ~np.isnan(vals).any(axis=2) & fillable[None, :]
                pos[ok] = vals[ok]  # filled whole frames become predictors for the rest
            target &= ~whole[:, None]

        sources = [t.positions for t in training]
        dist = marker_distances(trial, training)
        self_pos = pos if self.self_train else None
        for w0, w1, p0, p1 in _plan(target, self._flank(), self.window):
            tw = np.zeros((w1 - w0, n_markers), dtype=bool)
            tw[p0 - w0: p1 - w0] = target[p0:p1]
            needed = np.flatnonzero(tw.any(axis=0))
            refined = p.alpha == "own" and p.pattern == "span"
            chunks = _chunks_for(w1 - w0, w0, w1, sources, self_pos, needed, self.n_chunks, refined,
                                 p.train_step if refined else 1)
            conf = np.full(tw.shape, np.nan)
            if refined:
                vals = _solve_own(pos[w0:w1], tw, chunks, dist, p, info, conf)
            else:
                vals = _solve_window(pos[w0:w1], tw, chunks, dist, p, info)
            sel = tw & ~np.isnan(vals).any(axis=2)
            block = out.positions[w0:w1]
            block[sel] = vals[sel]
            confidence[w0:w1][sel] = conf[sel]
        info = {k: (v if isinstance(v, str) else "; ".join(sorted(set(v)))) for k, v in info.items() if not k.startswith("_")}
        out.info = info or None
        if np.isfinite(confidence).any():
            out.confidence = confidence
        return out
