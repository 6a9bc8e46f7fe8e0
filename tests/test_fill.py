"""Semantics of ``markerfill.fill``: what is written, what is left, and what is never touched."""

import numpy as np
import pytest

import markerfill
from markerfill import Trial, fill, find_gaps
from markerfill.filling import align_training
from markerfill.synthetic import make_trial, punch_gaps


def gappy_trial(n_frames=300, n_gaps=8, seed=0, margin=1):
    truth = make_trial(n_frames=n_frames, seed=seed)
    gappy, mask = punch_gaps(truth, n_gaps, 5, 40, rng=seed + 100, margin=margin)
    return truth, gappy, mask


def with_gap(trial, label, first, last):
    out = trial.copy()
    i = out.index(label)
    out.positions[first : last + 1, i] = np.nan
    if out.residuals is not None:
        out.residuals[first : last + 1, i] = np.nan
    return out


def snapshot(trial):
    return (trial.positions.copy(), None if trial.residuals is None else trial.residuals.copy(),
            list(trial.labels), trial.rate, trial.unit, trial.first_frame)


def unchanged(trial, snap):
    pos, res, labels, rate, unit, first = snap
    return (np.array_equal(trial.positions, pos, equal_nan=True)
            and (res is None or np.array_equal(trial.residuals, res, equal_nan=True))
            and trial.labels == labels and trial.rate == rate and trial.unit == unit
            and trial.first_frame == first)


METHODS = sorted(markerfill.available_methods())


@pytest.mark.parametrize("name", METHODS)
def test_observed_samples_and_input_untouched_by_every_method(name):
    truth, gappy, mask = gappy_trial(n_frames=150, n_gaps=5)
    cls = markerfill.available_methods()[name]
    train = [make_trial(n_frames=150, seed=9)] if cls.uses_training else []
    snap = snapshot(gappy)
    filled, report = fill(gappy, name, train)
    assert unchanged(gappy, snap)
    observed = ~gappy.missing
    assert np.array_equal(filled.positions[observed], gappy.positions[observed])
    assert np.array_equal(filled.residuals[observed], gappy.residuals[observed])
    # filled samples carry the C3D "interpolated" residual 0; samples left missing stay NaN
    now = mask & ~filled.missing
    assert np.all(filled.residuals[now] == 0.0)
    assert np.isnan(filled.residuals[mask & filled.missing]).all()
    assert report.n_gaps == len(find_gaps(gappy)) == 5


def test_fills_interior_gaps_close_to_truth():
    truth, gappy, mask = gappy_trial()
    filled, report = fill(gappy, "pchip")
    assert not filled.missing.any()
    assert report.n_filled == report.n_gaps == 8 and report.n_left == 0
    assert report.frames_filled == int(mask.sum())
    err = np.linalg.norm(filled.positions[mask] - truth.positions[mask], axis=1)
    assert err.mean() < 50  # mm: short gaps in smooth motion


def test_max_gap_leaves_longer_gaps_missing():
    trial = make_trial(n_frames=200)
    gappy = with_gap(with_gap(trial, "LKNE", 50, 59), "RKNE", 100, 140)  # 10 and 41 frames
    filled, report = fill(gappy, "linear", max_gap=10)
    k, r = trial.index("LKNE"), trial.index("RKNE")
    assert not filled.missing[:, k].any()
    assert filled.missing[100:141, r].all()
    statuses = {o.gap.label: o.status for o in report.outcomes}
    assert statuses["LKNE"] == "filled" and "max_gap" in statuses["RKNE"]
    with pytest.raises(ValueError, match="max_gap"):
        fill(gappy, "linear", max_gap=0)


def test_max_gap_also_caps_a_marker_missing_throughout():
    trial = make_trial(n_frames=50)
    gappy = with_gap(trial, "C7", 0, 49)
    train = [make_trial(n_frames=50, seed=3)]
    for name, cls in markerfill.available_methods().items():
        filled, report = fill(gappy, name, train if cls.uses_training else [], max_gap=10)
        assert filled.missing[:, trial.index("C7")].all(), name
        assert "max_gap" in report.outcomes[0].status


def test_edge_policies():
    trial = make_trial(n_frames=200)
    gappy = with_gap(with_gap(trial, "LWRA", 0, 19), "RWRA", 180, 199)
    a, b = trial.index("LWRA"), trial.index("RWRA")

    left, report = fill(gappy, "linear", edge="leave")
    assert left.missing[:20, a].all() and left.missing[180:, b].all()
    assert all(o.status.startswith("left") and "edge" in o.status for o in report.outcomes)

    held, _ = fill(gappy, "linear", edge="hold")
    assert np.array_equal(held.positions[:20, a], np.repeat(trial.positions[20:21, a], 20, axis=0))
    assert np.array_equal(held.positions[180:, b], np.repeat(trial.positions[179:180, b], 20, axis=0))

    extra, _ = fill(gappy, "linear", edge="extrapolate")
    assert np.isfinite(extra.positions[:20, a]).all() and np.isfinite(extra.positions[180:, b]).all()
    assert not np.allclose(extra.positions[:20, a], held.positions[:20, a])
    # linear extrapolation continues the first observed segment's line
    slope = trial.positions[21, a] - trial.positions[20, a]
    assert np.allclose(extra.positions[19, a], trial.positions[20, a] - slope)

    with pytest.raises(ValueError, match="edge"):
        fill(gappy, "linear", edge="mirror")
    # the default is the method's own
    default, _ = fill(gappy, "linear")
    cls = markerfill.available_methods()["linear"]
    same, _ = fill(gappy, "linear", edge=cls.default_edge)
    assert default.equals(same)


def test_interior_gaps_do_not_depend_on_edge_policy():
    trial = make_trial(n_frames=200)
    gappy = with_gap(with_gap(trial, "LWRA", 0, 19), "LANK", 60, 80)
    i = trial.index("LANK")
    runs = [fill(gappy, "pchip", edge=e)[0].positions[60:81, i] for e in ("leave", "hold", "extrapolate")]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[1], runs[2])


def test_markers_selection():
    truth, gappy, mask = gappy_trial(n_gaps=12)
    cols = np.flatnonzero(mask.any(axis=0))
    chosen = [gappy.labels[c] for c in cols[:2]]
    filled, report = fill(gappy, "pchip", markers=chosen)
    for c in cols:
        if gappy.labels[c] in chosen:
            assert not filled.missing[:, c].any()
        else:
            assert np.array_equal(filled.missing[:, c], gappy.missing[:, c])
    assert any(o.status == "left: marker not selected" for o in report.outcomes)
    one, _ = fill(gappy, "pchip", markers=chosen[0])  # one label as a plain string
    assert not one.missing[:, cols[0]].any()
    with pytest.raises(ValueError, match="NOPE"):
        fill(gappy, "pchip", markers=["NOPE"])


def test_marker_missing_throughout_is_left_with_a_note():
    trial = make_trial(n_frames=120)
    gappy = with_gap(with_gap(trial, "T10", 0, 119), "LKNE", 30, 40)
    for name, cls in markerfill.available_methods().items():
        if cls.uses_training:
            continue
        filled, report = fill(gappy, name)
        assert filled.missing[:, trial.index("T10")].all(), name
        assert not filled.missing[:, trial.index("LKNE")].any(), name
        assert any("T10" in n and "missing throughout" in n for n in report.notes), name
        assert report.n_left == 1


def test_one_frame_trial():
    trial = make_trial(n_frames=1)
    gappy = with_gap(trial, "STRN", 0, 0)
    for name, cls in markerfill.available_methods().items():
        if cls.uses_training:
            continue
        filled, report = fill(gappy, name)
        assert filled.positions.shape == (1, 41, 3)
        assert filled.missing[0, trial.index("STRN")]  # nothing to interpolate from: left
        assert np.array_equal(filled.positions[~gappy.missing], trial.positions[~gappy.missing])
        assert report.n_gaps == 1 and report.n_left == 1
    same, report = fill(trial, "linear")
    assert same.equals(trial) and report.n_gaps == 0


def test_trial_without_gaps_is_copied():
    trial = make_trial(n_frames=100)
    filled, report = fill(trial, "pchip")
    assert filled.equals(trial) and filled is not trial
    assert filled.positions is not trial.positions
    assert np.array_equal(filled.residuals, trial.residuals)
    assert report.n_gaps == 0 and report.frames_filled == 0 and report.notes == []


def test_unknown_option_is_an_error():
    _, gappy, _ = gappy_trial()
    with pytest.raises(ValueError, match="no parameter 'smoothness'"):
        fill(gappy, "pchip", smoothness=3)
    with pytest.raises(ValueError, match="unknown method"):
        fill(gappy, "no-such-method")


def test_unlabelled_points_are_never_filled():
    truth, gappy, mask = gappy_trial(n_frames=120, n_gaps=3)
    extra = np.repeat(truth.positions[:, :1], 2, axis=1).copy()
    extra[50:60, 0] = np.nan
    extra[90:110, 1] = np.nan
    trial = Trial(np.concatenate([gappy.positions, extra], axis=1), gappy.labels + ["*0", ""], gappy.rate)
    for name, cls in markerfill.available_methods().items():
        train = [make_trial(n_frames=120, seed=5)] if cls.uses_training else []
        filled, report = fill(trial, name, train)
        assert np.isnan(filled.positions[50:60, 41]).all(), name
        assert np.isnan(filled.positions[90:110, 42]).all(), name
        assert np.array_equal(filled.positions[:, 41:], trial.positions[:, 41:], equal_nan=True), name
        assert all(o.gap.marker < 41 for o in report.outcomes)


def test_units_other_than_mm():
    truth, gappy, mask = gappy_trial(n_frames=200)
    in_m = Trial(gappy.positions / 1000.0, gappy.labels, gappy.rate, "m", residuals=gappy.residuals)
    filled_mm, _ = fill(gappy, "pchip")
    filled_m, _ = fill(in_m, "pchip")
    assert filled_m.unit == "m"
    assert np.array_equal(filled_m.positions[~mask], in_m.positions[~mask])  # never rescaled
    assert np.allclose(filled_m.positions[mask] * 1000.0, filled_mm.positions[mask], rtol=0, atol=1e-6)


def test_training_alignment_by_label_and_prefix():
    trial = make_trial(n_frames=50, seed=1)
    other = make_trial(n_frames=80, seed=2)
    order = np.random.default_rng(0).permutation(41)[:-3]  # shuffled, and 3 markers absent
    shuffled = Trial(other.positions[:, order] / 1000.0, [f"subj:{other.labels[i]}" for i in order],
                     other.rate, "m")
    (aligned,) = align_training(trial, [shuffled])
    assert aligned.labels == trial.labels and aligned.unit == "mm"
    assert aligned.positions.shape == (80, 41, 3)
    present = sorted(order)
    assert np.allclose(aligned.positions[:, present], other.positions[:, present], rtol=0, atol=1e-9)
    absent = sorted(set(range(41)) - set(order))
    assert np.isnan(aligned.positions[:, absent]).all()
    stranger = Trial(other.positions[:, :2], ["X1", "X2"], other.rate)
    with pytest.raises(ValueError, match="shares no marker"):
        align_training(trial, [stranger])


def test_training_given_to_a_method_that_ignores_it_warns():
    _, gappy, _ = gappy_trial(n_frames=100, n_gaps=2)
    with pytest.warns(UserWarning, match="does not use training"):
        _, report = fill(gappy, "linear", [make_trial(n_frames=100, seed=4)])
    assert any("ignored" in n for n in report.notes)


@pytest.mark.parametrize("name", [n for n, c in markerfill.available_methods().items() if c.uses_training])
def test_training_trials_in_another_column_order_give_the_same_fill(name):
    truth, gappy, mask = gappy_trial(n_frames=150, n_gaps=3)
    train = make_trial(n_frames=150, seed=11)
    order = np.random.default_rng(1).permutation(41)
    shuffled = Trial(train.positions[:, order], [train.labels[i] for i in order], train.rate)
    a, _ = fill(gappy, name, [train])
    b, _ = fill(gappy, name, [shuffled])
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
