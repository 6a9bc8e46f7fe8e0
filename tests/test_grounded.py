"""One-sided pieces (gaps at the trial's start or end) must move with what is observed there
(constraints.check_grounded, acceptance.accept): docs/plausibility.md section 2."""

import numpy as np
import pytest

from markerfill import fill, load
from markerfill.acceptance import NOTHING_OBSERVED
from markerfill.constraints import GroundedRanges, check_grounded, check_piece, observed_ranges
from markerfill.methods.base import FillMethod, Filled
from markerfill.synthetic import make_trial

from conftest import conformance_file

HEAD = ["LFHD", "RFHD", "LBHD", "RBHD"]
FIRST = 400  # the head is missing from this row to the end (500 frames)


class _Drift(FillMethod):
    """Fills every gap with the true values carried away by a translation growing to ``far`` mm:
    a cluster filled together moves rigidly, as lwpca's fill of PlugInC3D's foot did."""

    name = "drift-test"

    def __init__(self, truth, far=300.0):
        self.truth, self.far = truth, far

    def fill(self, trial, gaps, training=()):
        out = Filled.empty(trial)
        for g in gaps:
            ramp = np.linspace(0.0, 1.0, g.length)[:, None] * np.array([0.0, self.far, 0.0])
            out.positions[g.first: g.stop, g.marker] = self.truth.positions[g.first: g.stop, g.marker] + ramp
        return out


def _head_gone(n_frames=500):
    truth = make_trial(n_frames=n_frames, seed=4)
    gappy = truth.copy()
    cols = [truth.labels.index(x) for x in HEAD]
    gappy.positions[FIRST:, cols] = np.nan
    return truth, gappy, cols


def test_true_values_of_an_end_gap_pass():
    truth, gappy, cols = _head_gone()
    grounded = GroundedRanges(gappy.positions, gappy.fillable)
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    for j in cols:
        assert check_grounded(ctx, j, FIRST, 499, grounded) is None


def test_a_cluster_drifting_together_passes_the_old_checks_but_not_this_one():
    truth, gappy, cols = _head_gone()
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    ctx[FIRST:, cols] += np.linspace(0.0, 300.0, 100)[:, None, None] * np.array([0.0, 1.0, 0.0])
    ranges = observed_ranges(gappy.positions, gappy.fillable)
    grounded = GroundedRanges(gappy.positions, gappy.fillable)
    j = cols[0]
    assert check_piece(ctx, j, FIRST, 499, ranges) is None  # rigid with its co-filled neighbours
    why = check_grounded(ctx, j, FIRST, 499, grounded)
    assert why is not None and "extrapolated" in why


def test_the_drifting_fill_is_never_written():
    truth, gappy, cols = _head_gone()
    drift = _Drift(truth)
    out, rep = fill(gappy, drift)
    written = ~np.isnan(out.positions[FIRST:, cols]).any(axis=2)
    drifted = truth.positions[FIRST:, cols] + np.linspace(0.0, 300.0, 100)[:, None, None] * np.array([0.0, 1.0, 0.0])
    far = np.linalg.norm(out.positions[FIRST:, cols] - drifted, axis=2) < 1e-6
    assert not (written & far)[20:].any()  # its own values beyond the first few mm of drift are not kept
    for o in rep.outcomes:
        for p in o.pieces:
            assert p.model != drift.name
            assert "extrapolated" in (p.reason or "")


def test_frames_at_the_end_where_nothing_is_observed_are_left():
    truth, gappy, cols = _head_gone()
    gappy.positions[470:] = np.nan
    out, rep = fill(gappy, "lwpca")
    assert np.isnan(out.positions[470:]).all()
    reasons = [p.reason for o in rep.outcomes for p in o.pieces if p.first >= 470]
    assert reasons and all(r == NOTHING_OBSERVED for r in reasons)


def test_without_an_observed_neighbour_the_marker_keeps_to_its_own_reach():
    """Marker 0 and its partner are observed on rows 0-299 only; on 300-399 only marker 2 is,
    which never shares a frame with marker 0: the fill may move from its last sample no farther
    than the marker is seen to move over as many frames (x1.5, + 50 mm)."""
    t = np.arange(400) / 100.0
    pos = np.zeros((400, 3, 3))
    pos[:, 0] = np.c_[100 * np.cos(t), 100 * np.sin(t), np.full(400, 1000.0)]
    pos[:, 1] = pos[:, 0] + [50.0, 0, 0]
    pos[:, 2] = [0.0, 0.0, 500.0]
    gappy = pos.copy()
    gappy[300:, :2] = np.nan
    gappy[:300, 2] = np.nan
    grounded = GroundedRanges(gappy)
    ctx = np.where(np.isnan(gappy), pos, gappy)
    assert check_grounded(ctx, 0, 300, 399, grounded) is None  # the true circle
    ctx[300:, 0] += np.linspace(0.0, 1500.0, 100)[:, None] * np.array([0.0, 0.0, 1.0])
    why = check_grounded(ctx, 0, 300, 399, grounded)
    assert why is not None and "own observed reach" in why


def test_plugin_c3d_foot_at_the_end_moves_with_the_observed_heel():
    """PlugInC3D.c3d (c3d.org sample09): lwpca's fill of the right foot's segment points at the
    trial's end went ~1 m backwards while the observed heel (RHEE) walked forwards, with a
    13 mm estimate.  Now every written sample keeps its distance to RHEE within 200 mm of the
    range the two show where both are observed, and frames where no marker is observed stay
    missing."""
    trial = load(conformance_file("c3d-org/sample09/PlugInC3D.c3d"))
    out, rep = fill(trial, "lwpca")
    pos, got = trial.mm_view().positions, out.mm_view().positions
    labels = list(trial.labels)
    heel = labels.index("RHEE")
    obs = ~np.isnan(pos).any(axis=2)
    nothing = ~(obs & trial.fillable[None, :]).any(axis=1)
    foot = [labels.index(x) for x in ("RFOO", "RFOP", "RFOA", "RFOL", "RTOO", "RTOP", "RTOA", "RTOL")]
    for j in foot:
        both = obs[:, j] & obs[:, heel]
        d = np.linalg.norm(pos[both, j] - pos[both, heel], axis=1)
        filled = ~obs[:, j] & ~np.isnan(got[:, j]).any(axis=1) & obs[:, heel]
        dist = np.linalg.norm(got[filled, j] - pos[filled, heel], axis=1)
        assert ((dist > d.min() - 200) & (dist < d.max() + 200)).all(), labels[j]
        assert np.isnan(got[nothing, j]).all()
    assert nothing[-5:].all()  # the trial's last frames show no marker (the case above is not empty)


@pytest.mark.parametrize("relative", ["c3d-org/sample02/pc_real.c3d", "c3d-org/sample09/PlugInC3D.c3d"])
def test_no_written_fill_of_a_real_trial_carries_an_estimate_above_the_leave_bound(relative):
    """A piece whose estimated error is above LEAVE_BOUND_MM is re-solved or left, and a re-solve
    with fewer predictors is held to the same bound with its own estimate (on pc_real LFT3's end
    piece once kept the rejected fill's 446 mm estimate)."""
    import warnings

    from markerfill.acceptance import LEAVE_BOUND_MM

    path = conformance_file(relative)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, report = fill(load(path), "lwpca")
    written = [o for o in report.outcomes if o.filled and o.expected_error_max is not None]
    assert written
    assert max(o.expected_error_max for o in written) <= LEAVE_BOUND_MM
