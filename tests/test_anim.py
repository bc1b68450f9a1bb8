"""Skeletal animation: hand-computed poses and skins, interpolation rules, playback, corpus models."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from meshreducer import anim
from meshreducer.errors import SkeletonMismatchError
from meshreducer.model import Animation, Mesh, Model, Skeleton

Q = math.pi / 2


def make_model(names, parents, translations, rotations, positions, normals, bone_ids, bone_weights) -> Model:
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(positions)
    triangles = np.zeros((0, 3), np.int32) if n < 3 else np.array([[0, 1, 2]])
    mesh = Mesh(
        positions,
        np.asarray(normals, dtype=float).reshape(-1, 3),
        np.zeros((n, 2)),
        triangles,
        np.zeros(len(triangles), np.int32),
        np.asarray(bone_ids).reshape(n, -1),
        np.asarray(bone_weights, dtype=float).reshape(n, -1),
    )
    skeleton = Skeleton(
        list(names), np.array(parents), np.array(translations, float), np.array(rotations, float)
    )
    return Model(mesh, skeleton=skeleton, format="smd-source", up_axis="z")


def make_animation(names, parents, translations, rotations, fps=30.0, name="anim") -> Animation:
    return Animation(
        name,
        list(names),
        np.array(parents),
        np.array(translations, float),
        np.array(rotations, float),
        fps=fps,
    )


# --- rotations --------------------------------------------------------------------------------------


def test_euler_order_is_rz_ry_rx():
    # Rx(90) then Ry(90) then Rz(90), applied to the axes by hand:
    # x -> x -> -z -> -z;  y -> z -> x -> y;  z -> -y -> -y -> x.
    m = anim.euler_to_matrix(np.array([Q, Q, Q]))
    expected = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)  # columns are the images of x, y, z
    np.testing.assert_allclose(m, expected, atol=1e-15)


def test_quaternion_of_euler_is_the_same_rotation():
    rng = np.random.default_rng(1)
    r = rng.uniform(-4, 4, (50, 3))
    np.testing.assert_allclose(
        anim.quaternion_to_matrix(anim.euler_to_quaternion(r)), anim.euler_to_matrix(r), atol=1e-12
    )


euler_triples = arrays(np.float64, 3, elements=st.floats(-7, 7, allow_nan=False))


@given(euler_triples)
def test_euler_round_trip_gives_the_same_rotation(r):
    back = anim.quaternion_to_euler(anim.euler_to_quaternion(r))
    assert abs(back[1]) <= Q + 1e-12
    np.testing.assert_allclose(anim.euler_to_matrix(back), anim.euler_to_matrix(r), atol=1e-9)


def test_euler_round_trip_at_gimbal_lock():
    r = np.array([0.3, Q, -0.2])
    back = anim.matrix_to_euler(anim.euler_to_matrix(r))
    np.testing.assert_allclose(anim.euler_to_matrix(back), anim.euler_to_matrix(r), atol=1e-9)


@settings(max_examples=200)
@given(euler_triples, euler_triples, st.floats(0, 1))
def test_slerp_keeps_unit_quaternions_and_turns_uniformly_along_the_shorter_arc(r0, r1, t):
    q0, q1 = anim.euler_to_quaternion(r0), anim.euler_to_quaternion(r1)
    q = anim.slerp(q0, q1, t)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12

    def angle(a, b):  # rotation angle between two unit quaternions, in [0, pi]
        return 2 * math.acos(min(1.0, abs(float(np.dot(a, b)))))

    total = angle(q0, q1)
    assert total <= math.pi + 1e-12
    assert angle(q0, q) == pytest.approx(t * total, abs=1e-6)
    assert angle(q, q1) == pytest.approx((1 - t) * total, abs=1e-6)


def test_shortest_angle_is_signed():
    assert anim.shortest_angle(0.1, 6.27) == pytest.approx(6.27 - 2 * math.pi - 0.1)
    assert anim.shortest_angle(6.27, 0.1) == pytest.approx(0.1 + 2 * math.pi - 6.27)
    assert anim.shortest_angle(math.radians(170), math.radians(-170)) == pytest.approx(math.radians(20))


# --- hand-computed poses ----------------------------------------------------------------------------


@pytest.fixture
def chain() -> Model:
    """Three bones along x (origins 0, 1, 2), one vertex on bone 2 at (2, 1, 0) with normal +z."""
    return make_model(
        ["a", "b", "c"],
        [-1, 0, 1],
        [[0, 0, 0], [1, 0, 0], [1, 0, 0]],
        np.zeros((3, 3)),
        [[2, 1, 0]],
        [[0, 0, 1]],
        [[2]],
        [[1.0]],
    )


def test_chain_with_a_quarter_turn_about_each_axis(chain):
    # a turns 90 about z, b 90 about y, c 90 about x.
    a = make_animation(
        ["a", "b", "c"], [-1, 0, 1], [[[0, 0, 0], [1, 0, 0], [1, 0, 0]]], [[[0, 0, Q], [0, Q, 0], [Q, 0, 0]]]
    )
    chain.add_animations([a])
    world = anim.pose_world(chain, chain.animations[0], 0.0)
    # origin b = Rz90 (1,0,0) = (0,1,0); origin c = Rz90 ((1,0,0) + Ry90 (1,0,0)) = Rz90 (1,0,-1) = (0,1,-1)
    np.testing.assert_allclose(world[:, :3, 3], [[0, 0, 0], [0, 1, 0], [0, 1, -1]], atol=1e-12)
    positions, normals = anim.skin_model(chain, 0, 0.0)
    # the vertex is (0,1,0) in c's frame: Rz90 ((1,0,0) + Ry90 ((1,0,0) + Rx90 (0,1,0))) = Rz90 (2,0,-1) = (0,2,-1)
    np.testing.assert_allclose(positions, [[0, 2, -1]], atol=1e-12)
    # normal: Rz Ry Rx (0,0,1) = Rz Ry (0,-1,0) = Rz (0,-1,0) = (1,0,0)
    np.testing.assert_allclose(normals, [[1, 0, 0]], atol=1e-12)
    matrices = anim.pose_model(chain, 0, 0.0)
    assert matrices.shape == (3, 4, 4)
    np.testing.assert_allclose(matrices[:, 3], np.tile([0, 0, 0, 1.0], (3, 1)))


def test_two_roots_listed_child_first():
    # bones: "a" (root), "kid" whose parent "b" (a second root) comes after it in the file.
    model = make_model(
        ["a", "kid", "b"],
        [-1, 2, -1],
        [[0, 0, 0], [0, 1, 0], [0, 0, 5]],
        np.zeros((3, 3)),
        [[0, 0, 0], [0, 1, 5], [0, 2, 5]],
        [[0, 1, 0]] * 3,
        [[0], [1], [1]],
        [[1.0], [1.0], [1.0]],
    )
    a = make_animation(
        ["b", "a", "kid"],
        [-1, -1, 0],
        [[[0, 0, 5], [1, 0, 0], [0, 1, 0]]],
        [[[Q, 0, 0], [0, 0, 0], [0, 0, 0]]],
    )
    model.add_animations([a])
    positions, normals = anim.skin_model(model, 0, 0.0)
    # a moves by +x; b turns 90 about x at (0,0,5): kid's origin (0,1,5) -> (0,0,6), (0,2,5) -> (0,0,7)
    np.testing.assert_allclose(positions, [[1, 0, 0], [0, 0, 6], [0, 0, 7]], atol=1e-12)
    np.testing.assert_allclose(normals, [[0, 1, 0], [0, 0, 1], [0, 0, 1]], atol=1e-12)


def _two_bone_model(weights) -> Model:
    """Vertex (1,0,0), normal +x, linked to bone 0 (turns 90 about z) and bone 1 (moves +2 in z)."""
    model = make_model(
        ["turn", "lift"],
        [-1, -1],
        np.zeros((2, 3)),
        np.zeros((2, 3)),
        [[1, 0, 0]],
        [[1, 0, 0]],
        [[0, 1]],
        [weights],
    )
    model.add_animations(
        [make_animation(["turn", "lift"], [-1, -1], [[[0, 0, 0], [0, 0, 2]]], [[[0, 0, Q], [0, 0, 0]]])]
    )
    return model


def test_vertex_split_half_and_half():
    positions, normals = anim.skin_model(_two_bone_model([0.5, 0.5]), 0, 0.0)
    # halfway between (0,1,0) and (1,0,2); normals (0,1,0) and (1,0,0) blend and renormalise
    np.testing.assert_allclose(positions, [[0.5, 0.5, 1.0]], atol=1e-12)
    np.testing.assert_allclose(normals, [[math.sqrt(0.5), math.sqrt(0.5), 0]], atol=1e-12)


def test_weights_summing_to_0_6_are_rescaled():
    # 0.36 / 0.24 act as 0.6 / 0.4: 0.6 (0,1,0) + 0.4 (1,0,2)
    positions, _ = anim.skin_model(_two_bone_model([0.36, 0.24]), 0, 0.0)
    np.testing.assert_allclose(positions, [[0.4, 0.6, 0.8]], atol=1e-12)


def test_weights_summing_to_0_follow_the_first_link():
    positions, _ = anim.skin_model(_two_bone_model([0.0, 0.0]), 0, 0.0)
    np.testing.assert_allclose(positions, [[0, 1, 0]], atol=1e-12)


def test_goldsrc_and_source_links_take_the_same_path():
    # K = 1 (GoldSrc) and the same links padded to K = 3 with zero weights give the same result.
    rng = np.random.default_rng(3)
    b, n = 5, 200
    matrices = anim.local_matrices(rng.normal(size=(b, 3)), rng.uniform(-3, 3, (b, 3)))
    p, nrm = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    ids = rng.integers(0, b, (n, 1))
    one = anim.skin(p, nrm, ids, np.ones((n, 1)), matrices)
    padded = anim.skin(
        p, nrm, np.hstack([ids, ids * 0, ids * 0]), np.hstack([np.ones((n, 1)), np.zeros((n, 2))]), matrices
    )
    np.testing.assert_array_equal(one[0], padded[0])
    rigid = (matrices[ids[:, 0], :3, :3] @ p[:, :, None])[:, :, 0] + matrices[ids[:, 0], :3, 3]
    np.testing.assert_allclose(one[0], rigid, atol=1e-12)


def test_skin_matches_a_plain_numpy_blend():
    rng = np.random.default_rng(4)
    b, n, k = 7, 300, 3
    matrices = anim.local_matrices(rng.normal(size=(b, 3)), rng.uniform(-3, 3, (b, 3)))
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    ids = rng.integers(0, b, (n, k))
    w = rng.dirichlet(np.ones(k), n)
    blended = np.einsum("nk,nkij->nij", w, matrices[ids])
    expected_p = np.einsum("nij,nj->ni", blended[:, :3, :3], p) + blended[:, :3, 3]
    expected_n = np.einsum("nij,nj->ni", blended[:, :3, :3], nrm)
    expected_n /= np.linalg.norm(expected_n, axis=1, keepdims=True)
    got_p, got_n = anim.skin(p, nrm, ids, w, matrices)
    np.testing.assert_allclose(got_p, expected_p, atol=1e-12)
    np.testing.assert_allclose(got_n, expected_n, atol=1e-12)
    batch = anim.skin_batch(p, ids, w, np.stack([matrices, np.broadcast_to(np.eye(4), (b, 4, 4))]))
    np.testing.assert_allclose(batch[0], expected_p, atol=1e-12)
    np.testing.assert_allclose(batch[1], p, atol=1e-12)
    f32 = anim.skin(p, nrm, ids, w, matrices, dtype=np.float32)[0]
    assert f32.dtype == np.float32
    np.testing.assert_allclose(f32, expected_p, atol=1e-5)


def test_skin_rejects_a_bone_id_out_of_range():
    with pytest.raises(ValueError, match=r"vertex 1 is linked to a bone outside 0\.\.1"):
        anim.skin(
            np.zeros((2, 3)),
            np.zeros((2, 3)),
            [[0], [2]],
            [[1.0], [1.0]],
            np.broadcast_to(np.eye(4), (2, 4, 4)),
        )


def test_world_matrices_reject_a_parent_cycle():
    with pytest.raises(ValueError, match="cycle"):
        anim.world_matrices(np.broadcast_to(np.eye(4), (3, 4, 4)), np.array([1, 2, 0]))


# --- interpolation and playback ---------------------------------------------------------------------


def _one_bone(rotations, translations=None, fps=30.0):
    f = len(rotations)
    tr = np.zeros((f, 1, 3)) if translations is None else np.asarray(translations, float).reshape(f, 1, 3)
    return make_animation(["bone"], [-1], tr, np.asarray(rotations, float).reshape(f, 1, 3), fps=fps)


@pytest.mark.parametrize("interpolation", ["slerp", "euler"])
def test_halfway_between_170_and_minus_170_turns_through_180(interpolation):
    a = _one_bone([[0, 0, math.radians(170)], [0, 0, math.radians(-170)]])
    _, q = anim.sample_frame(a, frame=0.5, interpolation=interpolation)
    rot = anim.quaternion_to_matrix(q)[0]
    np.testing.assert_allclose(rot @ [1, 0, 0], [-1, 0, 0], atol=1e-12)  # a 0-degree turn would give +x
    _, q = anim.sample_frame(a, frame=0.25, interpolation=interpolation)
    np.testing.assert_allclose(
        anim.quaternion_to_matrix(q)[0], anim.euler_to_matrix([0, 0, math.radians(175)]), atol=1e-12
    )


def test_euler_mode_is_the_per_axis_rule():
    r0 = np.array([0.1, 3.0, -3.0])
    r1 = np.array([6.27, -3.0, 3.0])
    a = _one_bone([r0, r1], translations=[[0, 0, 0], [4, 8, -4]])
    t, q = anim.sample_frame(a, frame=0.25, interpolation="euler")
    # per axis, the signed shortest turn: 0.1 -> 6.27 is -0.1132 (not +6.17), 3 -> -3 is +0.2832, -3 -> 3 is -0.2832
    turn = np.array([6.27 - 2 * math.pi - 0.1, 2 * math.pi - 6.0, 6.0 - 2 * math.pi])
    np.testing.assert_allclose(
        anim.quaternion_to_matrix(q)[0], anim.euler_to_matrix(r0 + 0.25 * turn), atol=1e-12
    )
    np.testing.assert_allclose(t, [[1, 2, -1]])
    # two axes changing together: the per-axis rule differs from slerp, which is why slerp is the default
    b = _one_bone([[0, 0, 0], [Q, Q, 0]])
    _, qe = anim.sample_frame(b, frame=0.5, interpolation="euler")
    _, qs = anim.sample_frame(b, frame=0.5)
    assert np.abs(anim.quaternion_to_matrix(qe) - anim.quaternion_to_matrix(qs)).max() > 0.05


def test_time_to_frame_uses_fps():
    a = _one_bone(np.zeros((3, 3)), translations=[[0, 0, 0], [10, 0, 0], [20, 0, 0]], fps=24.0)
    assert a.duration == pytest.approx(2 / 24)
    assert anim.frame_at(a, 1 / 24) == pytest.approx(1.0)
    t, _ = anim.sample_frame(a, 1.5 / 24)
    np.testing.assert_allclose(t, [[15, 0, 0]])
    t, _ = anim.sample_frame(a, frame=0.25)
    np.testing.assert_allclose(t, [[2.5, 0, 0]])
    with pytest.raises(TypeError):
        anim.frame_at(a, 0.1, frame=1)


def test_loop_wraps_and_clamp_holds():
    a = _one_bone(np.zeros((3, 3)), translations=[[0, 0, 0], [10, 0, 0], [20, 0, 0]], fps=10.0)  # lasts 0.2 s
    cases = [  # time, looped x, clamped x
        (0.25, 5.0, 20.0),  # frame 2.5 -> 0.5 of the next cycle
        (-0.05, 15.0, 0.0),  # frame -0.5 -> 1.5 of the previous cycle
        (0.2, 20.0, 20.0),  # the last frame itself
        (0.45, 5.0, 20.0),  # two cycles on
    ]
    for time, looped, clamped in cases:
        assert anim.sample_frame(a, time)[0][0, 0] == pytest.approx(looped), time
        assert anim.sample_frame(a, time, loop=False)[0][0, 0] == pytest.approx(clamped), time
    batch = anim.sample_frame(a, np.array([c[0] for c in cases]))[0]
    np.testing.assert_allclose(batch[:, 0, 0], [c[1] for c in cases])


def test_one_frame_animation_is_constant():
    a = _one_bone([[0, 0, 1.0]], translations=[[1, 2, 3]])
    for time in (0.0, 0.7, -3.0, 100.0):
        t, q = anim.sample_frame(a, time)
        np.testing.assert_allclose(t, [[1, 2, 3]])
        np.testing.assert_allclose(
            anim.quaternion_to_matrix(q)[0], anim.euler_to_matrix([0, 0, 1.0]), atol=1e-12
        )


def test_bake_matches_skin_at_each_time(chain):
    rot = np.zeros((4, 3, 3))
    rot[:, 0, 2] = np.linspace(0, 3, 4)
    rot[:, 2, 0] = np.linspace(0, -2, 4)
    chain.add_animations(
        [
            make_animation(
                ["a", "b", "c"], [-1, 0, 1], np.tile([[0, 0, 0], [1, 0, 0], [1, 0, 0]], (4, 1, 1)), rot
            )
        ]
    )
    times = np.array([0.0, 0.01, 0.05, 0.09])
    seen = []
    baked = anim.bake_model(chain, 0, times, progress=seen.append)
    assert baked.shape == (4, 1, 3)
    assert seen[-1] == 1.0
    for i, time in enumerate(times):
        np.testing.assert_allclose(baked[i], anim.skin_model(chain, 0, time)[0], atol=1e-12)
    np.testing.assert_allclose(
        anim.bake_model(chain, chain.animations[0], frames=[1.5])[0],
        anim.skin_model(chain, 0, 0.05)[0],
        atol=1e-12,
    )


# --- bone matching ----------------------------------------------------------------------------------


def test_animation_bone_missing_from_the_reference_is_an_error(chain):
    a = make_animation(["a", "b", "c", "tail"], [-1, 0, 1, 2], np.zeros((1, 4, 3)), np.zeros((1, 4, 3)))
    with pytest.raises(SkeletonMismatchError, match="tail"):
        chain.add_animations([a])
    with pytest.raises(SkeletonMismatchError, match="tail"):
        anim.pose_model(chain, a, 0.0)


def test_reference_bone_missing_from_the_animation_keeps_its_reference_pose(chain, caplog):
    a = make_animation(["a", "c"], [-1, 0], [[[0, 0, 0], [1, 0, 0]]], [[[0, 0, Q], [0, 0, 0]]])
    with caplog.at_level(logging.WARNING):
        chain.add_animations([a])
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "(b...)" in warnings[0].getMessage()
    world = anim.pose_world(chain, chain.animations[0], 0.0)
    # b keeps its reference offset (1,0,0) from a, turned by a's 90 about z
    np.testing.assert_allclose(world[1, :3, 3], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(world[2, :3, 3], [0, 2, 0], atol=1e-12)


# --- posed copies -----------------------------------------------------------------------------------


def test_posed_model_is_a_new_reference(chain):
    rot = np.array([[[0, 0, 0], [0, 0, 0], [0, 0, 0]], [[0, 0, Q], [0, Q, 0], [Q, 0, 0]]])
    chain.add_animations(
        [
            make_animation(
                ["a", "b", "c"], [-1, 0, 1], np.tile([[0, 0, 0], [1, 0, 0], [1, 0, 0]], (2, 1, 1)), rot
            )
        ]
    )
    posed = anim.posed_model(chain, 0, frame=1)
    np.testing.assert_allclose(posed.mesh.positions, [[0, 2, -1]], atol=1e-12)
    np.testing.assert_allclose(posed.skeleton.rotations, rot[1])
    np.testing.assert_allclose(chain.mesh.positions, [[2, 1, 0]])  # the input is untouched
    # at its own reference pose (frame 1) the posed copy skins to itself
    np.testing.assert_allclose(anim.skin_model(posed, 0, None, frame=1)[0], posed.mesh.positions, atol=1e-12)
    halfway = anim.posed_model(chain, "anim", 0.5 / 30)
    np.testing.assert_allclose(
        anim.reference_world(halfway.skeleton),
        anim.pose_world(chain, chain.animations[0], frame=0.5),
        atol=1e-12,
    )


# --- corpus -----------------------------------------------------------------------------------------

CORPUS_MODELS = [
    ("goldsrc-dwarf/ref.SMD", "goldsrc-dwarf/run.SMD", 6),
    ("source-goblin/Goblin_Reference.smd", "source-goblin/Goblin_Anim.smd", 400),
]


def _load(corpus, reference, animation):
    import meshreducer

    try:
        return meshreducer.load(corpus / reference, animations=[corpus / reference, corpus / animation])
    except NotImplementedError:
        pytest.skip("the SMD reader is not written yet")


@pytest.mark.corpus
@pytest.mark.parametrize(("reference", "animation", "frame"), CORPUS_MODELS)
def test_reference_pose_skins_to_the_files_positions(corpus, reference, animation, frame):
    model = _load(corpus, reference, animation)
    positions, normals = anim.skin_model(model, model.animations[0], 0.0)
    tolerance = 1e-6 * model.mesh.diagonal()
    assert np.abs(positions - model.mesh.positions).max() <= tolerance
    assert np.abs(normals - model.mesh.normals).max() <= 1e-6


@pytest.mark.corpus
@pytest.mark.parametrize(("reference", "animation", "frame"), CORPUS_MODELS)
def test_animated_frame_is_plausible_and_bones_stay_rigid(corpus, reference, animation, frame):
    model = _load(corpus, reference, animation)
    a = model.animations[1]
    positions, normals = anim.skin_model(model, a, None, frame=frame)
    assert np.isfinite(positions).all() and np.isfinite(normals).all()
    used = np.unique(model.mesh.triangles)
    lo, hi = model.mesh.bbox()
    size, centre = hi - lo, (hi + lo) / 2
    plo, phi = positions[used].min(axis=0), positions[used].max(axis=0)
    assert np.linalg.norm(phi - plo) <= 3 * np.linalg.norm(size)
    assert np.linalg.norm(phi - plo) >= np.linalg.norm(size) / 3
    assert (plo >= centre - 3 * size.max()).all() and (phi <= centre + 3 * size.max()).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)

    # Rigid bones: in every frame a bone's distance from its parent is the length of its local offset in the
    # file, to 1e-6. The files' offsets are not constant themselves: 6-decimal rounding moves them by up to
    # 3e-5, and a few bones really stretch (the dwarf's root motion, 1.4 units). So constancy across frames
    # is checked as "no more spread than the file's own" for the bones the file keeps within 1e-4.
    world = anim.pose_world(model, a, frame=np.arange(a.frame_count, dtype=float))
    skeleton = model.skeleton
    child = np.flatnonzero(skeleton.parents >= 0)
    origins = world[..., :3, 3]  # (T, B, 3)
    lengths = np.linalg.norm(origins[:, child] - origins[:, skeleton.parents[child]], axis=-1)
    np.testing.assert_allclose(lengths, np.linalg.norm(a.translations[:, child], axis=-1), atol=1e-6)
    offsets = np.linalg.norm(a.translations[:, child], axis=-1)
    steady = np.ptp(offsets, axis=0) < 1e-4
    assert steady.sum() >= len(child) // 2
    assert (np.ptp(lengths[:, steady], axis=0) <= np.ptp(offsets[:, steady], axis=0) + 1e-6).all()
    assert np.allclose(world[:, :, 3, :3], 0) and np.allclose(world[:, :, 3, 3], 1)


@pytest.mark.parametrize("interpolation", ["slerp", "euler"])
def test_pose_kernel_matches_the_array_functions(interpolation):
    # a random forest listed in shuffled order (children before parents), frames with big angle jumps
    rng = np.random.default_rng(7)
    b, f = 12, 6
    parents = np.array([-1, 0, 0, 1, -1, 4, 5, 2, 3, 6, 9, 4])
    perm = rng.permutation(b)
    inverse = np.argsort(perm)
    parents = np.where(parents[perm] < 0, -1, inverse[np.maximum(parents[perm], 0)])
    names = [f"bone{i}" for i in range(b)]
    skeleton = Skeleton(names, parents, rng.normal(size=(b, 3)), rng.uniform(-4, 4, (b, 3)))
    a = make_animation(names, parents, rng.normal(size=(f, b, 3)), rng.uniform(-7, 7, (f, b, 3)), fps=12.0)
    times = np.array([0.0, 0.03, 0.2, 0.41, 0.4166, -0.3, 1.7])
    world, skinning = anim.pose_matrices(skeleton, a, times, interpolation=interpolation)
    t, q = anim.sample_frame(a, times, interpolation=interpolation)
    expected_world = anim.world_matrices(anim.local_matrices_from_quaternions(t, q), parents)
    np.testing.assert_allclose(world, expected_world, atol=1e-10)
    np.testing.assert_allclose(
        skinning, anim.skinning_matrices(expected_world, anim.reference_world(skeleton)), atol=1e-10
    )
    one_world, _ = anim.pose_matrices(skeleton, a, frame=2.5, interpolation=interpolation)
    np.testing.assert_allclose(
        one_world, anim.pose_matrices(skeleton, a, 2.5 / 12, interpolation=interpolation)[0]
    )


def test_empty_batches(chain):
    chain.add_animations(
        [make_animation(["a", "b", "c"], [-1, 0, 1], np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))]
    )
    assert anim.bake_model(chain, 0, []).shape == (0, 1, 3)
    assert anim.pose_model(chain, chain.animations[0], np.zeros(0)).shape == (0, 3, 4, 4)


def test_unknown_interpolation_is_an_error(chain):
    chain.add_animations(
        [make_animation(["a", "b", "c"], [-1, 0, 1], np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))]
    )
    with pytest.raises(ValueError, match="interpolation"):
        anim.pose_model(chain, 0, 0.0, interpolation="linear")


@pytest.mark.corpus
def test_posed_dwarf_saved_as_a_new_reference(corpus, tmp_path):
    import meshreducer

    model = _load(corpus, "goldsrc-dwarf/ref.SMD", "goldsrc-dwarf/run.SMD")
    run = model.animations[1]
    posed = anim.posed_model(model, run, frame=6)
    assert np.abs(posed.mesh.positions - model.mesh.positions).max() > 1.0  # it did move
    out = tmp_path / "dwarf_frame6.smd"
    meshreducer.save(posed, out)
    again = meshreducer.load(out, animations=[corpus / "goldsrc-dwarf/run.SMD"])
    tolerance = 1e-4 * model.mesh.diagonal()  # SMD keeps 6 decimals
    used = np.unique(again.mesh.triangles)
    lo, hi = again.mesh.bbox()
    plo, phi = posed.mesh.bbox()
    np.testing.assert_allclose(lo, plo, atol=tolerance)
    np.testing.assert_allclose(hi, phi, atol=tolerance)
    # frame 6 of run.SMD is the new file's reference pose: skinning it there leaves the mesh in place
    positions, _ = anim.skin_model(again, 0, None, frame=6)
    np.testing.assert_allclose(positions[used], again.mesh.positions[used], atol=tolerance)
    # and any other frame puts the new file's mesh where it puts the original's
    back, _ = anim.skin_model(again, 0, None, frame=2.5)
    expected = anim.skin_model(model, run, None, frame=2.5)[0][np.unique(model.mesh.triangles)]
    np.testing.assert_allclose(back[used].min(axis=0), expected.min(axis=0), atol=tolerance)
    np.testing.assert_allclose(back[used].max(axis=0), expected.max(axis=0), atol=tolerance)
