"""The synthetic body model, gap punching and low-rank trials."""

import numpy as np
import pytest

from markerfill import find_gaps
from markerfill.synthetic import CMU_LABELS, _MARKERS, low_rank_trial, make_trial, punch_gaps

EXPECTED = (
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LSHO LUPA LELB LFRM LWRA LWRB LFIN RSHO RUPA "
    "RELB RFRM RWRA RWRB RFIN LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE LTOE LMT5 RTHI RKNE "
    "RSHN RANK RHEE RTOE RMT5"
).split()


def test_labels_are_the_cmu_set():
    trial = make_trial(n_frames=10)
    assert trial.labels == EXPECTED == list(CMU_LABELS)
    assert len(set(trial.labels)) == 41


def test_shape_units_and_no_gaps():
    trial = make_trial(n_frames=240, rate=100.0)
    assert trial.positions.shape == (240, 41, 3)
    assert trial.unit == "mm" and trial.rate == 100.0
    assert np.isfinite(trial.positions).all()
    assert len(find_gaps(trial)) == 0


def test_human_sized():
    p = make_trial(n_frames=1200, seed=4).positions
    height = p[..., 2]
    assert height.min() > -50 and 1500 < height.max() < 1900  # feet on the floor, head ~1.7 m
    head = p[:, [EXPECTED.index(x) for x in ("LFHD", "RFHD", "LBHD", "RBHD")], 2]
    assert (head > 1400).all()
    span = np.linalg.norm(p[:, EXPECTED.index("LSHO")] - p[:, EXPECTED.index("RSHO")], axis=1)
    assert np.all((300 < span) & (span < 500))


def test_markers_on_one_segment_keep_their_distances():
    p = make_trial(n_frames=600, seed=2).positions
    by_segment = {}
    for label, (segment, _) in _MARKERS.items():
        by_segment.setdefault(segment, []).append(EXPECTED.index(label))
    for segment, cols in by_segment.items():
        for a in cols:
            for b in cols:
                d = np.linalg.norm(p[:, a] - p[:, b], axis=1)
                assert np.ptp(d) < 1e-9, (segment, a, b)
    # across a joint the distance changes
    d = np.linalg.norm(p[:, EXPECTED.index("LTHI")] - p[:, EXPECTED.index("LANK")], axis=1)
    assert np.ptp(d) > 5


def test_motion_is_smooth_and_moves():
    trial = make_trial(n_frames=600, rate=120.0, seed=1)
    v = np.diff(trial.positions, axis=0) * trial.rate  # mm/s
    speed = np.linalg.norm(v, axis=2)
    assert speed.max() < 8000  # below 8 m/s anywhere
    acc = np.linalg.norm(np.diff(v, axis=0), axis=2) * trial.rate
    assert acc.max() < 1e5  # mm/s^2: no jumps
    root = trial.positions[:, EXPECTED.index("LFWT")]
    assert np.linalg.norm(root[-1] - root[0]) > 1000  # walks several metres in 5 s


def test_deterministic_and_seed_dependent():
    a, b, c = make_trial(seed=7), make_trial(seed=7), make_trial(seed=8)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.residuals, b.residuals)
    assert not np.allclose(a.positions, c.positions)


def test_noise():
    clean, noisy = make_trial(seed=3), make_trial(seed=3, noise_mm=2.0)
    diff = noisy.positions - clean.positions
    assert 1.8 < diff.std() < 2.2
    with pytest.raises(ValueError):
        make_trial(noise_mm=-1)


def test_punch_gaps_mask_and_separation():
    trial = make_trial(n_frames=300, seed=0)
    gappy, mask = punch_gaps(trial, 12, 5, 40, rng=np.random.default_rng(5))
    assert mask.shape == (300, 41)
    assert np.array_equal(gappy.missing, mask)
    assert np.array_equal(gappy.positions[~mask], trial.positions[~mask])
    assert np.isnan(gappy.residuals[mask]).all()
    gaps = find_gaps(gappy)
    assert len(gaps) == 12  # no two gaps overlap or touch on one marker
    assert all(5 <= g.length <= 40 for g in gaps)
    assert all(not g.touches_edge(300) for g in gaps)  # margin=1 by default
    assert not np.isnan(trial.positions).any()  # the input is untouched


def test_punch_gaps_deterministic_markers_and_edges():
    trial = make_trial(n_frames=200)
    _, m1 = punch_gaps(trial, 5, 3, 20, rng=11)
    _, m2 = punch_gaps(trial, 5, 3, 20, seed=11)
    assert np.array_equal(m1, m2)
    _, m3 = punch_gaps(trial, 6, 3, 20, rng=11, markers=["LKNE", "RKNE"])
    cols = set(np.flatnonzero(m3.any(axis=0)))
    assert cols <= {trial.index("LKNE"), trial.index("RKNE")}
    _, m4 = punch_gaps(trial, 40, 150, 199, rng=1, margin=0)
    assert m4[0].any() or m4[-1].any()


def test_punch_gaps_respects_existing_gaps_and_refuses_impossible():
    trial = make_trial(n_frames=100)
    once, m1 = punch_gaps(trial, 30, 5, 10, rng=2)
    twice, m2 = punch_gaps(once, 30, 5, 10, rng=3)
    assert not (m1 & m2).any()
    assert len(find_gaps(twice)) == 60
    with pytest.raises(ValueError):
        punch_gaps(trial, 1, 200, 300, rng=0)
    with pytest.raises(ValueError):
        punch_gaps(trial, 500, 40, 45, rng=0, markers=["C7"])


@pytest.mark.parametrize("rank", [1, 3, 6])
def test_low_rank_trial_has_that_rank(rank):
    trial = low_rank_trial(n_frames=200, n_markers=15, rank=rank, seed=rank)
    x = trial.positions.reshape(200, -1)
    s = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    assert s[rank - 1] > 1e-3 * s[0]  # exactly rank components, none negligible
    assert np.all(s[rank:] < 1e-9 * s[0])
    assert trial.labels[0] == "M01" and trial.unit == "mm"
    assert np.array_equal(trial.positions, low_rank_trial(200, 15, rank, rank).positions)
