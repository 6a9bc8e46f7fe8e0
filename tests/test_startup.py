"""Start-up and the save of an unchanged trial (issue 15, item 4): what `markerfill fill` imports and
writes for a trial without gaps, lazy package attributes and subcommands, and C3D's byte copy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import markerfill
from markerfill.io import c3d
from markerfill.io._registry import bytes_mismatch
from markerfill.synthetic import make_trial, punch_gaps

from conftest import run_cli as run  # noqa: E402

SRC = Path(markerfill.__file__).resolve().parents[1]


@pytest.fixture
def nogap(tmp_path) -> Path:
    """A C3D without gaps, read once (so that it carries its own bytes) and written by markerfill."""
    path = tmp_path / "nogap.c3d"
    markerfill.save(make_trial(n_frames=300, seed=4), path)
    return path


def _python(code: str, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env, capture_output=True, text=True,
                          timeout=120)


# -- fill on a trial without gaps --------------------------------------------------------------
def test_no_gap_output_is_the_input_byte_for_byte(nogap, tmp_path):
    out = tmp_path / "out.c3d"
    code, text, err = run("fill", nogap, "-o", out)
    assert code == 0, err
    assert "no gaps found" in text and "(a copy of the input)" in text
    assert out.read_bytes() == nogap.read_bytes()
    assert not list(tmp_path.glob(".markerfill-tmp-*"))


def test_no_gap_real_trial_byte_for_byte(tmp_path):
    from conftest import shared_file

    src = shared_file("cmu/135_02.c3d")
    trial = markerfill.load(src)
    if len(markerfill.find_gaps(trial)):
        pytest.skip("cmu/135_02.c3d has gaps here")
    out = tmp_path / "135_02.c3d"
    assert run("fill", src, "-o", out, "-q")[0] == 0
    assert out.read_bytes() == src.read_bytes()


def test_no_gap_fill_imports_no_method_no_scipy(nogap, tmp_path):
    """A subprocess (the test process imports everything): `fill` on a trial without gaps imports
    neither a method's module, nor scipy, nor the fill machinery, nor the other commands."""
    code = (
        "import sys\n"
        "from markerfill.cli import program\n"
        "rc = program(['fill', sys.argv[1], '-o', sys.argv[2], '-q'])\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy' or m.startswith(("
        "'markerfill.methods.lwpca', 'markerfill.methods.pchip', 'markerfill.filling', 'markerfill.acceptance', "
        "'markerfill.cli.batch', 'markerfill.cli.bench', 'markerfill.cli.view')))\n"
        "print(rc, ','.join(heavy))\n"
    )
    res = _python(code, nogap, tmp_path / "out.c3d")
    assert res.returncode == 0, res.stderr
    rc, heavy = (res.stdout.strip().split(" ", 1) + [""])[:2]
    assert rc == "0" and heavy == "", heavy
    assert (tmp_path / "out.c3d").read_bytes() == nogap.read_bytes()


@pytest.mark.parametrize("argv, message", [
    (["--method", "no-such-method"], "unknown method 'no-such-method'"),
    (["--method", "pchip", "--option", "no_such=1"], "has no parameter 'no_such'"),
])
def test_no_gap_still_refuses_a_bad_method(nogap, tmp_path, argv, message):
    out = tmp_path / "out.c3d"
    code, _, err = run("fill", nogap, "-o", out, *argv)
    assert code == 2 and message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_no_gap_refuses_an_unknown_marker(nogap, tmp_path):
    code, _, err = run("fill", nogap, "-o", tmp_path / "out.c3d", "--markers", "NOPE")
    assert code == 3 and "NOPE" in err


def test_no_gap_json_report_as_before(nogap, tmp_path):
    code, text, _ = run("fill", nogap, "-o", tmp_path / "out.c3d", "--json")
    data = json.loads(text)
    assert code == 0 and data["gaps"] == 0 and data["method"] == "lwpca" and data["edge"]
    assert (tmp_path / "out.c3d").read_bytes() == nogap.read_bytes()


def test_gap_fill_is_not_a_copy(tmp_path):
    truth = make_trial(n_frames=300, seed=4)
    gappy, _ = punch_gaps(truth, 3, 10, 30, rng=2)
    src, out = tmp_path / "gappy.c3d", tmp_path / "out.c3d"
    markerfill.save(gappy, src)
    assert run("fill", src, "-o", out, "--method", "pchip", "-q")[0] == 0
    assert out.read_bytes() != src.read_bytes()
    back = markerfill.load(out)
    assert len(markerfill.find_gaps(back)) == 0
    obs = ~markerfill.load(src).missing
    np.testing.assert_array_equal(back.positions[obs], markerfill.load(src).positions[obs])


# -- C3D: source_bytes and save(unchanged=True) ------------------------------------------------
def test_source_bytes_only_for_the_trial_as_read(nogap):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = markerfill.load(nogap)
    assert c3d.source_bytes(trial) == nogap.read_bytes()
    changed = []
    t = trial.copy()
    t.positions[5, 2, 1] += 0.5  # an observed value moved
    changed.append(t)
    t = trial.copy()
    t.positions[7, 3] = np.nan  # newly missing
    changed.append(t)
    t = trial.copy()
    t.residuals[9, 1] += 1.0  # another residual
    changed.append(t)
    t = trial.copy()
    t.labels[0] = "other"  # metadata
    changed.append(t)
    t = trial.copy()
    t.rate = trial.rate * 2
    changed.append(t)
    for t in changed:
        assert c3d.source_bytes(t) is None


def test_save_unchanged_falls_back_to_the_writer(nogap, tmp_path):
    """``unchanged=True`` is a hint: a trial that is not its source's is written and read back as usual."""
    trial = markerfill.load(nogap)
    t = trial.copy()
    t.positions[5, 2] += 1.0
    out = tmp_path / "o.c3d"
    markerfill.save(t, out, unchanged=True)
    assert out.read_bytes() != nogap.read_bytes()
    np.testing.assert_allclose(markerfill.load(out).positions[5, 2], t.positions[5, 2], rtol=1e-6)
    markerfill.save(trial, out, unchanged=True)
    assert out.read_bytes() == nogap.read_bytes()


def test_save_unchanged_of_other_formats_writes_them(tmp_path):
    trial = make_trial(n_frames=50, seed=1)
    for ext in (".trc", ".csv", ".npz"):
        out = tmp_path / f"t{ext}"
        markerfill.save(trial, out, unchanged=True)
        back = markerfill.load(out)
        np.testing.assert_allclose(back.positions, trial.positions, atol=1e-3)


def test_npz_carrying_c3d_bytes_is_not_copied_as_c3d(tmp_path):
    """An npz keeps the C3D's bytes of a trial filled later: its own samples are written, not the C3D's."""
    truth = make_trial(n_frames=200, seed=6)
    gappy, _ = punch_gaps(truth, 2, 10, 20, rng=3)
    c3d_path = tmp_path / "g.c3d"
    markerfill.save(gappy, c3d_path)
    filled, _ = markerfill.fill(markerfill.load(c3d_path), "pchip")
    npz_path = tmp_path / "f.npz"
    markerfill.save(filled, npz_path)
    out = tmp_path / "f.c3d"
    markerfill.save(markerfill.load(npz_path), out, unchanged=True)
    assert out.read_bytes() != c3d_path.read_bytes()
    assert not markerfill.load(out).missing.any()


def test_bytes_mismatch(tmp_path):
    p = tmp_path / "f.bin"
    p.write_bytes(b"abcd")
    assert bytes_mismatch(p, b"abcd") == ""
    assert "3 bytes" in bytes_mismatch(p, b"abc") or "4 bytes read back" in bytes_mismatch(p, b"abc")
    assert "differ" in bytes_mismatch(p, b"abce")
    assert "cannot be read" in bytes_mismatch(tmp_path / "none", b"")


# -- lazy package and parser -------------------------------------------------------------------
def test_import_markerfill_is_lazy():
    res = _python("import sys, markerfill\n"
                  "print(sorted(m for m in sys.modules if m.startswith('markerfill.') or m in ('numpy', 'scipy')))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_lazy_names_and_submodules():
    res = _python("import markerfill\n"
                  "from markerfill import *\n"
                  "assert markerfill.fill is fill and callable(load) and Trial.__name__ == 'Trial'\n"
                  "assert markerfill.io.FormatError.__name__ == 'FormatError'\n"
                  "assert markerfill.batch.fill_one\n"
                  "assert isinstance(markerfill.__version__, str) and 'fill' in dir(markerfill)\n"
                  "try:\n    markerfill.no_such_name\nexcept AttributeError as e:\n    print('ok', e)\n")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ok ") and "no_such_name" in res.stdout


def test_subcommands_are_listed_without_importing_them():
    res = _python("import sys, io, contextlib\n"
                  "from markerfill.cli import program\n"
                  "buf = io.StringIO()\n"
                  "with contextlib.redirect_stdout(buf):\n    program(['--help'])\n"
                  "cmds = sorted(m for m in sys.modules if m.startswith('markerfill.cli.') and not m.startswith('markerfill.cli._'))\n"
                  "print(cmds, 'batch' in buf.getvalue() and 'view' in buf.getvalue())")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[] True"


def test_listed_help_is_each_modules_help():
    from markerfill import cli

    modules = cli._commands()
    assert {name: help_ for name, (_, help_) in cli._index().items()} == {n: m.HELP for n, m in modules.items()}


@pytest.mark.parametrize("argv, command", [
    (["fill", "x"], "fill"),
    (["--threads", "2", "inspect", "x"], "inspect"),
    (["--th", "2", "batch"], "batch"),
    (["--threads=2", "view", "x"], "view"),
    (["--traceback", "methods"], "methods"),
    (["--threads", "fill"], None),  # 'fill' is the value of --threads (argparse says it is no number)
    (["--help"], None),
    (["nonsense"], None),
])
def test_chosen_command(argv, command):
    from markerfill.cli import _chosen_command

    assert _chosen_command(argv) == command


# -- batch workers -----------------------------------------------------------------------------
def _worker_modules() -> list[str]:
    return sorted(m for m in sys.modules if m.startswith("markerfill.methods.") or m == "scipy.sparse.csgraph")


def test_batch_workers_start_with_the_methods_imported():
    """The fork server imports every method module (and the lazily imported scipy parts) once,
    so that no worker imports them in its first trial; the owner does not import them."""
    from markerfill import batch
    from markerfill.methods.base import _method_modules

    with batch.LocalExecutor(1) as ex:
        got = ex.submit(_worker_modules).result()
    assert {f"markerfill.methods.{m}" for m in _method_modules()} <= set(got)
    if "forkserver" in __import__("multiprocessing").get_all_start_methods():
        assert "scipy.sparse.csgraph" in got


def test_batch_submits_largest_input_first(tmp_path):
    from markerfill import batch

    for name, frames in (("a", 50), ("b", 400), ("c", 150)):
        markerfill.save(make_trial(n_frames=frames, seed=1), tmp_path / f"{name}.c3d")
    plan = batch.plan_batch([tmp_path], tmp_path / "out", method="pchip", force=True)
    assert [j.input.stem for j in batch._largest_first(plan.jobs)] == ["b", "c", "a"]
    assert [j.input.stem for j in plan.jobs] == ["a", "b", "c"]  # the plan (and the results) keep input order


def test_speed_startup_measures_both_ways(nogap):
    """``bench.speed.startup``: a fill without gaps in fresh processes, bytecode cached and not;
    no scipy and no lwpca imported; the Markdown shows both walls."""
    from markerfill.bench import speed

    got = speed.startup(repeats=1, path=nogap)
    assert got["wall_s"] > 0 and got["wall_compiled_s"] > 0 and got["python_s"] > 0
    assert not got["scipy"] and not got["lwpca_imported"]
    text = speed.markdown([], start=got)
    assert "bytecode cached" in text and "compiling it at every start" in text


def test_model_output_zero_made_missing_is_written_missing(tmp_path):
    """A model output's (0, 0, 0) is a value, not a zero-coded gap: made missing, the C3D
    writer re-encodes it as missing (it kept the words, and the save's read-back refused it)."""
    from conftest import conformance_file

    src = conformance_file("c3d-org/sample09/PlugInC3D.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trial = markerfill.load(src)
    kinds = np.array(trial.extras["point_kinds"])
    zero = (trial.positions == 0).all(axis=2) & (kinds != "marker")[None, :]
    if not zero.any():
        pytest.skip("no model output of exactly (0, 0, 0) in PlugInC3D.c3d")
    row, col = np.argwhere(zero)[0]
    changed = trial.copy()
    changed.positions[row, col] = np.nan
    out = tmp_path / "out.c3d"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        markerfill.save(changed, out)
        back = markerfill.load(out)
    assert np.isnan(back.positions[row, col]).all()
    others = ~changed.missing
    np.testing.assert_array_equal(back.positions[others], changed.positions[others])
