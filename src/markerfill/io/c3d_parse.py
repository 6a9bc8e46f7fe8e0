"""A C3D decoder of our own: header, parameter section and point block, checked against the file.

Why not ezc3d for reading: it refuses SGI/MIPS (big-endian) files, stops at parameter sections
that other readers step over, segfaults on some corrupt files (``ANALOG:USED = 32767``, a file
cut off by a full disk) and allocates analog buffers from unchecked sizes (``ANALOG:RATE = 1e9``
grows to GBs).  This module reads only what a gap filler needs (point words, labels, rate,
unit, scale), checks every size against the file's own length before touching it, and never
decodes analogs, so a corrupt file is one ``ValueError`` line, never a crash or a big
allocation.  Writing still goes through :mod:`markerfill.io.c3d`, which patches the point words
found here (so the output is byte-identical outside them).

All three processor types of the C3D format are read: Intel (84, little-endian IEEE), DEC/VAX
(85, little-endian integers, DEC F floats) and SGI/MIPS (86, big-endian IEEE); in integer
storage (``POINT:SCALE`` > 0, int16 words times the scale) and float storage (scale < 0).

Where the header and the parameters disagree, one value is taken and a warning says which:

* point count, scale, rate: the parameters (``POINT:USED``, ``POINT:SCALE``, ``POINT:RATE``),
  as the C3D documentation defines the header as a copy of them (c3d.org); the header is used
  where the parameter is absent or unusable (zero, negative, not finite).
* where the point block starts: the header's word 9 when it points past the parameter
  section, as c3d.org's ``sample08`` test files require ("readers must use the header") and as
  BTK does; ``POINT:DATA_START`` only when the header's word cannot be right.
* analog words per frame (the frame stride): the one of header word 3 and
  ``ANALOG:USED`` x samples-per-frame whose block fits the file's length.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

__all__ = ["C3DInfo", "Param", "parse", "labels", "units", "model_outputs", "ezc3d_safe", "warn_all",
           "dec_bits_to_ieee", "ieee_to_dec_bits", "PROCESSORS", "MAX_FRAMES_TIMES_POINTS"]

#: processor byte of the parameter section -> name
PROCESSORS = {84: "Intel", 85: "DEC", 86: "SGI/MIPS"}

#: cap on frames x points (4e8 samples = 9.6 GB of float64 positions): above it a file is refused
#: before anything is allocated, whatever its size on disk claims
MAX_FRAMES_TIMES_POINTS = 400_000_000

#: the printable ASCII bytes (parameter and group names are made of them)
_PRINTABLE = bytes(range(32, 127))

_MODEL_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS")


def dec_bits_to_ieee(bits: np.ndarray) -> np.ndarray:
    """DEC F floats, read as little-endian uint32 words, as float32.

    A DEC F float holds sign, exponent and the high fraction bits in its first 16-bit word and
    the low fraction bits in the second; swapping the words gives IEEE's bit layout with an
    exponent bias 2 higher, hence the division by 4 (exact).
    """
    bits = np.asarray(bits, np.uint32)
    return ((bits << 16) | (bits >> 16)).view("<f4") / np.float32(4.0)


def ieee_to_dec_bits(values: np.ndarray) -> np.ndarray:
    """float values as DEC F floats in little-endian uint32 words (inverse of :func:`dec_bits_to_ieee`)."""
    bits = (np.asarray(values, np.float32) * np.float32(4.0)).view("<u4")
    return (bits << 16) | (bits >> 16)


def dec_to_ieee(buffer: bytes | bytearray | memoryview, count: int, offset: int) -> np.ndarray:
    """``count`` DEC F floats (4 bytes each) from ``buffer[offset:]`` as float32."""
    return dec_bits_to_ieee(np.frombuffer(buffer, "<u4", count=count, offset=offset))


@dataclass
class Param:
    """One parameter: type (-1 char, 1 byte, 2 int16, 4 float), dimensions, data offset in the file."""

    type: int
    dims: tuple[int, ...]
    offset: int

    @property
    def count(self) -> int:
        n = 1
        for d in self.dims:
            n *= d
        # past int64 (a corrupt section's absurd dimensions): numpy's wrapped product, as always
        return n if n < 2 ** 63 else int(np.prod(self.dims))


@dataclass
class C3DInfo:
    """What the decoder found: layout of the point block plus the parameters it reads."""

    processor: int
    endian: str  # "<" or ">"
    params: dict[str, dict[str, Param]]
    n_points: int
    n_frames: int
    first_frame: int  # 1-based, as stored
    scale: float  # POINT:SCALE (< 0: float storage)
    rate: float  # Hz
    data_offset: int  # byte offset of frame 0
    frame_words: int  # 4 * points + analog words, per frame
    analog_words: int
    warnings: list[str] = field(default_factory=list)
    #: ANALOG:USED and ANALOG:RATE as stored (None when absent): for :func:`ezc3d_safe`
    analog_used: int | None = None
    analog_rate: float | None = None
    #: parameter-section defects stepped over (recorded for inspect, not warned: no value read depends on them)
    defects: list[str] = field(default_factory=list)

    @property
    def processor_name(self) -> str:
        return PROCESSORS.get(self.processor, str(self.processor))

    @property
    def is_float(self) -> bool:
        return self.scale < 0

    @property
    def is_dec(self) -> bool:
        return self.processor == 85

    @property
    def storage(self) -> str:
        return "float" if self.is_float else "integer"

    @property
    def word_size(self) -> int:
        return 4 if self.is_float else 2


class _Reader:
    """Typed, bounds-checked access to the raw bytes of one C3D."""

    def __init__(self, raw: bytes, processor: int):
        self.raw = raw
        self.processor = processor
        self.endian = ">" if processor == 86 else "<"
        self.byteorder = "big" if processor == 86 else "little"

    def ints(self, dtype: str, offset: int, count: int = 1) -> np.ndarray:
        size = np.dtype(dtype).itemsize * count
        if offset < 0 or offset + size > len(self.raw):
            raise ValueError("truncated or corrupt C3D: a value lies past the end of the file")
        return np.frombuffer(self.raw, self.endian + dtype, count=count, offset=offset)

    def floats(self, offset: int, count: int = 1) -> np.ndarray:
        if offset < 0 or offset + 4 * count > len(self.raw):
            raise ValueError("truncated or corrupt C3D: a value lies past the end of the file")
        if self.processor == 85:
            return dec_to_ieee(self.raw, count, offset)
        return np.frombuffer(self.raw, self.endian + "f4", count=count, offset=offset)


def _processor(raw: bytes) -> int:
    if len(raw) < 512:
        raise ValueError("truncated or corrupt C3D: shorter than its 512-byte header")
    if raw[1] != 0x50:
        raise ValueError(f"not a C3D file (byte 2 is {raw[1]}, a C3D header has 80 there)")
    block = raw[0]
    if block < 2:
        raise ValueError(f"corrupt C3D: header points at block {block} for the parameters")
    at = (block - 1) * 512
    if at + 4 > len(raw):
        raise ValueError("truncated or corrupt C3D: the parameter section lies past the end of the file")
    processor = raw[at + 3]
    if processor not in PROCESSORS:
        raise ValueError(f"corrupt C3D: unknown processor type {processor} (84 Intel, 85 DEC, 86 SGI/MIPS)")
    return processor


def _parameters(r: _Reader, start: int, notes: list[str]) -> dict[str, dict[str, Param]]:
    """Groups and parameters of the section at byte ``start``, stepping over known defects.

    The section ends at a zero name length, a zero offset, or an offset that points backwards,
    past the file's end (sample18's empty group with offset -1) or onto the same place:
    what was read up to there is kept, with a note.
    """
    raw = r.raw
    groups: dict[int, str] = {}
    loose: list[tuple[int, str, Param]] = []
    pos = start + 4
    end = min(len(raw), start + 256 * 512)  # the section's block count is one byte: at most 255 blocks
    while pos + 2 <= end:
        n_chars = raw[pos] - 256 if raw[pos] > 127 else raw[pos]  # negative: locked
        gid = raw[pos + 1] - 256 if raw[pos + 1] > 127 else raw[pos + 1]  # negative: a group
        if n_chars == 0 or gid == 0:
            break
        n = abs(n_chars)
        name_end = pos + 2 + n
        if name_end + 2 > end:
            notes.append("the parameter section runs past the end of the file: reading stopped there")
            break
        name_bytes = raw[pos + 2 : name_end]
        if name_bytes.translate(None, _PRINTABLE) or not name_bytes.strip():
            # names are printable ASCII: past the real section's end (sgi_int's last offset
            # points into the padding) what follows is not an entry
            notes.append("the parameter section ends without its terminating zero: reading stopped there")
            break
        name = name_bytes.decode("ascii").strip().upper()
        offset = int.from_bytes(raw[name_end: name_end + 2], r.byteorder, signed=True)  # in the file: checked above
        body = name_end + 2
        if gid < 0:
            groups.setdefault(-gid, name)
        else:
            try:
                ptype = raw[body] if raw[body] < 128 else raw[body] - 256
                ndim = raw[body + 1]
                dims = tuple(raw[body + 2 : body + 2 + ndim])
                param = Param(int(ptype), dims, body + 2 + ndim)
                if ptype in (-1, 1, 2, 4) and len(dims) == ndim and param.offset + param.count * abs(ptype) <= end:
                    loose.append((gid, name, param))
                else:
                    notes.append(f"parameter {name} is malformed: skipped")
            except IndexError:
                notes.append(f"parameter {name} runs past the end of the file: skipped")
        if offset == 0:
            break
        nxt = name_end + offset
        if offset < 0 or nxt <= pos or nxt + 2 > end:
            notes.append(
                f"the parameter section's entry {name!r} points to offset {offset}: "
                "the section is taken to end there"
            )
            break
        pos = nxt
    params: dict[str, dict[str, Param]] = {name: {} for name in groups.values()}
    for gid, name, param in loose:
        group = groups.get(gid)
        if group is not None:
            params[group].setdefault(name, param)
    return params


def _value(r: _Reader, p: Param | None, index: int = 0) -> float | None:
    """Number ``index`` of a numeric parameter (None when absent, not numeric or too short)."""
    if p is None or p.type == -1 or index >= p.count:
        return None
    if p.type == 4:
        return float(r.floats(p.offset + 4 * index)[0])
    if p.type == 2:
        return float(r.ints("i2", p.offset + 2 * index)[0])
    return float(r.ints("u1", p.offset + index)[0])


def _int(value: float | None) -> int | None:
    """A parameter value as an unsigned 16-bit count (None when absent or not a finite number)."""
    if value is None or not np.isfinite(value):
        return None
    return int(value) % 65536


def strings(raw: bytes, p: Param | None) -> list[str]:
    """A character parameter as a list of strings (trailing blanks and NULs removed)."""
    if p is None or p.type != -1:
        return []
    data = raw[p.offset : p.offset + p.count]
    if len(p.dims) <= 1:
        texts = [data]
    else:
        width = p.dims[0]
        texts = [data[i : i + width] for i in range(0, len(data), width)] if width else []
    return [t.decode("latin-1").replace("\x00", " ").strip() for t in texts]


def _close(a: float, b: float, rtol: float) -> bool:
    """``np.isclose(a, b, rtol=rtol)`` for two finite numbers (its default atol 1e-8), without
    numpy's array machinery."""
    return abs(a - b) <= 1e-8 + rtol * abs(b)


def parse(raw: bytes) -> C3DInfo:
    """Decode the header and parameters of a C3D file and locate its point block.

    Every size is checked against ``len(raw)`` (and :data:`MAX_FRAMES_TIMES_POINTS`) before use,
    so corrupt files fail here with a one-line ``ValueError``.  Disagreements between header and
    parameters are resolved as the module docstring says and listed in ``info.warnings``.
    """
    processor = _processor(raw)
    r = _Reader(raw, processor)
    notes: list[str] = []
    defects: list[str] = []
    param_start = (raw[0] - 1) * 512
    params = _parameters(r, param_start, defects)
    point = params.get("POINT", {})
    analog = params.get("ANALOG", {})
    trial = params.get("TRIAL", {})

    h_points, h_analog, h_first, h_last, _gap = (int(x) for x in r.ints("u2", 2, 5))
    h_scale = float(r.floats(12)[0])
    h_start, h_per_frame = (int(x) for x in r.ints("u2", 16, 2))
    h_rate = float(r.floats(20)[0])

    # points per frame: POINT:USED (stored signed 16-bit; read past 32767 as unsigned)
    used = _int(_value(r, point.get("USED")))
    n_points = h_points
    if used is not None and used != h_points:
        notes.append(f"header says {h_points} points, POINT:USED {used}: POINT:USED is used")
        n_points = used

    # scale: POINT:SCALE, else the header
    scale = _value(r, point.get("SCALE"))
    if scale is None or not np.isfinite(scale) or scale == 0:
        if not np.isfinite(h_scale) or h_scale == 0:
            raise ValueError("corrupt C3D: neither POINT:SCALE nor the header give a usable scale")
        scale = h_scale
    elif np.isfinite(h_scale) and not _close(scale, h_scale, 1e-6):
        if (scale < 0) != (h_scale < 0):
            notes.append(
                f"header scale {h_scale:g} and POINT:SCALE {scale:g} disagree on integer/float storage: "
                "POINT:SCALE is used"
            )
        else:
            notes.append(f"header scale {h_scale:g}, POINT:SCALE {scale:g}: POINT:SCALE is used")

    # rate: POINT:RATE, else the header
    rate = _value(r, point.get("RATE"))
    if rate is None or not np.isfinite(rate) or rate <= 0:
        rate = h_rate
    elif np.isfinite(h_rate) and h_rate > 0 and not _close(rate, h_rate, 1e-4):
        notes.append(f"header rate {h_rate:g} Hz, POINT:RATE {rate:g} Hz: POINT:RATE is used")
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"corrupt C3D: frame rate {rate!r} (neither POINT:RATE nor the header give one)")

    # frames: header words 4-5; past 65535 frames TRIAL:ACTUAL_*_FIELD or POINT:FRAMES say more
    first, n_frames = h_first, h_last - h_first + 1
    start_field, end_field = trial.get("ACTUAL_START_FIELD"), trial.get("ACTUAL_END_FIELD")
    if start_field is not None and end_field is not None and start_field.count >= 2 and end_field.count >= 2:
        a = [_int(_value(r, start_field, i)) or 0 for i in (0, 1)]
        b = [_int(_value(r, end_field, i)) or 0 for i in (0, 1)]
        t_first, t_last = a[0] | (a[1] << 16), b[0] | (b[1] << 16)
        if t_last >= t_first > 0 and t_last - t_first + 1 > n_frames:
            first, n_frames = t_first, t_last - t_first + 1
    frames_param = _value(r, point.get("FRAMES"))
    if frames_param is not None and np.isfinite(frames_param) and (h_last == 65535 or h_last < h_first):
        # the header's 16-bit frame words overflowed: POINT:FRAMES (unsigned, or a float) says more
        f = int(frames_param) % 65536 if point["FRAMES"].type == 2 else int(frames_param)
        if f > n_frames:
            n_frames = f
    if n_frames < 0:
        raise ValueError(f"corrupt C3D: header says frames {h_first} to {h_last}")
    if n_points * n_frames > MAX_FRAMES_TIMES_POINTS:
        raise ValueError(
            f"corrupt C3D: {n_frames} frames x {n_points} points is over the reader's cap "
            f"of {MAX_FRAMES_TIMES_POINTS:.0e} samples"
        )

    word = 4 if scale < 0 else 2
    # where the point block starts: the header's word, unless it cannot be right
    blocks = raw[param_start + 2] if param_start + 2 < len(raw) else 0
    param_end_block = raw[0] + max(blocks, 1)  # first block after the parameter section (1-based)
    p_start = _int(_value(r, point.get("DATA_START")))
    candidates = [("the header", h_start)]
    if p_start:
        candidates.append(("POINT:DATA_START", p_start))
    valid = [(who, b) for who, b in candidates if b >= raw[0] + 1 and (b - 1) * 512 <= len(raw)]
    if not valid:
        raise ValueError(
            f"corrupt C3D: the point data start (header block {h_start}"
            + (f", POINT:DATA_START {p_start}" if p_start is not None else "")
            + ") lies inside the parameter section or past the end of the file"
        )
    after = [(who, b) for who, b in valid if b >= param_end_block]
    who, data_block = (after or valid)[0]
    if p_start is not None and p_start != data_block:
        notes.append(f"header says the point data starts at block {h_start}, POINT:DATA_START {p_start}: "
                     f"{who}'s block {data_block} is used")
    elif p_start is None and who != "the header":
        notes.append(f"the point data is read from block {data_block}")
    data_offset = (data_block - 1) * 512
    available = len(raw) - data_offset

    # analog words per frame: header word 3, or ANALOG:USED x samples per frame
    a_used = _int(_value(r, analog.get("USED")))
    a_rate = _value(r, analog.get("RATE"))
    options = [("the header", h_analog)]
    if a_used is not None:
        per = h_per_frame
        ratio = a_rate / rate if a_rate is not None and np.isfinite(a_rate) and a_rate > 0 else None
        if ratio is not None and ratio <= 1e6:  # a 1e38 Hz analog rate is no stride to try
            per = int(round(ratio))
        for n in (a_used * per, a_used * h_per_frame):
            if n != h_analog and all(n != o for _, o in options):
                options.append(("ANALOG:USED", n))

    def size(n_analog: int) -> int:
        return n_frames * (4 * n_points + n_analog) * word

    fitting = [(w, n) for w, n in options if size(n) <= available]
    if n_frames and n_points and not fitting:
        smallest = min(size(n) for _, n in options)
        raise ValueError(
            f"truncated or corrupt C3D: {n_frames} frames x {n_points} points need "
            f"{smallest} bytes of data, the file holds {max(available, 0)}"
        )
    # the stride whose block ends in the file's last 512-byte block is the file's own
    exact = [(w, n) for w, n in fitting if available - size(n) < 512]
    analog_from, analog_words = (exact or fitting or options)[0]
    if data_block < param_end_block:
        if not exact:
            raise ValueError(f"corrupt C3D: the parameter section (blocks {raw[0]} to {param_end_block - 1}) "
                             f"overlaps the point data at block {data_block}")
        notes.append(f"the parameter section claims {blocks} blocks from block {raw[0]}, overlapping the point "
                     f"data at block {data_block} (BTK refuses sample18 for this): the data is read from block {data_block}, "
                     "whose size matches the file's")
    if analog_from != "the header":
        notes.append(f"header says {h_analog} analog words per frame, ANALOG:USED gives {analog_words}: "
                     "the one that fits the file is used")
    elif len(options) > 1:
        others = ", ".join(str(n) for _, n in options[1:])
        notes.append(f"ANALOG:USED and ANALOG:RATE give {others} analog words per frame, the header {h_analog}: "
                     "the header's, which fits the file, is used")

    return C3DInfo(
        processor=processor,
        endian=r.endian,
        params=params,
        n_points=n_points,
        n_frames=n_frames,
        first_frame=first,
        scale=float(scale),
        rate=float(rate),
        data_offset=data_offset,
        frame_words=4 * n_points + analog_words,
        analog_words=analog_words,
        warnings=notes,
        defects=defects,
        analog_used=a_used,
        analog_rate=a_rate,
    )


def ezc3d_safe(info: C3DInfo) -> bool:
    """Whether handing this (already validated) file to ezc3d is safe: ezc3d sizes its analog
    buffers from ANALOG:USED and ANALOG:RATE unchecked (segfault at USED = 32767, GBs at
    RATE = 1e9), so both must agree with the analog words the file really holds per frame."""
    if info.processor == 86:
        return False  # ezc3d refuses SGI/MIPS files
    used, a_rate = info.analog_used or 0, info.analog_rate
    if a_rate is not None and (not np.isfinite(a_rate) or a_rate < 0 or a_rate > 1000 * info.rate):
        return False
    per = int(round(a_rate / info.rate)) if a_rate else 0
    if used and not per:
        return False
    return used * per == info.analog_words


def labels(raw: bytes, info: C3DInfo) -> list[str]:
    """POINT:LABELS followed by LABELS2, LABELS3, ... (the C3D way past 255 labels)."""
    point = info.params.get("POINT", {})
    out = strings(raw, point.get("LABELS"))
    i = 2
    while f"LABELS{i}" in point:
        out.extend(strings(raw, point[f"LABELS{i}"]))
        i += 1
    return out


def units(raw: bytes, info: C3DInfo) -> str | None:
    """POINT:UNITS as stored (None when the parameter is absent)."""
    p = info.params.get("POINT", {}).get("UNITS")
    if p is None:
        return None
    values = strings(raw, p)
    return values[0] if values else ""


def model_outputs(raw: bytes, info: C3DInfo) -> dict[str, str]:
    """Label -> kind ("angle", "force", ...) of the points POINT:ANGLES etc. list (not markers)."""
    point = info.params.get("POINT", {})
    kinds: dict[str, str] = {}
    for group in _MODEL_GROUPS:
        for label in strings(raw, point.get(group)):
            if label:
                kinds.setdefault(label, group.lower().rstrip("s"))
    return kinds


def warn_all(name: str, info: C3DInfo, stacklevel: int = 3) -> None:
    """Each note of ``info`` as one UserWarning naming the file."""
    for note in info.warnings:
        warnings.warn(f"{name}: {note}", stacklevel=stacklevel)
