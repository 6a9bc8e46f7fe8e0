"""Per-gap choice by self-validation (markerfill.selection, method ``auto``): it picks the
candidate that is known to be best, says so per gap, is deterministic, and punches patterns
only where the answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from markerfill import Trial, fill
from markerfill.gaps import find_gaps
from markerfill.synthetic import make_trial
from markerfill.selection import choose, punch_patterns, trial_prior

RATE = 100.0


def _rotation(angle: np.ndarray, axis: int) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    r = np.zeros(angle.shape + (3, 3))
    i, j = [k for k in range(3) if k != axis]
    r[..., axis, axis] = 1.0
    r[..., i, i], r[..., i, j], r[..., j, i], r[..., j, j] = c, -s, s, c
    return r


def _rigid_body(n_frames: int = 600, seed: int = 0) -> np.ndarray:
    """(frames, 5, 3) mm: five markers fixed on a body that turns back and forth fast (2.5 Hz,
    +-60 deg) while it drifts: what a rigid fill gets right and interpolation does not."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / RATE
    local = rng.normal(0, 80.0, size=(5, 3))
    rot = _rotation(np.deg2rad(60) * np.sin(2 * np.pi * 2.5 * t), 2) @ _rotation(
        np.deg2rad(30) * np.sin(2 * np.pi * 1.3 * t + 1.0), 0)
    centre = np.stack([300 * np.sin(0.4 * t), 200 * np.cos(0.3 * t), 900 + 50 * t], axis=1)
    return np.einsum("fij,mj->fmi", rot, local) + centre[:, None, :]


def _trial(pos: np.ndarray) -> Trial:
    return Trial(pos, [f"M{i}" for i in range(pos.shape[1])], RATE, "mm")


def _with_gap(pos: np.ndarray, marker: int, first: int, length: int) -> np.ndarray:
    gappy = pos.copy()
    gappy[first: first + length, marker] = np.nan
    return gappy


def test_rigid_body_gap_goes_to_a_model_not_interpolation():
    pos = _rigid_body()
    gappy = _trial(_with_gap(pos, 2, 300, 60))
    _, rep = fill(gappy, "auto", candidates=("lwpca", "rigid", "pchip"))
    (o,) = [o for o in rep.outcomes if o.gap.length == 60]
    assert o.selection["candidate"] in ("rigid", "lwpca")
    errs = o.selection["candidates_mm"]
    assert errs["pchip"] > 3 * min(errs["rigid"], errs["lwpca"])
    assert o.filled_by in ("rigid", "lwpca")


def test_lone_smooth_marker_goes_to_interpolation():
    rng = np.random.default_rng(1)
    n = 600
    body = _rigid_body(n, seed=2)
    t = np.arange(n) / RATE
    lone = np.stack([500 + 100 * np.sin(2 * np.pi * 0.5 * t), 100 * np.cos(2 * np.pi * 0.3 * t),
                     1000 + 20 * t], axis=1)
    noise = rng.normal(0, 0.2, size=(n, 3))
    pos = np.concatenate([body, (lone + noise)[:, None]], axis=1)
    gappy = _trial(_with_gap(pos, 5, 250, 10))
    _, rep = fill(gappy, "auto")
    (o,) = [o for o in rep.outcomes if o.gap.marker == 5]
    assert o.selection["candidate"] == "pchip"
    assert o.selection["validated_error_mm"] == min(v for v in o.selection["candidates_mm"].values() if v is not None)


def test_deterministic_and_reported():
    pos = _rigid_body(500, seed=3)
    gappy = _with_gap(_with_gap(pos, 1, 100, 40), 3, 300, 15)
    a, rep_a = fill(_trial(gappy), "auto", candidates=("lwpca", "rigid", "pchip"))
    b, rep_b = fill(_trial(gappy), "auto", candidates=("lwpca", "rigid", "pchip"))
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert [o.selection for o in rep_a.outcomes] == [o.selection for o in rep_b.outcomes]
    obs = ~np.isnan(gappy).any(axis=2)
    assert np.array_equal(a.positions[obs], gappy[obs])  # observed samples untouched
    for o in rep_a.outcomes:
        d = o.as_dict(1)
        assert d["selection"]["candidate"] == o.selection["candidate"]
        assert d["selection"]["validations"] == 3
        # the validated error calibrates the gap's estimated error
        assert o.expected_error == pytest.approx(o.selection["validated_error_mm"], rel=1e-6)


def test_patterns_punched_where_observed_away_from_the_gap():
    pos = _rigid_body(400, seed=4)
    gappy = _with_gap(_with_gap(pos, 0, 50, 30), 1, 60, 10)  # two gaps overlapping in time
    trial = _trial(gappy)
    gaps = list(find_gaps(trial))
    val = punch_patterns(trial, gaps, [True] * len(gaps), rounds=2, seed=7)
    assert sum(len(p) for p in val.gaps) == 2 * len(gaps)
    for copy, placed, real in zip(val.copies, val.gaps, val.source):
        rows = [set(range(p.first, p.stop)) for p in placed]
        assert all(not (a & b) for i, a in enumerate(rows) for b in rows[i + 1:])  # disjoint
        for p, g in zip(placed, real):
            assert p.length == g.length and p.marker == g.marker
            assert not np.isnan(gappy[p.first - 1: p.stop + 1, p.marker]).any()  # known there
            assert p.last < g.first or p.first > g.last
            # the same markers missing alongside: the pattern of the real gap
            assert np.array_equal(np.isnan(copy.positions[p.first: p.stop]).any(axis=2)
                                  >= np.isnan(gappy[g.first: g.stop]).any(axis=2), np.ones((g.length, 5), bool))
    again = punch_patterns(trial, gaps, [True] * len(gaps), rounds=2, seed=7)
    assert [[(p.first, p.marker) for p in c] for c in again.gaps] == [[(p.first, p.marker) for p in c] for c in val.gaps]


def test_choose_shrinks_to_prior_and_skips_unfilled(monkeypatch):
    from markerfill import selection

    monkeypatch.setattr(selection, "PRIOR_NEAREST", 1)
    order = ["a", "b"]
    c = choose({"a": [10.0, 10.0], "b": [9.0, np.inf]}, order, order)
    assert c.candidate == "a"  # b left a validation unfilled
    c = choose({"a": [], "b": []}, order, ["b", "a"], prior={"a": 1.0, "b": 0.5})
    assert c.candidate == "b" and c.error is None
    from markerfill.gaps import Gap
    errors = {Gap(0, 0, 9): {"a": [1.0], "b": [4.0]}, Gap(1, 0, 99): {"a": [8.0], "b": [2.0]}}
    assert trial_prior(errors, order, 10)["a"] < trial_prior(errors, order, 10)["b"]
    assert trial_prior(errors, order, 100)["a"] > trial_prior(errors, order, 100)["b"]
    # a candidate that filled no validation is left out of the prior, not the whole prior
    errors = {Gap(0, 0, 9): {"a": [1.0], "b": [np.inf]}, Gap(1, 0, 9): {"a": [2.0], "b": [np.inf]}}
    assert set(trial_prior(errors, order, 10)) == {"a"}


def test_edge_cut_and_truncated_patterns():
    """The optional placements: an edge gap's copy is cut at its pattern, a gap longer than any
    observed stretch is placed truncated."""
    pos = _rigid_body(300, seed=5)
    gappy = _with_gap(pos, 2, 250, 50)  # touches the end
    gappy[:, 4][np.arange(300) % 120 == 0] = np.nan  # marker 4: observed stretches of 119 frames
    gappy[100:240, 4] = np.nan  # a gap of 140 frames: longer than any stretch of marker 4
    trial = _trial(gappy)
    gaps = [g for g in find_gaps(trial) if g.length >= 50]
    val = punch_patterns(trial, gaps, [True] * len(gaps), rounds=1, seed=0, cut_edges=True, truncate_to=0.25)
    placed = {g.marker: (p, crop) for c, crop in zip(range(len(val.copies)), val.crops)
              for p, g in zip(val.gaps[c], val.source[c])}
    p, (lo, hi) = placed[2]
    assert p.length == 50 and hi == p.stop  # the copy ends where the pattern does
    p4, _ = placed[4]
    assert 35 <= p4.length < 140
    plain = punch_patterns(trial, gaps, [True] * len(gaps), rounds=1, seed=0)
    assert all(g.marker != 4 for c in plain.source for g in c)  # not placed without truncation


def test_a_chosen_fill_that_jumps_gives_way_to_the_next_candidate_that_does_not():
    from markerfill.methods.auto import Auto, gap_jumps
    from markerfill.methods.base import FillMethod, Filled
    from markerfill.selection import Choice

    truth = make_trial(n_frames=300, seed=4)
    gappy = truth.copy()
    gappy.positions[100:160, 3] = np.nan
    (g,) = find_gaps(gappy)

    class _Truth(FillMethod):
        name = "truth-test"
        jump = 0.0

        def fill(self, trial, gaps, training=()):
            out = Filled.empty(trial)
            for h in gaps:
                out.positions[h.first: h.stop, h.marker] = truth.positions[h.first: h.stop, h.marker]
            out.positions[130:, 3, 0] += self.jump  # a step of `jump` mm between frames 129 and 130
            return out

    jumpy, smooth = _Truth(), _Truth()
    jumpy.jump = 500.0
    methods = {"jumpy": jumpy, "smooth": smooth}
    first = jumpy.fill(gappy, [g])
    assert gap_jumps(gappy.positions, first.positions, g, 100.0) == 2  # into the step and out of the gap
    assert gap_jumps(gappy.positions, smooth.fill(gappy, [g]).positions, g, 100.0) == 0
    chosen = {g: Choice("jumpy", 5.0, {"jumpy": 5.0, "smooth": 8.0}, 3, ["jumpy", "smooth"])}
    conf = np.full(gappy.positions.shape[:2], np.nan)
    Auto._avoid_jumps(gappy, [g], chosen, methods, (), first, conf)
    assert chosen[g].candidate == "smooth" and "jumpy's fill jumped" in chosen[g].note
    assert np.array_equal(first.positions[100:160, 3], truth.positions[100:160, 3])
    assert np.allclose(conf[100:160, 3], 8.0)  # the estimate is the new candidate's validated error
    assert chosen[g].as_dict()["note"] == chosen[g].note


def test_a_refused_fill_is_named_by_the_candidate_that_made_it():
    """Under ``auto`` a piece's reason names the candidate whose fill the checks refused (the
    gap's winner, as its ``selection`` says), not "auto" (pc_real.c3d: a pma fill of LFT1 at the
    trial's end leaves the observed volume)."""
    from conftest import conformance_file

    from markerfill import load

    trial = load(conformance_file("c3d-org/sample02/pc_real.c3d"))
    _, rep = fill(trial, method="auto")
    reasons = 0
    for g in rep.as_dict()["details"]:
        for p in g["pieces"]:
            why = p.get("why") or ""
            if ": " in why and g.get("selection"):
                assert not why.startswith("auto"), why
                assert why.startswith(g["selection"]["candidate"] + ":"), (why, g["selection"])
                reasons += 1
    assert reasons >= 2
