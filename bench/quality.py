"""Quality sweep: every corpus model and the issue-13 test models at 50%, 25% and 10%, ours against the peers.

    python bench/quality.py [--models NAMES] [--ratios 0.5,0.25,0.1] [--samples N] [--test-models DIR]

Models: the corpus (../shared/corpus or $MESHREDUCER_CORPUS: bunny, source goblin, GoldSrc dwarf, cottage,
Blender's goblin.glb), the built-in sample creature, and the test models of tools/make_test_models.py
(boxes, cottage-parts, spider, chair; built into a cache folder, or read from --test-models). Bind pose
only: every tool sees the same triangles and the error is measured on them.

Tools, each called as its users call it (../shared/PEERS.md), on the same arrays:

    ours         meshreducer.simplify(model, ratio=R, poses=None) (quadric, default options)
    ours-quad    the same with placement="quadric" (no final fit), for reference: not in the ratios
    mo           meshoptimizer.simplify, index-only, on the mesh welded by position (no seams),
                 target_error=1.0
    mo-seams     the same on the mesh's own vertices (uv/normal seams kept: meshoptimizer keeps apart
                 the vertices of one position that differ)
    mo-attr      meshopt_simplifyWithAttributes on the mesh's own vertices with uv (weight 1) and normals
                 (weight 0.5), called through ctypes with its argument types set (the wrapper's own
                 function declares none and fails)
    meshlab      MeshLab QECD: meshing_decimation_quadric_edge_collapse(targetfacenum=T,
                 optimalplacement=True, preservenormal=True) on the welded mesh
    fqmr         fast_simplification.simplify(points, faces, target_count=T) on the welded mesh

Error: pymeshlab's get_hausdorff_distance both ways (samplenum N, 100,000 unless --samples), the larger
direction, relative to the input's bounding-box diagonal, by two instruments: the filter's default flags
(samples at the vertices, as PEERS.md's figures) and area samples (sampleface, Metro's way). At equal
triangle counts: where a peer stops above the target (more than 1% or 2 triangles), ours is run again at
the peer's count and compared there; where ours stops above it, the peers are asked for our count. Ratio columns: our error over each peer's, the largest over the
peers (the best peer, where counts agree), with the peer's name. Goal: RMS <= 1.0 and Hausdorff <= 1.1.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CORPUS = Path(os.environ.get("MESHREDUCER_CORPUS", ROOT.parent / "shared" / "corpus"))
CORPUS_MODELS = {
    "bunny": "bunny/bunny.obj",
    "goblin": "source-goblin/Goblin_Reference.smd",
    "dwarf": "goldsrc-dwarf/ref.SMD",
    "cottage": "obj-cottage/cottage.obj",
    "goblin-glb": "gltf-goblin-blender/goblin.glb",
}
TEST_MODELS = ("boxes", "cottage-parts", "spider", "chair")
PEERS = ("mo", "mo-seams", "mo-attr", "meshlab", "fqmr")


def load_models(names: list[str], test_dir: Path | None) -> dict:
    import meshreducer
    from meshreducer import sample

    models = {}
    for name in names:
        if name in CORPUS_MODELS:
            path = CORPUS / CORPUS_MODELS[name]
            if not path.is_file():
                print(f"skipping {name}: {path} is absent", file=sys.stderr)
                continue
            models[name] = meshreducer.load(path)
        elif name == "creature":
            models[name] = sample.load()
        elif name in TEST_MODELS:
            folder = test_dir or Path(tempfile.gettempdir()) / "meshreducer-test-models"
            path = folder / f"{name}.obj"
            if not path.is_file():
                sys.path.insert(0, str(ROOT / "tools"))
                import make_test_models

                make_test_models.main([str(folder), "--only", name, "--corpus", str(CORPUS)])
            if path.is_file():
                models[name] = meshreducer.load(path)
        else:
            print(f"unknown model {name}", file=sys.stderr)
    return models


def welded(mesh) -> tuple[np.ndarray, np.ndarray]:
    from meshreducer.geometry import weld_rows

    point_of, first = weld_rows(mesh.positions)
    return np.ascontiguousarray(mesh.positions[first]), point_of[mesh.triangles]


def _mo_attributes_function():
    from meshoptimizer.simplifier import lib

    f = lib.meshopt_simplifyWithAttributes
    p_uint, p_float = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_float)
    size = ctypes.c_size_t
    f.argtypes = [p_uint, p_uint, size, p_float, size, size, p_float, size, p_float, size,
                  ctypes.POINTER(ctypes.c_ubyte), size, ctypes.c_float, ctypes.c_uint, p_float]  # fmt: skip
    f.restype = size
    return f


def peer_runners(mesh) -> dict[str, Callable[[int], tuple[np.ndarray, np.ndarray]]]:
    """Each peer as target -> (positions, triangles)."""
    import fast_simplification
    import meshoptimizer
    import pymeshlab

    points, faces = welded(mesh)
    own_pos = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    own_idx = np.ascontiguousarray(mesh.triangles, dtype=np.uint32).ravel()
    weld_pos = np.ascontiguousarray(points, dtype=np.float32)
    weld_idx = np.ascontiguousarray(faces, dtype=np.uint32).ravel()

    def mo_index_only(pos32, idx, out_pos):
        def run(target: int):
            dest = np.empty_like(idx)
            count = meshoptimizer.simplify(dest, idx, pos32, target_index_count=3 * target, target_error=1.0)
            return out_pos, dest[:count].reshape(-1, 3).astype(np.int64)

        return run

    attrs = np.ascontiguousarray(np.concatenate([mesh.uvs, mesh.normals], axis=1), dtype=np.float32)
    weights = np.array([1.0, 1.0, 0.5, 0.5, 0.5], dtype=np.float32)

    def mo_attr(target: int):
        f = _mo_attributes_function()
        dest = np.empty_like(own_idx)
        err = ctypes.c_float(0.0)
        p_uint, p_float = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_float)
        count = f(dest.ctypes.data_as(p_uint), own_idx.ctypes.data_as(p_uint), own_idx.size,
                  own_pos.ctypes.data_as(p_float), len(own_pos), 12, attrs.ctypes.data_as(p_float),
                  attrs.shape[1] * 4, weights.ctypes.data_as(p_float), len(weights), None, 3 * target,
                  1.0, 0, ctypes.byref(err))  # fmt: skip
        return mesh.positions, dest[:count].reshape(-1, 3).astype(np.int64)

    def meshlab(target: int):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(points, faces.astype(np.int32)))
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=target, optimalplacement=True, preservenormal=True
        )
        m = ms.current_mesh()
        return m.vertex_matrix(), m.face_matrix()

    def fqmr(target: int):
        return fast_simplification.simplify(points, faces, target_count=target)

    return {
        "mo": mo_index_only(weld_pos, weld_idx, points),
        "mo-seams": mo_index_only(own_pos, own_idx, mesh.positions),
        "mo-attr": mo_attr,
        "meshlab": meshlab,
        "fqmr": fqmr,
    }


INSTRUMENTS = {"vertex": {}, "area": {"samplevert": False, "sampleface": True}}


def errors(a_pos, a_tri, b_pos, b_tri, samples: int, diagonal: float) -> dict[str, tuple[float, float]]:
    """Per instrument, (Hausdorff, RMS) relative to the diagonal: pymeshlab both ways, the larger. "vertex":
    the filter's default flags (samples at the vertices: PEERS.md's instrument); "area": area samples,
    Metro's way. (A result whose vertices sit off the input surface, as optimal placement puts them,
    scores worse at its vertices than over its area; an index-only one, at 0 there.)"""
    import pymeshlab

    if len(b_tri) == 0:
        return dict.fromkeys(INSTRUMENTS, (float("inf"), float("inf")))
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(a_pos, float), np.asarray(a_tri, np.int32)))
    ms.add_mesh(pymeshlab.Mesh(np.asarray(b_pos, float), np.asarray(b_tri, np.int32)))
    out = {}
    for name, flags in INSTRUMENTS.items():
        both = [
            ms.get_hausdorff_distance(sampledmesh=i, targetmesh=1 - i, samplenum=samples, **flags)
            for i in (0, 1)
        ]
        out[name] = (max(r["max"] for r in both) / diagonal, max(r["RMS"] for r in both) / diagonal)
    return out


def cells(e: dict[str, tuple[float, float]]) -> str:
    return " ".join(f"{e[i][0] * 100:>8.3f} {e[i][1] * 100:>9.4f}" for i in INSTRUMENTS)


def ratio_of(ours: float, peer: float) -> float:
    """ours / peer; 1 when both are below a millionth of the diagonal (rounding, not shape)."""
    if peer > 1e-6:
        return ours / peer
    return 1.0 if ours <= 1e-6 else float("inf")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--models", help="comma-separated model names (default: all)")
    parser.add_argument("--ratios", default="0.5,0.25,0.1")
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--test-models", type=Path, help="folder of tools/make_test_models.py's output")
    args = parser.parse_args()
    names = [*CORPUS_MODELS, "creature", *TEST_MODELS]
    if args.models:
        names = [n.strip() for n in args.models.split(",")]
    ratios = [float(r) for r in args.ratios.split(",")]

    from meshreducer import simplify

    models = load_models(names, args.test_models)
    rows = []
    print(
        f"{'model':<14} {'ratio':>5} {'tool':<9} {'tris':>7} {'time':>8} {'H% vert':>8} {'RMS% vert':>9}"
        f" {'H% area':>8} {'RMS% area':>9}",
        flush=True,
    )
    for name, model in models.items():
        mesh = model.mesh
        diagonal = mesh.diagonal()
        runners = peer_runners(mesh)
        cache: dict[int, tuple] = {}

        def ours(target: int, model=model, mesh=mesh, diagonal=diagonal, cache=cache):
            if target not in cache:
                start = time.perf_counter()
                out = simplify(model, triangles=min(target, mesh.triangle_count), poses=None).mesh
                seconds = time.perf_counter() - start
                e = errors(
                    mesh.positions, mesh.triangles, out.positions, out.triangles, args.samples, diagonal
                )
                cache[target] = (out.triangle_count, seconds, e)
            return cache[target]

        for ratio in ratios:
            target = max(1, round(ratio * mesh.triangle_count))
            count, seconds, e = ours(target)
            print(f"{name:<14} {ratio:>5} {'ours':<9} {count:>7} {seconds * 1000:>6.0f}ms {cells(e)}")
            # for reference, not a goal peer: ours without the final fit (placement="quadric")
            start = time.perf_counter()
            plain = simplify(model, triangles=target, poses=None, placement="quadric").mesh
            plain_seconds = time.perf_counter() - start
            pe = errors(
                mesh.positions, mesh.triangles, plain.positions, plain.triangles, args.samples, diagonal
            )
            print(
                f"{name:<14} {ratio:>5} {'ours-quad':<9} {plain.triangle_count:>7} {plain_seconds * 1000:>6.0f}ms {cells(pe)}"
            )
            above = count > target + max(2, 0.01 * target)  # ours stopped above: peers asked for our count
            if above:
                print(f"{name:<14} {ratio:>5} (ours stopped at {count}; the peers are asked for {count})")
            worst = {(i, k): (0.0, "-") for i in INSTRUMENTS for k in (0, 1)}
            for peer, run in runners.items():
                try:
                    start = time.perf_counter()
                    pos, tri = run(count if above else target)
                    peer_seconds = time.perf_counter() - start
                except Exception as error:  # a peer that fails is reported, not fatal
                    print(f"{name:<14} {ratio:>5} {peer:<9} failed: {type(error).__name__}: {error}")
                    continue
                pe = errors(mesh.positions, mesh.triangles, pos, tri, args.samples, diagonal)
                note = ""
                at = e
                if len(tri) > target + max(2, 0.01 * target) and not above:
                    at = ours(len(tri))[2]
                    note = f"  (stopped above; ours at {len(tri)}: {cells(at)})"
                print(
                    f"{name:<14} {ratio:>5} {peer:<9} {len(tri):>7} {peer_seconds * 1000:>6.0f}ms {cells(pe)}{note}",
                    flush=True,
                )
                for key, (best, _) in worst.items():
                    value = ratio_of(at[key[0]][key[1]], pe[key[0]][key[1]])
                    if value > best:
                        worst[key] = (value, peer)
            rows.append((name, ratio, worst))
    print()
    print("Ratio of our error to the best peer's, at equal counts (** over the goal: H > 1.1, RMS > 1.0)")
    print("| model | ratio | H / best (vertex) | RMS / best (vertex) | H / best (area) | RMS / best (area) |")
    print("|---|---|---|---|---|---|")
    for name, ratio, worst in rows:
        line = []
        for instrument in INSTRUMENTS:
            for k, goal in ((0, 1.1), (1, 1.0)):
                value, peer = worst[(instrument, k)]
                line.append(f"{value:.2f} ({peer}){'' if value <= goal else ' **'}")
        print(f"| {name} | {ratio:.0%} | " + " | ".join(line) + " |")


if __name__ == "__main__":
    main()
