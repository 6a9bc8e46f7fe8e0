"""Issue 15's speed work: the cheap trial-wide steps give the same answers, lazy method imports,
one BLAS thread per command, bounded skeleton statistics."""

from __future__ import annotations

import io
import os
import subprocess
import sys

import numpy as np
import pytest

import markerfill
from markerfill import skeleton
from markerfill.cli import Environment, program
from markerfill.gaps import column_runs, runs
from markerfill.synthetic import make_trial, punch_gaps
from markerfill.trial import Trial

SRC = os.path.join(os.path.dirname(__file__), "..", "src")


@pytest.mark.parametrize("shape, p", [((0, 3), 0.5), ((1, 4), 0.5), ((7, 1), 0.5), ((300, 9), 0.3),
                                      ((300, 9), 0.99), ((50, 5), 0.0)])
def test_column_runs_are_runs_of_the_transpose(shape, p):
    flags = np.random.default_rng(1).random(shape) < p
    np.testing.assert_array_equal(column_runs(flags), runs(flags.T))


def test_missing_flags_a_sample_with_any_nan_coordinate():
    pos = np.random.default_rng(2).normal(size=(20, 4, 3))
    pos[3, 1, 2] = np.nan
    pos[5, 0, :] = np.nan
    trial = Trial(pos, list("ABCD"), 100.0)
    np.testing.assert_array_equal(trial.missing, np.isnan(pos).any(axis=2))


def test_copy_shares_nothing_and_keeps_every_field():
    trial = make_trial(n_frames=30, seed=1)
    trial.extras["note"] = {"a": [1, 2]}
    trial.residuals = np.zeros(trial.positions.shape[:2])
    twin = trial.copy()
    assert twin.equals(trial) and twin.extras == trial.extras and twin.source == trial.source
    twin.positions[0, 0, 0] += 1.0
    twin.residuals[0, 0] = 5.0
    twin.extras["note"]["a"].append(3)
    twin.labels[0] = "X"
    assert trial.positions[0, 0, 0] != twin.positions[0, 0, 0] and trial.residuals[0, 0] == 0.0
    assert trial.extras["note"]["a"] == [1, 2] and trial.labels[0] != "X"


def test_mm_view_shares_read_only_in_mm_and_converts_otherwise():
    trial = make_trial(n_frames=20, seed=2)
    view = trial.mm_view()
    assert np.shares_memory(view.positions, trial.positions) and not view.positions.flags.writeable
    with pytest.raises(ValueError):
        view.positions[0, 0, 0] = 0.0
    metres = Trial(trial.positions / 1000.0, trial.labels, trial.rate, unit="m")
    np.testing.assert_allclose(metres.mm_view().positions, trial.positions)
    assert metres.in_mm().unit == "mm" and metres.unit == "m"


def test_fill_leaves_the_input_untouched_and_fills_in_its_unit():
    truth = make_trial(n_frames=200, seed=3)
    gappy, mask = punch_gaps(truth, 4, 10, 30, rng=3)
    metres = Trial(gappy.positions / 1000.0, gappy.labels, gappy.rate, unit="m")
    before = metres.positions.copy()
    filled, _ = markerfill.fill(metres, "pchip")
    np.testing.assert_array_equal(metres.positions, before)
    mm, _ = markerfill.fill(gappy, "pchip")
    np.testing.assert_allclose(filled.positions[mask] * 1000.0, mm.positions[mask], rtol=1e-12)


def _imports(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
                         env=dict(os.environ, PYTHONPATH=SRC), capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_a_method_imports_its_own_module_only():
    mods = _imports("from markerfill.methods import get_method; get_method('pchip')")
    assert "markerfill.methods.interpolate" in mods
    assert not any(m.startswith("markerfill.methods.lwpca") for m in mods)
    assert "markerfill.methods.pca_r2" not in mods
    mods = _imports("import markerfill; from markerfill.methods import method_names; method_names()")
    assert "scipy.interpolate" not in mods and "markerfill.methods.interpolate" not in mods


def test_method_names_match_the_registry():
    from markerfill.methods import available_methods, method_names

    assert set(method_names()) == set(available_methods())


def test_fill_of_a_trial_without_gaps_imports_no_scipy(tmp_path):
    path = tmp_path / "nogap.npz"
    markerfill.save(make_trial(n_frames=50, seed=4), path)
    code = (f"from markerfill.cli import program; assert program(['fill', {str(path)!r}, '-o', "
            f"{str(tmp_path / 'out.npz')!r}, '-q']) == 0")
    mods = _imports(code)
    assert not any(m.startswith("scipy") for m in mods), sorted(m for m in mods if m.startswith("scipy"))


def _threads_inside(argv, monkeypatch, value=None):
    from threadpoolctl import threadpool_info

    import markerfill.cli.methods as methods_cmd

    seen = []
    monkeypatch.setattr(methods_cmd, "run", lambda args, env: seen.append(
        [i["num_threads"] for i in threadpool_info()]) or 0)
    if value is None:
        monkeypatch.delenv("MARKERFILL_THREADS", raising=False)
    else:
        monkeypatch.setenv("MARKERFILL_THREADS", value)
    env = Environment(stdout=io.StringIO(), stderr=io.StringIO())
    return program(argv, env), seen, env.stderr.getvalue()


def test_one_blas_thread_by_default_and_the_option_or_variable_change_it(monkeypatch):
    status, seen, _ = _threads_inside(["methods"], monkeypatch)
    assert status == 0 and seen and all(n == 1 for n in seen[0])
    status, seen, _ = _threads_inside(["--threads", "2", "methods"], monkeypatch, value="1")
    assert status == 0 and all(n == 2 for n in seen[0])
    status, seen, _ = _threads_inside(["methods"], monkeypatch, value="2")
    assert status == 0 and all(n == 2 for n in seen[0])
    status, _, err = _threads_inside(["methods"], monkeypatch, value="many")
    assert status == 2 and "MARKERFILL_THREADS" in err and err.count("\n") == 1


def test_sample_frames_is_bounded_and_keeps_rarely_seen_markers():
    observed = np.ones((50_000, 4), dtype=bool)
    observed[:, 3] = False
    observed[20_000:20_040, 3] = True  # seen in 40 frames only
    rows = skeleton.sample_frames(observed, limit=1000, per_marker=100)
    assert rows.size <= 1000 + 100 and np.all(np.diff(rows) > 0)
    assert observed[rows, 3].sum() == 40  # every frame of the rare marker
    assert skeleton.sample_frames(observed[:900], limit=1000) is None


def test_inferred_graph_on_candidates_equals_the_all_pairs_graph():
    truth = make_trial(n_frames=600, seed=5, noise_mm=1.0)
    gappy, _ = punch_gaps(truth, 20, 10, 80, rng=5)
    cand = skeleton.candidate_pairs(gappy.positions)
    assert cand is not None and cand.sum() < cand.size - cand.shape[0]  # fewer than all pairs
    mean, std, count = skeleton.distance_stats(gappy.positions)
    ok = skeleton._eligible(gappy.labels, count)
    n = gappy.n_markers
    full = skeleton._build(gappy.labels, "inferred", mean, std, np.zeros((n, n), bool),
                           skeleton._rigidity(mean, std, ok), ok, 2)
    fast = skeleton.infer_skeleton(gappy)
    assert [(i, j) for i, j, _ in fast.edges] == [(i, j) for i, j, _ in full.edges]
    assert all(a == pytest.approx(b, rel=1e-12) for (*_, a), (*_, b) in zip(fast.edges, full.edges))
