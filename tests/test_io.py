"""Round trips through every format, on synthetic trials (seeded)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import markerfill
from markerfill.io import c3d as c3d_format
from markerfill.trial import Trial


def make_trial(frames=60, markers=5, *, unit="mm", rate=100.0, first_frame=1, seed=0, residuals=True):
    """A seeded trial with gaps (one at the start, one inside, one at the end) and a `*0` point."""
    rng = np.random.default_rng(seed)
    # float32-representable values: C3D stores float32, so only those round-trip bit for bit
    pos = (rng.normal(size=(frames, markers, 3)) * 300.0).astype(np.float32).astype(np.float64)
    for column, rows in ((1, slice(0, 4)), (2, slice(20, 31)), (3, slice(-3, None))):
        if column < markers - 1:
            pos[rows, column] = np.nan
    labels = [f"subj:M{i}" for i in range(markers - 1)] + ["*0"]
    res = None
    if residuals:
        res = rng.integers(0, 200, size=(frames, markers)) * 0.01
        res[np.isnan(pos).any(axis=2)] = np.nan
    return Trial(pos, labels, rate, unit, first_frame, res)


def same_trial(a: Trial, b: Trial) -> None:
    assert b.labels == a.labels
    assert b.rate == a.rate
    assert b.unit == a.unit
    assert b.first_frame == a.first_frame
    assert b.positions.shape == a.positions.shape
    assert np.array_equal(np.isnan(b.positions), np.isnan(a.positions))
    assert np.array_equal(b.positions, a.positions, equal_nan=True)  # bit for bit where observed


# -- C3D ------------------------------------------------------------------------------------------
def test_c3d_fresh_round_trip(tmp_path):
    trial = make_trial(unit="m", rate=120.0, first_frame=7)
    out = markerfill.save(trial, tmp_path / "t.c3d")
    back = markerfill.load(out)
    same_trial(trial, back)
    # fresh files store residuals in steps of max/255: equal to within half a step
    step = np.nanmax(trial.residuals) / 255
    obs = ~trial.missing
    assert np.isnan(back.residuals[~obs]).all()
    assert np.max(np.abs(back.residuals[obs] - trial.residuals[obs])) <= step / 2 + 1e-6
    assert back.fillable.tolist() == [True] * 4 + [False]


def test_c3d_reread_write_is_exact_including_residuals(tmp_path):
    first = markerfill.load(markerfill.save(make_trial(), tmp_path / "a.c3d"))
    second = markerfill.load(markerfill.save(first, tmp_path / "b.c3d"))
    same_trial(first, second)
    assert np.array_equal(first.residuals, second.residuals, equal_nan=True)
    assert (tmp_path / "a.c3d").read_bytes() == (tmp_path / "b.c3d").read_bytes()


def test_c3d_without_residuals_and_uppercase_suffix(tmp_path):
    trial = make_trial(residuals=False)
    back = markerfill.load(markerfill.save(trial, tmp_path / "T.C3D"))
    same_trial(trial, back)
    assert (back.residuals[~back.missing] == 0).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["T.C3D"]


def test_c3d_filled_samples_get_residual_zero_and_observed_keep_theirs(tmp_path):
    trial = markerfill.load(markerfill.save(make_trial(), tmp_path / "a.c3d"))
    filled = trial.copy()
    gap = filled.missing.copy()
    filled.positions[gap] = np.float32(12.5)
    filled.residuals[gap] = 0.0
    filled.positions[40, 0] = np.nan  # a sample deleted by the user is written as missing
    filled.residuals[40, 0] = np.nan
    back = markerfill.load(markerfill.save(filled, tmp_path / "b.c3d"))
    same_trial(filled, back)
    assert (back.residuals[gap] == 0).all()
    keep = ~gap & ~filled.missing
    assert np.array_equal(back.residuals[keep], trial.residuals[keep])


def test_c3d_zero_rule(tmp_path):
    trial = make_trial(residuals=False)
    trial.positions[10, 0] = 0.0  # all three exactly zero: missing by default
    trial.positions[11, 0, 1] = 0.0  # one zero coordinate: an observed marker crossing an axis
    path = tmp_path / "z.c3d"
    c3d_format.write(trial, path)  # straight to the format, so the zeros are written as observed
    default = markerfill.load(path)
    assert default.missing[10, 0] and np.isnan(default.residuals[10, 0])
    assert not default.missing[11, 0] and default.positions[11, 0, 1] == 0.0
    kept = markerfill.load(path, zero_is_missing=False)
    assert not kept.missing[10, 0]
    assert np.array_equal(kept.positions[10, 0], [0.0, 0.0, 0.0])
    assert kept.missing.sum() == default.missing.sum() - 1


def test_c3d_more_than_255_labels(tmp_path):
    trial = make_trial(frames=8, markers=300, residuals=False)
    back = markerfill.load(markerfill.save(trial, tmp_path / "many.c3d"))
    same_trial(trial, back)
    assert len(back.labels) == 300 and back.labels[299] == "*0"


def test_c3d_second_reader_agrees(tmp_path):
    c3d = pytest.importorskip("c3d")
    trial = make_trial(first_frame=3)
    path = markerfill.save(trial, tmp_path / "t.c3d")
    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the c3d package warns about optional parameters
        reader = c3d.Reader(fh)
        assert reader.header.first_frame == 3
        assert [x.strip() for x in reader.point_labels] == trial.labels
        frames = np.array([p for _, p, _ in reader.read_frames()])
    missing = frames[..., 3] < 0
    assert np.array_equal(missing, trial.missing)
    assert np.array_equal(frames[..., :3][~missing].astype(np.float64), trial.positions[~trial.missing])


def test_c3d_relabelled_trial_keeps_original_parameters(tmp_path):
    trial = markerfill.load(markerfill.save(make_trial(), tmp_path / "a.c3d"))
    renamed = trial.copy()
    renamed.labels[0] = "subj:NEW"
    back = markerfill.load(markerfill.save(renamed, tmp_path / "b.c3d"))
    same_trial(renamed, back)
    assert np.array_equal(back.residuals, trial.residuals, equal_nan=True)


def test_c3d_frame_count_change_warns_and_writes_fresh(tmp_path):
    trial = markerfill.load(markerfill.save(make_trial(), tmp_path / "a.c3d"))
    short = trial.select_frames(0, 30)
    short.extras = trial.extras  # keep the original's bytes on purpose
    with pytest.warns(UserWarning, match="frame count changed"):
        back = markerfill.load(markerfill.save(short, tmp_path / "b.c3d"))
    same_trial(short, back)


def test_copy_shares_c3d_bytes():
    trial = markerfill.Trial(np.zeros((2, 1, 3)), ["A"], 100.0, extras={"c3d": b"x" * 1000})
    assert trial.copy().extras["c3d"] is trial.extras["c3d"]


# -- NPZ ------------------------------------------------------------------------------------------
def test_npz_round_trip_exact(tmp_path):
    trial = make_trial(unit="cm", rate=59.94, first_frame=101)
    trial.positions[5, 0] = np.float64(1 / 3)  # not float32-representable: npz keeps float64
    back = markerfill.load(markerfill.save(trial, tmp_path / "t.npz"))
    same_trial(trial, back)
    assert np.array_equal(back.residuals, trial.residuals, equal_nan=True)


def test_npz_keeps_c3d_bytes_for_a_later_c3d_save(tmp_path):
    source = markerfill.save(make_trial(), tmp_path / "a.c3d")
    trial = markerfill.load(markerfill.save(markerfill.load(source), tmp_path / "t.npz"))
    assert trial.extras["c3d"] == source.read_bytes()
    assert markerfill.save(trial, tmp_path / "b.c3d").read_bytes() == source.read_bytes()


# -- TRC ------------------------------------------------------------------------------------------
def test_trc_round_trip_exact(tmp_path):
    trial = make_trial(unit="m", rate=59.94, first_frame=12, residuals=False)
    trial.positions[5, 0] = np.float64(1 / 3)  # any float64 survives the text
    back = markerfill.load(markerfill.save(trial, tmp_path / "t.trc"))
    same_trial(trial, back)
    assert back.residuals is None


def test_trc_layout_is_what_opensim_reads(tmp_path):
    trial = make_trial(frames=3, markers=2, rate=120.0, first_frame=5, residuals=False)
    lines = markerfill.save(trial, tmp_path / "t.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    assert header == {
        "DataRate": "120", "CameraRate": "120", "NumFrames": "3", "NumMarkers": "2", "Units": "mm",
        "OrigDataRate": "120", "OrigDataStartFrame": "5", "OrigNumFrames": "3",
    }
    assert lines[3].split("\t") == ["Frame#", "Time", "subj:M0", "", "", "*0", "", ""]
    assert lines[4].split("\t") == ["", "", "X1", "Y1", "Z1", "X2", "Y2", "Z2"]
    assert lines[5] == ""
    row = lines[6].split("\t")
    assert row[0] == "5" and float(row[1]) == pytest.approx(4 / 120)
    assert len(row) == 8


TRC_TEXT = (
    "PathFileType\t4\t(X/Y/Z)\twalk.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "60\t120\t3\t2\tmm\t120\t7\t900\n"
    "Frame#\tTime\tA\t\t\tB\t\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n"
    "\n"
    "7\t0.0\t1\t2\t3\t4\t5\t6\t\n"
    "8\t0.123\t\t\t\tnan\tNaN\tNAN\n"
    "9\t0.2\t1.5\t2.5\t3.5\t\t\t\n"
)


def test_trc_reads_rate_from_header_not_time_and_keeps_fields(tmp_path):
    path = tmp_path / "walk.trc"
    path.write_text(TRC_TEXT)
    trial = markerfill.load(path)
    assert trial.rate == 60.0  # DataRate, although the Time column says otherwise
    assert trial.first_frame == 7 and trial.labels == ["A", "B"]
    assert trial.missing.tolist() == [[False, False], [True, True], [False, True]]
    assert np.array_equal(trial.positions[2, 0], [1.5, 2.5, 3.5])
    lines = markerfill.save(trial, tmp_path / "out.trc").read_text().splitlines()
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\twalk.trc"
    assert lines[2] == "60\t120\t3\t2\tmm\t120\t7\t900"  # CameraRate and Orig* written back unchanged


# -- CSV ------------------------------------------------------------------------------------------
def test_csv_round_trip_exact(tmp_path):
    trial = make_trial(unit="cm", rate=100.0, first_frame=3, residuals=False)
    trial.positions[5, 0] = np.float64(1 / 3)
    path = markerfill.save(trial, tmp_path / "t.csv")
    assert path.read_text().splitlines()[0] == "# rate=100 unit=cm first_frame=3"
    back = markerfill.load(path)
    same_trial(trial, back)


def test_csv_label_with_comma_and_underscore(tmp_path):
    trial = Trial(np.arange(12.0).reshape(2, 2, 3), ["a,b", "L_ASI"], 50.0, "mm")
    back = markerfill.load(markerfill.save(trial, tmp_path / "t.csv"))
    same_trial(trial, back)


def test_csv_options_and_minimal_layout(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("A_X,A_Y,A_Z\n1,2,3\n,,\nnan,NaN,5\n")
    trial = markerfill.load(path, rate=200, unit="m")
    assert (trial.rate, trial.unit, trial.first_frame) == (200.0, "m", 1)
    assert trial.missing.tolist() == [[False], [True], [True]]
    with pytest.raises(markerfill.io.FormatError, match="no frame rate"):
        markerfill.load(path, unit="mm")
    with pytest.raises(markerfill.io.FormatError, match="no length unit"):
        markerfill.load(path, rate=100)


def test_csv_frame_column_gives_first_frame_and_option_conflicts_are_errors(tmp_path):
    path = tmp_path / "f.csv"
    path.write_text("# rate=120 unit=mm\nframe,time,A_X,A_Y,A_Z\n41,0,1,2,3\n42,0,4,5,6\n")
    assert markerfill.load(path).first_frame == 41
    assert markerfill.load(path, rate=120).rate == 120.0
    with pytest.raises(markerfill.io.FormatError, match="rate=100.0 given, but the file says rate=120.0"):
        markerfill.load(path, rate=100)


@pytest.mark.parametrize("ext", [".c3d", ".trc", ".csv", ".npz"])
def test_every_format_round_trips_positions(tmp_path, ext):
    trial = make_trial(seed=3, residuals=ext in (".c3d", ".npz"))
    back = markerfill.load(markerfill.save(trial, tmp_path / f"t{ext}"))
    same_trial(trial, back)
    assert markerfill.find_gaps(back).gaps == markerfill.find_gaps(trial).gaps


def test_c3d_integer_format_written_by_another_library(tmp_path):
    """Integer C3D (POINT:SCALE > 0, made by the c3d package): read, fill, patch, re-read."""
    c3d = pytest.importorskip("c3d")
    rng = np.random.default_rng(5)
    writer = c3d.Writer(point_rate=100.0, point_scale=0.1, point_units="mm  ")
    frames = []
    for i in range(20):
        points = np.zeros((3, 5))
        points[:, :3] = np.round(rng.normal(size=(3, 3)) * 1000) / 10  # 0.1 mm steps
        points[:, 3], points[:, 4] = 0.5, 3  # residual 0.5 mm, camera mask 0b11
        if 5 <= i < 9:
            points[1, 3] = -1  # a 4-frame gap
        frames.append((points, np.zeros((0, 0))))
    writer.add_frames(frames)
    writer.set_point_labels(["A", "B", "C"])
    path = tmp_path / "int.c3d"
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer.write(fh)

    trial = markerfill.load(path)
    assert trial.missing.sum() == 4 and trial.missing[5:9, 1].all()
    assert np.allclose(trial.residuals[~trial.missing], 0.5, atol=1e-6)
    filled = trial.copy()
    filled.positions[5:9, 1] = [12.3, -4.5, 600.0]
    filled.residuals[5:9, 1] = 0.0
    out = markerfill.save(filled, tmp_path / "filled.c3d")
    back = markerfill.load(out)
    assert not back.missing.any()
    assert np.allclose(back.positions, filled.positions, atol=0.05 + 1e-6)  # integer steps of 0.1 mm
    assert np.array_equal(back.positions[~trial.missing], trial.positions[~trial.missing])
    assert (back.residuals[5:9, 1] == 0).all()
    with open(out, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = np.array([p for _, p, _ in c3d.Reader(fh).read_frames()])
    assert np.array_equal(again[~trial.missing][:, 4], np.full((~trial.missing).sum(), 3.0))  # masks kept
    assert np.allclose(again[5:9, 1, :3], filled.positions[5:9, 1], atol=0.05 + 1e-6)


@pytest.mark.parametrize("ext", [".trc", ".csv", ".npz"])
def test_zero_frames_round_trip(tmp_path, ext):
    trial = Trial(np.zeros((0, 2, 3)), ["A", "B"], 100.0, "mm", first_frame=5)
    back = markerfill.load(markerfill.save(trial, tmp_path / f"t{ext}"))
    same_trial(trial, back)


def test_zero_frames_c3d_is_a_clear_error(tmp_path):
    trial = Trial(np.zeros((0, 2, 3)), ["A", "B"], 100.0, "mm")
    with pytest.raises(markerfill.io.FormatError, match="needs at least one frame"):
        markerfill.save(trial, tmp_path / "t.c3d")
    assert list(tmp_path.iterdir()) == []


def test_csv_with_byte_order_mark(tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes("\ufeff# rate=30 unit=mm\nframe,A_X,A_Y,A_Z\n1,1,2,3\n".encode("utf-8"))
    trial = markerfill.load(path)
    assert trial.labels == ["A"] and trial.rate == 30.0


def test_trc_keeps_header_field_order_and_unknown_fields(tmp_path):
    text = TRC_TEXT.replace("DataRate\tCameraRate", "CameraRate\tDataRate").replace("60\t120\t3", "120\t60\t3")
    text = text.replace("OrigNumFrames\n", "OrigNumFrames\tVendor\n").replace("\t900\n", "\t900\tacme\n")
    path = tmp_path / "odd.trc"
    path.write_text(text)
    trial = markerfill.load(path)
    assert trial.rate == 60.0
    lines = markerfill.save(trial, tmp_path / "out.trc").read_text().splitlines()
    assert lines[1:3] == text.splitlines()[1:3]
