"""Issue 11: a collapse that changes a vertex's skin costs what the change moves in the poses
(collapse._skin_cost): the weight changes it reckons are blend_links' own, the displacement is the
skinned one, and on the goblin the pose-aware LOD keeps the regions of its bones that bind-only loses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from meshreducer.simplify.weights import blend_coefficients, blend_links, skin_shift

BONES = 6


@st.composite
def links(draw, k: int):
    ids = np.array(draw(st.lists(st.integers(0, BONES - 1), min_size=k, max_size=k)), dtype=np.int32)
    w = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=k, max_size=k)), dtype=np.float64)
    if w.sum() == 0.0:
        w[0] = 1.0
    return ids, w


def weights_by_bone(ids: np.ndarray, w: np.ndarray) -> np.ndarray:
    out = np.zeros(BONES)
    np.add.at(out, ids, np.maximum(w, 0.0))
    return out / out.sum()


@st.composite
def cases(draw):
    k = draw(st.integers(1, 4))
    return k, draw(links(k)), draw(links(k)), draw(st.floats(0.0, 1.0)), draw(st.booleans())


@settings(max_examples=300, deadline=None)
@given(cases())
def test_blend_coefficients_are_blend_links_weights(case):
    """Per bone, the coefficients are blend_links' new weight less the vertex's old one."""
    k, (ids_a, w_a), (ids_b, w_b), t, of_b = case
    out_ids = np.zeros(k, dtype=np.int32)
    out_w = np.zeros(k)
    blend_links(ids_a, w_a, ids_b, w_b, t, out_ids, out_w)
    new = weights_by_bone(out_ids, out_w)
    ids_v, w_v = (ids_b, w_b) if of_b else (ids_a, w_a)
    old = weights_by_bone(ids_v, w_v)
    buf = np.zeros(4 * k)
    blend_coefficients(ids_v, w_v, ids_a, w_a, ids_b, w_b, t, buf)
    entries = np.concatenate([ids_a, ids_b])
    change = np.zeros(BONES)
    before = np.zeros(BONES)
    np.add.at(change, entries, buf[: 2 * k])
    np.add.at(before, entries, buf[2 * k :])
    np.testing.assert_allclose(change, new - old, atol=1e-12)
    np.testing.assert_allclose(before, old, atol=1e-12)


def _rigid(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * np.sign(np.linalg.det(q))
    m[:3, 3] = rng.normal(size=3)
    return m


@pytest.mark.parametrize("seed", range(5))
def test_skin_shift_is_the_skinned_displacement(seed):
    """skin_shift gives H_old^-1-rotated (H_new p - H_old p) for each pose: blended matrices, directly."""
    rng = np.random.default_rng(seed)
    k = 3
    ids_a = rng.integers(0, BONES, k).astype(np.int32)
    ids_b = rng.integers(0, BONES, k).astype(np.int32)
    w_a, w_b = rng.random(k), rng.random(k)
    t = float(rng.random())
    poses = np.stack([np.stack([_rigid(rng) for _ in range(BONES)]) for _ in range(3)])
    rows = np.ascontiguousarray(poses[:, :, :3, :].reshape(3, BONES, 12))
    p = rng.normal(size=3)
    buf = np.zeros(4 * k)
    blend_coefficients(ids_a, w_a, ids_a, w_a, ids_b, w_b, t, buf)
    out_ids, out_w = np.zeros(k, dtype=np.int32), np.zeros(k)
    blend_links(ids_a, w_a, ids_b, w_b, t, out_ids, out_w)
    new, old = weights_by_bone(out_ids, out_w), weights_by_bone(ids_a, w_a)
    for i in range(3):
        h_new = np.einsum("b,bij->ij", new, poses[i])
        h_old = np.einsum("b,bij->ij", old, poses[i])
        moved = (h_new @ np.append(p, 1.0) - h_old @ np.append(p, 1.0))[:3]
        expected = h_old[:3, :3].T @ moved
        got = np.array(skin_shift(rows, i, ids_a, ids_b, buf, *p))
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_goblin_pose_aware_beats_bind_only_in_motion(corpus):
    """The Source goblin with its 800-frame animation (its last 130 frames a death pose, lying down): at
    10% and 25% the pose-aware LOD's worst posed Hausdorff distance is below the bind-only LOD's.
    Before the skin cost, the last vertex of a spine bone's region on its back merged into a neighbour
    of the next bone at no cost and both LODs came out the same at 10%. (Its RMS at 10% is not below
    the bind-only LOD's, so it is not asserted.)"""
    import meshreducer
    from meshreducer import simplify
    from meshreducer.metrics import PosedReference

    goblin = corpus / "source-goblin"
    model = meshreducer.load(goblin / "Goblin_Reference.smd", animations=[goblin / "Goblin_Anim.smd"])
    reference = PosedReference(model, frames=32, samples=20_000)
    for ratio in (0.25, 0.1):
        aware = reference.distance(simplify(model, ratio=ratio))
        bind = reference.distance(simplify(model, ratio=ratio, poses=None))
        assert aware["hausdorff"] < bind["hausdorff"], ratio
