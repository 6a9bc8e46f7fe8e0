"""Local frames for lwpca's refined solver: rows expressed in a frame fitted to reference
markers (the gap marker's most rigid neighbours, or the window's most rigid set), so the
regression learns shape rather than where the body is in the room."""

from __future__ import annotations

import itertools

import numpy as np

from ...bodyframe import plane_frames, rotations_onto, template_axes
from . import kernels as _kernels


#: members' arrays (members x rows x 3 markers) larger than this many float64 are worked on one
#: member at a time (one temporary of a member's size instead of all members'; the same
#: arithmetic either way), and their frames fitted one member at a time where their triangles
#: (members x rows x 9) exceed it: the largest arrays of a fill on a short trial (issue 15:
#: memory), while small pieces keep the fewer, stacked calls (speed)
_MEMBER_LOOP_ELEMENTS = 1 << 16


# -- body frames ------------------------------------------------------------------------------
def _rigid_order(x: np.ndarray, ref: np.ndarray, j: int) -> np.ndarray:
    """Reference markers (indices into ``ref``) by how little their distance to marker ``j``
    varies over the training rows ``x`` (F, n, 3), most rigid first: j's own segment first."""
    idx = np.flatnonzero(ref & (np.arange(ref.size) != j))
    step = max(1, x.shape[0] // 400)
    xs = x[::step]
    # (x² + y²) + z² coordinate by coordinate: the bits of a sum over a last axis of three (and of
    # np.linalg.norm), without the (rows, markers, 3) differences and their slow short-axis reduce
    dist = None
    for a in range(3):
        v = xs[:, idx, a] - xs[:, j, a][:, None]
        v *= v
        dist = v if dist is None else dist + v
    np.sqrt(dist, out=dist)
    # the standard deviation over rows as np.std computes it (the mean, the squared deviations,
    # their mean, the root: the same ufuncs on the same bits) without its generic machinery
    dev = dist - np.add.reduce(dist, axis=0, keepdims=True) / dist.shape[0]
    np.multiply(dev, dev, out=dev)
    spread = np.sqrt(np.add.reduce(dev, axis=0) / dist.shape[0])
    return idx[np.argsort(spread, kind="stable")]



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
    reference markers and shared by the pieces that ask for the same set: the rigid fallback
    (:func:`.fallbacks._rigid_fallback`), which needs any row of the window; the regression's
    own frames are fitted to each piece's rows (:func:`_piece_frames`).

    A frame depends only on its row and its reference markers, so pieces that share
    neighbours reuse one fit instead of refitting their rows.  The
    template (any fixed shape of the set: its first complete row) only fixes a constant
    rotation of the frame, which the regression is invariant to.
    """

    #: reference sets kept (least recently used dropped first): a fit is 12 floats per row, and a
    #: window with hundreds of pieces would otherwise hold hundreds of them (issue 15: memory);
    #: a dropped set is refitted identically if asked again
    CACHED_SETS = 24

    def __init__(self, x_all: np.ndarray, obs: np.ndarray, window_start: int):
        self.x_all, self.obs, self.window_start = x_all, obs, window_start
        self._cache: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def frames(self, markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centroids (N, 1, 3), rotations (N, 3, 3)) of all rows on ``markers`` (indices);
        NaN on rows where one of them is missing."""
        key = tuple(int(k) for k in markers)
        if key in self._cache:
            self._cache[key] = self._cache.pop(key)  # most recently used last
        else:
            while len(self._cache) >= self.CACHED_SETS:
                self._cache.pop(next(iter(self._cache)))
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



def _to_local(rows: np.ndarray, c: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Rows (..., N, markers, 3) mm in the frames (centroids (..., N, 1, 3), rotations (..., N, 3, 3)):
    ``(rows - c) @ rot``, computed as ``rows @ rot - c @ rot`` so that no temporary of the rows'
    size is made beside the result (issue 15: memory; the same values up to rounding)."""
    local = np.matmul(rows, rot)
    del rows  # (freed here where the caller hands its rows over: a short trial's peak, issue 15)
    _in_place(np.subtract, local, np.matmul(c, rot))
    return local


#: elements of numpy's iteration buffer in :func:`_in_place`
_SMALL_BUFFER = 256


def _in_place(ufunc, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``ufunc(a, b, out=a)`` with numpy's iteration buffer kept small: for an operand broadcast
    against the other numpy allocates a buffer of as many elements as the operation has (up to
    its 8192: a larger operation keeps it), as large as the operands on a short trial's piece
    (issue 15: memory).  Elementwise: the same values whatever the buffer."""
    if a.size > np.getbufsize():
        return ufunc(a, b, out=a)
    old = np.setbufsize(_SMALL_BUFFER)
    try:
        return ufunc(a, b, out=a)
    finally:
        np.setbufsize(old)



def _degenerate(c, rot, idx, x0, rows_of, gathered):
    """Rotations of degenerate triangles (NaN in ``rot`` (m, N, 3, 3)) by the general fit
    (:func:`.bodyframe.rotations_onto`) against the template ``x0``: ``idx`` (m, 3) the members'
    reference markers, ``rows_of(ref_k)`` the rows (N, markers, 3), or, ``gathered``, those
    markers' rows alone."""
    # a rotation's entries are bounded: one sum per member is finite iff all of them are
    for k in np.flatnonzero(~np.isfinite(rot.reshape(rot.shape[0], -1).sum(axis=1))):
        bad = ~np.isfinite(rot[k]).all(axis=(1, 2))  # degenerate triangles: the general fit
        ref_k = idx[k]
        at_bad = rows_of(ref_k)[bad] if gathered else rows_of(ref_k)[bad][:, ref_k]
        rot[k, bad] = rotations_onto(at_bad - c[k, bad], x0[ref_k] - x0[ref_k].mean(axis=0))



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



class _Members:
    """A piece's members, each its rows in its own frame: ``rows(k0, k1)`` gives members
    k0:k1 (training rows (m, N, markers, 3), test rows (m, T, markers, 3)), taken from stacked
    arrays or computed when asked; ``groups`` the (k0, k1) to ask for: all at once, or one at
    a time where the members' arrays are large (:data:`_MEMBER_LOOP_ELEMENTS`); ``frames`` the
    test rows' frames, as :func:`_piece_frames` returns them."""

    def __init__(self, count, rows, frames, one_by_one=False):
        self.count, self.rows, self.frames = count, rows, frames
        self.groups = [(k, k + 1) for k in range(count)] if one_by_one else [(0, count)]
        #: every member's rows in one C-ordered (M, N + T, markers, 3) array where the compiled
        #: kernels made them (:mod:`.kernels`: the caller de-means and weighs them there), else None
        self.whole = None

    @classmethod
    def stacked(cls, xl, tl, frames, whole=None):
        out = cls(xl.shape[0], lambda k0, k1: (xl[k0:k1], tl[k0:k1]), frames)
        out.whole = whole
        return out



def _piece_frames(x, test, nt, jp, colsu, p, info, both=None, lazy=False, budget=None, regather=None,
                  stacked=None):
    """The members of a piece's fill, stacked: (training rows (M, N, markers, 3), test rows
    (M, T, markers, 3), frames of the test rows (centroids (M, T, 1, 3), rotations (M, T, 3, 3)
    or None) or None), each member's rows in its own frame.  One member per frame: the global
    frame, the "body" or "centroid" frame, or, for "local", one per set of the gap marker's
    rigid neighbours (``p.ref_markers`` of them; ``p.ensemble`` sets, see :func:`_subsets`).

    A local frame is fitted to the rows the piece uses only (its training rows ``x`` and test
    rows ``test``, where the predictors are observed by construction), all members in one
    vectorised fit; its template (the first training row's shape) only fixes a constant
    rotation, which the regression is invariant to.  ``both``: ``x`` and ``test`` already
    stacked in one array (``x`` and ``test`` its views), which saves a copy.  ``lazy``: a
    :class:`_Members` instead, whose local-frame members are computed one at a time where they
    are large (the same values).  ``budget``: float64 values above which the members' arrays count
    as large, where that is below the fixed bounds (a small trial's fraction: issue 15, memory).
    ``regather(cols=None)``: ``both`` gathered again (its columns ``cols`` only, given), the same
    values and layout: members computed one at a time then gather their rows when they need them
    instead of holding ``both`` between them (issue 15: memory).  ``stacked``: float64 values up
    to which the members' arrays are stacked all the same (a fraction of a trial whose peak they
    do not set: fewer, larger calls, the same values)."""
    if lazy:
        got = _piece_frames(x, test, nt, jp, colsu, p, info, both=both, lazy=None, budget=budget, regather=regather,
                            stacked=stacked)
        return got if isinstance(got, _Members) else _Members.stacked(*got)
    if p.frame == "global":
        return x[None], test[None], None
    ref = np.arange(colsu.size) != jp
    if p.frame == "local" and (p.ref_markers or 3) == 3:
        order = _rigid_order(x, ref, jp)
        sets = [np.sort(order[list(ranks)]) for ranks in _subsets(order.size, 3, p.ensemble)]
        if sets:
            if both is None:
                both = np.concatenate([x, test])
            idx = np.array(sets)  # (M, 3) reference markers of each member
            n_m, n_all = idx.shape[0], both.shape[0]
            limit = _MEMBER_LOOP_ELEMENTS if budget is None else min(_MEMBER_LOOP_ELEMENTS, budget)
            one_by_one = n_m * both.size > max(limit, stacked or 0)
            by_member = n_m * n_all * 9 > limit  # (the frames' own arrays: their triangles)
            n_x = x.shape[0]
            # the test rows' frames (to turn the fill back), filled in as each member is fitted
            frames = (np.empty((n_m, n_all - n_x, 1, 3)), np.empty((n_m, n_all - n_x, 3, 3)))
            kern = None if one_by_one else _kernels.get()  # (compiled: stacked members of a heavy fill)
            if kern is not None:
                # the compiled fit and change of frame: one pass over each row (the same formulas;
                # its templates: both's first row, x[0]), the test rows' frames kept
                both = np.ascontiguousarray(both, dtype=float)
                local = np.empty((n_m,) + both.shape)
                if not kern.plane_fit(both, idx, n_x, frames[0], frames[1], local):
                    if lazy is None:  # (for _fill_piece: the whole array, which it de-means and weighs in place)
                        return _Members.stacked(local[:, :n_x], local[:, n_x:], frames, whole=local)
                    return local[:, :n_x], local[:, n_x:], frames
                del local  # degenerate triangles (rare): the NumPy path below, which mends them
            with np.errstate(invalid="ignore", divide="ignore"):
                tx, ty, onto = template_axes(x[0, idx])  # every member's template once (each its own bits)
            x0 = x[0]  # (the first training row: the degenerate triangles' template)
            if not one_by_one or lazy is not None:
                regather = None  # (stacked members: ``both`` held throughout)

            def coords_of(a0, a1):
                """(3, 3, m, N + T): the reference markers of members a0:a1 (one, where gathered
                again), coordinate by coordinate."""
                picked = both[:, idx[a0:a1]] if regather is None else regather(idx[a0])[:, None]
                return np.ascontiguousarray(picked.transpose(2, 3, 1, 0))

            def fit(k0, k1):
                """(centroids (m, N + T, 1, 3), rotations (m, N + T, 3, 3)) of members k0:k1."""
                groups = [(k, k + 1) for k in range(k0, k1)] if by_member else [(k0, k1)]
                # (c, and the rotations of a single group, made once the fit's temporaries are gone)
                c, rot = None, None if len(groups) == 1 else np.empty((k1 - k0, n_all, 3, 3))
                # fitted coordinate plane by coordinate plane (:func:`plane_frames`), member by
                # member where the members' arrays are large (their temporaries are the peak of a
                # fill on a short trial: issue 15, memory)
                for a0, a1 in groups:
                    # (the coordinates (3, 3, m, N + T) handed over: plane_frames frees them once read)
                    with np.errstate(invalid="ignore", divide="ignore"):
                        cc, got = plane_frames(coords_of(a0, a1), None,
                                               out=None if rot is None else rot[a0 - k0: a1 - k0],
                                               axes=(tx[:, a0:a1], ty[:, a0:a1], onto[a0:a1]))
                    if len(groups) == 1:
                        rot = got
                    if c is None:
                        c = np.empty((k1 - k0, n_all, 1, 3))
                    c[a0 - k0: a1 - k0, :, 0] = cc.transpose(1, 2, 0)
                    del cc
                _degenerate(c, rot, idx[k0:k1], x0, lambda ref_k: both if regather is None else regather(ref_k),
                            regather is not None)
                return c, rot

            if one_by_one:
                # member by member: one member's frames and (rows, markers, 3) at a time (issue 15: memory)
                def rows(k0, k1):
                    c, rot = fit(k0, k1)
                    frames[0][k0:k1], frames[1][k0:k1] = c[:, n_x:], rot[:, n_x:]
                    local = _to_local((both if regather is None else regather())[None], c, rot)
                    return local[:, :n_x], local[:, n_x:]

                members = _Members(n_m, rows, frames, one_by_one=True)
                if regather is not None:  # (the members gather their rows: none held between them)
                    both = x = test = None
                    x0 = x0.copy()
                if lazy is None:
                    return members
                got = [rows(k, k + 1) for k in range(n_m)]
                return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got]), frames
            c, rot = fit(0, n_m)
            frames[0][:], frames[1][:] = c[:, n_x:], rot[:, n_x:]
            local = _to_local(both[None], c, rot)
            return local[:, :n_x], local[:, n_x:], frames
    elif p.frame == "local":
        order = _rigid_order(x, ref, jp)
        members = []
        for ranks in _subsets(order.size, p.ref_markers, p.ensemble):
            refs = np.sort(order[list(ranks)])
            bf = _BodyFrame("body", np.isin(np.arange(colsu.size), refs), x[:1])
            frame = bf.fit(test)
            members.append((bf.to_local(x, bf.fit(x)), bf.to_local(test, frame), frame))
        if members:
            return (np.stack([mm[0] for mm in members]), np.stack([mm[1] for mm in members]),
                    (np.stack([mm[2][0] for mm in members]), np.stack([mm[2][1] for mm in members])))
    else:
        need = 1 if p.frame == "centroid" else 3
        if p.ref_markers is not None and ref.sum() > p.ref_markers:
            ref = _rigid_subset(np.where(np.isnan(test[:nt]), 0.0, test[:nt]), ref, p.ref_markers)
        if ref.sum() >= need:
            bf = _BodyFrame("centroid" if p.frame == "centroid" else "body", ref, test[:nt])
            c, rot = bf.fit(test)
            return (bf.to_local(x, bf.fit(x))[None], bf.to_local(test, (c, rot))[None],
                    (c[None], None if rot is None else rot[None]))
    if ref.any():
        # fewer predictors than a rotation needs: their centroid's frame still takes out where the
        # body is in the room (a subject walking on looks like a new pose in the global frame)
        bf = _BodyFrame("centroid", ref, test[:nt])
        c, _ = bf.fit(test)
        info.setdefault("frame", []).append("fewer than 3 predictors for a body frame: their centroid's frame")
        return bf.to_local(x, bf.fit(x))[None], bf.to_local(test, (c, None))[None], (c[None], None)
    info.setdefault("frame", []).append("no predictor for a body frame: global frame")
    return x[None], test[None], None
