"""Per-gap choice of fill method by self-validation (issue 10, item 3).

For every gap, each candidate method (by registry name) is tried where the answer is known:
the gap's pattern -- its marker over the gap's length, with the other markers that are missing
alongside it -- is punched into stretches of the same trial where that marker is observed
(``rounds`` seeded positions per gap).  The gap then goes to the candidate with the lowest mean
validated error (mm, mean 3-D distance over the punched frames), and that error calibrates the
gap's estimated error (:attr:`markerfill.methods.Filled.confidence`).

Cost: the patterns of many gaps are packed into one punched copy of the trial at disjoint rows,
so each candidate runs once per packed copy (a handful per round), not once per gap; then once
more on the real gaps it won.  docs/selection.md gives the measured times.  Rows are 0-based
frames, positions mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .gaps import Gap
from .trial import Trial

__all__ = ["Choice", "Validation", "punch_patterns", "validate_candidates", "trial_prior", "choose", "MARGIN"]

#: frames left observed between two punched patterns in one copy (and around each): interpolators
#: and edge ramps read the marker's samples next to a gap
MARGIN = 3
#: a pattern goes to a random stretch among the fraction of possible ones with the fewest
#: other samples missing
CALM_QUANTILE = 0.25
#: a truncated pattern (``punch_patterns(truncate_to=...)``) is never shorter than this (frames)
MIN_VALIDATION = 5


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D boolean array."""
    if not flags.any():
        return 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return int((edges[1::2] - edges[::2]).max())


@dataclass
class Choice:
    """The outcome for one gap: the winning candidate, its validated error (mm; None = the gap
    could not be validated: no observed stretch of its length), every candidate's error."""

    candidate: str
    error: float | None
    errors: dict[str, float] = field(default_factory=dict)
    trials: int = 0
    #: every eligible candidate, best first: where one leaves samples unfilled the next fills them
    ranking: list[str] = field(default_factory=list)
    #: why the candidate is not the ranking's first, if it is not ("pma's fill jumped")
    note: str | None = None

    def as_dict(self) -> dict:
        d: dict = {"candidate": self.candidate, "validations": self.trials, "ranking": list(self.ranking)}
        if self.note:
            d["note"] = self.note
        if self.error is not None:
            d["validated_error_mm"] = round(self.error, 2)
            d["candidates_mm"] = {k: (round(v, 2) if np.isfinite(v) else None) for k, v in self.errors.items()}
        return d


@dataclass
class Validation:
    """Punched copies of a trial: ``copies[i]`` is the trial with the patterns of ``gaps[i]``
    punched (each a :class:`Gap` at its new rows), ``source[i][k]`` the real gap it stands for."""

    copies: list[Trial]
    gaps: list[list[Gap]]
    source: list[list[Gap]]
    #: rows (start, stop) of each copy that the candidates see: a copy holding a gap at the
    #: trial's start or end is cut so that its pattern touches the copy's start or end too
    crops: list[tuple[int, int]] = field(default_factory=list)


def _window_all(flags: np.ndarray, length: int) -> np.ndarray:
    """(n - length + 1,) True where ``flags[s: s + length]`` is all True (cumulative sums)."""
    c = np.concatenate([[0], np.cumsum(flags, dtype=np.int64)])
    return (c[length:] - c[:-length]) == length


def punch_patterns(trial_mm: Trial, gaps: Sequence[Gap], candidates_ok: Sequence[bool], rounds: int,
                   seed: int, max_copies: int | None = None, *, cut_edges: bool = False,
                   truncate_to: float = 1.0) -> Validation:
    """Place each gap's pattern ``rounds`` times at random observed stretches of its marker.

    Longest gaps first (they weigh most in the error), then the shorter ones in the room left;
    at most ``max_copies`` punched copies per round (None: as many as the patterns need; gaps at
    the trial's edge, each in a copy of its own, open at most half of them), so a gap that finds
    no room is not validated that round.
    A pattern is the gap's marker over ``length`` frames plus the markers missing alongside it
    (frame by frame); it goes where the marker is observed over the stretch and the frame either
    side, away from the gap itself and from the other patterns of the same copy (:data:`MARGIN`).
    ``truncate_to`` < 1: a gap longer than its marker's longest such stretch is placed truncated,
    down to that fraction of its length (and :data:`MIN_VALIDATION` frames); ``cut_edges``: a gap
    at the trial's start or end goes into a copy of its own, cut so that the pattern touches the
    copy's start or end too.  Both are off by default: on scenario T they made the choice worse
    (docs/selection.md).  Seeded: same input, same copies.
    """
    pos = trial_mm.positions
    n = pos.shape[0]
    miss = np.isnan(pos).any(axis=2)
    rng = np.random.default_rng(seed)
    # missing samples per window start, to prefer stretches where little else is missing: the
    # punched pattern adds to what is missing there, and a stretch far worse off than the gap
    # itself would favour the candidates that ignore the other markers (interpolation)
    row_missing = np.concatenate([[0], np.cumsum(miss.sum(axis=1), dtype=np.int64)])
    copies: list[Trial] = []
    placed: list[list[Gap]] = []
    source: list[list[Gap]] = []
    free: list[np.ndarray] = []
    crops: list[list[int]] = []
    for _ in range(rounds):
        first_copy = len(copies)
        order = rng.permutation(len(gaps))
        # (edge gaps first when cut: each opens a copy of its own), then longest first
        order = sorted(order, key=lambda i: (cut_edges and not gaps[i].touches_edge(n), -gaps[i].length))
        for gi in order:
            g = gaps[gi]
            if not candidates_ok[gi]:
                continue
            ok = ~miss[:, g.marker].copy()
            lo, hi = max(g.first - MARGIN, 0), min(g.stop + MARGIN, n)
            ok[lo:hi] = False  # never on (or next to) the gap itself
            length = min(g.length, _longest_run(ok) - 2 * MARGIN)
            if length < max(MIN_VALIDATION, int(np.ceil(truncate_to * g.length))):
                continue
            span = length + 2 * MARGIN
            base = _window_all(ok, span)
            edge = cut_edges and g.touches_edge(n)
            last = len(copies) + 1 if max_copies is None else min(len(copies) + 1, first_copy + max_copies)
            if edge and max_copies is not None:  # edge gaps open at most half the round's copies
                last = min(last, first_copy + max(1, max_copies // 2))
            for c in range(len(copies) if edge else first_copy, last):
                if c == len(copies):
                    copies.append(trial_mm.copy())
                    placed.append([])
                    source.append([])
                    free.append(np.ones(n, bool))
                    crops.append([0, n])
                starts = np.flatnonzero(base & _window_all(free[c], span))
                if starts.size:
                    break
            else:  # no room left in this round's copies
                continue
            busy = row_missing[starts + MARGIN + length] - row_missing[starts + MARGIN]
            calm = starts[busy <= np.quantile(busy, CALM_QUANTILE)]
            s = int(rng.choice(calm)) + MARGIN  # first punched row
            # (length, markers), the gap's marker among them; a truncated pattern keeps the end
            # of the gap next to its observed side (the start for a gap at the trial's start)
            pattern = miss[g.stop - length: g.stop] if g.first == 0 else miss[g.first: g.first + length]
            block = copies[c].positions[s: s + length]
            block[pattern] = np.nan
            free[c][s - MARGIN: s + length + MARGIN] = False
            if edge and g.first == 0:
                crops[c][0] = s
                free[c][:s] = False
            elif edge:
                crops[c][1] = s + length
                free[c][s + length:] = False
            placed[c].append(Gap(g.marker, s, s + length - 1, g.label))
            source[c].append(g)
    return Validation(copies, placed, source, [(a, b) for a, b in crops])


def validate_candidates(trial_mm: Trial, gaps: Sequence[Gap], candidates: dict, training=(), *,
                        rounds: int = 3, seed: int = 0, eligible=None,
                        max_copies: int | None = None) -> dict[Gap, dict[str, list[float]]]:
    """Validated errors: per real gap, per candidate name, the mean 3-D error (mm) of each
    validation (inf where it left a punched sample unfilled: such a candidate ranks last for the
    gap, and fills only what the ones before it leave, :class:`Choice`).

    ``candidates`` maps names to method instances; ``eligible(name, gap)`` (optional) says
    whether a candidate may fill a gap (e.g. interpolation for short gaps only).
    """
    names = list(candidates)
    val = punch_patterns(trial_mm, gaps, [True] * len(gaps), rounds, seed, max_copies)
    truth = trial_mm.positions
    out: dict[Gap, dict[str, list[float]]] = {g: {k: [] for k in names} for g in gaps}
    for copy, punched, real, (lo, hi) in zip(val.copies, val.gaps, val.source, val.crops):
        if (lo, hi) != (0, copy.n_frames):
            copy = copy.select_frames(lo, hi)
            punched = [Gap(p.marker, p.first - lo, p.last - lo, p.label) for p in punched]
        for name in names:
            todo = [i for i, g in enumerate(real) if eligible is None or eligible(name, g)]
            if not todo:
                continue
            try:
                got = candidates[name].fill(copy, [punched[i] for i in todo], training).positions
            except Exception:  # noqa: BLE001 - a candidate that fails validation is not chosen
                got = None
            for i in todo:
                p = punched[i]
                if got is None:
                    out[real[i]][name].append(np.inf)
                    continue
                d = np.linalg.norm(got[p.first: p.stop, p.marker] - truth[lo + p.first: lo + p.stop, p.marker], axis=1)
                out[real[i]][name].append(float(d.mean()) if np.isfinite(d).all() else np.inf)
    return out


#: weight (in validations) of the trial-wide prior when a gap's own validations are combined with it
PRIOR_WEIGHT = 2.0
#: gaps whose lengths are within this factor of each other share a prior ...
PRIOR_LENGTH_RATIO = 2.0
#: ... or, where fewer are that close, this many gaps nearest in length
PRIOR_NEAREST = 3


def trial_prior(errors: dict[Gap, dict[str, list[float]]], order: Sequence[str],
                length: int | None = None) -> dict[str, float]:
    """Per candidate, the mean over the trial's validated gaps of log(mean validated error, mm):
    a scale-free trial-wide skill ({} if nothing was validated).

    Candidates that could not fill most validations (the rigid fill without three observed
    neighbours) are left out of the prior; the others are compared on the gaps all of them
    filled.  With ``length`` (frames), only gaps within a factor :data:`PRIOR_LENGTH_RATIO` of it
    count, or the :data:`PRIOR_NEAREST` nearest in length where fewer are that close
    (interpolation wins short gaps and loses long ones)."""
    names = list(order)
    table = np.array([[np.mean(per[k]) if per.get(k) else np.nan for k in names] for per in errors.values()])
    if not table.size:
        return {}
    seen = np.isfinite(table).any(axis=1) | np.isinf(table).any(axis=1)  # gaps with validations
    table, lengths = table[seen], np.array([g.length for g in errors], float)[seen]
    if not table.size:
        return {}
    ok = np.isfinite(table) & (table > 0)
    keep = ok.mean(axis=0) >= 0.5
    rows = ok[:, keep].all(axis=1)
    if not keep.any() or not rows.any():
        return {}
    logs, lengths = np.log(table[rows][:, keep]), lengths[rows]
    if length is not None:
        dist = np.abs(np.log(lengths / length))
        near = dist <= np.log(PRIOR_LENGTH_RATIO)
        if near.sum() < PRIOR_NEAREST:
            near = dist <= np.sort(dist)[min(PRIOR_NEAREST, dist.size) - 1]
        logs = logs[near]
    return dict(zip([k for k, kept in zip(names, keep) if kept], map(float, logs.mean(axis=0))))


def choose(errors: dict[str, list[float]], order: Sequence[str], eligible_names: Sequence[str],
           prior: dict[str, float] | None = None, prior_weight: float = PRIOR_WEIGHT) -> Choice:
    """The eligible candidate with the lowest score: the mean log validated error of the gap's own
    validations, shrunk towards the trial-wide ``prior`` (:func:`trial_prior`) with the weight of
    ``prior_weight`` validations (a few validations per gap are noisy).  A candidate that left a
    validation unfilled is out.  The gap's validated error is the winner's own mean (mm); a gap
    without validations gets the prior's best, unvalidated (ties: the earlier in ``order``)."""
    prior = prior or {}
    means = {k: float(np.mean(errors[k])) for k in eligible_names if errors.get(k)}
    trials = max((len(errors.get(k, [])) for k in eligible_names), default=0)
    score = {}
    for k in eligible_names:
        v = errors.get(k) or []
        if v and not np.all(np.isfinite(v)):
            continue
        own = [float(np.log(max(x, 1e-6))) for x in v]
        w = prior_weight if k in prior else 0.0
        if not own and not w:
            continue
        score[k] = (sum(own) + w * prior.get(k, 0.0)) / (len(own) + w)
    ranked = sorted(score, key=lambda k: (score[k], order.index(k)))
    ranked += [k for k in eligible_names if k not in ranked]
    if not score:
        return Choice(ranked[0], None, means, trials, ranked)
    best = ranked[0]
    err = means.get(best)
    return Choice(best, err if err is not None and np.isfinite(err) else None, means, trials, ranked)
