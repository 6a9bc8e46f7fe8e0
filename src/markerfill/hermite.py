"""PCHIP evaluated without building a ``scipy.interpolate.PchipInterpolator``.

:func:`pchip_at` gives, bit for bit, what ``PchipInterpolator(x, y, axis=0,
extrapolate=False)(q)`` gives: the same operations in the same order on the same numbers (its
``_find_derivatives`` and ``_edge_case``, ``CubicHermiteSpline``'s coefficients, and the
evaluation of ``PPoly``: the interval ``x[i] <= q < x[i + 1]``, the last one at ``q == x[-1]``,
and ``(((0 + c3) + c2 s) + c1 s²) + c0 s³`` with ``s = q - x[i]``).  Why: the whole-frame
regressor bridges many small column groups of a short trial, where building and calling an
interpolator per group cost ~10x the arithmetic (issue 15: heavy real trials under ``auto``).
"""

from __future__ import annotations

import numpy as np


def pchip_at(x: np.ndarray, y: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Values (len(q), columns) at ``q`` of the PCHIP through knots ``x`` (K >= 2, strictly
    increasing, frames as floats) with values ``y`` (K, columns), finite; NaN where ``q`` lies
    outside ``x[0]..x[-1]`` (no extrapolation)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    hk = (x[1:] - x[:-1])[:, None]  # (K - 1, 1), as scipy reshapes x before differencing
    mk = (y[1:] - y[:-1]) / hk
    d = _derivatives(hk, mk, y)
    # the piece each query falls in, and its coefficients only there
    i = np.minimum(np.searchsorted(x, q, side="right") - 1, x.size - 2)
    inside = (q >= x[0]) & (q <= x[-1])
    i = np.where(inside, i, 0)
    h = hk[i]
    slope = mk[i]
    d0, d1 = d[i], d[i + 1]
    t = (d0 + d1 - 2 * slope) / h
    c0 = t / h
    c1 = (slope - d0) / h - t
    s = (q - x[i])[:, None]
    z2 = s * s
    out = (((0.0 + y[i] * 1.0) + d0 * s) + c1 * z2) + c0 * (z2 * s)
    out[~inside] = np.nan
    return out


def _derivatives(hk: np.ndarray, mk: np.ndarray, y: np.ndarray) -> np.ndarray:
    """PCHIP's derivatives at the knots (K, columns): the weighted harmonic mean of the slopes
    ``mk`` either side of an inner knot (0 where they differ in sign or one is 0), the one-sided
    three-point estimate at the ends, the chord when there are two knots."""
    d = np.zeros_like(y)
    if y.shape[0] == 2:
        d[0] = mk[0]
        d[1] = mk[0]
        return d
    with np.errstate(divide="ignore", invalid="ignore"):
        d[1:-1] = inner_slope(hk[:-1], hk[1:], mk[:-1], mk[1:])
    d[0] = end_slope(hk[0], hk[1], mk[0], mk[1])
    d[-1] = end_slope(hk[-1], hk[-2], mk[-1], mk[-2])
    return d


def inner_slope(h0: np.ndarray, h1: np.ndarray, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """PCHIP's derivative at an inner knot: 0 where the slopes ``m0`` (before) and ``m1``
    (after) differ in sign or one is 0, else their harmonic mean weighted by the spacings ``h0``,
    ``h1`` (scipy's ``_find_derivatives``; the caller silences the divisions by 0 it discards)."""
    flat = (np.sign(m1) != np.sign(m0)) | (m1 == 0) | (m0 == 0)
    w1, w2 = 2 * h1 + h0, h1 + 2 * h0
    return np.where(flat, 0.0, 1.0 / ((w1 / m0 + w2 / m1) / (w1 + w2)))


def end_slope(h0: np.ndarray, h1: np.ndarray, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """PCHIP's derivative at an end knot: the one-sided three-point estimate from the end interval
    (spacing ``h0``, slope ``m0``) and the next (``h1``, ``m1``), kept in shape (scipy's ``_edge_case``)."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    off = np.sign(d) != np.sign(m0)
    big = ~off & (np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3. * np.abs(m0))
    return np.where(off, 0.0, np.where(big, 3. * m0, d))
