"""The C3D save's read-back and the faster paths of decode, patch and samples_mismatch (issue 15).

The read-back must still catch, from the file on disk, a changed observed sample, a wrong missing
pattern and a corrupt file; the decoder, the patch and the mask must give what the plain numpy
expressions they replace give.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import markerfill
from markerfill.io import FormatError, _registry, c3d, c3d_parse
from markerfill.synthetic import make_trial
from markerfill.trial import missing_mask

from conftest import conformance_file

_WRITE = c3d.write  # the real writer (the tests below wrap it)


@pytest.fixture
def written(tmp_path):
    """A C3D of a synthetic trial with gaps, read back (original bytes kept), and a copy filled."""
    path = markerfill.save(make_trial(n_frames=120, seed=4), tmp_path / "in.c3d")
    trial = markerfill.load(path)
    filled = trial.copy()
    miss = filled.missing
    filled.positions[miss] = 1.25  # a fill: values the float32 words cannot hold exactly are rounded
    filled.positions[miss, 0] = 1.0 / 3.0
    filled.residuals[miss] = 0.0
    return trial, filled


def _save_corrupted(monkeypatch, trial, out, corrupt):
    """save ``trial`` to ``out`` through a C3D writer that changes the point words it wrote."""

    def corrupting(t, path):
        _WRITE(t, path)
        raw = bytearray(path.read_bytes())
        info = c3d_parse.parse(bytes(raw))
        corrupt(c3d._Layout(info).words(raw), t)
        path.write_bytes(bytes(raw))

    monkeypatch.setattr(c3d, "write", corrupting)
    return markerfill.save(trial, out)


def _observed_at(trial, n, seed=0):
    at = np.argwhere(~trial.missing)
    return at[np.random.default_rng(seed).permutation(len(at))[:n]]


def test_an_observed_number_changed_on_disk_is_caught(tmp_path, monkeypatch, written):
    _, filled = written
    at = _observed_at(filled, 3)

    def move(words, t):
        words[at[:, 0], at[:, 1], 1] += np.float32(0.5)

    (tmp_path / "o.c3d").write_bytes(b"keep")
    with pytest.raises(FormatError, match=r"does not read back.*3 of \d+ coordinates changed"):
        _save_corrupted(monkeypatch, filled, tmp_path / "o.c3d", move)
    assert (tmp_path / "o.c3d").read_bytes() == b"keep"


def test_one_float32_step_is_within_the_tolerance_two_are_not(tmp_path, monkeypatch, written):
    _, filled = written
    at = _observed_at(filled, 4, seed=1)
    filled.positions[at[:, 0], at[:, 1], 2] = 1000.0  # the words' step there: 2**-14 (1 ulp = 2**-23 relative)

    def nudge(steps):
        def corrupt(words, t):
            ints = words.view("<i4")
            ints[at[:, 0], at[:, 1], 2] += steps
        return corrupt

    markerfill.save(filled, tmp_path / "one.c3d")  # the trial itself writes and reads back
    _save_corrupted(monkeypatch, filled, tmp_path / "one.c3d", nudge(1))  # within 2**-23 relative: held
    with pytest.raises(FormatError, match=r"4 of \d+ coordinates changed"):
        _save_corrupted(monkeypatch, filled, tmp_path / "two.c3d", nudge(3))


@pytest.mark.parametrize("how", ["flagged", "zeroed", "given a value"])
def test_a_wrong_missing_pattern_on_disk_is_caught(tmp_path, monkeypatch, written, how):
    _, filled = written
    if how == "given a value":
        filled.positions[5:9, 1] = np.nan  # missing in the trial: written with residual -1
        at = np.array([[f, 1] for f in range(5, 9)])
    else:
        at = _observed_at(filled, 4, seed=2)

    def corrupt(words, t):
        if how == "flagged":
            words[at[:, 0], at[:, 1], 3] = -1.0
        elif how == "zeroed":
            words[at[:, 0], at[:, 1], :3] = 0.0  # a marker's (0, 0, 0): read as a zero-coded gap
        else:
            words[at[:, 0], at[:, 1], :] = 2.0

    with pytest.raises(FormatError, match="4 samples missing or present where they should not be"):
        _save_corrupted(monkeypatch, filled, tmp_path / "o.c3d", corrupt)
    assert not (tmp_path / "o.c3d").exists()


def test_a_file_cut_short_on_disk_is_caught(tmp_path, monkeypatch, written):
    _, filled = written

    def cut(t, path):
        _WRITE(t, path)
        path.write_bytes(path.read_bytes()[:-600])

    monkeypatch.setattr(c3d, "write", cut)
    with pytest.raises(FormatError, match="cannot be read: not a readable C3D"):
        markerfill.save(filled, tmp_path / "o.c3d")


def test_the_read_back_mask_is_the_decoders_and_gives_the_same_verdict(tmp_path, written):
    trial, filled = written
    out = markerfill.save(filled, tmp_path / "o.c3d")
    back = c3d.read_back(out)
    assert np.array_equal(back.missing, missing_mask(back.positions))
    moved = filled.copy()
    moved.positions[3, 2, 0] += 1.0
    moved.positions[7, 0] = np.nan
    for t in (filled, moved, trial):
        with_mask = _registry.samples_mismatch(t, back.positions, back.low, back.high, back.atol, back.rtol,
                                               got_missing=back.missing)
        assert with_mask == _registry.samples_mismatch(t, back.positions, back.low, back.high, back.atol, back.rtol)
    assert _registry.readback_mismatch(c3d, filled, out) == ""
    assert _registry.readback_mismatch(c3d, moved, out) == "1 samples missing or present where they should not be"


def _plain_samples_mismatch(want, got, low, high, atol, rtol):
    """The read-back rule written out over every sample (the reference for the faster one)."""
    with np.errstate(invalid="ignore"):
        beyond = ((want < low) | (want > high)).any(axis=2)
        want_missing = np.isnan(want).any(axis=2) | beyond
        got_missing = np.isnan(got).any(axis=2)
        zero = ~want_missing & (want == 0).all(axis=2)
        bad = (want_missing != got_missing) & ~(zero & got_missing)
        if bad.any():
            return f"{int(bad.sum())} samples missing or present where they should not be"
        both = ~want_missing & ~got_missing
        off = (np.abs(want - got) > np.abs(want) * rtol + atol * (1 + 1e-6)) if (rtol or atol) else want != got
        n = int((off & both[..., None]).sum())
    return f"{n} of {3 * int(both.sum())} coordinates changed" if n else ""


def test_samples_mismatch_gives_the_rule_written_out(tmp_path):
    rng = np.random.default_rng(3)
    verdicts = set()
    for case in range(300):
        want = rng.normal(0, 300, (rng.integers(1, 30), rng.integers(1, 5), 3))
        got = want.astype(np.float32).astype(np.float64) if case % 2 else want.copy()
        gaps = rng.random(want.shape[:2]) < 0.2
        want[gaps] = np.nan
        got[gaps] = np.nan
        if case % 5 == 0:
            zeros = rng.random(want.shape[:2]) < 0.2
            want[zeros] = 0.0
            got[zeros] = np.nan  # zero-coded gaps
        if case % 3 == 0:
            moved = rng.random(want.shape) < 0.05
            got[moved] += rng.choice([1e-6, 0.01, 1.0], size=int(moved.sum()))
        if case % 7 == 0:
            want[rng.random(want.shape) < 0.05] = 5e5  # beyond the range below: written as missing
            got[np.isnan(want).any(axis=2) | (want > 4e5).any(axis=2)] = np.nan
        if case % 11 == 0:
            got[rng.random(want.shape[:2]) < 0.05] = np.nan
        low, high, atol, rtol = [(-np.inf, np.inf, 0.0, 0.0), (-4e5, 4e5, 0.0, 2.0 ** -23),
                                 (-4e5, 4e5, 0.05, 2.0 ** -23)][case % 3]
        trial = markerfill.Trial(positions=np.where(np.isinf(want), np.nan, want), labels=list("abcde")[: want.shape[1]],
                                 rate=100.0)
        expected = _plain_samples_mismatch(trial.positions, got, low, high, atol, rtol)
        assert _registry.samples_mismatch(trial, got, low, high, atol, rtol) == expected
        assert _registry.samples_mismatch(trial, got, low, high, atol, rtol, got_missing=missing_mask(got)) == expected
        verdicts.add(expected.split(" ")[-1] if expected else "ok")
    assert verdicts == {"ok", "changed", "be"}  # every outcome seen


# -- decode and patch ------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["c3d-org/sample01/Eb015pr.c3d", "c3d-org/sample01/Eb015sr.c3d",
                                  "c3d-org/sample01/Eb015vr.c3d", "c3d-org/sample01/Eb015pi.c3d",
                                  "c3d-org/sample01/Eb015si.c3d"])
def test_decode_gives_the_plain_expressions(name):
    raw = conformance_file(name).read_bytes()
    info = c3d_parse.parse(raw)
    layout = c3d._Layout(info)
    words = layout.words(raw)
    if layout.dec:
        words = c3d_parse.dec_bits_to_ieee(words)
    rng = np.random.default_rng(0)
    markers = rng.random(info.n_points) < 0.7
    got = layout.decode(raw, zero_is_missing=markers, residuals=True)
    pos = words[..., :3].astype(np.float64) * (1.0 if info.is_float else info.scale)
    word = np.asarray(words[..., 3], np.float64)
    missing = ~(word >= 0) | np.isnan(pos).any(axis=2)
    zeros = (pos == 0).all(axis=2) & markers[None, :] & ~missing
    missing |= zeros
    res = (np.clip(np.where(missing, 0, word), 0, 0x7FFF).astype(np.int64) & 0xFF) * abs(info.scale)
    assert np.array_equal(got.missing, missing) and got.zero_coded == int(zeros.sum())
    assert np.array_equal(got.positions, np.where(missing[..., None], np.nan, pos), equal_nan=True)
    assert np.array_equal(got.residuals, np.where(missing, np.nan, res), equal_nan=True)


def test_float64_xyz_widens_both_byte_orders():
    rng = np.random.default_rng(1)
    values = rng.normal(0, 1e3, (7, 5, 4)).astype(np.float32)
    values[0, 0, :3] = [np.nan, -0.0, 1e-40]
    for order in "<>":
        words = values.astype(order + "f4")
        assert np.array_equal(c3d._float64_xyz(words), values[..., :3].astype(np.float64), equal_nan=True)


def test_a_value_rounding_to_the_stored_word_keeps_the_original_bytes(tmp_path, written):
    trial, _ = written
    raw = trial.extras["c3d"]
    info = c3d_parse.parse(raw)
    moved = trial.copy()
    at = _observed_at(moved, 5, seed=4)
    x = moved.positions[at[:, 0], at[:, 1], 0]
    moved.positions[at[:, 0], at[:, 1], 0] = x + np.abs(x) * 2.0 ** -27  # rounds back to the same float32
    zero = _observed_at(moved, 1, seed=5)[0]
    moved.positions[zero[0], zero[1], 1] = -0.0 if moved.positions[zero[0], zero[1], 1] == 0 else moved.positions[
        zero[0], zero[1], 1]
    assert bytes(c3d._Layout(info).patch(raw, moved, keep_masks=True)) == raw
    moved.positions[at[0, 0], at[0, 1], 0] = x[0] + 1.0  # really moved: its words (only) re-encoded
    patched = bytes(c3d._Layout(info).patch(raw, moved, keep_masks=True))
    changed = np.flatnonzero(np.frombuffer(patched, np.uint8) != np.frombuffer(raw, np.uint8))
    start = info.data_offset + (at[0, 0] * info.frame_words + 4 * at[0, 1]) * 4
    assert changed.size and changed.min() >= start and changed.max() < start + 16


def test_infinite_residuals_are_written_as_the_largest_byte(tmp_path, written):
    _, filled = written
    at = _observed_at(filled, 2, seed=6)
    filled.residuals[at[0, 0], at[0, 1]] = np.inf
    filled.residuals[at[1, 0], at[1, 1]] = -np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # inf -> largest float / a step < 1: numpy's overflow, as before
        back = c3d.read(markerfill.save(filled, tmp_path / "o.c3d"))
    quantum = abs(c3d_parse.parse(filled.extras["c3d"]).scale)
    assert back.residuals[at[0, 0], at[0, 1]] == 255 * quantum and back.residuals[at[1, 0], at[1, 1]] == 0.0


# -- the missing mask and the parameter counts -----------------------------------------------
@pytest.mark.parametrize("shape", [(3,), (5, 3), (40, 4, 3), (20000, 3, 3), (8193, 2, 3)])
def test_missing_mask_is_isnan_any(shape):
    rng = np.random.default_rng(len(shape))
    a = rng.normal(size=shape)
    a[rng.random(shape) < 0.1] = np.nan
    for view in (a, a[::2] if a.ndim > 1 else a, a[..., ::-1]):
        got = missing_mask(view)
        assert np.array_equal(got, np.isnan(view).any(axis=-1)) and np.shape(got) == view.shape[:-1]


def test_parameter_counts_are_numpys_products():
    for dims in [(), (0,), (3, 255), (255,) * 7, (255,) * 9, (2, 0, 255, 255, 255, 255, 255, 255, 255, 255)]:
        assert c3d_parse.Param(2, dims, 0).count == (int(np.prod(dims)) if dims else 1)


@pytest.mark.parametrize("frames_a_block", [1, 7, 1000])
def test_the_read_back_by_blocks_gives_the_whole_files_verdict(tmp_path, monkeypatch, written, frames_a_block):
    trial, filled = written
    out = markerfill.save(filled, tmp_path / "o.c3d")
    raw = bytearray(out.read_bytes())
    words = c3d._Layout(c3d_parse.parse(bytes(raw))).words(raw)
    moved, flagged = _observed_at(filled, 6, seed=7), _observed_at(filled, 3, seed=8)
    words[moved[:, 0], moved[:, 1], 0] += np.float32(1.0)
    words[flagged[:, 0], flagged[:, 1], 3] = -1.0
    monkeypatch.setattr(c3d, "READ_BACK_SAMPLES", frames_a_block * trial.n_markers)
    for data, expected in [(bytes(raw), "3 samples missing or present where they should not be"),
                           (out.read_bytes(), "")]:
        (tmp_path / "bad.c3d").write_bytes(data)
        back = c3d.read_back(tmp_path / "bad.c3d")
        whole = _registry.samples_mismatch(filled, back.positions, back.low, back.high, back.atol, back.rtol)
        assert _registry.readback_mismatch(c3d, filled, tmp_path / "bad.c3d") == whole == expected
    words[flagged[:, 0], flagged[:, 1], 3] = 0.0  # only the moved numbers left
    (tmp_path / "bad.c3d").write_bytes(bytes(raw))
    assert _registry.readback_mismatch(c3d, filled, tmp_path / "bad.c3d").startswith("6 of ")
