"""Continuity at gap edges: measure the jump where a fill meets the observed samples, remove it.

A model fill (PCA regression, ...) predicts each gap sample from the other markers; nothing
ties its first and last samples to the marker's own observed neighbours, so the trajectory
can jump at the gap's edges.  :func:`edge_jumps` measures that jump, :func:`linear_ramp`
removes it: the offset between observation and model at the frame before the gap fades
linearly into the offset at the frame after it (one-sided, a constant offset, where the gap
touches the trial's start or end).  All lengths are in mm, positions in frames (rows).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import exact_kernels
from .gaps import Gap
from .trial import missing_mask

__all__ = ["distances_to", "edge_jumps", "observed_mask", "linear_ramp", "ramp_weights", "ObservedRanges", "observed_ranges", "hard_guard",
           "check_piece", "check_edge_steps", "GroundedRanges", "check_grounded", "unobserved_edge", "unobserved_runs", "plausibility_counts", "split_gap", "apply_constraints", "CONSTRAINTS"]


def edge_jumps(observed: np.ndarray, filled: np.ndarray, gaps: Sequence[Gap]) -> np.ndarray:
    """Step (mm) at each edge of each gap: distance between the fill's first (last) sample and
    the observed sample just before (after) the gap.

    ``observed`` is the gappy trial (frames, markers, 3), ``filled`` the filled one.  Returns an
    array (n_gaps, 2): step into the gap and step out of it; NaN where the gap touches the
    trial's start or end.  Compare with the marker's typical frame-to-frame step (a few mm at
    100-120 Hz) to judge whether a jump is noticeable.
    """
    n = observed.shape[0]
    out = np.full((len(gaps), 2), np.nan)
    for i, g in enumerate(gaps):
        if g.first > 0:
            out[i, 0] = np.linalg.norm(filled[g.first, g.marker] - observed[g.first - 1, g.marker])
        if g.last < n - 1:
            out[i, 1] = np.linalg.norm(filled[g.last, g.marker] - observed[g.last + 1, g.marker])
    return out


def ramp_weights(length: int, before: bool, after: bool, decay: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weights (length,) of the offset before and after a gap of ``length`` frames.

    Both sides known: the before-weight falls linearly from 1 towards 0 across the gap, the
    after-weight rises (the offsets sit one frame outside the gap, so neither weight reaches 0
    or 1 inside it).  One side known: that side's weight is 1 throughout (constant offset).
    """
    if before and after:
        frac = np.arange(1, length + 1, dtype=float) / (length + 1)
        wb, wa = 1.0 - frac, frac
    else:
        wb, wa = np.full(length, 1.0 if before else 0.0), np.full(length, 1.0 if after else 0.0)
    if decay is not None:  # each offset also fades with distance from its edge (frames)
        k = np.arange(1, length + 1, dtype=float)
        wb = wb * np.exp(-k / decay)
        wa = wa * np.exp(-k[::-1] / decay)
    return wb, wa


def linear_ramp(values: np.ndarray, before: np.ndarray | None, after: np.ndarray | None,
                decay: float | None = None) -> np.ndarray:
    """``values`` (length, 3) mm of one gap, shifted so the fill meets the observations.

    ``before`` / ``after``: offset (3,) mm = observed minus model at the frame just before /
    after the gap, or None where that frame is not observed (gap at the trial's edge).  With
    neither known the values are returned unchanged.  ``decay``: see :func:`ramp_weights`.
    Returns a new array.
    """
    values = np.asarray(values, dtype=float)
    wb, wa = ramp_weights(values.shape[0], before is not None, after is not None, decay)
    out = values.copy()
    if before is not None:
        out += wb[:, None] * np.asarray(before, dtype=float)[None, :]
    if after is not None:
        out += wa[:, None] * np.asarray(after, dtype=float)[None, :]
    return out


# -- what the trial shows: the ranges plausibility checks and constraints compare with ------------
#: a fill must stay inside the observed capture volume widened by this fraction of each axis' range
VOLUME_MARGIN = 0.10
#: a frame-to-frame step touching a filled sample may reach this many times the marker's largest
#: step between observed frames
STEP_FACTOR = 3.0
#: ... or that many times this percentile over markers of their largest observed steps, if larger,
#: for a marker seen moving in few frames (:meth:`ObservedRanges.step_limit`)
STEP_POOL_PERCENTILE = 90.0
#: hold the speed check to :func:`plausibility_counts`' own rule (no pooled limit); see
#: :meth:`ObservedRanges.step_limit` for why it is off (environment: MARKERFILL_STRICT_STEPS=1)
STRICT_STEPS = os.environ.get("MARKERFILL_STRICT_STEPS", "0") not in ("", "0")
#: distances to the rigid neighbours may leave their observed range by this fraction of its width,
#: plus :data:`DISTANCE_MARGIN_REL` of the largest observed distance, plus :data:`DISTANCE_MARGIN_MM`
DISTANCE_MARGIN = 0.5
DISTANCE_MARGIN_REL = 0.15
DISTANCE_MARGIN_MM = 10.0
#: coordinates beyond this (mm) are never written, whatever the trial shows
HARD_LIMIT_MM = 1e6
#: rigid neighbours per marker whose distance ranges are checked and projected onto
N_NEIGHBOURS = 3
#: frames a marker and a neighbour must be observed together for the pair to count (a range seen
#: over a few frames says little about the others)
MIN_COMMON = 100
#: ... and in at least this fraction of the trial's frames
MIN_COMMON_FRACTION = 0.5
#: a neighbour counts as rigid when its observed distance range is at most this fraction of the
#: largest observed distance
RIGID_WIDTH = 0.1


@dataclass
class ObservedRanges:
    """What a trial's observed samples show, per marker (all mm).

    lo, hi : (3,) the capture volume: per-axis extremes of every observed sample.
    max_step : (markers,) largest step between consecutive observed frames (NaN: never two).
    neighbours : (markers, k) indices of each marker's most rigid neighbours (their distance
        to it varies least over the frames both are observed), -1 where fewer exist.
    dist_lo, dist_hi : (markers, k) the observed range of those distances.
    """

    lo: np.ndarray
    hi: np.ndarray
    max_step: np.ndarray
    neighbours: np.ndarray
    dist_lo: np.ndarray
    dist_hi: np.ndarray
    #: (markers,) consecutive observed frame pairs behind ``max_step``, and the trial's frames
    n_steps: np.ndarray | None = None
    n_frames: int = 0
    #: the :data:`STEP_POOL_PERCENTILE` th percentile of ``max_step`` over markers (mm)
    pooled_step: float = np.inf
    #: the largest of ``max_step`` over markers (mm): the strict limit's base for a marker never
    #: seen twice in a row
    largest_step: float = np.inf

    def step_limit(self, marker: int) -> float:
        """Largest plausible frame-to-frame step of ``marker`` (mm): :data:`STEP_FACTOR` x the
        larger of its own largest observed step and the :data:`STEP_POOL_PERCENTILE` th percentile
        over markers of theirs (a marker seen briefly, while still, tells little of how fast it
        can move: a foot observed while it stands); its own alone where it is seen moving in
        :data:`MIN_COMMON` and :data:`MIN_COMMON_FRACTION` of the frames.

        With :data:`STRICT_STEPS` on: the rule :func:`plausibility_counts` counts jumps by
        (PROTOCOL.md v2): its own largest observed step alone, the trial's largest for a marker
        never seen twice in a row.  Off by default: on the protocol's windows that rule counts
        4-23 % of the *true* values of S1/M3 gaps as jumps, and held as a check it left 13-80 %
        of lwpca's fills missing (docs/selection.md)."""
        own = self.max_step[marker]
        if STRICT_STEPS:
            return STEP_FACTOR * float(own if np.isfinite(own) else self.largest_step)
        if (self.n_steps is not None and np.isfinite(own)
                and self.n_steps[marker] >= max(MIN_COMMON, MIN_COMMON_FRACTION * self.n_frames)):
            return STEP_FACTOR * float(own)
        every = self.pooled_step
        return STEP_FACTOR * float(max(own, every) if np.isfinite(own) else every)


#: samples (frames x markers) per block of :func:`observed_ranges`' passes over the whole trial:
#: bounds its temporaries (a few MB) however long or wide the trial
_BLOCK_SAMPLES = 1 << 16


def _frame_blocks(n_frames: int, n_markers: int, overlap: int = 0, width: int | None = None):
    """(start, stop) of consecutive blocks of frames covering the trial, each reaching
    ``overlap`` frames into the next (for steps between consecutive frames): blocks of
    :data:`_BLOCK_SAMPLES` samples and at most an eighth of the trial's (so that a short trial's
    temporaries stay a fraction of its positions too), at least 16 frames.  ``width``: the
    values per frame of the block's temporaries (default ``n_markers``)."""
    width = max(n_markers if width is None else width, 1)
    size = max(16, min(_BLOCK_SAMPLES, n_frames * max(n_markers, 1) // 8) // width)
    for start in range(0, max(n_frames - overlap, 1), size):
        yield start, min(start + size + overlap, n_frames)


def _distances(diff, shape, out: np.ndarray | None = None, tmp: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Euclidean distances (mm) of shape ``shape`` from their coordinate differences, and a
    scratch array of that shape: ``diff(a, buf)`` writes the differences along axis ``a`` into
    ``buf``.  One coordinate at a time, so no (..., 3) temporary (issue 15: memory); the squares
    are added (x² + y²) + z², the order of a sum over a last axis of three, so the bits are those
    of ``np.sqrt(((x - y) ** 2).sum(axis=-1))`` and of ``np.linalg.norm(x - y, axis=-1)``.
    ``out``, ``tmp``: arrays (views) of that shape to write into instead of new ones."""
    out = np.empty(shape) if out is None else out
    tmp = np.empty(shape) if tmp is None else tmp
    diff(0, out)
    np.multiply(out, out, out=out)
    for a in (1, 2):
        diff(a, tmp)
        np.multiply(tmp, tmp, out=tmp)
        out += tmp
    return np.sqrt(out, out=out), tmp


def column_counts(mask: np.ndarray) -> np.ndarray:
    """(columns,) intp: the True entries of each column of a (rows, columns) bool ``mask``, the
    values of ``np.count_nonzero(mask, axis=0)``.  On a mask of up to 2**17 entries, column by
    column: numpy's axis count casts the mask to integers through a buffer of its size (up to
    64 KiB, a third of a tiny trial's positions; issue 15, memory)."""
    if mask.size > 1 << 17:
        return np.count_nonzero(mask, axis=0)
    return np.fromiter((np.count_nonzero(mask[:, c]) for c in range(mask.shape[1])), dtype=np.intp,
                       count=mask.shape[1])


def spread_in_place(d: np.ndarray, apart: np.ndarray, count: np.ndarray, zeroed: bool = False) -> np.ndarray:
    """(columns,) the standard deviation of each column of ``d`` (rows, columns) over its rows
    where ``apart`` is False (``count`` of them per column), worked out in ``d`` itself (its
    values are lost): the bits of ``np.nanstd`` of ``d`` with NaN where ``apart``, for every
    column with ``count`` >= 1 (the same sums, divisions and square root, in numpy's order),
    without its copy of ``d`` (a tiny trial's peak memory, issue 15).  NaN where ``count`` is 0
    (``np.maximum(count, 1)`` gives 0 there instead, the sums being 0).  ``zeroed``: ``d`` is 0
    where ``apart`` already."""
    if not zeroed:
        np.copyto(d, 0.0, where=apart)
    mean = d.sum(axis=0, keepdims=True)
    np.true_divide(mean, count[None, :], out=mean)
    step = max(16, -(-d.shape[0] // 8))  # (by blocks of rows: numpy buffers a broadcast operand whole)
    for r0 in range(0, d.shape[0], step):
        np.subtract(d[r0: r0 + step], mean, out=d[r0: r0 + step])
    np.copyto(d, 0.0, where=apart)
    np.multiply(d, d, out=d)
    var = d.sum(axis=0)
    np.true_divide(var, count, out=var)
    return np.sqrt(var, out=var)


def distances_to(positions: np.ndarray, marker: int, rows: np.ndarray | None = None) -> np.ndarray:
    """(frames, markers) mm: every marker's distance to ``marker`` at each frame of ``positions``
    (frames, markers, 3), NaN where either is missing; the bits of
    ``np.linalg.norm(positions - positions[:, marker: marker + 1], axis=2)`` without its three
    (frames, markers, 3) temporaries (:func:`_distances`), block of frames by block
    (:func:`_frame_blocks`): its scratch array and numpy's buffers for the broadcast
    subtraction (the operand's size up to 64 KiB, a third of a tiny trial's positions) stay a
    fraction of the trial.  ``rows``: at these frames only ((rows, markers); each block of them
    taken at once, a few times faster than a gather per coordinate, and no copy of the trial's
    size)."""
    n_frames, n_markers = (positions.shape[0] if rows is None else rows.size), positions.shape[1]
    d = np.empty((n_frames, n_markers))
    tmp = None
    for b0, b1 in _frame_blocks(n_frames, n_markers):
        block = positions[b0: b1] if rows is None else np.take(positions, rows[b0: b1], axis=0)
        tmp = np.empty((b1 - b0, n_markers)) if tmp is None or tmp.shape[0] < b1 - b0 else tmp
        _distances(lambda a, buf: np.subtract(block[:, :, a], block[:, marker, a][:, None], out=buf), None,
                   out=d[b0: b1], tmp=tmp[: b1 - b0])
    return d


def observed_mask(positions: np.ndarray, usable: np.ndarray | None = None) -> np.ndarray:
    """(frames, markers) bool: the samples of ``positions`` (frames, markers, 3) observed (no
    coordinate NaN) of the ``usable`` markers (default: all).  One pass per coordinate, no
    (frames, markers, 3) temporary: the values of ``~isnan(positions).any(axis=2) & usable``."""
    obs = missing_mask(positions)
    np.logical_not(obs, out=obs)
    if usable is not None:
        obs &= np.asarray(usable, bool)[None, :]
    return obs


def observed_ranges(positions: np.ndarray, usable: np.ndarray | None = None,
                    n_neighbours: int = N_NEIGHBOURS, markers=None, observed: np.ndarray | None = None
                    ) -> ObservedRanges:
    """The ranges of :class:`ObservedRanges` from ``positions`` (frames, markers, 3) mm, NaN =
    missing; ``usable`` (markers,) masks the markers that count (default: all); neighbours
    only for ``markers`` (indices; default: all), the others get none.  ``observed``: the
    (frames, markers) mask of usable observed samples (:func:`observed_mask`), when the caller
    has it (not recomputed).

    The passes over every frame run block by block (:data:`_BLOCK_SAMPLES`): the temporaries stay
    a bounded fraction of the positions however long the trial (issue 15: memory); minima,
    maxima and counts are exact, so the result is the same as in one pass."""
    pos = np.asarray(positions, dtype=float)
    n_frames, n = pos.shape[:2]
    usable = np.ones(n, bool) if usable is None else np.asarray(usable, bool)
    obs = observed_mask(pos, usable) if observed is None else observed
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    max_step = np.full(n, -1.0)
    kern = exact_kernels.get()  # (where numba is loaded: the same values in one pass, no block)
    if kern is not None:
        kern.extent_and_steps(pos, obs, lo, hi, max_step)
    else:
        for b0, b1 in _frame_blocks(n_frames, n, overlap=1):
            blk = np.where(obs[b0:b1, :, None], pos[b0:b1], np.nan)
            ok = obs[b0:b1]
            if ok.any():
                # (fmin/fmax: the NaN of what is not seen left out; frames first, then markers: a
                # reduction over both axes at once is ~3x slower, and min/max are exact in any order)
                lo = np.minimum(lo, np.fmin.reduce(np.fmin.reduce(blk, axis=0), axis=0))
                hi = np.maximum(hi, np.fmax.reduce(np.fmax.reduce(blk, axis=0), axis=0))
            if b1 - b0 > 1:
                max_step = np.maximum(max_step, _top_steps(blk))
            del blk
    if not obs.any():
        lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    max_step = np.where(max_step >= 0, max_step, np.nan)
    # rank neighbours on a thinned copy (the spread of a distance needs no every frame)
    step = max(1, n_frames // 100)
    rows = np.zeros(n, bool)
    rows[np.arange(n) if markers is None else np.asarray(list(markers), dtype=int)] = True
    std = np.full((n, n), np.inf)
    sel = np.flatnonzero(rows)
    # the thinned frames as a view where the markers ranked are usable (an unusable column's
    # spread is set to inf below whatever its values): no copy of a short trial
    thin = pos[::step] if usable[sel].all() else np.where(obs[::step, :, None], pos[::step], np.nan)
    # a few rows of markers at a time: (frames, rows, n) distances stay ~2**20 values however many
    # markers, and an eighth of the trial's samples in a short trial (issue 15: memory)
    per = max(1, min(1 << 20, pos.size // 8) // max(1, thin.shape[0] * n))
    for r0 in range(0, sel.size if thin.shape[0] else 0, per):
        part = sel[r0: r0 + per]
        d, tmp = _distances(lambda a, buf: np.subtract(thin[:, :, a][:, part, None], thin[:, None, :, a], out=buf),
                            (thin.shape[0], part.size, n))  # (frames, part, n)
        ok = np.isfinite(d)
        count = ok.sum(axis=0)
        np.copyto(tmp, d)
        np.copyto(tmp, 0.0, where=~ok)
        mean = tmp.sum(axis=0) / np.maximum(count, 1)
        np.subtract(d, mean, out=tmp)
        np.copyto(tmp, 0.0, where=~ok)
        np.multiply(tmp, tmp, out=tmp)
        var = tmp.sum(axis=0) / np.maximum(count, 1)
        del d, tmp, ok
        enough = count >= max(3, MIN_COMMON * thin.shape[0] // max(n_frames, 1))
        std[part] = np.where(enough, np.sqrt(var), np.inf)
    std[np.arange(n), np.arange(n)] = np.inf
    std[:, ~usable] = np.inf
    order = np.argsort(std[sel], axis=1, kind="stable")[:, :n_neighbours]  # (sel, k)
    ok = np.take_along_axis(std[sel], order, axis=1) < np.inf
    neighbours = np.full((n, order.shape[1]), -1)
    dist_lo = np.full(neighbours.shape, np.nan)
    dist_hi = np.full(neighbours.shape, np.nan)
    if sel.size:
        # distances to the candidate neighbours over every frame both are observed (sel, k at once)
        d_lo = np.full(order.shape, np.inf)
        d_hi = np.full(order.shape, -np.inf)
        n_both = np.zeros(order.shape, dtype=np.int64)
        if kern is not None:
            kern.neighbour_ranges(pos, obs, sel, order, ok, d_lo, d_hi, n_both)
        else:
            for b0, b1 in _frame_blocks(n_frames, n, width=order.size):
                both = obs[b0:b1, sel, None] & obs[b0:b1][:, order] & ok[None]
                d, tmp = _distances(lambda a, buf: np.subtract(pos[b0:b1, :, a][:, sel, None],
                                                               pos[b0:b1, :, a][:, order], out=buf),
                                    (b1 - b0, *order.shape))
                np.copyto(tmp, d)
                np.copyto(tmp, np.inf, where=~both)
                d_lo = np.minimum(d_lo, tmp.min(axis=0))
                np.copyto(tmp, -np.inf, where=~both)
                d_hi = np.maximum(d_hi, tmp.max(axis=0))
                n_both += both.sum(axis=0)
                del d, tmp, both
        good = ((n_both >= max(MIN_COMMON, MIN_COMMON_FRACTION * n_frames))
                & (d_hi - d_lo <= RIGID_WIDTH * d_hi))
        neighbours[sel] = np.where(good, order, -1)
        dist_lo[sel] = np.where(good, d_lo, np.nan)
        dist_hi[sel] = np.where(good, d_hi, np.nan)
    n_steps = (obs[1:] & obs[:-1]).sum(axis=0)
    finite = np.isfinite(max_step).any()
    pooled = float(np.nanpercentile(max_step, STEP_POOL_PERCENTILE)) if finite else np.inf
    largest = float(np.nanmax(max_step)) if finite else np.inf
    return ObservedRanges(lo, hi, max_step, neighbours, dist_lo, dist_hi, n_steps, n_frames, pooled, largest)


def _top_steps(positions: np.ndarray) -> np.ndarray:
    """(markers,) each marker's largest step (mm) between consecutive frames of ``positions``
    (frames, markers, 3) where both are observed, -1 where there is no such pair."""
    step, _ = _distances(lambda a, buf: np.subtract(positions[1:, :, a], positions[:-1, :, a], out=buf),
                         (positions.shape[0] - 1, positions.shape[1]))
    np.copyto(step, -1.0, where=~np.isfinite(step))
    return np.max(step, axis=0, initial=-1.0)


def max_observed_steps(positions: np.ndarray) -> np.ndarray:
    """(markers,) each marker's largest step (mm) between consecutive observed frames of
    ``positions`` (frames, markers, 3), NaN = missing; NaN where it is never seen twice in a row."""
    top = _top_steps(positions)
    return np.where(top >= 0, top, np.nan)


def jump_steps(positions: np.ndarray) -> np.ndarray:
    """(markers,) the step (mm) the protocol's jump rule scales (:func:`plausibility_counts`): each
    marker's largest observed step, the trial's largest for a marker never seen twice in a row
    (inf when no marker is)."""
    steps = max_observed_steps(positions)
    if np.isfinite(steps).all():
        return steps
    return np.where(np.isfinite(steps), steps, np.nanmax(steps) if np.isfinite(steps).any() else np.inf)


def hard_guard(values: np.ndarray) -> np.ndarray:
    """(…,) mask of samples (…, 3) mm that may be written at all: finite, within
    :data:`HARD_LIMIT_MM` of the origin."""
    v = np.asarray(values, dtype=float)
    compiled = exact_kernels.sample_mask(v, "within", HARD_LIMIT_MM)  # (where numba is loaded: one pass)
    if compiled is not None:
        return compiled
    # two comparisons (False for NaN, and inf is beyond the limit): no float temporary of v's size;
    # one coordinate at a time (no (…, 3) boolean temporaries, no reduction over a last axis of 3)
    out = np.ones(v.shape[:-1], bool)
    for a in range(v.shape[-1]):
        c = v[..., a]
        out &= c >= -HARD_LIMIT_MM
        out &= c <= HARD_LIMIT_MM
    return out


def check_piece(context: np.ndarray, marker: int, first: int, last: int, ranges: ObservedRanges) -> str | None:
    """Why the fill of ``marker`` on rows first..last (inclusive) is implausible, or None.

    ``context`` (frames, markers, 3) mm holds the observed samples with the candidate fill (and
    fills accepted so far) written in.  Checks, in order: every value finite and within
    :data:`HARD_LIMIT_MM`; inside the observed volume widened by :data:`VOLUME_MARGIN` of each
    axis' range; no step into, inside or out of the piece above :meth:`ObservedRanges.step_limit`;
    distances to the rigid neighbours known at each frame inside their observed range widened by
    :data:`DISTANCE_MARGIN` of its width + :data:`DISTANCE_MARGIN_MM`.
    """
    vals = context[first: last + 1, marker]
    # the hard guard on the samples given (no NaN): |v| > limit is NaN-blind and catches inf
    big = np.abs(vals) > HARD_LIMIT_MM
    if big.any() and (big.any(axis=1) & ~np.isnan(vals).any(axis=1)).any():
        return "non-finite or out-of-range values"
    widen = VOLUME_MARGIN * (ranges.hi - ranges.lo)
    if ((vals < ranges.lo - widen) | (vals > ranges.hi + widen)).any():
        far = np.max(np.maximum(ranges.lo - widen - vals, vals - ranges.hi - widen))
        return f"outside the observed volume (by {far:.0f} mm)"
    lo, hi = max(first - 1, 0), min(last + 2, context.shape[0])
    steps = np.linalg.norm(np.diff(context[lo:hi, marker], axis=0), axis=1)
    limit = ranges.step_limit(marker)
    if steps.size and np.fmax.reduce(steps, initial=0.0) > limit:  # (nanmax's value, without its overhead)
        return f"a {np.nanmax(steps):.0f} mm step (limit {limit:.0f} mm)"
    cols = np.flatnonzero(ranges.neighbours[marker] >= 0)
    if cols.size:  # every rigid neighbour at once; the first (in rank) whose range is left is named
        d = np.linalg.norm(vals[:, None, :] - context[first: last + 1][:, ranges.neighbours[marker, cols]], axis=2)
        d_lo, d_hi = ranges.dist_lo[marker, cols], ranges.dist_hi[marker, cols]
        tol = DISTANCE_MARGIN * (d_hi - d_lo) + DISTANCE_MARGIN_REL * d_hi + DISTANCE_MARGIN_MM
        left = (np.isfinite(d) & ((d < d_lo - tol) | (d > d_hi + tol))).any(axis=0)
        if left.any():
            c = cols[int(np.argmax(left))]
            return (f"distance to a rigid neighbour outside its observed range "
                    f"({ranges.dist_lo[marker, c]:.0f}-{ranges.dist_hi[marker, c]:.0f} mm)")
    return None


def check_edge_steps(context: np.ndarray, observed: np.ndarray, marker: int, first: int, last: int,
                     ranges: ObservedRanges) -> str | None:
    """Why the fill of rows first..last of ``marker`` (in ``context``, mm) steps into or out of
    an observed edge faster than the marker can change its speed, or None.

    At an edge whose two frames outside the piece are observed (``observed``: frames x markers),
    the step from the observed sample into the fill may be at most :data:`STEP_FACTOR` x the
    marker's own step between those two frames + the trial's pooled largest step
    (:attr:`ObservedRanges.pooled_step`): a foot standing still does not start moving at 90 mm
    per frame.  No true value of 2 012 gap edges (real and clean trials) fails it
    (docs/plausibility.md §1)."""
    n = context.shape[0]
    for edge, inside, prev in ((first - 1, first, first - 2), (last + 1, last, last + 2)):
        if not (0 <= prev < n and 0 <= edge < n) or not (observed[edge, marker] and observed[prev, marker]):
            continue
        speed = float(np.linalg.norm(context[edge, marker] - context[prev, marker]))
        step = float(np.linalg.norm(context[inside, marker] - context[edge, marker]))
        limit = STEP_FACTOR * speed + ranges.pooled_step
        if step > limit:
            return (f"a {step:.0f} mm step {'into' if inside == first else 'out of'} the gap where the marker moves "
                    f"{speed:.0f} mm per frame (limit {limit:.0f} mm)")
    return None


# -- one-sided pieces: the fill must move with what is observed at its frames -----------------
#: a one-sided piece (its gap touches the trial's start or end, so no observed sample on the far
#: side ties the fill down) is checked at every frame against this many markers observed there,
#: those whose distance to it varies least over the frames both are observed
GROUNDED_NEIGHBOURS = 3
#: frames a marker and an observed neighbour must share for the pair to count (the distance's
#: observed range is the reference); a marker with no such neighbour is not checked this way
GROUNDED_MIN_COMMON = MIN_COMMON
#: ... for the distance part alone: neighbours observed with it as many frames as the piece spans
#: and at least this many (a one-sided piece: at most :data:`GROUNDED_MIN_COMMON`).  Short trials
#: with heavy gaps rarely have pairs observed together 100 frames, and their fills were then not
#: checked at all; a range seen over fewer frames than the fill spans says little of it
GROUNDED_MIN_COMMON_DISTANCE = 30
#: at a frame of a one-sided piece where no such neighbour is observed, the fill may move from its
#: anchor (the marker's nearest known sample on the observed side) at most this many times the
#: farthest the marker is observed to move over as many frames (rounded up to a power of two),
#: plus :data:`GROUNDED_MARGIN_MM`
REACH_FACTOR = 1.5
#: the absolute part of both margins of :func:`check_grounded` (mm; the rigid-neighbour check's
#: :data:`DISTANCE_MARGIN_MM` is 10): the check is after invented motion, hundreds of mm, not the
#: tens of mm of error a good fill may carry next to a marker observed a few cm away
GROUNDED_MARGIN_MM = 50.0


#: frames (evenly spread over those where the marker is seen) that :class:`GroundedRanges` takes
#: a marker's distance ranges and spreads over: all of them in trials up to this long; a long
#: trial's every k-th frame (at 120 Hz and 20 000 frames, every 5th: the range misses an extreme
#: by at most two frames' motion, far inside the checks' margins), so that checking every piece
#: costs a bounded time per marker (issue 15)
GROUNDED_MAX_ROWS = 4096


class GroundedRanges:
    """Per marker, the distance (mm) to every other usable marker over the frames both are
    observed: its spread (std; inf where they share fewer than :data:`GROUNDED_MIN_COMMON`
    frames) and range, computed on first use and kept.  The reference of :func:`check_grounded`."""

    def __init__(self, positions: np.ndarray, usable: np.ndarray | None = None, observed: np.ndarray | None = None):
        """``observed``: the (frames, markers) mask of usable observed samples
        (:func:`observed_mask`), when the caller has it (kept, not copied)."""
        self.pos = np.asarray(positions, dtype=float)
        n = self.pos.shape[1]
        self._usable = np.ones(n, bool) if usable is None else np.asarray(usable, bool)
        self._obs = observed_mask(self.pos, self._usable) if observed is None else observed
        self._cache: dict = {}

    @property
    def obs(self) -> np.ndarray:
        """(frames, markers) bool: the usable observed samples."""
        if self._obs is None:
            self._obs = observed_mask(self.pos, self._usable)
        return self._obs

    def release(self) -> None:
        """Drop the kept tables and observed mask (each computed again, the same values, when
        next asked for)."""
        self._cache.clear()
        self._obs = None

    def of(self, marker: int, min_common: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(spread, lo, hi), each (markers,) mm, for ``marker`` against every marker; spread is
        inf for pairs observed together in fewer than ``min_common`` frames (default
        :data:`GROUNDED_MIN_COMMON`)."""
        spread, lo, hi, count = self._of(marker)
        need = GROUNDED_MIN_COMMON if min_common is None else min_common
        return np.where(count >= need, spread, np.inf), lo, hi

    def _of(self, marker: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(spread, lo, hi, frames observed together) for ``marker`` against every marker, kept."""
        if marker not in self._cache:
            rows = np.flatnonzero(self.obs[:, marker])  # (only where the marker is seen: fewer passes)
            rows = rows[:: -(-rows.size // GROUNDED_MAX_ROWS)] if rows.size > GROUNDED_MAX_ROWS else rows
            n = self.pos.shape[1]
            kern = exact_kernels.get() if n >= 2 else None  # (one marker: numpy sums a lone column pairwise)
            if kern is not None:  # the same tables, bit for bit, in two passes over the rows
                tables, count = np.empty((3, n)), np.empty(n, dtype=np.int64)
                kern.grounded_columns(self.pos, self.obs, marker, rows, np.empty((rows.size, n)), count,
                                      tables[1], tables[2], tables[0])
            else:
                tables, count = self._tables(marker, rows)
            self._keep(marker, tables, count)
        (spread, lo, hi), (count, _) = self._cache[marker]
        return spread, lo, hi, count

    def _tables(self, marker: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(spread, lo, hi) (3, markers) and the frames together (markers,) for ``marker`` over
        the frames ``rows``, in NumPy."""
        both = self.obs[rows]
        both[:, marker] = False
        # d the only (rows, markers) float array (its scratch array a block): the deviations
        # are worked out in d itself once its range is taken (issue 15: memory)
        d = distances_to(self.pos, marker, rows)
        count = column_counts(both)
        # the smallest and largest over the frames both are seen: d is NaN exactly where the
        # other marker is missing (the rows are the marker's observed ones), which fmin and fmax
        # pass over; the pairs never seen (no rows, the marker itself, unusable markers) get
        # inf and -inf, as masked reductions give (a minimum is exact: any order, the same value)
        lo = np.where(count > 0, np.fmin.reduce(d, axis=0, initial=np.inf), np.inf)
        hi = np.where(count > 0, np.fmax.reduce(d, axis=0, initial=-np.inf), -np.inf)
        apart = np.logical_not(both, out=both)  # (in place: both is not needed after)
        np.copyto(d, 0.0, where=apart)
        spread = np.where(count >= 2, spread_in_place(d, apart, np.maximum(count, 1), zeroed=True), np.inf)
        return np.stack([spread, lo, hi]), count

    def _keep(self, marker: int, tables: np.ndarray, count: np.ndarray) -> None:
        """Keep ``marker``'s tables: (spread, lo, hi) (3, markers) and, as int32, the frames
        together ``count`` and the stable order of the spreads (counts and marker indices): a tiny
        trial's per-marker tables weigh as much as its positions, their array headers included
        (issue 15: memory)."""
        ints = np.empty((2, tables.shape[1]), dtype=np.int32)
        ints[0] = count
        ints[1] = np.argsort(tables[0], kind="stable")
        self._cache[marker] = (tables, ints)

    def ranked(self, marker: int, min_common: int | None = None) -> np.ndarray:
        """The markers whose spread against ``marker`` is finite (:meth:`of`), least spread first
        (a stable sort): the order :func:`check_grounded` takes neighbours in.  The marker's
        spreads are sorted once and kept; a ``min_common`` only filters that order (the pairs it
        keeps have the same spreads, so the same stable order)."""
        spread, _, _, count = self._of(marker)
        order = self._cache[marker][1][1]
        need = GROUNDED_MIN_COMMON if min_common is None else min_common
        return order[(count[order] >= need) & np.isfinite(spread[order])]

    def reach(self, marker: int, lags: np.ndarray, other: int | None = None) -> np.ndarray:
        """(len(lags),) mm: the farthest ``marker`` is observed to move over ``lags`` frames or
        fewer, relative to marker ``other`` if given (its position minus the other's, where both
        are observed): the largest change over every power of two up to the lag rounded up to one;
        for lags the observations never span, the extent of what is observed (NaN: observed
        fewer than twice)."""
        key = ("reach", marker, other)
        if key not in self._cache:
            ok = self.obs[:, marker] if other is None else self.obs[:, marker] & self.obs[:, other]
            x = self.pos[:, marker] if other is None else self.pos[:, marker] - self.pos[:, other]
            self._cache[key] = _reach_envelope(x, ok)
        env = self._cache[key]
        p = np.ceil(np.log2(np.maximum(np.asarray(lags, dtype=float), 1.0))).astype(int)
        return env[np.minimum(p, env.size - 1)]


def _reach_envelope(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Per power of two 2**p (p = 0, 1, ...): the largest change of ``x`` (frames, 3) between
    ``ok`` frames that far apart, or less (cumulative); where no pair is that far apart, the
    extent of the ``ok`` samples (the norm of their per-axis range).  NaN when fewer than two."""
    n = x.shape[0]
    if ok.sum() < 2:
        return np.full(1, np.nan)
    extent = float(np.linalg.norm(np.ptp(x[ok], axis=0)))
    out = []
    k = 1
    while k < max(n, 2):
        both = ok[k:] & ok[:-k]
        if both.any():  # (the distances one coordinate at a time, the largest where both are seen:
            # the bits of the norm of the masked differences, without their (frames, 3) temporaries)
            d, _ = _distances(lambda a, buf: np.subtract(x[k:, a], x[:-k, a], out=buf), (n - k,))
            out.append(float(np.max(d, where=both, initial=0.0)))
        else:
            out.append(extent)
        k *= 2
    return np.maximum.accumulate(np.array(out))


def check_grounded(context: np.ndarray, marker: int, first: int, last: int, grounded: GroundedRanges,
                   at_end: bool = True, motion: bool = True, span: int | None = None) -> str | None:
    """Why the fill of a piece (rows first..last of ``marker``, in ``context``, mm) does not move
    with the markers observed at its frames, or None.

    At every frame the distance to the :data:`GROUNDED_NEIGHBOURS` markers *observed* there (not
    fills) whose distance to it varies least (observed with it over at least as many frames as the
    piece spans and :data:`GROUNDED_MIN_COMMON_DISTANCE`; for a one-sided piece at most
    :data:`GROUNDED_MIN_COMMON`) must stay inside its observed range widened by :data:`DISTANCE_MARGIN` of
    its width + :data:`DISTANCE_MARGIN_REL` of its largest value + :data:`GROUNDED_MARGIN_MM`.
    With ``motion`` (a one-sided piece: its gap touches the trial's start or end), also, against
    neighbours observed with it :data:`GROUNDED_MIN_COMMON` frames: its position relative to each
    of them may change, from their last frame together on the observed side, at most
    :data:`REACH_FACTOR` x the largest change of that relative position observed over as many
    frames, + :data:`GROUNDED_MARGIN_MM` (a drift across the line to a neighbour hardly changes
    the distance).  At a frame where no such marker is observed the fill may move from its
    anchor (the marker's nearest known sample before the piece, ``at_end``: the gap runs to the
    trial's end; else after it) at most :data:`REACH_FACTOR` x the farthest the marker is
    observed to move over as many frames, + :data:`GROUNDED_MARGIN_MM`.
    ``span``: the frames of the fill the rows belong to, when they are a window of a longer piece
    (its neighbours are those of the whole piece); default ``last - first + 1``.
    The rigid-neighbour check of :func:`check_piece` compares a fill with its neighbours' values,
    fills included: a cluster filled together (a foot's markers at the trial's end) passes it
    whatever it does.  This check ties the fill to observations.  A marker that shares too few
    observed frames with every marker is not checked (nothing to refer to)."""
    vals = context[first: last + 1, marker]
    need = max(GROUNDED_MIN_COMMON_DISTANCE, last - first + 1 if span is None else span)
    if motion:  # (one-sided: as before the distance part had its own reference, 100 frames at most)
        need = min(GROUNDED_MIN_COMMON, need)
    order = grounded.ranked(marker, need)
    _, lo, hi, _ = grounded._of(marker)
    if order.size:
        seen = grounded.obs[first: last + 1][:, order]
        used = seen & (np.cumsum(seen, axis=1) <= GROUNDED_NEIGHBOURS)
        # the distances to the neighbours used alone (at most GROUNDED_NEIGHBOURS a frame, not every
        # marker ranked), in row-major order: the first largest excess is the one a scan of the
        # (frames, ranked markers) table finds
        r, c = np.nonzero(used)
        k = order[c]
        d = np.linalg.norm(vals[r] - grounded.pos[first + r, k], axis=1)
        lo, hi = lo[k], hi[k]
        tol = DISTANCE_MARGIN * (hi - lo) + DISTANCE_MARGIN_REL * hi + GROUNDED_MARGIN_MM
        with np.errstate(invalid="ignore"):
            excess = np.maximum(lo - tol - d, d - hi - tol)
        if (excess > 0).any():
            i = int(np.argmax(excess))
            return (f"{'extrapolated ' if motion else ''}away from the markers observed there: distance to one "
                    f"leaves its observed "
                    f"range ({lo[i]:.0f}-{hi[i]:.0f} mm) by {excess[i]:.0f} mm")
    if not motion:
        return None
    order = grounded.ranked(marker)
    if not order.size:
        return None
    seen = grounded.obs[first: last + 1][:, order]
    used = seen & (np.cumsum(seen, axis=1) <= GROUNDED_NEIGHBOURS)
    unsupported = ~used.any(axis=1)
    if unsupported.any():
        why = _beyond_reach(context, marker, first, last, unsupported, grounded, at_end)
        if why is not None:
            return why
    # the fill's motion relative to each observed neighbour, from their last frame together
    known = np.isfinite(context[:, marker]).all(axis=1)
    for c in np.flatnonzero(used.any(axis=0)):
        k = int(order[c])
        both = np.flatnonzero(known[:first] & grounded.obs[:first, k]) if at_end else (
            last + 1 + np.flatnonzero(known[last + 1:] & grounded.obs[last + 1:, k]))
        if not both.size:
            continue
        anchor = int(both[-1] if at_end else both[0])
        rows = np.flatnonzero(used[:, c]) + first
        rel = context[rows, marker] - grounded.pos[rows, k]
        moved = np.linalg.norm(rel - (context[anchor, marker] - grounded.pos[anchor, k]), axis=1)
        limit = REACH_FACTOR * grounded.reach(marker, np.abs(rows - anchor), k) + GROUNDED_MARGIN_MM
        with np.errstate(invalid="ignore"):
            over = moved - np.where(np.isfinite(limit), limit, np.inf)
        if (over > 0).any():
            i = int(np.argmax(over))
            return (f"extrapolated away from the markers observed there: moves {moved[i]:.0f} mm relative to "
                    f"one in {abs(int(rows[i]) - anchor)} frames (their observed relative motion allows "
                    f"{limit[i]:.0f} mm)")
    return None


def _beyond_reach(context: np.ndarray, marker: int, first: int, last: int, rows: np.ndarray,
                  grounded: GroundedRanges, at_end: bool) -> str | None:
    """Why the fill at the ``rows`` (mask over first..last) of a one-sided piece, where no
    neighbour is observed, moves farther from its anchor than the marker's own observed reach
    allows (:data:`REACH_FACTOR`), or None.  The anchor is the marker's nearest known sample in
    ``context`` before the piece (``at_end``: a gap at the trial's end) or after it (at the start)."""
    known = np.isfinite(context[:, marker]).all(axis=1)
    if at_end:
        near = np.flatnonzero(known[:first])
        anchor = int(near[-1]) if near.size else None
    else:
        near = np.flatnonzero(known[last + 1:])
        anchor = last + 1 + int(near[0]) if near.size else None
    if anchor is None:
        return "extrapolated with nothing observed to move with and no known sample to start from"
    t = np.flatnonzero(rows) + first
    moved = np.linalg.norm(context[t, marker] - context[anchor, marker], axis=1)
    limit = REACH_FACTOR * grounded.reach(marker, np.abs(t - anchor)) + GROUNDED_MARGIN_MM
    with np.errstate(invalid="ignore"):
        over = moved - np.where(np.isfinite(limit), limit, -np.inf)
    if (over > 0).any():
        i = int(np.argmax(over))
        return (f"extrapolated with no observed marker to move with: {moved[i]:.0f} mm from its last known "
                f"sample in {abs(int(t[i]) - anchor)} frames (its own observed reach allows {limit[i]:.0f} mm)")
    return None


def unobserved_edge(observed: np.ndarray, first: int, last: int) -> tuple[int, int] | None:
    """Rows (first, last) of the run of frames at the trial's start or end, inside rows
    first..last, where no marker is observed (``observed``: frames x markers, usable markers
    only), or None: there an extrapolated fill has nothing to follow."""
    n = observed.shape[0]
    seen = np.flatnonzero(observed[first: last + 1].any(axis=1)) + first
    if last == n - 1 and (not seen.size or seen[-1] < last):
        return (int(seen[-1]) + 1 if seen.size else first), last
    if first == 0 and (not seen.size or seen[0] > 0):
        return 0, (int(seen[0]) - 1 if seen.size else last)
    return None


def unobserved_runs(observed: np.ndarray, first: int, last: int) -> list[tuple[int, int]]:
    """Rows (first, last) of every run of frames inside rows first..last where no marker is
    observed (``observed``: frames x markers, usable markers only): whole-frame gaps, where a
    fill has no observed marker to follow."""
    none = ~observed[first: last + 1].any(axis=1)
    if not none.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], none.astype(np.int8), [0]])))
    return [(first + int(s), first + int(e) - 1) for s, e in zip(edges[::2], edges[1::2])]


def plausibility_counts(gappy: np.ndarray, filled: np.ndarray, volume_margin: float = VOLUME_MARGIN,
                        step_factor: float = STEP_FACTOR) -> dict:
    """Issue 10's plausibility target and PROTOCOL.md v2's columns, counted: filled samples
    outside the observed volume widened by ``volume_margin`` of each axis' range (``outside``),
    and frame-to-frame steps touching a filled sample that are longer than ``step_factor`` x the
    largest step that marker makes between observed frames (``jumps``; a marker never seen in
    two consecutive frames takes the trial's largest observed step); ``filled`` = samples filled,
    ``bad_fraction`` = (outside + jumps) / filled.

    ``gappy`` and ``filled`` are (frames, markers, 3) in one unit (mm), NaN = missing; the
    filled samples are those missing in ``gappy`` and present in ``filled``.
    """
    gappy = np.asarray(gappy, float)
    filled = np.asarray(filled, float)
    obs = ~np.isnan(gappy).any(axis=2)
    new = ~obs & ~np.isnan(filled).any(axis=2)
    seen = gappy[obs]
    n_out = 0
    if seen.size and new.any():
        lo, hi = seen.min(axis=0), seen.max(axis=0)
        w = volume_margin * (hi - lo)
        vals = filled[new]
        n_out = int(((vals < lo - w) | (vals > hi + w)).any(axis=1).sum())
    mstep = jump_steps(gappy)
    with np.errstate(all="ignore"):
        step_f = np.linalg.norm(np.diff(filled, axis=0), axis=2)
        big = np.isfinite(step_f) & (step_f > step_factor * mstep[None, :])
    n_jumps = int((big & (new[1:] | new[:-1])).sum())
    n = int(new.sum())
    return {"filled": n, "outside": n_out, "jumps": n_jumps,
            "bad_fraction": (n_out + n_jumps) / n if n else 0.0}


def split_gap(missing: np.ndarray, marker: int, first: int, last: int, min_len: int) -> list[tuple[int, int]]:
    """Rows (first, last) of the pieces of a gap of ``marker`` (rows first..last), cut where the
    set of other missing markers (``missing``, frames x markers) changes; pieces shorter than
    ``min_len`` frames are merged into a neighbour, shortest first (the first of equals; into the
    shorter neighbour, the earlier of equals).

    The merges run off a heap of (length, start) over a linked list of the pieces: the order of
    a scan for the shortest piece after each merge, in O(pieces log pieces) rather than a scan
    per merge (a gap of a heavy session cuts into hundreds of pieces: issue 15)."""
    import heapq  # noqa: PLC0415

    pat = missing[first: last + 1]
    change = np.flatnonzero((pat[1:] != pat[:-1]).any(axis=1)) + 1
    cuts = [0, *change.tolist(), last - first + 1]
    if len(cuts) == 2 or min(e - s for s, e in zip(cuts[:-1], cuts[1:])) >= min_len:  # nothing to merge
        return [(first + c0, first + c1 - 1) for c0, c1 in zip(cuts[:-1], cuts[1:])]
    starts, ends = cuts[:-1], cuts[1:]
    m = len(starts)
    prev, nxt = list(range(-1, m - 1)), [*range(1, m), -1]
    heap = [(ends[k] - starts[k], starts[k], k) for k in range(m)]
    heapq.heapify(heap)
    alive = m
    while alive > 1:
        length, start, k = heap[0]
        if ends[k] - starts[k] != length or starts[k] != start:  # (stale: k was merged or grew)
            heapq.heappop(heap)
            continue
        if length >= min_len:
            break
        heapq.heappop(heap)
        p, q = prev[k], nxt[k]
        into_left = q < 0 or (p >= 0 and ends[p] - starts[p] <= ends[q] - starts[q])
        if into_left:
            ends[p] = ends[k]
            nxt[p] = q
            if q >= 0:
                prev[q] = p
            heapq.heappush(heap, (ends[p] - starts[p], starts[p], p))
        else:
            starts[q] = starts[k]
            prev[q] = p
            if p >= 0:
                nxt[p] = q
            heapq.heappush(heap, (ends[q] - starts[q], starts[q], q))
        starts[k], ends[k] = -1, -2  # (dead: its entries never match again)
        alive -= 1
    out, k = [], next(i for i in range(m) if starts[i] >= 0 and prev[i] < 0)
    while k >= 0:
        out.append((first + starts[k], first + ends[k] - 1))
        k = nxt[k]
    return out


# -- post-processing constraints, on or off by name ----------------------------------------------
#: the constraints ``fill(..., constraints=...)`` / ``--constraints`` know, in the order applied
CONSTRAINTS = ("continuity", "segments")


def continuity(observed: np.ndarray, values: np.ndarray, gap: Gap) -> None:
    """Ramp the fill of one gap (``values`` rows first..last of its marker, mm, in place) so it
    meets the observed samples at both edges (one-sided, a constant offset, at the trial's
    edges): the offset at each edge is the observed sample minus the fill extended one frame
    (linearly) beyond the gap, faded as :func:`linear_ramp` does."""
    j, a, b = gap.marker, gap.first, gap.last
    v = values[a: b + 1, j]
    if np.isnan(v).any():
        return
    n = observed.shape[0]
    slope_a = v[0] - v[1] if v.shape[0] > 1 else np.zeros(3)
    slope_b = v[-1] - v[-2] if v.shape[0] > 1 else np.zeros(3)
    before = observed[a - 1, j] - (v[0] + slope_a) if a > 0 and np.isfinite(observed[a - 1, j]).all() else None
    after = observed[b + 1, j] - (v[-1] + slope_b) if b < n - 1 and np.isfinite(observed[b + 1, j]).all() else None
    values[a: b + 1, j] = linear_ramp(v, before, after)


def segments(context: np.ndarray, values: np.ndarray, gap: Gap, ranges: ObservedRanges, iterations: int = 10) -> None:
    """PMA's space constraint on one gap (``values`` in place, mm): each filled sample projected
    onto the shell of the observed distance range to each rigid neighbour known at that frame
    (``context``: observed samples and fills), alternating over the neighbours."""
    j, a, b = gap.marker, gap.first, gap.last
    x = values[a: b + 1, j].copy()
    nb = [(k, ranges.dist_lo[j, c], ranges.dist_hi[j, c]) for c, k in enumerate(ranges.neighbours[j]) if k >= 0]
    if not nb:
        return
    for _ in range(iterations):
        for k, lo, hi in nb:
            d = x - context[a: b + 1, k]
            r = np.linalg.norm(d, axis=1)
            ok = np.isfinite(r) & (r > 0)
            target = np.clip(r, lo, hi)
            scale = np.where(ok, target / np.where(ok, r, 1.0), 1.0)
            x = np.where(ok[:, None], context[a: b + 1, k] + d * scale[:, None], x)
    keep = ~np.isnan(values[a: b + 1, j]).any(axis=1)
    values[a: b + 1, j][keep] = x[keep]


def apply_constraints(observed: np.ndarray, values: np.ndarray, gaps: Sequence[Gap], names: Sequence[str],
                      ranges: ObservedRanges | None = None) -> dict:
    """Apply the named constraints (:data:`CONSTRAINTS`, in that order) to ``values`` (frames,
    markers, 3) mm, in place, gap by gap; returns, per gap, per constraint, how far it moved
    the fill: ``{"mean": mm, "max": mm}``."""
    unknown = [c for c in names if c not in CONSTRAINTS]
    if unknown:
        raise ValueError(f"unknown constraint {', '.join(map(repr, unknown))} (known: {', '.join(CONSTRAINTS)})")
    moved: dict = {}
    context = None
    for name in CONSTRAINTS:
        if name not in names:
            continue
        if name == "segments":
            if ranges is None:
                ranges = observed_ranges(observed)
            context = np.where(np.isnan(observed), values, observed)
        for g in gaps:
            before = values[g.first: g.stop, g.marker].copy()
            if name == "continuity":
                continuity(observed, values, g)
            else:
                segments(context, values, g, ranges)
            step = np.linalg.norm(values[g.first: g.stop, g.marker] - before, axis=1)
            step = step[np.isfinite(step)]
            if step.size:
                moved.setdefault(g, {})[name] = {"mean": float(step.mean()), "max": float(step.max())}
    return moved
