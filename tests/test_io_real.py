"""Real trials under MARKERFILL_DATA: counts, units, gaps, and exact round trips."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import markerfill
from conftest import shared_file

# file, frames, markers (points stored), rate (Hz), unit -- from the data README
TABLE = [
    ("cmu/85_02.c3d", 810, 41, 120.0, "mm"),
    ("cmu/85_12.c3d", 4499, 41, 120.0, "mm"),
    ("cmu/135_02.c3d", 5202, 41, 120.0, "mm"),
    ("hdm05/HDM_mm_01-02_03_120.c3d", 3990, 44, 120.0, "mm"),
    ("hdm05/HDM_bd_05-01_01_120.c3d", 5920, 44, 120.0, "mm"),
    ("pig/tennis_serve.c3d", 1092, 39, 50.0, "m"),
    ("gait/Eb015pr.c3d", 450, 26, 50.0, "mm"),
]
IDS = [row[0] for row in TABLE]


@functools.lru_cache(maxsize=None)
def _cached(name: str) -> markerfill.Trial:
    return markerfill.load(shared_file(name))


def load(name: str) -> markerfill.Trial:
    """The trial of a shared file, read once per test session; a copy, so tests may change it."""
    return _cached(name).copy()


def test_every_shared_c3d_is_in_the_table(data):
    found = sorted(str(p.relative_to(data)) for p in data.rglob("*") if p.suffix.lower() == ".c3d")
    assert found == sorted(IDS)  # a new file must get its row (and so its count checks) here


@pytest.mark.parametrize("name,frames,markers,rate,unit", TABLE, ids=IDS)
def test_counts_rate_unit(name, frames, markers, rate, unit):
    trial = load(name)
    assert trial.positions.shape == (frames, markers, 3)
    assert trial.rate == rate
    assert trial.unit == unit
    assert trial.first_frame == 1
    assert trial.residuals.shape == (frames, markers)


@pytest.mark.parametrize("name", [row[0] for row in TABLE if not row[0].startswith("gait/")])
def test_ground_truth_files_have_no_gaps(name):
    trial = load(name)
    assert len(markerfill.find_gaps(trial)) == 0
    assert not trial.missing.any()


def test_gait_trial_real_gaps():
    trial = load("gait/Eb015pr.c3d")
    gaps = markerfill.find_gaps(trial)
    assert len(gaps) == 12
    assert max(g.length for g in gaps) == 47
    assert gaps.n_missing == 226  # samples flagged by a negative residual in the file
    assert np.isnan(trial.residuals[trial.missing]).all()
    assert (trial.residuals[~trial.missing] >= 0).all()


@pytest.mark.parametrize("name", IDS)
def test_c3d_round_trip_exact(name, tmp_path):
    source = shared_file(name)
    trial = load(name)
    out = markerfill.save(trial, tmp_path / "out.c3d")
    back = markerfill.load(out)
    assert back.equals(trial)
    assert np.array_equal(back.residuals, trial.residuals, equal_nan=True)
    # an unchanged trial is written by patching nothing: the file comes back byte for byte
    assert out.read_bytes() == source.read_bytes()


def test_hdm05_unlabelled_points_and_single_zero_coordinates():
    for name, zeros in [("hdm05/HDM_mm_01-02_03_120.c3d", 47), ("hdm05/HDM_bd_05-01_01_120.c3d", 108)]:
        trial = load(name)
        assert [trial.labels[i] for i in np.flatnonzero(~trial.fillable)] == ["*0", "*1", "*2"]
        labelled = trial.positions[:, trial.fillable]
        assert int((labelled == 0.0).sum()) == zeros  # single zero coordinates, all observed
        assert not trial.missing.any()


def test_tennis_is_in_metres():
    trial = load("pig/tennis_serve.c3d")
    mm = trial.in_mm()
    assert trial.unit == "m" and mm.unit == "mm"
    assert np.array_equal(mm.positions, trial.positions * 1000.0)
    assert 0.5 < np.nanmax(np.abs(trial.positions)) < 10.0  # a person in a room, in metres


def _gait_filled(tmp_path):
    """Eb015pr with every gap filled by a constant (residual 0), written and parsed by ezc3d."""
    ezc3d = pytest.importorskip("ezc3d")
    source = shared_file("gait/Eb015pr.c3d")
    trial = load("gait/Eb015pr.c3d")
    filled = trial.copy()
    gap = filled.missing.copy()
    filled.positions[gap] = np.float32(100.25)
    filled.residuals[gap] = 0.0
    out = markerfill.save(filled, tmp_path / "filled.c3d")
    return trial, filled, gap, out, ezc3d.c3d(str(source)), ezc3d.c3d(str(out))


def test_gait_fill_write_keeps_analogs_events_parameters(tmp_path):
    trial, filled, gap, out, before, after = _gait_filled(tmp_path)
    back = markerfill.load(out)
    assert back.equals(filled) and not back.missing.any()
    assert (back.residuals[gap] == 0).all()
    assert np.array_equal(back.residuals[~gap], trial.residuals[~gap])
    assert np.array_equal(after["data"]["analogs"], before["data"]["analogs"])
    assert after["header"]["events"] == before["header"]["events"]
    for group in before["parameters"].keys():
        for name, param in before["parameters"][group].items():
            if name != "__METADATA__":
                assert np.array_equal(
                    np.asarray(after["parameters"][group][name]["value"]), np.asarray(param["value"])
                ), f"{group}:{name}"
    assert len(after["parameters"]["POINT"]["LABELS"]["value"]) == 48  # the labels beyond the 26 points


def test_gait_filled_file_second_reader(tmp_path):
    c3d = pytest.importorskip("c3d")
    import warnings

    _, filled, _, out, _, _ = _gait_filled(tmp_path)
    with open(out, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = np.array([p for _, p, _ in c3d.Reader(fh).read_frames()])
    observed = frames[..., 3] >= 0
    assert observed.all()
    assert np.array_equal(frames[..., :3].astype(np.float64), filled.positions)
    assert np.allclose(frames[..., 3], filled.residuals, atol=1e-6)  # spec residual byte x |POINT:SCALE|


@pytest.mark.parametrize("ext", [".trc", ".csv", ".npz"])
@pytest.mark.parametrize("name", IDS)
def test_text_and_npz_round_trip_positions(name, ext, tmp_path):
    trial = load(name)
    if ext != ".npz" and trial.n_frames > 1000:
        # printing floats exactly costs ~1 us a number: text formats get the first 1000 frames
        # of the long files (every marker, label and unit; the code path is the same per row)
        trial = trial.select_frames(0, 1000)
    back = markerfill.load(markerfill.save(trial, tmp_path / f"out{ext}"))
    assert back.equals(trial)  # labels, rate, unit, first frame, positions bit for bit, NaN in place
    assert back.fillable.tolist() == trial.fillable.tolist()
    if ext == ".npz":
        assert np.array_equal(back.residuals, trial.residuals, equal_nan=True)
