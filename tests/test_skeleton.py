"""Skeleton graphs: presets by label, inference from data, shortest paths, the CLI."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from conftest import shared_file
from scipy.spatial.transform import Rotation

import markerfill
from markerfill.cli import Environment, program
from markerfill.skeleton import (
    DISCONNECTED_MM,
    PRESETS,
    Skeleton,
    distance_stats,
    match_preset,
    skeleton_for,
)
from markerfill.synthetic import make_trial
from markerfill.trial import Trial, strip_prefix


def edge_names(skel: Skeleton) -> set[frozenset]:
    """Edges as unordered pairs of labels without prefix (column order does not matter)."""
    return {frozenset((strip_prefix(skel.labels[i]), strip_prefix(skel.labels[j]))) for i, j, _ in skel.edges}


def check_metric(d: np.ndarray) -> None:
    """Symmetric, zero diagonal, positive off it, triangle inequality (all triples, vectorised)."""
    assert np.all(np.isfinite(d))
    np.testing.assert_array_equal(d, d.T)
    np.testing.assert_array_equal(np.diag(d), 0.0)
    off = ~np.eye(len(d), dtype=bool)
    assert np.all(d[off] > 0)
    via = d[:, :, None] + d[None, :, :]  # via[i, j, k] = d(i, j) + d(j, k)
    assert np.all(d[:, None, :] <= via + 1e-9 * (1 + d.max()))


def rigid_segments_trial(n_frames=300, seed=0, gaps=False) -> tuple[Trial, list[list[int]]]:
    """A chain of 4 rigid segments (3-4 markers each) turning at joints, generic labels.

    Segment s hangs from a joint on segment s-1 and turns independently, so distances inside a
    segment are constant (+ 0.5 mm noise) and distances across segments vary by tens of mm.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / 100.0
    sizes = [4, 3, 4, 3]
    positions, segments, column = [], [], 0
    origin = np.zeros((n_frames, 3)) + [0.0, 0.0, 1000.0]
    for s, size in enumerate(sizes):
        freq = rng.uniform(0.3, 1.0, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        rotvec = 0.8 * np.sin(2 * np.pi * freq * t[:, None] + phase)
        rot = Rotation.from_rotvec(rotvec).as_matrix()  # (F, 3, 3)
        local = rng.uniform(-60, 60, (size, 3)) + [0.0, 0.0, -150.0]
        positions.append(origin[:, None, :] + np.einsum("fij,mj->fmi", rot, local))
        segments.append(list(range(column, column + size)))
        column += size
        origin = origin + np.einsum("fij,j->fi", rot, [0.0, 0.0, -300.0])  # next joint
    pos = np.concatenate(positions, axis=1) + rng.normal(0, 0.5, (n_frames, column, 3))
    if gaps:
        pos[40:90, 1] = np.nan
        pos[100:160, 5] = np.nan
        pos[150:170, 9] = np.nan
    labels = [f"S{s}M{k}" for s, size in enumerate(sizes) for k in range(size)]
    return Trial(pos, labels, rate=100.0), segments


def induced_connected(skel: Skeleton, members: list[int]) -> bool:
    """True when the edges among ``members`` alone connect them."""
    members = set(members)
    reached, todo = set(), [min(members)]
    while todo:
        m = todo.pop()
        if m in reached:
            continue
        reached.add(m)
        todo += [b if a == m else a for a, b, _ in skel.edges if m in (a, b) and {a, b} <= members]
    return reached == members


# -- presets ---------------------------------------------------------------------------------


def test_cmu_preset_on_synthetic_body():
    trial = make_trial(n_frames=200, seed=1)
    skel = skeleton_for(trial)
    assert skel.name == "cmu41"
    assert skel.unconnected == []
    assert not any(skel.inferred)  # every marker is in the preset: nothing inferred
    check_metric(skel.distances())


@pytest.mark.parametrize("order", ["135_02", "85_02"])
def test_cmu_files_match_preset_whatever_the_column_order(order):
    trial = markerfill.load(shared_file(f"cmu/{order}.c3d"))
    skel = skeleton_for(trial)
    assert skel.name == "cmu41"
    assert skel.unconnected == []
    # the same anatomical edges as on the synthetic body with the canonical order
    assert edge_names(skel) == edge_names(skeleton_for(make_trial(n_frames=50)))


def test_cmu_edge_length_is_mean_observed_distance():
    trial = markerfill.load(shared_file("cmu/85_02.c3d"))
    skel = skeleton_for(trial)
    a, b = trial.index("LFHD"), trial.index("RFHD")
    length = {(i, j): w for i, j, w in skel.edges}[tuple(sorted((a, b)))]
    pos = trial.in_mm().positions
    expected = np.linalg.norm(pos[:, a] - pos[:, b], axis=1).mean()
    assert length == pytest.approx(expected, rel=1e-9)


def test_hdm05_prefix_and_unlabelled_points():
    trial = markerfill.load(shared_file("hdm05/HDM_mm_01-02_03_120.c3d"))
    skel = skeleton_for(trial)
    assert skel.name == "cmu41"
    assert sorted(skel.unconnected) == ["*0", "*1", "*2"]
    unl = [i for i, x in enumerate(trial.labels) if x.startswith("*")]
    assert not any(i in unl or j in unl for i, j, _ in skel.edges)
    assert edge_names(skel) == edge_names(skeleton_for(make_trial(n_frames=50)))
    d = skel.distances()
    assert np.all(d[unl][:, [k for k in range(len(d)) if k not in unl]] >= DISCONNECTED_MM)


def test_plugin_gait_preset_in_metres():
    trial = markerfill.load(shared_file("pig/tennis_serve.c3d"))
    assert trial.unit == "m"
    skel = skeleton_for(trial)
    assert skel.name == "plugin-gait"
    assert skel.unconnected == []
    assert not any(skel.inferred)
    lengths = {frozenset((strip_prefix(skel.labels[i]), strip_prefix(skel.labels[j]))): w
               for i, j, w in skel.edges}
    assert 100 < lengths[frozenset(("LFHD", "RFHD"))] < 250  # mm, not m
    d = skel.distances()
    check_metric(d)
    assert d[trial.index("LFHD"), trial.index("LTOE")] > d[trial.index("LFHD"), trial.index("RFHD")]


def test_shortest_paths_on_real_cmu_trial():
    trial = markerfill.load(shared_file("cmu/135_02.c3d"))
    d = skeleton_for(trial).distances()
    check_metric(d)
    head, toe, rhead = trial.index("LFHD"), trial.index("LTOE"), trial.index("RFHD")
    assert d[head, toe] > d[head, rhead]
    assert d[head, toe] > 1000  # along the body: head to toe is well over a metre


def test_match_preset_scores():
    assert match_preset(make_trial(n_frames=5).labels) == "cmu41"
    assert match_preset([f"x:{m}" for m in PRESETS["plugin-gait"][0]] + ["A", "B"]) is None
    assert match_preset(["A", "B", "C"]) is None


def test_missing_preset_marker_and_extra_marker():
    """Drop LELB (the elbow joins upper arm and forearm) and add a marker riding on the head."""
    trial = make_trial(n_frames=200, seed=2)
    keep = [i for i, x in enumerate(trial.labels) if x != "LELB"]
    pos = trial.positions[:, keep]
    head = trial.positions[:, trial.indices(["LFHD", "RFHD", "LBHD"])]
    rider = 0.6 * head[:, 0] + 0.3 * head[:, 1] + 0.1 * head[:, 2]  # moves rigidly with the head
    pos = np.concatenate([pos, rider[:, None]], axis=1)
    labels = [trial.labels[i] for i in keep] + ["HEADX"]
    skel = skeleton_for(Trial(pos, labels, rate=trial.rate))
    assert skel.name == "cmu41"
    assert skel.unconnected == []
    assert len(set(skel.components())) == 1  # the arm is joined again through inferred links
    x = labels.index("HEADX")
    nb = {labels[m] for m in skel.neighbours(x)}
    assert "LFHD" in nb and nb <= {"LFHD", "RFHD", "LBHD", "RBHD"}
    check_metric(skel.distances())


def test_unknown_preset_is_an_error():
    with pytest.raises(ValueError, match="unknown skeleton preset"):
        skeleton_for(make_trial(n_frames=10), preset="nope")


def test_forced_inference_on_preset_labels():
    skel = skeleton_for(make_trial(n_frames=300, seed=3), preset="inferred")
    assert skel.name == "inferred"
    assert all(skel.inferred)
    check_metric(skel.distances())


# -- inference -------------------------------------------------------------------------------


@pytest.mark.parametrize("gaps", [False, True])
def test_inference_recovers_rigid_segments(gaps):
    trial, segments = rigid_segments_trial(gaps=gaps)
    skel = skeleton_for(trial)
    assert skel.name == "inferred"
    assert len(set(skel.components())) == 1
    for seg in segments:
        assert induced_connected(skel, seg), seg
    # the spanning tree uses exactly len(segments) - 1 links between segments
    seg_of = {m: s for s, seg in enumerate(segments) for m in seg}
    spread = np.array(skel.spread)
    inside = np.array([seg_of[i] == seg_of[j] for i, j, _ in skel.edges])
    assert spread[inside].max() < spread[~inside].min()
    check_metric(skel.distances())


def test_marker_missing_throughout_is_attached_nowhere():
    trial, _ = rigid_segments_trial(gaps=True)
    trial.positions[:, 6] = np.nan
    skel = skeleton_for(trial)
    assert skel.unconnected == [trial.labels[6]]
    d = skel.distances()
    others = np.delete(np.arange(trial.n_markers), 6)
    assert np.all(d[6, others] >= DISCONNECTED_MM) and d[6, 6] == 0
    check_metric(np.delete(np.delete(d, 6, 0), 6, 1))


def test_training_trials_give_edges_to_a_marker_missing_throughout():
    trial = make_trial(n_frames=200, seed=5)
    knee = trial.index("LKNE")
    trial.positions[:, knee] = np.nan
    alone = skeleton_for(trial)
    assert alone.unconnected == ["LKNE"]
    donor = make_trial(n_frames=150, seed=6)
    order = list(reversed(range(donor.n_markers)))  # other column order, prefixed labels
    donor = Trial(donor.positions[:, order], [f"x:{donor.labels[i]}" for i in order], rate=donor.rate)
    helped = skeleton_for(trial, training=[donor])
    assert helped.unconnected == []
    assert len(set(helped.components())) == 1
    thigh = trial.index("LTHI")
    length = {(i, j): w for i, j, w in helped.edges}[tuple(sorted((knee, thigh)))]
    d = np.linalg.norm(donor.positions[:, donor.index("LKNE")] - donor.positions[:, donor.index("LTHI")], axis=1)
    assert length == pytest.approx(d.mean(), rel=1e-9)
    # pairs the trial has keep the trial's own lengths
    own = {(i, j): w for i, j, w in alone.edges}
    assert all(own[(i, j)] == w for i, j, w in helped.edges if (i, j) in own)


@pytest.mark.parametrize("n_frames, n_markers", [(0, 3), (10, 1), (10, 2)])
def test_tiny_trials(n_frames, n_markers):
    pos = np.random.default_rng(0).uniform(0, 100, (n_frames, n_markers, 3))
    skel = skeleton_for(Trial(pos, [f"A{i}" for i in range(n_markers)], rate=100.0))
    assert len(skel.edges) == (1 if n_frames and n_markers == 2 else 0)
    d = skel.distances()
    assert d.shape == (n_markers, n_markers) and np.all(np.diag(d) == 0)


def test_distance_stats_with_gaps_matches_direct_computation():
    trial, _ = rigid_segments_trial(n_frames=120, gaps=True)
    mean, std, count = distance_stats(trial.positions, chunk=7)
    a, b = 1, 5  # both have gaps
    d = np.linalg.norm(trial.positions[:, a] - trial.positions[:, b], axis=1)
    d = d[np.isfinite(d)]
    assert count[a, b] == d.size
    assert mean[a, b] == pytest.approx(d.mean(), rel=1e-12)
    assert std[a, b] == pytest.approx(d.std(), rel=1e-6)
    np.testing.assert_array_equal(mean, mean.T)


# -- command line ----------------------------------------------------------------------------


def test_cli_prints_json(tmp_path):
    trial, _ = rigid_segments_trial(n_frames=100)
    path = tmp_path / "rigid.npz"
    markerfill.save(trial, path)
    out, err = io.StringIO(), io.StringIO()
    assert program(["skeleton", str(path), "--json"], Environment(out, err)) == 0
    info = json.loads(out.getvalue())
    assert info["name"] == "inferred" and info["components"] == 1
    assert all(e["length_mm"] > 0 for e in info["edges"])
    out = io.StringIO()
    assert program(["skeleton", str(path)], Environment(out, err)) == 0
    assert out.getvalue().startswith("skeleton inferred:") and " mm" in out.getvalue()
    assert program(["skeleton", str(path), "--preset", "bogus"], Environment(io.StringIO(), err)) == 3


def test_distance_stats_on_a_subset_of_pairs_is_bit_identical_to_all_pairs():
    trial = make_trial(n_frames=300, seed=8)
    pos = trial.positions.copy()
    pos[::3, 4] = np.nan  # gaps change the counts per pair
    rng = np.random.default_rng(8)
    subset = np.triu(rng.random((trial.n_markers, trial.n_markers)) < 0.2, 1)
    full = distance_stats(pos)
    part = distance_stats(pos, pairs=subset)
    both = subset | subset.T
    for f, q in zip(full, part):
        np.testing.assert_array_equal(q[both], f[both])
        np.testing.assert_array_equal(np.diag(q), np.diag(f))
    assert (part[2][~both & ~np.eye(trial.n_markers, dtype=bool)] == 0).all()


def test_distance_stats_mean_is_the_sequential_sum_of_each_pair_bit_for_bit_at_any_block_size():
    # the sums run frame by frame per pair whatever the blocks (or the gathers that read them):
    # the mean is exactly a per-pair sum in frame order, (dx² + dy²) + dz² under the root
    trial = make_trial(n_frames=97, seed=21)
    pos = trial.positions.copy()
    pos[::4, 2] = np.nan
    pos[10:30, 7, 1] = np.nan
    n = pos.shape[1]
    seen = ~np.isnan(pos).any(axis=2)
    p = np.where(seen[..., None], pos, 0.0)
    diff = p[:, :, None, :] - p[:, None, :, :]
    d = np.sqrt((diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]) + diff[..., 2] * diff[..., 2])
    both = seen[:, :, None] & seen[:, None, :]
    total = np.cumsum(np.where(both, d, 0.0), axis=0)[-1]  # sequential, in frame order
    count = both.sum(axis=0)
    i, j = np.triu_indices(n, 1)
    ok = count[i, j] >= 3
    for chunk in (1, 5, 97):
        mean, _, cnt = distance_stats(pos, chunk=chunk)
        np.testing.assert_array_equal(cnt[i, j], count[i, j])
        np.testing.assert_array_equal(mean[i, j][ok], (total / np.maximum(count, 1))[i, j][ok])


def test_preset_skeleton_lengths_are_the_mean_distances_over_all_frames():
    # the preset path computes only its own pairs when they join every marker: the lengths
    # must be exactly those of the all-pairs statistics
    trial = make_trial(n_frames=250, seed=9)
    skel = skeleton_for(trial)
    assert skel.name == "cmu41"
    mean, _, _ = distance_stats(trial.positions)
    assert all(w == mean[i, j] for i, j, w in skel.edges)
    assert len(set(skel.components())) == 1
