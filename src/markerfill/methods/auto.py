"""``auto``: each gap filled by the candidate method that validates best on that trial.

See :mod:`markerfill.selection` and docs/selection.md.  The candidates are registered methods
by name; each gap's pattern is punched into observed stretches of the same trial, every
candidate fills it, and the gap goes to the one with the lowest validated error (mm), which
also becomes the gap's estimated error.  The acceptance step (:mod:`markerfill.acceptance`)
checks the chosen fills as it checks any model-based fill.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..constraints import STEP_FACTOR, jump_steps
from ..gaps import Gap
from ..selection import PRIOR_WEIGHT, Choice, choose, trial_prior, validate_candidates
from ..trial import Trial
from .base import FillMethod, Filled, Interval, get_method, method_class, register

#: the candidates tried by default, in order of preference on ties
CANDIDATES = ("lwpca", "rigid", "pma", "pchip")
#: candidates that interpolate the marker's own samples: tried on gaps up to ``interp_max_s``
INTERPOLATORS = ("linear", "pchip", "spline")


def _candidates_ok(value) -> bool:
    try:
        names = tuple(value)
        return bool(names) and all(isinstance(n, str) and n != "auto" for n in names) and \
            all(method_class(n) is not None for n in names)
    except (TypeError, ValueError):
        return False


@register
class Auto(FillMethod):
    """Per-gap choice among ``candidates`` by self-validation on the trial's own data."""

    name = "auto"
    summary = "per gap, the candidate (lwpca, rigid, pma, pchip) with the lowest error validated on the trial itself"
    uses_training = True
    default_edge = "extrapolate"
    parameter_constraints = {
        "candidates": _candidates_ok,
        "rounds": Interval(int, 1, 20),
        "interp_max_s": Interval(float, 0.0, None, none_ok=True),
        "seed": Interval(int, 0, None),
        "max_copies": Interval(int, 1, None, none_ok=True),
        "prior_weight": Interval(float, 0.0, None),
    }

    def __init__(self, candidates: Sequence[str] = CANDIDATES, rounds: int = 3, interp_max_s: float | None = None,
                 seed: int = 0, max_copies: int | None = 8, prior_weight: float = PRIOR_WEIGHT):
        self.candidates = tuple(candidates) if not isinstance(candidates, str) else tuple(
            c.strip() for c in candidates.split(",") if c.strip())
        self.rounds = rounds
        self.interp_max_s = interp_max_s
        self.seed = seed
        self.max_copies = max_copies
        self.prior_weight = prior_weight
        self._last: dict[int, list[tuple[int, int, Choice]]] = {}

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        methods = {n: get_method(n) for n in self.candidates}
        order = list(self.candidates)
        longest = None if self.interp_max_s is None else max(1, int(round(self.interp_max_s * trial.rate)))

        n = trial.n_frames

        def eligible(name: str, g: Gap) -> bool:  # interpolators: between two observed sides only
            if name not in INTERPOLATORS:
                return True
            return not g.touches_edge(n) and (longest is None or g.length <= longest)

        gaps = list(gaps)
        errors = validate_candidates(trial, gaps, methods, training, rounds=self.rounds, seed=self.seed,
                                     eligible=eligible, max_copies=self.max_copies)
        chosen = {}
        for g in gaps:
            names = [k for k in order if eligible(k, g)] or order
            chosen[g] = choose(errors[g], order, names, trial_prior(errors, order, g.length), self.prior_weight)
        return self._fill_chosen(trial, gaps, chosen, methods, training)

    def refill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        """The acceptance step's "fewer predictors" re-run: each piece by the candidate its gap
        won in the last :meth:`fill` (no new validation), else as :meth:`fill` would."""
        chosen = {}
        for g in gaps:
            hit = next((c for a, b, c in self._last.get(g.marker, []) if a <= g.first and g.last <= b), None)
            if hit is None:
                return self.fill(trial, gaps, training)
            chosen[g] = hit
        methods = {n: get_method(n) for c in chosen.values() for n in c.ranking}
        return self._fill_chosen(trial, list(gaps), chosen, methods, training, remember=False)

    @staticmethod
    def _confidence(conf: np.ndarray, g: Gap, err: float | None, own: np.ndarray | None) -> None:
        """The gap's estimated error (mm) into ``conf``: the winner's own per-sample profile
        scaled so that its RMS is the validated error, or the validated error alone."""
        rows = slice(g.first, g.stop)
        own = None if own is None else own[rows, g.marker]
        if err is None:
            if own is not None:
                conf[rows, g.marker] = own
            return
        rms = np.sqrt(np.nanmean(own ** 2)) if own is not None and np.isfinite(own).any() else np.nan
        conf[rows, g.marker] = own * (err / rms) if np.isfinite(rms) and rms > 0 else err

    def _fill_chosen(self, trial, gaps, chosen, methods, training, remember: bool = True) -> Filled:
        out = Filled.empty(trial)
        conf = np.full(trial.positions.shape[:2], np.nan)
        todo = list(gaps)
        for level in range(max((len(chosen[g].ranking) for g in gaps), default=0)):
            # each gap by its best candidate; samples it leaves go to the next in its ranking
            for name in list(methods):
                mine = [g for g in todo if len(chosen[g].ranking) > level and chosen[g].ranking[level] == name]
                if not mine:
                    continue
                got = methods[name].fill(trial, mine, training if methods[name].uses_training else ())
                for g in mine:
                    rows = slice(g.first, g.stop)
                    new = np.isnan(out.positions[rows, g.marker]).any(axis=1) & \
                        ~np.isnan(got.positions[rows, g.marker]).any(axis=1)
                    out.positions[rows, g.marker][new] = got.positions[rows, g.marker][new]
                    if level == 0:
                        self._confidence(conf, g, chosen[g].error, got.confidence)
            todo = [g for g in todo if np.isnan(out.positions[g.first: g.stop, g.marker]).any()]
            if not todo:
                break
        if remember:  # (the fewer-predictors re-run keeps the candidates its gaps won)
            self._avoid_jumps(trial, gaps, chosen, methods, training, out, conf)
        out.confidence = conf
        out.info = {"selection": _summary(chosen)}
        out.choices = chosen
        if remember:
            self._last = {}
            for g, c in chosen.items():
                self._last.setdefault(g.marker, []).append((g.first, g.last, c))
        return out

    @staticmethod
    def _avoid_jumps(trial, gaps, chosen, methods, training, out: Filled, conf: np.ndarray) -> None:
        """A gap whose chosen fill jumps (a step touching it above :data:`STEP_FACTOR` x its
        marker's largest observed step: the protocol's rule, :func:`gap_jumps`) goes to the next
        candidate of its ranking whose fill of it is complete and does not jump, where one does.
        PMA's frame-by-frame model average steps 100-230 mm inside fills where the marker moves
        20-30 mm per frame (TYPE-2.C3D, pc_real.c3d, scenario T); its validated error, a mean,
        hardly sees a few such frames."""
        limit = STEP_FACTOR * jump_steps(trial.positions)
        todo = {g: list(chosen[g].ranking[1:]) for g in gaps
                if len(chosen[g].ranking) > 1 and gap_jumps(trial.positions, out.positions, g, limit[g.marker])}
        while todo:
            name = next(iter(todo.values()))[0]
            mine = [g for g, rest in todo.items() if rest[0] == name]
            got = methods[name].fill(trial, mine, training if methods[name].uses_training else ())
            for g in mine:
                rows = slice(g.first, g.stop)
                vals = got.positions[rows, g.marker]
                if not np.isnan(vals).any() and not gap_jumps(trial.positions, got.positions, g, limit[g.marker]):
                    out.positions[rows, g.marker] = vals
                    c = chosen[g]
                    err = c.errors.get(name)
                    chosen[g] = Choice(name, err if err is not None and np.isfinite(err) else None, c.errors, c.trials,
                                       c.ranking, note=f"{c.candidate}'s fill jumped")
                    Auto._confidence(conf, g, chosen[g].error, got.confidence)
                    del todo[g]
                else:
                    todo[g].pop(0)
                    if not todo[g]:
                        del todo[g]


def gap_jumps(observed: np.ndarray, values: np.ndarray, g: Gap, limit: float) -> int:
    """Steps (frame to frame, into, inside and out of gap ``g``) of its fill in ``values``
    (observed samples from ``observed`` at its edges, both mm) longer than ``limit`` mm."""
    lo, hi = max(g.first - 1, 0), min(g.stop + 1, observed.shape[0])
    track = np.array(values[lo:hi, g.marker], dtype=float)
    track[: g.first - lo] = observed[lo: g.first, g.marker]
    track[g.stop - lo:] = observed[g.stop: hi, g.marker]
    with np.errstate(invalid="ignore"):
        return int((np.linalg.norm(np.diff(track, axis=0), axis=1) > limit).sum())


def _summary(chosen: dict) -> str:
    counts: dict[str, int] = {}
    for c in chosen.values():
        counts[c.candidate] = counts.get(c.candidate, 0) + 1
    unvalidated = sum(c.error is None for c in chosen.values())
    text = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    return f"gaps by candidate: {text}" + (f"; {unvalidated} not validated (no room in the punched copies, or its marker is never observed that long)"
                                           if unvalidated else "")
