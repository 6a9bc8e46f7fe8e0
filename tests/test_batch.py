"""``markerfill batch``: local processes and Dask through one code path, robust runs, resume."""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import markerfill
from markerfill import batch
from markerfill.cli import Environment, program
from markerfill.methods.base import FillMethod, Filled, _REGISTRY, register
from markerfill.trial import Trial

from conftest import shared_file

LABELS = [f"M{i}" for i in range(6)]
N_FRAMES = 240


def _trial(seed: int, labels=LABELS, prefix: str = "") -> Trial:
    """A smooth seeded trial (mm, 100 Hz) with two interior gaps, on markers chosen by seed."""
    rng = np.random.default_rng(seed)
    t = np.arange(N_FRAMES)[:, None] / 100.0
    freq = rng.uniform(0.3, 1.5, size=(1, len(labels) * 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, len(labels) * 3))
    pos = (200.0 * np.sin(2 * np.pi * freq * t + phase)).reshape(N_FRAMES, len(labels), 3)
    pos[40:70, seed % len(labels)] = np.nan
    pos[120:131, (seed + 2) % len(labels)] = np.nan
    return Trial(pos, [prefix + x for x in labels], 100.0, "mm")


def _env() -> Environment:
    return Environment(stdout=io.StringIO(), stderr=io.StringIO())


def _batch(*argv) -> tuple[int, Environment]:
    env = _env()
    rc = program(["batch", *map(str, argv)], env)
    return rc, env


def _rows(path: Path) -> dict[str, dict]:
    with open(path, newline="") as fh:
        return {Path(r["input"]).name: r for r in csv.DictReader(fh)}


def _no_temp_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*")]


@pytest.fixture
def session(tmp_path) -> Path:
    """in/s1: a, b (subject prefix), other (another marker set); in/s2: c, a corrupt C3D and a
    NPZ with fewer labels than markers (duplicate labels load since issue 9)."""
    root = tmp_path / "in"
    (root / "s1").mkdir(parents=True)
    (root / "s2").mkdir()
    markerfill.save(_trial(1), root / "s1" / "a.npz")
    markerfill.save(_trial(2, prefix="subj:"), root / "s1" / "b.npz")
    markerfill.save(_trial(3, labels=[f"X{i}" for i in range(5)]), root / "s1" / "other.npz")
    markerfill.save(_trial(4), root / "s2" / "c.npz")
    (root / "s2" / "bad.c3d").write_bytes(np.random.default_rng(5).bytes(700))
    good = _trial(6)
    np.savez(root / "s2" / "short.npz", positions=good.positions,
             labels=np.array(["M0", "M1", "M3", "M4", "M5"]), rate=np.float64(100.0),
             unit=np.array("mm"), first_frame=np.int64(1))
    return root


GOOD = {"a.npz", "b.npz", "other.npz", "c.npz"}
BAD = {"bad.c3d", "short.npz"}


def test_good_trials_filled_bad_ones_reported(session, tmp_path):
    out = tmp_path / "out"
    rc, env = _batch(session, "-o", out, "--method", "pchip", "--workers", 2)
    assert rc == 1  # some trials failed
    rows = _rows(out / "batch-summary.csv")
    assert set(rows) == GOOD | BAD
    for name in GOOD:
        assert rows[name]["status"] == "ok", rows[name]
        assert rows[name]["gaps"] == "2" and rows[name]["filled"] == "2" and rows[name]["left"] == "0"
        assert rows[name]["frames_filled"] == str(30 + 11)
        assert rows[name]["method"] == "pchip"
        assert float(rows[name]["seconds"]) > 0
    for name in BAD:
        assert rows[name]["status"] == "failed"
        assert rows[name]["reason"] and "\n" not in rows[name]["reason"]
    assert "5 labels for 6 markers" in rows["short.npz"]["reason"]
    # failures are reported on stderr (file, one-line reason)
    err = env.stderr.getvalue()
    for name in BAD:
        assert f"failed: {session / 's2' / name}" in err
    # outputs: filled copies for good trials, mirrored layout, nothing for bad ones, no temp files
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert written == ["batch-summary.csv", "batch-summary.json", "s1/a.npz", "s1/b.npz", "s1/other.npz", "s2/c.npz"]
    assert _no_temp_files(out) == []
    for rel in ["s1/a.npz", "s2/c.npz"]:
        src, dst = markerfill.load(session / rel), markerfill.load(out / rel)
        assert not np.isnan(dst.positions).any()
        observed = ~np.isnan(src.positions)
        assert np.array_equal(dst.positions[observed], src.positions[observed])
    doc = json.loads((out / "batch-summary.json").read_text())
    assert doc["counts"] == {"ok": 4, "skipped": 0, "failed": 2}
    assert doc["method"] == "pchip" and len(doc["trials"]) == 6
    assert "4 ok, 0 skipped, 2 failed" in env.stdout.getvalue()


def test_all_good_exit_zero_and_quiet_progress_when_piped(session, tmp_path):
    out = tmp_path / "out"
    rc, env = _batch(session / "s1", "-o", out, "--method", "linear", "--workers", 1)
    assert rc == 0
    assert env.stderr.getvalue() == ""  # no progress bar when stderr is not a terminal
    assert sorted(p.name for p in out.glob("*.npz")) == ["a.npz", "b.npz", "other.npz"]

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    env = Environment(stdout=io.StringIO(), stderr=Terminal())
    assert program(["batch", str(session / "s1"), "-o", str(out), "--method", "linear", "--force"], env) == 0
    bar = env.stderr.getvalue()
    assert "batch:" in bar and "/3 " in bar and "trial/s" in bar  # the bar is drawn on a terminal


def test_skip_resume_and_force(session, tmp_path):
    out = tmp_path / "out"
    good = [session / "s1" / "a.npz", session / "s1" / "b.npz", session / "s2" / "c.npz"]
    rc, _ = _batch(*good, "-o", out, "--method", "pchip", "--workers", 2)
    assert rc == 0
    outputs = [out / "s1" / "a.npz", out / "s1" / "b.npz", out / "s2" / "c.npz"]
    before = {p: p.stat().st_mtime_ns for p in outputs}

    first = _rows(out / "batch-summary.csv")
    rc, _ = _batch(*good, "-o", out, "--method", "pchip")  # re-run: everything up to date
    assert rc == 0
    rows = _rows(out / "batch-summary.csv")
    assert {r["status"] for r in rows.values()} == {"skipped"}
    for name, row in rows.items():  # the numbers of the run that wrote each output are kept
        assert (row["gaps"], row["filled"], row["left"]) == (first[name]["gaps"], first[name]["filled"], "0")
    assert {p: p.stat().st_mtime_ns for p in outputs} == before

    outputs[1].unlink()  # an interrupted batch: one output missing -> only that one is redone
    rc, _ = _batch(*good, "-o", out, "--method", "pchip")
    rows = _rows(out / "batch-summary.csv")
    assert [rows[n]["status"] for n in ("a.npz", "b.npz", "c.npz")] == ["skipped", "ok", "skipped"]
    assert outputs[0].stat().st_mtime_ns == before[outputs[0]]

    newer = outputs[2].stat().st_mtime_ns + 10**9  # input edited after its output was written
    os.utime(good[2], ns=(newer, newer))
    rc, _ = _batch(*good, "-o", out, "--method", "pchip")
    rows = _rows(out / "batch-summary.csv")
    assert [rows[n]["status"] for n in ("a.npz", "b.npz", "c.npz")] == ["skipped", "skipped", "ok"]

    rc, _ = _batch(*good, "-o", out, "--method", "pchip", "--force")
    assert {r["status"] for r in _rows(out / "batch-summary.csv").values()} == {"ok"}
    assert outputs[0].stat().st_mtime_ns > before[outputs[0]]


def test_interrupted_batch_resumes(session, tmp_path, monkeypatch, test_methods):
    folder = tmp_path / "many"
    folder.mkdir()
    for i in range(8):
        markerfill.save(_trial(30 + i), folder / f"t{i}.npz")
    out = tmp_path / "out"
    plan = batch.plan_batch([folder], out, method="test-batch-slow")
    seen = []

    def stop_after_two(result):
        seen.append(result)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        with batch.LocalExecutor(1, initializer=_register_test_methods) as ex:
            batch.run_batch(plan, ex, on_result=stop_after_two)
    assert [r.status for r in info.value.results] == ["ok", "ok"]
    assert _no_temp_files(out) == []
    done = {p.name for p in out.glob("*.npz")}
    assert 2 <= len(done) < 8  # the queue was dropped; trials already started may finish
    for name in done:  # whatever was written is whole
        assert not np.isnan(markerfill.load(out / name).positions).any()
    again = batch.plan_batch([folder], out, method="pchip")
    assert {j.input.name for j in again.jobs} == {f"t{i}.npz" for i in range(8)} - done
    assert len(again.skipped) == len(done)

    # the command line: Ctrl-C gives exit code 130 and a summary of every trial
    real = batch.run_batch

    def interrupted(plan, executor, **kw):  # Ctrl-C right after the first result
        report = kw["on_result"]

        def on_result(result):
            report(result)
            raise KeyboardInterrupt

        return real(plan, executor, **{**kw, "on_result": on_result})

    monkeypatch.setattr(batch, "run_batch", interrupted)
    for p in out.glob("*.npz"):
        p.unlink()
    rc, env = _batch(folder, "-o", out, "--method", "pchip", "--workers", 1)
    assert rc == 130
    rows = _rows(out / "batch-summary.csv")
    assert len(rows) == 8 and sum(r["status"] == "ok" for r in rows.values()) == 1
    assert sum(r["reason"] == "interrupted before it finished" for r in rows.values()) == 7
    monkeypatch.setattr(batch, "run_batch", real)
    rc, _ = _batch(folder, "-o", out, "--method", "pchip", "--workers", 1)
    rows = _rows(out / "batch-summary.csv")
    assert rc == 0 and {r["status"] for r in rows.values()} <= {"ok", "skipped"}
    assert sum(r["status"] == "skipped" for r in rows.values()) >= 1


def test_inputs_files_folders_globs_and_layout(session, tmp_path):
    files, root = batch.find_trials([session])
    assert root == session.resolve()
    assert {p.name for p in files} == GOOD | BAD
    files, root = batch.find_trials([str(session / "**" / "*.npz")])
    assert root == session.resolve() and {p.name for p in files} == GOOD | {"short.npz"}
    files, root = batch.find_trials([str(session / "s*")])  # a pattern matching folders
    assert root == session.resolve() and {p.name for p in files} == GOOD | BAD
    files, root = batch.find_trials([session / "s1" / "a.npz", session / "s2" / "c.npz"])
    assert root == session.resolve()  # the deepest common folder of the inputs
    files, root = batch.find_trials([session], extensions=["c3d"])
    assert [p.name for p in files] == ["bad.c3d"]
    with pytest.raises(FileNotFoundError):
        batch.find_trials([session / "nothing-here"])
    # an output folder inside the input folder is never searched
    plan = batch.plan_batch([session], session / "filled", method="pchip")
    assert all("filled" not in p.parts for p in map(Path, plan.order))
    assert {j.output.relative_to((session / "filled").resolve()).as_posix() for j in plan.jobs} >= {"s1/a.npz", "s2/c.npz"}

    out = tmp_path / "flat"
    rc, _ = _batch(session / "s2" / "c.npz", "-o", out, "--method", "pchip")
    assert rc == 0 and (out / "c.npz").is_file()


def test_usage_errors(session, tmp_path, monkeypatch):
    assert _batch(session, "-o", tmp_path / "o", "--method", "no-such-method")[0] == 2
    assert _batch(session, "-o", tmp_path / "o", "--method", "pchip", "--option", "nope=1")[0] == 2
    assert _batch(tmp_path / "missing", "-o", tmp_path / "o", "--method", "pchip")[0] == 2
    assert _batch(session, "-o", tmp_path / "o", "--method", "pchip", "--workers", 0)[0] == 2
    assert _batch(session, "-o", tmp_path / "o", "--method", "pchip", "--format", "xyz")[0] == 2
    assert _batch(session, "-o", tmp_path / "o", "--method", "pchip", "--summary", tmp_path / "s.txt")[0] == 2
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # the optional extra not installed
    rc, env = _batch(session, "-o", tmp_path / "o", "--method", "pchip", "--scheduler", "tcp://127.0.0.1:1")
    assert rc == 2 and "markerfill[dask]" in env.stderr.getvalue()
    assert not (tmp_path / "o").exists()  # nothing written for a usage error


# -- training partners ---------------------------------------------------------------------------
class _MeanOfTraining(FillMethod):
    """Test method: each gap sample = mean of the training trials at that frame and marker."""

    name = "test-batch-mean"
    uses_training = True
    model_based = False  # copies training values verbatim: the acceptance step's checks would reject them

    def __init__(self):  # no parameters
        pass

    def fill(self, trial, gaps, training=()):
        out = Filled.empty(trial)
        if not training:
            return out
        stack = np.stack([t.positions[: trial.n_frames] for t in training])
        mean = stack.sum(axis=0) / len(training)
        for g in gaps:
            out.positions[g.first : g.stop, g.marker] = mean[g.first : g.stop, g.marker]
        return out


class _CrashOnLabel(FillMethod):
    """Test method: kills its worker process on a 50 Hz trial, fills nothing elsewhere."""

    name = "test-batch-crash"

    def __init__(self):  # no parameters
        pass

    def fill(self, trial, gaps, training=()):
        if trial.rate == 50.0:
            os._exit(3)
        return Filled.empty(trial)


class _SlowPchip(FillMethod):
    """Test method: pchip after a pause of 0.3 s (to interrupt a batch mid-way)."""

    name = "test-batch-slow"

    def __init__(self):  # no parameters
        pass

    def fill(self, trial, gaps, training=()):
        time.sleep(0.3)
        return markerfill.get_method("pchip").fill(trial, gaps, training)


_TEST_METHODS = (_MeanOfTraining, _CrashOnLabel, _SlowPchip)


def _register_test_methods():
    """Worker initializer (and fixture body): workers are fresh processes, they import this."""
    for cls in _TEST_METHODS:
        register(cls)


@pytest.fixture
def test_methods():
    _register_test_methods()
    yield
    for cls in _TEST_METHODS:
        _REGISTRY.pop(cls.name, None)


def _run_api(inputs, out, method, workers=2, **kw):
    """A batch through the Python API, on local processes that register the test methods."""
    plan = batch.plan_batch(inputs, out, method=method)
    with batch.LocalExecutor(workers, initializer=_register_test_methods) as ex:
        results = batch.run_batch(plan, ex, **kw)
    return {Path(r.input).name: r for r in results}


def test_train_from_session_partners(session, tmp_path, test_methods):
    out = tmp_path / "out"
    rows = _run_api([session], out, "test-batch-mean", train_from_session=True)
    # a and b (same marker set, prefix ignored) train each other; other has its own set;
    # c is alone in s2 (the bad trials there train nobody)
    assert {n: rows[n].train for n in GOOD} == {"a.npz": 1, "b.npz": 1, "other.npz": 0, "c.npz": 0}
    assert {rows[n].status for n in BAD} == {"failed"}
    a_in, b_in = markerfill.load(session / "s1" / "a.npz"), markerfill.load(session / "s1" / "b.npz")
    a_out = markerfill.load(out / "s1" / "a.npz")
    gap = np.isnan(a_in.positions)
    assert gap.any() and np.array_equal(a_out.positions[gap], b_in.positions[gap])
    # without partners the learning method fills nothing
    assert rows["c.npz"].status == "ok" and rows["c.npz"].left == 2

    plan = batch.plan_batch([session / "s1"], tmp_path / "o2", method="test-batch-mean")
    sets = {j.input: batch.session_key(markerfill.load(j.input)) for j in plan.jobs}
    partners = {j.input.name: [p.name for p in j.train] for j in batch.assign_session_partners(plan.jobs, sets)}
    assert partners == {"a.npz": ["b.npz"], "b.npz": ["a.npz"], "other.npz": []}


def test_max_train_keeps_the_nearest_partners():
    folder = Path("/session")
    names = [folder / f"t{i}.c3d" for i in range(5)]
    sets = {p: frozenset(LABELS) for p in names}
    sets[folder / "x.c3d"] = frozenset(["other"])
    jobs = [batch.Job(p, Path("/out") / p.name) for p in sets]
    got = {j.input.name: [p.name for p in j.train] for j in batch.assign_session_partners(jobs, sets, max_train=2)}
    assert got == {"t0.c3d": ["t1.c3d", "t2.c3d"], "t1.c3d": ["t0.c3d", "t2.c3d"], "t2.c3d": ["t1.c3d", "t3.c3d"],
                   "t3.c3d": ["t2.c3d", "t4.c3d"], "t4.c3d": ["t2.c3d", "t3.c3d"], "x.c3d": []}
    every = {j.input.name: len(j.train) for j in batch.assign_session_partners(jobs, sets)}
    assert every == {**{f"t{i}.c3d": 4 for i in range(5)}, "x.c3d": 0}


def test_train_from_session_on_the_command_line(session, tmp_path):
    learners = [n for n, cls in markerfill.available_methods().items() if cls.uses_training]
    rc, env = _batch(session / "s1", "-o", tmp_path / "o1", "--method", "pchip", "--train-from-session")
    assert rc == 0 and "does not use training data" in env.stderr.getvalue()
    assert _batch(session / "s1", "-o", tmp_path / "o3", "--method", "pchip", "--max-train", 2)[0] == 2
    if not learners:
        pytest.skip("no registered method uses training data")
    rc, env = _batch(session / "s1", "-o", tmp_path / "o2", "--method", learners[0], "--train-from-session")
    rows = _rows(tmp_path / "o2" / "batch-summary.csv")
    assert {n: rows[n]["train"] for n in rows} == {"a.npz": "1", "b.npz": "1", "other.npz": "0"}


def test_a_trial_that_kills_its_worker_is_isolated(tmp_path, test_methods):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(4):
        markerfill.save(_trial(10 + i), folder / f"t{i}.npz")
    killer = _trial(20)
    killer.rate = 50.0
    markerfill.save(killer, folder / "killer.npz")
    rows = _run_api([folder], tmp_path / "out", "test-batch-crash")
    assert rows["killer.npz"].status == "failed" and "worker process died" in rows["killer.npz"].reason
    assert {rows[f"t{i}.npz"].status for i in range(4)} == {"ok"}


def test_workers_run_with_one_blas_thread():
    before = _worker_environment()
    with batch.LocalExecutor(1) as ex:
        inside = ex.submit(_worker_environment).result()
    assert inside == {k: before[k] or "1" for k in batch.BLAS_THREAD_VARS}  # what the user set is kept
    assert _worker_environment() == before  # the caller's environment is restored


def _worker_environment() -> dict:
    return {k: os.environ.get(k) for k in batch.BLAS_THREAD_VARS}


def _allocator_environment() -> dict:
    return {k: os.environ.get(k) for k in batch.ALLOCATOR_VARS}


def test_workers_get_the_allocator_settings_unless_the_user_set_them_or_declined(monkeypatch):
    # (the environment a pool's fork server starts with; the server is started once per process,
    # so the cases other than the default are checked on the environment given to it)
    if any(k in os.environ for k in batch.ALLOCATOR_VARS):
        pytest.skip("this shell sets glibc's allocator variables itself (they are then left alone)")
    for k in batch.ALLOCATOR_VARS:
        monkeypatch.delenv(k, raising=False)
    assert {k: v for k, v in batch.LocalExecutor(1)._worker_env().items() if k in batch.ALLOCATOR_VARS} \
        == batch.ALLOCATOR_VARS
    assert not set(batch.LocalExecutor(1, allocator=False)._worker_env()) & set(batch.ALLOCATOR_VARS)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")  # the user's own setting: both left alone
    assert not set(batch.LocalExecutor(1)._worker_env()) & set(batch.ALLOCATOR_VARS)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    with batch.LocalExecutor(1) as ex:  # and a worker does run with them, the caller's environment kept
        got = ex.submit(_allocator_environment).result()
    assert got == batch.ALLOCATOR_VARS
    assert _allocator_environment() == {k: None for k in batch.ALLOCATOR_VARS}



def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return sorted({int(i["num_threads"]) for i in threadpool_info() if i.get("user_api") == "blas"})


def test_each_pool_gets_its_own_blas_threads_though_the_fork_server_is_shared():
    """The fork server keeps the environment of the first pool of a process; a later pool with
    more BLAS threads still gets them (set at run time in each worker), and one with fewer too."""
    if any(k in os.environ for k in batch.BLAS_THREAD_VARS):
        pytest.skip("this shell sets the BLAS thread variables itself (they are then left alone)")
    if not _blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can see")
    for n in (1, 2, 1):
        with batch.LocalExecutor(1, blas_threads=n) as ex:
            assert ex.submit(_blas_threads).result() == [n]


# -- Dask -------------------------------------------------------------------------------------------
@pytest.fixture
def dask_client():
    distributed = pytest.importorskip("dask.distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                       dashboard_address=":0", silence_logs=40)
    client = distributed.Client(cluster, set_as_default=False)
    yield client
    client.close()
    cluster.close()


def test_dask_gives_the_same_outputs_as_local_processes(session, tmp_path, dask_client):
    local, dask_out, api_out = tmp_path / "local", tmp_path / "dask", tmp_path / "api"
    rc_local, _ = _batch(session, "-o", local, "--method", "pchip", "--workers", 2)
    rc_dask, env = _batch(session, "-o", dask_out, "--method", "pchip", "--scheduler", dask_client.scheduler.address)
    assert rc_local == rc_dask == 1, env.stderr.getvalue()
    assert "Dask scheduler" in env.stdout.getvalue()
    plan = batch.plan_batch([session], api_out, method="pchip")
    with batch.DaskExecutor(dask_client) as ex:  # a client the caller owns stays open
        results = batch.run_batch(plan, ex)
    assert dask_client.status == "running"
    assert {Path(r.input).name: r.status for r in results} == {**{n: "ok" for n in GOOD}, **{n: "failed" for n in BAD}}
    for out in (dask_out, api_out):
        for name in ["s1/a.npz", "s1/b.npz", "s1/other.npz", "s2/c.npz"]:
            assert markerfill.load(out / name).equals(markerfill.load(local / name))
        assert not (out / "s2" / "short.npz").exists() and _no_temp_files(out) == []
    a, b = _rows(local / "batch-summary.csv"), _rows(dask_out / "batch-summary.csv")
    for name in GOOD | BAD:
        for key in ("status", "reason", "gaps", "filled", "left", "frames_filled"):
            assert a[name][key] == b[name][key]


# -- C3D -----------------------------------------------------------------------------------------
def _c3d_writable(tmp_path) -> bool:
    try:
        markerfill.save(_trial(0), tmp_path / "probe.c3d")
    except Exception:  # noqa: BLE001 - the writer has not landed
        return False
    (tmp_path / "probe.c3d").unlink()
    return True


def test_c3d_trials_and_output_format(session, tmp_path):
    if not _c3d_writable(tmp_path):
        pytest.skip("C3D writing is not available")
    markerfill.save(_trial(7), session / "s2" / "d.c3d")
    out = tmp_path / "out"
    rc, _ = _batch(session, "-o", out, "--method", "pchip", "--format", "c3d", "--ext", "npz,c3d")
    assert rc == 1
    rows = _rows(out / "batch-summary.csv")
    assert rows["d.c3d"]["status"] == "ok" and rows["d.c3d"]["filled"] == "2"
    assert rows["bad.c3d"]["status"] == "failed"
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.c3d")) == [
        "s1/a.c3d", "s1/b.c3d", "s1/other.c3d", "s2/c.c3d", "s2/d.c3d"]
    filled = markerfill.load(out / "s1" / "a.c3d")
    assert filled.labels == LABELS and not np.isnan(filled.positions).any()


def test_real_trial_with_real_gaps(tmp_path):
    src = shared_file("gait/Eb015pr.c3d")
    folder = tmp_path / "gait"
    folder.mkdir()
    (folder / src.name).write_bytes(src.read_bytes())
    rc, _ = _batch(folder, "-o", tmp_path / "out", "--method", "pchip", "--workers", 1)
    assert rc == 0
    row = _rows(tmp_path / "out" / "batch-summary.csv")[src.name]
    assert row["status"] == "ok" and int(row["gaps"]) >= 1 and int(row["frames_filled"]) > 0
    assert (tmp_path / "out" / src.name).is_file()


def test_fill_one_in_process_and_its_cache(session, tmp_path):
    src = (session / "s1" / "a.npz").resolve()
    res = batch.fill_one(batch.Job(src, tmp_path / "a.npz", "pchip"))
    assert res.status == "ok" and res.frames_filled == 41 and res.seconds >= res.fill_seconds >= 0
    assert all(key[0] != str(src) for key in batch._CACHE)  # a trial only filled is not kept
    assert batch.read_marker_set(src)[1] == frozenset(LABELS)
    assert any(key[0] == str(src) for key in batch._CACHE)  # a scanned one is (it may train others)
    bad = batch.fill_one(batch.Job(src, tmp_path / "no" / "x.xyz", "pchip"))
    assert bad.status == "failed" and "unknown file format" in bad.reason
    assert not (tmp_path / "no").exists()
