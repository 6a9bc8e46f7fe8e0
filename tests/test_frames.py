"""Whole-frame gaps: the Gram-matrix frame regressor (``lwpca-frames``, fill_whole_frames)."""

import time

import numpy as np
import pytest

import markerfill
from markerfill import fill, find_gaps
from markerfill.methods import get_method
from markerfill.methods.frames import FRAME_DEFAULTS, fill_whole_frames
from markerfill.synthetic import make_trial
from markerfill.trial import Trial

from conftest import shared_file


def sinusoid_trial(n_frames=400, n_markers=10, seed=0, freqs=(0.7, 1.3), rate=120.0):
    """Every coordinate a mix of a constant and sines of the same few frequencies: any window of
    any trajectory lies in one (2·len(freqs)+1)-dimensional temporal subspace, shift-invariant."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / rate
    basis = [np.ones_like(t)]
    for f in freqs:
        basis += [np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)]
    basis = np.stack(basis, axis=1)  # (frames, r)
    coef = rng.normal(0, 1, size=(basis.shape[1], n_markers * 3)) * np.r_[500, [80] * (basis.shape[1] - 1)][:, None]
    pos = (basis @ coef).reshape(n_frames, n_markers, 3)
    return Trial(pos, [f"M{i}" for i in range(n_markers)], rate, "mm")


def punch_frames(trial, first, last):
    gappy = trial.copy()
    gappy.positions[first : last + 1] = np.nan
    return gappy


def e3d(est, truth, rows):
    return np.linalg.norm(est[rows] - truth[rows], axis=-1).mean()


def pchip_estimate(gappy):
    return get_method("pchip").fill(gappy, list(find_gaps(gappy))).positions


# -- accuracy on data in a low-dimensional temporal subspace ------------------------------------
@pytest.mark.parametrize("first,last", [(150, 161), (0, 5), (394, 399), (200, 202)])
def test_low_rank_temporal_subspace_recovered_to_machine_precision(first, last):
    truth = sinusoid_trial()
    gappy = punch_frames(truth, first, last)
    rows = np.arange(first, last + 1)
    est = fill_whole_frames(gappy, [(first, last)], ridge=0.0)
    assert np.isfinite(est[rows]).all()
    err = np.abs(est[rows] - truth.positions[rows]).max()
    assert err < 1e-6, err  # mm, on coordinates of ~1000 mm
    # the default (ridge-regularised) regressor stays within 0.1 mm, also extrapolating at the ends
    est = fill_whole_frames(gappy, [(first, last)])
    assert np.abs(est[rows] - truth.positions[rows]).max() < 0.1


def test_estimates_only_at_run_rows_and_nan_elsewhere():
    truth = sinusoid_trial()
    gappy = punch_frames(truth, 100, 105)
    gappy.positions[300:303] = np.nan
    est = fill_whole_frames(gappy, [(100, 105)])
    assert est.shape == truth.positions.shape
    assert np.isfinite(est[100:106]).all()
    other = np.ones(truth.n_frames, bool)
    other[100:106] = False
    assert np.isnan(est[other]).all()


def test_training_trials_alone_suffice_and_paper_form_agrees():
    truth = sinusoid_trial(seed=1)
    train = [sinusoid_trial(seed=s) for s in (2, 3)]
    gappy = punch_frames(truth, 200, 208)
    rows = np.arange(200, 209)
    for params in ({"use_self": False}, {"use_self": False, "mask": "span"}, {"alpha": "uniform"}):
        est = fill_whole_frames(gappy, [(200, 208)], train, **params)
        assert np.abs(est[rows] - truth.positions[rows]).max() < 1e-3, params


def test_close_runs_share_a_window_and_both_are_filled():
    truth = sinusoid_trial(seed=4)
    gappy = punch_frames(truth, 120, 123)
    gappy.positions[130:134] = np.nan
    est = fill_whole_frames(gappy, [(120, 123), (130, 133)])
    rows = np.r_[120:124, 130:134]
    assert np.abs(est[rows] - truth.positions[rows]).max() < 1e-3


def test_beats_pchip_on_synthetic_walking():
    truth = make_trial(n_frames=400, seed=3, noise_mm=0.1)
    errs, base = [], []
    for first in (60, 170, 290):
        gappy = punch_frames(truth, first, first + 11)
        rows = np.arange(first, first + 12)
        errs.append(e3d(fill_whole_frames(gappy, [(first, first + 11)]), truth.positions, rows))
        base.append(e3d(pchip_estimate(gappy), truth.positions, rows))
    assert np.mean(errs) < 0.7 * np.mean(base), (errs, base)


# -- degenerate cases: never NaN -------------------------------------------------------------------
def test_constant_motion_is_reproduced():
    pos = np.broadcast_to(np.arange(30.0).reshape(1, 10, 3), (100, 10, 3)).copy()
    truth = Trial(pos, [f"M{i}" for i in range(10)], 100.0, "mm")
    gappy = punch_frames(truth, 40, 49)
    est = fill_whole_frames(gappy, [(40, 49)])
    np.testing.assert_allclose(est[40:50], pos[40:50], atol=1e-9)


def test_very_short_trial_without_training_is_bridged_not_nan():
    truth = sinusoid_trial(n_frames=12)
    gappy = punch_frames(truth, 4, 6)
    filled, report = fill(gappy, "lwpca-frames")
    assert np.isfinite(filled.positions).all()
    assert any("bridged by PCHIP" in note for note in report.notes)


@pytest.mark.parametrize("first,last", [(0, 2), (97, 99)])
def test_gap_at_first_or_last_frame_is_filled(first, last):
    truth = sinusoid_trial(n_frames=100, seed=5)
    gappy = punch_frames(truth, first, last)
    filled, report = fill(gappy, "lwpca-frames")
    assert np.isfinite(filled.positions).all()
    rows = np.arange(first, last + 1)
    assert np.abs(filled.positions[rows] - truth.positions[rows]).max() < 0.1  # extrapolated, mm


def test_whole_trial_missing_except_one_frame_holds_it():
    truth = sinusoid_trial(n_frames=50, seed=6)
    gappy = truth.copy()
    gappy.positions[np.arange(50) != 20] = np.nan
    # the method's own values (the acceptance step leaves the long runs of frames at the trial's
    # edges where no marker is observed: docs/plausibility.md 2.1)
    filled, _ = fill(gappy, "lwpca-frames", checks=False)
    assert np.isfinite(filled.positions).all()
    np.testing.assert_array_equal(filled.positions, np.broadcast_to(truth.positions[20], (50, 10, 3)))


def test_marker_missing_throughout_stays_missing_others_filled():
    truth = sinusoid_trial(seed=7)
    gappy = punch_frames(truth, 150, 155)
    gappy.positions[:, 3] = np.nan  # never observed: no whole-frame estimate can exist for it
    est = fill_whole_frames(gappy, [(150, 155)])
    keep = np.arange(10) != 3
    assert np.isfinite(est[150:156][:, keep]).all()
    assert np.isnan(est[:, 3]).all()
    assert np.abs(est[150:156][:, keep] - truth.positions[150:156][:, keep]).max() < 1e-3


def test_other_gaps_in_the_window_and_in_training_are_handled():
    truth = sinusoid_trial(seed=8)
    train = sinusoid_trial(seed=9)
    train.positions[140:170, 2] = np.nan  # a gap inside the training windows: that column is dropped
    gappy = punch_frames(truth, 150, 157)
    gappy.positions[140:149, 5] = np.nan  # a marker gap just before the whole frames
    est = fill_whole_frames(gappy, [(150, 157)], [train])
    assert np.isfinite(est[150:158]).all()
    rows = np.arange(150, 158)
    assert e3d(est, truth.positions, rows) < 1.0


# -- the registered method -------------------------------------------------------------------------
def test_method_is_registered_with_its_contract():
    cls = markerfill.available_methods()["lwpca-frames"]
    assert cls.uses_training and cls.default_edge == "extrapolate"
    assert set(FRAME_DEFAULTS) <= set(cls.param_names())
    with pytest.raises(ValueError, match="sigma"):
        get_method("lwpca-frames", sigma=-1.0)
    with pytest.raises(ValueError, match="other"):
        get_method("lwpca-frames", other="zero")


def test_observed_samples_untouched_and_deterministic():
    truth = make_trial(n_frames=300, seed=11, noise_mm=0.2)
    gappy = punch_frames(truth, 100, 108)
    gappy.positions[200:230, 7] = np.nan  # a marker gap: filled by the PCHIP fallback
    observed = ~np.isnan(gappy.positions)
    one, rep = fill(gappy, "lwpca-frames")
    two, _ = fill(gappy, "lwpca-frames")
    np.testing.assert_array_equal(one.positions, two.positions)
    np.testing.assert_array_equal(one.positions[observed], gappy.positions[observed])
    assert np.isfinite(one.positions).all()
    assert rep.n_filled == rep.n_gaps


def test_other_gaps_left_when_asked():
    truth = make_trial(n_frames=300, seed=12)
    gappy = punch_frames(truth, 100, 108)
    gappy.positions[200:230, 7] = np.nan
    filled, report = fill(gappy, "lwpca-frames", other="leave")
    assert np.isfinite(filled.positions[100:109]).all()
    assert np.isnan(filled.positions[200:230, 7]).all()
    assert any("left missing" in note for note in report.notes)


def test_method_fill_only_returns_requested_samples():
    truth = make_trial(n_frames=300, seed=13)
    gappy = punch_frames(truth, 50, 55)
    gappy.positions[150:160] = np.nan
    gaps = [g for g in find_gaps(gappy) if g.first == 50]
    out = get_method("lwpca-frames").fill(gappy, gaps)
    assert np.isfinite(out.positions[50:56]).all()
    assert np.isnan(np.delete(out.positions, np.s_[50:56], axis=0)).all()


def test_speed_of_one_window():
    truth = make_trial(n_frames=400, seed=14)
    gappy = punch_frames(truth, 200, 211)
    fill_whole_frames(gappy, [(200, 211)])
    start = time.perf_counter()
    for _ in range(3):
        fill_whole_frames(gappy, [(200, 211)])
    assert (time.perf_counter() - start) / 3 < 0.5  # generous: loaded CI machines; ~10 ms idle


# -- real data ----------------------------------------------------------------------------------------
def test_real_trial_window_better_than_pchip():
    trial = markerfill.load(shared_file("cmu/135_02.c3d")).in_mm()
    rng = np.random.default_rng(2022)
    errs, base = [], []
    for _ in range(6):
        start = int(rng.integers(0, trial.n_frames - 400))
        truth = trial.select_frames(start, start + 400)
        first = int(rng.integers(1, 400 - 12))
        gappy = punch_frames(truth, first, first + 11)
        rows = np.arange(first, first + 12)
        errs.append(e3d(fill_whole_frames(gappy, [(first, first + 11)]), truth.positions, rows))
        base.append(e3d(pchip_estimate(gappy), truth.positions, rows))
    assert np.mean(errs) < 0.8 * np.mean(base), (errs, base)


def test_closed_form_equals_the_eigenvector_form():
    truth = make_trial(n_frames=300, seed=15, noise_mm=0.3)
    gappy = punch_frames(truth, 140, 149)
    fast = fill_whole_frames(gappy, [(140, 149)], ridge=1e-6)
    slow = fill_whole_frames(gappy, [(140, 149)], ridge=1e-6, k=10_000)  # every eigenvector, eigh path
    np.testing.assert_allclose(fast[140:150], slow[140:150], atol=1e-6)


def test_long_run_in_a_long_trial_stays_bounded_and_finite():
    truth = make_trial(n_frames=3000, seed=16)
    gappy = punch_frames(truth, 1000, 1199)  # 200 whole frames: one span mask, not 200
    gappy.positions[2500:2503] = np.nan
    start = time.perf_counter()
    est = fill_whole_frames(gappy, [(1000, 1199), (2500, 2502)])
    assert time.perf_counter() - start < 10
    assert np.isfinite(est[1000:1200]).all() and np.isfinite(est[2500:2503]).all()
    assert e3d(est, truth.positions, np.arange(2500, 2503)) < 1.0


def test_bad_runs_and_parameters_are_errors():
    gappy = punch_frames(sinusoid_trial(n_frames=50), 10, 12)
    with pytest.raises(ValueError, match="run"):
        fill_whole_frames(gappy, [(12, 10)])
    with pytest.raises(ValueError, match="run"):
        fill_whole_frames(gappy, [(45, 50)])
    with pytest.raises(TypeError, match="sigmaa"):
        fill_whole_frames(gappy, [(10, 12)], sigmaa=3.0)
    assert np.isnan(fill_whole_frames(gappy, [])).all()


def test_unlabelled_points_are_carried_not_filled():
    truth = sinusoid_trial(seed=17)
    labels = list(truth.labels)
    labels[0] = "*0"
    trial = Trial(truth.positions.copy(), labels, truth.rate, "mm")
    trial.positions[100:104, 1:] = np.nan  # whole frames for the labelled markers; *0 still seen
    est = fill_whole_frames(trial, [(100, 103)])
    assert np.isnan(est[:, 0]).all()
    assert np.abs(est[100:104, 1:] - truth.positions[100:104, 1:]).max() < 1e-3


def test_self_weight_zero_equals_training_only():
    truth = make_trial(n_frames=300, seed=18, noise_mm=0.2)
    train = [make_trial(n_frames=300, seed=19, noise_mm=0.2)]
    gappy = punch_frames(truth, 120, 127)
    zero = fill_whole_frames(gappy, [(120, 127)], train, self_weight=0.0)
    alone = fill_whole_frames(gappy, [(120, 127)], train, use_self=False)
    np.testing.assert_allclose(zero[120:128], alone[120:128], atol=1e-6)
    with pytest.raises(ValueError, match="self_weight"):
        get_method("lwpca-frames", self_weight=-1.0)


def test_vanishing_ridge_still_finite():
    truth = make_trial(n_frames=200, seed=20)
    gappy = punch_frames(truth, 80, 91)
    for ridge in (1e-30, 0.0):
        est = fill_whole_frames(gappy, [(80, 91)], ridge=ridge)
        assert np.isfinite(est[80:92]).all()


def test_marker_gap_at_the_trial_edge_is_held_not_extrapolated():
    """A long marker gap touching the first frame is bridged by holding, not by PCHIP's
    extrapolation (which ran off by metres on 380-frame edge gaps in the benchmark)."""
    truth = make_trial(n_frames=400, seed=3)
    gappy = truth.copy()
    gappy.positions[0:380, 5] = np.nan
    filled, _ = fill(gappy, "lwpca-frames")
    held = truth.positions[380, 5]
    np.testing.assert_array_equal(filled.positions[0:380, 5], np.broadcast_to(held, (380, 3)))
    # no worse than the body's own excursion over the window (metres would be far beyond it)
    span = np.ptp(truth.positions[:, 5], axis=0).max()
    assert np.linalg.norm(filled.positions[0:380, 5] - truth.positions[0:380, 5], axis=-1).max() <= 2 * span


def test_real_gaps_next_to_whole_frames_do_not_blow_up():
    """Eb015pr (real gaps): whole frames 393-395 next to markers whose own gaps run to the
    window's end once gave 8 m errors (prefilled samples amplified by the predictor); the
    bridge guard keeps the fill within millimetres of the truth, like PCHIP.  (LFT2's piece
    393-399 runs to the window's end and is left: at 396 its fill sits 141 mm from LFT1, observed
    42-56 mm from it; its error at 395 was 98 mm.  Errors are over the samples written.)"""
    from markerfill.bench import protocol

    trial = markerfill.load(shared_file("gait/Eb015pr.c3d")).in_mm()
    case = protocol.make_case(trial, "gait/Eb015pr.c3d", "F3", "self", 10, 2298072371, {})
    scored = case.mask
    errs = {}
    for method in ("lwpca-frames", "pchip"):
        filled, _ = fill(case.gappy, method)
        written = scored & ~np.isnan(filled.positions).any(axis=-1)
        assert written.sum() >= 0.9 * scored.sum(), method
        errs[method] = np.linalg.norm(filled.positions[written] - case.truth[written], axis=-1).mean()
    assert errs["lwpca-frames"] < 2 * errs["pchip"] + 1.0, errs


def test_gram_by_blocks_equals_the_gram_of_every_window():
    """_source_gram sums the complete windows of columns with their own gaps block by block
    (memory); the sum is that of every window's outer product, up to rounding."""
    from markerfill.methods.frames import _source_gram

    rng = np.random.default_rng(3)
    src = np.cumsum(rng.normal(size=(400, 30)), axis=0)
    for j in range(30):  # gaps of their own in every column, so every column is irregular
        a = rng.integers(0, 380)
        src[a: a + rng.integers(1, 20), j] = np.nan
    length, first, last = 25, 10, 300
    gram, n_cols = _source_gram(src, length, first, last)
    windows = [src[s: s + length, c] for s in range(first, last + 1) for c in range(30)]
    windows = np.array([w for w in windows if np.isfinite(w).all()])
    assert n_cols == len(windows)
    assert np.allclose(gram, windows.T @ windows, rtol=1e-12, atol=1e-9)


def test_bridge_of_some_columns_equals_the_bridge_of_their_copy():
    from markerfill.methods.frames import _bridge

    rng = np.random.default_rng(4)
    data = np.cumsum(rng.normal(size=(200, 9)), axis=0)
    data[50:80, 2] = np.nan
    data[:20, 5] = np.nan
    data[150:, 7] = np.nan
    cols, rows = np.array([2, 5, 7]), np.arange(40, 190)
    assert np.allclose(_bridge(data, rows, cols), _bridge(data[:, cols], rows), rtol=0, atol=1e-12, equal_nan=True)


def test_windows_view_is_sliding_window_view_and_needs_c_order():
    from numpy.lib.stride_tricks import sliding_window_view

    from markerfill.methods.frames import _strided, _windows

    a = np.arange(60.0).reshape(12, 5)
    np.testing.assert_array_equal(_windows(a, 4), sliding_window_view(a, 4, axis=0))
    with pytest.raises(ValueError, match="C-contiguous"):
        _strided(np.asfortranarray(a), (2, 2), (1, 1))
    with pytest.raises(ValueError, match="C-contiguous"):
        _windows(a[:, [0, 2]], 3)  # (a fancy index along columns is laid out in Fortran order)


def test_gram_with_hidden_rows_is_the_gram_of_the_masked_copy():
    """Rows hidden by mask give the bits of the same rows NaN (no masked copy of the trial);
    a window with no complete column gives no Gram at all."""
    from markerfill.methods.frames import _source_gram

    rng = np.random.default_rng(5)
    src = np.cumsum(rng.normal(size=(300, 20)), axis=0)
    src[200:230, 3:6] = np.nan  # irregular columns too
    hidden = np.zeros(300, bool)
    hidden[100:112] = True
    masked = src.copy()
    masked[hidden] = np.nan
    got, n_got = _source_gram(src, 40, 0, 260, hidden=hidden)
    want, n_want = _source_gram(masked, 40, 0, 260)
    assert n_got == n_want > 0
    assert got.tobytes() == want.tobytes()
    assert np.array_equal(got, got.T)
    hidden[::30] = True  # every window of 40 frames holds a hidden row
    assert _source_gram(src, 40, 0, 260, hidden=hidden) == (None, 0)


def test_mirror_upper_and_rank_one_centring():
    """The lower triangle mirrored from the upper in blocks; the de-meaning P G Pᵀ by rank-one
    terms equals the dense product up to rounding and is exactly symmetric."""
    from markerfill.methods.frames import _Group, _gram, _mirror_upper

    rng = np.random.default_rng(6)
    a = rng.normal(size=(37, 37))
    want = np.triu(a) + np.triu(a, 1).T
    _mirror_upper(a, budget=64)
    assert a.tobytes() == want.tobytes()
    src = np.cumsum(rng.normal(size=(400, 12)), axis=0)
    missing = np.zeros(50, bool)
    missing[20:26] = True
    g = _Group(100, 149, missing)
    p = {**FRAME_DEFAULTS}
    got, n = _gram([(src, None)], g, p, 0)
    assert n > 0 and np.array_equal(got, got.T)
    from markerfill.methods.frames import _source_gram, _start_range

    raw, count = _source_gram(src, 50, *_start_range(400, 50, 100, int(p["reach"])))
    raw *= p["self_weight"] / count
    obs = ~missing
    centre = np.eye(50) - np.outer(np.ones(50), obs / obs.sum())
    np.testing.assert_allclose(got, centre @ raw @ centre.T, rtol=1e-9, atol=1e-9 * np.abs(raw).max())


def test_bridge_with_hidden_rows_is_the_bridge_of_the_masked_copy():
    from markerfill.methods.frames import _bridge

    rng = np.random.default_rng(7)
    data = np.cumsum(rng.normal(size=(200, 9)), axis=0)
    data[50:80, 2] = np.nan
    hidden = np.zeros(200, bool)
    hidden[120:140] = True
    masked = data.copy()
    masked[hidden] = np.nan
    rows = np.arange(110, 150)
    assert _bridge(data, rows, hidden=hidden).tobytes() == _bridge(masked, rows).tobytes()
