"""Per-frame body-fixed frames: remove global rotation and translation before a linear model.

A linear model of global marker coordinates (PCA, regression) spends most of its capacity on
where the subject stands and which way it faces; a turn of 90° changes every coordinate and
looks nothing like the training frames.  Fitting, per frame, the rigid transform that carries a
reference shape of the trunk onto the observed trunk markers, and expressing every marker in
that moving frame, leaves only the posture for the model to explain.

All positions in millimetres, frames along axis 0::

    frames = body_frames_for(trial)         # trunk markers, anatomical axes where labels allow
    local = frames.to_local(positions)      # (frames, markers, 3) in the body frame, NaN kept
    ...                                     # model, fill in body coordinates
    global_ = frames.to_global(local)       # exact inverse (round trip ~1e-12 mm)

or, on any markers, ``fit_body_frames(positions[:, cols], reference=None, weights=None)``.
The rotation fits themselves: :func:`kabsch` (weighted, batched SVD, with its diagnostics) and
the fast unweighted :func:`rotations_onto` / :func:`plane_rotations` / :func:`polar_rotations`
(and :func:`plane_frames`, the same plane fit laid out by coordinate) that lwpca's local frames use.
The transform of frame ``f`` maps body coordinates ``x`` to global ``R_f x + t_f``.  Frames
are fitted from their own markers where at least 3 non-collinear ones are observed, and
interpolated (slerp) in between; ``BodyFrames.fitted`` says which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
# scipy.cluster / scipy.spatial are imported where used: importing this module (lwpca does)
# stays cheap for a command that fills nothing (issue 15, start-up)

from .skeleton import MIN_COMMON_FRAMES, TRUNK, _label_keys, distance_stats, match_preset
from .trial import Trial, is_unlabelled

__all__ = [
    "BodyFrames",
    "fit_body_frames",
    "body_frames_for",
    "trunk_markers",
    "anatomical_axes",
    "kabsch",
    "rotations_onto",
    "polar_rotations",
    "plane_rotations",
    "plane_frames",
    "vertical_axis",
]

#: A frame's fit is degenerate when the second singular value of its cross-covariance is below
#: this fraction of the first (markers collinear or coincident): the rotation about the line
#: is then undetermined.
COLLINEAR_TOL = 1e-6

#: Complete-linkage height (mm of distance standard deviation) under which markers count as one
#: rigid cluster in :func:`trunk_markers` inference.
RIGID_SPREAD_MM = 10.0


@dataclass
class BodyFrames:
    """One rigid transform per frame: body coordinates ``x`` -> global ``R_f x + t_f`` (mm).

    Attributes
    ----------
    rotations : ndarray, shape (frames, 3, 3)
        Proper rotations (det +1).
    translations : ndarray, shape (frames, 3)
        mm.
    reference : ndarray, shape (markers, 3)
        The shape fitted to each frame, in body coordinates (mm), centred on its weighted
        centroid; NaN for markers never usable.
    fitted : ndarray of bool, shape (frames,)
        True where the transform was fitted to the frame's own markers; False where the frame had
        fewer than 3 usable non-collinear markers and the transform was interpolated from the
        nearest fitted frames (slerp of rotations, linear translations; held constant before the
        first and after the last fitted frame).
    rms : ndarray, shape (frames,)
        Weighted RMS distance (mm) between the transformed reference and the observed markers;
        NaN where not fitted.  Large values mean the markers were not moving rigidly.
    n_used : ndarray of int, shape (frames,)
        Markers used by each frame's fit.
    axis : int or None
        The vertical axis the rotations are restricted to (heading frames), or None.
    orientation : str
        How the body axes are oriented: ``"data"`` (like the frame the mean shape started from:
        arbitrary, differs between trials), ``"anatomical"`` (x forward, y left, z up, from
        labelled trunk markers: the same for every trial of a marker set) or ``"given"``.
    """

    rotations: np.ndarray
    translations: np.ndarray
    reference: np.ndarray
    fitted: np.ndarray
    rms: np.ndarray
    n_used: np.ndarray
    axis: int | None = None
    orientation: str = "data"

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def interpolated(self) -> np.ndarray:
        """Boolean (frames,): frames whose transform was interpolated, not fitted."""
        return ~self.fitted

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim < 2 or x.shape[0] != self.n_frames or x.shape[-1] != 3:
            raise ValueError(
                f"positions must have shape ({self.n_frames}, ..., 3) to match the body frames, got {x.shape}"
            )
        return x

    def to_local(self, positions: np.ndarray) -> np.ndarray:
        """Global positions (frames, ..., 3) mm -> body coordinates ``R_fᵀ (p - t_f)``; NaN stays NaN."""
        x = self._check(positions)
        flat = x.reshape(self.n_frames, -1, 3)
        return _apply_inverse(self.rotations, self.translations, flat).reshape(x.shape)

    def to_global(self, local: np.ndarray) -> np.ndarray:
        """Body coordinates (frames, ..., 3) -> global mm ``R_f x + t_f``; exact inverse of :meth:`to_local`."""
        x = self._check(local)
        flat = x.reshape(self.n_frames, -1, 3)
        out = np.matmul(flat, self.rotations.transpose(0, 2, 1)) + self.translations[:, None, :]
        return out.reshape(x.shape)

    def reoriented(self, axes: np.ndarray, orientation: str = "given") -> "BodyFrames":
        """The same frames with body axes turned: ``axes`` (3, 3) rotation whose columns are the
        new body axes in the current body coordinates.  Global positions are unchanged; body
        coordinates become ``local @ axes``."""
        a = np.asarray(axes, dtype=np.float64)
        return BodyFrames(np.matmul(self.rotations, a), self.translations.copy(), self.reference @ a,
                          self.fitted.copy(), self.rms.copy(), self.n_used.copy(), self.axis, orientation)

    def select(self, start: int, stop: int) -> "BodyFrames":
        """Frames ``start:stop`` (0-based rows), e.g. to match a window of the trial."""
        sl = slice(start, stop)
        return BodyFrames(self.rotations[sl].copy(), self.translations[sl].copy(), self.reference.copy(),
                          self.fitted[sl].copy(), self.rms[sl].copy(), self.n_used[sl].copy(), self.axis,
                          self.orientation)


# -- fast unweighted rotation fits (the hot path of lwpca's local frames) -----------------------
# ``kabsch`` below is the general weighted fit with its diagnostics (batched SVD); these three
# give the same least-squares rotation without weights, several times faster on large stacks.

def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (3), written out: np.cross is slow on small stacks."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _inv_t3(a: np.ndarray) -> np.ndarray:
    """Inverse transpose of a stack of 3x3 matrices (F, 3, 3), by cofactors (vectorised)."""
    c = np.stack([_cross(a[:, 1], a[:, 2]), _cross(a[:, 2], a[:, 0]), _cross(a[:, 0], a[:, 1])], axis=1)
    det = np.einsum("fi,fi->f", a[:, 0], c[:, 0])
    return c / det[:, None, None]


def rotations_onto(points: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Rotations (F, 3, 3) with (points[f] - mean) @ R[f] ≈ template (centred), least squares.

    R is the orthogonal polar factor of the 3x3 cross-covariance H (the Kabsch solution),
    computed by the scaled Newton iteration X <- (γX + X^-T/γ)/2, vectorised over frames;
    frames where H is (near) a reflection or singular fall back to a batched SVD.
    """
    if points.shape[1] == 3:  # three markers span a plane: the closed-form plane fit, ...
        with np.errstate(invalid="ignore", divide="ignore"):
            out = plane_rotations(points, template)
        bad = ~np.isfinite(out).all(axis=(1, 2))
        if not bad.any():
            return out
        # ... and where a triangle is degenerate (collinear, coincident), its normal added as
        # a fourth point for the general fit below
        scale = max(np.abs(template).max(), 1e-9)
        pts = points[bad]
        pts = np.concatenate([pts, _cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0])[:, None] / scale], axis=1)
        tmp = np.concatenate([template, _cross(template[1] - template[0], template[2] - template[0])[None] / scale])
        out[bad] = rotations_onto(pts, tmp)
        return out
    return polar_rotations(np.matmul(points.transpose(0, 2, 1), template))


def polar_rotations(h: np.ndarray) -> np.ndarray:
    """Orthogonal polar factors (F, 3, 3) of a stack of 3x3 matrices, rotations (det +1)."""
    det = np.linalg.det(h)
    good = det > 1e-9 * np.maximum(np.linalg.norm(h, axis=(1, 2)) ** 3, 1e-300)
    out = np.empty_like(h)
    x = h[good]
    for _ in range(6):  # scaled Newton: quadratic convergence, 6 steps reach ~1e-12 here
        xi = _inv_t3(x)
        g = np.sqrt(np.sqrt(np.einsum("fij,fij->f", xi, xi) / np.einsum("fij,fij->f", x, x)))[:, None, None]
        x = 0.5 * (g * x + xi / g)
    out[good] = x
    if not good.all():
        u, _, vt = np.linalg.svd(h[~good])
        d = np.sign(np.linalg.det(u @ vt))
        d[d == 0] = 1.0
        u[:, :, 2] *= d[:, None]
        out[~good] = u @ vt
    return out


def plane_rotations(points: np.ndarray, template: np.ndarray, centroids: np.ndarray | None = None) -> np.ndarray:
    """Rotations (..., F, 3, 3), (points[f] - mean) @ R[f] ≈ template - mean, for three points.

    Three points span a plane: R carries the points' plane normal onto the template's and,
    in that plane, turns by the angle that fits the three points best in least squares (the
    2-D Kabsch angle, closed form).  The same rotation as the least-squares fit with the
    normal as a fourth point, symmetric in the points, and several times cheaper than a polar
    decomposition per frame.  NaN where a triangle is degenerate.  ``points`` (..., F, 3, 3)
    and ``template`` (..., 3, 3) broadcast over their leading axes (several templates at once).
    ``centroids`` (..., F, 1, 3): the points' centroids ``(p0 + p1 + p2) / 3`` where the caller
    has them already (the same values; saves their computation).
    """
    def unit(v):
        return v / np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]

    if centroids is None:
        centroids = ((points[..., 0, :] + points[..., 1, :] + points[..., 2, :]) / 3.0)[..., None, :]  # (sum: faster than mean)
    pc = points - centroids
    tc = (template - template.mean(axis=-2, keepdims=True))[..., None, :, :]  # (..., 1, 3, 3)
    u = pc[..., 1, :] - pc[..., 0, :]
    n = unit(_cross(u, pc[..., 2, :] - pc[..., 0, :]))
    e1 = unit(u)
    e2 = _cross(n, e1)
    tu = tc[..., 1, :] - tc[..., 0, :]
    bn = unit(_cross(tu, tc[..., 2, :] - tc[..., 0, :]))
    b1 = unit(tu)
    b2 = _cross(bn, b1)
    # the points' and the template's in-plane coordinates, (..., F, 3) and (..., 1, 3)
    px, py = np.einsum("...ki,...i->...k", pc, e1), np.einsum("...ki,...i->...k", pc, e2)
    tx, ty = np.einsum("...ki,...i->...k", tc, b1), np.einsum("...ki,...i->...k", tc, b2)
    # the angle θ maximising Σ t·rot(θ)p over the three points, as (cos θ, sin θ)
    cs = np.einsum("...k,...k->...", px, tx) + np.einsum("...k,...k->...", py, ty)
    sn = np.einsum("...k,...k->...", px, ty) - np.einsum("...k,...k->...", py, tx)
    r = np.hypot(cs, sn)
    cs, sn = (cs / r)[..., None], (sn / r)[..., None]
    # the in-plane axes turned by θ, and the normal, onto the template's (b1, b2, bn)
    cols = np.stack([cs * e1 - sn * e2, sn * e1 + cs * e2, n], axis=-1)  # (..., F, 3, 3): axes as columns
    onto = np.stack([b1, b2, bn], axis=-2)  # (..., 1, 3, 3)
    f = cols.shape[-3]
    if onto.shape[-3] != 1 or f == 0:
        return np.matmul(cols, onto)
    # one (3F x 3) @ (3 x 3) product per template instead of F small ones (the same values:
    # BLAS sums each entry's 3 terms alike either way; issue 15, per-call cost)
    lead = cols.shape[:-3]
    onto = np.broadcast_to(onto, lead + (1, 3, 3)).reshape(-1, 3, 3)
    return np.matmul(cols.reshape(-1, 3 * f, 3), onto).reshape(cols.shape)


def _cross0(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the first axis (3, ...)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _unit0(v: np.ndarray) -> np.ndarray:
    """``v`` (3, ...) divided by its length over the first axis, in place."""
    v /= np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v


def template_axes(template: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The in-plane coordinates and axes of templates (M, 3 points, 3 coordinates) mm, as
    :func:`plane_frames` uses them: (tx, ty) (3 points, M, 1) and the axes [b1; b2; bn] (M, 3, 3).
    Each template's values depend on it alone (the same bits whatever M)."""
    tc = template - template.mean(axis=-2, keepdims=True)
    tu = tc[:, 1] - tc[:, 0]
    bn = _unit0(_cross0(tu.T, (tc[:, 2] - tc[:, 0]).T)).T
    b1 = tu / np.sqrt(np.einsum("mi,mi->m", tu, tu))[:, None]
    b2 = _cross(bn, b1)
    tx, ty = np.einsum("mki,mi->km", tc, b1)[..., None], np.einsum("mki,mi->km", tc, b2)[..., None]  # (3, M, 1)
    return tx, ty, np.stack([b1, b2, bn], axis=1)  # (M, row, 3)


def plane_frames(coords: np.ndarray, template: np.ndarray | None, out: np.ndarray | None = None,
                 axes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plane_rotations` of many triangles given coordinate by coordinate, with their centroids.

    ``coords`` (3 points, 3 coordinates, M, F) mm: M sets of F triangles (overwritten: centred
    in place); ``template`` (M, 3, 3) one shape per set (points x coordinates).  Returns
    (centroids (3, M, F), rotations (M, F, 3, 3), written into ``out`` if given), the rotations
    those of :func:`plane_rotations` up to rounding (NaN where a triangle is degenerate).  Why a
    second form: every operation runs on whole contiguous (M, F) planes and few temporaries
    are alive at once; it is the hot path of lwpca's local frames (issue 15: per-gap cost and
    the peak memory of short trials).  ``axes``: :func:`template_axes` of the templates, where
    the caller fits several groups of sets against one array of templates (``template`` is then
    not read).
    """
    n_m, n_f = coords.shape[2:]
    c = (coords[0] + coords[1] + coords[2]) / 3.0  # (3, M, F)
    pc = coords
    pc -= c
    u = pc[1] - pc[0]
    v = pc[2] - pc[0]
    n = _unit0(_cross0(u, v))
    del v
    e1 = _unit0(u)
    e2 = _cross0(n, e1)
    tx, ty, onto = template_axes(template) if axes is None else axes
    # the points' in-plane coordinates (3 points, M, F) and the best in-plane angle (cos, sin)
    # (each sum accumulated in place, in the same order: one product alive at a time)
    px = pc[:, 0] * e1[0]
    px += pc[:, 1] * e1[1]
    px += pc[:, 2] * e1[2]
    cs, sn = (px * tx).sum(axis=0), (px * ty).sum(axis=0)
    del px
    py = pc[:, 0] * e2[0]
    py += pc[:, 1] * e2[1]
    py += pc[:, 2] * e2[2]
    del pc, coords  # (freed here unless the caller keeps them: a short trial's peak, issue 15)
    cs += (py * ty).sum(axis=0)
    sn -= (py * tx).sum(axis=0)
    del py
    r = np.hypot(cs, sn)
    cs /= r
    sn /= r
    # the in-plane axes turned by θ (columns of the frame; the third is the normal n), ...
    col0 = cs * e1
    col1 = sn * e1
    del e1, u  # (each column's products in the same order, e1 freed before the second ones)
    col0 -= sn * e2
    col1 += cs * e2
    del e2
    # ... then onto the template's axes: R = [col0 col1 n] @ [b1; b2; bn], column by column
    if out is None:
        out = np.empty((n_m, n_f, 3, 3))
    for j in range(3):
        w = onto[:, :, j]  # (M, 3)
        t = col0 * w[:, 0, None]
        t += col1 * w[:, 1, None]
        t += n * w[:, 2, None]
        out[:, :, :, j] = t.transpose(1, 2, 0)
    return c, out


# -- the weighted fit --------------------------------------------------------------------------
def kabsch(positions: np.ndarray, reference: np.ndarray, weights: np.ndarray, axis: int | None = None):
    """Weighted least-squares rigid fit of ``reference`` onto each frame, batched over frames.

    Parameters
    ----------
    positions : ndarray (frames, markers, 3), mm; entries with zero weight are ignored (and
        may be NaN).
    reference : ndarray (markers, 3), mm.
    weights : ndarray (frames, markers), >= 0; zero = marker not used in that frame.
    axis : int, optional
        0, 1 or 2: rotations only about this coordinate axis (a heading frame that keeps the
        vertical); None (default): any rotation.

    Returns
    -------
    rotations (frames, 3, 3), translations (frames, 3), ok (frames,) bool, rms (frames,) mm.
    Frames that are not ``ok`` (fewer than 3 weighted markers, or collinear; with ``axis``:
    fewer than 2, or all on one line along the axis) hold the identity.
    """
    w = np.asarray(weights, dtype=np.float64)
    use = w > 0
    p = np.where(use[..., None], positions, 0.0)
    r = np.where(use[..., None], reference[None, :, :], 0.0)
    total = w.sum(axis=1)
    safe = np.where(total > 0, total, 1.0)[:, None]
    c_p = (w[..., None] * p).sum(axis=1) / safe
    c_r = (w[..., None] * r).sum(axis=1) / safe
    pc = p - c_p[:, None, :]
    rc = r - c_r[:, None, :]
    h = np.matmul((w[..., None] * rc).transpose(0, 2, 1), pc)  # H = Σ w r pᵀ, (frames, 3, 3)
    if axis is not None:
        rot, ok = _heading(h, rc, pc, w, use, axis)
    else:
        rot, ok = _proper_rotation(h, use)
    rot[~ok] = np.eye(3)
    trans = c_p - np.matmul(rot, c_r[..., None])[..., 0]
    resid = np.matmul(rc, rot.transpose(0, 2, 1)) - pc
    rms = np.sqrt((w * np.square(resid).sum(axis=2)).sum(axis=1) / safe[:, 0])
    rms[~ok] = np.nan
    return rot, trans, ok, rms


def _proper_rotation(h, use):
    """Rotation maximising tr(R H) per frame, and whether it is determined."""
    # SVD of each 3x3 H (batched): R = V diag(1, 1, sign det(V Uᵀ)) Uᵀ is the proper rotation
    # maximising tr(R H), stable even when H is rank 2 (three markers)
    u, s, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign[sign == 0] = 1.0
    vt[:, 2, :] *= sign[:, None]
    rot = np.matmul(vt.transpose(0, 2, 1), u.transpose(0, 2, 1))  # V D Uᵀ, D folded into V
    ok = (use.sum(axis=1) >= 3) & (s[:, 0] > 0) & (s[:, 1] > COLLINEAR_TOL * s[:, 0])
    return rot, ok


def _heading(h, rc, pc, w, use, axis):
    """Rotation about one coordinate axis maximising tr(R H): closed form, one angle per frame."""
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic, so the block rotation is proper
    cos_part = h[:, i, i] + h[:, j, j]
    sin_part = h[:, i, j] - h[:, j, i]
    theta = np.arctan2(sin_part, cos_part)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros(h.shape)
    rot[:, axis, axis] = 1.0
    rot[:, i, i] = c
    rot[:, j, j] = c
    rot[:, i, j] = -s
    rot[:, j, i] = s
    # |(cos_part, sin_part)| reaches sqrt(Σw|r_h|² Σw|p_h|²) (Cauchy-Schwarz) for a clear heading
    spread_r = (w * (rc[..., i] ** 2 + rc[..., j] ** 2)).sum(axis=1)
    spread_p = (w * (pc[..., i] ** 2 + pc[..., j] ** 2)).sum(axis=1)
    scale = np.sqrt(spread_r * spread_p)
    ok = (use.sum(axis=1) >= 2) & (scale > 0) & (np.hypot(cos_part, sin_part) > COLLINEAR_TOL * scale)
    return rot, ok


def _apply_inverse(rot, trans, x):
    """R_fᵀ (x - t_f) for x of shape (frames, markers, 3) (row vectors: (x - t) R)."""
    return np.matmul(x - trans[:, None, :], rot)


def _interpolate_missing(rot, trans, ok):
    """Fill non-fitted frames: slerp between fitted neighbours, hold at the ends (vectorised)."""
    good = np.flatnonzero(ok)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return rot, trans
    rot, trans = rot.copy(), trans.copy()
    if good.size == 1:
        rot[bad] = rot[good[0]]
        trans[bad] = trans[good[0]]
        return rot, trans
    times = np.clip(bad, good[0], good[-1]).astype(np.float64)
    from scipy.spatial.transform import Rotation, Slerp

    rot[bad] = Slerp(good.astype(np.float64), Rotation.from_matrix(rot[good]))(times).as_matrix()
    for k in range(3):  # three coordinates, each interpolated over all frames at once
        trans[bad, k] = np.interp(times, good, trans[good, k])
    return rot, trans


def _location(local: np.ndarray, usable: np.ndarray, n_iter: int = 30) -> np.ndarray:
    """Geometric median over frames of each marker's body coordinates (mm).

    Robust to outlying frames like a median, but, unlike a coordinate-wise median, it turns
    with the coordinates, so the mean shape does not depend on how the room's axes lie.
    Weiszfeld iterations from the mean, vectorised over markers and frames.
    """
    w = usable.astype(np.float64)[..., None]  # (frames, markers, 1)
    n = w.sum(axis=0)
    has = n[:, 0] > 0
    x = np.where(usable[..., None], local, 0.0)
    y = (w * x).sum(axis=0) / np.where(n > 0, n, 1.0)
    for _ in range(n_iter):
        dist = np.sqrt(np.square(x - y).sum(axis=2, keepdims=True))
        inv = w / np.maximum(dist, 1e-6)  # 1 µm floor: a frame exactly at y keeps a finite weight
        y = (inv * x).sum(axis=0) / np.where(n > 0, inv.sum(axis=0), 1.0)
    y[~has] = np.nan
    return y


def fit_body_frames(positions: np.ndarray, reference: np.ndarray | None = None,
                    weights: np.ndarray | None = None, *, upright: int | str | None = None,
                    n_iter: int = 10, tol_mm: float = 1e-3, max_frames: int = 1000) -> BodyFrames:
    """Fit one rigid transform per frame carrying a reference shape onto the observed markers.

    Parameters
    ----------
    positions : ndarray, shape (frames, markers, 3)
        mm, NaN = missing; usually the trunk markers (:func:`trunk_markers`).
    reference : ndarray, shape (markers, 3), optional
        The shape in body coordinates (mm); NaN rows are not used; it is re-centred on its
        weighted centroid (the body origin), its orientation kept.  Default: a robust mean
        shape of the data (generalised Procrustes): start from the frame with most markers, then
        repeatedly align every frame to the current shape and take the geometric median of
        each aligned marker, at most ``n_iter`` times or until it moves less than ``tol_mm``.
        The result is centred on its weighted centroid, oriented like that starting frame.
        The iterations use at most ``max_frames`` evenly spaced frames (the shape is a median:
        more frames change it little and cost time); markers seen only elsewhere are placed by
        one pass over all frames.
    weights : ndarray, shape (markers,), optional
        Relative weight of each marker in the fit (e.g. more on pelvis markers); default 1.
    upright : {None, "auto", 0, 1, 2, "x", "y", "z"}
        None (default): full 3-D rotations.  An axis: rotations only about that (vertical)
        axis, a heading frame that removes which way the subject faces but keeps gravity's
        direction; "auto" takes the axis along which the markers spread most
        (:func:`vertical_axis`).

    Returns
    -------
    BodyFrames
        Frames with fewer than 3 usable non-collinear markers are interpolated from their
        neighbours (``fitted`` False).  Raises ValueError when no frame can be fitted.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions must have shape (frames, markers, 3), got {pos.shape}")
    n_frames, n_markers = pos.shape[:2]
    if weights is None:
        w = np.ones(n_markers)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (n_markers,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights must be {n_markers} finite non-negative numbers, got shape {w.shape}")
    observed = ~np.isnan(pos).any(axis=2) & (w > 0)[None, :]
    if n_frames == 0:
        raise ValueError("no frames to fit body frames to")
    axis = _axis(upright, pos)

    if reference is not None:
        ref = np.asarray(reference, dtype=np.float64)
        if ref.shape != (n_markers, 3):
            raise ValueError(f"reference must have shape ({n_markers}, 3), got {ref.shape}")
    else:
        ref = _mean_shape(pos, observed, w, axis, n_iter=n_iter, tol_mm=tol_mm, max_frames=max_frames)
    ref = ref - _centroid(ref, w)

    usable = observed & ~np.isnan(ref).any(axis=1)[None, :]
    rot, trans, ok, rms = kabsch(pos, np.nan_to_num(ref), usable * w, axis)
    if not ok.any():
        raise ValueError("no frame has 3 observed, non-collinear markers: body frames cannot be fitted")
    rot, trans = _interpolate_missing(rot, trans, ok)
    return BodyFrames(rotations=rot, translations=trans, reference=ref, fitted=ok, rms=rms,
                      n_used=np.where(ok, usable.sum(axis=1), 0), axis=axis,
                      orientation="given" if reference is not None else "data")


def _mean_shape(pos, observed, w, axis, *, n_iter, tol_mm, max_frames):
    """Generalised Procrustes mean shape (geometric median per marker), see :func:`fit_body_frames`."""
    n_frames = pos.shape[0]
    start = int(np.argmax((observed * w).sum(axis=1)))
    rows = np.arange(n_frames)
    if n_frames > max_frames:
        rows = np.union1d(np.linspace(0, n_frames - 1, max_frames).round().astype(int), [start])
    sub_pos, sub_obs = pos[rows], observed[rows]
    zeros = np.nan_to_num(sub_pos)
    ref = np.where(observed[start, :, None], pos[start], np.nan)
    for _ in range(n_iter):
        known = ~np.isnan(ref).any(axis=1)
        rot, trans, ok, _ = kabsch(sub_pos, np.nan_to_num(ref), (sub_obs & known) * w, axis)
        if not ok.any():
            break
        new = _location(_apply_inverse(rot, trans, zeros), sub_obs & ok[:, None])
        both = ~np.isnan(new).any(axis=1) & known
        # pin the gauge: rigidly align the new shape to the previous one, or a non-rigid trunk
        # lets the shape's orientation drift a little with every iteration
        r1, t1, ok1, _ = kabsch(np.nan_to_num(ref)[None], np.nan_to_num(new), (both * w)[None], axis)
        if ok1[0]:
            new = new @ r1[0].T + t1[0]
        new = new - _centroid(new, w)
        old = ref - _centroid(ref, w)
        moved = np.abs(new[both] - old[both]).max(initial=0.0)
        grew = (~np.isnan(new).any(axis=1)).sum() > known.sum()
        ref = new
        if moved < tol_mm and not grew:
            break
    unknown = np.isnan(ref).any(axis=1) & observed.any(axis=0)
    if unknown.any():  # markers never seen in the subsample (or never with the others)
        known = ~np.isnan(ref).any(axis=1)
        rot, trans, ok, _ = kabsch(pos, np.nan_to_num(ref), (observed & known) * w, axis)
        if ok.any():
            extra = _location(_apply_inverse(rot, trans, np.nan_to_num(pos)), observed & ok[:, None])
            ref[unknown] = extra[unknown]
    return ref


def vertical_axis(positions: np.ndarray) -> int:
    """The coordinate axis (0, 1, 2) along which the markers spread most, median over frames.

    A standing or walking person is taller than wide, so this is the vertical in most captures
    (not for a subject lying down most of the trial: pass the axis then).
    """
    pos = np.asarray(positions, dtype=np.float64)
    observed = ~np.isnan(pos).any(axis=2)
    frames = observed.sum(axis=1) >= 2
    if not frames.any():
        raise ValueError("no frame with 2 observed markers: cannot tell the vertical axis")
    p = pos[frames]
    o = observed[frames][..., None]
    extent = np.where(o, p, -np.inf).max(axis=1) - np.where(o, p, np.inf).min(axis=1)
    return int(np.argmax(np.median(extent, axis=0)))


def _axis(upright, pos) -> int | None:
    if upright is None:
        return None
    if isinstance(upright, str):
        key = upright.lower()
        if key == "auto":
            return vertical_axis(pos)
        if key in ("x", "y", "z"):
            return "xyz".index(key)
    elif isinstance(upright, (int, np.integer)) and not isinstance(upright, bool) and 0 <= upright <= 2:
        return int(upright)
    raise ValueError(f"upright must be None, 'auto', 0, 1, 2, 'x', 'y' or 'z', got {upright!r}")


def _centroid(shape: np.ndarray, w: np.ndarray) -> np.ndarray:
    keep = ~np.isnan(shape).any(axis=1) & (w > 0)
    if not keep.any():
        return np.zeros(3)
    return (shape[keep] * w[keep, None]).sum(axis=0) / w[keep].sum()


# -- which markers carry the body frame ------------------------------------------------------


def trunk_markers(trial_or_labels) -> list[int]:
    """Marker columns to fit body frames to: the trunk (thorax + pelvis) when labels allow.

    For the CMU/HDM05 and Plug-in-Gait presets (matched by label): the preset's thorax and
    pelvis markers present in the trial (and, given a Trial, observed in at least 3 frames).
    Otherwise a Trial is needed and the choice is made from the data: candidate rigid clusters
    come from complete-linkage clustering of the standard deviation of inter-marker distances
    (clusters of 3+ markers whose distances vary by less than 10 mm, relaxed when none does);
    the chosen one is the cluster whose body frame leaves the least motion (variance of body
    coordinates, on up to 400 evenly spaced frames) in all the other markers — typically the
    pelvis or thorax rather than a head or a foot.

    Returns column indices in the trial's order.
    """
    trial = trial_or_labels if isinstance(trial_or_labels, Trial) else None
    labels = list(trial.labels if trial is not None else trial_or_labels)
    if trial is not None:
        observed = (~trial.missing).sum(axis=0) >= MIN_COMMON_FRAMES
    else:
        observed = np.ones(len(labels), dtype=bool)
    preset = match_preset(labels)
    if preset is not None:
        wanted = set(TRUNK[preset])
        chosen = [i for i, k in enumerate(_label_keys(labels)) if k in wanted and observed[i]]
        if len(chosen) >= 3:
            return chosen
    if trial is None:
        raise ValueError("these labels match no preset with a trunk: pass the Trial so that the "
                         "trunk can be inferred from the data")
    return _best_frame_cluster(trial, observed)


def _rigid_clusters(labels, std, observed) -> list[list[int]]:
    """Clusters of 3+ markers from complete linkage on distance variability (columns)."""
    cand = np.flatnonzero(observed & np.array([not is_unlabelled(x) for x in labels]))
    if cand.size < 3:
        raise ValueError("fewer than 3 observed markers: no body frame can be fitted")
    sub = std[np.ix_(cand, cand)]
    ok = np.isfinite(sub)
    big = 10.0 * np.max(np.where(ok, sub, 0.0)) + 1.0
    sub = np.where(ok, sub, big)  # never seen together: as far apart as anything
    sub = (sub + sub.T) / 2
    np.fill_diagonal(sub, 0.0)
    from scipy.cluster.hierarchy import linkage
    from scipy.spatial.distance import squareform

    tree = linkage(squareform(sub, checks=False), method="complete")
    members: list[list[int]] = [[int(i)] for i in cand]
    heights, groups = [], []
    for a, b, h, _ in tree:  # n - 1 merges of the tree, not a loop over data
        merged = members[int(a)] + members[int(b)]
        members.append(merged)
        if len(merged) >= 3:
            heights.append(h)
            groups.append(sorted(merged))
    heights = np.array(heights)
    limit = RIGID_SPREAD_MM if (heights <= RIGID_SPREAD_MM).any() else 1.5 * heights.min()
    return [g for g, h in zip(groups, heights) if h <= limit]


def _leftover_motion(pos: np.ndarray, cluster: list[int], others: np.ndarray) -> float:
    """Mean variance (mm²) over frames of the other markers' body coordinates in the cluster's frame."""
    frames = fit_body_frames(pos[:, cluster], n_iter=3, max_frames=pos.shape[0])
    local = frames.to_local(pos[:, others])
    use = ~np.isnan(local).any(axis=2) & frames.fitted[:, None]
    n = use.sum(axis=0)
    keep = n >= MIN_COMMON_FRAMES
    if not keep.any():
        return np.inf
    x = np.where(use[..., None], local, 0.0)[:, keep]
    nk = n[keep][:, None]
    mean = x.sum(axis=0) / nk
    var = (np.where(use[:, keep, None], x - mean, 0.0) ** 2).sum(axis=0) / nk
    return float(var.sum(axis=1).mean())


def _best_frame_cluster(trial: Trial, observed: np.ndarray) -> list[int]:
    """The rigid cluster whose body frame leaves the least motion in all the other markers."""
    pos = trial.in_mm().positions
    # statistics on up to 1000 evenly spaced frames: enough to rank rigidity, 5x cheaper on long trials
    rows = np.unique(np.linspace(0, pos.shape[0] - 1, min(pos.shape[0], 1000)).round().astype(int))
    _, std, _ = distance_stats(pos[rows])
    clusters = _rigid_clusters(trial.labels, std, observed)
    if len(clusters) == 1:
        return clusters[0]
    sample = pos[rows[:: max(1, rows.size // 400)]]
    everyone = np.flatnonzero(observed & trial.fillable)
    scores = [_leftover_motion(sample, c, everyone) for c in clusters]
    return clusters[int(np.argmin(scores))]


def body_frames_for(trial: Trial, markers: list[int] | None = None, *, anatomical: bool = True,
                    **options) -> BodyFrames:
    """Body frames of a trial (any unit; fitted in mm) on ``markers`` (default: :func:`trunk_markers`).

    ``options`` go to :func:`fit_body_frames`; ``upright="auto"`` finds the vertical from all
    of the trial's markers, not only the trunk.  With ``anatomical`` (default) and labels that
    match a preset, the body axes are turned to x forward, y left, z up (:func:`anatomical_axes`),
    so that body coordinates of different trials and subjects are comparable (a model trained
    on one trial applies to another); otherwise they are oriented like one frame of the trial.
    """
    markers = trunk_markers(trial) if markers is None else list(markers)
    pos = trial.in_mm().positions
    if isinstance(options.get("upright"), str) and options["upright"].lower() == "auto":
        options["upright"] = vertical_axis(pos[:, trial.fillable])
    frames = fit_body_frames(pos[:, markers], **options)
    if anatomical and options.get("reference") is None:
        axes = anatomical_axes(frames.reference, [trial.labels[i] for i in markers], frames.axis,
                               preset=match_preset(trial.labels))
        if axes is not None:
            frames = frames.reoriented(axes, "anatomical")
    return frames


#: Per preset, trunk markers that point the anatomical axes (group means are subtracted).
_DIRECTIONS = {
    "cmu41": {"up": ("C7", "T10", "CLAV", "STRN"), "down": ("LFWT", "RFWT", "LBWT", "RBWT"),
              "left": ("LFWT", "LBWT"), "right": ("RFWT", "RBWT"),
              "front": ("CLAV", "STRN", "LFWT", "RFWT"), "back": ("C7", "T10", "LBWT", "RBWT")},
    "plugin-gait": {"up": ("C7", "T10", "CLAV", "STRN"), "down": ("LASI", "RASI", "LPSI", "RPSI"),
                    "left": ("LASI", "LPSI"), "right": ("RASI", "RPSI"),
                    "front": ("CLAV", "STRN", "LASI", "RASI"), "back": ("C7", "T10", "LPSI", "RPSI")},
}


def anatomical_axes(reference: np.ndarray, labels, axis: int | None = None,
                    preset: str | None = None) -> np.ndarray | None:
    """Rotation (3, 3) whose columns are forward, left, up in the reference's coordinates.

    Up: thorax markers minus pelvis markers; left: left minus right pelvis markers, made
    orthogonal to up; forward = left x up.  With ``axis`` (heading frames) only the turn about
    that axis is chosen: the forward direction, projected on the horizontal plane, becomes the
    first horizontal axis.  ``labels`` name the reference's rows; ``preset`` is the trial's
    marker set (default: the preset whose direction markers ``labels`` hold best).  None when no
    preset fits or the markers needed are absent.
    """
    keys = _label_keys(labels)
    if preset is None:
        have = {k for k in keys if k is not None}
        score = {name: len(have & {m for g in dirs.values() for m in g}) for name, dirs in _DIRECTIONS.items()}
        preset = max(score, key=score.get)
    if preset not in _DIRECTIONS:
        return None
    ref = np.asarray(reference, dtype=np.float64)

    def centre(group):
        rows = [i for i, k in enumerate(keys) if k in group and not np.isnan(ref[i]).any()]
        return ref[rows].mean(axis=0) if rows else None

    d = {name: centre(set(group)) for name, group in _DIRECTIONS[preset].items()}
    if any(d[n] is None for n in ("up", "down", "left", "right")):
        return None
    up = d["up"] - d["down"]
    left = d["left"] - d["right"]
    if np.linalg.norm(up) == 0:
        return None
    z = up / np.linalg.norm(up)
    y = left - (left @ z) * z
    if np.linalg.norm(y) < 1e-6 * np.linalg.norm(left) or np.linalg.norm(y) == 0:
        return None
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    full = np.column_stack([x, y, z])
    if axis is None:
        return full
    i, j = (axis + 1) % 3, (axis + 2) % 3
    phi = np.arctan2(x[j], x[i])  # heading of forward in the horizontal plane
    c, s = np.cos(phi), np.sin(phi)
    turn = np.eye(3)
    turn[i, i], turn[i, j], turn[j, i], turn[j, j] = c, -s, s, c
    return turn
