"""Simplification against the peer tools, side by side in one run.

    python bench/simplify.py [BIG_OBJ] [--only NAMES] [--skip-big] [--repeat N] [--samples N]

Cases: ../shared/corpus/bunny/bunny.obj to 10% and the 898,752-triangle mesh of
../shared/tools/make_bigmesh.py to 2% (an argument, else $MESHREDUCER_BIGMESH, else generated once into
a cache folder). Tools, each called the way its users call it (../shared/PEERS.md), on the same arrays:

    quadric        meshreducer.simplify(model, ratio=R, method="quadric")
    quadric-1core  the same on one core (quadric._cores() made to say 1: no second thread), the figure
                   beside meshoptimizer's, which runs on one
    quadric-nofit  the same with placement="quadric": the collapses' places, without the final fit
    shortest-edge  meshreducer.simplify(model, ratio=R, method="shortest-edge")
    meshoptimizer  meshoptimizer.simplify(..., target_index_count=3*T, target_error=1.0) on the mesh welded
                   by position (both inputs are welded already, so the weld is not timed)
    fqmr           fast_simplification.simplify(points, faces, target_count=T)
    meshlab        meshing_decimation_quadric_edge_collapse(targetfacenum=T, optimalplacement=True,
                   preservenormal=True) (the filter alone is timed, not the copy into the MeshSet)

Time is the best of --repeat runs after a warm-up of every tool on the bunny (numba compiles or loads its
cache). Error, two-sided (the larger direction), relative to the input's bounding-box diagonal, measured
for every tool by the same instruments:
  ML-vertex  pymeshlab get_hausdorff_distance(samplenum=N) with its default flags (vertex samples): the
             instrument of PEERS.md's figures and of the issue's goals;
  ML-area    the same filter with sampleface=True, samplevert=False (area samples, Metro's way);
  ours       meshreducer.metrics.surface_distance(samples=N) (area samples + vertices).
Ratios: error / MeshLab QECD's error (ML-vertex Hausdorff and RMS), time / meshoptimizer's time.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _common import BUNNY, big_obj

TOOLS = ("quadric", "quadric-1core", "quadric-nofit", "shortest-edge", "meshoptimizer", "fqmr", "meshlab")


def load(path: Path):
    """The model via meshreducer.load; trimesh + a Mesh if our OBJ reader fails."""
    import meshreducer

    try:
        return meshreducer.load(path)
    except Exception as error:  # the reader is young; the benchmark is about simplification
        print(f"meshreducer.load({path.name}) failed ({error}); using trimesh", file=sys.stderr)
        import trimesh

        from meshreducer.model import Material, Mesh, Model

        t = trimesh.load(path, force="mesh", process=False)
        n = len(t.vertices)
        mesh = Mesh(t.vertices, np.zeros((n, 3)), np.zeros((n, 2)), t.faces, np.zeros(len(t.faces)))
        return Model(mesh=mesh, materials=[Material("default")])


def welded(positions: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from meshreducer.geometry import weld_rows

    point_of, first = weld_rows(positions)
    return positions[first], point_of[triangles]


def make_runners(model, target: int, ratio: float) -> dict[str, Callable[[], tuple[np.ndarray, np.ndarray]]]:
    """Each tool as a function returning (positions, triangles) of its result."""
    import fast_simplification
    import meshoptimizer
    import pymeshlab

    from meshreducer import simplify

    mesh = model.mesh
    points, faces = welded(mesh.positions, mesh.triangles)
    points32 = np.ascontiguousarray(points, dtype=np.float32)
    indices = np.ascontiguousarray(faces, dtype=np.uint32).ravel()

    def ours(method: str, one_core: bool = False, **options):
        def run():
            from meshreducer.simplify import quadric

            cores = quadric._cores
            if one_core:
                quadric._cores = lambda: 1
            try:
                out = simplify(model, ratio=ratio, method=method, **options).mesh
            finally:
                quadric._cores = cores
            return out.positions, out.triangles

        return run

    def meshopt():
        dest = np.empty_like(indices)
        count = meshoptimizer.simplify(
            dest, indices, points32, target_index_count=3 * target, target_error=1.0
        )
        return points, dest[:count].reshape(-1, 3).astype(np.int64)

    def fqmr():
        v, f = fast_simplification.simplify(points, faces, target_count=target)
        return v, f

    def meshlab():
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(points, faces.astype(np.int32)))
        start = time.perf_counter()
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=target, optimalplacement=True, preservenormal=True
        )
        meshlab.filter_seconds = time.perf_counter() - start
        m = ms.current_mesh()
        return m.vertex_matrix(), m.face_matrix()

    return {
        "quadric": ours("quadric"),
        "quadric-1core": ours("quadric", one_core=True),
        "quadric-nofit": ours("quadric", placement="quadric"),
        "shortest-edge": ours("shortest-edge"),
        "meshoptimizer": meshopt,
        "fqmr": fqmr,
        "meshlab": meshlab,
    }


def timed(name: str, run: Callable, repeat: int):
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = run()
        seconds = time.perf_counter() - start
        if name == "meshlab":
            seconds = run.filter_seconds
        best = min(best, seconds)
    return best, result


def meshlab_errors(a_pos, a_tri, b_pos, b_tri, samples: int, diagonal: float) -> dict[str, float]:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(a_pos, float), np.asarray(a_tri, np.int32)))
    ms.add_mesh(pymeshlab.Mesh(np.asarray(b_pos, float), np.asarray(b_tri, np.int32)))
    out = {}
    for label, flags in (("v", {}), ("a", {"samplevert": False, "sampleface": True})):
        both = [
            ms.get_hausdorff_distance(sampledmesh=i, targetmesh=1 - i, samplenum=samples, **flags)
            for i in (0, 1)
        ]
        out[f"H_{label}"] = max(r["max"] for r in both) / diagonal
        out[f"R_{label}"] = max(r["RMS"] for r in both) / diagonal
    return out


def our_errors(model, b_pos, b_tri, samples: int) -> dict[str, float]:
    from meshreducer.metrics import surface_distance
    from meshreducer.model import Mesh

    n = len(b_pos)
    b = Mesh(b_pos, np.zeros((n, 3)), np.zeros((n, 2)), b_tri, np.zeros(len(b_tri)))
    r = surface_distance(model.mesh, b, samples=samples)
    return {"H_o": r["hausdorff_rel"], "R_o": r["rms_rel"]}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("obj", nargs="?", help="the 898,752-triangle OBJ (default: see above)")
    parser.add_argument("--only", help=f"comma-separated tools among {', '.join(TOOLS)}")
    parser.add_argument("--skip-big", action="store_true", help="only the corpus bunny")
    parser.add_argument("--repeat", type=int, default=1, help="timed runs per tool (best is kept)")
    parser.add_argument("--samples", type=int, default=200_000, help="samples each way for the errors")
    args = parser.parse_args()
    tools = TOOLS if not args.only else tuple(t.strip() for t in args.only.split(","))
    unknown = set(tools) - set(TOOLS)
    if unknown:
        parser.error(f"unknown tools {sorted(unknown)}; choose among {', '.join(TOOLS)}")

    cases = [("bunny 10%", BUNNY, 0.10)]
    if not args.skip_big:
        cases.append(("900k 2%", big_obj(args.obj), 0.02))
    models = {name: load(path) for name, path, _ in cases}

    warm = make_runners(models["bunny 10%"], models["bunny 10%"].mesh.triangle_count // 10, 0.10)
    for name in tools:
        try:
            warm[name]()
        except Exception as error:
            print(f"warm-up of {name} failed: {type(error).__name__}: {error}", file=sys.stderr)

    header = (
        f"{'case':<10} {'tool':<14} {'tris out':>8} {'time':>9} {'Mtri/s':>7} "
        f"{'H% ML-v':>8} {'RMS% ML-v':>9} {'H% ML-a':>8} {'RMS% ML-a':>9} {'H% ours':>8} {'RMS% ours':>9} "
        f"{'H/ML':>5} {'RMS/ML':>6} {'t/mopt':>7}"
    )
    print(header)
    print("-" * len(header))
    for case, _, ratio in cases:
        model = models[case]
        mesh = model.mesh
        target = round(ratio * mesh.triangle_count)
        runners = make_runners(model, target, ratio)
        diagonal = mesh.diagonal()
        rows = {}
        for name in tools:
            try:
                seconds, (pos, tri) = timed(name, runners[name], args.repeat)
            except Exception as error:
                print(f"{case:<10} {name:<14} failed: {type(error).__name__}: {error}")
                continue
            errors = meshlab_errors(mesh.positions, mesh.triangles, pos, tri, args.samples, diagonal)
            errors.update(our_errors(model, np.asarray(pos, float), np.asarray(tri), args.samples))
            rows[name] = (len(tri), seconds, errors)
        ref_error = rows.get("meshlab", (0, 0, None))[2]
        ref_time = rows.get("meshoptimizer", (0, None, None))[1]
        for name, (count, seconds, e) in rows.items():
            h_ratio = f"{e['H_v'] / ref_error['H_v']:5.2f}" if ref_error else "    -"
            r_ratio = f"{e['R_v'] / ref_error['R_v']:6.2f}" if ref_error else "     -"
            t_ratio = f"{seconds / ref_time:7.2f}" if ref_time else "      -"
            print(
                f"{case:<10} {name:<14} {count:>8} {seconds * 1000:>7.0f}ms {mesh.triangle_count / seconds / 1e6:>7.2f} "
                f"{e['H_v'] * 100:>8.3f} {e['R_v'] * 100:>9.4f} {e['H_a'] * 100:>8.3f} {e['R_a'] * 100:>9.4f} "
                f"{e['H_o'] * 100:>8.3f} {e['R_o'] * 100:>9.4f} {h_ratio} {r_ratio} {t_ratio}",
                flush=True,
            )


if __name__ == "__main__":
    main()
