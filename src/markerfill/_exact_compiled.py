"""numba's compiled kernels that give the bits of the NumPy code they stand for (the acceptance
step's tables, the skeleton's distance sums, a trial's masks and masked copies): whether they
run changes no fill, only its time.
Imported only through :func:`markerfill.exact_kernels.get`, where numba is loaded already.
Module-level functions, so that numba's on-disk cache holds them."""

from __future__ import annotations

import numba
import numpy as np

# fastmath off (IEEE arithmetic in the order written, no fused multiply-add: NumPy's bits);
# error_model="numpy": NaN and inf as NumPy gives them, no exception
jit = numba.njit(cache=True, nogil=True, boundscheck=False, fastmath=False, error_model="numpy")
#: helpers inlined into their callers in numba's own IR (LLVM keeps calls that return tuples)
inline = numba.njit(inline="always", boundscheck=False, fastmath=False, error_model="numpy")


@inline
def _squared_distance(a0, a1, a2, b0, b1, b2):
    """((a0 - b0)² + (a1 - b1)²) + (a2 - b2)²: the order in which
    :func:`markerfill.constraints._distances` (and a sum over a last axis of three) adds them."""
    x, y, z = a0 - b0, a1 - b1, a2 - b2
    return (x * x + y * y) + z * z


@jit
def grounded_columns(pos, obs, marker, rows, d, count, lo, hi, spread):
    """The tables of :meth:`markerfill.constraints.GroundedRanges._of` for ``marker``, NumPy's bits:
    ``pos`` (frames, markers, 3) mm, ``obs`` (frames, markers) the usable observed samples,
    ``rows`` the frames taken (the marker observed); ``d`` (rows, markers) scratch (the distances).
    Writes per marker: ``count`` the rows both are observed (the marker itself: 0), ``lo``/``hi``
    the smallest and largest distance over them (inf / -inf where none), ``spread`` its standard
    deviation there (inf below two rows).

    The same operations in the same order: each distance ((dx² + dy²) + dz², its root, as
    :func:`markerfill.constraints._distances`), the range as fmin/fmax (NaN passed over), the sums
    of the mean and of the squared deviations row after row (as numpy adds the rows of a
    C-ordered 2-D array per column), the rows not shared adding 0."""
    n = pos.shape[1]
    n_rows = rows.shape[0]
    for c in range(n):
        count[c] = 0
        lo[c] = np.inf
        hi[c] = -np.inf
        spread[c] = 0.0  # (the sum of the distances, then of the squared deviations)
    for i in range(n_rows):
        r = rows[i]
        m0, m1, m2 = pos[r, marker, 0], pos[r, marker, 1], pos[r, marker, 2]
        for c in range(n):
            d[i, c] = np.sqrt(_squared_distance(pos[r, c, 0], pos[r, c, 1], pos[r, c, 2], m0, m1, m2))
    for i in range(n_rows):
        r = rows[i]
        for c in range(n):
            x = d[i, c]
            if x < lo[c]:  # (False for NaN: fmin's value)
                lo[c] = x
            if x > hi[c]:
                hi[c] = x
            if obs[r, c] and c != marker:
                count[c] += 1
                spread[c] += x
    for c in range(n):
        if count[c] == 0:
            lo[c] = np.inf
            hi[c] = -np.inf
        spread[c] = spread[c] / max(count[c], 1)  # the mean
    mean = spread.copy()
    for c in range(n):
        spread[c] = 0.0
    for i in range(n_rows):
        r = rows[i]
        for c in range(n):
            if obs[r, c] and c != marker:
                e = d[i, c] - mean[c]
                spread[c] += e * e
    for c in range(n):
        spread[c] = np.sqrt(spread[c] / max(count[c], 1)) if count[c] >= 2 else np.inf


@jit
def extent_and_steps(pos, obs, lo, hi, max_step):
    """The observed volume and every marker's largest step of :func:`markerfill.constraints.observed_ranges`:
    ``pos`` (frames, markers, 3) mm, ``obs`` the usable observed samples; ``lo``/``hi`` (3,) the
    smallest and largest coordinate of the observed samples (start them at inf / -inf),
    ``max_step`` (markers,) the largest finite distance between consecutive frames both observed
    (start it at -1: none).  Minima and maxima are exact in any order; each step
    ((dx² + dy²) + dz², its root) as :func:`markerfill.constraints._top_steps` computes it."""
    n_frames, n = obs.shape
    for f in range(n_frames):
        for c in range(n):
            if obs[f, c]:
                for a in range(3):
                    v = pos[f, c, a]
                    if v < lo[a]:
                        lo[a] = v
                    if v > hi[a]:
                        hi[a] = v
                if f > 0 and obs[f - 1, c]:
                    s = np.sqrt(_squared_distance(pos[f, c, 0], pos[f, c, 1], pos[f, c, 2],
                                                  pos[f - 1, c, 0], pos[f - 1, c, 1], pos[f - 1, c, 2]))
                    if s > max_step[c] and s < np.inf:  # (NaN and inf: not a step)
                        max_step[c] = s


@jit
def neighbour_ranges(pos, obs, sel, order, ok, d_lo, d_hi, n_both):
    """The distance ranges of :func:`markerfill.constraints.observed_ranges`' candidate
    neighbours: for every marker ``sel[s]`` and its candidates ``order[s]`` (where ``ok``), over
    the frames both are observed, the smallest and largest distance (``d_lo``/``d_hi`` (sel, k),
    started at inf / -inf; a NaN distance, from an infinite coordinate, stays, as numpy's minimum
    keeps it) and their number (``n_both``, started at 0)."""
    n_frames = obs.shape[0]
    n_sel, k = order.shape
    for f in range(n_frames):
        for s in range(n_sel):
            i = sel[s]
            if not obs[f, i]:
                continue
            p0, p1, p2 = pos[f, i, 0], pos[f, i, 1], pos[f, i, 2]
            for q in range(k):
                j = order[s, q]
                if not (ok[s, q] and obs[f, j]):
                    continue
                dist = np.sqrt(_squared_distance(p0, p1, p2, pos[f, j, 0], pos[f, j, 1], pos[f, j, 2]))
                n_both[s, q] += 1
                if d_lo[s, q] == d_lo[s, q] and (dist != dist or dist < d_lo[s, q]):
                    d_lo[s, q] = dist
                if d_hi[s, q] == d_hi[s, q] and (dist != dist or dist > d_hi[s, q]):
                    d_hi[s, q] = dist


@jit
def pair_sums(pos, rows, a, b, sums, seen_count):
    """The running sums of :func:`markerfill.skeleton.distance_stats`, NumPy's bits: over the
    frames ``rows`` of ``pos`` (frames, markers, 3) mm, in order, for every pair ``a[p]``,
    ``b[p]``: ``sums[0, p]`` the frames both are observed, ``sums[1, p]`` the sum of their
    distance, ``sums[2, p]`` of its square (added to what ``sums`` holds); ``seen_count``
    (markers,) the frames each is observed.  As the NumPy code does it: a missing sample's
    coordinates count as 0, a pair's squared distance ((dx² + dy²) + dz²) is multiplied by 1.0 or
    0.0 (both observed or not) before its root, and every frame's terms are added, 0 or not."""
    n = pos.shape[1]
    seen = np.empty(n, dtype=np.float64)
    x = np.empty((n, 3))
    for i in range(rows.shape[0]):
        f = rows[i]
        for m in range(n):
            ok = not (np.isnan(pos[f, m, 0]) or np.isnan(pos[f, m, 1]) or np.isnan(pos[f, m, 2]))
            seen[m] = 1.0 if ok else 0.0
            seen_count[m] += 1 if ok else 0
            for k in range(3):
                x[m, k] = pos[f, m, k] if ok else 0.0
        for p in range(a.shape[0]):
            i0, i1 = a[p], b[p]
            d2 = _squared_distance(x[i0, 0], x[i0, 1], x[i0, 2], x[i1, 0], x[i1, 1], x[i1, 2])
            both = seen[i0] * seen[i1]
            d2 *= both
            sums[0, p] += both
            sums[1, p] += np.sqrt(d2)
            sums[2, p] += d2


# -- a trial's (frames, markers) masks and masked copies: one pass over its samples ----------
#: the tests of :func:`sample_test`, in the order of :data:`markerfill.exact_kernels.SAMPLE_TESTS`
ANY_NAN, ALL_NAN, ALL_FINITE, WITHIN = 0, 1, 2, 3


@jit
def sample_test(pos, kind, limit, out):
    """``out[f, m]`` for every sample ``pos[f, m]`` (frames, markers, 3): any coordinate NaN
    (``kind`` :data:`ANY_NAN`), all NaN (:data:`ALL_NAN`), all finite (:data:`ALL_FINITE`), or all
    within [-limit, limit] (:data:`WITHIN`: False for NaN, as two comparisons give it)."""
    for f in range(pos.shape[0]):
        for m in range(pos.shape[1]):
            x, y, z = pos[f, m, 0], pos[f, m, 1], pos[f, m, 2]
            if kind == ANY_NAN:
                out[f, m] = np.isnan(x) or np.isnan(y) or np.isnan(z)
            elif kind == ALL_NAN:
                out[f, m] = np.isnan(x) and np.isnan(y) and np.isnan(z)
            elif kind == ALL_FINITE:
                out[f, m] = np.isfinite(x) and np.isfinite(y) and np.isfinite(z)
            else:
                out[f, m] = ((x >= -limit and x <= limit) and (y >= -limit and y <= limit)
                             and (z >= -limit and z <= limit))


@jit
def copy_where(dst, src, where):
    """``dst[f, m] = src[f, m]`` (frames, markers, 3) where ``where[f, m]``: the bits copied."""
    for f in range(dst.shape[0]):
        for m in range(dst.shape[1]):
            if where[f, m]:
                dst[f, m, 0], dst[f, m, 1], dst[f, m, 2] = src[f, m, 0], src[f, m, 1], src[f, m, 2]


@jit
def fill_where(dst, value, where):
    """``dst[f, m] = value`` (all three coordinates) where ``where[f, m]``."""
    for f in range(dst.shape[0]):
        for m in range(dst.shape[1]):
            if where[f, m]:
                dst[f, m, 0] = value
                dst[f, m, 1] = value
                dst[f, m, 2] = value
