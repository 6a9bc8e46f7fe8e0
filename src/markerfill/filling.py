"""``markerfill.fill``: choose the gaps, run a method, write its values into a copy.

The only place where filled values enter a trial.  Observed samples are never written: the
result is a copy of the input with values assigned at missing samples only, converted back from
millimetres to the trial's unit.
"""

from __future__ import annotations

import time
from pathlib import Path
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence, overload

import numpy as np

from .acceptance import ERROR_BOUND_MM, Piece, accept
from .gaps import Gap, find_gaps, gap_mask
from .methods.base import EDGE_POLICIES, FillMethod, get_method
from .trial import Trial, copy_samples, finite_mask, missing_mask, strip_prefix

__all__ = ["fill", "FillReport", "align_training", "AlignedTraining", "default_method", "DEFAULT"]

#: the method name that stands for :func:`default_method`'s choice on each trial
DEFAULT = "default"
#: :func:`default_method`: a trial with at least this share of its samples missing is heavily gapped
HEAVY_MISSING = 0.25
#: ... and short when it has at most this many samples (frames x markers): self-validation there
#: costs a few seconds (scenario T's trials: 0.3-7 s per trial on 13-86 markers, 89-333 frames)
SHORT_SAMPLES = 50_000


def default_method(trial: Trial) -> str:
    """The method :data:`DEFAULT` stands for on ``trial``: ``auto`` (each gap by the candidate
    that validates best on the trial itself) on a short, heavily gapped trial: at least
    :data:`HEAVY_MISSING` of the samples of the markers it observes at all missing, and at most
    :data:`SHORT_SAMPLES` frames x markers.  There lwpca has few frames to learn from and its
    estimate says little (TYPE-2.C3D, scenario T: lwpca 159 mm with estimates of 10-30 mm,
    ``auto`` 103 mm).  ``lwpca`` elsewhere: on the protocol's trials it is the most accurate
    method, and self-validation would cost 5-10x its fill (an 800-gap 10 000-frame session:
    68 s against 8 s).  ``pchip`` where lwpca is not registered."""
    from .methods import method_names  # (names only: nothing imported)

    names = method_names()
    if "lwpca" not in names:
        return "pchip"
    obs = ~missing_mask(trial.positions)[:, trial.fillable]
    seen = obs.any(axis=0)  # markers observed at all (never observed: only training data fills them)
    share = 1.0 - float(obs[:, seen].mean()) if seen.any() else 0.0
    if "auto" in names and share >= HEAVY_MISSING and obs.size <= SHORT_SAMPLES:
        return "auto"
    return "lwpca"


def default_note(name: str) -> str | None:
    """The report's note where :func:`default_method` chose ``auto`` (lwpca, the usual default, goes unsaid)."""
    if name != "auto":
        return None
    return (f"method: auto, the default for this trial (short, {100 * HEAVY_MISSING:.0f} % or more missing): "
            "each gap by the candidate that validates best on it")


@dataclass
class GapOutcome:
    gap: Gap
    status: str  # "filled", "partial", "left: <reason>"
    filled: int  # frames filled
    #: the method's estimated error over the gap's filled frames (mm, RMS and largest), if any
    expected_error: float | None = None
    expected_error_max: float | None = None
    #: the gap's checked pieces (:class:`markerfill.acceptance.Piece`: rows, model, why)
    pieces: list = field(default_factory=list)
    #: per post-processing constraint, how far it moved the fill: {"mean": mm, "max": mm}
    moved: dict = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)
    #: a selecting method's choice for the gap (``auto``: candidate, validated error), if any
    selection: dict | None = None

    @property
    def filled_by(self) -> str | None:
        """The models that filled the gap's pieces, in order of first use ("lwpca, rigid")."""
        names = list(dict.fromkeys(p.model for p in self.pieces if p.model))
        return ", ".join(names) or None

    def as_dict(self, first_frame: int) -> dict[str, object]:
        d = self.gap.as_dict(first_frame)
        d.update(status=self.status, filled_frames=self.filled, filled_by=self.filled_by)
        if self.expected_error is not None:
            d.update(expected_error_mm=round(self.expected_error, 2),
                     expected_error_max_mm=round(self.expected_error_max or self.expected_error, 2))
        if self.pieces:
            d["pieces"] = [p.as_dict(first_frame) for p in self.pieces]
        if self.moved:
            d["constraints_mm"] = {k: {s: round(v, 2) for s, v in m.items()} for k, m in self.moved.items()}
        if self.flags:
            d["flags"] = list(self.flags)
        if self.selection:
            d["selection"] = dict(self.selection)
        return d


@dataclass
class FillReport:
    """What a fill did, gap by gap."""

    method: str
    params: dict
    outcomes: list[GapOutcome] = field(default_factory=list)
    first_frame: int = 1
    seconds: float = 0.0
    confidence: np.ndarray | None = None  # (frames, markers) mm, NaN where not estimated
    notes: list[str] = field(default_factory=list)

    @property
    def n_gaps(self) -> int:
        return len(self.outcomes)

    @property
    def n_filled(self) -> int:
        return sum(o.status == "filled" for o in self.outcomes)

    @property
    def n_left(self) -> int:
        return sum(o.status.startswith("left") for o in self.outcomes)

    @property
    def frames_filled(self) -> int:
        return sum(o.filled for o in self.outcomes)

    def per_marker(self) -> dict[str, dict]:
        """Per marker label: gaps, filled gaps, frames filled and left, and, where the method
        estimates its error, ``expected_error_mm`` (RMS over the marker's estimated frames)."""
        out: dict[str, dict] = {}
        sq: dict[str, list[float]] = {}
        for o in self.outcomes:
            row = out.setdefault(o.gap.label, {"gaps": 0, "filled_gaps": 0, "filled_frames": 0, "left_frames": 0})
            row["gaps"] += 1
            row["filled_gaps"] += o.status == "filled"
            row["filled_frames"] += o.filled
            row["left_frames"] += o.gap.length - o.filled
            if o.expected_error is not None:
                acc = sq.setdefault(o.gap.label, [0.0, 0])
                acc[0] += o.expected_error ** 2 * o.filled
                acc[1] += o.filled
        for label, (total, count) in sq.items():
            if count:
                out[label]["expected_error_mm"] = round(float(np.sqrt(total / count)), 2)
        return out

    def as_dict(self) -> dict:
        return {
            "method": self.method,
            "params": {k: v for k, v in self.params.items() if _jsonable(v)},
            "gaps": self.n_gaps,
            "gaps_filled": self.n_filled,
            "gaps_left": self.n_left,
            "frames_filled": self.frames_filled,
            "seconds": round(self.seconds, 4),
            "per_marker": self.per_marker(),
            "details": [o.as_dict(self.first_frame) for o in self.outcomes],
            "notes": list(self.notes),
        }


def _jsonable(v: object) -> bool:
    return v is None or isinstance(v, (bool, int, float, str, list, tuple))


def align_training(trial: Trial, training: Iterable[Trial], notes: list[str] | None = None) -> list[Trial]:
    """Training trials in mm with the columns of ``trial``, matched by label.

    A marker matches the training column with the same label; failing that, the one with
    the same name once subject prefixes are set aside (``meinard:LFHD`` <- ``LFHD``), but
    only when that is unambiguous: one such column in the training trial, and one marker of
    that name in ``trial``.  What was matched by name, and what was ambiguous, is appended to
    ``notes`` (the FillReport's).  A marker that a training trial lacks becomes a NaN column;
    a training trial sharing no labelled marker with ``trial`` is an error.
    """
    out = []
    fillable = trial.fillable
    own_names = [n for n, ok in zip(trial.names, fillable) if ok]
    for tr in training:
        tr_mm = tr.in_mm()
        cols, by_name, ambiguous = _match_columns(trial, tr_mm, own_names)
        where = f" {tr.source}" if tr.source else ""
        if all(c < 0 for c in cols):
            raise ValueError(f"training trial{where} shares no marker label with the trial to fill")
        if notes is not None:
            name = Path(tr.source).name if tr.source else "a training trial"
            if by_name:
                shown = ", ".join(f"{a} <- {b}" for a, b in by_name[:6]) + (", ..." if len(by_name) > 6 else "")
                notes.append(f"training {name}: {len(by_name)} marker(s) matched by name, subject prefix set aside ({shown})")
            if ambiguous:
                notes.append(f"training {name}: not matched, the name is ambiguous: " + "; ".join(ambiguous))
        pos = np.full((tr_mm.n_frames, trial.n_markers, 3), np.nan)
        idx = [i for i, c in enumerate(cols) if c >= 0]
        pos[:, idx] = tr_mm.positions[:, [cols[i] for i in idx]]
        out.append(Trial(pos, list(trial.labels), tr_mm.rate, "mm", tr_mm.first_frame, source=tr.source))
    return out


def _match_columns(trial: Trial, tr: Trial, own_names: list[str]):
    """Column of ``tr`` for each marker of ``trial`` (-1: none), the (label, training label)
    pairs matched by name only, and a line per ambiguous name."""
    exact = {x: i for i, (x, ok) in enumerate(zip(tr.labels, tr.fillable)) if ok}
    by_name_cols: dict[str, list[int]] = {}
    for i, (n, ok) in enumerate(zip(tr.names, tr.fillable)):
        if ok:
            by_name_cols.setdefault(n, []).append(i)
    own_count: dict[str, int] = {}
    for n in own_names:
        own_count[n] = own_count.get(n, 0) + 1
    used = {exact[x] for x in trial.labels if x in exact}
    cols, by_name, ambiguous = [], [], []
    for label, name, ok in zip(trial.labels, trial.names, trial.fillable):
        if not ok:
            cols.append(-1)
        elif label in exact:
            cols.append(exact[label])
        else:
            cand = [i for i in by_name_cols.get(name, []) if i not in used]
            if len(cand) == 1 and own_count.get(name, 0) == 1:
                cols.append(cand[0])
                by_name.append((label, tr.labels[cand[0]]))
            else:
                cols.append(-1)
                if cand:
                    mine = [x for x, n in zip(trial.labels, trial.names) if n == name]
                    ambiguous.append(f"{', '.join(mine)} vs {', '.join(tr.labels[i] for i in cand)}")
    return cols, by_name, ambiguous


def _select_markers(trial: Trial, markers: Sequence[str] | str | None) -> np.ndarray:
    chosen = np.zeros(trial.n_markers, dtype=bool)
    if markers is None:
        return trial.fillable.copy()
    if isinstance(markers, str):
        markers = [markers]
    for label in markers:
        try:
            chosen[trial.index(label)] = True
        except KeyError as exc:
            if "ambiguous" in str(exc):
                raise ValueError(str(exc.args[0])) from None
            raise ValueError(f"no marker labelled {label!r} to fill (have: {', '.join(trial.names)})") from None
    return chosen & trial.fillable


class AlignedTraining(list):
    """Training trials already aligned (mm) to the columns of trials labelled ``labels``:
    :func:`fill` uses them as they are for such a trial instead of aligning again."""

    def __init__(self, trials: Iterable[Trial], labels: Sequence[str]):
        super().__init__(trials)
        self.labels = tuple(labels)


@overload
def fill(trial: Trial, method: str | FillMethod = ..., train: Sequence[Any] = ..., *, max_gap: int | None = ...,
         edge: str | None = ..., markers: Sequence[str] | str | None = ...,
         constraints: Sequence[str] | str = ..., checks: bool = ..., **options: Any) -> tuple[Trial, FillReport]: ...
@overload
def fill(trial: np.ndarray, method: str | FillMethod = ..., train: Sequence[Any] = ..., *, max_gap: int | None = ...,
         edge: str | None = ..., markers: Sequence[str] | str | None = ...,
         constraints: Sequence[str] | str = ..., checks: bool = ..., **options: Any) -> tuple[np.ndarray, FillReport]: ...
@overload
def fill(trial: Any, method: str | FillMethod = ..., train: Sequence[Any] = ..., *, max_gap: int | None = ...,
         edge: str | None = ..., markers: Sequence[str] | str | None = ...,
         constraints: Sequence[str] | str = ..., checks: bool = ..., **options: Any) -> tuple[Any, FillReport]: ...
def fill(
    trial: Any,
    method: str | FillMethod = DEFAULT,
    train: Sequence[Any] = (),
    *,
    max_gap: int | None = None,
    edge: str | None = None,
    markers: Sequence[str] | str | None = None,
    constraints: Sequence[str] | str = (),
    checks: bool = True,
    **options: Any,
) -> tuple[Any, FillReport]:
    """Fill the gaps of ``trial`` and return ``(filled_trial, report)``; ``trial`` is unchanged.

    ``trial`` (and each training trial) may also be a (frames, markers, 3) array, a Kinetics
    Toolkit TimeSeries, a pyomeca/xarray DataArray or a pandas DataFrame
    (:mod:`markerfill.interop`); the filled result comes back as the same type.  An array is in
    mm unless ``unit=`` says otherwise; its markers are matched by column.

    Parameters
    ----------
    trial : Trial, ndarray, TimeSeries, DataArray or DataFrame
        The trial to fill.
    method : str or FillMethod
        Name of a registered method (``markerfill methods``) or a method instance; ``"default"``:
        lwpca, or ``auto`` on a short, heavily gapped trial (:func:`default_method`); lwpca when
        ``options`` are given.
    train : sequence of trials
        Other trials used as training data by methods that learn (matched by label).
    max_gap : int, optional
        Longest gap to fill, in frames; longer gaps stay missing.  None = no limit.
    edge : str, optional
        Policy for gaps touching the first or last frame: "leave", "hold" or "extrapolate"
        (see :data:`markerfill.methods.EDGE_POLICIES`); None = the method's default.
    markers : str or list of str, optional
        Labels of the markers to fill; None = every labelled marker.
    constraints : str or sequence of str
        Post-processing of the method's fill, by name (a sequence or a comma list):
        "continuity" (a linear ramp removing the jumps at both gap edges) and "segments" (onto
        the shell of the observed distances to the rigid neighbours); docs/plausibility.md.
    checks : bool
        Plausibility checks on every fill before it is written, with fallbacks for the pieces
        that fail (docs/plausibility.md); False keeps only the hard guard (finite, in range).
    **options
        Parameters of the method (unknown names are an error); ``unit=`` for an array.
    """
    train = train if isinstance(train, (list, tuple)) else list(train)  # a generator is read once
    if not isinstance(trial, Trial) or any(not isinstance(t, Trial) for t in train):
        from . import interop

        unit = options.pop("unit", None) if isinstance(trial, np.ndarray) else None
        own = interop.to_trial(trial, unit=unit, labels=interop.array_labels(trial, train))
        done, rep = fill(own, method, [interop.to_trial(t, unit=unit) for t in train], max_gap=max_gap,
                         edge=edge, markers=markers, constraints=constraints, checks=checks, **options)
        return interop.like(done, trial), rep
    chose = None
    if isinstance(method, str) and method == DEFAULT:  # (with options: lwpca's, as before)
        method = default_method(trial) if not options else "lwpca"
        chose = default_note(method)
    if isinstance(method, FillMethod):
        if options:
            raise ValueError("give method options either in the method instance or as keywords, not both")
        meth = method
        meth.validate()
    else:
        meth = get_method(method, **options)
    edge = meth.default_edge if edge is None else edge
    if edge not in EDGE_POLICIES:
        raise ValueError(f"edge must be one of {', '.join(EDGE_POLICIES)}, got {edge!r}")
    if max_gap is not None and (isinstance(max_gap, bool) or not isinstance(max_gap, (int, np.integer)) or max_gap < 1):
        raise ValueError(f"max_gap must be a whole number of frames >= 1, got {max_gap!r}")

    if isinstance(constraints, str):
        constraints = [c.strip() for c in constraints.split(",") if c.strip()]
    constraints = tuple(constraints)
    report = FillReport(meth.name, meth.get_params(), first_frame=trial.first_frame)
    if chose is not None:
        report.notes.append(chose)
    found = find_gaps(trial)
    gaps, missing_throughout = found.gaps, found.missing_throughout
    del found  # (its (frames, markers) mask is not read here: freed before the fill, memory)
    chosen = _select_markers(trial, markers)
    n = trial.n_frames

    to_method: list[Gap] = []
    to_hold: list[Gap] = []
    reasons: dict[Gap, str] = {}
    for g in gaps:
        if not chosen[g.marker]:
            reasons[g] = "left: marker not selected"
        elif max_gap is not None and g.length > max_gap:
            reasons[g] = f"left: longer than max_gap ({max_gap} frames)"
        elif g.length == n:
            to_method.append(g)  # missing throughout: only training data can fill it
        elif g.touches_edge(n) and edge == "leave":
            reasons[g] = "left: touches the trial's start or end (edge='leave')"
        elif g.touches_edge(n) and edge == "hold":
            to_hold.append(g)
        else:
            to_method.append(g)

    if train and not meth.uses_training:
        msg = f"method {meth.name!r} does not use training data: the training trials were ignored"
        warnings.warn(msg, stacklevel=2)
        report.notes.append(msg)
    if isinstance(train, AlignedTraining) and train.labels == tuple(trial.labels):
        training = list(train)  # aligned once for many trials (markerfill.MarkerFiller)
    else:
        training = align_training(trial, train, report.notes) if (train and meth.uses_training) else []

    values = None
    confidence = None
    choices: dict = {}
    t0 = time.perf_counter()
    if to_method:
        # in mm without a copy when the trial is in mm already (read-only: no method writes it)
        trial_mm = trial.mm_view()
        result = meth.fill(trial_mm, to_method, training)
        if result.positions.shape != trial.positions.shape:
            raise RuntimeError(f"method {meth.name!r} returned positions of shape {result.positions.shape}")
        # the one acceptance step: constraints, plausibility checks, fallbacks (docs/plausibility.md)
        choices = result.choices or {}
        accepted = accept(trial_mm, result.positions, to_method, meth, training, checks=checks,
                          constraints=constraints, confidence=result.confidence, copy=False,
                          labels={g: c.candidate for g, c in choices.items()})
        values = accepted.values if trial.unit == "mm" else accepted.values / trial.mm_per_unit
        confidence = accepted.confidence
        for g, pieces in accepted.pieces.items():  # a selecting method: the candidate that won
            if g in choices:
                for p in pieces:
                    p.model = choices[g].candidate if p.model == meth.name else p.model
        if result.info:
            report.notes.extend(f"{k}: {v}" for k, v in result.info.items())
    report.seconds = time.perf_counter() - t0
    if values is None:
        values = np.full(trial.positions.shape, np.nan)
    held = set(to_hold)
    for g in to_hold:
        src = g.held_row()
        values[g.first : g.stop, g.marker] = trial.positions[src, g.marker]

    # write the gap samples only; observed samples are never assigned.  The output's positions
    # are ``values`` itself (accept's array, the method's work done) with every other sample
    # copied in from the trial, bit for bit: no third trial-sized array (issue 15: memory)
    target = gap_mask(to_method + to_hold, trial.positions.shape[:2])
    target &= finite_mask(values)
    if (values.dtype == trial.positions.dtype and values.shape == trial.positions.shape
            and values.flags.writeable and not np.may_share_memory(values, trial.positions)):
        copy_samples(values, trial.positions, ~target)
        out = trial._copy_with(positions=values)
    else:
        out = trial.copy()
        copy_samples(out.positions, values, target)  # (no copy of the written values: memory)
    if out.residuals is not None:
        out.residuals[target] = 0.0  # the C3D convention for interpolated samples
    if confidence is not None:  # accept's own array (copy=False): masked in place
        np.copyto(confidence, np.nan, where=~target)
        report.confidence = confidence

    for g in gaps:
        if g in reasons:
            report.outcomes.append(GapOutcome(g, reasons[g], 0))
            continue
        k = int(target[g.first : g.stop, g.marker].sum())
        pieces = accepted.pieces.get(g, []) if to_method else []
        if g in held:
            pieces = [Piece(g.first, g.last, "hold")]
        why = next((p.reason for p in pieces if p.model is None and p.reason), None)
        if k == g.length:
            status = "filled"
        elif k:
            status = "partial"
        elif g.length == n and (why is None or why == "the method could not fill it"):
            status = "left: missing throughout and no training trial has it"
        else:
            status = f"left: {why or 'the method could not fill it'}"
        outcome = GapOutcome(g, status, k, pieces=pieces, moved=accepted.moved.get(g, {}) if to_method else {},
                             selection=choices[g].as_dict() if g in choices else None)
        if report.confidence is not None and k:
            est = report.confidence[g.first: g.stop, g.marker]
            est = est[np.isfinite(est)]
            if est.size:
                outcome.expected_error = float(np.sqrt(np.mean(est ** 2)))
                outcome.expected_error_max = float(est.max())
                if outcome.expected_error_max > ERROR_BOUND_MM:
                    outcome.flags.append(f"estimated error up to {outcome.expected_error_max:.0f} mm "
                                         f"(above the {ERROR_BOUND_MM:.0f} mm bound)")
        report.outcomes.append(outcome)
    for label in missing_throughout:
        if not target[:, trial.index(label)].any():
            report.notes.append(f"marker {strip_prefix(label)} is missing throughout: left missing")
    return out, report
