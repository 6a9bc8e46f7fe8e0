"""C3D files: read by markerfill's own decoder (:mod:`.c3d_parse`), written by patching point words.

Reading
    :mod:`markerfill.io.c3d_parse` decodes header, parameters and the point block of every
    processor type (Intel, DEC/VAX, SGI/MIPS big-endian) in integer or float storage, checks
    each size against the file's length first (a corrupt file is one error line, never a crash
    or a runaway allocation) and never decodes analogs.  ezc3d is not used for reading.
    Positions come out in the file's unit (``POINT:UNITS``; empty or absent = mm with a
    warning, a truncated name such as ``mete`` = m), rate from ``POINT:RATE`` (Hz), labels from
    ``POINT:LABELS`` (+ ``LABELS2``, ...; subject prefix kept; points without a label are
    named ``uname*N`` as BTK names them), ``first_frame`` is the header's 1-based frame number of
    row 0.  A sample is missing (NaN) when it is NaN in the file, when its residual word is
    negative (the C3D flag), or, with ``zero_is_missing=True`` (default), when all three of its
    coordinates are exactly 0.0 (a single zero coordinate is a marker crossing an axis, not a
    gap).  Residuals are kept (NaN where missing).  Label lists longer than the points stored
    (derived points without data) give one marker per stored point.

    Points that ``POINT:ANGLES``, ``FORCES``, ``MOMENTS``, ``POWERS``, ``SCALARS`` or
    ``REACTIONS`` list are model outputs, not markers: ``trial.extras["point_kinds"]`` holds one
    kind per column ("marker", "angle", "force", ...), so ``Trial.fillable`` is False for them and
    they are carried through, never filled.  ``trial.extras["c3d_read"]`` says what read the file
    (reader, processor, storage) and the defects stepped over.  Everything else (parameters,
    analogs, events, camera masks) stays in the original file's bytes, kept in
    ``trial.extras["c3d"]``; bytes are immutable, so ``Trial.copy()`` shares them for free.

Writing
    See :func:`write`: a trial read from a C3D is written by patching the point block of the
    original bytes, at the very words the reader decoded (same data start, scale and stride),
    so that everything else survives byte for byte; any other trial becomes a fresh C3D
    (float format, POINT:LABELS/RATE/UNITS, residual -1 at missing samples) through ezc3d.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..trial import MM_PER_UNIT, Trial, missing_mask, unique_labels
from . import c3d_parse

__all__ = ["read", "read_points", "read_back", "ReadBack", "read_back_blocks", "ReadBackBlocks", "write", "source_bytes", "EXTRAS_KEY", "KINDS_KEY", "READ_KEY"]

#: key of ``trial.extras`` holding the original file's bytes
EXTRAS_KEY = "c3d"
#: key of ``trial.extras`` holding one point kind per column ("marker", "angle", "force", ...)
KINDS_KEY = "point_kinds"
#: key of ``trial.extras`` saying what read the file (reader, processor, storage, defects)
READ_KEY = "c3d_read"
#: what read a C3D, as recorded in ``trial.extras[READ_KEY]["reader"]``
READER = "markerfill.io.c3d_parse"

#: full unit names (and their truncations, e.g. Peak's "mete") -> MM_PER_UNIT key
_UNIT_NAMES = {"millimeters": "mm", "millimetres": "mm", "centimeters": "cm", "centimetres": "cm",
               "decimeters": "dm", "decimetres": "dm", "meters": "m", "metres": "m", "inches": "in"}


def _ezc3d():
    import ezc3d

    return ezc3d


def _normalise_unit(raw: str | None, name: str) -> str:
    """MM_PER_UNIT key for a POINT:UNITS value; empty or absent = mm (warned), truncated names accepted."""
    unit = (raw or "").strip().lower()
    if unit in MM_PER_UNIT:
        return unit
    if not unit:
        warnings.warn(f"{name}: POINT:UNITS is {'empty' if raw is not None else 'absent'}: read as mm "
                      "(the C3D default; pass unit=... to say otherwise)", stacklevel=4)
        return "mm"
    matches = {v for full, v in _UNIT_NAMES.items() if len(unit) >= 3 and full.startswith(unit)}
    if len(matches) == 1:
        found = matches.pop()
        if not any(full.rstrip("s") == unit for full in _UNIT_NAMES):
            warnings.warn(f"{name}: POINT:UNITS is {raw.strip()!r}: read as {found}", stacklevel=4)
        return found
    shown = repr(raw.strip())
    raise ValueError(f"POINT:UNITS is {shown}, not a known length unit; pass unit='mm' (or 'm', ...) to read it")


def read(path: Path, *, zero_is_missing: bool = True, unit: str | None = None) -> Trial:
    """Read a C3D file into a :class:`Trial` (positions in the file's unit, NaN = missing).

    Parameters
    ----------
    zero_is_missing : bool
        Treat a sample whose three coordinates are all exactly 0.0 as missing (many systems
        write gaps that way).  Single zero coordinates are always observed values.
    unit : str, optional
        Length unit to use when ``POINT:UNITS`` is absent, empty or not a known unit.
    """
    path = Path(path)
    raw = path.read_bytes()
    info = _parse(raw)
    c3d_parse.warn_all(path.name, info)
    return _trial_from(raw, info, zero_is_missing=zero_is_missing, unit=unit, name=path.name)


def read_points(path: Path, *, zero_is_missing: bool = True) -> np.ndarray:
    """Positions (frames, markers, 3) of a C3D's point block only, NaN = missing, in the file's unit.

    The same decoder and missing rule as :func:`read`, without labels, units or warnings.
    """
    raw = Path(path).read_bytes()
    return _points(raw, _parse(raw), zero_is_missing).positions


class ReadBack(NamedTuple):
    """What :func:`markerfill.io.save`'s read-back needs of a written C3D, from one parse:
    the positions it holds, the range its point words hold (a sample beyond it was written as
    missing, with a warning) and the tolerances of its storage."""

    positions: np.ndarray
    low: float
    high: float
    atol: float  # half an int16 step (0 for float storage)
    rtol: float  # float32 rounding
    missing: np.ndarray | None = None  # (frames, points): the decoder's mask, where positions are NaN


def read_back(path: Path) -> ReadBack:
    """:func:`read_points`, the storage's range and its tolerances, parsing the file once (the
    whole file at once; ``save``'s read-back uses :func:`read_back_blocks`)."""
    raw = Path(path).read_bytes()
    info = _parse(raw)
    low, high, half_step = _tolerances(info)
    points = _points(raw, info, True)
    return ReadBack(points.positions, low, high, half_step, 2.0 ** -23, points.missing)


def _tolerances(info) -> tuple[float, float, float]:
    """The range the point words hold and half an int16 step (0 for float storage)."""
    low, high, _ = _Layout(info).limit()
    step = abs(float(info.scale))
    return low, high, 0.0 if info.is_float or not np.isfinite(step) else step / 2.0


#: samples per block of :func:`read_back_blocks` (1.5 MB of float64 positions)
READ_BACK_SAMPLES = 65536


class ReadBackBlocks(NamedTuple):
    """:func:`read_back`'s answer by blocks of frames: the file read and parsed once, its point
    block decoded ``block_frames`` frames at a time by ``block(start, stop)`` -> (positions,
    missing) of those frames, by :func:`read_points`' rule (the read-back's compares each block
    as it comes: no whole-trial positions array beside the trial during a save)."""

    shape: tuple
    low: float
    high: float
    atol: float
    rtol: float
    block_frames: int
    block: object


def read_back_blocks(path: Path) -> ReadBackBlocks:
    """What :func:`markerfill.io.save`'s read-back needs of a written C3D, by blocks of frames."""
    raw = Path(path).read_bytes()
    info = _parse(raw)
    low, high, half_step = _tolerances(info)
    layout = _Layout(info)
    markers = _marker_columns(raw, info, c3d_parse.labels(raw, info)[: info.n_points])

    def block(start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        points = layout.decode(raw, zero_is_missing=markers, frames=(start, stop))
        return points.positions, points.missing

    rows = max(1, READ_BACK_SAMPLES // max(info.n_points, 1))
    return ReadBackBlocks((info.n_frames, info.n_points, 3), low, high, half_step, 2.0 ** -23, rows, block)


def _points(raw: bytes, info, zero_is_missing: bool) -> "Points":
    markers = _marker_columns(raw, info, c3d_parse.labels(raw, info)[: info.n_points]) if zero_is_missing else None
    return _Layout(info).decode(raw, zero_is_missing=markers)


def _marker_columns(raw: bytes, info, labels: list[str]) -> np.ndarray:
    """Boolean (points,): True for markers, False for the model outputs POINT:ANGLES etc. list
    (an angle, force or power of exactly (0, 0, 0) is a value, not a zero-coded gap)."""
    model = c3d_parse.model_outputs(raw, info)
    mask = np.ones(info.n_points, bool)
    for i, label in enumerate(labels[: info.n_points]):
        mask[i] = label.strip() not in model
    return mask


def _parse(raw: bytes):
    """The decoder's view of a file; its errors say the file is not a readable C3D."""
    try:
        return c3d_parse.parse(raw)
    except ValueError as exc:
        raise ValueError(f"not a readable C3D file ({exc})") from exc


def _labels(raw: bytes, info, name: str) -> list[str]:
    labels = c3d_parse.labels(raw, info)
    n = info.n_points
    if len(labels) < n:
        warnings.warn(f"{name}: {n} points stored but {len(labels)} POINT:LABELS: the others are named "
                      f"uname*{len(labels) + 1}... (as BTK names them)", stacklevel=4)
        labels = labels + [f"uname*{i + 1}" for i in range(len(labels), n)]
    return labels[:n]  # extra labels (derived points without data) stay in the parameters


def _trial_from(raw: bytes, info, *, zero_is_missing: bool = True, unit: str | None = None,
                name: str = "C3D") -> Trial:
    labels = _labels(raw, info, name)
    file_unit = c3d_parse.units(raw, info)
    if unit is not None and (file_unit or "").strip().lower() not in MM_PER_UNIT:
        file_unit = unit
    the_unit = _normalise_unit(file_unit, name)

    model = c3d_parse.model_outputs(raw, info)
    kinds = [model.get(label.strip(), "marker") for label in labels]
    markers = np.array([k == "marker" for k in kinds], bool)
    points = _Layout(info).decode(raw, zero_is_missing=markers if zero_is_missing else None, residuals=True)

    extras = {EXTRAS_KEY: raw, READ_KEY: {
        "reader": READER, "processor": info.processor_name, "storage": info.storage,
        "defects": list(info.defects),
    }}
    if any(k != "marker" for k in kinds):
        extras[KINDS_KEY] = kinds
    return Trial(
        positions=points.positions,
        labels=labels,
        rate=info.rate,
        unit=the_unit,
        first_frame=int(info.first_frame),
        residuals=points.residuals,
        extras=extras,
        zero_coded=points.zero_coded,
    )


def write(trial: Trial, path: Path) -> None:
    """Write ``trial`` as a C3D file.

    A trial read from a C3D (original bytes in ``trial.extras["c3d"]``) with the same frames,
    points, labels, rate, unit and first frame as that file is written by patching the point
    block of the original bytes where the reader read it (the decoder's data start, scale and
    frame stride, whatever the header and parameters claim beside them): header, parameters
    (including labels beyond the stored points), analogs and events stay byte for byte,
    observed samples whose values did not change keep their original words (residual and
    camera mask), filled samples get residual 0, newly missing samples are written the C3D way
    ((0, 0, 0) with residual word -1) and samples missing in the original (flagged or zero-coded)
    keep their words.  Any other trial is written through ezc3d: on top of the
    original file when one is known, ezc3d reads it and the frame count matches (parameters and
    analogs kept, header events are not), else as a fresh float C3D with POINT:LABELS (LABELS2...
    past 255), POINT:RATE and POINT:UNITS.

    Residuals are stored in one byte per sample, in steps of ``|POINT:SCALE|``: exact for
    residuals that came from a C3D, rounded to 1/255 of the largest residual otherwise.
    """
    path = Path(path)
    if trial.n_frames == 0 or trial.n_markers == 0:
        raise ValueError(f"a C3D needs at least one frame and one marker ({trial.n_frames} x {trial.n_markers} given)")
    raw = trial.extras.get(EXTRAS_KEY)
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw)
        info = c3d_parse.parse(raw)
        if _same_meta(raw, info, trial):
            path.write_bytes(_Layout(info).patch(raw, trial, keep_masks=True))
            return
        base = None
        if info.n_frames == trial.n_frames:
            path.write_bytes(raw)  # ezc3d parses files only: borrow the output path, overwritten below
            base = _parse_ezc3d(path, info)
            if base is not None and any(str(x).strip() for x in base["header"]["events"]["events_label"]):
                warnings.warn(
                    f"{path.name}: labels, rate, unit or first frame changed, so the file is rebuilt "
                    "through ezc3d: parameters and analogs are kept, the header's events are not",
                    stacklevel=2,
                )
        if base is None:
            why = (f"frame count changed ({info.n_frames} -> {trial.n_frames})" if info.n_frames != trial.n_frames
                   else "labels, rate, unit or first frame changed and ezc3d cannot rebuild this file")
            warnings.warn(f"{path.name}: {why}: analogs, events and extra parameters of the original C3D "
                          "are not written", stacklevel=2)
        _write_ezc3d(trial, path, base)
        return
    _write_ezc3d(trial, path, None)


def source_bytes(trial: Trial) -> bytes | None:
    """The original file's bytes (``trial.extras["c3d"]``) when they hold ``trial`` exactly, else
    None: the same frames, points, labels, rate, unit and first frame, and at every sample the
    trial observes, the file's position and residual bit for bit; a sample the trial misses is
    missing in the file too, or a marker's (0, 0, 0) there (a zero-coded gap).

    That is the trial as read, nothing filled: :func:`write` gives these very bytes for it (it
    re-encodes only samples whose words change), and they read back as the trial by the
    read-back's rule.  So :func:`markerfill.io.save` with ``unchanged=True`` writes them as they
    are and checks the file written byte for byte, without encoding the point block and
    decoding it again; any other trial is written by :func:`write`."""
    raw = trial.extras.get(EXTRAS_KEY)
    if (not isinstance(raw, (bytes, bytearray)) or trial.residuals is None
            or trial.n_frames == 0 or trial.n_markers == 0):
        return None
    raw = bytes(raw)
    try:
        info = c3d_parse.parse(raw)
        if not _same_meta(raw, info, trial):
            return None
        file = _Layout(info).decode(raw, zero_is_missing=None, residuals=True)  # missing by the flags only
        markers = _marker_columns(raw, info, c3d_parse.labels(raw, info)[: info.n_points])
    except ValueError:
        return None  # whatever write would say about it, it says
    pos, got = np.asarray(trial.positions), file.positions
    if pos.shape != got.shape or np.asarray(trial.residuals).shape != file.residuals.shape:
        return None
    observed = ~trial.missing
    if (observed & file.missing).any():
        return None
    differ = trial.residuals != file.residuals
    gap_in_file = ~file.missing & ~observed & markers[None, :]  # must be (0, 0, 0): a zero-coded gap
    for k in range(3):
        differ |= pos[..., k] != got[..., k]
        gap_in_file &= got[..., k] == 0
    if (differ & observed).any() or (~file.missing & ~observed & ~gap_in_file).any():
        return None
    return raw


def _same_meta(raw: bytes, info, trial: Trial) -> bool:
    """Whether ``trial`` has the frames, points, labels, rate, unit and first frame of the C3D
    ``raw`` (as :func:`read` would give them): from the header and parameters alone, the point
    block is not decoded.  A POINT:UNITS no unit name matches is a ValueError, as for a read."""
    if info.n_frames != trial.n_frames or info.n_points != trial.n_markers:
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reader's notes were given when the trial was read
        labels = unique_labels(_labels(raw, info, "C3D"))[0]  # as the Trial the reader built
        unit = _normalise_unit(c3d_parse.units(raw, info), "C3D")
    return (_same_labels(labels, trial.labels) and info.rate == trial.rate and unit == trial.unit
            and int(info.first_frame) == trial.first_frame)


def _same_labels(file_labels: list[str], labels: list[str]) -> bool:
    """The trial's labels are the file's, up to the reader's ``~N`` duplicate renames."""
    if file_labels == labels:
        return True
    return len(file_labels) == len(labels) and all(
        a == b or (b.startswith(a + "~") and b[len(a) + 1:].isdigit()) for a, b in zip(file_labels, labels)
    )


def _parse_ezc3d(path: Path, info):
    """ezc3d's view of a file the decoder accepted (for rebuilds), or None where ezc3d refuses it.

    Only files :func:`c3d_parse.parse` validated and :func:`c3d_parse.ezc3d_safe` passed reach
    ezc3d, and only for a rebuild: ezc3d refuses SGI/MIPS files and some defective parameter
    sections, and crashes or allocates GBs on unchecked analog sizes.
    """
    if not c3d_parse.ezc3d_safe(info):
        return None
    try:
        return _ezc3d().c3d(str(path))
    except (OSError, RuntimeError, ValueError):
        return None


class Points(NamedTuple):
    """A decoded point block (:meth:`_Layout.decode`), in the file's unit."""

    positions: np.ndarray  # (frames, points, 3), NaN = missing
    missing: np.ndarray  # (frames, points)
    zero_coded: int  # samples read as missing because they were exactly (0, 0, 0)
    residuals: np.ndarray | None  # (frames, points), NaN where missing; None unless asked


def _float64_xyz(words: np.ndarray) -> np.ndarray:
    """(frames, points, 3) float64 of the first three of ``words`` (frames, points, 4) float32:
    x and y as one complex64 -> complex128 cast and z alone, two long strided loops (a plain
    ``astype`` of ``words[..., :3]`` loops over 3 numbers at a time, twice as slow); the same
    values (each float32 widened exactly)."""
    pos = np.empty(words.shape[:-1] + (3,))
    complex_type = np.dtype(words.dtype.byteorder + "c8")  # two float32 of the file's byte order
    np.copyto(pos[..., :2].view(np.complex128)[..., 0], words[..., :2].view(complex_type)[..., 0])
    np.copyto(pos[..., 2], words[..., 2])
    return pos


class _Layout:
    """Where the 3D point words of a C3D are (as :func:`c3d_parse.parse` found them), and their encoding."""

    def __init__(self, info: "c3d_parse.C3DInfo"):
        self.info = info
        self.offset = info.data_offset
        self.n_frames = info.n_frames
        self.n_points = info.n_points
        self.frame_words = info.frame_words
        self.scale = info.scale  # POINT:SCALE as the reader used it; < 0 = float storage
        self.dec = info.is_dec and info.is_float
        if self.dec:
            self.dtype = np.dtype("<u4")  # DEC F floats, converted on the way in and out
        else:
            self.dtype = np.dtype(info.endian + ("f4" if info.is_float else "i2"))

    @property
    def is_float(self) -> bool:
        return self.scale < 0

    def words(self, buffer) -> np.ndarray:
        """View (frames, points, 4) of the point words of ``buffer`` (writable for a bytearray)."""
        block = np.frombuffer(buffer, self.dtype, count=self.n_frames * self.frame_words, offset=self.offset)
        return block.reshape(self.n_frames, self.frame_words)[:, : 4 * self.n_points].reshape(
            self.n_frames, self.n_points, 4
        )

    def _encode(self, values: np.ndarray) -> np.ndarray:
        """float64 numbers as stored words (DEC floats converted; integers cast)."""
        if self.dec:
            return c3d_parse.ieee_to_dec_bits(values)
        return values.astype(self.dtype)

    def decode(self, raw: bytes, *, zero_is_missing: np.ndarray | None, residuals: bool = False,
               frames: tuple[int, int] | None = None) -> "Points":
        """The point block in one pass over its words: positions (frames, points, 3) in the file's
        unit with NaN at missing, the missing mask, the count of samples read as missing because
        they were exactly (0, 0, 0), and (``residuals=True``) residuals in the file's unit, NaN
        where missing.

        A sample is missing when a coordinate is NaN or its fourth word is negative (the C3D
        flag).  ``zero_is_missing``: boolean (points,) of the columns where an exact (0, 0, 0)
        is a gap (the markers), or None for none.  A (0, 0, 0) whose residual already flags it
        missing is a flagged gap, not counted.  Only the words of the points are converted
        (2-D passes, no (frames, points, 4) float64 copy).  ``frames``: (start, stop) to decode
        those frames only (each sample's decoding is its own: the rows of the whole decode).
        """
        words = self.words(raw)
        if frames is not None:
            words = words[frames[0]: frames[1]]
        if self.dec:
            words = c3d_parse.dec_bits_to_ieee(words)  # float32, as IEEE numbers
        word = words[..., 3]
        missing = np.greater_equal(word, 0)
        np.logical_not(missing, out=missing)  # negative, or a NaN word
        if self.is_float:
            pos = _float64_xyz(words)
            missing |= missing_mask(pos)
        else:  # int16 words times a finite POINT:SCALE: never NaN
            pos = words[..., :3].astype(np.float64)
            pos *= self.scale
        zero_coded = 0
        if zero_is_missing is not None:
            zeros = pos[..., 0] == 0.0  # rare: y and z are looked at where x is 0 only
            zeros &= zero_is_missing[None, :]
            np.greater(zeros, missing, out=zeros)  # and not missing already
            if zeros.any():
                at = np.flatnonzero(zeros)
                yz = pos.reshape(-1, 3)[at, 1:]
                zeros.reshape(-1)[at[(yz[:, 0] != 0.0) | (yz[:, 1] != 0.0)]] = False
                zero_coded = int(np.count_nonzero(zeros))
                missing |= zeros
        res = None
        if residuals:
            # the residual byte of an observed word (0..0x7FFF, truncated as an integer cast);
            # a missing sample's word gives NaN below, whatever it holds
            byte = _residual_byte(word, self.is_float)
            with np.errstate(invalid="ignore", over="ignore"):  # POINT:SCALE may be inf in a corrupt file
                res = byte * abs(self.scale)
        at = np.flatnonzero(missing)  # few: indexing them beats a boolean mask over every sample
        if res is not None:
            res.reshape(-1)[at] = np.nan
        pos.reshape(-1, 3)[at] = np.nan
        return Points(pos, missing, zero_coded, res)

    def limit(self) -> tuple[float, float, str]:
        """The range (lowest, highest, in the file's unit) the file's point words hold, and the
        storage's name: int16 words x scale (-32768..32767 after rounding), float32, or DEC F
        (whose exponent reaches 2 lower than IEEE's once converted)."""
        if self.is_float:
            top, what = (8.5e37, "DEC float") if self.dec else (float(np.finfo(np.float32).max), "float32")
            return -top, top, what
        step = abs(self.scale)
        return -32768.49 * step, 32767.49 * step, "integer"

    def patch(self, raw: bytes, trial: Trial, *, keep_masks: bool) -> bytearray:
        """``raw`` with the point words of changed samples re-encoded per the C3D spec (a new
        buffer; ``raw`` is not changed).

        ``keep_masks``: keep the camera masks of observed samples (False when ``raw`` was
        written by ezc3d, whose fourth word does not follow the spec).

        A sample keeps its words when it is observed before and after with the same numbers and
        residual, or missing before and after (a zero-coded (0, 0, 0) gap stays as the file wrote
        it, and reads back missing by the same rule); every other sample is re-encoded.  Full
        2-D passes only for what every sample needs (is it observed now, its stored numbers and
        residual the same); what a re-encoded or missing sample needs besides (was it observed,
        a zero-coded gap, its camera mask) is looked at for those samples only.
        """
        out = bytearray(raw)
        words = self.words(out)
        # the stored numbers in their own type (float32, DEC converted to float32, or int16):
        # compared as they are, no float64 copy of the block
        stored = c3d_parse.dec_bits_to_ieee(words) if self.dec else words
        word = stored[..., 3]
        shape = word.shape

        missing = missing_mask(trial.positions)
        quantum = abs(self.scale)
        new_res = _residual_steps(trial.residuals, quantum, shape)
        pos = trial.positions  # NaN where missing: no sample compared or written there
        lo, hi, what = self.limit()
        over = None
        if pos.size and (np.fmin.reduce(pos, axis=None) < lo or np.fmax.reduce(pos, axis=None) > hi):
            over = ~missing & ((pos < lo) | (pos > hi)).any(axis=2)  # rare: only then the per-sample test
        if over is not None and over.any() and not keep_masks:
            # a fresh file (from another format or a rebuilt one): the samples out of range are the
            # trial's own values (no fill passes the hard guard of 1 km), which this file cannot hold
            raise ValueError(f"{over.sum()} sample(s) lie beyond the C3D's {what} range ({lo:.6g}..{hi:.6g}) "
                             "and cannot be written without loss: write another format")
        if over is not None and over.any():
            # e.g. a fill extrapolated far off the volume: such samples stay missing rather than
            # wrap, become inf or fail the whole save
            warnings.warn(f"{over.sum()} sample(s) lie beyond this C3D's {what} range ({lo:.6g}..{hi:.6g}): "
                          "written as missing", stacklevel=3)
            missing = missing | over
            pos = np.where(over[..., None], np.nan, pos)
        new_xyz = None  # the numbers to write, float32 or int16 steps: for the samples re-encoded only
        if keep_masks and self.is_float:
            same = _same_float_samples(pos, stored, new_res)
        elif keep_masks:
            # kept observed: the same numbers (NaN equals nothing: observed before and after)
            # and a non-negative word holding the same residual
            with np.errstate(invalid="ignore"):
                new_xyz = np.rint(pos / self.scale)
            same = new_xyz[..., 0] == stored[..., 0]
            same &= new_xyz[..., 1] == stored[..., 1]
            same &= new_xyz[..., 2] == stored[..., 2]
            same &= word >= 0
            same &= _residual_byte(word, self.is_float) == new_res
        if keep_masks:
            change = np.logical_not(same, out=same).reshape(-1)
        else:
            change = np.ones(shape[0] * shape[1], bool)  # every observed word re-encoded the spec way
        # a sample missing now is re-encoded only if the file had it observed (and not as a
        # marker's zero-coded (0, 0, 0))
        gone = np.flatnonzero(missing)
        if gone.size:
            was = self._observed(stored, gone)
            if keep_masks:
                was &= ~self._zero_coded(raw, stored, gone)
            change[gone] = was
        at = np.flatnonzero(change)
        if at.size:
            fi, pi = np.divmod(at, shape[1])
            ch_obs = ~missing.reshape(-1)[at]
            mask = np.zeros(at.size, np.int64)
            if keep_masks:
                was = self._observed(stored, at)
                as_int = np.clip(np.where(was, word[fi, pi], 0), 0, 0x7FFF).astype(np.int64)  # a sane word is 15 bits
                mask = np.where(was, (as_int >> 8) & 0x7F, 0)
            new_word = np.where(ch_obs, (mask << 8) | new_res.reshape(-1)[at], -1)
            if new_xyz is not None:
                xyz = new_xyz[fi, pi]
            else:
                with np.errstate(invalid="ignore"):
                    xyz = pos[fi, pi].astype(np.float32) if self.is_float else np.rint(pos[fi, pi] / self.scale)
            xyz = np.where(ch_obs[:, None], xyz.astype(np.float64), 0.0)
            fresh = np.concatenate([xyz, new_word.astype(np.float64)[:, None]], axis=1)
            words[fi, pi] = self._encode(fresh)
        return out

    def _observed(self, stored: np.ndarray, at: np.ndarray) -> np.ndarray:
        """Boolean per flat sample index ``at``: observed in the file (word >= 0, no NaN number)."""
        fi, pi = np.divmod(at, stored.shape[1])
        sample = stored[fi, pi]  # (n, 4)
        seen = sample[:, 3] >= 0
        if self.is_float:
            seen &= ~np.isnan(sample[:, :3]).any(axis=1)
        return seen

    def _zero_coded(self, raw: bytes, stored: np.ndarray, at: np.ndarray) -> np.ndarray:
        """Boolean per flat sample index ``at``: a marker's (0, 0, 0) in the file (a zero-coded gap;
        a model output's (0, 0, 0) is a value)."""
        fi, pi = np.divmod(at, stored.shape[1])
        markers = _marker_columns(raw, self.info, c3d_parse.labels(raw, self.info))
        return markers[pi] & (stored[fi, pi, :3] == 0).all(axis=1)


def _residual_steps(residuals: np.ndarray | None, quantum: float, shape: tuple) -> np.ndarray:
    """int16 (frames, points): ``residuals`` in steps of ``quantum`` (|POINT:SCALE|) rounded and
    clipped to 0..255 as a C3D's residual byte holds them; NaN (missing) and no residuals = 0.

    The values (and warnings) of ``clip(rint(nan_to_num(residuals, nan=0) / quantum), 0, 255)``:
    without infinite residuals, NaN / quantum stays NaN and ``fmax`` makes it 0, so no
    ``nan_to_num`` copy is needed (with them, its inf -> largest float comes first, as there)."""
    if residuals is None:
        return np.zeros(shape, np.int16)
    if residuals.size and np.isfinite(np.fmax.reduce(residuals, axis=None)) and np.isfinite(
            np.fmin.reduce(residuals, axis=None)):
        r = np.divide(residuals, quantum)
        np.rint(r, out=r)
        np.fmax(r, 0.0, out=r)  # NaN -> 0
        np.fmin(r, 255.0, out=r)
    else:  # infinite residuals, or all NaN
        r = np.nan_to_num(residuals, nan=0.0)
        np.divide(r, quantum, out=r)
        np.rint(r, out=r)
        np.clip(r, 0, 255, out=r)
    return r.astype(np.int16)


#: frames per block of :func:`_same_float_samples` (its temporaries stay small, reused, in cache)
_SAME_ROWS = 1024


def _same_float_samples(pos: np.ndarray, stored: np.ndarray, new_res: np.ndarray) -> np.ndarray:
    """Boolean (frames, points): the samples of a float file whose words a patch keeps, i.e. the
    float32 of ``pos`` (frames, points, 3) equals the stored numbers (NaN equals nothing:
    observed before and after), the stored fourth word is >= 0 and holds the residual byte
    ``new_res``.

    Per block of :data:`_SAME_ROWS` frames, each sample as float32 numbers beside its stored
    fourth word is compared with the stored words 4 at a time (one contiguous pass, not 3
    strided ones): 4 true bytes = one uint32 0x01010101."""
    frames, points = stored.shape[:2]
    same = np.empty((frames, points), bool)
    record = np.empty((min(_SAME_ROWS, frames), points, 4), np.float32)
    for start in range(0, frames, _SAME_ROWS):
        stop = min(start + _SAME_ROWS, frames)
        rec, block, out = record[: stop - start], stored[start:stop], same[start:stop]
        _to_float32(pos[start:stop], rec[..., :3])
        rec[..., 3] = block[..., 3]
        np.equal(np.equal(rec, block).view(np.uint32)[..., 0], 0x01010101, out=out)
        word = block[..., 3]
        out &= word >= 0
        out &= _residual_byte(word, True) == new_res[start:stop]
    return same


def _to_float32(pos: np.ndarray, out: np.ndarray) -> None:
    """``pos`` (..., 3) float64 rounded to float32 into ``out`` (..., 3), a strided view: x and y
    as one complex128 -> complex64 cast where ``pos``'s rows are contiguous, z alone (the values
    of ``pos.astype(np.float32)``)."""
    if pos.dtype == np.float64 and pos.strides[-1] == 8 and out.strides[-1] == 4:
        np.copyto(out[..., :2].view(np.complex64)[..., 0], pos[..., :2].view(np.complex128)[..., 0])
        np.copyto(out[..., 2], pos[..., 2], casting="same_kind")
    else:
        np.copyto(out, pos, casting="same_kind")


def _residual_byte(word: np.ndarray, is_float: bool) -> np.ndarray:
    """The residual byte (low 8 bits of the word, 0..0x7FFF, truncated as an integer cast) of
    each fourth ``word``; meaningful where the word is non-negative, 0 where it is NaN."""
    if is_float:
        byte = np.fmax(word, np.float32(0))
        np.fmin(byte, np.float32(0x7FFF), out=byte)
        byte = byte.astype(np.int16)
    else:
        byte = np.maximum(word, 0)
    byte &= 0xFF
    return byte


def _write_ezc3d(trial: Trial, path: Path, base) -> None:
    """Write through ezc3d, on top of ``base`` (an ezc3d object of the original) or from scratch."""
    ezc3d = _ezc3d()
    c = base if base is not None else ezc3d.c3d()
    point = c["parameters"]["POINT"]
    n = trial.n_markers
    labels = trial.file_labels  # duplicates renamed on load are written with the file's own label
    i = 2
    while f"LABELS{i}" in point:
        del point[f"LABELS{i}"]
        i += 1
    point["LABELS"]["value"] = labels  # ezc3d splits past 255 into LABELS2, ...
    if "DESCRIPTIONS" in point and len(point["DESCRIPTIONS"]["value"]) != n:
        del point["DESCRIPTIONS"]
    point["RATE"]["value"] = np.array([float(trial.rate)])
    point["UNITS"]["value"] = [trial.unit]
    obs = ~trial.missing
    res = trial.residuals if trial.residuals is not None else np.zeros(trial.positions.shape[:2])
    res = np.where(obs, np.nan_to_num(res, nan=0.0), -1.0)
    if base is None:
        top = float(res.max()) if res.size else 0.0
        point["SCALE"]["value"] = np.array([-(top / 255.0) if top > 0 else -1.0])
    points = np.ones((4, n, trial.n_frames))
    points[:3] = np.where(obs[..., None], trial.positions, 0.0).transpose(2, 1, 0)
    c["data"]["points"] = points
    c["data"]["meta_points"] = {"residuals": res.T[None]}
    c["header"]["points"]["first_frame"] = int(trial.first_frame) - 1  # ezc3d counts from 0
    if path.name.endswith(".c3d"):
        c.write(str(path))
    else:  # ezc3d appends ".c3d" to any other name (".C3D" included)
        tmp = path.with_name(path.name + ".c3d")
        try:
            c.write(str(tmp))
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
    # re-encode the fourth word of every sample the spec way (residual in the low byte)
    written = path.read_bytes()
    info = c3d_parse.parse(written)
    layout = _Layout(info)
    patched = layout.patch(written, trial, keep_masks=False)
    # ezc3d leaves the header's scale at -1 whatever POINT:SCALE says; readers check they agree
    if not info.is_dec:
        patched[12:16] = np.array([layout.scale], dtype=info.endian + "f4").tobytes()
    path.write_bytes(patched)
