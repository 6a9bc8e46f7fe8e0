"""The ``lwpca`` method object: parameters, presets, and the fill that runs the plan window by
window through the paper's solver or the refined one."""

from __future__ import annotations

import bisect
import math
from typing import Sequence

import numpy as np

from ...constraints import observed_mask
from ...gaps import Gap, runs
from ...trial import Trial, copy_samples, missing_mask
from ..base import FillMethod, Filled, Interval, Options, register
from . import kernels as _kernels
from .fallbacks import _fill_whole_frames
from .params import _Params
from .plan import _chunks_for, _plan, marker_distances
from .refine import _solve_own
from .solve import _solve_window, reach_frames



_PRESETS = {
    True: dict(frame="local", alpha="own", pattern="span", ramp=True),
    False: dict(frame="global", alpha="eq9", pattern="gap", ramp=False),
}



def _reach(p0: int, p1: int, sigma_t: float) -> tuple[int, int] | None:
    """Trial rows (first, stop) whose temporal weight can exceed :data:`_TINY_WEIGHT` for
    target rows p0:p1 (the only rows of the trial's own chunks that can train them)."""
    if not math.isfinite(sigma_t):
        return None
    r = int(math.ceil(reach_frames(sigma_t)))
    return p0 - r, p1 + r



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
        with _kernels.for_fill(len(gaps), trial.n_frames):  # (compiled kernels on heavy fills, where installed)
            return self._fill(trial, gaps, training)

    def fill_pieces(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = (), *,
                    scratch: bool = False) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The fill of the gaps alone, as :meth:`fill` gives it there: per gap its values
        (length, 3) mm and estimated error (length,) mm, NaN where not filled.  No trial-sized
        result: each window's fill goes through buffers of its own rows (the acceptance step's
        re-run of a few failed pieces, issue 15: memory).  ``scratch``: the trial's positions
        are the caller's scratch (writeable), which the fill may write at the trial's missing
        samples (the whole frames' estimates) instead of copying them: the same fill."""
        store = _PieceStore(gaps)
        with _kernels.for_fill(len(gaps), trial.n_frames):
            self._fill(trial, gaps, training, store, scratch=scratch)
        return store.values, store.errors

    def _fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = (),
              store: "_PieceStore | None" = None, scratch: bool = False) -> Filled:
        self.validate()
        p = self._params()
        info: dict = {}
        pos = trial.positions  # copied below only where this fill changes it (issue 15: memory)
        n_frames, n_markers = pos.shape[:2]
        if not gaps:
            return Filled.empty(trial)
        # the skeleton's statistics first, before this fill's arrays exist (its peak memory)
        dist = marker_distances(trial, training)
        if p.alpha == "own" and p.pattern == "span":  # the refined solver reads the gaps' markers' rows alone
            dist = _DistanceRows(dist, sorted({g.marker for g in gaps}))
        target = np.zeros((n_frames, n_markers), dtype=bool)
        for g in gaps:
            target[g.first: g.stop, g.marker] = True
        if not target.any():
            return Filled.empty(trial) if store is None else Filled(np.empty((0, n_markers, 3)))
        fillable = trial.fillable
        if not fillable.all() and not trial.carried_empty():
            pos = pos.copy()
            pos[:, ~fillable] = np.nan  # unlabelled points never serve as predictors

        # whole frames (no labelled marker observed): the frame regressor, first
        miss = trial.missing | ~fillable[None, :]
        whole = miss[:, fillable].all(axis=1) if fillable.any() else np.zeros(n_frames, bool)
        # the refined solver's fill goes to buffers of the runs of missing samples that hold the
        # gaps, the output and its confidence (1.33x the positions) made once the pieces are
        # done, or the store filled from them: a tiny trial's pieces train on nearly all of it,
        # and a window on it is all of it (issue 15: memory); the same values
        refined = p.alpha == "own" and p.pattern == "span"  # the refined solver (._solve_own)
        layout = _GapRows.layout(gaps, miss) if refined else None
        del miss
        some_whole = bool(whole.any() and not whole.all())
        if some_whole:
            if pos is trial.positions and not (scratch and pos.flags.writeable):
                pos = pos.copy()
            frame_runs = [(int(a), int(b)) for a, b in runs(whole)]
            # written straight into the predictors' copy (whole rows: every labelled marker is
            # missing there): filled whole frames become predictors for the rest
            _fill_whole_frames(trial, frame_runs, training, info, out=pos)
            pos[whole[:, None] & missing_mask(pos)] = np.nan  # (a partial sample: none)
        # the fill's own arrays, once the regressor's are gone (a tiny trial's peak memory)
        if refined:
            out, confidence = (None, None) if store is None else (Filled(np.empty((0, n_markers, 3))), None)
            gap_pos, gap_conf = _GapRows(layout, (3,)), _GapRows(layout, ())
        elif store is None:
            out = Filled.empty(trial)
            confidence = np.full((n_frames, n_markers), np.nan)
        else:  # (the fill goes to the store, window by window)
            out, confidence = Filled(np.empty((0, n_markers, 3))), None
        wt = None
        if some_whole:
            wt = target & whole[:, None]
            if store is not None:
                store.put_where(wt, pos)
            elif not refined:
                out.positions[wt] = pos[wt]
            target &= ~whole[:, None]

        sources = [t.positions for t in training]
        self_pos = pos if self.self_train else None
        seen = None  # the predictors' observed mask, once for every window (computed when first needed)
        for w0, w1, p0, p1 in _plan(target, self._flank(), self.window):
            if target[w0:p0].any() or target[p1:w1].any():
                tw = np.zeros((w1 - w0, n_markers), dtype=bool)
                tw[p0 - w0: p1 - w0] = target[p0:p1]
            else:  # (the window's target rows are all its own: target's rows, no copy; read only)
                tw = target[w0:w1]
            needed = np.flatnonzero(tw.any(axis=0))
            chunks = _chunks_for(w1 - w0, w0, w1, sources, self_pos, needed, self.n_chunks, refined,
                                 p.train_step if refined else 1, _reach(p0, p1, p.sigma_t) if refined else None)
            # the fill of target rows p0:p1 (the only ones a window writes): into the fill's own
            # arrays (no window-sized copies: peak memory), or buffers of those rows for the store
            if refined:
                o_pos, o_conf = gap_pos.rows(p0, p1), gap_conf.rows(p0, p1)
            elif store is None:
                o_pos, o_conf = out.positions[p0:p1], confidence[p0:p1]
            else:
                o_pos, o_conf = np.full((p1 - p0, n_markers, 3), np.nan), np.full((p1 - p0, n_markers), np.nan)
            if refined:
                if seen is None:
                    seen = observed_mask(pos)
                _solve_own(pos[w0:w1], tw, chunks, dist, p, info, o_conf, trial_rows=(pos, w0), out=o_pos,
                           out_row=p0 - w0, seen=seen, lean=store is not None)
            else:
                vals = _solve_window(pos[w0:w1], tw, chunks, dist, p, info)[p0 - w0: p1 - w0]
                sel = tw[p0 - w0: p1 - w0] & ~np.isnan(vals).any(axis=2)
                o_pos[sel] = vals[sel]
                del vals, sel
            if store is not None and not refined:
                store.put(p0, o_pos, o_conf)
            del chunks, o_pos, o_conf  # before the next window's arrays (peak memory)
        if refined and store is not None:
            gap_pos.put_into(store.gaps, store.values)
            del gap_pos  # (its buffers before the errors' arrays)
            gap_conf.put_into(store.gaps, store.errors)
        elif refined:  # the output, once the pieces' arrays are gone: the buffers written in
            if pos is not trial.positions and pos.dtype == np.float64:
                # the predictors' own copy becomes the output (NaN but at the whole frames'
                # fills, as the new array would have them): no third trial-sized array beside
                # it and the trial (issue 15: memory); the same values
                if wt is None:
                    pos.fill(np.nan)
                else:
                    copy_samples(pos, np.nan, ~wt)
                out = Filled(pos)
                gap_pos.write_into(out.positions, keep=wt)
            else:
                out = Filled.empty(trial)
                gap_pos.write_into(out.positions)
                if wt is not None:
                    out.positions[wt] = pos[wt]
            confidence = np.full((n_frames, n_markers), np.nan)
            gap_conf.write_into(confidence)
        info = {k: (v if isinstance(v, str) else "; ".join(sorted(set(v)))) for k, v in info.items() if not k.startswith("_")}
        out.info = info or None
        if confidence is not None and np.isfinite(confidence).any():
            out.confidence = confidence
        return out


class _DistanceRows:
    """Rows ``markers`` of a (markers, markers) distance table (mm), read as the table is:
    ``d[j]`` and ``d[j, cols]`` for a marker ``j`` among them (the same values; the others'
    rows not kept: a tiny trial's table weighs a seventh of its positions, issue 15: memory)."""

    def __init__(self, table: np.ndarray, markers: Sequence[int]):
        self._at = {int(m): i for i, m in enumerate(markers)}
        self._rows = table[list(self._at)]

    def __getitem__(self, key):
        if isinstance(key, tuple):
            j, cols = key
            return self._rows[self._at[int(j)]][cols]
        return self._rows[self._at[int(key)]]


class _GapRows:
    """The fill's output (tail ``(3,)``: positions) or its confidence (tail ``()``) on the runs
    of missing samples that hold the gaps only (:meth:`layout`), one buffer per run, NaN until
    written: what the refined solver writes, through :meth:`rows`, as it writes the trial-sized
    arrays they stand for (every stretch it writes lies in one such run; issue 15: memory)."""

    def __init__(self, layout: list[tuple[int, int, int]], tail: tuple):
        self._by: dict[int, list[tuple[int, int, np.ndarray]]] = {}
        for m, first, stop in layout:
            self._by.setdefault(m, []).append((first, stop, np.full((stop - first, *tail), np.nan)))

    @staticmethod
    def layout(gaps: Sequence[Gap], miss: np.ndarray) -> list[tuple[int, int, int]]:
        """(marker, first, stop) of every run of ``miss`` (frames, markers: the trial's missing
        samples and its unlabelled markers, a superset of what the solver sees missing) that
        overlaps a gap, sorted."""
        out = []
        by: dict[int, list[tuple[int, int]]] = {}
        for g in gaps:
            by.setdefault(g.marker, []).append((g.first, g.stop))
        for m in sorted(by):
            mine = sorted(by[m])
            firsts = [f for f, _ in mine]
            reach = np.maximum.accumulate([e for _, e in mine]).tolist()  # the farthest stop so far
            for a, b in runs(miss[:, m]).tolist():
                i = bisect.bisect_right(firsts, b) - 1  # gaps starting by row b; one of them reaches a?
                if i >= 0 and reach[i] > a:
                    out.append((m, a, b + 1))
        return out

    def rows(self, p0: int, p1: int) -> "_GapWindow":
        return _GapWindow(self, p0, p1)

    def stretch(self, marker: int, r0: int, r1: int) -> np.ndarray:
        """The buffer of trial rows r0..r1-1 of ``marker`` (a view), inside one run."""
        parts = self._by.get(marker, [])
        i = bisect.bisect_right(parts, r0, key=lambda part: part[0]) - 1
        first, stop, buf = parts[i] if i >= 0 else (r0, r0, None)
        if buf is None or r1 > stop:
            raise IndexError(f"rows {r0}-{r1 - 1} of marker {marker} are not inside one run of missing samples")
        return buf[r0 - first: r1 - first]

    def write_into(self, out: np.ndarray, keep: np.ndarray | None = None) -> None:
        """Every run's buffer into ``out`` (frames, markers, ...), freed as it goes; ``keep``
        (frames, markers): where ``out`` keeps its own values."""
        for m, parts in self._by.items():
            while parts:
                first, stop, buf = parts.pop()
                if keep is None:
                    out[first: stop, m] = buf
                else:
                    np.copyto(out[first: stop, m], buf, where=~keep[first: stop, m].reshape(-1, *([1] * (buf.ndim - 1))))
                del buf

    def put_into(self, gaps: Sequence[Gap], arrays: Sequence[np.ndarray]) -> None:
        """The written samples of the runs into each gap's array (length, ...), as
        :meth:`_PieceStore.put` copies a window's: only where written (not NaN)."""
        for g, v in zip(gaps, arrays):
            for first, stop, buf in self._by.get(g.marker, []):
                a, b = max(g.first, first), min(g.stop, stop)
                if a < b:
                    src = buf[a - first: b - first]
                    np.copyto(v[a - g.first: b - g.first], src, where=~np.isnan(src))


class _GapWindow:
    """Rows p0:p1 of a :class:`_GapRows`, written as ``window[a: b, j][sel] = values`` like the
    (p1 - p0, markers, ...) rows of the array they stand for."""

    def __init__(self, rows: _GapRows, p0: int, p1: int):
        self._rows, self._p0 = rows, p0
        self.shape = (p1 - p0,)

    def __getitem__(self, key) -> np.ndarray:
        span, j = key
        return self._rows.stretch(int(j), self._p0 + span.start, self._p0 + span.stop)


class _PieceStore:
    """The fill of each of ``gaps`` alone (:meth:`LWPCA.fill_pieces`): ``values`` (length, 3)
    and ``errors`` (length,) per gap, NaN until written."""

    def __init__(self, gaps: Sequence[Gap]):
        self.gaps = list(gaps)
        self._values: list[np.ndarray] | None = None
        self._errors: list[np.ndarray] | None = None

    # (made when first written: after the pieces' buffers are gone where the whole fill goes
    # to them, not beside them; a short trial's peak memory, issue 15)
    @property
    def values(self) -> list[np.ndarray]:
        if self._values is None:
            self._values = [np.full((g.length, 3), np.nan) for g in self.gaps]
        return self._values

    @property
    def errors(self) -> list[np.ndarray]:
        if self._errors is None:
            self._errors = [np.full(g.length, np.nan) for g in self.gaps]
        return self._errors

    def put(self, row: int, values: np.ndarray, errors: np.ndarray | None = None) -> None:
        """Trial rows ``row``.. of a fill (rows, markers, 3) and its errors (rows, markers), NaN =
        not written there: their written entries, into the gaps they overlap."""
        stop = row + values.shape[0]
        for g, v, e in zip(self.gaps, self.values, self.errors):
            a, b = max(g.first, row), min(g.stop, stop)
            if a < b:
                src = values[a - row: b - row, g.marker]
                np.copyto(v[a - g.first: b - g.first], src, where=~np.isnan(src))
                if errors is not None:
                    src = errors[a - row: b - row, g.marker]
                    np.copyto(e[a - g.first: b - g.first], src, where=~np.isnan(src))

    def put_where(self, mask: np.ndarray, positions: np.ndarray) -> None:
        """``positions`` (frames, markers, 3) where ``mask`` (frames, markers) holds and they are
        not NaN, into the gaps: ``put(0, np.where(mask[..., None], positions, nan))`` without
        that trial-sized array (issue 15: memory)."""
        for g, v in zip(self.gaps, self.values):
            src = positions[g.first: g.stop, g.marker]
            np.copyto(v, src, where=mask[g.first: g.stop, g.marker, None] & ~np.isnan(src))
