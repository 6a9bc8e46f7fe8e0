"""numba's compiled kernels for lwpca (:mod:`.kernels` says when they are used; this module is
imported only then, so that numba is never imported at start-up).  Each function follows the
NumPy code it stands for operation by operation (its docstring names it); compiled once per
machine and kept in numba's on-disk cache (module-level functions, so that the cache holds)."""

from __future__ import annotations

import numba
import numpy as np

# error_model="numpy": a division by zero gives inf / NaN, as in NumPy (a degenerate triangle), not
# an exception; fastmath off: IEEE arithmetic in the order written
jit = numba.njit(cache=True, nogil=True, boundscheck=False, fastmath=False, error_model="numpy")


#: helpers inlined into their callers in numba's own IR: LLVM keeps a call to a function that
#: returns tuples, and a call inside a loop stops the loop's vectorisation
inline = numba.njit(inline="always", boundscheck=False, fastmath=False, error_model="numpy")


@inline
def _triangle_at(a0, a1, a2, b0, b1, b2, d0, d1, d2):
    """The triangle of the points (a0, a1, a2), (b0, b1, b2), (d0, d1, d2) mm, as
    :func:`markerfill.bodyframe.plane_frames` sets it up: its centroid, its points about it, the
    unit normal n and the in-plane axes e1 (along the first edge) and e2 = n x e1."""
    cx = (a0 + b0 + d0) / 3.0
    cy = (a1 + b1 + d1) / 3.0
    cz = (a2 + b2 + d2) / 3.0
    q0 = (a0 - cx, a1 - cy, a2 - cz)
    q1 = (b0 - cx, b1 - cy, b2 - cz)
    q2 = (d0 - cx, d1 - cy, d2 - cz)
    u0, u1, u2 = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    v0, v1, v2 = q2[0] - q0[0], q2[1] - q0[1], q2[2] - q0[2]
    n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
    un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    e10, e11, e12 = u0 / un, u1 / un, u2 / un
    e2 = (n1 * e12 - n2 * e11, n2 * e10 - n0 * e12, n0 * e11 - n1 * e10)
    return (cx, cy, cz), (q0, q1, q2), (n0, n1, n2), (e10, e11, e12), e2


@inline
def _in_plane(q, e):
    """The points ``q`` (three (x, y, z)) along the axis ``e``."""
    return (q[0][0] * e[0] + q[0][1] * e[1] + q[0][2] * e[2], q[1][0] * e[0] + q[1][1] * e[1] + q[1][2] * e[2],
            q[2][0] * e[0] + q[2][1] * e[1] + q[2][2] * e[2])


@inline
def _template(p, i0, i1, i2):
    """A member's template (its reference markers ``i0, i1, i2`` on the row ``p`` (markers, 3)
    mm) as :func:`markerfill.bodyframe.template_axes` gives it, as one tuple: the points'
    in-plane coordinates (tx, ty), then the axes [b1; b2; bn] by rows."""
    _, q, n, b1, b2 = _triangle_at(p[i0, 0], p[i0, 1], p[i0, 2], p[i1, 0], p[i1, 1], p[i1, 2],
                                   p[i2, 0], p[i2, 1], p[i2, 2])
    (t0x, t1x, t2x), (t0y, t1y, t2y) = _in_plane(q, b1), _in_plane(q, b2)
    return (t0x, t1x, t2x, t0y, t1y, t2y, b1[0], b1[1], b1[2], b2[0], b2[1], b2[2], n[0], n[1], n[2])


@inline
def _frame_at(pts, r, tm):
    """The frame of row ``r`` of ``pts`` (9, rows): its three reference points' coordinates) for
    the template ``tm`` (:func:`_template`): the rotation R (its entries by rows) and the centroid,
    the formulas of :func:`markerfill.bodyframe.plane_frames` (the in-plane angle's length as
    sqrt(cos² + sin²), not hypot: hypot's guard against overflow is moot at these sizes, and its
    call would not vectorise; it agrees to an ulp)."""
    c, q, n, e1, e2 = _triangle_at(pts[0, r], pts[1, r], pts[2, r], pts[3, r], pts[4, r], pts[5, r],
                                   pts[6, r], pts[7, r], pts[8, r])
    t0x, t1x, t2x, t0y, t1y, t2y, o00, o01, o02, o10, o11, o12, o20, o21, o22 = tm
    # the points' in-plane coordinates and the best in-plane angle (cos, sin)
    p0x, p1x, p2x = _in_plane(q, e1)
    p0y, p1y, p2y = _in_plane(q, e2)
    cs = (p0x * t0x + p1x * t1x + p2x * t2x) + (p0y * t0y + p1y * t1y + p2y * t2y)
    sn = (p0x * t0y + p1x * t1y + p2x * t2y) - (p0y * t0x + p1y * t1x + p2y * t2x)
    h = np.sqrt(cs * cs + sn * sn)
    cs, sn = cs / h, sn / h
    c00, c01, c02 = cs * e1[0] - sn * e2[0], cs * e1[1] - sn * e2[1], cs * e1[2] - sn * e2[2]
    c10, c11, c12 = sn * e1[0] + cs * e2[0], sn * e1[1] + cs * e2[1], sn * e1[2] + cs * e2[2]
    # R = [col0 col1 n] @ [b1; b2; bn]
    return ((c00 * o00 + c10 * o10 + n[0] * o20, c00 * o01 + c10 * o11 + n[0] * o21,
             c00 * o02 + c10 * o12 + n[0] * o22, c01 * o00 + c11 * o10 + n[1] * o20,
             c01 * o01 + c11 * o11 + n[1] * o21, c01 * o02 + c11 * o12 + n[1] * o22),
            (c02 * o00 + c12 * o10 + n[2] * o20, c02 * o01 + c12 * o11 + n[2] * o21,
             c02 * o02 + c12 * o12 + n[2] * o22, c[0], c[1], c[2]))


# the frames of a block of rows, in two loops of six outputs each (each computing the whole
# frame): LLVM vectorises a loop over rows only up to a few arrays written (beyond, the checks
# that they do not overlap are too many), and the frame's divisions and square roots, four rows
# at a time, are most of its cost
@jit
def _frames_first(pts, n, tm, fr):
    """Rows 0-1 of R (``fr[0:6]``) of the first ``n`` rows of ``pts`` (:func:`_frame_at`)."""
    f0, f1, f2, f3, f4, f5 = fr[0], fr[1], fr[2], fr[3], fr[4], fr[5]
    for r in range(n):
        f0[r], f1[r], f2[r], f3[r], f4[r], f5[r] = _frame_at(pts, r, tm)[0]


@jit
def _frames_second(pts, n, tm, fr):
    """Row 2 of R and the centroid (``fr[6:12]``) of the first ``n`` rows of ``pts``."""
    f6, f7, f8, f9, f10, f11 = fr[6], fr[7], fr[8], fr[9], fr[10], fr[11]
    for r in range(n):
        f6[r], f7[r], f8[r], f9[r], f10[r], f11[r] = _frame_at(pts, r, tm)[1]


#: rows per block of :func:`plane_fit` (its scratch arrays, 21 values a row, stay in cache)
_BLOCK_ROWS = 256


@jit
def plane_fit(both, idx, first, c_out, rot_out, local):
    """Every member's frame on every row, and the rows in it: ``both`` (N, markers, 3) mm, its
    first row the template, ``idx`` (M, 3) the members' reference markers; writes ``local``
    (M, N, markers, 3) = ``(both - c) @ rot`` (NaN where a triangle is degenerate) and the
    frames of rows ``first`` on: centroids ``c_out`` (M, N - first, 1, 3) and rotations
    ``rot_out`` (M, N - first, 3, 3).  The
    formulas of :func:`markerfill.bodyframe.plane_frames` (with :func:`~markerfill.bodyframe.template_axes`),
    by blocks of rows: the frames of a block (:func:`_frames_first`, :func:`_frames_second`),
    then its rows in them.  Returns the number of degenerate rows (0: nothing to mend)."""
    n_m = idx.shape[0]
    n_rows, n_mk = both.shape[0], both.shape[1]
    pts = np.empty((9, _BLOCK_ROWS))
    fr = np.empty((12, _BLOCK_ROWS))
    bad = 0
    for k in range(n_m):
        i0, i1, i2 = idx[k, 0], idx[k, 1], idx[k, 2]
        tm = _template(both[0], i0, i1, i2)
        for r0 in range(0, n_rows, _BLOCK_ROWS):
            nb = min(_BLOCK_ROWS, n_rows - r0)
            for r in range(nb):
                for a in range(3):
                    pts[a, r] = both[r0 + r, i0, a]
                    pts[3 + a, r] = both[r0 + r, i1, a]
                    pts[6 + a, r] = both[r0 + r, i2, a]
            _frames_first(pts, nb, tm, fr)
            _frames_second(pts, nb, tm, fr)
            for r in range(nb):
                n = r0 + r
                r00, r01, r02, r10, r11, r12 = fr[0, r], fr[1, r], fr[2, r], fr[3, r], fr[4, r], fr[5, r]
                r20, r21, r22, cx, cy, cz = fr[6, r], fr[7, r], fr[8, r], fr[9, r], fr[10, r], fr[11, r]
                if n >= first:  # (the frames kept: the test rows', to turn their fill back)
                    f = n - first
                    rot_out[k, f, 0, 0], rot_out[k, f, 0, 1], rot_out[k, f, 0, 2] = r00, r01, r02
                    rot_out[k, f, 1, 0], rot_out[k, f, 1, 1], rot_out[k, f, 1, 2] = r10, r11, r12
                    rot_out[k, f, 2, 0], rot_out[k, f, 2, 1], rot_out[k, f, 2, 2] = r20, r21, r22
                    c_out[k, f, 0, 0], c_out[k, f, 0, 1], c_out[k, f, 0, 2] = cx, cy, cz
                if not (abs(r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22) < 10.0):
                    bad += 1  # (NaN: a degenerate triangle; a rotation's entries are bounded)
                for i in range(n_mk):
                    x0, x1, x2 = both[n, i, 0] - cx, both[n, i, 1] - cy, both[n, i, 2] - cz
                    local[k, n, i, 0] = x0 * r00 + x1 * r10 + x2 * r20
                    local[k, n, i, 1] = x0 * r01 + x1 * r11 + x2 * r21
                    local[k, n, i, 2] = x0 * r02 + x1 * r12 + x2 * r22
    return bad


@jit
def take_rows(src, rows, cols, out):
    """``out[i, j] = src[rows[i], cols[j]]``: a 2-D fancy index (a copy: the same bits)."""
    n_c = cols.shape[0]
    for i in range(rows.shape[0]):
        r = rows[i]
        for j in range(n_c):
            out[i, j] = src[r, cols[j]]


@jit
def center(local, n_x, n_full, mu):
    """The mean of every member's first ``n_x`` rows (M, N, d) (the training rows), written to
    ``mu`` (M, d): each column summed row after row and divided by ``n_x``, as
    ``local[:, :n_x].mean(axis=1)`` sums an outer axis; the rows de-meaned in place: every
    member's test rows (``n_x`` on), the training rows of the first ``n_full`` members only (the
    others are de-meaned as they are weighed, :func:`weighted_rows`: one pass fewer)."""
    n_m, n_rows, d = local.shape
    for k in range(n_m):
        for c in range(d):
            mu[k, c] = 0.0
        for n in range(n_x):
            for c in range(d):
                mu[k, c] += local[k, n, c]
        for c in range(d):
            mu[k, c] /= n_x
        for n in range(0 if k < n_full else n_x, n_rows):
            for c in range(d):
                local[k, n, c] -= mu[k, c]


@jit
def weighted_rows(xc, use, t, shift, out):
    """``out[k, i] = (xc[k, use[i]] - shift[k]) * t[i]``: the rows that count, de-meaned
    (``shift`` (M, d): a member's mean, 0 where its rows are de-meaned already) and scaled by
    their weight (what the weighted Gram is the product of; the same operations as de-meaning,
    then ``xc[:, use] * t``).  ``out`` may be ``xc`` itself (``use`` ascending: each row is read
    before it is written)."""
    n_m, d = xc.shape[0], xc.shape[2]
    for k in range(n_m):
        for i in range(use.shape[0]):
            r = use[i]
            w = t[i]
            for c in range(d):
                out[k, i, c] = (xc[k, r, c] - shift[k, c]) * w


@jit
def pose_distances(gt, tt2, x, w, out):
    """The squared pose distances of rows ``x`` (rows, d) to a piece's frames from their
    products ``gt = (t w) @ xᵀ`` (frames, rows) and ``tt2`` (frames,) = Σ w t²:
    ``out = max(min over frames of (-2 gt + tt2) + Σ w x², 0)``, the arithmetic of
    :func:`.refine._pose_weights` in NumPy in one pass over the products instead of three
    (frames outermost: the minimum runs along contiguous rows)."""
    n_f, n_rows = gt.shape
    d = x.shape[1]
    for n in range(n_rows):
        out[n] = gt[0, n] * -2.0 + tt2[0]
    for f in range(1, n_f):
        tf = tt2[f]
        for n in range(n_rows):
            v = gt[f, n] * -2.0 + tf
            out[n] = v if v < out[n] else out[n]  # (finite: the rows are observed)
    for n in range(n_rows):
        s = 0.0
        for a in range(d):
            s += x[n, a] * w[a] * x[n, a]
        v = out[n] + s
        out[n] = v if v > 0.0 else 0.0


@jit
def finish(pred, t_edge, nt, n_b, n_a, wb, wa, use_b, use_a, c, rot, mean, spread):
    """A piece's members' fills, from their predictions in their own frames to the ensemble's
    mean and spread in the trial's, as :func:`.refine._fill_piece` does in NumPy:
    ``pred`` (M, nt + n_b + n_a, 3) mm, the piece's rows then its edge rows (n_b before,
    n_a after); ``t_edge`` (M, n_b + n_a, 3) the edge rows' observed values; each member
    ramped to meet them (offsets: the edge rows' mean residual, 0 at a cut inside the gap;
    weights ``wb``, ``wa`` (nt,), applied where ``use_b`` / ``use_a``), turned back by its
    frames (``c`` (M, >= nt, 1, 3), ``rot`` (M, >= nt, 3, 3)); writes ``mean`` (nt, 3) and
    ``spread`` (nt,) = the root mean square distance of the members to their mean."""
    n_m = pred.shape[0]
    g = np.empty((n_m, nt, 3))
    for k in range(n_m):
        ob0 = ob1 = ob2 = 0.0
        oa0 = oa1 = oa2 = 0.0
        for i in range(n_b):
            ob0 += t_edge[k, i, 0] - pred[k, nt + i, 0]
            ob1 += t_edge[k, i, 1] - pred[k, nt + i, 1]
            ob2 += t_edge[k, i, 2] - pred[k, nt + i, 2]
        if n_b:
            ob0, ob1, ob2 = ob0 / n_b, ob1 / n_b, ob2 / n_b
        for i in range(n_b, n_b + n_a):
            oa0 += t_edge[k, i, 0] - pred[k, nt + i, 0]
            oa1 += t_edge[k, i, 1] - pred[k, nt + i, 1]
            oa2 += t_edge[k, i, 2] - pred[k, nt + i, 2]
        if n_a:
            oa0, oa1, oa2 = oa0 / n_a, oa1 / n_a, oa2 / n_a
        for r in range(nt):
            s0, s1, s2 = pred[k, r, 0], pred[k, r, 1], pred[k, r, 2]
            if use_b:
                s0, s1, s2 = s0 + wb[r] * ob0, s1 + wb[r] * ob1, s2 + wb[r] * ob2
            if use_a:
                s0, s1, s2 = s0 + wa[r] * oa0, s1 + wa[r] * oa1, s2 + wa[r] * oa2
            for b in range(3):
                g[k, r, b] = (s0 * rot[k, r, b, 0] + s1 * rot[k, r, b, 1] + s2 * rot[k, r, b, 2]) + c[k, r, 0, b]
    for r in range(nt):
        for b in range(3):
            m = 0.0
            for k in range(n_m):
                m += g[k, r, b]
            mean[r, b] = m / n_m
        v = 0.0
        for k in range(n_m):
            e0, e1, e2 = g[k, r, 0] - mean[r, 0], g[k, r, 1] - mean[r, 1], g[k, r, 2] - mean[r, 2]
            v += (e0 * e0 + e1 * e1) + e2 * e2
        spread[r] = np.sqrt(v / n_m)


@jit
def _pairwise_sum(a, i0, n):
    """``a[i0:i0 + n].sum()`` with NumPy's own order for n <= 128 (eight running sums
    joined pairwise, then the tail): the same bits as ``np.sum`` over a contiguous row."""
    if n < 8:
        s = 0.0
        for i in range(n):
            s += a[i0 + i]
        return s
    r0, r1, r2, r3 = a[i0], a[i0 + 1], a[i0 + 2], a[i0 + 3]
    r4, r5, r6, r7 = a[i0 + 4], a[i0 + 5], a[i0 + 6], a[i0 + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[i0 + i]
        r1 += a[i0 + i + 1]
        r2 += a[i0 + i + 2]
        r3 += a[i0 + i + 3]
        r4 += a[i0 + i + 4]
        r5 += a[i0 + i + 5]
        r6 += a[i0 + i + 6]
        r7 += a[i0 + i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[i0 + i]
        i += 1
    return s


@jit
def _rank(vals, row, energy):
    """The number of leading eigenpairs that hold ``energy`` of one ascending ``eigh``
    spectrum (negative values as 0), as :func:`.solve._mapping` counts them (0: no energy)."""
    d = vals.shape[1]
    lam = np.empty(d)
    for t in range(d):
        v = vals[row, d - 1 - t]
        lam[t] = v if v > 0.0 else 0.0
    total = _pairwise_sum(lam, 0, d)
    if not total > 0.0:
        return 0
    below = 0
    run = 0.0
    for t in range(d):
        run += lam[t]
        if run / total < energy - 1e-12:
            below += 1
    return min(below + 1, d)


@jit
def regress(vals, vecs, ga, keep, j0, energy, tcw, mu, rj, pred):
    """Every member's map and its prediction of marker j, after the eigendecompositions
    (:func:`.solve._mapping`, then Eq. 2): ``vals`` (2M, d), ``vecs`` (2M, d, d) of the Grams
    ``ga`` (M, d, d) (first M) and of their masked forms (last M), ``keep`` (d,) the
    coordinates that are not marker j's (from ``j0``); writes ``rj`` (M, d, 3), the columns
    of R = Ũ T Uᵀ that give marker j, and ``pred`` (M, T, 3) = ``tcw @ rj + mu[j]`` for the
    weighted test rows ``tcw`` (M, T, d) and the members' means ``mu`` (M, d)."""
    n_m, d = ga.shape[0], ga.shape[1]
    n_t = tcw.shape[1]
    for i in range(n_m):
        k = max(_rank(vals, i, energy), _rank(vals, n_m + i, energy), 1)
        # U (d, k) and Ũ (d, k): the leading eigenvectors, largest first
        u = np.empty((d, k))
        ut = np.empty((d, k))
        for a in range(d):
            for b in range(k):
                u[a, b] = vecs[i, a, d - 1 - b]
                ut[a, b] = vecs[n_m + i, a, d - 1 - b]
        lz0 = vals[n_m + i, d - 1]
        lz0 = lz0 if lz0 > 0.0 else 0.0
        cut = 1e-12 * max(lz0, 1e-300)
        # T = diag(1/λ̃) Ũᵀ (Ã ᵀA) U, with ÃᵀA = ga * keep (rows of marker j zeroed)
        left = np.zeros((k, d))  # Ũᵀ ÃᵀA
        for b in range(k):
            for c in range(d):
                acc = 0.0
                for a in range(d):
                    if keep[a]:
                        acc += ut[a, b] * ga[i, a, c]
                left[b, c] = acc
        tmat = np.empty((k, k))
        for b in range(k):
            lz = vals[n_m + i, d - 1 - b]
            lz = lz if lz > 0.0 else 0.0
            inv = 1.0 / max(lz, 1e-300) if lz > cut else 0.0
            for e in range(k):
                acc = 0.0
                for c in range(d):
                    acc += left[b, c] * u[c, e]
                tmat[b, e] = inv * acc
        # rj = Ũ (T U[j]ᵀ)
        tu = np.empty((k, 3))
        for b in range(k):
            for q in range(3):
                acc = 0.0
                for e in range(k):
                    acc += tmat[b, e] * u[j0 + q, e]
                tu[b, q] = acc
        for a in range(d):
            for q in range(3):
                acc = 0.0
                for b in range(k):
                    acc += ut[a, b] * tu[b, q]
                rj[i, a, q] = acc
        for r in range(n_t):
            for q in range(3):
                acc = 0.0
                for a in range(d):
                    acc += tcw[i, r, a] * rj[i, a, q]
                pred[i, r, q] = acc + mu[i, j0 + q]
