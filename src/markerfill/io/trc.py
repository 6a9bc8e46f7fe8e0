"""TRC files (Motion Analysis track-row-column text, as read and written by OpenSim).

Layout (tab-separated)::

    PathFileType  4  (X/Y/Z)  name.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    120  120  810  41  mm  120  1  810
    Frame#  Time  LFHD        RFHD        ...
                  X1  Y1  Z1  X2  Y2  Z2  ...
    (blank line)
    1  0  x  y  z  x  y  z  ...

Reading takes the rate from ``DataRate`` (Hz) and the unit from ``Units``, never from the
timestamps; the header is found by its keywords, not by counting rows.  ``first_frame`` is the
``Frame#`` of the first row (frame numbers must be consecutive).  An empty cell or NaN (any
case) is a missing sample.  A row, label line or header whose column count disagrees with
``NumMarkers`` or ``NumFrames`` is bad input.  The other header fields (CameraRate,
OrigDataRate, OrigDataStartFrame, OrigNumFrames, the PathFileType line) are kept as text in
``trial.extras["trc"]`` and written back unchanged.

Writing produces what OpenSim's TRCFileAdapter reads: the five header lines, a blank line,
then one row per frame with ``Frame#``, ``Time`` in seconds (``(frame - 1) / rate``) and
positions in the trial's unit printed with the shortest text that reads back bit for bit;
missing samples are written as ``NaN``.  TRC carries no residuals.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..trial import MM_PER_UNIT, Trial
from ._text import format_number as _num
from ._text import parse_table

__all__ = ["read", "write", "EXTRAS_KEY"]

EXTRAS_KEY = "trc"
_REQUIRED = ("DataRate", "NumFrames", "NumMarkers", "Units")
_DEFAULT_FIELDS = (
    "DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"
)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.rstrip("\r\n").split("\t")]


def _trim(cells: list[str]) -> list[str]:
    """Drop trailing empty cells (many writers end lines with a tab)."""
    end = len(cells)
    while end and cells[end - 1] == "":
        end -= 1
    return cells[:end]


def _unit(text: str) -> str:
    if text in MM_PER_UNIT:
        return text
    if text.lower() in MM_PER_UNIT:
        return text.lower()
    raise ValueError(f"Units is {text!r}, not a known length unit (known: {', '.join(MM_PER_UNIT)})")


def read(path: Path) -> Trial:
    """Read a TRC file (rate from DataRate in Hz, unit from Units, NaN = missing)."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig", errors="strict")  # -sig: a BOM from spreadsheets
    except UnicodeDecodeError as exc:
        raise ValueError(f"not a TRC text file (byte {exc.start} is not UTF-8 text)") from None
    lines = text.splitlines()
    if not lines or not lines[0].startswith("PathFileType"):
        raise ValueError("not a TRC file: the first line does not start with 'PathFileType'")
    extras: dict = {"PathFileType": _trim(_cells(lines[0]))[1:]}

    # header names and values: the first non-empty lines after PathFileType
    rest = iter(enumerate(lines[1:], start=2))
    body = [(n, line) for n, line in rest if line.strip()]
    if len(body) < 4:
        raise ValueError("not a TRC file: header, label and coordinate lines are incomplete")
    (_, names_line), (_, values_line), (label_no, label_line), (comp_no, comp_line) = body[:4]
    names, values = _trim(_cells(names_line)), _trim(_cells(values_line))
    if len(names) != len(values):
        raise ValueError(f"TRC header has {len(names)} field names but {len(values)} values")
    header = dict(zip(names, values))
    missing = [k for k in _REQUIRED if k not in header]
    if missing:
        raise ValueError(f"TRC header lacks {', '.join(missing)}")
    try:
        rate = float(header["DataRate"])
        n_frames = int(header["NumFrames"])
        n_markers = int(header["NumMarkers"])
    except ValueError as exc:
        raise ValueError(f"TRC header value is not a number ({exc})") from None
    unit = _unit(header["Units"])
    extras["header"] = [(k, v) for k, v in header.items()]

    label_cells = _cells(label_line)
    if label_cells[:2] != ["Frame#", "Time"]:
        raise ValueError(f"line {label_no}: expected 'Frame#<tab>Time<tab>labels...', got {label_line[:40]!r}")
    marker_cells = _trim(label_cells[2:])
    labels = marker_cells[0::3]
    stray = [c for i, c in enumerate(marker_cells) if i % 3 and c]
    if stray or len(labels) != n_markers:
        raise ValueError(
            f"line {label_no}: {len(labels)} marker labels (every third column) but NumMarkers is {n_markers}"
        )
    comps = _trim(_cells(comp_line))
    comps = comps[2:] if comps[:2] == ["", ""] else [c for c in comps if c]
    if len(comps) != 3 * n_markers:
        raise ValueError(f"line {comp_no}: {len(comps)} coordinate names for {n_markers} markers (need 3 each)")

    rows = body[4:]
    width = 2 + 3 * n_markers
    if len(rows) != n_frames:
        raise ValueError(f"NumFrames is {n_frames} but the file holds {len(rows)} data rows")
    table = parse_table(rows, width, "\t")
    frames, values_ = table[:, 0], table[:, 2:]
    if np.isinf(values_).any():
        raise ValueError("coordinates contain infinite values")
    if np.isnan(frames).any() or (frames != np.round(frames)).any():
        raise ValueError("Frame# column holds empty or non-integer values")
    if len(frames) > 1 and (np.diff(frames) != 1).any():
        raise ValueError("Frame# numbers are not consecutive")
    first_frame = int(frames[0]) if len(frames) else int(float(header.get("OrigDataStartFrame", 1)))
    return Trial(
        positions=values_.reshape(len(rows), n_markers, 3),
        labels=labels,
        rate=rate,
        unit=unit,
        first_frame=first_frame,
        extras={EXTRAS_KEY: extras},
    )


def write(trial: Trial, path: Path) -> None:
    """Write ``trial`` as an OpenSim-readable TRC (positions in the trial's unit; NaN = missing)."""
    path = Path(path)
    saved = trial.extras.get(EXTRAS_KEY) or {}
    ptype = list(saved.get("PathFileType") or ["4", "(X/Y/Z)", _file_name(trial, path)])
    fields = dict(saved.get("header") or [])
    fields.update(
        DataRate=_num(trial.rate),
        NumFrames=str(trial.n_frames),
        NumMarkers=str(trial.n_markers),
        Units=trial.unit,
    )
    defaults = dict(
        CameraRate=_num(trial.rate),
        OrigDataRate=_num(trial.rate),
        OrigDataStartFrame=str(trial.first_frame),
        OrigNumFrames=str(trial.n_frames),
    )
    for key, value in defaults.items():
        fields.setdefault(key, value)
    # the read file's field order when there is one, else OpenSim's
    order = list(fields) if saved.get("header") else list(_DEFAULT_FIELDS) + [k for k in fields if k not in _DEFAULT_FIELDS]
    for label in trial.labels:
        if "\t" in label or "\n" in label:
            raise ValueError(f"marker label {label!r} contains a tab or newline")

    out = ["\t".join(["PathFileType", *ptype])]
    out.append("\t".join(order))
    out.append("\t".join(fields[k] for k in order))
    out.append("\t".join(["Frame#", "Time"] + [cell for label in trial.labels for cell in (label, "", "")]))
    out.append("\t".join(["", ""] + [f"{c}{i}" for i in range(1, trial.n_markers + 1) for c in "XYZ"]))
    out.append("")
    frames = np.arange(trial.n_frames) + trial.first_frame
    times = trial.times
    flat = trial.positions.reshape(trial.n_frames, 3 * trial.n_markers).tolist()
    for frame, time, row in zip(frames.tolist(), times.tolist(), flat):
        out.append("\t".join([str(frame), _num(time), *map(_num, row)]))
    path.write_text("\n".join(out) + "\n", encoding="utf-8")


def _file_name(trial: Trial, path: Path) -> str:
    """Name for the PathFileType line: the source's stem + .trc, else the file written."""
    if trial.source is not None:
        return Path(trial.source).stem + ".trc"
    return path.name
