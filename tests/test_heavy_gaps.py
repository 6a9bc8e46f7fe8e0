"""Checks for heavily gapped, short trials (issue 10): frames where nothing is observed, fills
that leave the markers observed at their frames, steps into a gap, short flagged pieces, and
the rigid fallback's carriers.  docs/plausibility.md sections 1, 2.2-2.4."""

import numpy as np
import pytest

from markerfill import fill
from markerfill.acceptance import (NOTHING_OBSERVED_INSIDE, RIGID_MIN_COMMON, RIGID_SPAN_FACTOR, interpolation_error,
                                   rigid_fill, whole_frames_limit)
from markerfill.bench import protocol
from markerfill.bench.runner import load_truth
from markerfill.constraints import GroundedRanges, check_edge_steps, check_grounded, observed_ranges
from markerfill.methods.base import FillMethod, Filled
from markerfill.synthetic import make_trial

from conftest import conformance_file


class _Offset(FillMethod):
    """Fills every gap with the true values moved by ``offset`` mm along y (``bump``: rising
    and falling smoothly, half a sine over the gap), with an estimated error of ``estimate`` mm:
    a model fill that is wrong by a known amount."""

    name = "offset-test"

    def __init__(self, truth, offset=0.0, estimate=5.0, bump=False):
        self.truth, self.offset, self.estimate, self.bump = truth, offset, estimate, bump

    def fill(self, trial, gaps, training=()):
        out = Filled.empty(trial)
        out.confidence = np.full(trial.positions.shape[:2], np.nan)
        for g in gaps:
            out.positions[g.first: g.stop, g.marker] = self.truth.positions[g.first: g.stop, g.marker]
            shape = np.sin(np.pi * (np.arange(g.length) + 1) / (g.length + 1)) if self.bump else 1.0
            out.positions[g.first: g.stop, g.marker, 1] += self.offset * shape
            out.confidence[g.first: g.stop, g.marker] = self.estimate
        return out


def test_a_long_run_with_nothing_observed_inside_the_trial_is_left_a_short_one_filled():
    truth = make_trial(n_frames=600, seed=3)
    gappy = truth.copy()
    long_, short = (200, 200 + whole_frames_limit(truth.rate) + 10), (400, 400 + whole_frames_limit(truth.rate) - 2)
    for a, b in (long_, short):
        gappy.positions[a:b] = np.nan
    out, rep = fill(gappy, _Offset(truth))
    assert np.isnan(out.positions[long_[0]: long_[1]]).all()  # nothing to follow: left, and said
    assert np.isfinite(out.positions[short[0]: short[1]]).all()
    reasons = {p.reason for o in rep.outcomes for p in o.pieces if p.model is None}
    assert reasons == {NOTHING_OBSERVED_INSIDE}
    # observed samples untouched, bit for bit
    seen = ~np.isnan(gappy.positions)
    assert np.array_equal(out.positions[seen], gappy.positions[seen])


def test_a_long_run_with_one_marker_observed_is_left_like_one_with_none():
    """One point says where the body is, not how it is turned: frames where only one other
    marker is observed count as frames with nothing observed (MIN_OBSERVED_MARKERS)."""
    truth = make_trial(n_frames=600, seed=3)
    gappy = truth.copy()
    keep = truth.index("LFHD")
    a, b = 200, 200 + whole_frames_limit(truth.rate) + 10
    gappy.positions[a:b, [k for k in range(truth.n_markers) if k != keep]] = np.nan
    out, rep = fill(gappy, _Offset(truth))
    others = [k for k in range(truth.n_markers) if k != keep]
    assert np.isnan(out.positions[a:b, others]).all()
    assert {p.reason for o in rep.outcomes for p in o.pieces if p.model is None} == {NOTHING_OBSERVED_INSIDE}
    # with two markers observed the fill is checked as usual (true values pass: written)
    gappy2 = truth.copy()
    keep2 = [keep, truth.index("RFHD")]
    gappy2.positions[a:b, [k for k in range(truth.n_markers) if k not in keep2]] = np.nan
    out2, _ = fill(gappy2, _Offset(truth))
    assert np.isfinite(out2.positions[a:b]).all()


def test_the_default_is_auto_on_a_short_heavily_gapped_trial_and_lwpca_elsewhere():
    from markerfill.filling import HEAVY_MISSING, SHORT_SAMPLES, default_method
    from markerfill.synthetic import punch_gaps

    light, _ = punch_gaps(make_trial(n_frames=300, seed=2), 4, 10, 30, rng=0)
    assert default_method(light) == "lwpca"
    heavy = make_trial(n_frames=300, seed=2)
    rng = np.random.default_rng(0)
    heavy.positions[rng.random(heavy.positions.shape[:2]) < HEAVY_MISSING + 0.05] = np.nan
    assert heavy.positions.shape[0] * heavy.n_markers <= SHORT_SAMPLES
    assert default_method(heavy) == "auto"
    long_ = make_trial(n_frames=SHORT_SAMPLES // 41 + 100, seed=2)
    long_.positions[rng.random(long_.positions.shape[:2]) < HEAVY_MISSING + 0.05] = np.nan
    assert default_method(long_) == "lwpca"
    # a marker never observed does not make a trial heavy (only training data can fill it)
    gone, _ = punch_gaps(make_trial(n_frames=300, seed=2), 4, 10, 30, rng=0)
    gone.positions[:, :12] = np.nan
    assert default_method(gone) == "lwpca"


def _short_trial_gap():
    """120 frames, LFHD missing 40 frames in the middle: fewer than the 100 frames together the
    one-sided check asks for, still enough for a range over as many frames as the piece."""
    truth = make_trial(n_frames=120, seed=5)
    gappy = truth.copy()
    j = truth.labels.index("LFHD")
    gappy.positions[40:80, j] = np.nan
    return truth, gappy, j


def test_distance_to_the_markers_observed_there_checked_inside_a_short_trial():
    truth, gappy, j = _short_trial_gap()
    grounded = GroundedRanges(gappy.positions, gappy.fillable)
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    assert check_grounded(ctx, j, 40, 79, grounded, motion=False) is None
    ctx[40:80, j, 1] += 300.0
    why = check_grounded(ctx, j, 40, 79, grounded, motion=False)
    assert why is not None and "away from the markers observed there" in why


def test_a_fill_far_from_its_neighbours_inside_the_trial_is_not_written():
    truth, gappy, j = _short_trial_gap()
    drifted = _Offset(truth, offset=300.0, bump=True)  # smooth: no step check refuses it
    out, rep = fill(gappy, drifted)
    mid = truth.positions[60, j] + [0, 300.0 * np.sin(np.pi * 21 / 41), 0]
    assert not np.allclose(out.positions[60, j], mid)
    piece = rep.outcomes[0].pieces[0]
    assert piece.model != "offset-test" and "away from the markers observed there" in piece.reason


def test_a_step_into_the_gap_faster_than_the_marker_moves_is_refused():
    truth = make_trial(n_frames=300, seed=6)
    gappy = truth.copy()
    j = truth.labels.index("LTOE")
    gappy.positions[100:160, j] = np.nan
    ranges = observed_ranges(gappy.positions, gappy.fillable)
    obs = ~np.isnan(gappy.positions).any(axis=2)
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    assert check_edge_steps(ctx, obs, j, 100, 159, ranges) is None  # the truth passes
    speed = np.linalg.norm(ctx[99, j] - ctx[98, j])
    ctx[100:160, j, 1] += 3 * speed + ranges.pooled_step + 20.0
    why = check_edge_steps(ctx, obs, j, 100, 159, ranges)
    assert why is not None and "step into the gap" in why


def test_a_short_flagged_piece_is_interpolated_when_that_passes_the_checks():
    truth = make_trial(n_frames=300, seed=7)
    gappy = truth.copy()
    j = truth.labels.index("RTOE")
    gappy.positions[150:156, j] = np.nan  # 6 frames: a short piece
    out, rep = fill(gappy, _Offset(truth, offset=0.0, estimate=150.0))  # flagged by its own estimate
    piece = rep.outcomes[0].pieces[0]
    assert piece.model == "pchip" and "pchip preferred" in piece.reason
    err = np.linalg.norm(out.positions[150:156, j] - truth.positions[150:156, j], axis=1)
    assert err.max() < 20.0
    # not flagged, and estimated below what interpolation is validated at: the fill is kept
    out, rep = fill(gappy, _Offset(truth, offset=0.0, estimate=0.01))
    assert rep.outcomes[0].pieces[0].model == "offset-test"
    assert np.array_equal(out.positions[150:156, j], truth.positions[150:156, j])


def test_a_piece_is_interpolated_where_that_validates_better_than_the_fill_estimates():
    truth = make_trial(n_frames=300, seed=7)
    gappy = truth.copy()
    j = truth.labels.index("RTOE")
    length = 20  # longer than short_piece (12 frames at 120 Hz), within VALIDATE_INTERPOLATION_S
    gappy.positions[150:150 + length, j] = np.nan
    ref = interpolation_error(gappy.positions, j, length)
    assert ref is not None and ref > 0
    worse = _Offset(truth, offset=ref / 2, estimate=4 * ref)  # unsure of itself: interpolation validates better
    out, rep = fill(gappy, worse)
    piece = rep.outcomes[0].pieces[0]
    assert piece.model == "pchip" and "validated" in piece.reason
    sure = _Offset(truth, offset=ref / 2, estimate=ref / 4)
    out, rep = fill(gappy, sure)
    assert rep.outcomes[0].pieces[0].model == "offset-test"


def test_rigid_carriers_must_be_seen_with_the_marker_long_enough():
    truth = make_trial(n_frames=400, seed=8)
    gappy = truth.copy()
    j = truth.labels.index("LTOE")
    others = [k for k in range(truth.n_markers) if k != j]
    gappy.positions[:, j] = np.nan
    gappy.positions[0:RIGID_MIN_COMMON - 5, j] = truth.positions[0:RIGID_MIN_COMMON - 5, j]  # seen 25 frames
    assert rigid_fill(gappy.positions, gappy.positions.copy(), j, 200, 260) is None  # 61-frame piece
    gappy.positions[0:RIGID_MIN_COMMON + 5, j] = truth.positions[0:RIGID_MIN_COMMON + 5, j]
    vals = rigid_fill(gappy.positions, gappy.positions.copy(), j, 200, 260)
    assert vals is not None and np.isfinite(vals).all()
    assert others  # (the carriers are among the observed markers)
    # 35 frames together say nothing of a piece four times longer (RIGID_SPAN_FACTOR)
    n = RIGID_SPAN_FACTOR * (RIGID_MIN_COMMON + 5)
    assert rigid_fill(gappy.positions, gappy.positions.copy(), j, 50, 50 + n - 1) is not None
    assert rigid_fill(gappy.positions, gappy.positions.copy(), j, 50, 50 + n) is None


@pytest.mark.parametrize("name", ["sample02/pc_real.c3d", "sample04/sub_labels.c3d"])
def test_scenario_t_no_written_fill_leaves_the_markers_observed_there(name):
    """On scenario T's first case of two short, heavily gapped real trials, every piece lwpca
    writes passes the distance check against the markers observed at its frames (the check that
    was skipped there before: no pair observed together 100 frames)."""
    path = conformance_file(f"c3d-org/{name}")
    key = f"conformance/c3d-org/{name}"
    truth = load_truth(path)
    case = protocol.make_case(truth, key, "T", "self", 0, protocol.trial_seed(0, key, "T", "self", 0))
    out, rep = fill(case.gappy, "lwpca")
    filled = out.in_mm().positions
    grounded = GroundedRanges(case.gappy.positions, case.gappy.fillable)
    for o in rep.outcomes:
        for p in o.pieces:
            if p.model is None or p.model == "pchip":
                continue
            assert check_grounded(filled, o.gap.marker, p.first, p.last, grounded, motion=False) is None, (o.gap, p)
