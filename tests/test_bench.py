"""markerfill bench: protocol draws, metrics, no leak, determinism, the --quick table."""

import csv
import io

import numpy as np
import pytest

import markerfill
from markerfill import bench
from markerfill.bench import protocol
from markerfill.bench.metrics import errors
from markerfill.cli import Environment, program
from markerfill.synthetic import make_trial

from conftest import data_dir, shared_file


@pytest.fixture(scope="module")
def body():
    return make_trial(n_frames=2400, seed=11)  # long enough for within (5 x 400 frames)


def test_metrics_on_known_values():
    truth = np.zeros((4, 2, 3))
    filled = truth.copy()
    mask = np.zeros((4, 2), dtype=bool)
    mask[1:3, 0] = True
    filled[1, 0] = [3.0, 4.0, 0.0]  # 5 mm off
    filled[2, 0] = [0.0, 0.0, 1.0]  # 1 mm off
    filled[0, 1] = [100.0, 0, 0]  # not scored
    e = errors(filled, truth, mask)
    assert e["mse"] == pytest.approx((9 + 16 + 1) / 6)  # Eq. 15: per missing coordinate entry
    assert e["mae"] == pytest.approx(8 / 6)
    assert e["e3d"] == pytest.approx(3.0) and e["e3d_max"] == pytest.approx(5.0)
    assert (e["missing"], e["unfilled"]) == (2, 0)
    filled[2, 0] = np.nan
    e = errors(filled, truth, mask)
    assert (e["missing"], e["unfilled"]) == (2, 1) and e["e3d"] == pytest.approx(5.0)


def test_seeds_are_stateless_and_distinct():
    a = protocol.trial_seed(0, "cmu/85_02.c3d", "M3", "within", 7)
    assert a == protocol.trial_seed(0, "cmu/85_02.c3d", "M3", "within", 7)
    others = {protocol.trial_seed(s, f, sc, st, i) for s in (0, 1) for f in ("a", "b")
              for sc in ("S1", "M3") for st in ("within", "self") for i in range(5)}
    assert len(others) == 80


@pytest.mark.parametrize("scenario", protocol.WINDOW_SCENARIOS)
def test_window_scenarios_punch_what_the_protocol_says(body, scenario):
    for i in range(5):
        case = protocol.make_case(body, "synthetic", scenario, "self", i, 1000 + i)
        m = case.mask
        assert m.shape == (protocol.L, body.n_markers)
        hit = np.flatnonzero(m.any(axis=0))
        kind, n = scenario[0], int(scenario[1:])
        if kind == "F":
            rows = np.flatnonzero(m.all(axis=1))
            assert len(hit) == body.n_markers and rows.size == n and np.ptp(rows) == n - 1
            assert 1 <= rows[0] and rows[-1] <= protocol.L - 2
        else:
            assert len(hit) == n
            length, lo, hi = (380, 0, 20) if kind == "S" else (370, 1, 30)
            for c in hit:
                rows = np.flatnonzero(m[:, c])
                assert rows.size == length and np.ptp(rows) == length - 1 and lo <= rows[0] <= hi
        assert np.isnan(case.gappy.positions[m]).all()
        assert np.array_equal(case.gappy.positions[~m], case.truth[~m])


def test_scenario_r_on_the_whole_trial(body):
    touching = 0
    for i in range(40):
        case = protocol.make_case(body, "synthetic", "R", "self", i, 2000 + i)
        gaps = markerfill.find_gaps(case.gappy)
        assert case.gappy.n_frames == body.n_frames and len(gaps) == protocol.R_GAPS
        assert len({g.marker for g in gaps}) == protocol.R_GAPS
        assert all(10 <= g.length <= 600 for g in gaps)
        touching += sum(g.touches_edge(body.n_frames) for g in gaps)
    assert 10 <= touching <= 55  # about one in ten of 320 gaps


def _with_real_gaps(body, seed=5):
    """``body`` with a realistic pattern of real gaps: a few markers gone for stretches."""
    trial = body.copy()
    rng = np.random.default_rng(seed)
    for m in rng.choice(trial.n_markers, size=6, replace=False):
        start = int(rng.integers(0, trial.n_frames - 300))
        trial.positions[start:start + int(rng.integers(20, 300)), m] = np.nan
    return trial


def test_scenario_t_punches_the_real_mask_shifted_in_time(body):
    real = _with_real_gaps(body)
    missing = np.isnan(real.positions).any(axis=2)
    for i in range(10):
        case = protocol.make_case(real, "synthetic", "T", "self", i, 4000 + i)
        assert case.window == (0, real.n_frames) and case.training == []
        punched = np.isnan(case.gappy.positions).any(axis=2) & ~missing
        assert np.array_equal(case.mask, punched)  # scored: punched where truly observed
        assert not (case.mask & missing).any()
        assert np.isnan(case.gappy.positions[missing]).all()  # real gaps stay missing
        # the punched samples are the real mask rolled by one offset in [F/4, 3F/4]
        f = real.n_frames
        offsets = [k for k in range(f // 4, 3 * f // 4 + 1)
                   if np.array_equal(np.roll(missing, k, axis=0) & ~missing, punched)]
        assert offsets, "no offset in [F/4, 3F/4] explains the punched mask"


def test_plausibility_counts_outside_and_jumps():
    from markerfill.bench.metrics import plausibility

    gappy = np.zeros((10, 2, 3))
    gappy[:, 0, 0] = np.arange(10.0)  # steps of 1 mm
    gappy[:, 1, 1] = 2.0 * np.arange(10.0)
    gappy[4:6, 0] = np.nan
    fill = np.nan_to_num(gappy.copy(), nan=0.0)
    fill[4:6, 0] = [[4.0, 0, 0], [5.0, 0, 0]]  # the true path: plausible
    assert plausibility(fill, gappy) == {"filled": 2, "outside": 0, "jumps": 0}
    fill[4, 0] = [100.0, 0, 0]  # far outside x in [0, 9] + 10 %, and two steps of ~96 mm
    assert plausibility(fill, gappy) == {"filled": 2, "outside": 1, "jumps": 2}
    fill[4, 0] = [np.nan] * 3  # left missing: not counted
    assert plausibility(fill, gappy) == {"filled": 1, "outside": 0, "jumps": 0}


def test_no_frame_of_the_test_window_reaches_training(body):
    for i in range(30):
        case = protocol.make_case(body, "synthetic", "M6", "within", i, 3000 + i)
        a, b = case.window
        spans = [(a, b)] + [(s, e) for _, s, e in case.train_windows]
        assert len(case.training) == protocol.K
        for j, (s, e) in enumerate(spans):  # pairwise disjoint
            assert all(e <= s2 or e2 <= s for s2, e2 in spans[j + 1:])
        for (_, s, e), t in zip(case.train_windows, case.training):
            assert np.array_equal(t.positions, body.positions[s:e])
        assert case.gappy.source is None and all(t.source is None for t in case.training)


def test_skips_are_explained():
    assert "within needs 2000" in protocol.cell_skip_reason(1092, "M3", "within", 0)
    assert "no other trial" in protocol.cell_skip_reason(1092, "M3", "cross", 0)
    assert protocol.cell_skip_reason(1092, "M3", "self", 0) is None
    assert protocol.cell_skip_reason(450, "R", "self", 0) is None
    assert "real gaps" in protocol.cell_skip_reason(450, "T", "self", 0, real_missing=0)
    assert protocol.cell_skip_reason(450, "T", "self", 0, real_missing=12) is None
    assert "self setting only" in protocol.cell_skip_reason(4000, "T", "within", 2, real_missing=12)


def _errors_only(rows):  # repr: NaN (an unfilled cell) compares equal to NaN
    return [repr(tuple(r[k] for k in ("file", "scenario", "setting", "method", "seed", "mse", "mae", "e3d",
                                 "e3d_max", "missing", "unfilled"))) for r in rows]


def test_same_seeds_same_figures_and_workers_match_serial():
    path = shared_file("cmu/85_02.c3d")
    kw = dict(data=data_dir(), scenarios="M3,F3", settings="cross,self", trials=2,
              methods=["linear", "pca-r2", "lowrank"], seed=5)
    a = bench.run([path], **kw)
    b = bench.run([path], **kw)
    c = bench.run([path], workers=2, **kw)
    assert len(a) == 2 * 2 * 2 * 3
    assert _errors_only(a) == _errors_only(b) == _errors_only(c)
    other = bench.run([path], **{**kw, "seed": 6})
    assert _errors_only(other) != _errors_only(a)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    shared_file("cmu/85_12.c3d")
    shared_file("hdm05/HDM_mm_01-02_03_120.c3d")
    out = tmp_path_factory.mktemp("bench")
    env = Environment(stdout=io.StringIO(), stderr=io.StringIO())
    status = program(["bench", "--quick", "--data", str(data_dir()), "--out", str(out),
                      "--plots", str(out / "plots")], env)
    return status, out, env


def test_quick_table_shape_and_finite_figures(quick):
    status, out, env = quick
    assert status == 0, env.stderr.getvalue()
    trials = list(csv.DictReader(open(out / "trials.csv")))
    summary = list(csv.DictReader(open(out / "summary.csv")))
    q = bench.QUICK
    methods = [m for m in q["methods"] if m in markerfill.available_methods()]
    assert len(trials) == len(q["files"]) * len(q["scenarios"]) * len(q["settings"]) * q["trials"] * len(methods)
    assert len(summary) == len(trials) // q["trials"]
    for col in ("file", "scenario", "setting", "method", "seed", "mse", "mae", "e3d", "e3d_max", "seconds"):
        assert col in trials[0]
    for s in summary:
        figures = [float(s[k]) for k in ("mse", "mae", "e3d", "e3d_max", "seconds")]
        if int(s["unfilled"]) == 0:
            assert np.isfinite(figures).all(), s
        elif (s["method"], s["scenario"][0]) == ("pca-r2", "F"):  # it cannot fill whole frames, and says so
            assert float(s["unfilled_pct"]) == 100.0, s
        else:  # elsewhere only the pieces the acceptance step found implausible, with no fallback, are left
            # (issue 10.1; pca-r2 and lowrank on cmu 85_12's M3 within windows: a third, once the rigid
            # fallback needs a reference of a quarter of the piece, docs/plausibility.md 2.2 rule 5)
            assert float(s["unfilled_pct"]) < (40.0 if s["method"] in ("pca-r2", "lowrank") else 5.0), s
        assert int(s["failed"]) == 0
    text = (out / "summary.md").read_text()
    assert text in env.stdout.getvalue()
    assert "base seed 0" in text and "markerfill " + markerfill.__version__ in text
    assert "100% unfilled" in text  # stated in the table, not dropped


def test_quick_plots_are_written(quick):
    status, out, _ = quick
    assert status == 0
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert "box_e3d_within.png" in pngs and "box_e3d_self.png" in pngs
    assert any(p.startswith("trajectory_") for p in pngs)
    assert all((out / "plots" / p).stat().st_size > 10_000 for p in pngs)


def test_speed_sweep_table():
    from markerfill.bench import speed

    rows = speed.run(["linear", "pca-r2"], sweeps={"frames": [400, 800]}, repeats=1)
    assert [(r["size"], r["method"]) for r in rows] == [(400, "linear"), (400, "pca-r2"), (800, "linear"), (800, "pca-r2")]
    assert all(r["seconds"] > 0 and r["peak_mib"] > 0 for r in rows)
    assert np.isfinite(speed.exponent([400, 800], [r["seconds"] for r in rows if r["method"] == "pca-r2"]))
    text = speed.markdown(rows)
    assert "exponent b" in text and "peak MiB" in text


def test_cli_rejects_unknown_scenario_and_method_in_one_line(tmp_path):
    for argv in (["--scenarios", "S1,X9"], ["--methods", "no-such-method"], ["--settings", "sideways"]):
        env = Environment(stdout=io.StringIO(), stderr=io.StringIO())
        status = program(["bench", "--data", str(tmp_path), "--out", str(tmp_path / "o"), *argv], env)
        err = env.stderr.getvalue()
        assert status == 3 and err.count("\n") == 1 and "error" in err, err


def test_a_finished_run_reads_back(quick):
    from markerfill.bench.runner import load_result

    status, out, _ = quick
    result = load_result(out, data_dir())
    trials = list(csv.DictReader(open(out / "trials.csv")))
    assert len(result.rows) == len(trials) and result.seed == 0 and result.trials == bench.QUICK["trials"]
    row = result.rows[0]
    case = bench.rebuild_case(result, row)  # the same trial, rebuilt from its seed
    filled, _ = markerfill.fill(case.gappy, method=row["method"])
    assert errors(filled.positions, case.truth, case.mask)["e3d"] == pytest.approx(row["e3d"], rel=1e-9)


def test_cli_real_gaps_runs_scenario_t_with_plausibility_columns(tmp_path):
    shared_file("gait/Eb015pr.c3d")  # skips without the shared data
    out, err = io.StringIO(), io.StringIO()
    code = program(["bench", "--real-gaps", "--data", str(data_dir()), "--methods", "pchip", "--trials", "2",
                    "--out", str(tmp_path)], Environment(stdout=out, stderr=err))
    assert code == 0, err.getvalue()
    with open(tmp_path / "trials.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["file"] == "gait/Eb015pr.c3d"]
    assert len(rows) == 2 and {r["scenario"] for r in rows} == {"T"}
    for r in rows:  # PCHIP fills every punched and real gap sample of this trial
        assert int(r["filled"]) >= int(r["missing"]) > 0
        assert int(r["outside"]) == 0 and np.isfinite(float(r["e3d"]))
    assert "Plausibility per cell" in out.getvalue()
