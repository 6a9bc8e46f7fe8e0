"""One contract, every registered method (methods added later are covered automatically).

Each case is a 240-frame synthetic trial with five interior gaps, small enough that the file
runs in seconds; the fill through ``markerfill.fill`` is computed once per method and shared.
"""

import numpy as np
import pytest

import markerfill
from markerfill import fill, find_gaps
from markerfill.methods import FillMethod, Filled, get_method
from markerfill.synthetic import make_trial, punch_gaps

METHODS = markerfill.available_methods()
NAMES = sorted(METHODS)


@pytest.fixture(scope="module")
def case():
    truth = make_trial(n_frames=240, seed=21, noise_mm=0.2)
    gappy, mask = punch_gaps(truth, 5, 10, 40, rng=21)
    train = make_trial(n_frames=240, seed=22, noise_mm=0.2)
    return truth, gappy, mask, train


def training_for(name, case):
    return [case[3]] if METHODS[name].uses_training else []


def test_registry_is_not_empty_and_names_match():
    assert {"linear", "pchip", "spline"} <= set(NAMES)
    for name, cls in METHODS.items():
        assert issubclass(cls, FillMethod) and cls.name == name
        assert cls.summary, f"{name} has no summary for 'markerfill methods'"
        assert cls.default_edge in ("leave", "hold", "extrapolate")


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_defaults_construct_validate_and_reject_unknown_params(name):
    cls = METHODS[name]
    method = cls()
    method.validate()  # the defaults obey the method's own rules
    assert set(cls.parameter_constraints) <= set(cls.param_names())
    assert set(method.get_params()) == set(cls.param_names())
    with pytest.raises(ValueError, match="no parameter"):
        get_method(name, no_such_parameter=1)


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_fill_contract(name, case):
    truth, gappy, mask, _ = case
    training = training_for(name, case)
    gaps = list(find_gaps(gappy))
    snap_trial = gappy.positions.copy()
    snap_train = [t.positions.copy() for t in training]
    gaps_before = list(gaps)

    result = get_method(name).fill(gappy.in_mm(), gaps, training)
    assert isinstance(result, Filled)
    assert result.positions.shape == gappy.positions.shape
    assert result.positions.dtype == np.float64
    if result.confidence is not None:
        assert result.confidence.shape == gappy.positions.shape[:2]
    # values only at the requested gap samples, NaN elsewhere (observed samples are not the
    # method's to give), finite wherever it gives a value
    assert np.isnan(result.positions[~mask]).all()
    given = ~np.isnan(result.positions).any(axis=2)
    assert np.isfinite(result.positions[given]).all()
    assert given[mask].mean() > 0.9, "fills most of the short interior gaps"
    err = np.linalg.norm(result.positions[mask & given] - truth.positions[mask & given], axis=1)
    assert err.mean() < 100, "a fill within 10 cm of the truth on short gaps"
    # the inputs are not modified
    assert np.array_equal(gappy.positions, snap_trial, equal_nan=True)
    assert all(np.array_equal(t.positions, s, equal_nan=True) for t, s in zip(training, snap_train))
    assert gaps == gaps_before


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_through_fill_observed_untouched_and_deterministic(name, case):
    truth, gappy, mask, _ = case
    training = training_for(name, case)
    a, report_a = fill(gappy, name, training)
    b, report_b = fill(gappy, name, training)
    assert np.array_equal(a.positions, b.positions, equal_nan=True)  # bit-identical runs
    assert np.array_equal(a.positions[~mask], gappy.positions[~mask])
    assert np.array_equal(a.residuals[~mask], gappy.residuals[~mask])
    done = mask & ~a.missing
    assert np.isfinite(a.positions[done]).all()
    assert report_a.frames_filled == int(done.sum()) == report_b.frames_filled
    assert report_a.method == name


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_only_requested_gaps_are_filled(name, case):
    truth, gappy, mask, _ = case
    training = training_for(name, case)
    gaps = list(find_gaps(gappy))
    chosen = gaps[:2]
    result = get_method(name).fill(gappy.in_mm(), chosen, training)
    wanted = np.zeros_like(mask)
    for g in chosen:
        wanted[g.first : g.stop, g.marker] = True
    assert np.isnan(result.positions[~wanted]).all()



@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_hard_cases_do_not_break_the_contract(name, case):
    """Whole missing frames, gaps at both ends, a marker missing throughout, all at once."""
    truth, gappy, mask, train = case
    hard = gappy.copy()
    hard.positions[100:106] = np.nan  # six whole frames
    hard.positions[:12, hard.index("LFHD")] = np.nan  # touches the first frame
    hard.positions[-9:, hard.index("RTOE")] = np.nan  # touches the last frame
    hard.positions[:, hard.index("T10")] = np.nan  # missing throughout
    training = training_for(name, case)
    snap = hard.positions.copy()
    filled, report = fill(hard, name, training, edge="extrapolate")
    assert np.array_equal(hard.positions, snap, equal_nan=True)
    observed = ~hard.missing
    assert np.array_equal(filled.positions[observed], hard.positions[observed])
    done = hard.missing & ~filled.missing
    assert np.isfinite(filled.positions[done]).all()
    assert report.frames_filled == int(done.sum())
    assert report.n_gaps == len(find_gaps(hard))
    if not training:
        assert filled.missing[:, hard.index("T10")].all()  # nothing to learn it from
