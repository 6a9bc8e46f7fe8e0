"""LWPCA (Kieu et al. 2022, Eq. 7-10): exactness on low-rank motion, contract, real-trial edge cases."""

import numpy as np
import pytest

import markerfill
from markerfill import fill, find_gaps
from markerfill.constraints import edge_jumps, linear_ramp, ramp_weights
from markerfill.methods import get_method
from markerfill.methods.lwpca import _chunks_for, _plan, marker_distances
from markerfill.synthetic import low_rank_trial, make_trial, punch_gaps

from conftest import shared_file

# global frame, no ramp, nearly all energy: the settings under which a linear method must be exact
EXACT = dict(frame="global", ramp=False, energy=1.0)


def _err(filled, truth, mask):
    return np.linalg.norm(filled.positions - truth.positions, axis=2)[mask]


@pytest.fixture(scope="module")
def low_rank():
    truth = low_rank_trial(n_frames=600, n_markers=20, rank=3, seed=5)
    gappy, mask = punch_gaps(truth, 6, 20, 150, rng=5)
    return truth, gappy, mask


def test_low_rank_gaps_recovered_to_machine_precision(low_rank):
    truth, gappy, mask = low_rank
    filled, report = fill(gappy, "lwpca", **EXACT)
    assert report.n_filled == report.n_gaps == 6
    assert _err(filled, truth, mask).max() < 1e-6  # mm, against positions of hundreds of mm


def test_low_rank_with_ramp_stays_exact(low_rank):
    # the model meets the observations exactly, so the ramp's offsets are ~0
    truth, gappy, mask = low_rank
    filled, _ = fill(gappy, "lwpca", frame="global", ramp=True, energy=1.0)
    assert _err(filled, truth, mask).max() < 1e-6


def test_low_rank_from_training_trial_only():
    truth = low_rank_trial(n_frames=400, n_markers=15, rank=3, seed=8)
    other = low_rank_trial(n_frames=400, n_markers=15, rank=3, seed=8)  # same motion model
    gappy, mask = punch_gaps(truth, 3, 300, 360, rng=8)
    filled, _ = fill(gappy, "lwpca", [other], self_train=False, **EXACT)
    assert _err(filled, truth, mask).max() < 1e-6


def test_observed_samples_unchanged_bit_for_bit_and_deterministic():
    truth = make_trial(n_frames=500, seed=3, noise_mm=0.3)
    gappy, mask = punch_gaps(truth, 5, 20, 120, rng=3)
    a, _ = fill(gappy, "lwpca")
    b, _ = fill(gappy, "lwpca")
    obs = ~gappy.missing
    assert np.array_equal(a.positions[obs], gappy.positions[obs])
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert np.isfinite(a.positions[mask]).all()


def test_better_than_pchip_on_long_gaps_of_articulated_motion():
    truth = make_trial(n_frames=1200, seed=11, noise_mm=0.2)
    gappy, mask = punch_gaps(truth, 6, 150, 300, rng=11)
    lw, _ = fill(gappy, "lwpca")
    pc, _ = fill(gappy, "pchip")
    assert _err(lw, truth, mask).mean() < 0.5 * _err(pc, truth, mask).mean()


def test_edge_cases_of_real_trials():
    truth = make_trial(n_frames=900, seed=4, noise_mm=0.2)
    gappy = truth.copy()
    j = truth.index("LWRA")
    gappy.positions[:40, j] = np.nan           # gap at the first frame
    gappy.positions[100:160, j] = np.nan       # several gaps on one marker
    gappy.positions[860:, j] = np.nan          # gap at the last frame
    k = truth.index("LELB")
    gappy.positions[120:200, k] = np.nan       # overlaps the LWRA gap on another marker
    throughout = truth.index("RTOE")
    gappy.positions[:, throughout] = np.nan    # missing throughout, no training: left missing
    mask = gappy.missing & ~np.isnan(truth.positions).any(axis=2)
    mask[:, throughout] = False
    filled, report = fill(gappy, "lwpca")
    assert np.isfinite(filled.positions[mask]).all()
    assert np.isnan(filled.positions[:, throughout]).all()
    assert _err(filled, truth, mask).mean() < 30.0
    statuses = {(o.gap.label, o.gap.first): o.status for o in report.outcomes}
    assert statuses[("RTOE", 0)].startswith("left")


def test_marker_missing_throughout_filled_from_training_trial():
    # another trial of the same subject and movement: the second half of one synthetic motion
    whole = make_trial(n_frames=800, seed=6, noise_mm=0.2)
    truth, other = whole.select_frames(0, 400), whole.select_frames(400, 800)
    gappy = truth.copy()
    j = truth.index("RKNE")
    gappy.positions[:, j] = np.nan
    filled, report = fill(gappy, "lwpca", [other])
    assert report.n_filled == 1
    err = np.linalg.norm(filled.positions[:, j] - truth.positions[:, j], axis=1)
    assert err.mean() < 40.0  # mm


def test_whole_frames_are_filled():
    truth = make_trial(n_frames=400, seed=9, noise_mm=0.2)
    gappy = truth.copy()
    gappy.positions[200:206] = np.nan  # six whole frames
    gappy.positions[50:150, 3] = np.nan
    filled, report = fill(gappy, "lwpca")
    mask = gappy.missing
    assert np.isfinite(filled.positions[mask]).all()
    assert _err(filled, truth, mask).mean() < 20.0


def test_training_with_gaps_uses_its_other_rows():
    truth = make_trial(n_frames=400, seed=12, noise_mm=0.2)
    other = make_trial(n_frames=400, seed=13, noise_mm=0.2)
    holey, _ = punch_gaps(other, 10, 5, 30, rng=13)  # training window with gaps of its own
    gappy, mask = punch_gaps(truth, 3, 300, 360, rng=12)
    filled, _ = fill(gappy, "lwpca", [holey])
    assert np.isfinite(filled.positions[mask]).all()


def test_plan_is_local_and_linear():
    target = np.zeros((20000, 5), dtype=bool)
    target[100:150, 0] = True
    target[140:260, 1] = True
    target[9000:12000, 2] = True
    plan = _plan(target, flank=30, window=1000)
    covered = np.zeros(20000, dtype=bool)
    for w0, w1, p0, p1 in plan:
        assert w0 <= p0 < p1 <= w1 and p1 - p0 <= 1000 and (w1 - w0) <= 1000 + 60
        covered[p0:p1] = True
    assert covered[target.any(axis=1)].all()
    assert sum(w1 - w0 for w0, w1, _, _ in plan) < 4000  # never the whole trial


def test_long_trial_with_many_gaps_is_filled():
    truth = make_trial(n_frames=5000, seed=14, noise_mm=0.2)
    gappy, mask = punch_gaps(truth, 8, 10, 600, rng=14)
    lw, report = fill(gappy, "lwpca")
    pc, _ = fill(gappy, "pchip")
    assert report.n_filled == report.n_gaps == 8
    assert np.isfinite(lw.positions[mask]).all()
    assert _err(lw, truth, mask).mean() < 0.5 * _err(pc, truth, mask).mean()


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="sigma_t"):
        get_method("lwpca", sigma_t=-1.0)
    with pytest.raises(ValueError, match="frame"):
        get_method("lwpca", frame="pelvis")
    with pytest.raises(ValueError, match="no parameter"):
        get_method("lwpca", sigma=3.0)
    assert get_method("lwpca", sigma_t=30).sigma_t == 30.0


def test_faithful_variant_runs_and_is_finite():
    truth = make_trial(n_frames=400, seed=15, noise_mm=0.2)
    other = make_trial(n_frames=400, seed=16, noise_mm=0.2)
    gappy, mask = punch_gaps(truth, 3, 300, 360, rng=15)
    raw, _ = fill(gappy, "lwpca", [other], refine=False, checks=False)
    assert np.isfinite(raw.positions[mask]).all()
    # with the checks, the paper's fill without the ramp steps into some gaps (76 mm where the
    # marker moves 12 mm per frame): what is written is finite, what is not is said
    filled, report = fill(gappy, "lwpca", [other], refine=False)
    written = ~np.isnan(filled.positions).any(axis=2)
    assert np.isfinite(filled.positions[written]).all()
    for o in report.outcomes:
        assert all(p.model is not None or p.reason for p in o.pieces)


def test_distances_symmetric_zero_diagonal():
    truth = make_trial(n_frames=100, seed=1)
    d = marker_distances(truth)
    assert d.shape == (41, 41)
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0) and (d[~np.eye(41, dtype=bool)] > 0).all()


# -- continuity --------------------------------------------------------------------------------
def test_linear_ramp_meets_both_edges_and_is_one_sided_at_trial_edges():
    vals = np.zeros((9, 3))
    b, a = np.array([10.0, 0, 0]), np.array([0, 20.0, 0])
    out = linear_ramp(vals, b, a)
    wb, wa = ramp_weights(9, True, True)
    assert np.allclose(wb + wa, 1.0) and np.all(np.diff(wb) < 0)
    assert np.allclose(out[:, 0], 10 * wb) and np.allclose(out[:, 1], 20 * wa)
    assert np.allclose(linear_ramp(vals, None, a), a)  # gap at the first frame: constant offset
    assert np.array_equal(linear_ramp(vals, None, None), vals)


def test_edge_jumps_measured():
    truth = make_trial(n_frames=300, seed=2)
    gappy, _ = punch_gaps(truth, 3, 20, 40, rng=2)
    gaps = list(find_gaps(gappy))
    jumps = edge_jumps(gappy.positions, truth.positions, gaps)
    assert jumps.shape == (3, 2) and np.all(jumps >= 0) and np.all(jumps < 50)


# -- real data ---------------------------------------------------------------------------------
def test_real_window_m3_error_bound():
    trial = markerfill.load(shared_file("cmu/135_02.c3d"))
    window = trial.select_frames(2000, 2400)
    train = [trial.select_frames(s, s + 400) for s in (0, 400, 3000, 4000)]
    rng = np.random.default_rng(3)
    gappy = window.copy()
    mask = np.zeros(window.missing.shape, dtype=bool)
    for j in rng.choice(window.n_markers, 3, replace=False):
        s = int(rng.integers(1, 31))
        mask[s: s + 370, j] = True
    gappy.positions[mask] = np.nan
    lw, _ = fill(gappy, "lwpca", train)
    pc, _ = fill(gappy, "pchip")
    e_lw = _err(lw, window, mask).mean()
    assert e_lw < _err(pc, window, mask).mean()
    assert e_lw < 40.0  # mm


def test_ramp_removes_the_jump_at_gap_edges():
    truth = make_trial(n_frames=600, seed=17, noise_mm=0.2)
    other = make_trial(n_frames=600, seed=18, noise_mm=0.2)  # another motion: a biased model
    gappy, _ = punch_gaps(truth, 4, 60, 150, rng=17)
    gaps = list(find_gaps(gappy))
    on, _ = fill(gappy, "lwpca", [other], self_train=False, ramp=True)
    off, _ = fill(gappy, "lwpca", [other], self_train=False, ramp=False)
    j_on = np.nanmean(edge_jumps(gappy.positions, on.positions, gaps))
    j_off = np.nanmean(edge_jumps(gappy.positions, off.positions, gaps))
    assert j_on < j_off and j_on < 10.0  # mm; the true step between frames is ~1-5 mm


def test_ramp_decay_fades_offsets_away_from_the_edges():
    wb, wa = ramp_weights(200, True, True, decay=20.0)
    lb, la = ramp_weights(200, True, True)
    assert np.all(wb <= lb) and np.all(wa <= la)
    assert wb[0] > 0.9 and wa[-1] > 0.9 and wb[100] < 0.01 and wa[100] < 0.01


def test_real_whole_trial_with_eight_gaps_error_bound():
    trial = markerfill.load(shared_file("cmu/135_02.c3d"))
    gappy, mask = punch_gaps(trial, 8, 10, 600, rng=8)
    lw, report = fill(gappy, "lwpca")
    pc, _ = fill(gappy, "pchip")
    assert report.n_filled == 8
    e_lw = _err(lw, trial, mask).mean()
    assert e_lw < 0.1 * _err(pc, trial, mask).mean()
    assert e_lw < 15.0  # mm (measured ~5 mm on the benchmark's R scenario)


def test_training_chunks_thinned_by_train_step_keep_their_window_rows():
    rng = np.random.default_rng(5)
    train = rng.normal(size=(50, 4, 3))
    self_pos = rng.normal(size=(200, 4, 3))
    chunks = _chunks_for(20, 100, 120, [train], self_pos, np.array([0, 1]), 2, True, step=4)
    arr, rows = chunks[0]  # a training trial's chunk: every 4th frame, on window rows 0, 4, ...
    assert np.array_equal(rows, np.arange(0, 20, 4))
    assert np.array_equal(arr, train[0:20][::4])
    for arr, rows in chunks[2:]:  # the trial's own chunks: every frame, at their true offset
        assert rows.size == arr.shape[0] and np.all(np.diff(rows) == 1)
        start = rows[0] + 100
        assert np.array_equal(arr, self_pos[start: start + rows.size])


def test_confidence_is_given_for_every_filled_sample_and_ranks_gaps_by_their_error():
    from scipy.stats import spearmanr

    from markerfill.bench import protocol
    from markerfill.bench.runner import load_truth

    truth = load_truth(shared_file("cmu/135_02.c3d"))
    est, actual = [], []
    for i in range(4):
        seed = protocol.trial_seed(3, "cmu/135_02.c3d", "M9", "within", i)
        case = protocol.make_case(truth, "cmu/135_02.c3d", "M9", "within", i, seed)
        filled, report = fill(case.gappy, "lwpca", case.training)
        conf = report.confidence
        assert conf.shape == case.mask.shape
        assert np.all(np.isfinite(conf[case.mask]) & (conf[case.mask] > 0))
        assert np.isnan(conf[~case.gappy.missing]).all()  # nothing estimated where observed
        err = np.linalg.norm(filled.positions - case.truth, axis=2)
        for o in report.outcomes:
            rows = slice(o.gap.first, o.gap.stop)
            est.append(o.expected_error)
            actual.append(float(np.sqrt(np.mean(err[rows, o.gap.marker] ** 2))))
    rho = spearmanr(est, actual)[0]
    assert rho > 0.5, rho  # 36 gaps; 0.92 over 3 960 gaps in docs/confidence.md
    ratio = np.median(np.array(actual) / np.array(est))
    assert 0.4 < ratio < 2.5, ratio


def _rigid_body_trial(n_frames=200, n_markers=6, seed=8):
    """Markers fixed on one rigid body that turns and moves smoothly (mm)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    shape = rng.normal(scale=80.0, size=(n_markers, 3))
    t = np.linspace(0, 1, n_frames)
    rot = Rotation.from_rotvec(np.column_stack([np.sin(3 * t), 0.5 * t, np.cos(2 * t) - 1]))
    pos = np.einsum("fij,mj->fmi", rot.as_matrix(), shape) + np.column_stack(
        [400 * t, 100 * np.sin(4 * t), 900 + 0 * t])[:, None, :]
    return markerfill.Trial(pos, [f"M{i}" for i in range(n_markers)], 100.0, "mm")


def test_rigid_fallback_fills_a_marker_seen_in_too_few_frames_for_a_map():
    truth = _rigid_body_trial()
    gappy = truth.copy()
    gappy.positions[3:, 0] = np.nan  # seen in 3 frames only: too few rows to learn a map
    left, report = fill(gappy, "lwpca")
    assert np.isnan(left.positions[3:, 0]).all() and report.n_left == 1  # default: left, said so
    assert any("rigid_fallback=true" in n for n in report.notes)
    filled, report = fill(gappy, "lwpca", rigid_fallback=True)
    assert report.n_filled == 1
    assert np.abs(filled.positions - truth.positions).max() < 1e-6  # rigid motion: exact
    assert report.confidence is None or np.isnan(report.confidence[3:, 0]).all()  # no estimate there
    assert any("rigid-body fill" in n for n in report.notes)


def test_piece_frames_with_fewer_than_three_predictors_take_out_translation():
    """Two predictors cannot fix a rotation; their centroid's frame still removes where the body
    is in the room: rows shifted by any constant come out the same (was: the global frame)."""
    from markerfill.methods.lwpca.local_frames import _piece_frames

    rng = np.random.default_rng(4)
    x = rng.normal(size=(50, 3, 3)) * 100.0  # training rows: predictors 0, 1 and the gap marker 2
    test = rng.normal(size=(10, 3, 3)) * 100.0
    p = get_method("lwpca")._params()
    info = {}
    xl, tl, frames = _piece_frames(x, test, 10, 2, np.arange(3), p, info)
    assert frames is not None and frames[1] is None  # a frame, translation only
    shift = np.array([2500.0, -800.0, 40.0])
    xl2, tl2, _ = _piece_frames(x + shift, test + shift, 10, 2, np.arange(3), p, {})
    np.testing.assert_allclose(xl2, xl, atol=1e-9)
    np.testing.assert_allclose(tl2, tl, atol=1e-9)
    assert "centroid" in " ".join(info["frame"])


def test_own_chunks_cut_to_the_rows_the_temporal_mask_reaches():
    """The trial's own chunks keep only rows the mask can weigh above 1e-8 (4.3 sigma_t from the
    target rows): farther rows could never enter a Gram."""
    from markerfill.methods.lwpca.method import _reach
    from markerfill.methods.lwpca.solve import _TINY_WEIGHT, reach_frames

    r = reach_frames(400.0)
    assert np.exp(-(r / 400.0) ** 2) == pytest.approx(_TINY_WEIGHT)
    self_pos = np.random.default_rng(6).normal(size=(20000, 4, 3))
    reach = _reach(10000, 10100, 400.0)
    chunks = _chunks_for(1100, 9950, 10150, [], self_pos, np.array([0, 1]), 8, True, reach=reach)
    frames = np.concatenate([rows for _, rows in chunks]) + 9950
    assert frames.min() >= reach[0] and frames.max() < reach[1]
    assert frames.min() < 10000 - 0.9 * r and frames.max() > 10100 + 0.9 * r  # ... and reach that far
    assert _reach(0, 10, float("inf")) is None


def test_pose_weights_equal_the_distance_to_the_nearest_piece_frame_whatever_the_blocks():
    from markerfill.methods.lwpca.refine import _pose_weights

    rng = np.random.default_rng(8)
    x, tt = rng.normal(size=(700, 12)) * 30.0, rng.normal(size=(20, 12)) * 30.0
    w = rng.uniform(0.0, 1.0, 12)
    w[3:6] = 0.0  # the gap marker's coordinates
    d2 = (((x[:, None, :] - tt[None]) ** 2) * w).sum(axis=2).min(axis=1)
    want = np.exp(-d2 / (np.median(d2) * 1.5 ** 2))
    for budget in (1 << 17, 700, 50):  # one block, blocks of rows, the smallest blocks
        assert np.allclose(_pose_weights(x, tt, w, 1.5, budget), want, rtol=1e-9, atol=0)
