"""Issue 13, point 4: `max_error` is what it says. A user asking for a fraction of the bounding-box
diagonal gets at most that Hausdorff distance, measured afterwards by metrics.surface_distance, and
keeps at least 0.8x the triangles removed that a search over triangle counts by measured distance finds."""

from __future__ import annotations

import math

import pytest

from meshreducer.metrics import surface_distance
from meshreducer.model import Model
from meshreducer.simplify.api import simplify, simplify_with_info

LIMITS = (0.005, 0.01, 0.02)
MODELS = {"bunny": "bunny/bunny.obj", "goblin": "source-goblin/Goblin_Reference.smd"}


def searched_count(model: Model, limit: float, method: str = "quadric", steps: int = 10) -> int:
    """The reference: bisection over log(triangle count) of plain reductions, each measured (50,000
    samples each way), for the smallest count whose Hausdorff distance is within the limit."""
    mesh = model.mesh
    lo, hi = 1, mesh.triangle_count  # lo: over the limit (or the floor), hi: within
    for _ in range(steps):
        if hi - lo <= 1:
            break
        count = min(max(round(math.sqrt(lo * hi)), lo + 1), hi - 1)
        # (quadric: the collapses' places, as simplify with max_error keeps them: no final fit)
        options = {"placement": "quadric"} if method == "quadric" else {}
        out = simplify(model, triangles=count, method=method, poses=None, **options).mesh
        if surface_distance(mesh, out, samples=50_000)["hausdorff_rel"] <= limit:
            hi = min(hi, out.triangle_count)
        else:
            lo = count
    return hi


@pytest.fixture(scope="module", params=sorted(MODELS))
def model(request, corpus):
    import meshreducer

    return meshreducer.load(corpus / MODELS[request.param])


@pytest.mark.corpus
@pytest.mark.parametrize("limit", LIMITS)
def test_max_error_holds_as_measured_and_removes_nearly_what_a_search_would(model, limit):
    n = model.mesh.triangle_count
    out, info = simplify_with_info(model, max_error=limit, poses=None)
    measured = surface_distance(model.mesh, out.mesh)["hausdorff_rel"]
    assert measured <= limit, f"asked for {limit:.2%}, measured {measured:.3%}"
    assert info["error"] == pytest.approx(measured, rel=1e-9)
    assert info["reason"] == "max error reached"
    reference = searched_count(model, limit)
    removed, best = n - out.mesh.triangle_count, n - reference
    assert removed >= 0.8 * best, f"removed {removed}, a search over counts removes {best}"


@pytest.mark.corpus
def test_max_error_with_a_ratio_stops_at_whichever_comes_first(model):
    n = model.mesh.triangle_count
    loose, info = simplify_with_info(model, max_error=0.5, ratio=0.5, poses=None)
    assert info["reason"] == "target reached" and abs(loose.mesh.triangle_count - n // 2) <= 2
    tight, info = simplify_with_info(model, max_error=0.005, ratio=0.01, poses=None)
    assert info["reason"] == "max error reached"
    assert surface_distance(model.mesh, tight.mesh)["hausdorff_rel"] <= 0.005
    assert tight.mesh.triangle_count > round(0.01 * n) + 2


@pytest.mark.corpus
def test_shortest_edge_max_error_holds_as_measured(model):
    out, _ = simplify_with_info(model, max_error=0.01, method="shortest-edge", poses=None)
    assert surface_distance(model.mesh, out.mesh)["hausdorff_rel"] <= 0.01
    assert out.mesh.triangle_count < model.mesh.triangle_count  # it did reduce


@pytest.mark.corpus
def test_the_cli_summary_quotes_the_measured_distance(corpus, tmp_path):
    import re

    from click.testing import CliRunner

    import meshreducer
    from meshreducer.cli import main

    src = corpus / MODELS["goblin"]
    out = tmp_path / "lod.smd"
    result = CliRunner().invoke(main, ["reduce", str(src), "-o", str(out), "--max-error", "0.02"])
    assert result.exit_code == 0, result.output
    quoted = re.search(r"error ([\d.]+)% of the diagonal \(measured Hausdorff\)", result.stdout)
    assert quoted, result.stdout
    measured = surface_distance(meshreducer.load(src).mesh, meshreducer.load(out).mesh)["hausdorff_rel"]
    assert float(quoted.group(1)) / 100 <= 0.02
    assert float(quoted.group(1)) / 100 == pytest.approx(measured, abs=0.0015)
