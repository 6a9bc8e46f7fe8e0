"""The acceptance step: plausibility checks, fallbacks, constraints (constraints.py, acceptance.py)."""

import numpy as np
import pytest

from markerfill import fill
from markerfill.acceptance import Accepted, accept, interpolate_piece, rigid_fill
from markerfill.constraints import (apply_constraints, check_piece, hard_guard, observed_ranges,
                                    plausibility_counts, split_gap)
from markerfill.gaps import Gap, find_gaps
from markerfill.methods.base import FillMethod, Filled
from markerfill.synthetic import make_trial


class _Wild(FillMethod):
    """A method that fills every gap with a fixed value (for the acceptance step's tests)."""

    name = "wild-test"

    def __init__(self, value=5000.0):
        self.value = value

    def fill(self, trial, gaps, training=()):
        out = Filled.empty(trial)
        for g in gaps:
            out.positions[g.first: g.stop, g.marker] = self.value
        return out


def _gappy(seed=3, first=200, last=259, marker=5):
    truth = make_trial(n_frames=500, seed=seed)
    gappy = truth.copy()
    gappy.positions[first: last + 1, marker] = np.nan
    return truth, gappy


def test_true_values_pass_every_check():
    truth, gappy = _gappy()
    ranges = observed_ranges(gappy.positions, gappy.fillable)
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    assert check_piece(ctx, 5, 200, 259, ranges) is None


@pytest.mark.parametrize("shift, what", [((0, 0, 5000.0), "volume"), ((80.0, 0, 0), "step")])
def test_implausible_fills_are_caught(shift, what):
    truth, gappy = _gappy()
    ranges = observed_ranges(gappy.positions, gappy.fillable)
    ctx = np.where(np.isnan(gappy.positions), truth.positions, gappy.positions)
    ctx[200:260, 5] += np.asarray(shift)
    reason = check_piece(ctx, 5, 200, 259, ranges)
    assert reason is not None
    assert ("volume" in reason) if what == "volume" else ("step" in reason or "rigid" in reason)


def test_hard_guard_refuses_non_finite_and_huge_values():
    v = np.array([[1.0, 2.0, 3.0], [np.inf, 0, 0], [3.4e38, 0, 0], [np.nan, 0, 0]])
    assert hard_guard(v).tolist() == [True, False, False, False]


def test_wild_fill_is_replaced_by_a_fallback_or_left_and_said():
    truth, gappy = _gappy()
    filled, report = fill(gappy, _Wild())
    (o,) = report.outcomes
    assert o.pieces and all(p.model != "wild-test" for p in o.pieces)
    assert all(p.reason and "wild-test:" in p.reason for p in o.pieces)
    # whatever was written is plausible: inside the volume, no big jumps
    counts = plausibility_counts(gappy.positions, filled.positions)
    assert counts["outside"] == 0 and counts["jumps"] == 0
    assert o.as_dict(1)["pieces"][0]["why"].startswith("wild-test:")
    # the rigid fallback is near the truth on a rigid body
    if o.filled_by == "rigid":
        err = np.linalg.norm(filled.positions[200:260, 5] - truth.positions[200:260, 5], axis=1)
        assert err.mean() < 30


def test_non_finite_values_are_never_written():
    truth, gappy = _gappy()
    filled, report = fill(gappy, _Wild(np.inf), checks=False)
    assert not np.isinf(filled.positions).any()
    (o,) = report.outcomes
    assert all("wild-test: non-finite" in p.reason for p in o.pieces)  # replaced by a fallback or left
    assert o.filled_by != "wild-test"


def test_accept_keeps_plausible_fills_bit_identical():
    truth, gappy = _gappy()
    gaps = list(find_gaps(gappy))
    vals = np.where(np.isnan(gappy.positions), truth.positions, np.nan)
    got = accept(gappy, vals, list(gaps), _Wild())
    assert isinstance(got, Accepted)
    assert np.array_equal(got.values[200:260, 5], truth.positions[200:260, 5])
    assert [p.model for p in got.pieces[gaps[0]]] == ["wild-test"]


def test_fallback_fills_are_close_to_the_truth():
    truth, gappy = _gappy()
    ctx = gappy.positions.copy()
    rig = rigid_fill(gappy.positions, ctx, 5, 200, 259)
    assert rig is not None and np.linalg.norm(rig - truth.positions[200:260, 5], axis=1).mean() < 30
    short_truth, short = _gappy(first=300, last=305)
    inter = interpolate_piece(short.positions.copy(), 5, 300, 305)
    assert np.linalg.norm(inter - short_truth.positions[300:306, 5], axis=1).max() < 10


def test_split_gap_cuts_where_other_markers_change():
    miss = np.zeros((100, 3), bool)
    miss[10:90, 0] = True
    miss[40:70, 1] = True
    assert split_gap(miss, 0, 10, 89, 10) == [(10, 39), (40, 69), (70, 89)]
    assert split_gap(miss, 0, 10, 89, 31) == [(10, 89)] or len(split_gap(miss, 0, 10, 89, 31)) < 3


def test_continuity_removes_the_edge_jumps_and_segments_keep_distances_in_range():
    truth, gappy = _gappy()
    g = Gap(5, 200, 259, gappy.labels[5])
    vals = np.full(gappy.positions.shape, np.nan)
    vals[200:260, 5] = truth.positions[200:260, 5] + np.array([40.0, 0, 0])
    moved = apply_constraints(gappy.positions, vals, [g], ["continuity"])
    assert moved[g]["continuity"]["max"] > 30
    assert np.linalg.norm(vals[200, 5] - truth.positions[200, 5]) < 5
    assert np.linalg.norm(vals[259, 5] - truth.positions[259, 5]) < 5
    ranges = observed_ranges(gappy.positions, gappy.fillable)
    vals2 = np.full(gappy.positions.shape, np.nan)
    vals2[200:260, 5] = truth.positions[200:260, 5] + np.array([0, 0, 60.0])
    moved2 = apply_constraints(gappy.positions, vals2, [g], ["segments"], ranges)
    ctx = np.where(np.isnan(gappy.positions), vals2, gappy.positions)
    for c, k in enumerate(ranges.neighbours[5]):
        if k >= 0:
            d = np.linalg.norm(ctx[200:260, 5] - ctx[200:260, k], axis=1)
            assert d.min() >= ranges.dist_lo[5, c] - 1.0 and d.max() <= ranges.dist_hi[5, c] + 1.0
    assert g in moved2 and moved2[g]["segments"]["max"] > 0
    with pytest.raises(ValueError, match="unknown constraint"):
        apply_constraints(gappy.positions, vals, [g], ["smooth"])


def test_fill_constraints_option_reports_moves():
    truth, gappy = _gappy()
    _, report = fill(gappy, "pca-r2", constraints="continuity,segments")
    d = report.outcomes[0].as_dict(1)
    assert set(d.get("constraints_mm", {})) <= {"continuity", "segments"}
    with pytest.raises(ValueError):
        fill(gappy, "pca-r2", constraints=("nope",))


def test_plausibility_counts_counts_outside_and_jumps():
    truth, gappy = _gappy()
    filled = truth.copy()
    assert plausibility_counts(gappy.positions, filled.positions)["bad_fraction"] == 0.0
    filled.positions[230, 5] += 5000.0
    c = plausibility_counts(gappy.positions, filled.positions)
    assert c["outside"] == 1 and c["jumps"] >= 1 and c["filled"] == 60


def test_cli_constraints_option_and_filled_by_column(tmp_path):
    from io import StringIO

    import markerfill
    from markerfill.cli import Environment, program

    truth, gappy = _gappy()
    src = tmp_path / "gappy.npz"
    markerfill.save(gappy, src)

    def run(*argv):
        env = Environment(stdout=StringIO(), stderr=StringIO())
        return program([str(a) for a in argv], env), env.stdout.getvalue(), env.stderr.getvalue()

    code, out, _ = run("fill", src, "-o", tmp_path / "out.npz", "--method", "pca-r2",
                       "--constraints", "continuity,segments", "--report", tmp_path / "r.json")
    assert code == 0 and "filled by" in out and "pca-r2" in out
    import json

    detail = json.loads((tmp_path / "r.json").read_text())["details"][0]
    assert detail["filled_by"] and "pieces" in detail
    code, _, err = run("fill", src, "-o", tmp_path / "out2.npz", "--constraints", "smooth")
    assert code != 0 and "smooth" in err


def test_strict_steps_hold_the_check_to_the_bench_rule(monkeypatch):
    """STRICT_STEPS: the speed limit is the one plausibility_counts counts jumps by."""
    from markerfill import constraints

    rng = np.random.default_rng(5)
    pos = np.cumsum(rng.normal(0, 1.0, size=(300, 4, 3)), axis=0)
    pos[:, 3] *= 0.05  # a slow marker: its own largest step is far below the pooled one
    pos[100:120, 3] = np.nan
    ranges = constraints.observed_ranges(pos)
    own = constraints.max_observed_steps(pos)[3]
    monkeypatch.setattr(constraints, "STRICT_STEPS", True)
    assert ranges.step_limit(3) == pytest.approx(constraints.STEP_FACTOR * own)
    monkeypatch.setattr(constraints, "STRICT_STEPS", False)
    assert ranges.step_limit(3) >= constraints.STEP_FACTOR * own


class _Spiky(FillMethod):
    """The true values of every gap but for a 6-frame spike 400 mm off (a fill that is right but
    for one short stretch), with a small estimated error."""

    name = "spiky-test"

    def __init__(self, truth, at=(300, 306)):
        self.truth, self.at = truth, at

    def fill(self, trial, gaps, training=()):
        out = Filled.empty(trial)
        for g in gaps:
            out.positions[g.first: g.stop, g.marker] = self.truth.positions[g.first: g.stop, g.marker]
        out.positions[self.at[0]: self.at[1], 5] += (400.0, 0.0, 0.0)
        out.confidence = np.where(np.isnan(trial.positions).any(axis=2), 2.0, np.nan)  # sure of itself (mm)
        return out


def test_a_fill_wrong_on_one_short_stretch_is_re_solved_there_only():
    truth, gappy = _gappy(first=150, last=449)
    filled, report = fill(gappy, _Spiky(truth))
    (o,) = report.outcomes
    assert o.status == "filled"
    repaired = [p for p in o.pieces if p.model != "spiky-test"]
    assert repaired and all("re-solved on these frames only" in p.reason for p in repaired)
    kept = [p for p in o.pieces if p.model == "spiky-test"]
    # the method's values outside the repaired stretch are written bit for bit
    for p in kept:
        assert np.array_equal(filled.positions[p.first: p.last + 1, 5], truth.positions[p.first: p.last + 1, 5])
    # the stretch re-solved covers the spike and is a small part of the piece
    assert min(p.first for p in repaired) <= 300 and max(p.last for p in repaired) >= 305
    assert sum(p.last - p.first + 1 for p in repaired) <= 0.25 * 300
    err = np.linalg.norm(filled.positions[150:450, 5] - truth.positions[150:450, 5], axis=1)
    assert err.max() < 100 and err.mean() < 5
    assert plausibility_counts(gappy.positions, filled.positions)["jumps"] == 0


def test_an_unsure_fill_failing_on_a_stretch_is_not_kept_around_it():
    """The same spike in a fill whose estimate is large: the failure says the whole fill may be off."""
    truth, gappy = _gappy(first=150, last=449)
    spiky = _Spiky(truth)
    plain = spiky.fill

    def unsure(trial, gaps, training=()):
        out = plain(trial, gaps, training)
        out.confidence = np.where(np.isnan(trial.positions).any(axis=2), 60.0, np.nan)
        return out
    spiky.fill = unsure
    filled, report = fill(gappy, spiky)
    (o,) = report.outcomes
    assert all(p.model != "spiky-test" for p in o.pieces)


def _pchip_error_by_scipy(pos, j, length, support=10, count=8):
    """interpolation_error's definition spelled out with one scipy PchipInterpolator per stretch."""
    from scipy.interpolate import PchipInterpolator

    n = pos.shape[0]
    seen = np.isfinite(pos[:, j]).all(axis=1)
    starts = [s for s in range(1, n - length) if seen[s - 1: s + length + 1].all()]
    if not starts:
        return None
    errs = []
    for s in np.array(starts)[np.unique(np.linspace(0, len(starts) - 1, count).round().astype(int))]:
        rows = np.r_[max(0, s - support): s, s + length: min(n, s + length + support)]
        rows = rows[seen[rows]]
        vals = PchipInterpolator(rows, pos[rows, j], axis=0)(np.arange(s, s + length))
        errs.append(np.linalg.norm(vals - pos[s: s + length, j], axis=1).mean())
    return float(np.mean(errs))


@pytest.mark.parametrize("kind", ["walk", "noise", "steps"])
def test_interpolation_error_has_scipys_bits(kind):
    """The validated PCHIP error, all stretches at once, is scipy's PCHIP per stretch bit for bit
    (issue 15: a pure reorganisation), with holes in the support, flat runs and sign changes."""
    from markerfill.acceptance import interpolation_error

    rng = np.random.default_rng({"walk": 1, "noise": 2, "steps": 3}[kind])
    for _ in range(40):
        n = int(rng.integers(6, 300))
        if kind == "walk":
            x = np.cumsum(rng.normal(size=(n, 1, 3)), axis=0) * 10
        elif kind == "noise":
            x = rng.normal(size=(n, 1, 3)) * 100
        else:  # plateaus and exact zero slopes
            x = np.cumsum(rng.integers(-1, 2, size=(n, 1, 3)), axis=0) * 1.0
        x[rng.random(n) < rng.uniform(0, 0.5)] = np.nan
        for length in (1, 3, 12, 40):
            for support in (10, 2):
                got = interpolation_error(x, 0, length, support=support)
                want = _pchip_error_by_scipy(x, 0, length, support=support)
                assert (got is None) == (want is None)
                if got is not None:
                    assert np.float64(got).tobytes() == np.float64(want).tobytes()


def test_interpolate_piece_has_scipys_bits():
    """The PCHIP fill of a piece is scipy's PchipInterpolator through the whole known support,
    bit for bit (issue 15: no scipy import, no pass over the trial)."""
    from scipy.interpolate import PchipInterpolator

    rng = np.random.default_rng(4)
    checked = 0
    for it in range(300):
        n = int(rng.integers(3, 80))
        x = (np.cumsum(rng.normal(size=(n, 2, 3)), axis=0) * 10 if it % 2 else
             np.cumsum(rng.integers(-1, 2, size=(n, 2, 3)), axis=0) * 1.0)
        x[rng.random(n) < 0.3, 1] = np.nan
        a = int(rng.integers(0, n))
        b = int(rng.integers(a, min(n, a + 30)))
        support = int(rng.choice([10, 2, 1]))
        known = np.isfinite(x[:, 1]).all(axis=1)
        left = [r for r in range(a - 1, max(a - 1 - support, -1), -1)]
        right = [r for r in range(b + 1, min(b + 1 + support, n))]
        left = left[: next((i for i, r in enumerate(left) if not known[r]), len(left))]
        right = right[: next((i for i, r in enumerate(right) if not known[r]), len(right))]
        got = interpolate_piece(x, 1, a, b, support)
        if not left or not right:
            assert got is None
            continue
        rows = np.array(left[::-1] + right)
        want = PchipInterpolator(rows, x[rows, 1], axis=0)(np.arange(a, b + 1))
        assert got.tobytes() == want.tobytes()
        checked += 1
    assert checked > 50


def _split_by_scan(missing, first, last, min_len):
    """split_gap's rule as a scan for the shortest piece after every merge."""
    pat = missing[first: last + 1]
    cuts = [0, *(np.flatnonzero((pat[1:] != pat[:-1]).any(axis=1)) + 1).tolist(), last - first + 1]
    while len(cuts) > 2:
        lengths = np.diff(cuts)
        i = int(np.argmin(lengths))
        if lengths[i] >= min_len:
            break
        if i == 0:
            del cuts[1]
        elif i == len(lengths) - 1:
            del cuts[-2]
        else:
            del cuts[i if lengths[i - 1] <= lengths[i + 1] else i + 1]
    return [(first + c0, first + c1 - 1) for c0, c1 in zip(cuts[:-1], cuts[1:])]


def test_split_gap_merges_as_a_scan_does():
    rng = np.random.default_rng(8)
    for _ in range(500):
        n = int(rng.integers(1, 200))
        miss = np.repeat(rng.random((n, 3)) < 0.5, rng.integers(1, 8), axis=0)[:n]
        a = int(rng.integers(0, miss.shape[0]))
        b = int(rng.integers(a, miss.shape[0]))
        for min_len in (1, 3, 30):
            assert split_gap(miss, 0, a, b, min_len) == _split_by_scan(miss, a, b, min_len)
