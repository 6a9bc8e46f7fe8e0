"""Per-frame body-fixed frames: weighted Kabsch, mean shape, interpolation, trunk choice."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file
from scipy.spatial.transform import Rotation

import markerfill
from markerfill.bodyframe import (
    BodyFrames,
    _cross,
    body_frames_for,
    fit_body_frames,
    kabsch,
    plane_rotations,
    rotations_onto,
    trunk_markers,
    vertical_axis,
)
from markerfill.skeleton import TRUNK
from markerfill.synthetic import make_trial
from markerfill.trial import Trial


def rigid_body(n_frames=200, n_markers=6, seed=0):
    """A rigid marker cloud (mm) moved by known random rotations and translations.

    Returns positions (F, M, 3), the shape (M, 3), rotations (F, 3, 3), translations (F, 3),
    with positions[f] = shape @ R_f.T + t_f.
    """
    rng = np.random.default_rng(seed)
    shape = rng.uniform(-150, 150, (n_markers, 3))
    rot = Rotation.random(n_frames, random_state=seed).as_matrix()
    trans = rng.uniform(-2000, 2000, (n_frames, 3))
    pos = np.einsum("fij,mj->fmi", rot, shape) + trans[:, None, :]
    return pos, shape, rot, trans


def spinning_body(n_frames=100, seed=1):
    """A rigid cloud turning at a constant rate about a fixed axis and moving at constant velocity:
    slerp and linear interpolation between any two frames reproduce it exactly (the shape is
    centred, so the body origin ``trans`` is linear in time)."""
    rng = np.random.default_rng(seed)
    shape = rng.uniform(-150, 150, (5, 3))
    shape -= shape.mean(axis=0)  # body origin at the centroid, so it moves in a straight line
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rot = Rotation.from_rotvec(np.outer(0.03 * np.arange(n_frames), axis)).as_matrix()
    trans = np.outer(np.arange(n_frames), [3.0, -1.0, 0.5]) + [100.0, 200.0, 900.0]
    pos = np.einsum("fij,mj->fmi", rot, shape) + trans[:, None, :]
    return pos, shape, rot, trans


def assert_rotations(r):
    np.testing.assert_allclose(np.matmul(r, r.transpose(0, 2, 1)), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_recovers_known_rotation_with_given_reference():
    pos, shape, rot, trans = rigid_body()
    frames = fit_body_frames(pos, reference=shape)
    assert frames.fitted.all()
    np.testing.assert_allclose(frames.rotations, rot, atol=1e-10)
    centre = shape.mean(axis=0)  # the reference is centred on its (equally weighted) centroid
    np.testing.assert_allclose(frames.reference, shape - centre, atol=1e-10)
    np.testing.assert_allclose(frames.translations, trans + rot @ centre, atol=1e-8)
    np.testing.assert_allclose(frames.rms, 0.0, atol=1e-8)
    assert_rotations(frames.rotations)


def test_default_reference_recovers_relative_rotations_and_shape():
    pos, shape, rot, _ = rigid_body(seed=3)
    frames = fit_body_frames(pos)
    local = frames.to_local(pos)
    # the body coordinates are the same rigid shape in every frame
    np.testing.assert_allclose(local, np.broadcast_to(local[0], local.shape), atol=1e-8)
    d_true = np.linalg.norm(shape[:, None] - shape[None], axis=2)
    d_ref = np.linalg.norm(frames.reference[:, None] - frames.reference[None], axis=2)
    np.testing.assert_allclose(d_ref, d_true, atol=1e-8)
    # rotations are right up to one constant rotation (the reference's orientation)
    relative = np.matmul(frames.rotations, frames.rotations[0].T)
    np.testing.assert_allclose(relative, np.matmul(rot, rot[0].T), atol=1e-9)


def test_round_trip_is_exact_and_keeps_nan():
    pos, _, _, _ = rigid_body(n_frames=150, seed=5)
    rng = np.random.default_rng(5)
    frames = fit_body_frames(pos + rng.normal(0, 2.0, pos.shape))  # noisy fit: any transform will do
    others = rng.uniform(-3000, 3000, (150, 10, 3))
    others[rng.random((150, 10)) < 0.2] = np.nan
    local = frames.to_local(others)
    back = frames.to_global(local)
    np.testing.assert_array_equal(np.isnan(local), np.isnan(others))
    np.testing.assert_allclose(back, others, atol=1e-9, rtol=0)
    assert np.nanmax(np.abs(back - others)) < 1e-9
    # single points (frames, 3) and flat extra axes work too
    np.testing.assert_allclose(frames.to_global(frames.to_local(others[:, 0])), others[:, 0], atol=1e-9)


def test_missing_markers_still_fit_exactly():
    pos, shape, rot, _ = rigid_body(n_frames=120, n_markers=7, seed=7)
    rng = np.random.default_rng(7)
    gappy = pos.copy()
    rank = np.argsort(rng.random((120, 7)), axis=1)  # a random order of markers per frame
    gappy[rank < rng.integers(0, 5, (120, 1))] = np.nan  # 0-4 of the 7 markers missing per frame
    frames = fit_body_frames(gappy, reference=shape)
    assert frames.fitted.all()
    np.testing.assert_allclose(frames.rotations, rot, atol=1e-9)
    # default reference from gappy data: every marker still gets its place in the shape
    frames = fit_body_frames(gappy)
    assert not np.isnan(frames.reference).any()
    local = frames.to_local(pos)
    np.testing.assert_allclose(local, np.broadcast_to(frames.reference, local.shape), atol=1e-7)


def test_frames_with_too_few_markers_are_interpolated():
    pos, shape, rot, trans = spinning_body()
    gappy = pos.copy()
    gappy[:3] = np.nan  # start of the trial: nothing seen
    gappy[40:50, 2:] = np.nan  # two markers left
    gappy[70:72, [0, 1, 2]] = np.nan  # ... two again (markers 3 and 4)
    gappy[80, :] = pos[80]
    gappy[80, 3:] = np.nan  # three markers left, fine
    frames = fit_body_frames(gappy, reference=shape)
    expect = np.ones(100, dtype=bool)
    expect[:3] = expect[40:50] = expect[70:72] = False
    np.testing.assert_array_equal(frames.fitted, expect)
    np.testing.assert_array_equal(frames.interpolated, ~expect)
    assert np.isnan(frames.rms[~expect]).all() and (frames.n_used[~expect] == 0).all()
    assert_rotations(frames.rotations)
    # uniform rotation and linear translation: slerp/linear interpolation are exact inside ...
    inside = np.r_[40:50, 70:72]
    np.testing.assert_allclose(frames.rotations[inside], rot[inside], atol=1e-9)
    np.testing.assert_allclose(frames.translations[inside], trans[inside], atol=1e-7)
    # ... and the first fitted frame is held before it
    np.testing.assert_allclose(frames.rotations[:3], np.broadcast_to(rot[3], (3, 3, 3)), atol=1e-9)


def test_collinear_markers_are_not_a_fit():
    line = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [250.0, 0.0, 0.0]])
    rot = Rotation.from_rotvec(np.outer(0.02 * np.arange(30), [0, 0, 1.0])).as_matrix()
    pts = np.einsum("fij,mj->fmi", rot, line)
    _, _, ok, rms = kabsch(pts, line, np.ones((30, 3)))
    assert not ok.any() and np.isnan(rms).all()  # rotation about the line is undetermined
    with pytest.raises(ValueError, match="non-collinear"):
        fit_body_frames(pts, reference=line)


def test_weights_exclude_a_loose_marker():
    pos, shape, rot, _ = rigid_body(n_frames=80, n_markers=5, seed=11)
    rng = np.random.default_rng(11)
    loose = pos[:, :1] + rng.normal(0, 80.0, (80, 1, 3))  # not on the body
    data = np.concatenate([pos, loose], axis=1)
    ref = np.concatenate([shape, shape[:1]])
    w = np.array([1, 1, 1, 1, 1, 0.0])
    frames = fit_body_frames(data, reference=ref, weights=w)
    np.testing.assert_allclose(frames.rotations, rot, atol=1e-9)
    unweighted = fit_body_frames(data, reference=ref)
    assert np.abs(unweighted.rotations - rot).max() > 1e-3
    with pytest.raises(ValueError, match="weights"):
        fit_body_frames(data, weights=np.ones(3))


def test_mirrored_data_still_gives_proper_rotations():
    pos, shape, _, _ = rigid_body(n_frames=40, seed=13)
    frames = fit_body_frames(pos * [1.0, 1.0, -1.0], reference=shape)  # best fit wants a reflection
    assert_rotations(frames.rotations)


def test_local_coordinates_ignore_global_motion():
    """Turning and moving the whole body per frame leaves its body coordinates unchanged."""
    trial = make_trial(n_frames=150, seed=4)
    pos = trial.positions
    trunk = trunk_markers(trial)
    base = fit_body_frames(pos[:, trunk])
    spin = Rotation.random(150, random_state=2).as_matrix()
    moved = np.einsum("fij,fmj->fmi", spin, pos) + np.random.default_rng(2).uniform(-1e3, 1e3, (150, 1, 3))
    frames = fit_body_frames(moved[:, trunk], reference=base.reference)
    np.testing.assert_allclose(frames.to_local(moved), base.to_local(pos), atol=1e-6)


def test_select_matches_a_window():
    pos, _, _, _ = rigid_body(n_frames=60)
    frames = fit_body_frames(pos)
    part = frames.select(10, 30)
    assert isinstance(part, BodyFrames) and part.n_frames == 20
    np.testing.assert_array_equal(part.to_local(pos[10:30]), frames.to_local(pos)[10:30])
    with pytest.raises(ValueError, match="shape"):
        frames.to_local(pos[:10])


def test_upright_frames_turn_only_about_the_vertical():
    rng = np.random.default_rng(21)
    shape = rng.uniform(-150, 150, (5, 3))
    yaw = rng.uniform(-np.pi, np.pi, 80)
    tilt = Rotation.from_rotvec(np.outer(rng.normal(0, 0.1, 80), [1.0, 0, 0]))  # some lean too
    turn = Rotation.from_euler("z", yaw[:, None])
    pos = np.einsum("fij,mj->fmi", (turn * tilt).as_matrix(), shape) + rng.uniform(-1e3, 1e3, (80, 1, 3))
    frames = fit_body_frames(pos, reference=shape, upright="z")
    assert frames.axis == 2 and frames.fitted.all()
    assert_rotations(frames.rotations)
    np.testing.assert_allclose(frames.rotations[:, 2], np.broadcast_to([0, 0, 1.0], (80, 3)), atol=1e-12)
    # pure turns about z are recovered exactly ...
    exact = fit_body_frames(np.einsum("fij,mj->fmi", turn.as_matrix(), shape), reference=shape, upright=2)
    np.testing.assert_allclose(exact.rotations, turn.as_matrix(), atol=1e-10)
    # ... and with the lean, the heading still matches within the lean's effect
    heading = np.arctan2(frames.rotations[:, 1, 0], frames.rotations[:, 0, 0])
    assert np.abs(np.angle(np.exp(1j * (heading - yaw)))).max() < 0.2
    local = frames.to_local(pos)
    np.testing.assert_allclose(frames.to_global(local), pos, atol=1e-9, rtol=0)
    with pytest.raises(ValueError, match="upright"):
        fit_body_frames(pos, upright="w")


def test_vertical_axis_of_a_standing_body():
    trial = make_trial(n_frames=50)  # z up
    assert vertical_axis(trial.positions) == 2
    frames = body_frames_for(trial, upright="auto")
    assert frames.axis == 2
    np.testing.assert_allclose(frames.rotations[:, 2, 2], 1.0, atol=1e-12)


def test_anatomical_axes_forward_left_up():
    trial = make_trial(n_frames=120, seed=8)
    frames = body_frames_for(trial)
    assert frames.orientation == "anatomical"
    names = [trial.labels[i] for i in trunk_markers(trial)]
    ref = dict(zip(names, frames.reference))
    assert ref["CLAV"][0] > ref["C7"][0] and ref["STRN"][0] > ref["T10"][0]  # x forward
    assert ref["LFWT"][1] > ref["RFWT"][1] and ref["LBWT"][1] > ref["RBWT"][1]  # y left
    assert ref["C7"][2] > ref["LFWT"][2] + 300  # z up
    assert_rotations(frames.rotations)


@pytest.mark.parametrize("upright", [None, "auto"])
def test_anatomical_body_coordinates_do_not_depend_on_the_room(upright):
    """A trial captured in a turned and shifted room gives the same body coordinates."""
    trial = make_trial(n_frames=120, seed=9)
    turn = Rotation.from_euler("z", 2.0).as_matrix()  # about the vertical, so upright frames agree too
    moved = Trial(trial.positions @ turn.T + [500.0, -2000.0, 30.0], trial.labels, rate=trial.rate)
    a = body_frames_for(trial, upright=upright)
    b = body_frames_for(moved, upright=upright)
    np.testing.assert_allclose(b.to_local(moved.positions), a.to_local(trial.positions), atol=1e-6)
    # oriented like a frame of the data instead, they differ by the room's turn
    a = body_frames_for(trial, anatomical=False, upright=upright)
    b = body_frames_for(moved, anatomical=False, upright=upright)
    assert a.orientation == "data"
    assert np.abs(b.to_local(moved.positions) - a.to_local(trial.positions)).max() > 10.0


# -- trunk markers ---------------------------------------------------------------------------


def test_trunk_markers_from_preset_labels():
    trial = make_trial(n_frames=20)
    got = trunk_markers(trial)
    assert sorted(trial.labels[i] for i in got) == sorted(TRUNK["cmu41"])
    assert trunk_markers(list(trial.labels)) == got  # labels alone suffice for a preset
    prefixed = [f"meinard:{x}" for x in reversed(trial.labels)]
    assert sorted(prefixed[i][8:] for i in trunk_markers(prefixed)) == sorted(TRUNK["cmu41"])
    with pytest.raises(ValueError, match="no preset"):
        trunk_markers(["A", "B", "C", "D"])


def test_trunk_markers_inferred_from_data():
    trial = make_trial(n_frames=300, seed=0, noise_mm=1.0)
    anonymous = Trial(trial.positions, [f"M{i}" for i in range(trial.n_markers)], rate=trial.rate)
    got = [trial.labels[i] for i in trunk_markers(anonymous)]
    assert len(got) >= 3
    assert set(got) <= set(TRUNK["cmu41"]) | {"LSHO", "RSHO"}  # pelvis/thorax, not head or limbs


def test_body_frames_on_real_trial_in_metres():
    trial = markerfill.load(shared_file("pig/tennis_serve.c3d"))
    frames = body_frames_for(trial)
    assert frames.fitted.all()
    pos = trial.in_mm().positions
    np.testing.assert_allclose(frames.to_global(frames.to_local(pos)), pos, atol=1e-9, rtol=0)
    assert np.nanmedian(frames.rms) < 30.0  # mm: thorax and pelvis move together roughly rigidly
    assert_rotations(frames.rotations)


def test_body_frames_on_real_trial_with_gaps():
    trial = markerfill.load(shared_file("gait/Eb015pr.c3d"))
    frames = body_frames_for(trial)
    assert frames.n_frames == trial.n_frames
    assert 0 < frames.fitted.mean() <= 1
    assert_rotations(frames.rotations)
    local = frames.to_local(trial.in_mm().positions)
    np.testing.assert_array_equal(np.isnan(local).any(axis=2), trial.missing)


def test_fast_rotation_fit_aligns_rigid_shapes():
    rng = np.random.default_rng(4)
    shape = rng.normal(size=(4, 3)) * 100.0
    shape -= shape.mean(axis=0)
    q, _ = np.linalg.qr(rng.normal(size=(50, 3, 3)))
    q *= np.sign(np.linalg.det(q))[:, None, None]  # proper rotations
    pts = np.matmul(shape[None], q.transpose(0, 2, 1))  # each frame: the shape rotated
    rot = rotations_onto(pts, shape)
    assert np.allclose(np.matmul(rot, rot.transpose(0, 2, 1)), np.eye(3), atol=1e-10)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(np.matmul(pts, rot), shape[None], atol=1e-8)
    rot3 = rotations_onto(pts[:, :3] - pts[:, :3].mean(axis=1, keepdims=True), shape[:3] - shape[:3].mean(axis=0))
    assert np.allclose(rot3, rot, atol=1e-8)  # three markers suffice (the closed-form plane fit)


def test_plane_fit_equals_the_least_squares_fit_with_the_normal_and_survives_degenerate_triangles():
    rng = np.random.default_rng(5)
    shape = rng.normal(size=(3, 3)) * 60.0
    shape -= shape.mean(axis=0)
    q, _ = np.linalg.qr(rng.normal(size=(40, 3, 3)))
    q *= np.sign(np.linalg.det(q))[:, None, None]
    pts = np.matmul(shape[None], q.transpose(0, 2, 1)) + rng.normal(size=(40, 3, 3)) * 4.0  # deformed
    pts -= pts.mean(axis=1, keepdims=True)
    # the general fit on the three points plus their plane normal (scaled alike)
    scale = np.abs(shape).max()
    p4 = np.concatenate([pts, _cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0])[:, None] / scale], axis=1)
    s4 = np.concatenate([shape, _cross(shape[1] - shape[0], shape[2] - shape[0])[None] / scale])
    assert np.allclose(plane_rotations(pts, shape), rotations_onto(p4, s4), atol=1e-10)
    # collinear and coincident triangles fall back to the general fit: rotations, no NaN
    bad = np.stack([np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.zeros((3, 3))])
    rot = rotations_onto(bad - bad.mean(axis=1, keepdims=True), shape)
    assert np.isfinite(rot).all()
    assert np.allclose(np.matmul(rot, rot.transpose(0, 2, 1)), np.eye(3), atol=1e-8)


def test_plane_frames_by_coordinate_equal_plane_rotations_and_their_centroids():
    from markerfill.bodyframe import plane_frames

    rng = np.random.default_rng(11)
    pts = rng.normal(size=(3, 50, 3, 3)) * 80.0 + rng.normal(size=(3, 50, 1, 3)) * 500.0  # (M, F, 3, 3)
    template = rng.normal(size=(3, 3, 3)) * 60.0 + 300.0
    pts[1, 7] = [[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]  # a degenerate triangle: NaN, as plane_rotations gives
    coords = np.ascontiguousarray(pts.transpose(2, 3, 0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        want = plane_rotations(pts, template)
        c, rot = plane_frames(coords.copy(), template)
    good = np.isfinite(want).all(axis=(2, 3))
    assert not good[1, 7] and not np.isfinite(rot[1, 7]).all()
    assert np.allclose(rot[good], want[good], atol=1e-12)
    assert np.allclose(c.transpose(1, 2, 0), pts.mean(axis=2), atol=1e-9)
    out = np.empty_like(rot)
    with np.errstate(invalid="ignore", divide="ignore"):
        _, got = plane_frames(coords.copy(), template, out=out)
    assert got is out and np.array_equal(out, rot, equal_nan=True)
