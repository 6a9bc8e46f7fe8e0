"""Marker graphs: presets matched by label, graphs inferred from the data, shortest paths.

LWPCA (Kieu et al. 2022, Eq. 7) measures the spatial distance between two markers as the
shortest path between them on a human skeleton graph, not as a straight line: the left toe is
far from the left hand along the body even when the subject touches it.  A :class:`Skeleton`
is that graph for one trial: nodes are the trial's marker columns, edges join markers on one
body segment or across a joint, and each edge weighs the mean observed distance (mm) between
its two markers in that trial.

Two ways to get one, both through :func:`skeleton_for`:

* **Presets** for the CMU / HDM05 41-marker set (``"cmu41"``) and a Plug-in-Gait-style set
  (``"plugin-gait"``), matched by label ignoring the subject prefix (``meinard:LFHD``).  Preset
  markers absent from the trial are simply left out; extra markers are attached by inference.
* **Inference** (``"inferred"``) for any other marker set: markers on one rigid segment keep a
  near-constant distance, so a minimum spanning tree on the standard deviation (over frames,
  observed samples only) of every inter-marker distance, plus each marker's two most rigid
  neighbours, recovers the segments and their joints.

Unlabelled points (``*0``) and markers observed in fewer than 3 frames are never connected.

Cost (issue 15): statistics are taken on at most :data:`STATS_FRAMES` evenly spread frames (plus
frames of rarely seen markers), and inference computes them exactly only for candidate pairs
(each marker's most rigid partners on a rough 96-frame sample, and that sample's spanning tree),
so a fill's skeleton costs frames-independent work and about markers x 16 pairs, not markers².
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
from . import exact_kernels
from ._lazy_scipy import connected_components, csr_matrix, minimum_spanning_tree, shortest_path
from .constraints import observed_mask
from .trial import Trial, is_unlabelled, strip_prefix

__all__ = [
    "Skeleton",
    "skeleton_for",
    "infer_skeleton",
    "preset_skeleton",
    "match_preset",
    "distance_stats",
    "PRESETS",
    "TRUNK",
    "DISCONNECTED_MM",
]

#: Path length (mm) given to pairs of markers with no path between them in :meth:`Skeleton.distances`.
#: Far beyond any body (1 km), so a Gaussian of it is exactly 0; raised to 10x the longest real path
#: if a graph were ever larger, so the triangle inequality still holds.
DISCONNECTED_MM = 1.0e6

#: Fewest frames in which two markers must both be observed for their distance statistics to count.
MIN_COMMON_FRAMES = 3

#: Frames the distance statistics are computed on: longer trials give an evenly spread sample
#: of this many (plus frames of markers the sample shows rarely, see :func:`sample_frames`).
#: 4 096 frames estimate a mean distance to ~1/60 of its spread: the graph is the same.
STATS_FRAMES = 4096

#: Frames per marker the sample must show where the trial has them (rarely seen markers).
STATS_MIN_PER_MARKER = 256

#: Candidate partners per marker for inference: its most rigid partners on a rough sample of
#: :data:`CANDIDATE_FRAMES` frames (see :func:`candidate_pairs`).
CANDIDATES = 16
CANDIDATE_FRAMES = 96

# -- presets ----------------------------------------------------------------------------------
# Each preset is a list of marker groups; every pair inside a group becomes an edge.  Groups of
# 3+ are body segments (markers on one bone), groups of 2 are links across a joint.


def _sides(groups):
    """Left groups as written plus their right-side mirror (L -> R on the first letter)."""
    out = []
    for group in groups:
        out.append(tuple(group))
        out.append(tuple("R" + m[1:] if m.startswith("L") else m for m in group))
    return out


_CMU41 = [
    ("LFHD", "RFHD", "LBHD", "RBHD"),  # head
    ("C7", "T10", "CLAV", "STRN", "RBAC"),  # thorax
    ("LFWT", "RFWT", "LBWT", "RBWT"),  # pelvis
    ("C7", "LBHD"), ("C7", "RBHD"), ("CLAV", "LFHD"), ("CLAV", "RFHD"),  # neck
    ("T10", "LBWT"), ("T10", "RBWT"), ("STRN", "LFWT"), ("STRN", "RFWT"),  # spine
    ("RBAC", "RSHO"),  # right scapula
    *_sides([
        ("LSHO", "C7", "CLAV"),  # shoulder girdle
        ("LSHO", "LUPA", "LELB"),  # upper arm
        ("LELB", "LFRM", "LWRA", "LWRB"),  # forearm
        ("LWRA", "LWRB", "LFIN"),  # hand
        ("LFWT", "LBWT", "LTHI", "LKNE"),  # hip + thigh
        ("LKNE", "LSHN", "LANK"),  # shank
        ("LANK", "LHEE", "LTOE", "LMT5"),  # foot
    ]),
]

_PLUGIN_GAIT = [
    ("LFHD", "RFHD", "LBHD", "RBHD"),  # head
    ("C7", "T10", "CLAV", "STRN", "RBAK"),  # thorax
    ("LASI", "RASI", "LPSI", "RPSI"),  # pelvis
    ("C7", "LBHD"), ("C7", "RBHD"), ("CLAV", "LFHD"), ("CLAV", "RFHD"),  # neck
    ("T10", "LPSI"), ("T10", "RPSI"), ("STRN", "LASI"), ("STRN", "RASI"),  # spine
    ("RBAK", "RSHO"),  # right scapula
    *_sides([
        ("LSHO", "C7", "CLAV"),
        ("LSHO", "LUPA", "LELB"),
        ("LELB", "LFRM", "LWRA", "LWRB"),
        ("LWRA", "LWRB", "LFIN"),
        ("LASI", "LPSI", "LTHI", "LKNE"),
        ("LKNE", "LTIB", "LANK"),
        ("LANK", "LHEE", "LTOE"),
    ]),
]

#: Preset name -> marker groups (each pair inside a group is an edge).
PRESETS: dict[str, list[tuple[str, ...]]] = {"cmu41": _CMU41, "plugin-gait": _PLUGIN_GAIT}

#: Preset name -> thorax and pelvis markers (what a body-fixed frame is fitted to).
TRUNK: dict[str, tuple[str, ...]] = {
    "cmu41": ("C7", "T10", "CLAV", "STRN", "RBAC", "LFWT", "RFWT", "LBWT", "RBWT"),
    "plugin-gait": ("C7", "T10", "CLAV", "STRN", "RBAK", "LASI", "RASI", "LPSI", "RPSI"),
}

_ALIASES = {
    "cmu": "cmu41", "cmu41": "cmu41", "hdm05": "cmu41",
    "pig": "plugin-gait", "plugin-gait": "plugin-gait", "plugingait": "plugin-gait",
    "inferred": "inferred", "infer": "inferred", "auto": None, "none": None,
}

#: A preset applies when at least this fraction of its markers is in the trial.
PRESET_MIN_COVERAGE = 0.75


def _preset_labels(name: str) -> list[str]:
    seen: dict[str, None] = {}
    for group in PRESETS[name]:
        for m in group:
            seen.setdefault(m, None)
    return list(seen)


def _key(label: str) -> str:
    return strip_prefix(label).upper()


def _label_keys(labels) -> list[str | None]:
    """Upper-case label without prefix per column; None for unlabelled points."""
    return [None if is_unlabelled(x) else _key(x) for x in labels]


def match_preset(labels) -> str | None:
    """Name of the preset that fits these labels best, or None.

    A preset is a candidate when at least :data:`PRESET_MIN_COVERAGE` of its markers are present
    (prefix and case ignored); among candidates the one with the highest overlap
    ``|common| / |preset ∪ trial|`` wins, so the CMU and Plug-in-Gait sets (which share 32
    labels) are told apart.
    """
    keys = {k for k in _label_keys(labels) if k is not None}
    best, best_score = None, -1.0
    for name in PRESETS:
        wanted = set(_preset_labels(name))
        common = len(wanted & keys)
        if common < PRESET_MIN_COVERAGE * len(wanted):
            continue
        score = common / len(wanted | keys)
        if score > best_score:
            best, best_score = name, score
    return best


# -- statistics of inter-marker distances ----------------------------------------------------


def distance_stats(positions: np.ndarray, *, chunk: int | None = None, pairs: np.ndarray | None = None,
                   budget: int | None = None, rows: np.ndarray | None = None):
    """Mean, standard deviation and count of every inter-marker distance over frames.

    Parameters
    ----------
    positions : ndarray, shape (frames, markers, 3)
        Positions in mm, NaN = missing.
    chunk : int, optional
        Frames per block (memory bound); chosen automatically.
    pairs : ndarray of bool, shape (markers, markers), optional
        Only these pairs (either triangle); the others get count 0 and NaN.  Default: all.
    budget : int, optional
        Values (float64) per block of frames and pairs when ``chunk`` is not given: at most
        2**16 (the default); a caller measuring a short trial passes a fraction of its size, so
        that the blocks stay a fraction of its positions (issue 15: memory).  The sums do not
        depend on it.
    rows : ndarray of int, optional
        Only these frames (sorted), read block by block: the statistics of ``positions[rows]``
        without that copy (issue 15: memory).

    Returns
    -------
    mean, std : ndarray, shape (markers, markers)
        Over the frames where both markers are observed (mm); NaN where fewer than
        :data:`MIN_COMMON_FRAMES` such frames exist (the diagonal is 0).
    count : ndarray of int, shape (markers, markers)
        Frames where both markers are observed.
    """
    pos = np.asarray(positions, dtype=np.float64)
    sample, rows = rows, None  # (``rows`` is the blocks' row count below)
    n_frames, n_markers = (pos.shape[0] if sample is None else sample.size), pos.shape[1]
    seen_count = np.zeros(n_markers, dtype=np.int64)
    if pairs is None:
        a, b = np.triu_indices(n_markers, 1)  # each pair once
    else:
        a, b = np.nonzero(np.triu(pairs | pairs.T, 1))
    # Sums run row by row in frame order (numpy adds the rows of a C-ordered 2-D block in
    # order, per column, once it has >= 2 columns; each block starts from the running sums):
    # every pair's sums are the same to the last bit whatever the block size or the subset of
    # pairs computed, so blocks are sized by the pairs computed (~0.5 MB each).
    width = max(a.size, 2)
    if chunk is None:
        # (bounded by the block's positions too: few pairs must not mean one block of every frame)
        chunk = max(1, min(2**16, 2**16 if budget is None else budget) // max(width, 3 * n_markers))
    sums = np.zeros((3, width))  # frames with both observed, sum of d, sum of d^2
    # Blocks of frames, each vectorised over (frames, pairs); sums of d and d^2 are exact enough
    # in float64 for mm-scale distances (d ~ 1e3, spread ~ 1: 1e-10 relative).  Missing samples
    # are zeroed block by block (no trial-sized copy: issue 15, peak memory).
    kern = exact_kernels.get()  # (where numba is loaded: the same sums in one pass, no block)
    if kern is not None:
        kern.pair_sums(pos, np.arange(n_frames) if sample is None else sample, a, b, sums, seen_count)
    else:
        for start in range(0, n_frames, chunk):
            part = pos[start:start + chunk] if sample is None else pos[sample[start:start + chunk]]
            seen = observed_mask(part)  # (one pass per coordinate: the same mask)
            seen_count += seen.sum(axis=0)
            rows = part.shape[0]
            # the block by coordinate planes (rows, markers), missing samples zeroed: the pairs'
            # coordinates are then gathered along a contiguous axis (np.take, ~2x faster than
            # p[:, a, k] on (rows, markers, 3); the same values, so the same bits: issue 15, speed)
            planes = np.empty((3, rows, n_markers))
            for k in range(3):
                np.copyto(planes[k], part[:, :, k])
                np.copyto(planes[k], 0.0, where=~seen)
            del part
            o = seen.astype(np.float64)
            blk = np.zeros((3, rows + 1, width))
            blk[:, 0] = sums
            d2 = blk[2, 1:, :a.size]
            at_a, at_b = np.empty((rows, a.size)), np.empty((rows, a.size))
            for k in range(3):
                np.take(planes[k], a, axis=1, out=at_a, mode="clip")  # (valid indices: "clip" only
                np.take(planes[k], b, axis=1, out=at_b, mode="clip")  # spares take a buffered copy)
                np.subtract(at_a, at_b, out=at_a)
                np.multiply(at_a, at_a, out=at_a)
                d2 += at_a
            del planes
            both = blk[0, 1:, :a.size]
            np.multiply(np.take(o, a, axis=1, out=at_a, mode="clip"), np.take(o, b, axis=1, out=at_b, mode="clip"),
                        out=both)
            del at_a, at_b
            d2 *= both  # zero unless both markers are observed
            np.sqrt(d2, out=blk[1, 1:, :a.size])
            for i in range(3):
                sums[i] = blk[i].sum(axis=0)
            # the block's arrays, before the next block's (its views included) and before the
            # (markers, markers) ones (a tiny trial's peak memory)
            del blk, o, seen, d2, both
    pairs, total, total_sq = sums[0, :a.size], sums[1, :a.size], sums[2, :a.size]
    count = np.rint(_symmetric(pairs, a, b, n_markers)).astype(np.int64)
    np.fill_diagonal(count, seen_count)
    lacking = count < MIN_COMMON_FRAMES
    # the divisor as float64 (the value numpy's division by the int64 count converts it to, without
    # a conversion buffer of the table's size per division)
    n = count.astype(np.float64)
    n[lacking] = 1.0
    # (markers, markers) arrays worked in place, a few alive at once: on a short trial with many
    # markers they weigh as much as its positions (issue 15: memory); the same operations
    mean = _symmetric(total, a, b, n_markers)
    mean /= n
    std = _symmetric(total_sq, a, b, n_markers)
    std /= n
    del n
    std -= np.square(mean)
    np.maximum(std, 0.0, out=std)
    np.sqrt(std, out=std)
    mean[lacking] = np.nan
    std[lacking] = np.nan
    np.fill_diagonal(mean, 0.0)
    np.fill_diagonal(std, 0.0)
    return mean, std, count


def sample_frames(observed: np.ndarray, limit: int = STATS_FRAMES,
                  per_marker: int = STATS_MIN_PER_MARKER) -> np.ndarray | None:
    """Rows (sorted) of an evenly spread sample of at most ``limit`` frames, plus, for each
    marker the sample shows in fewer than ``per_marker`` frames, up to that many of its own
    observed frames (evenly spread); None when the trial is not longer than ``limit``.

    ``observed``: boolean (frames, markers).  Bounded work for the statistics of long trials,
    while a marker seen only in a short stretch keeps enough common frames with its partners."""
    n_frames = observed.shape[0]
    if n_frames <= limit:
        return None
    rows = np.unique(np.linspace(0, n_frames - 1, limit).round().astype(np.intp))
    seen = observed[rows].sum(axis=0)
    extra = []
    for j in np.flatnonzero(seen < per_marker):
        mine = np.flatnonzero(observed[:, j])
        if mine.size > seen[j]:
            take = np.unique(np.linspace(0, mine.size - 1, min(per_marker, mine.size)).round().astype(np.intp))
            extra.append(mine[take])
    return np.union1d(rows, np.concatenate(extra)) if extra else rows


def candidate_pairs(positions: np.ndarray, k: int = CANDIDATES, frames: int = CANDIDATE_FRAMES) -> np.ndarray | None:
    """Boolean (markers, markers), symmetric: the pairs worth exact statistics for inference.

    A rough rigidity of every pair from ``frames`` evenly spread frames (the spread of its
    distance there), then per marker its ``k`` most rigid partners; pairs seen together in fewer
    than 8 of those frames stay candidates (nothing is known of them).  None when that would
    be every pair anyway.  ``positions`` (frames, markers, 3) mm.  Costs frames x markers² with
    a small fixed ``frames``: the exact statistics that follow cost frames x markers x k."""
    n_frames, n = positions.shape[:2]
    if n <= k + 1:
        return None
    rows = np.unique(np.linspace(0, max(n_frames - 1, 0), min(frames, n_frames)).round().astype(np.intp))
    # (the sample's rows read in place: no copy of them, which on a short trial is all of it; a
    # long trial's frame sample, :class:`_Rows`, read from its trial)
    src, at = (positions.pos, positions.rows[rows]) if isinstance(positions, _Rows) else (positions, rows)
    mean, std, count = distance_stats(src, rows=at, budget=positions.size // 8)
    known = count >= 8
    rough = np.where(known, std, np.inf)
    np.fill_diagonal(rough, np.inf)
    part = np.argpartition(rough, min(k, n - 1) - 1, axis=1)[:, :k]
    out = np.zeros((n, n), dtype=bool)
    out[np.repeat(np.arange(n), part.shape[1]), part.ravel()] = True
    out &= known  # (argpartition fills the k slots with unknown pairs where few are known)
    out |= ~known  # unknown pairs: always candidates
    # the rough spanning tree, so that the candidates join whatever the rough sample joins
    # (worked in place, the rough tables freed first: a tiny trial's (markers, markers) arrays
    # weigh as much as its positions, issue 15: memory; the same operations, so the same bits)
    cost = np.nan_to_num(mean)
    del mean, count, rough, part
    cost *= 1e-6
    np.add(std, cost, out=cost)
    cost += 1e-12
    np.copyto(cost, 0.0, where=~known)
    del std, known
    np.fill_diagonal(cost, 0.0)
    tree = minimum_spanning_tree(csr_matrix(np.triu(cost))).tocoo()
    out[tree.row, tree.col] = True
    out |= out.T
    np.fill_diagonal(out, False)
    return out


def _symmetric(values: np.ndarray, a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, n))
    out[a, b] = values
    out[b, a] = values
    return out


# -- the graph -------------------------------------------------------------------------------


@dataclass
class Skeleton:
    """A marker graph for one trial.

    Attributes
    ----------
    labels : list of str
        The trial's labels, in its column order (node ``i`` is column ``i``).
    edges : list of (int, int, float)
        ``(i, j, length)`` with ``i < j``, marker column indices and the mean observed distance
        between the two markers in mm.
    name : str
        ``"cmu41"``, ``"plugin-gait"`` or ``"inferred"``.
    spread : list of float
        Per edge, the standard deviation of its length over frames (mm): low = rigid.
    inferred : list of bool
        Per edge, True where the edge was inferred from the data rather than taken from a preset.
    """

    labels: list[str]
    edges: list[tuple[int, int, float]]
    name: str
    spread: list[float] = field(default_factory=list)
    inferred: list[bool] = field(default_factory=list)

    @property
    def n_markers(self) -> int:
        return len(self.labels)

    @property
    def connected(self) -> np.ndarray:
        """Boolean (markers,): markers with at least one edge."""
        out = np.zeros(self.n_markers, dtype=bool)
        for i, j, _ in self.edges:
            out[i] = out[j] = True
        return out

    @property
    def unconnected(self) -> list[str]:
        """Labels of markers with no edge (unlabelled points, markers never observed)."""
        return [self.labels[i] for i in np.flatnonzero(~self.connected)]

    def adjacency(self):
        """Sparse symmetric (markers, markers) matrix of edge lengths in mm."""
        n = self.n_markers
        if not self.edges:
            return csr_matrix((n, n))
        i, j, w = (np.array(x) for x in zip(*self.edges))
        # lengths are > 0 for distinct markers; clip so that csgraph never reads an edge as absent
        w = np.maximum(w.astype(np.float64), 1e-9)
        return csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                          shape=(n, n))

    def distances(self) -> np.ndarray:
        """Shortest-path distance (mm) between every pair of markers, shape (markers, markers).

        Symmetric, 0 on the diagonal.  Pairs with no path between them (a marker never observed,
        an unlabelled point, separate components) get :data:`DISCONNECTED_MM` (1e6 mm), or 10x
        the longest real path if that were larger: large and finite, so ``exp(-d²/σ²)`` is 0.
        """
        d = shortest_path(self.adjacency(), method="D", directed=False)
        d = np.minimum(d, d.T)  # exactly symmetric (Dijkstra sums the two ways in another order)
        finite = np.isfinite(d)
        big = max(DISCONNECTED_MM, 10.0 * float(d[finite].max(initial=0.0)))
        d[~finite] = big
        return d

    def components(self) -> np.ndarray:
        """Component number per marker (isolated markers are components of their own)."""
        return connected_components(self.adjacency(), directed=False)[1]

    def neighbours(self, marker: int) -> list[int]:
        """Markers joined to ``marker`` by an edge, shortest edge first."""
        out = [(w, j if i == marker else i) for i, j, w in self.edges if marker in (i, j)]
        return [m for _, m in sorted(out)]

    def as_dict(self) -> dict:
        """Plain-data form (what ``markerfill skeleton --json`` prints)."""
        spread = self.spread or [float("nan")] * len(self.edges)
        inferred = self.inferred or [False] * len(self.edges)
        return {
            "name": self.name,
            "markers": list(self.labels),
            "edges": [
                {"a": self.labels[i], "b": self.labels[j], "length_mm": round(float(w), 3),
                 "spread_mm": None if not np.isfinite(s) else round(float(s), 3),
                 "inferred": bool(k)}
                for (i, j, w), s, k in zip(self.edges, spread, inferred)
            ],
            "unconnected": self.unconnected,
            "components": int(len(set(self.components()[self.connected]))),
        }

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2)

    def describe(self) -> str:
        """Readable listing: one edge per line with its length (and spread) in mm."""
        info = self.as_dict()
        lines = [f"skeleton {self.name}: {self.n_markers} markers, {len(self.edges)} edges, "
                 f"{info['components']} connected component(s)"]
        width = max((len(strip_prefix(x)) for x in self.labels), default=4)
        for e in info["edges"]:
            a, b = strip_prefix(e["a"]), strip_prefix(e["b"])
            spread = "" if e["spread_mm"] is None else f"  (sd {e['spread_mm']:.1f})"
            tag = "  inferred" if e["inferred"] and self.name != "inferred" else ""
            lines.append(f"  {a:<{width}} - {b:<{width}} {e['length_mm']:8.1f} mm{spread}{tag}")
        if info["unconnected"]:
            lines.append("not connected: " + " ".join(info["unconnected"]))
        return "\n".join(lines)


def _eligible(labels, count: np.ndarray) -> np.ndarray:
    """Markers that may get edges: labelled and observed in at least MIN_COMMON_FRAMES frames."""
    labelled = np.array([not is_unlabelled(x) for x in labels], dtype=bool)
    return labelled & (np.diag(count) >= MIN_COMMON_FRAMES)


def _rigidity(mean: np.ndarray, std: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Edge cost for inference: std of distance (mm), ties to the nearer marker; inf = unusable."""
    pair = ok[:, None] & ok[None, :] & np.isfinite(std)
    np.fill_diagonal(pair, False)
    # + 1e-6 * mean breaks ties between equally rigid pairs in favour of close ones, and keeps
    # every usable cost > 0 (csgraph reads 0 as "no edge")
    return np.where(pair, np.nan_to_num(std) + 1e-6 * np.nan_to_num(mean) + 1e-12, np.inf)


def _build(labels, name, mean, std, fixed: np.ndarray, cost: np.ndarray, attach: np.ndarray,
           n_extra: int) -> Skeleton:
    """Edges = fixed (preset) pairs + a minimum spanning forest over ``cost`` joining them
    + each ``attach`` marker's ``n_extra`` most rigid neighbours."""
    n = len(labels)
    usable = np.isfinite(cost)
    fixed = fixed & np.isfinite(mean)  # a preset edge needs observed distances
    # Fixed edges cost ~0 so the spanning forest keeps every preset component whole and adds
    # only the cheapest links between components (and to extra markers).
    tree_cost = np.where(fixed, 1e-300, np.where(usable, cost, 0.0))
    tree = minimum_spanning_tree(csr_matrix(np.triu(tree_cost))).toarray() > 0
    del tree_cost
    chosen = fixed | tree | tree.T
    n_extra = min(n_extra, n - 1)
    if n_extra > 0 and attach.any():
        rank = np.argsort(np.where(usable, cost, np.inf), axis=1)[:, :n_extra]
        rows = np.repeat(np.arange(n), n_extra)
        cols = rank.ravel()
        keep = attach[rows] & usable[rows, cols]
        extra = np.zeros((n, n), dtype=bool)
        extra[rows[keep], cols[keep]] = True
        chosen |= extra | extra.T
    chosen = np.triu(chosen, 1)
    i, j = np.nonzero(chosen)
    return Skeleton(
        labels=list(labels),
        edges=[(int(a), int(b), float(mean[a, b])) for a, b in zip(i, j)],
        name=name,
        spread=[float(std[a, b]) for a, b in zip(i, j)],
        inferred=[not bool(fixed[a, b]) for a, b in zip(i, j)],
    )


def _positions_mm(trial) -> tuple[list[str], np.ndarray]:
    if isinstance(trial, Trial):
        return list(trial.labels), trial.mm_view().positions  # read only: no copy in mm
    raise TypeError(f"expected a Trial, got {type(trial).__name__}")


def _aligned(trial: Trial, other: Trial) -> np.ndarray:
    """``other``'s positions in mm, columns matched to ``trial``'s labels (NaN where it lacks one)."""
    keys = _label_keys(other.labels)
    column = {k: i for i, k in enumerate(keys) if k is not None}
    src = other.mm_view().positions
    out = np.full((src.shape[0], trial.n_markers, 3), np.nan)
    for i, k in enumerate(_label_keys(trial.labels)):  # one copy per marker column
        if k is not None and k in column:
            out[:, i] = src[:, column[k]]
    return out


class _Rows:
    """``pos[rows]`` read when asked (``[index]``, ``shape``, ``size``): a frame sample of a long
    trial without its copy (issue 15: memory)."""

    def __init__(self, pos: np.ndarray, rows: np.ndarray):
        self.pos, self.rows = pos, rows
        self.shape = (rows.size, *pos.shape[1:])
        self.size = int(np.prod(self.shape))

    def __getitem__(self, index):
        return self.pos[self.rows[index]]


def _sampled(pos: np.ndarray) -> "np.ndarray | _Rows":
    """``pos`` itself, or its rows of :func:`sample_frames` on trials longer than STATS_FRAMES."""
    rows = sample_frames(observed_mask(pos)) if pos.shape[0] > STATS_FRAMES else None
    return pos if rows is None else _Rows(pos, rows)


def _stats_of(sample: "np.ndarray | _Rows", **options):
    """:func:`distance_stats` of a frame sample (:func:`_sampled`)."""
    if isinstance(sample, _Rows):
        return distance_stats(sample.pos, rows=sample.rows, **options)
    return distance_stats(sample, **options)


def _trial_stats(trial: Trial, training=(), pairs=None):
    """Distance statistics of the trial; pairs it never shows together are taken from training.

    The trial's own statistics come first (its subject, its marker placement); training trials
    (matched by label) only fill the pairs with fewer than MIN_COMMON_FRAMES common frames, e.g.
    a marker missing throughout the trial.  ``pairs``: only these pairs (and the diagonal), or
    a function of the trial's frame sample (mm) returning them (None = all).
    Trials longer than :data:`STATS_FRAMES` frames are measured on :func:`sample_frames`' rows.
    """
    labels, pos = _positions_mm(trial)
    sample = _sampled(pos)
    if callable(pairs):  # pairs chosen from the sample (inference's candidates)
        pairs = pairs(sample)
    mean, std, count = _stats_of(sample, pairs=pairs, budget=pos.size // 8)
    lacking = count < MIN_COMMON_FRAMES
    if pairs is not None:
        lacking &= pairs | pairs.T | np.eye(len(labels), dtype=bool)
    if training and lacking.any():
        stacked = np.concatenate([_aligned(trial, t) for t in training], axis=0)
        t_mean, t_std, t_count = _stats_of(_sampled(stacked), pairs=pairs)
        fill = lacking & (t_count >= MIN_COMMON_FRAMES)
        mean = np.where(fill, t_mean, mean)
        std = np.where(fill, t_std, std)
        count = np.where(fill, t_count, count)
    return labels, mean, std, count


def infer_skeleton(trial: Trial, *, training=(), n_extra: int = 2) -> Skeleton:
    """A graph inferred from the data alone (any marker set).

    Minimum spanning tree on the standard deviation over frames of each inter-marker distance
    (observed samples only; markers on one rigid segment have a small one), plus, per marker, its
    ``n_extra`` most rigid neighbours.  Edge lengths are mean observed distances (mm).  Markers
    that are unlabelled or observed in fewer than 3 frames (of the trial or, for pairs the trial
    lacks, of the ``training`` trials) get no edge.
    """
    labels, mean, std, count = _trial_stats(trial, training, pairs=_candidates)
    ok = _eligible(labels, count)
    del count  # ((markers, markers) tables: freed as soon as read, a short trial's peak, issue 15)
    cost = _rigidity(mean, std, ok)
    n = len(labels)
    return _build(labels, "inferred", mean, std, np.zeros((n, n), dtype=bool), cost, ok, n_extra)


def _candidates(sample: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray | None:
    """:func:`candidate_pairs` of the trial's frame sample, united with ``extra``."""
    cand = candidate_pairs(sample)
    if cand is None or extra is None:
        return cand
    return cand | extra | extra.T


def preset_skeleton(trial: Trial, preset: str, *, training=(), n_extra: int = 2) -> Skeleton:
    """The graph of a named preset on this trial's markers.

    Preset edges between markers present (and observed) in the trial, weighted by their mean
    observed distance (mm).  Markers outside the preset get their ``n_extra`` most rigid
    neighbours, and the cheapest inferred links join whatever the preset leaves apart (a
    segment whose joint marker is absent), so the graph is connected where the data allow.
    """
    name = _ALIASES.get(preset.lower(), preset.lower())
    if name not in PRESETS:
        raise ValueError(f"unknown skeleton preset {preset!r} (known: {', '.join(PRESETS)}, inferred)")
    labels = list(trial.labels)
    keys = _label_keys(labels)
    column = {k: i for i, k in enumerate(keys) if k is not None}
    n = len(labels)
    group_pairs = np.zeros((n, n), dtype=bool)
    for group in PRESETS[name]:
        idx = [column[m] for m in group if m in column]
        for a in idx:
            for b in idx:
                group_pairs[a, b] = a != b
    wanted = set(_preset_labels(name))
    in_preset = np.array([k in wanted for k in keys], dtype=bool)
    # First the preset's own pairs only: when every usable marker is in the preset and its
    # edges join them all, the spanning forest and the extra links add nothing, and the
    # statistics of all other pairs (most of the cost on long trials) are never needed.
    _, mean, std, count = _trial_stats(trial, training, pairs=group_pairs)
    ok = _eligible(labels, count)
    fixed = group_pairs & ok[:, None] & ok[None, :]
    if not (ok & ~in_preset).any() and _joins_all(fixed & np.isfinite(mean), ok):
        return _build(labels, name, mean, std, fixed, np.full((n, n), np.inf), ok & ~in_preset, n_extra)
    labels, mean, std, count = _trial_stats(trial, training, pairs=lambda sample: _candidates(sample, group_pairs))
    ok = _eligible(labels, count)
    fixed = group_pairs & ok[:, None] & ok[None, :]
    cost = _rigidity(mean, std, ok)
    return _build(labels, name, mean, std, fixed, cost, ok & ~in_preset, n_extra)


def _joins_all(edges: np.ndarray, nodes: np.ndarray) -> bool:
    """True when the graph ``edges`` (bool, n x n) connects every marker of ``nodes``."""
    if nodes.sum() <= 1:
        return True
    _, comp = connected_components(csr_matrix(edges | edges.T), directed=False)
    return np.unique(comp[nodes]).size == 1


def skeleton_for(trial: Trial, preset: str | None = None, *, training=()) -> Skeleton:
    """The marker graph LWPCA uses for a trial.

    Parameters
    ----------
    trial : Trial
        Any unit (converted to mm); gaps and markers missing throughout are fine.
    preset : str, optional
        ``"cmu41"`` (alias ``"cmu"``, ``"hdm05"``), ``"plugin-gait"`` (``"pig"``), or
        ``"inferred"`` to force inference.  None (default): the preset matched by labels
        (:func:`match_preset`), else inference.
    training : sequence of Trial, optional
        Other trials of the marker set (matched by label).  Used only for marker pairs the
        trial never shows together, so that a marker missing throughout the trial still gets
        its edges (and finite path lengths) when training data have it.
    """
    if preset is not None:
        key = preset.lower()
        if key not in _ALIASES and key not in PRESETS:
            raise ValueError(f"unknown skeleton preset {preset!r} (known: {', '.join(PRESETS)}, inferred)")
        name = _ALIASES.get(key, key)
    else:
        name = None
    if name is None:
        name = match_preset(trial.labels) or "inferred"
    if name == "inferred":
        return infer_skeleton(trial, training=training)
    return preset_skeleton(trial, name, training=training)
