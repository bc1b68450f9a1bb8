"""The refit after the collapses (simplify/refit.py): closer to the input where the input is curved,
exact where the collapses were exact, never a flip, and nothing moved under placement="vertex"."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import model_tool
from meshreducer import metrics, sample
from meshreducer.metrics import point_triangle_distance2
from meshreducer.simplify import quadric
from meshreducer.simplify.refit import closest_weights


def _errors(mesh, placement: str, ratio: float):
    out, info = quadric.simplify_mesh(mesh, int(mesh.triangle_count * ratio), placement=placement)
    d = metrics.surface_distance(mesh, out, samples=50_000)
    return out, info, d["hausdorff_rel"], d["rms_rel"]


@pytest.mark.parametrize("ratio", [0.25, 0.1])
def test_the_refit_brings_a_character_closer_to_its_input(ratio):
    # the sample creature, measured here (2026-12-18): RMS 0.054 -> 0.045% at 25%, 0.151 -> 0.121% at 10%
    mesh = sample.load().mesh
    _, plain, h_plain, rms_plain = _errors(mesh, "quadric", ratio)
    _, info, h_fit, rms_fit = _errors(mesh, "optimal", ratio)
    assert info["triangles"] == plain["triangles"]  # the same collapses: only the positions move
    assert "refit" in info["timings"] and "refit" not in plain["timings"]
    assert rms_fit <= 0.92 * rms_plain
    assert h_fit <= 1.02 * h_plain


def test_rounds_go_on_until_the_vertices_settle(corpus, monkeypatch):
    """The fit ties and solves again until a round moves the vertices STOP as far as the first: the
    bunny settles in two or three; the goblin at 10% does not, and its later rounds bring it closer
    (measured here 2026-12-18, 50,000 samples: RMS 0.905% with the two rounds the fit had before,
    0.835% with eight)."""
    import meshreducer
    from meshreducer.simplify import refit

    bunny = meshreducer.load(corpus / "bunny" / "bunny.obj").mesh
    for ratio in (0.5, 0.25):
        _, info = quadric.simplify_mesh(bunny, int(bunny.triangle_count * ratio))
        assert 1 <= info["refit_rounds"] <= 3
    goblin = meshreducer.load(corpus / "source-goblin" / "Goblin_Reference.smd").mesh
    _, info, h, rms = _errors(goblin, "optimal", 0.1)
    assert info["refit_rounds"] == refit.ROUNDS
    monkeypatch.setattr(refit, "ROUNDS", 2)
    _, info, h_two, rms_two = _errors(goblin, "optimal", 0.1)
    assert info["refit_rounds"] == 2
    assert rms <= 0.95 * rms_two and h <= 1.02 * h_two


@pytest.mark.parametrize("model", ["kitbash_boxes", "chair"])
def test_what_the_collapses_left_exact_stays_exact(model):
    # boxes and a double-sided chair reduce without error; a fit that tied samples to the wrong
    # triangles (a local search stopped short) had moved them by 0.016% of the diagonal. A vertex on
    # its planes may still move by refit.REACH (1e-7 of the extent)
    mesh = getattr(model_tool(), model)().mesh
    _, _, h, rms = _errors(mesh, "optimal", 0.25)
    assert h < 1e-6 and rms < 1e-7


def test_no_triangle_turns_against_its_input():
    mesh = model_tool().spider().mesh
    for ratio in (0.5, 0.1):
        out, info = quadric.simplify_mesh(mesh, int(mesh.triangle_count * ratio))
        source = info["source_triangles"]
        p, t = out.positions, out.triangles
        now = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
        q, s = mesh.positions, mesh.triangles[source]
        before = np.cross(q[s[:, 1]] - q[s[:, 0]], q[s[:, 2]] - q[s[:, 0]])
        assert np.all(np.einsum("ij,ij->i", now, before) > 0.0)


def test_vertex_placement_moves_nothing():
    mesh = sample.load().mesh
    out, info = quadric.simplify_mesh(mesh, mesh.triangle_count // 4, placement="vertex")
    assert "refit" not in info["timings"]
    # (to rounding: the engine works in coordinates scaled to a unit extent)
    gap = np.sqrt(((out.positions[:, None, :] - mesh.positions[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    assert gap.max() <= 1e-12 * np.ptp(mesh.positions, axis=0).max()


coordinate = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(coordinate, min_size=12, max_size=12))
def test_closest_weights_find_the_nearest_point(values):
    p, a, b, c = (np.array(values[i : i + 3]) for i in range(0, 12, 3))
    d2, v, w = closest_weights(*p, *a, *b, *c)
    point = a + v * (b - a) + w * (c - a)
    assert v >= -1e-12 and w >= -1e-12 and v + w <= 1.0 + 1e-12
    assert d2 == pytest.approx(float(np.sum((point - p) ** 2)), rel=1e-9, abs=1e-12)
    # as near as the metric's exact distance (which treats a sliver as its edges)
    assert d2 <= point_triangle_distance2(p, a, b, c) * (1 + 1e-9) + 1e-9
