"""Pose-aware simplification (per-pose quadrics in bind space) and the posed distance that judges it."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from meshreducer.errors import SimplifyError
from meshreducer.metrics import posed_distance
from meshreducer.model import Animation, Material, Mesh, Model, Skeleton
from meshreducer.simplify.api import simplify_with_info
from meshreducer.simplify.poses import auto_poses, resolve_poses

BONES = ["upper", "lower"]


def bending_cylinder(rings: int = 41, segments: int = 16) -> Model:
    """A tube along x from 0 to 2 on two bones that meet at x = 1 (weights blend over 0.9..1.1); its
    animation "bend" is straight at frame 0 and bent 90 degrees at the elbow at frame 1."""
    x = np.linspace(0.0, 2.0, rings)
    a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    xx, aa = np.meshgrid(x, a, indexing="ij")
    positions = np.stack([xx, 0.15 * np.cos(aa), 0.15 * np.sin(aa)], -1).reshape(-1, 3)
    normals = np.stack([np.zeros_like(xx), np.cos(aa), np.sin(aa)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    v00 = i * segments + j
    v01 = i * segments + (j + 1) % segments
    quads = (v00, v00 + segments, v01 + segments, v01)
    triangles = np.concatenate(
        [np.stack(quads[:3], -1).reshape(-1, 3), np.stack((quads[0], quads[2], quads[3]), -1).reshape(-1, 3)]
    )
    lower = np.clip((positions[:, 0] - 0.9) / 0.2, 0.0, 1.0)
    mesh = Mesh(
        positions,
        normals,
        np.zeros((len(positions), 2)),
        triangles,
        np.zeros(len(triangles)),
        np.tile([0, 1], (len(positions), 1)),
        np.stack([1.0 - lower, lower], -1),
    )
    skeleton = Skeleton(BONES, [-1, 0], [[0, 0, 0], [1, 0, 0]], np.zeros((2, 3)))
    rotations = np.zeros((2, 2, 3))
    rotations[1, 1, 2] = math.pi / 2
    bend = Animation("bend", BONES, [-1, 0], np.tile([[0.0, 0, 0], [1, 0, 0]], (2, 1, 1)), rotations, fps=1.0)
    model = Model(mesh, [Material("skin")], skeleton, format="smd-source", up_axis="z")
    model.add_animations([bend])
    return model


def elbow_vertices(model: Model) -> int:
    return int(np.count_nonzero(np.abs(model.mesh.positions[:, 0] - 1.0) < 0.15))


def test_the_pose_aware_lod_keeps_the_elbow_and_the_bind_only_one_does_not():
    model = bending_cylinder()
    bind, bind_info = simplify_with_info(model, ratio=0.1, poses=None)
    aware, aware_info = simplify_with_info(model, ratio=0.1)  # "auto": the model has an animation
    target = bind_info["target"]  # the same count, within the 2 triangles simplify promises
    assert abs(bind.mesh.triangle_count - target) <= 2 and abs(aware.mesh.triangle_count - target) <= 2
    assert bind_info["poses"] == [] and aware_info["poses"] == [("bend", 1.0)]
    # in the bind pose the tube is straight, so nothing keeps rings at the elbow; bent, they are needed
    assert elbow_vertices(aware) >= 2 * 16
    assert elbow_vertices(bind) < 16
    bent_bind = posed_distance(model, bind, frames=[1.0], samples=20_000)
    bent_aware = posed_distance(model, aware, frames=[1.0], samples=20_000)
    assert bent_aware["hausdorff_rel"] < 0.2 * bent_bind["hausdorff_rel"]
    assert bent_aware["rms_rel"] < 0.2 * bent_bind["rms_rel"]
    # and it costs little where the pose adds nothing: the straight frame is still close
    straight = posed_distance(model, aware, frames=[0.0], samples=20_000)
    assert straight["hausdorff_rel"] < 0.02


def test_explicit_poses_are_checked():
    model = bending_cylinder(rings=5)
    assert resolve_poses(model, None) == []
    assert [(a.name, f) for a, f in resolve_poses(model, [("bend", 1)])] == [("bend", 1.0)]
    with pytest.raises(SimplifyError, match="outside animation 'bend'"):
        resolve_poses(model, [("bend", 2)])
    with pytest.raises(SimplifyError, match="is not one"):
        resolve_poses(model, [("walk", 0)])
    with pytest.raises(SimplifyError, match="poses must be"):
        resolve_poses(model, "all")


def test_auto_poses_cover_the_motion_and_skip_repeats():
    model = bending_cylinder(rings=5)
    # a second animation that holds the straight pose adds nothing; the bend's bent frame is picked
    still = Animation(
        "still", BONES, [-1, 0], np.tile([[0.0, 0, 0], [1, 0, 0]], (3, 1, 1)), np.zeros((3, 2, 3))
    )
    model.add_animations([still])
    picked = [(a.name, f) for a, f in auto_poses(model)]
    assert picked == [("bend", 1.0)]
    static = Model(model.mesh.copy(), model.materials)
    static.mesh.bone_ids = static.mesh.bone_weights = None
    assert auto_poses(static) == []


def test_a_method_without_poses_says_it_ignores_a_list(caplog):
    model = bending_cylinder(rings=9)
    with caplog.at_level(logging.WARNING, logger="meshreducer.simplify.api"):
        _, info = simplify_with_info(model, ratio=0.5, method="shortest-edge", poses=[("bend", 1)])
    assert info["poses"] == []
    assert "bind pose only" in caplog.text


def test_posed_distance_of_a_model_with_itself_is_zero_and_frames_are_counted():
    model = bending_cylinder(rings=9)
    d = posed_distance(model, model.copy(), frames="all", samples=2_000)
    assert [r["frame"] for r in d["frames"]] == [0.0, 1.0]
    assert d["hausdorff"] == pytest.approx(0.0, abs=1e-9)
    assert posed_distance(model, model, frames=5, samples=500)["frames"][-1]["frame"] == 1.0
    with pytest.raises(ValueError, match="skinned"):
        posed_distance(model, Model(model.mesh.copy()), samples=500)


def _pose_quadrics_by_numpy(pos, tri_pos, ids, weights, matrices, q):
    """The mean of the bind pose's and each pose's quadric, each pose's turned into bind space as
    Hᵀ K H with plain 4x4 products: the reference the kernel is checked against."""
    from meshreducer.simplify.quadrics import fill_face_quadrics

    cells = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3), (3, 3))
    w = weights / weights.sum(axis=1, keepdims=True)
    alive = np.ones(len(tri_pos) // 3, dtype=np.int8)
    total = q.copy()
    for m in matrices:
        h = np.einsum("vk,vkij->vij", w, m[ids])
        posed = np.einsum("vij,vj->vi", h, np.c_[pos, np.ones(len(pos))])[:, :3]
        k_q = np.zeros_like(q)
        fill_face_quadrics(np.ascontiguousarray(posed), tri_pos, alive, k_q)
        k = np.zeros((len(pos), 4, 4))
        for c, (r, s) in enumerate(cells):
            k[:, r, s] = k[:, s, r] = k_q[:, c]
        turned = np.swapaxes(h, 1, 2) @ k @ h
        for c, (r, s) in enumerate(cells):
            total[:, c] += turned[:, r, s]
        total[:, -1] += k_q[:, -1]
    return total / (len(matrices) + 1)


def test_pose_quadrics_kernel_matches_the_matrix_products():
    from meshreducer.simplify.pose_quadrics import add_pose_quadrics
    from meshreducer.simplify.quadrics import QN, fill_face_quadrics

    model = bending_cylinder(rings=9)
    mesh = model.mesh
    rng = np.random.default_rng(3)
    # three poses of random rotations and shifts, and weights off the tube's own (every vertex on both)
    matrices = np.tile(np.eye(4), (3, 2, 1, 1))
    for m in matrices.reshape(-1, 4, 4):
        angles = rng.uniform(-1.0, 1.0, 3)
        m[:3, :3] = np.linalg.qr(np.eye(3) + np.diag(angles) @ rng.normal(size=(3, 3)))[0]
        m[:3, 3] = rng.normal(size=3)
    ids = mesh.bone_ids.astype(np.int64)
    weights = rng.uniform(0.1, 1.0, ids.shape)
    tri_pos = np.ascontiguousarray(mesh.triangles.ravel(), dtype=np.int32)
    alive = np.ones(mesh.triangle_count, dtype=np.int8)
    q = np.zeros((mesh.vertex_count, QN))
    fill_face_quadrics(mesh.positions, tri_pos, alive, q)
    expected = _pose_quadrics_by_numpy(mesh.positions, tri_pos, ids, weights, matrices, q)
    add_pose_quadrics(mesh.positions, tri_pos, alive, (ids, weights), matrices, q)
    np.testing.assert_allclose(q, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())


def test_long_animations_are_searched_at_spaced_frames_and_poses_keep_their_order():
    from meshreducer.anim import pose_model
    from meshreducer.simplify import poses

    model = bending_cylinder(rings=9)
    # a slow 1000-frame swing and a 5-frame one: more frames than the search looks at
    angle = np.linspace(0.0, math.pi / 2, 1000)
    rotations = np.zeros((1000, 2, 3))
    rotations[:, 1, 2] = np.sin(3 * angle) * angle
    slow = Animation("slow", BONES, [-1, 0], np.tile([[0.0, 0, 0], [1, 0, 0]], (1000, 1, 1)), rotations)
    model.add_animations([slow])
    frames = poses.candidate_frames(slow, poses._CANDIDATES)
    assert len(frames) <= poses._CANDIDATES and frames[0] == 0 and frames[-1] == 999
    picked = auto_poses(model)
    assert 1 < len(picked) <= poses.AUTO_POSES
    assert {a.name for a, _ in picked} <= {"bend", "slow"}
    # the matrices of a mixed list, evaluated per animation, come back in the list's order
    mixed = [(model.animation("slow"), 500.0), (model.animation("bend"), 1.0), (model.animation("slow"), 3.5)]
    one_by_one = np.stack([pose_model(model, a, frame=f) for a, f in mixed])
    np.testing.assert_allclose(poses.pose_matrices(model, mixed), one_by_one, atol=1e-12)
