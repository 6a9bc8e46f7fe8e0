"""lwpca's plan: which rows are solved together, and what trains them.

Gap samples within ``flank`` frames of each other form a cluster; a cluster is cut into
pieces of at most ``window`` frames, each solved in its own local window (the piece plus
``flank`` frames each side) with training chunks of the same length (:func:`_plan`,
:func:`_chunks_for`).  Inside a window, a gap is cut where the set of other missing markers
changes (:func:`_segments`).  The spatial distances of the mask come from the skeleton graph
(:func:`marker_distances`, mm).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ...constraints import observed_mask, split_gap
from ...gaps import runs
from ...skeleton import skeleton_for
from ...trial import Trial
from . import kernels as _kernels


# -- spatial distances ------------------------------------------------------------------------
def marker_distances(trial: Trial, training: Sequence[Trial] = ()) -> np.ndarray:
    """(markers, markers) mm: shortest-path distances on the trial's skeleton graph.

    Uses :func:`markerfill.skeleton.skeleton_for`, with the training trials for the marker
    pairs the trial never shows together (a marker missing throughout gets its edges from
    them).  Unreachable pairs get a huge distance (weight 0).
    """
    # (the skeleton's own float64 table, not a copy of it: a short trial's peak, issue 15)
    return np.asarray(skeleton_for(trial, training=training).distances(), dtype=float)



def _segments(mmiss: np.ndarray, j: int, a: int, b: int, min_len: int) -> list[tuple[int, int, int]]:
    """Cut the gap (marker j, rows a..b) where the set of other missing markers changes.

    Each piece gets a model that uses every marker observed through it, instead of only those
    observed through the whole gap.  Pieces shorter than ``min_len`` frames are merged into a
    neighbour (their missing sets are united), shortest first (:func:`markerfill.constraints.split_gap`,
    which the acceptance step's pieces share).
    """
    return [(j, a0, b0) for a0, b0 in split_gap(mmiss, j, a, b, min_len)]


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
                step: int = 1, reach: tuple[int, int] | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Training chunks (array, the window row each of its rows stands for) for rows w0:w1.

    Training trials: consecutive chunks of ``length`` frames (a shorter trial whole), the
    ``n_chunks`` where the window's target markers are observed most often, placed on the
    window's rows as the paper places its training samples (offset 0).  The gappy trial itself:
    the ``n_chunks`` chunks nearest to the window on either side, never overlapping it, placed
    at their true frame offset (``true_offsets``, so the temporal mask weighs real time) or at 0.
    ``reach`` (first, stop) frames of the trial: the gappy trial's chunks are cut to these rows
    (the rows the temporal mask reaches at all; rows beyond would never enter a Gram).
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
    out = _Chunks((arr[::step], np.arange(0, arr.shape[0], step)) for *_, arr in cands[:n_chunks])
    out.own_starts = [None] * len(out)
    if self_pos is not None:
        f = self_pos.shape[0]
        near = []
        for k in range(1, n_chunks + 1):
            for st, en in ((w0 - k * length, w0 - (k - 1) * length), (w1 + (k - 1) * length, w1 + k * length)):
                st, en = max(st, 0), min(en, f)
                if en - st >= 8:
                    near.append((k, st, en))
        for _, st, en in sorted(near)[:n_chunks]:
            if reach is not None:
                st, en = max(st, reach[0]), min(en, reach[1])
                if en - st < 8:
                    continue
            out.append((self_pos[st:en], np.arange(en - st) + (st - w0 if true_offsets else 0)))
            out.own_starts.append(st)
    return out



class _Chunks(list):
    """:func:`_chunks_for`'s list of (array, window rows), with ``own_starts``: for each chunk,
    the trial frame its first row is (the trial's own chunks, views of its positions), or None
    (a training trial's chunk)."""

    own_starts: list



#: on a lean stack, a gather of more than 1/this of the trial's positions, and of at most
#: :data:`SHORT_GATHER_VALUES` (a short trial: :meth:`_StackedRows.short_gather`), is made marker
#: by marker, without the index arrays of its size a single fancy index builds, and a piece's
#: members worked one at a time gather it again rather than hold it between them (0: never)
_SHORT_GATHER_SHARE = 16
#: float64 values of a gather small enough to be made again or marker by marker for little time
SHORT_GATHER_VALUES = 1 << 15


class _StackedRows:
    """A window's training rows as one (rows, markers, 3) mm stack: the chunks in order, then
    the window's own rows; the trial's own rows are not copied (issue 15: that copy was the
    largest array of a fill on a short trial) but gathered from the trial's positions when a
    piece asks for them (:meth:`gather`), the same values as in the stacked copy.
    ``stack[key]`` builds the whole stack once, for the code that indexes it freely (the rigid
    fallback)."""

    def __init__(self, chunks, window: np.ndarray, trial_rows: tuple[np.ndarray, int] | None = None,
                 seen: np.ndarray | None = None):
        starts = getattr(chunks, "own_starts", None)
        pos, w0 = trial_rows if trial_rows is not None else (None, 0)
        # ``seen``: the trial's observed mask (frames, markers) where the caller has it: the own
        # rows' part of :meth:`observed` is read from it instead of testing their coordinates again
        self._seen = seen
        lazy = pos is not None and starts is not None and pos.flags.c_contiguous
        train, frames = [], []
        if lazy:
            for (arr, _), st in zip(chunks, starts):
                if st is None:
                    if frames:  # a training chunk after the trial's own: keep the plain stack
                        lazy = False
                        break
                    train.append(arr)
                else:
                    frames.append(np.arange(st, st + arr.shape[0]))
            frames.append(np.arange(w0, w0 + window.shape[0]))
        self._parts = [arr for arr, _ in chunks] + [window]
        self._whole = None
        #: a lean stack (the acceptance step's re-run, beside the checks' context): its short
        #: trial's gathers made marker by marker, and again where needed (:meth:`short_gather`)
        self.lean = False
        n_rows = sum(a.shape[0] for a in self._parts)
        self.shape = (n_rows,) + window.shape[1:]
        #: float64 values of the trial's positions (of the stack's, without them): what a
        #: piece's temporaries are bounded against (issue 15: memory)
        self.trial_values = pos.size if pos is not None else n_rows * int(np.prod(window.shape[1:]))
        if lazy:
            self._train = np.concatenate(train).reshape(-1, window.shape[1] * 3) if train else None
            self._n_train = sum(a.shape[0] for a in train)
            self._frame_of = np.concatenate(frames)
            self._flat = pos.reshape(pos.shape[0], -1)
        else:
            self._flat = None

    def observed(self) -> np.ndarray:
        """(rows, markers) bool: the marker observed (no NaN coordinate) on that row."""
        if self._flat is not None and self._seen is not None:
            train = [] if self._train is None else [observed_mask(self._train.reshape(self._n_train, -1, 3))]
            return np.concatenate(train + [self._seen[self._frame_of]])
        return np.concatenate([observed_mask(a) for a in self._parts])

    def short_gather(self, values: int) -> bool:
        """Whether a gather of ``values`` float64 is, on a lean stack, a large part of a short
        trial (:data:`_SHORT_GATHER_SHARE`): made marker by marker, and made again rather than held."""
        share = _SHORT_GATHER_SHARE
        return self.lean and self.trial_values < values * share <= share * SHORT_GATHER_VALUES

    def gather(self, at: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Rows ``at`` (indices into the stack), markers ``cols``: a C-ordered (rows, markers,
        3) copy, as ``stack[np.ix_(at, cols)]``."""
        c3 = (3 * cols[:, None] + np.arange(3)).ravel()
        kern = _kernels.get()
        if kern is not None and not self.lean:
            # the compiled copy, part by part (the same values and layout as the fancy index),
            # where the chunks' rows come first (as a piece asks for them)
            out = np.empty((at.size, c3.size))
            if self._flat is None:
                kern.take_rows(self.whole().reshape(self.shape[0], -1), at, c3, out)
                return out.reshape(at.size, cols.size, 3)
            k = self._n_train
            n_first = int(np.count_nonzero(at < k))
            if not n_first or at[:n_first].max() < k:
                if n_first:
                    kern.take_rows(self._train, at[:n_first], c3, out[:n_first])
                kern.take_rows(self._flat, self._frame_of[at[n_first:] - k], c3, out[n_first:])
                return out.reshape(at.size, cols.size, 3)
        if self._flat is None:
            flat = self.whole().reshape(self.shape[0], -1)
            out = flat[at[:, None], c3]
        else:
            k = self._n_train
            first = at < k  # rows of the training chunks (copied, thinned) come first
            if not first.any():
                rows = self._frame_of[at - k]
                if self.short_gather(at.size * c3.size):
                    # (a large part of a short trial: marker by marker, issue 15, memory)
                    out = np.empty((at.size, c3.size))
                    for i, c in enumerate(cols.tolist()):
                        out[:, 3 * i: 3 * i + 3] = self._flat[rows, 3 * c: 3 * c + 3]
                else:
                    out = self._flat[rows[:, None], c3]
            else:
                out = np.empty((at.size, c3.size))
                out[first] = self._train[at[first][:, None], c3]
                out[~first] = self._flat[self._frame_of[at[~first] - k][:, None], c3]
        return out.reshape(at.size, cols.size, 3)

    def whole(self) -> np.ndarray:
        if self._whole is None:
            self._whole = np.concatenate(self._parts)
        return self._whole

    def __getitem__(self, key):
        return self.whole()[key]
