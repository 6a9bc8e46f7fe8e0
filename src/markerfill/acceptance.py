"""The one gate between a method's values and the trial: constraints, checks, fallbacks.

:func:`accept` takes what a method returned for its gaps (mm) and decides, piece by piece,
what is written:

1. the post-processing constraints asked for (``continuity``, ``segments``:
   :func:`markerfill.constraints.apply_constraints`), with how far each moved the fill;
2. the plausibility checks of :func:`markerfill.constraints.check_piece` on every gap piece (a
   gap cut where the set of other missing markers changes, pieces of at least
   :data:`MIN_PIECE` frames): finite and in range, inside the observed volume, no implausible
   step, distances to the rigid neighbours inside their observed range; no step into or out
   of the gap faster than the marker can change speed
   (:func:`markerfill.constraints.check_edge_steps`); distances to the markers observed at its
   frames inside their observed range, and for a piece of a gap that touches the trial's start
   or end (the fill is extrapolated: one-sided) its motion relative to them too
   (:func:`markerfill.constraints.check_grounded`); frames where fewer than
   :data:`MIN_OBSERVED_MARKERS` markers are observed
   are left (nothing for a fill to follow) when more than :func:`short_piece` of them touch the
   trial's start or end, or a run of them inside the trial is longer than
   :func:`whole_frames_limit`;
3. a piece that fails is re-solved by the fallbacks, in order: where the method's fill fails
   on a few short stretches inside it only, and is sure of itself elsewhere, those stretches
   alone (:func:`_repair_locally`; the piece is then reported as its parts); the same method with fewer,
   better-observed predictors (markers observed in at least :data:`WELL_OBSERVED` of the
   frames), a rigid fill on the three most rigid neighbours observed through the piece, PCHIP
   interpolation for a piece of at most :func:`short_piece` frames; the first that passes the
   same checks is written, and if none does the piece is left missing with the reasons;
4. a piece between two observed samples whose fill passed is interpolated instead where the
   trial says that is better (:func:`_prefer_interpolation`: short and flagged or jumping, or
   up to :data:`VALIDATE_INTERPOLATION_S` with PCHIP's validated error below the estimate).

All positions are mm, rows are 0-based frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .constraints import (STEP_FACTOR, GroundedRanges, apply_constraints, check_edge_steps, check_grounded, check_piece,
                          column_counts, distances_to, hard_guard, linear_ramp,
                          observed_ranges, split_gap, spread_in_place, unobserved_runs)
from .gaps import Gap, runs
from .hermite import end_slope, inner_slope
from .trial import all_nan_mask, copy_samples

__all__ = ["Accepted", "Piece", "accept", "short_piece", "whole_frames_limit", "ERROR_BOUND_MM", "LEAVE_BOUND_MM", "MIN_PIECE",
           "WELL_OBSERVED"]

#: a gap is cut into pieces (each checked and, if it fails, re-solved on its own) of at least
#: this many frames where the set of other missing markers changes
MIN_PIECE = 30
#: "better-observed" predictors for the first fallback: markers observed in this fraction of frames
WELL_OBSERVED = 0.75
#: a piece between observed samples up to this long (s) is interpolated instead of the method's
#: fill where the interpolation's error, validated on the marker's own observed stretches, is
#: below the fill's estimated error (:func:`_prefer_interpolation`)
VALIDATE_INTERPOLATION_S = 0.4
#: the rigid fallback's carriers must be observed with the marker over as many frames as the
#: piece spans, at least 10 and at most this many
RIGID_MIN_COMMON = 30
#: ... and over at least 1/this of the piece's frames: a distance seen steady over 30 frames says
#: little of 370 (cmu 85_12, M9 cross: a knee seen 30 frames "rigid" with the hip and shoulder,
#: carried 512 mm off through a walk, where lwpca's flagged fill was 80 mm off)
RIGID_SPAN_FACTOR = 4
#: an estimated error (mm, the largest over a gap) above this flags the gap in the report
ERROR_BOUND_MM = 100.0
#: why frames at the trial's start or end where at most one marker is observed (more than
#: :func:`short_piece` of them) are left
NOTHING_OBSERVED = ("at most one marker observed in these frames at the trial's edge: nothing for an extrapolation "
                    "to follow")
#: why a longer run of frames inside the trial where at most one marker is observed
#: (:func:`whole_frames_limit`) is left
NOTHING_OBSERVED_INSIDE = ("at most one marker observed in these frames, longer than the whole-frame gaps a fill "
                           "is checked on: nothing for a fill to follow")
#: frames where fewer markers than this are observed count as frames with nothing observed: one
#: point says where the body is, not how it is turned (TYPE-2.C3D, scenario T: fills over such
#: frames were 150-200 mm off, whichever method)
MIN_OBSERVED_MARKERS = 2
#: the longest whole-frame gap (frames) the benchmark protocol checks a fill on (scenario F12)
WHOLE_FRAMES_CHECKED = 12
#: a piece whose estimated error (mm, its largest) is above this is not written as the method
#: gave it: it goes to the fallbacks like a piece that fails a check, else it is left
LEAVE_BOUND_MM = 300.0


def short_piece(rate: float) -> int:
    """Longest piece (frames) that the interpolation fallback fills: 0.1 s, at least 10 frames."""
    return max(10, int(round(0.1 * rate)))


@dataclass(slots=True)  # (no per-piece dict: a tiny trial's pieces weigh on its peak memory)
class Piece:
    """One checked stretch of a gap: rows first..last, the model that filled it (None = left),
    and why the method's own fill was replaced or the piece left."""

    first: int
    last: int
    model: str | None
    reason: str | None = None

    def as_dict(self, first_frame: int) -> dict:
        d = {"first_frame": self.first + first_frame, "last_frame": self.last + first_frame,
             "filled_by": self.model}
        if self.reason:
            d["why"] = self.reason
        return d


@dataclass
class Accepted:
    """What :func:`accept` lets through: values (frames, markers, 3) mm (NaN = not written),
    the confidence that still applies (NaN where a fallback filled), and per gap its pieces
    and the constraints' moves (mm: mean and largest displacement)."""

    values: np.ndarray
    confidence: np.ndarray | None
    pieces: dict[Gap, list[Piece]] = field(default_factory=dict)
    moved: dict[Gap, dict[str, dict[str, float]]] = field(default_factory=dict)


def accept(trial_mm, values: np.ndarray, gaps: Sequence[Gap], method, training=(), *, checks: bool = True,
           constraints: Sequence[str] = (), confidence: np.ndarray | None = None, copy: bool = True,
           labels: Mapping[Gap, str] | None = None) -> Accepted:
    """Constrain, check and, where needed, re-solve the method's ``values`` for ``gaps``.

    ``trial_mm`` is the gappy trial in mm, ``method`` the method instance that produced
    ``values`` (re-run with fewer predictors by the first fallback), ``training`` its aligned
    training trials.  ``checks=False``, and methods whose ``model_based`` is False (the
    interpolators), keep only the hard guard (finite, within
    :data:`markerfill.constraints.HARD_LIMIT_MM`).  ``copy=False``: ``values`` and ``confidence``
    (float arrays the caller hands over) are worked on in place, no copy of either.
    ``labels``: what filled each gap, where ``method`` chose per gap (``auto``: the candidate that
    won), so that a refused fill's reason names it; default the method's name.
    """
    pos = trial_mm.positions
    checks = checks and getattr(method, "model_based", True)  # interpolators: the hard guard only
    as_array = np.array if copy else np.asarray  # (asarray: no copy of a float64 array handed over)
    values = as_array(values, dtype=float)
    conf = None if confidence is None else as_array(confidence, dtype=float)
    if not checks and not constraints:  # the hard guard only: one piece per gap, no copies
        fast = _guard_only(values, gaps, method.name)
        if fast is not None:
            return Accepted(values, conf, fast)
    usable = trial_mm.fillable
    miss = trial_mm.missing  # (one pass per coordinate: the values of isnan(pos).any(axis=2))
    obs = ~miss
    obs &= usable[None, :]  # the usable observed samples, one mask for every check
    ranges = (observed_ranges(pos, usable, markers=sorted({g.marker for g in gaps}), observed=obs)
              if (checks or "segments" in constraints) else None)
    out = Accepted(values, conf)
    if constraints:
        out.moved = apply_constraints(pos, values, gaps, constraints, ranges)
    ok = hard_guard(values) & miss
    refused = miss & ~ok & ~all_nan_mask(values)  # given, but non-finite or out of range
    copy_samples(values, np.nan, ~ok)  # what the hard guard refuses is never written
    # the context the checks see (observed samples and the fills so far) is ``values`` itself with
    # the observed samples written in (no third array of the trial's size: issue 15, memory); they
    # are taken out again before it is returned
    ctx = values
    copy_samples(ctx, pos, ~miss)
    grounded = GroundedRanges(pos, usable, observed=obs) if checks else None
    # frames where enough markers are observed for a fill to follow (one column: unobserved_runs)
    enough_seen = (obs.sum(axis=1) >= MIN_OBSERVED_MARKERS)[:, None]
    failed: list[tuple[Gap, Piece, str]] = []
    interp_cache: dict = {}  # interpolation errors validated per (marker, length)
    # where the checks' per-marker tables would weigh much beside the positions (a short trial
    # with many markers), those of one marker at a time (the gaps come marker by marker): rebuilt,
    # the same bits, where asked for again (issue 15, memory); elsewhere all kept (no rebuilds)
    marker, heavy = None, _heavy_tables(pos)
    for g in gaps:
        if heavy and g.marker != marker:
            marker = g.marker
            interp_cache.clear()
            if grounded is not None:
                grounded.release()
        pieces = []
        for a, b, left in _pieces(miss, enough_seen, g, checks, trial_mm.rate):
            if left is not None:  # frames where nothing is observed: left, no context
                pieces.append(Piece(a, b, None, left))
                ctx[a: b + 1, g.marker] = pos[a: b + 1, g.marker]
                continue
            written = ok[a: b + 1, g.marker]
            bad = refused[a: b + 1, g.marker]
            if not written.any() and not bad.any():
                pieces.append(Piece(a, b, None, "the method could not fill it"))
                continue
            reason = "non-finite or out-of-range values" if bad.any() else (
                _check(ctx, g, a, b, ranges, grounded) if checks else None)
            if reason is None and checks and conf is not None:
                est = conf[a: b + 1, g.marker]
                est = est[np.isfinite(est)]
                if est.size and est.max() > LEAVE_BOUND_MM:
                    reason = f"estimated error up to {est.max():.0f} mm (above the {LEAVE_BOUND_MM:.0f} mm bound)"
            piece = Piece(a, b, method.name, None)
            pieces.append(piece)
            if reason is not None:
                failed.append((g, piece, reason))
            elif checks and conf is not None:
                _prefer_interpolation(ctx, pos, conf, g, piece, trial_mm.rate, ranges, grounded, interp_cache)
        out.pieces[g] = pieces
    # (their masks, views included, freed before the fallbacks' arrays: memory; the observed mask
    # is the grounded tables' own from here on, dropped with them for a re-run)
    ok = refused = written = bad = enough_seen = obs = None
    # failed fills are no context for the others' fallbacks; kept for a repair of their failing frames
    kept = {}
    for g, piece, _ in failed:
        rows = slice(piece.first, piece.last + 1)
        kept[id(piece)] = ctx[rows, g.marker].copy()
        ctx[rows, g.marker] = pos[rows, g.marker]
    if failed:
        split = _fallbacks(trial_mm, ctx, failed, method, training, ranges, checks, grounded, conf, kept, missing=miss,
                           labels=labels, caches=(interp_cache.clear,) if heavy else ())
        for g in {g for g, piece, _ in failed if id(piece) in split}:  # repaired pieces: their parts
            out.pieces[g] = [q for p in out.pieces[g] for q in split.get(id(p), [p])]
        if checks and conf is not None:  # the re-run's fills of short pieces, as the first fill's
            for g, piece, _ in failed:
                if (piece.model or "").endswith("(fewer predictors)"):
                    _prefer_interpolation(ctx, pos, conf, g, piece, trial_mm.rate, ranges, grounded, interp_cache)
    # write back: what each piece ended with
    for g, pieces in out.pieces.items():
        for p in pieces:
            rows = slice(p.first, p.last + 1)
            if p.model is None:
                values[rows, g.marker] = np.nan  # (a fallback's fill is in place already)
            if conf is not None and p.model != method.name and not (p.model or "").endswith("(fewer predictors)"):
                conf[rows, g.marker] = np.nan
    copy_samples(values, np.nan, ~miss)  # (a boolean index would build index arrays)
    return out


#: the checks' per-marker tables count as heavy where, for every marker, they would weigh more
#: than 1/this of the positions (:func:`_heavy_tables`) ...
HEAVY_TABLES_SHARE = 16
#: ... on a trial of at most this many bytes of positions (a short trial: rebuilding a marker's
#: tables there costs a fraction of a millisecond)
HEAVY_TABLES_MAX_BYTES = 1 << 19


def _heavy_tables(pos: np.ndarray) -> bool:
    """Whether the checks' tables of every marker (:class:`markerfill.constraints.GroundedRanges`:
    about 40 bytes a pair of markers) would weigh more than 1/:data:`HEAVY_TABLES_SHARE` of the
    positions ``pos`` (frames, markers, 3) of a short trial (:data:`HEAVY_TABLES_MAX_BYTES`; then
    frames < ~27 x markers): there they are dropped and rebuilt rather than kept, a large part of
    its peak for little time.  Elsewhere they are kept: nothing rebuilt, and a rebuild later in the
    step can land on a higher point than the first build (2 000 frames x 82 markers: +0.04x)."""
    n = pos.shape[1]
    return pos.nbytes <= HEAVY_TABLES_MAX_BYTES and HEAVY_TABLES_SHARE * 40 * n * n > pos.nbytes


def _prefer_interpolation(ctx, pos, conf, g: Gap, piece: Piece, rate: float, ranges, grounded,
                          cache: dict) -> None:
    """A piece between two observed samples of its marker, whose fill passed the checks, is
    interpolated (PCHIP) instead when the interpolation passes the same checks and

    - the piece is at most :func:`short_piece` frames and the fill is flagged (estimated error
      above :data:`ERROR_BOUND_MM`) or steps (into, inside or out of it) more than
      :data:`STEP_FACTOR` x the marker's own largest observed step; or
    - the piece is at most :data:`VALIDATE_INTERPOLATION_S` long and the interpolation's error,
      validated on the marker's own observed stretches of the piece's length
      (:func:`interpolation_error`), is below the fill's mean estimated error.

    Across a short stretch between two observed samples an interpolation is bounded by the
    marker's own acceleration; a model trained on a short, heavily gapped trial may be far
    worse there (pc_real.c3d: lwpca 20 mm, PCHIP 7 mm on pieces of up to 0.2 s), and on the clean
    trials far better (1.5-2.7 mm against 3-35 mm): the trial itself says which
    (docs/plausibility.md §2.2)."""
    j, a, b = g.marker, piece.first, piece.last
    length = b - a + 1
    if length > max(short_piece(rate), int(round(VALIDATE_INTERPOLATION_S * rate))) or a == 0 or b == pos.shape[0] - 1:
        return
    if np.isnan(pos[a - 1, j]).any() or np.isnan(pos[b + 1, j]).any():
        return
    est = conf[a: b + 1, j]
    est = est[np.isfinite(est)]
    why = None
    if length <= short_piece(rate):
        own = ranges.max_step[j] if ranges is not None else np.nan
        steps = np.linalg.norm(np.diff(ctx[a - 1: b + 2, j], axis=0), axis=1)
        if est.size and est.max() > ERROR_BOUND_MM:
            why = f"estimated error up to {est.max():.0f} mm, above the {ERROR_BOUND_MM:.0f} mm flag"
        elif np.isfinite(own) and (steps > STEP_FACTOR * own).any():
            why = f"a {steps.max():.0f} mm step, over {STEP_FACTOR:g}x the marker's largest observed step ({own:.0f} mm)"
    if why is None and est.size:
        key = ("interp", j, length)
        if key not in cache:
            if ("seen", j) not in cache:
                cache[("seen", j)] = _observed_counts(pos, j)
            cache[key] = interpolation_error(pos, j, length, seen=cache[("seen", j)])
        err = cache[key]
        if err is not None and err < est.mean():
            why = (f"its error validated on the marker's own observed stretches of {length} "
                   f"frame{'s' if length > 1 else ''}, {err:.1f} mm, is below the fill's estimate, {est.mean():.1f} mm")
    if why is None:
        return
    vals = interpolate_piece(ctx, j, a, b)
    if vals is None or not np.isfinite(vals).all():
        return
    kept = ctx[a: b + 1, j].copy()
    ctx[a: b + 1, j] = vals
    if _check(ctx, g, a, b, ranges, grounded) is not None:
        ctx[a: b + 1, j] = kept
        return
    piece.model = "pchip"
    piece.reason = f"between observed samples: pchip preferred to the method's fill, {why}"


def _observed_counts(pos: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Marker ``j``'s observed mask (frames,) and its cumulative sum with a leading 0 (frames + 1,):
    ``c[b] - c[a]`` frames observed in rows a..b-1."""
    x = pos[:, j]
    seen = np.isfinite(x[:, 0])  # (one coordinate at a time: isfinite(x).all(axis=1) without its temporaries)
    seen &= np.isfinite(x[:, 1])
    seen &= np.isfinite(x[:, 2])
    return seen, np.concatenate([np.zeros(1, np.int32), np.cumsum(seen, dtype=np.int32)])  # (int32: half the memory)


def interpolation_error(pos: np.ndarray, j: int, length: int, support: int = 10, count: int = 8,
                        seen: tuple[np.ndarray, np.ndarray] | None = None) -> float | None:
    """Mean 3-D error (mm) of PCHIP over ``length`` frames of marker ``j``, validated where the
    answer is known: at up to ``count`` evenly spaced stretches where the marker is observed
    over the ``length`` frames and the frame on each side, interpolated from up to ``support``
    observed frames on each side.  None where the marker has no such stretch.  ``seen``: the
    marker's observed mask and its cumulative sum (with a leading 0), when the caller keeps them.

    The stretches are interpolated all at once (:func:`_pchip_across`: the values
    ``scipy.interpolate.PchipInterpolator`` gives there, bit for bit, without building one per
    stretch: issue 15)."""
    n = pos.shape[0]
    seen, c = _observed_counts(pos, j) if seen is None else seen
    starts = np.arange(1, n - length)
    if not starts.size:
        return None
    starts = starts[c[starts + length + 1] - c[starts - 1] == length + 2]
    if not starts.size:
        return None
    s = starts[np.unique(np.linspace(0, starts.size - 1, count).round().astype(int))]
    # each stretch's support: up to ``support`` observed frames on each side, the nearest (s - 1,
    # s + length) observed by the choice of starts; PCHIP inside the stretch needs besides them
    # only the next observed frame out on each side (none: an end point of the support)
    w = max(support - 1, 0)
    left = s[:, None] - 2 - np.arange(w)  # (stretches, w): s - 2, s - 3, ... down to s - support
    right = s[:, None] + length + 1 + np.arange(w)  # s + length + 1, ... up to s + length + support - 1
    ok_l = (left >= 0) & seen[np.clip(left, 0, n - 1)]
    ok_r = (right < n) & seen[np.clip(right, 0, n - 1)]
    has_l, has_r = ok_l.any(axis=1), ok_r.any(axis=1)
    # (where the support stops, the nearest frame stands in: its slope is never used)
    xl = np.where(has_l, left[np.arange(s.size), ok_l.argmax(axis=1)] if w else s - 1, s - 1)
    xr = np.where(has_r, right[np.arange(s.size), ok_r.argmax(axis=1)] if w else s + length, s + length)
    vals = _pchip_across(pos[:, j], s, length, xl, xr, has_l, has_r)  # (stretches, length, 3)
    truth = pos[s[:, None] + np.arange(length), j]
    errs = np.linalg.norm(vals - truth, axis=2).mean(axis=1)
    return float(np.mean(errs))


def _pchip_across(x: np.ndarray, s: np.ndarray, length: int, xl: np.ndarray, xr: np.ndarray, has_l: np.ndarray,
                  has_r: np.ndarray) -> np.ndarray:
    """PCHIP of ``x`` (frames, 3) over rows s..s+length-1 of each stretch (``s``: (stretches,)),
    through its observed support: (stretches, length, 3).  Inside the stretch a PCHIP depends on
    the samples at s - 1 and s + length and, where the support goes on (``has_l``, ``has_r``), at
    the next observed rows out, ``xl`` and ``xr``: the derivatives at s - 1 and s + length (the
    weighted harmonic mean of the slopes on either side at an inner point, the one-sided
    three-point estimate at an end point, the chord where the support is two points) and the
    cubic between them, evaluated as ``scipy.interpolate.PchipInterpolator`` does (its
    ``_find_derivatives``, ``_edge_case``, ``CubicHermiteSpline`` coefficients and ``PPoly``
    evaluation: the same operations in the same order on the same numbers, so the same bits;
    rows enter only as differences, exact in floating point)."""
    x0, x1 = (s - 1).astype(float)[:, None], (s + length).astype(float)[:, None]
    y0, y1 = x[s - 1], x[s + length]
    yl, yr = x[xl], x[xr]
    hl, hr = x0 - xl.astype(float)[:, None], xr.astype(float)[:, None] - x1
    with np.errstate(divide="ignore", invalid="ignore"):
        hg = x1 - x0
        mg = (y1 - y0) / hg
        ml = (y0 - yl) / hl
        mr = (yr - y1) / hr
        d0 = np.where(has_l[:, None], inner_slope(hl, hg, ml, mg),
                      np.where(has_r[:, None], end_slope(hg, hr, mg, mr), mg))
        d1 = np.where(has_r[:, None], inner_slope(hg, hr, mg, mr),
                      np.where(has_l[:, None], end_slope(hg, hl, mg, ml), mg))
        slope = (y1 - y0) / hg
        t = (d0 + d1 - 2 * slope) / hg
        c0, c1, c2, c3 = t / hg, (slope - d0) / hg - t, d0, y0
        z = np.arange(1, length + 1, dtype=float)[None, :, None]  # rows from s - 1
        z2 = z * z
        return (((0.0 + c3[:, None] * 1.0) + c2[:, None] * z) + c1[:, None] * z2) + c0[:, None] * (z2 * z)


def _guard_only(values: np.ndarray, gaps: Sequence[Gap], name: str) -> dict | None:
    """Pieces (one per gap) when every value the method gave passes the hard guard; None when
    one does not (the full path then re-solves it)."""
    pieces = {}
    for g in gaps:
        v = values[g.first: g.stop, g.marker]
        given = ~np.isnan(v).any(axis=1)
        if not hard_guard(v[given]).all():
            return None
        pieces[g] = [Piece(g.first, g.last, name if given.any() else None,
                           None if given.any() else "the method could not fill it")]
    return pieces


def _one_sided(g: Gap, n_frames: int) -> bool:
    """Whether gap ``g`` touches the trial's start or end: a fill there is extrapolated."""
    return g.first == 0 or g.last == n_frames - 1


def _pieces(miss: np.ndarray, enough_seen: np.ndarray, g: Gap, checks: bool, rate: float
            ) -> list[tuple[int, int, str | None]]:
    """The gap's pieces (:func:`split_gap`) as (first, last, why it is left or None).

    With ``checks``, runs of frames where fewer than :data:`MIN_OBSERVED_MARKERS` usable markers
    are observed (``enough_seen``: frames x 1, whether enough are; whole-frame gaps and the like:
    nothing for a fill to follow) are cut off into pieces of their own that are left: at the
    trial's start or end when more than :func:`short_piece` frames (:data:`NOTHING_OBSERVED`), inside the
    trial when longer than :func:`whole_frames_limit` (:data:`NOTHING_OBSERVED_INSIDE`).
    Shorter runs stay in their pieces (the method's whole-frame fill, held to the marker's own
    reach by the checks)."""
    pieces = split_gap(miss, g.marker, g.first, g.last, MIN_PIECE)
    if not checks:
        return [(a, b, None) for a, b in pieces]
    n = miss.shape[0]
    short, inside = short_piece(rate), whole_frames_limit(rate)
    left = [(a, b, NOTHING_OBSERVED if (a == 0 or b == n - 1) else NOTHING_OBSERVED_INSIDE)
            for a, b in unobserved_runs(enough_seen, g.first, g.last)
            if b - a + 1 > (short if (a == 0 or b == n - 1) else inside)]
    if not left:
        return [(a, b, None) for a, b in pieces]
    out: list[tuple[int, int, str | None]] = []
    for a, b in pieces:  # each piece less the runs that are left
        for c0, c1, _ in left:
            if c1 < a or c0 > b:
                continue
            if c0 > a:
                out.append((a, c0 - 1, None))
            a = c1 + 1
        if a <= b:
            out.append((a, b, None))
    out.extend(left)
    return sorted(out)


def whole_frames_limit(rate: float) -> int:
    """Longest run of frames inside a trial where at most one marker is observed that a model-based fill
    may cross: the longest whole-frame gap the protocol checks (:data:`WHOLE_FRAMES_CHECKED`),
    at least :func:`short_piece`."""
    return max(WHOLE_FRAMES_CHECKED, short_piece(rate))


def _check(ctx, g: Gap, a: int, b: int, ranges, grounded, span: int | None = None) -> str | None:
    """The checks of one piece: :func:`check_piece`, :func:`check_edge_steps`, then
    :func:`check_grounded` (its distance part for every piece, its motion part for a gap at the
    trial's edge).  ``span``: rows a..b are a window of a piece of this many frames
    (:func:`_repair_locally`), checked against the whole piece's neighbours."""
    why = check_piece(ctx, g.marker, a, b, ranges)
    if why is None and grounded is not None:
        why = check_edge_steps(ctx, grounded.obs, g.marker, a, b, ranges) or check_grounded(
            ctx, g.marker, a, b, grounded, at_end=g.last == ctx.shape[0] - 1, motion=_one_sided(g, ctx.shape[0]),
            span=span)
    return why


def _fallbacks(trial_mm, ctx, failed, method, training, ranges, checks, grounded=None, conf=None,
               kept: dict | None = None, missing: np.ndarray | None = None,
               labels: Mapping[Gap, str] | None = None, caches=()) -> dict[int, list[Piece]]:
    """Re-solve the failed pieces in ``ctx`` (written in place where a fallback passes).

    First, where the method's own fill (``kept``: id(piece) -> its values) fails on a few short
    stretches only, those alone are re-solved (:func:`_repair_locally`); the piece is then
    replaced by its parts, returned as id(piece) -> pieces.  The re-run with fewer predictors is
    held to the same estimated-error bound as the first fill (:data:`LEAVE_BOUND_MM`), and where
    it is taken its own estimate replaces the first fill's in ``conf``.  ``labels``: as
    :func:`accept`'s, the name the reasons give each gap's fill.  ``caches``: the
    callables that empty the caller's caches of the checks for that re-run with ``grounded``'s tables
    (:func:`_fewer_predictors`)."""
    pos = trial_mm.positions
    labels = labels or {}
    short = short_piece(trial_mm.rate)
    # (the rigid fill's observed mask is the checks' own: same positions, same usable markers)
    rigid_cache: dict = {} if grounded is None else {"obs": grounded.obs}
    split: dict[int, list[Piece]] = {}
    if checks and kept:
        for g, piece, reason in failed:
            parts = _repair_locally(ctx, pos, g, piece, reason, kept.get(id(piece)), method.name, conf, ranges,
                                    grounded, trial_mm.rate, trial_mm.fillable, rigid_cache,
                                    label=labels.get(g, method.name))
            if parts is not None:
                split[id(piece)] = parts
        failed = [f for f in failed if id(f[1]) not in split]
        kept.clear()  # (the caller's copies of the failed fills: read by the repairs alone; memory)
    # the checks' tables and observed mask (rebuilt, the same bits, when next asked for) are
    # dropped for the re-run where they weigh much beside the positions (:func:`_heavy_tables`)
    release = (() if grounded is None or not _heavy_tables(pos) else
               (grounded.release, lambda: rigid_cache.pop("obs", None)))
    fewer, fewer_conf = (_fewer_predictors(trial_mm, [(g, p) for g, p, _ in failed], method, training, ctx=ctx,
                                           missing=missing, release=release + tuple(caches))
                         if failed else (None, None))
    if grounded is not None:
        rigid_cache["obs"] = grounded.obs
    for g, piece, reason in failed:
        j, a, b = g.marker, piece.first, piece.last
        label = labels.get(g, method.name)
        tried = [f"{label}: {reason}"]
        candidates = []
        if fewer is not None:
            candidates.append((f"{label} (fewer predictors)", lambda: fewer[a: b + 1, j]))
        candidates.append(("rigid", lambda: rigid_fill(pos, ctx, j, a, b, usable=trial_mm.fillable, cache=rigid_cache)))
        if b - a + 1 <= short:
            candidates.append(("pchip", lambda: interpolate_piece(ctx, j, a, b)))
        piece.model = None
        for name, make in candidates:
            vals = make()
            if vals is None or np.isnan(vals).any():
                tried.append(f"{name}: could not fill it")
                continue
            ctx[a: b + 1, j] = vals
            why = _check(ctx, g, a, b, ranges, grounded) if checks else (
                None if hard_guard(vals).all() else "non-finite or out-of-range values")
            own = None
            if name.endswith("(fewer predictors)") and conf is not None:
                own = np.full(b - a + 1, np.nan) if fewer_conf is None else fewer_conf[a: b + 1, j]
                est = own[np.isfinite(own)]
                if why is None and checks and est.size and est.max() > LEAVE_BOUND_MM:
                    why = f"estimated error up to {est.max():.0f} mm (above the {LEAVE_BOUND_MM:.0f} mm bound)"
            if why is None:
                piece.model = name
                if own is not None:
                    conf[a: b + 1, j] = own  # the estimate of the fill that is written
                break
            ctx[a: b + 1, j] = pos[a: b + 1, j]
            tried.append(f"{name}: {why}")
        if b - a + 1 > short:
            tried.append(f"pchip: longer than {short} frames")
        piece.reason = "; ".join(tried)
    return split


#: :func:`_repair_locally` re-solves at most this share of a failed piece's frames
REPAIR_MAX_SHARE = 0.25
#: ... of a fill whose estimated error over the frames it keeps is at most this (mm, RMS): a
#: failure in a fill the method is sure of elsewhere is a spike; in an unsure one (M9 windows with
#: estimates of 40-170 mm) a symptom of the whole fill being off
REPAIR_MAX_ESTIMATE_MM = 20.0


def _repair_locally(ctx, pos, g: Gap, piece: Piece, reason: str, fill: np.ndarray | None, name: str, conf,
                    ranges, grounded, rate: float, usable, rigid_cache: dict, label: str | None = None
                    ) -> list[Piece] | None:
    """The method's fill ``fill`` of a failed piece with only its failing stretches re-solved,
    as the piece's parts, or None (``ctx`` then unchanged).

    The piece is checked in windows of :func:`short_piece` frames (against the whole piece's
    neighbours, and the estimate bound :data:`LEAVE_BOUND_MM`); the windows that fail, widened
    by half a window on each side, are re-solved by the rigid fallback ramped onto the fill on
    either side (else PCHIP between them, up to :func:`short_piece` frames), and the whole piece
    must then pass the checks.  Only a piece between observed samples, at least four windows
    long, whose failing stretches are at most :data:`REPAIR_MAX_SHARE` of it and whose estimated
    error elsewhere is at most :data:`REPAIR_MAX_ESTIMATE_MM`, failing inside it (not where it
    meets its sides: a fill that does not meet them is off as a whole): a fill that is
    right but for a spike (tennis_serve.c3d, scenario R: a wrist fill of 382 frames, 2-9 mm off
    but for a 343 mm spike over 9 frames, was replaced whole by a rigid fill 17 mm off).
    ``label``: the fill's name in the reason (default ``name``, the parts' model)."""
    j, a, b = g.marker, piece.first, piece.last
    n, w = b - a + 1, short_piece(rate)
    if fill is None or conf is None or n < 4 * w or _one_sided(g, ctx.shape[0]) or np.isnan(fill).any():
        return None
    ctx[a: b + 1, j] = fill

    def undo() -> None:  # the piece's rows of ctx as they were (its fill is not written)
        ctx[a: b + 1, j] = pos[a: b + 1, j]

    bad = np.zeros(n, bool)
    for c0 in range(a, b + 1, w):  # (windows of a failed piece only: a few dozen checks)
        c1 = min(c0 + w - 1, b)
        if (_check(ctx, g, c0, c1, ranges, grounded, span=n) is not None
                or np.nanmax(conf[c0: c1 + 1, j], initial=0.0) > LEAVE_BOUND_MM):
            lo, hi = max(c0 - w // 2, a), min(c1 + w // 2, b)
            bad[lo - a: hi - a + 1] = True
    est = conf[a: b + 1, j][~bad]
    est = est[np.isfinite(est)]
    stretches = [(a + int(s), a + int(e)) for s, e in runs(bad)]
    if (not stretches or bad.sum() > REPAIR_MAX_SHARE * n or not est.size
            or np.sqrt(np.mean(est ** 2)) > REPAIR_MAX_ESTIMATE_MM
            or stretches[0][0] == a or stretches[-1][1] == b):  # failing where it meets its sides: off as a whole
        undo()
        return None
    models = []
    for r0, r1 in stretches:
        vals = rigid_fill(pos, ctx, j, r0, r1, usable=usable, cache=rigid_cache)
        model = "rigid"
        if vals is None and r1 - r0 + 1 <= w:
            vals, model = interpolate_piece(ctx, j, r0, r1), "pchip"
        if vals is None or not np.isfinite(vals).all():
            undo()
            return None
        ctx[r0: r1 + 1, j] = vals
        models.append(model)
    if _check(ctx, g, a, b, ranges, grounded) is not None:
        undo()
        return None
    parts, start = [], a
    why = f"{label or name}: {reason}; re-solved on these frames only"
    for (r0, r1), model in zip(stretches, models):
        if r0 > start:
            parts.append(Piece(start, r0 - 1, name))
        parts.append(Piece(r0, r1, model, why))
        start = r1 + 1
    if start <= b:
        parts.append(Piece(start, b, name))
    return parts


def _fewer_predictors(trial_mm, pieces, method, training, ctx: np.ndarray | None = None,
                      missing: np.ndarray | None = None,
                      release=()) -> tuple["_PieceValues | None", "_PieceValues | None"]:
    """The method re-run on the failed pieces with only well-observed markers as predictors
    (observed in :data:`WELL_OBSERVED` of the frames; the pieces' own markers kept): (its values
    (length, 3) mm, its estimated errors (length,) mm or None), read per piece as
    ``values[a: b + 1, j]`` (:class:`_PieceValues`), or (None, None) when that leaves the
    predictors unchanged or it fails.

    No trial-sized array is kept, and, given ``ctx`` (the checks' context: the observed samples
    as the trial has them, fills elsewhere), none is copied (issue 15: memory): the method reads
    ``ctx`` itself, turned for the re-run into the trial with the other markers missing (the
    samples at the trial's missing entries kept aside meanwhile, put back after); the same
    values and layout as the copy it replaces, so the same fill.  A method with ``fill_pieces``
    (lwpca, pca-r2) returns the pieces' fill alone, without trial-sized results.  ``missing``:
    ``trial_mm.missing``, when the caller has it.  ``release``: callables that drop tables the
    caller keeps and rebuilds when next asked for (the checks' per-marker tables: on a short
    trial with many markers they weigh half its positions, on a long one little, and only the
    failed pieces' markers are rebuilt), called when the method is re-run."""
    pos = trial_mm.positions
    miss = trial_mm.missing if missing is None else missing  # (the caller's mask, read only: memory)
    seen = (~miss).mean(axis=0)
    drop = (seen < WELL_OBSERVED) & trial_mm.fillable
    for g, _ in pieces:
        drop[g.marker] = False
    if not drop.any():
        return None, None
    gaps = [Gap(g.marker, p.first, p.last, g.label) for g, p in pieces]
    for drop_tables in release:
        drop_tables()
    in_place = (ctx is not None and ctx.dtype == np.float64 == pos.dtype and ctx.shape == pos.shape
                and ctx.flags.c_contiguous and ctx.flags.writeable)
    # a method may re-solve its own way (``auto``: the candidates its gaps chose); one with
    # ``fill_pieces`` (lwpca, pca-r2) returns the pieces alone
    by_pieces = hasattr(method, "fill_pieces") and not hasattr(method, "refill")
    # the markers no method reads (unlabelled points, model outputs) NaN too: lwpca then needs no
    # copy of its own to hide them (the same fill: every method reads the fillable markers alone)
    hide = drop | ~trial_mm.fillable
    if in_place:
        flat = ctx.reshape(-1, 3)
        # the fills (what ctx holds at missing samples other than NaN), kept aside: only those
        # (most of a heavily missing trial's missing samples hold none; memory)
        at = miss & ~all_nan_mask(ctx)
        aside = flat[at.reshape(-1)]
        at = np.packbits(at)  # (their places, 8 to a byte while the method runs: a short trial's peak)
        copy_samples(ctx, pos, miss)
        positions = ctx.view()
        # a method with ``fill_pieces`` may write its own estimates at the missing samples of
        # this scratch (lwpca: the whole frames' fills, as predictors; no copy of its own);
        # anything else reads it only
        positions.flags.writeable = scratch = by_pieces
    else:
        positions, scratch = pos.copy(), False
    for c in np.flatnonzero(hide):
        (ctx if in_place else positions)[:, c] = np.nan
    reduced = trial_mm._copy_with(positions=positions, residuals=None)  # no method reads residuals
    try:
        if by_pieces:
            values, errors = method.fill_pieces(reduced, gaps, training, scratch=scratch)
        else:
            got = getattr(method, "refill", method.fill)(reduced, gaps, training)
            full = np.asarray(got.positions, dtype=float)
            values = [full[g.first: g.stop, g.marker].copy() for g in gaps]
            errors = (None if got.confidence is None else
                      [np.asarray(got.confidence, dtype=float)[g.first: g.stop, g.marker].copy() for g in gaps])
            del got, full
    except Exception:  # noqa: BLE001 - a fallback that fails is just not taken
        return None, None
    finally:
        del reduced, positions
        if in_place:  # ctx as it was (at the missing samples: NaN, as pos, but for the fills)
            if scratch:  # (what the method wrote there)
                copy_samples(ctx, pos, miss)
            for c in np.flatnonzero(hide):
                ctx[:, c] = pos[:, c]
            flat[np.unpackbits(at, count=miss.size).view(bool)] = aside
    return _PieceValues(gaps, values), (None if errors is None else _PieceValues(gaps, errors))


class _PieceValues:
    """A re-run's values (or errors) of the failed pieces only, read as ``v[a: b + 1, j]`` like
    the (frames, markers, ...) array they stand for (:func:`_fewer_predictors`)."""

    def __init__(self, gaps: Sequence[Gap], arrays: Sequence[np.ndarray]):
        self._by = {(g.marker, g.first, g.last): a for g, a in zip(gaps, arrays)}

    def __getitem__(self, key) -> np.ndarray:
        rows, j = key
        return self._by[(int(j), rows.start, rows.stop - 1)]


def rigid_fill(pos: np.ndarray, ctx: np.ndarray, j: int, a: int, b: int, count: int = 3,
               usable: np.ndarray | None = None, cache: dict | None = None) -> np.ndarray | None:
    """Marker ``j`` on rows a..b carried rigidly with the ``count`` markers observed (in ``pos``)
    through those rows whose distance to it varies least where both are observed (over as many
    frames as the piece spans, :data:`RIGID_MIN_COMMON` at most, and a quarter of them at least:
    :data:`RIGID_SPAN_FACTOR`): its mean
    position in their frame, ramped to meet ``ctx`` at the piece's edges.  ``usable`` (markers,)
    masks the markers that may carry it (the trial's ``fillable``: a model output stored as a
    point, an ankle power, is no position).  ``cache``: a dict kept over the pieces of one trial
    (same ``pos`` and ``usable``), where the observed mask and each marker's distance spreads
    are kept instead of recomputed over every frame per piece.  (rows, 3) mm or None."""
    cache = {} if cache is None else cache
    if "obs" not in cache:
        obs = ~np.isnan(pos).any(axis=2)
        if usable is not None:
            obs &= np.asarray(usable, bool)[None, :]
        cache["obs"] = obs
    obs = cache["obs"]
    cand = np.flatnonzero(obs[a: b + 1].all(axis=0) & (np.arange(pos.shape[1]) != j))
    if cand.size < count:
        return None
    if j not in cache:  # the spread of j's distance to every marker, over the frames both are seen
        both = obs[:, j][:, None] & obs
        n_common = column_counts(both)
        d = distances_to(pos, j)  # (np.linalg.norm's bits without its (frames, markers, 3) temporaries)
        with np.errstate(all="ignore"):
            cache[j] = (np.where(n_common >= 10, spread_in_place(d, np.logical_not(both, out=both), n_common),
                                 np.inf), n_common)
        del d, both  # (before the rotations below: a tiny trial's peak memory, issue 15)
    spread, n_common = cache[j][0][cand], cache[j][1][cand]
    # a distance seen steady over fewer frames than the piece spans says little of it (a foot
    # "rigid" with the other leg over 13 frames carried it through a stance at 40 mm per frame)
    length = b - a + 1
    need = max(min(RIGID_MIN_COMMON, max(10, length)), -(-length // RIGID_SPAN_FACTOR))
    spread = np.where(n_common >= need, spread, np.inf)
    chosen = cand[np.argsort(spread, kind="stable")[:count]]
    if not np.isfinite(np.sort(spread)[:count]).all():
        return None
    key = (j, *(int(k) for k in chosen))
    if key not in cache:  # j's mean position in the frame of these neighbours, where all are seen
        common = np.flatnonzero(obs[:, j] & obs[:, chosen].all(axis=1))
        if common.size < 10:
            cache[key] = None
        else:
            first = pos[common[0]][chosen]
            template = first - first.mean(axis=0)
            # (the rotations of every common frame at once: numpy's batched kernels round a row
            # by where it falls in the batch, so frames in blocks would not keep the bits)
            c, rot = _frames_of(pos, common, chosen, template)
            cache[key] = (template, np.matmul(pos[common, j][:, None, :] - c, rot)[:, 0].mean(axis=0))
            del c, rot
    if cache[key] is None:
        return None
    template, local = cache[key]

    def carried(rows):
        cc, rr = _frames_of(pos, rows, chosen, template)
        return np.matmul(np.broadcast_to(local, (rows.size, 1, 3)), rr.transpose(0, 2, 1))[:, 0] + cc[:, 0]

    vals = carried(np.arange(a, b + 1))
    offs = []
    for e in (a - 1, b + 1):
        if 0 <= e < pos.shape[0] and np.isfinite(ctx[e, j]).all() and obs[e, chosen].all():
            offs.append(ctx[e, j] - carried(np.array([e]))[0])
        else:
            offs.append(None)
    vals = linear_ramp(vals, offs[0], offs[1])
    return vals if np.isfinite(vals).all() else None


def _frames_of(pos: np.ndarray, rows: np.ndarray, chosen: np.ndarray, template: np.ndarray):
    """(centroids (rows, 1, 3), rotations (rows, 3, 3)) of the ``chosen`` markers' frame onto
    ``template`` at ``rows``: their positions gathered without a (rows, markers, 3) copy and
    freed before the rotations' own arrays (a tiny trial's peak memory, issue 15)."""
    from .bodyframe import rotations_onto  # noqa: PLC0415 (scipy.cluster: slow to import)

    pts = _rows_of(pos, rows, chosen)
    c = pts.mean(axis=1, keepdims=True)
    # in place, the values and the layout of ``pts - c`` (one row: that is C-ordered, pts is not)
    centred = pts - c if rows.size == 1 else np.subtract(pts, c, out=pts)
    return c, rotations_onto(centred, template)


def _rows_of(pos: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``pos[rows][:, cols]`` (rows, cols, 3), its values and its memory layout (numpy lays that
    gather out column by column: the rounding of what is computed from it depends on the
    layout), without the (rows, markers, 3) gather in between (a tiny trial's peak memory)."""
    buf = np.empty((len(cols), len(rows), pos.shape[2]), dtype=pos.dtype)
    flat = pos.reshape(-1, pos.shape[2]) if pos.flags.c_contiguous else None  # (a view: samples in rows)
    for k, c in enumerate(cols):
        if flat is not None:  # (np.take of a strided column would copy the column first)
            np.take(flat, np.asarray(rows) * pos.shape[1] + c, axis=0, out=buf[k])
        else:
            buf[k] = pos[rows, c]
    return buf.transpose(1, 0, 2)


def interpolate_piece(ctx: np.ndarray, j: int, a: int, b: int, support: int = 10) -> np.ndarray | None:
    """PCHIP through up to ``support`` known samples of marker ``j`` on each side of rows a..b
    (observed or accepted fills, the nearest run); None unless both sides are known.

    Inside rows a..b only the samples at a - 1 and b + 1 and the next ones out (a - 2, b + 2, where
    known and ``support`` reaches them) shape the PCHIP: :func:`_pchip_across` gives its values
    bit for bit as ``scipy.interpolate.PchipInterpolator`` through the whole support does,
    without scipy (slow to import) or a pass over the trial."""
    n = ctx.shape[0]

    def known(r: int) -> bool:
        return 0 <= r < n and bool(np.isfinite(ctx[r, j]).all())

    if not known(a - 1) or not known(b + 1):
        return None
    has_l = np.array([support >= 2 and known(a - 2)])
    has_r = np.array([support >= 2 and known(b + 2)])
    s = np.array([a])
    return _pchip_across(ctx[:, j], s, b - a + 1, np.where(has_l, a - 2, a - 1), np.where(has_r, b + 2, b + 1),
                         has_l, has_r)[0]
