"""The command line: in-process through ``program(argv, env)``, plus real subprocess runs."""

import json
import os
import re
import shutil
import subprocess
import sys
from io import StringIO

import numpy as np
import pytest

import markerfill
from conftest import shared_file
from markerfill.cli import Environment, program
from markerfill.cli import _commands
from markerfill.cli.fill import parse_value
from markerfill.synthetic import make_trial, punch_gaps


from conftest import run_cli as run  # noqa: E402  (one in-process runner for the CLI tests)


def _writes(tmp_path_factory, ext="c3d") -> bool:
    """Whether this install can write (and read back) a trial in format ``ext``."""
    try:
        path = tmp_path_factory.mktemp("probe") / f"probe.{ext}"
        markerfill.save(make_trial(n_frames=3), path)
        markerfill.load(path)
        return True
    except markerfill.io.FormatError:
        return False


def _c3d_writes(tmp_path_factory) -> bool:
    return _writes(tmp_path_factory, "c3d")


@pytest.fixture(params=["npz", "c3d", "trc", "csv"])
def ext(request, tmp_path_factory):
    """File formats to run the happy paths in (each once its writer exists)."""
    if request.param != "npz" and not _writes(tmp_path_factory, request.param):
        pytest.skip(f"{request.param} writing is not available yet")
    return request.param


@pytest.fixture
def gappy_file(tmp_path, ext):
    truth = make_trial(n_frames=240, seed=3)
    gappy, mask = punch_gaps(truth, 6, 5, 30, rng=3)
    path = tmp_path / f"trial.{ext}"
    markerfill.save(gappy, path)
    return path, truth, mask


def assert_one_line_error(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("markerfill: error:"), err
    assert "Traceback" not in err


# -- help and version ---------------------------------------------------------------------------
@pytest.mark.parametrize("command", sorted(_commands()))
def test_help_of_every_subcommand(command, capsys):
    code, _, _ = run(command, "--help")
    assert code == 0
    assert f"usage: markerfill {command}" in capsys.readouterr().out


def test_top_level_help_lists_my_commands(capsys):
    assert run("--help")[0] == 0
    out = capsys.readouterr().out
    assert all(c in out for c in ("fill", "inspect", "demo", "methods"))


def test_version(capsys):
    assert run("--version")[0] == 0
    assert capsys.readouterr().out.strip() == f"markerfill {markerfill.__version__}"


def test_no_command_is_a_usage_error():
    assert run()[0] == 2



def test_methods_lists_every_method():
    code, stdout, _ = run("methods")
    assert code == 0
    names = [line.split()[0] for line in stdout.splitlines()]
    assert names == sorted(markerfill.available_methods())
    code, stdout, _ = run("methods", "--params")
    assert code == 0 and stdout.count("default --edge:") == len(names)
    for name, cls in markerfill.available_methods().items():
        for key in cls.param_names():
            assert f"--option {key}=" in stdout

# -- fill ---------------------------------------------------------------------------------------
def test_fill_happy_path(gappy_file, tmp_path, ext):
    src, truth, mask = gappy_file
    before = src.read_bytes()
    out = tmp_path / f"filled.{ext}"
    code, stdout, stderr = run("fill", src, "-o", out, "--method", "pchip", "--report")
    assert code == 0, stderr
    assert src.read_bytes() == before
    filled = markerfill.load(out)
    gappy = markerfill.load(src)
    assert not filled.missing.any()
    assert np.array_equal(filled.positions[~mask], gappy.positions[~mask])
    assert "6 found, 6 filled, 0 left" in stdout and f"wrote {out}" in stdout
    report = json.loads((tmp_path / "filled.fill.json").read_text())
    assert report["method"] == "pchip" and report["gaps_filled"] == 6
    assert report["frames_filled"] == int(mask.sum())
    assert set(report["per_marker"]) == {gappy.labels[c] for c in np.flatnonzero(mask.any(axis=0))}


def test_fill_default_method(tmp_path):
    trial, _ = punch_gaps(make_trial(n_frames=100), 2, 5, 10, rng=0)
    markerfill.save(trial, tmp_path / "t.npz")
    # --max-gap 1 leaves these gaps alone, so the (possibly slow) default method is not run
    code, stdout, stderr = run("fill", tmp_path / "t.npz", "-o", tmp_path / "f.npz", "--max-gap", "1",
                               "--report", tmp_path / "r.json")
    assert code == 0, stderr
    expected = "lwpca" if "lwpca" in markerfill.available_methods() else "pchip"
    assert json.loads((tmp_path / "r.json").read_text())["method"] == expected
    assert f"method {expected}" in stdout


def test_fill_default_method_on_a_short_heavily_gapped_trial_is_auto(tmp_path):
    trial = make_trial(n_frames=150, seed=1)
    trial.positions[np.random.default_rng(0).random(trial.positions.shape[:2]) < 0.3] = np.nan
    markerfill.save(trial, tmp_path / "t.npz")
    code, stdout, stderr = run("fill", tmp_path / "t.npz", "-o", tmp_path / "f.npz", "--report", tmp_path / "r.json")
    assert code == 0, stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["method"] == "auto"
    assert any("the default for this trial" in n for n in report["notes"])


def test_fill_options_max_gap_edge_markers_quiet(tmp_path):
    trial = make_trial(n_frames=200)
    k, r, w = trial.index("LKNE"), trial.index("RKNE"), trial.index("LWRA")
    trial.positions[50:60, k] = np.nan
    trial.positions[100:150, r] = np.nan
    trial.positions[:15, w] = np.nan
    src = tmp_path / "t.npz"
    markerfill.save(trial, src)
    code, stdout, _ = run("fill", src, "-o", tmp_path / "a.npz", "--method", "linear",
                          "--max-gap", "20", "--edge", "leave")
    assert code == 0
    a = markerfill.load(tmp_path / "a.npz")
    assert not a.missing[:, k].any() and a.missing[100:150, r].all() and a.missing[:15, w].all()
    assert "1 filled, 2 left" in stdout
    code, stdout, _ = run("fill", src, "-o", tmp_path / "b.npz", "--method", "linear",
                          "--markers", "RKNE,LWRA", "--edge", "hold", "--quiet")
    assert code == 0 and stdout == ""
    b = markerfill.load(tmp_path / "b.npz")
    assert b.missing[50:60, k].all() and not b.missing[:, r].any() and not b.missing[:, w].any()
    assert np.array_equal(b.positions[:15, w], np.repeat(trial.positions[15:16, w], 15, axis=0))


def test_fill_options_are_typed_and_checked(gappy_file, tmp_path):
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("0.5") == 0.5 and parse_value("1e-3") == 1e-3
    assert parse_value("true") is True and parse_value("False") is False
    assert parse_value("none") is None and parse_value("skeleton") == "skeleton"
    src, _, _ = gappy_file
    out = tmp_path / "x.npz"
    code, _, err = run("fill", src, "-o", out, "--method", "pchip", "--option", "bogus=1")
    assert code == 2 and "bogus" in err and not out.exists()
    assert_one_line_error(err)
    code, _, err = run("fill", src, "-o", out, "--option", "novalue")
    assert code == 2 and not out.exists()


def test_fill_passes_options_to_the_method(tmp_path):
    """A registered method's int and float parameters arrive typed through --option."""
    found = None
    for name, cls in markerfill.available_methods().items():
        params = cls().get_params()
        ints = [k for k, v in params.items() if isinstance(v, int) and not isinstance(v, bool)]
        floats = [k for k, v in params.items() if isinstance(v, float)]
        if ints and floats:
            found = name, ints[0], floats[0], params
            break
    if found is None:
        pytest.skip("no registered method with both an int and a float parameter")
    name, i, f, params = found
    trial, _ = punch_gaps(make_trial(n_frames=100), 2, 5, 10, rng=0)
    markerfill.save(trial, tmp_path / "t.npz")
    code, _, err = run("fill", tmp_path / "t.npz", "-o", tmp_path / "o.npz", "--method", name, "--max-gap", "1",
                       "--option", f"{i}={params[i]}", "--option", f"{f}={params[f]!r}", "--report")
    assert code == 0, err
    got = json.loads((tmp_path / "o.fill.json").read_text())["params"]
    assert got[i] == params[i] and isinstance(got[i], int)
    assert got[f] == params[f] and isinstance(got[f], float)



def test_fill_with_training_files(tmp_path):
    trial, mask = punch_gaps(make_trial(n_frames=150, seed=1), 3, 5, 20, rng=1)
    train = make_trial(n_frames=150, seed=2)
    order = np.random.default_rng(0).permutation(41)  # another column order, with a prefix
    shuffled = markerfill.Trial(train.positions[:, order], [f"subj:{train.labels[i]}" for i in order], train.rate)
    markerfill.save(trial, tmp_path / "t.npz")
    markerfill.save(shuffled, tmp_path / "train.npz")
    code, stdout, err = run("fill", tmp_path / "t.npz", "-o", tmp_path / "o.npz", "--method", "pchip",
                            "--train", tmp_path / "train.npz")
    assert code == 0, err
    assert "does not use training data" in stdout
    learners = [n for n, c in markerfill.available_methods().items() if c.uses_training]
    if not learners:
        pytest.skip("no registered method learns from training trials")
    code, stdout, err = run("fill", tmp_path / "t.npz", "-o", tmp_path / "l.npz", "--method", learners[0],
                            "--train", tmp_path / "train.npz", "--report")
    assert code == 0, err
    filled = markerfill.load(tmp_path / "l.npz")
    assert np.array_equal(filled.positions[~mask], trial.positions[~mask])
    assert json.loads((tmp_path / "l.fill.json").read_text())["training"] == [str(tmp_path / "train.npz")]

def test_fill_without_gaps_writes_a_copy(tmp_path):
    trial = make_trial(n_frames=50)
    markerfill.save(trial, tmp_path / "t.npz")
    code, stdout, _ = run("fill", tmp_path / "t.npz", "-o", tmp_path / "o.npz")
    assert code == 0 and "no gaps" in stdout
    assert markerfill.load(tmp_path / "o.npz").equals(trial)


def test_fill_marker_missing_throughout_is_reported(tmp_path):
    trial = make_trial(n_frames=80)
    trial.positions[:, trial.index("RBAC")] = np.nan
    markerfill.save(trial, tmp_path / "t.npz")
    code, stdout, _ = run("fill", tmp_path / "t.npz", "-o", tmp_path / "o.npz", "--method", "pchip")
    assert code == 0
    assert "RBAC is missing throughout: left missing" in stdout
    assert markerfill.load(tmp_path / "o.npz").missing[:, trial.index("RBAC")].all()


def test_fill_never_overwrites_the_input_without_in_place(gappy_file):
    src, _, _ = gappy_file
    before = src.read_bytes()
    code, _, err = run("fill", src, "-o", src)
    assert code == 2 and "--in-place" in err
    assert src.read_bytes() == before
    code, _, err = run("fill", src)
    assert code == 2 and src.read_bytes() == before
    code, _, err = run("fill", src, "-o", src.with_name("o.npz"), "--report", src)
    assert code == 2 and "--report" in err and src.read_bytes() == before
    code, _, err = run("fill", src, "--in-place", "--method", "pchip")
    assert code == 0, err
    assert not markerfill.load(src).missing.any()


@pytest.mark.parametrize("case", ["missing file", "empty file", "text as c3d", "missing folder",
                                  "unknown method", "unknown extension", "unknown input extension",
                                  "bad max-gap", "bad training file", "unknown marker"])
def test_fill_bad_input(case, tmp_path):
    good = tmp_path / "good.npz"
    markerfill.save(punch_gaps(make_trial(n_frames=60), 2, 3, 8, rng=0)[0], good)
    src, out, extra, expected = good, tmp_path / "out.npz", [], 3
    if case == "missing file":
        src = tmp_path / "nope.c3d"
    elif case == "empty file":
        src = tmp_path / "empty.c3d"
        src.write_bytes(b"")
    elif case == "text as c3d":
        src = tmp_path / "text.c3d"
        src.write_text("this is not a C3D file\n" * 20)
    elif case == "missing folder":
        out = tmp_path / "no" / "such" / "out.npz"
    elif case == "unknown method":
        extra, expected = ["--method", "nonesuch"], 2
    elif case == "unknown extension":
        out = tmp_path / "out.xyz"
    elif case == "unknown input extension":
        src = tmp_path / "trial.abc"
        src.write_bytes(good.read_bytes())
    elif case == "bad max-gap":
        extra, expected = ["--max-gap", "0"], 2
    elif case == "bad training file":
        bad = tmp_path / "train.c3d"
        bad.write_text("junk")
        extra = ["--train", bad]
    elif case == "unknown marker":
        extra = ["--markers", "NOPE"]
    listing = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = run("fill", src, "-o", out, *extra)
    assert code == expected, err
    assert_one_line_error(err)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == listing  # nothing written, no temp file


# -- inspect ------------------------------------------------------------------------------------
def test_inspect_table_and_json(tmp_path, ext):
    trial = make_trial(n_frames=120)
    trial.positions[10:30, trial.index("LELB")] = np.nan
    trial.positions[50:55, trial.index("LELB")] = np.nan
    trial.positions[:, trial.index("RFIN")] = np.nan
    trial.positions[100:103] = np.nan  # three whole frames
    path = tmp_path / f"t.{ext}"
    markerfill.save(trial, path)
    code, stdout, _ = run("inspect", path)
    assert code == 0
    lines = {line.split()[0]: line.split() for line in stdout.splitlines() if line.startswith("  ")}
    assert lines["LELB"][1:] == ["3", "20", f"{100 * 28 / 120:.2f}%"]
    assert lines["RFIN"][1:] == ["1", "120", "100.00%"]
    assert "missing throughout: 1 (RFIN)" in stdout and "whole-frame gaps:   1 (3 frames)" in stdout
    assert "duration:           1.000 s" in stdout

    code, stdout, _ = run("inspect", path, "--json")
    assert code == 0
    info = json.loads(stdout)
    s = info["summary"]
    assert (s["frames"], s["markers"], s["rate_hz"], s["unit"]) == (120, 41, 120.0, "mm")
    assert s["missing_throughout"] == ["RFIN"] and s["whole_frame_gaps"] == 1
    assert s["gaps"] == 3 + 1 + 39  # LELB 3, RFIN 1, the other 39 markers 1 each
    assert s["duration_s"] == 1.0 and s["unlabelled_points"] == []
    row = next(r for r in info["markers"] if r["label"] == "LELB")
    assert row == {"label": "LELB", "gaps": 3, "longest_gap": 20, "missing_pct": round(100 * 28 / 120, 2)}


def test_inspect_counts_unlabelled_points(tmp_path):
    trial = make_trial(n_frames=30)
    extra = markerfill.Trial(np.concatenate([trial.positions, trial.positions[:, :1]], axis=1),
                             trial.labels + ["*0"], trial.rate)
    markerfill.save(extra, tmp_path / "t.npz")
    info = json.loads(run("inspect", tmp_path / "t.npz", "--json")[1])
    assert info["summary"]["unlabelled_points"] == ["*0"] and info["summary"]["markers"] == 41
    assert len(info["markers"]) == 41


def test_inspect_bad_input(tmp_path):
    (tmp_path / "x.c3d").write_text("hello")
    for path in (tmp_path / "missing.npz", tmp_path / "x.c3d", tmp_path / "x.zzz"):
        code, _, err = run("inspect", path)
        assert code == 3
        assert_one_line_error(err)


# -- demo ---------------------------------------------------------------------------------------
def test_demo(tmp_path):
    out = tmp_path / "demo.npz"
    small = ["--frames", "120", "--gaps", "3"]  # every method runs: keep it small
    code, stdout, err = run("demo", "-o", out, "--seed", "2", *small)
    assert code == 0, err
    assert out.exists() and f"wrote its fill to {out}" in stdout
    for name in markerfill.available_methods():
        assert f"  {name} " in stdout
    filled = markerfill.load(out)
    assert filled.positions.shape == (120, 41, 3)
    assert not filled.missing.any()
    # the same seed gives the same figures
    again = run("demo", "-o", tmp_path / "again.npz", "--seed", "2", *small)[1]
    assert _figures(again) == _figures(stdout) and _figures(stdout)


def _figures(text):
    """method, share filled, mean and max error of each row of the demo's table (not the time)."""
    return [line.split()[:4] for line in text.splitlines() if line.startswith("  ") and "method" not in line]



def test_demo_reports_a_failing_method_and_goes_on(tmp_path, monkeypatch):
    from markerfill.methods import FillMethod, base

    class Broken(FillMethod):
        name = "zz-broken"
        summary = "always fails"

        def __init__(self):
            pass

        def fill(self, trial, gaps, training=()):
            raise RuntimeError("out of cheese")

    markerfill.available_methods()  # load the real ones first
    monkeypatch.setitem(base._REGISTRY, "zz-broken", Broken)
    code, stdout, err = run("demo", "-o", tmp_path / "d.npz", "--frames", "60", "--gaps", "2")
    assert code == 0, err
    assert re.search(r"^  zz-broken +failed: out of cheese$", stdout, re.M), stdout
    assert (tmp_path / "d.npz").exists() and "best: " in stdout

def test_demo_default_output_in_current_folder(tmp_path, monkeypatch):
    if not _c3d_writes(_Probe(tmp_path)):
        pytest.skip("C3D writing is not available yet")
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run("demo", "--frames", "60", "--gaps", "2")
    assert code == 0, err
    assert (tmp_path / "markerfill-demo.c3d").exists()


class _Probe:
    def __init__(self, folder):
        self.folder = folder

    def mktemp(self, name):
        path = self.folder / f".{name}"
        path.mkdir(exist_ok=True)
        return path


def test_demo_bad_output_folder(tmp_path):
    code, _, err = run("demo", "-o", tmp_path / "nowhere" / "d.npz")
    assert code == 3
    assert_one_line_error(err)


# -- the installed command ----------------------------------------------------------------------
def _command():
    exe = shutil.which("markerfill")
    return [exe] if exe else [sys.executable, "-m", "markerfill"]


def test_installed_command_fill_and_errors(tmp_path):
    trial, _ = punch_gaps(make_trial(n_frames=100), 3, 5, 15, rng=1)
    markerfill.save(trial, tmp_path / "t.npz")
    env = dict(os.environ, PYTHONWARNINGS="error::RuntimeWarning")
    done = subprocess.run(_command() + ["fill", str(tmp_path / "t.npz"), "-o", str(tmp_path / "o.npz"),
                                        "--method", "linear"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "3 found, 3 filled" in done.stdout
    bad = subprocess.run(_command() + ["inspect", str(tmp_path / "missing.c3d")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 3 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
    version = subprocess.run(_command() + ["--version"], capture_output=True, text=True, timeout=120)
    assert version.returncode == 0 and version.stdout.strip() == f"markerfill {markerfill.__version__}"



def test_installed_command_output_into_a_closed_pipe(tmp_path):
    """`markerfill inspect big.npz --json | head -1`: no error when the reader stops early."""
    from markerfill.synthetic import low_rank_trial

    markerfill.save(low_rank_trial(n_frames=10, n_markers=3000, rank=2), tmp_path / "big.npz")
    proc = subprocess.Popen(_command() + ["inspect", str(tmp_path / "big.npz"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"{"
    proc.stdout.close()  # > 64 KiB of JSON still to come: the next writes hit a closed pipe
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 0
    assert err == b""

# -- real trials (skip when the shared data is absent) -------------------------------------------
def test_fill_real_gaps_in_c3d(tmp_path):
    src = shared_file("gait/Eb015pr.c3d")
    out = tmp_path / "Eb015pr_filled.c3d"
    code, stdout, err = run("fill", src, "-o", out, "--method", "pchip", "--report")
    assert code == 0, err
    before, after = markerfill.load(src), markerfill.load(out)
    gaps = markerfill.find_gaps(before)
    assert len(gaps) == 12 and f"12 found, 12 filled, 0 left; {gaps.n_missing} frames filled" in stdout
    observed = ~before.missing
    assert not after.missing[:, after.fillable].any()
    assert np.array_equal(after.positions[observed], before.positions[observed])
    assert np.all(after.residuals[gaps.mask] == 0.0)  # C3D: residual 0 = interpolated
    assert json.loads(out.with_suffix(".fill.json").read_text())["gaps_filled"] == 12


def test_inspect_real_trials():
    info = json.loads(run("inspect", shared_file("hdm05/HDM_mm_01-02_03_120.c3d"), "--json")[1])
    assert info["summary"]["unlabelled_points"] == ["*0", "*1", "*2"]
    assert info["summary"]["markers"] == 41 and info["summary"]["gaps"] == 0
    info = json.loads(run("inspect", shared_file("pig/tennis_serve.c3d"), "--json")[1])
    s = info["summary"]
    assert (s["unit"], s["rate_hz"], s["frames"]) == ("m", 50.0, 1092)
    assert s["duration_s"] == pytest.approx(1092 / 50)


def test_fill_writes_the_estimated_error_of_every_filled_sample(tmp_path):
    trial = make_trial(n_frames=300, seed=4)
    gappy, mask = punch_gaps(trial, 4, 20, 60, rng=4)
    markerfill.save(gappy, tmp_path / "g.npz")
    code, stdout, err = run("fill", tmp_path / "g.npz", "-o", tmp_path / "o.npz", "--report",
                            "--confidence", tmp_path / "conf.csv")
    assert code == 0, err
    assert "est. error mm" in stdout and "wrote confidence" in stdout
    lines = (tmp_path / "conf.csv").read_text().splitlines()
    assert lines[0] == "frame,marker,expected_error_mm"
    assert len(lines) - 1 == mask.sum()  # one row per filled sample
    frame, label, value = lines[1].split(",")
    assert label in trial.labels and float(value) > 0
    assert int(frame) - trial.first_frame in np.flatnonzero(mask[:, trial.labels.index(label)])
    report = json.loads((tmp_path / "o.fill.json").read_text())
    assert all(d["expected_error_mm"] > 0 for d in report["details"])
    assert all("expected_error_mm" in r for r in report["per_marker"].values())
    # an interpolator estimates nothing: only the header, and no column
    code, stdout, _ = run("fill", tmp_path / "g.npz", "-o", tmp_path / "p.npz", "--method", "pchip",
                          "--confidence", tmp_path / "p.csv")
    assert code == 0 and "est. error" not in stdout
    assert (tmp_path / "p.csv").read_text().splitlines() == ["frame,marker,expected_error_mm"]
    # never over a trial file
    before = (tmp_path / "g.npz").read_bytes()
    code, _, err = run("fill", tmp_path / "g.npz", "-o", tmp_path / "q.npz", "--confidence", tmp_path / "g.npz")
    assert code == 2 and "--confidence" in err and (tmp_path / "g.npz").read_bytes() == before


def test_fill_plot_draws_the_filled_markers(tmp_path):
    pytest.importorskip("matplotlib")
    trial = make_trial(n_frames=300, seed=4)
    gappy, _ = punch_gaps(trial, 4, 20, 60, rng=4)
    markerfill.save(gappy, tmp_path / "g.npz")
    code, stdout, err = run("fill", tmp_path / "g.npz", "-o", tmp_path / "o.npz", "--plot", tmp_path / "f.png")
    assert code == 0, err
    assert "wrote plot" in stdout
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, nothing left behind
    code, _, err = run("fill", tmp_path / "g.npz", "-o", tmp_path / "p.npz", "--plot", tmp_path / "f.txt")
    assert code == 2 and "--plot" in err and not (tmp_path / "p.npz").exists()
    markerfill.save(trial, tmp_path / "full.npz")  # nothing to fill: the trial is drawn, and the output says so
    code, stdout, _ = run("fill", tmp_path / "full.npz", "-o", tmp_path / "q.npz", "--plot", tmp_path / "n.png")
    assert code == 0 and (tmp_path / "n.png").read_bytes()[:4] == b"\x89PNG"
    assert "wrote plot" in stdout and "no gaps" in stdout
