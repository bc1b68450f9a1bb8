"""LODs of animated characters judged in motion: ours (pose-aware and bind-only) against the peers.

    python bench/lod.py [--frames N] [--samples N] [--only CASES] [--skip-speed]

Cases (../shared/corpus, and the built-in sample): the Source goblin (reference + its 800-frame
animation), the GoldSrc dwarf (reference + run), the sample creature (its walk), and the goblin as
Blender wrote it in glTF (goblin.glb, for gltfpack). Ratios 50%, 25%, 10% of the triangles.

Tools, each run the way its users run it (../shared/PEERS.md):
    ours           meshreducer.simplify(model, ratio=R) (poses "auto": frames covering the animation)
    ours-bind      the same with poses=None (the bind pose only)
    mo-welded      meshoptimizer.simplify on the mesh welded by position (index-only: the output reuses
                   input vertices, so their weights are exact), target_error=1.0
    mo-seams       meshoptimizer.simplify on the unwelded vertices (uv seams kept)
    mo-attributes  meshopt_simplifyWithAttributes on the unwelded vertices, uv weight 1, normal 0.5
    gltfpack       npx gltfpack -si R -se 1 -noq -sv (goblin.glb only; read back with our reader)

Error: for every result, both models are skinned at the same frames (N evenly spaced frames of each
animation, --frames) and compared with meshreducer.metrics.posed_distance (area samples + vertices,
two-sided, relative to LOD0's bind-pose diagonal). Printed per tool: the worst frame's Hausdorff and the
worst frame's RMS; then ours against the best of ours-bind, mo-seams, mo-attributes and gltfpack (the
issue's list; mo-welded, which tears uv seams apart, is shown for reference): the goals are RMS <= 0.9x
and Hausdorff <= 1.0x.

Speed (unless --skip-speed): pose-aware against bind-only reduce of the goblin with its 800 frames
(in-process, warm, alternating, median of 9; goal <= 3x), and pose-aware reduces of a 100,000- and a
151,232-triangle skinned goblin made by tools/make_skinned_mesh.py (goal <= 5 s).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import SHARED, gltfpack_reduce

CORPUS = Path(os.environ.get("MESHREDUCER_CORPUS", SHARED / "corpus"))  # as tests/conftest.py

RATIOS = (0.5, 0.25, 0.1)
# the issue's goal is against these; mo-welded (which tears uv seams) is printed for reference only
GOAL_PEERS = ("ours-bind", "mo-seams", "mo-attributes", "gltfpack")
GLTFPACK = Path(__file__).resolve().parent / "node_modules" / ".bin" / "gltfpack"


def cases(only: set[str] | None) -> dict:
    import meshreducer
    from meshreducer import sample

    out = {}

    def want(name: str) -> bool:
        return only is None or name in only

    goblin = CORPUS / "source-goblin"
    if want("goblin"):
        out["goblin"] = meshreducer.load(
            goblin / "Goblin_Reference.smd", animations=[goblin / "Goblin_Anim.smd"]
        )
    if want("dwarf"):
        dwarf = CORPUS / "goldsrc-dwarf"
        out["dwarf"] = meshreducer.load(dwarf / "ref.SMD", animations=[dwarf / "run.SMD"])
    if want("sample"):
        out["sample"] = sample.load()
    glb = CORPUS / "gltf-goblin-blender" / "goblin.glb"
    if want("goblin-glb") and glb.is_file():
        try:
            out["goblin-glb"] = meshreducer.load(glb)
        except Exception as error:  # before the glTF reader lands
            print(f"goblin.glb skipped: {error}", file=sys.stderr)
    return out


def index_only(model, positions, triangles, links_of):
    """A model over `positions` (with each one's source vertex `links_of`) and new `triangles`."""
    from meshreducer.model import Mesh

    mesh = model.mesh
    sub = Mesh(
        positions,
        mesh.normals[links_of],
        mesh.uvs[links_of],
        triangles,
        np.zeros(len(triangles)),
        mesh.bone_ids[links_of],
        mesh.bone_weights[links_of],
    )
    # material of each output triangle: that of an input triangle sharing its first vertex's source
    first_tri = np.full(len(mesh.positions), 0, np.int64)
    first_tri[mesh.triangles[:, 0]] = np.arange(mesh.triangle_count)
    sub.material_ids = (
        mesh.material_ids[first_tri[links_of[triangles[:, 0]]]] if len(triangles) else sub.material_ids
    )
    return model.with_mesh(sub)


def meshopt_runs(model, ratio: float) -> dict:
    import meshoptimizer
    from meshoptimizer.simplifier import lib

    from meshreducer.geometry import weld_rows

    mesh = model.mesh
    target = 3 * max(1, round(ratio * mesh.triangle_count))
    runs = {}

    point_of, first = weld_rows(mesh.positions)
    points = np.ascontiguousarray(mesh.positions[first], np.float32)
    welded = np.ascontiguousarray(point_of[mesh.triangles], np.uint32).ravel()
    dest = np.empty_like(welded)
    n = meshoptimizer.simplify(dest, welded, points, target_index_count=target, target_error=1.0)
    runs["mo-welded"] = index_only(model, mesh.positions[first], dest[:n].reshape(-1, 3), first)

    indices = np.ascontiguousarray(mesh.triangles, np.uint32).ravel()
    positions = np.ascontiguousarray(mesh.positions, np.float32)
    dest = np.empty_like(indices)
    n = meshoptimizer.simplify(dest, indices, positions, target_index_count=target, target_error=1.0)
    every = np.arange(mesh.vertex_count)
    runs["mo-seams"] = index_only(model, mesh.positions, dest[:n].reshape(-1, 3), every)

    f = lib.meshopt_simplifyWithAttributes
    size, fp = ctypes.c_size_t, ctypes.POINTER(ctypes.c_float)
    up = ctypes.POINTER(ctypes.c_uint)
    f.argtypes = [up, up, size, fp, size, size, fp, size, fp, size, ctypes.POINTER(ctypes.c_ubyte), size,
                  ctypes.c_float, ctypes.c_uint, fp]  # fmt: skip
    f.restype = size
    attributes = np.ascontiguousarray(np.concatenate([mesh.uvs, mesh.normals], axis=1), np.float32)
    weights = np.array([1.0, 1.0, 0.5, 0.5, 0.5], np.float32)
    dest = np.empty_like(indices)
    n = f(
        dest.ctypes.data_as(up), indices.ctypes.data_as(up), len(indices), positions.ctypes.data_as(fp),
        len(positions), 12, attributes.ctypes.data_as(fp), 20, weights.ctypes.data_as(fp), 5, None,
        target, 1.0, 0, None,
    )  # fmt: skip
    runs["mo-attributes"] = index_only(model, mesh.positions, dest[:n].reshape(-1, 3), every)
    return runs


def gltfpack_run(ratio: float):
    import meshreducer

    if not GLTFPACK.exists():
        if shutil.which("npm") is None:
            return None
        subprocess.run(["npm", "install", "--prefix", str(GLTFPACK.parents[2]), "gltfpack@1.3"], check=True,
                       capture_output=True)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.glb"
        src = CORPUS / "gltf-goblin-blender" / "goblin.glb"
        subprocess.run(gltfpack_reduce([str(GLTFPACK)], src, out, ratio), check=True, capture_output=True)
        return meshreducer.load(out)


def worst(model, candidate, frames: int, samples: int) -> tuple[float, float]:
    from meshreducer.metrics import posed_distance

    d = posed_distance(model, candidate, frames=frames, samples=samples)
    return max(r["hausdorff_rel"] for r in d["frames"]), max(r["rms_rel"] for r in d["frames"])


def quality(frames: int, samples: int, only: set[str] | None) -> None:
    from meshreducer import simplify

    print(
        f"posed error: worst of {frames} frames per animation, {samples:,} samples per surface; % of diagonal"
    )
    print(f"{'case':<11}{'kept':>5}  {'tool':<14}{'tris':>6}  {'Hausdorff':>9}  {'RMS':>7}")
    for name, model in cases(only).items():
        for ratio in RATIOS:
            results = {
                "ours": simplify(model, ratio=ratio),
                "ours-bind": simplify(model, ratio=ratio, poses=None),
                **meshopt_runs(model, ratio),
            }
            if name == "goblin-glb":
                packed = gltfpack_run(ratio)
                if packed is not None:
                    results["gltfpack"] = packed
            figures = {tool: worst(model, m, frames, samples) for tool, m in results.items()}
            for tool, (h, r) in figures.items():
                tris = results[tool].mesh.triangle_count
                print(f"{name:<11}{ratio:>5.0%}  {tool:<14}{tris:>6}  {100 * h:>8.3f}%  {100 * r:>6.3f}%")
            peers = {t: f for t, f in figures.items() if t in GOAL_PEERS}
            best_h = min(h for h, _ in peers.values())
            best_r = min(r for _, r in peers.values())
            h, r = figures["ours"]
            print(
                f"{'':<16}ours / best peer: Hausdorff {h / best_h:.2f}x (goal <= 1.0), RMS {r / best_r:.2f}x (goal <= 0.9)"
            )


def speed(runs: int = 9) -> None:
    import statistics

    import meshreducer
    from meshreducer import simplify

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from make_skinned_mesh import dense_goblin, subdivided

    goblin = CORPUS / "source-goblin"
    model = meshreducer.load(goblin / "Goblin_Reference.smd", animations=[goblin / "Goblin_Anim.smd"])
    simplify(model, ratio=0.5)  # warm-up: kernels compiled or loaded
    simplify(model, ratio=0.5, poses=None)
    times: dict[str, list[float]] = {"bind-only": [], "pose-aware": []}
    for _ in range(runs):  # alternating, so both see the same machine load
        for label, poses in (("bind-only", None), ("pose-aware", "auto")):
            start = time.perf_counter()
            simplify(model, ratio=0.25, poses=poses)
            times[label].append(time.perf_counter() - start)
    bind, aware = (statistics.median(times[k]) for k in ("bind-only", "pose-aware"))
    print(
        f"goblin to 25%, 800-frame animation, median of {runs} alternating: bind-only {bind:.4f} s, "
        f"pose-aware {aware:.4f} s: {aware / bind:.2f}x (goal <= 3x)"
    )
    for big in (dense_goblin(model, 100_000), subdivided(model, 3)):
        simplify(big, ratio=0.5, poses=None)  # warm-up: the large-mesh kernels (two spans, ...)
        seconds = []
        for _ in range(3):
            start = time.perf_counter()
            simplify(big, ratio=0.1)
            seconds.append(time.perf_counter() - start)
        print(
            f"{big.mesh.triangle_count:,}-triangle skinned goblin (tools/make_skinned_mesh.py) to 10%, "
            f"pose-aware, median of 3: {statistics.median(seconds):.2f} s (goal <= 5 s)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=32)
    parser.add_argument("--samples", type=int, default=20_000)
    parser.add_argument("--only", help="comma-separated cases: goblin, dwarf, sample, goblin-glb")
    parser.add_argument("--skip-speed", action="store_true")
    args = parser.parse_args()
    only = set(args.only.split(",")) if args.only else None
    quality(args.frames, args.samples, only)
    if not args.skip_speed:
        speed()


if __name__ == "__main__":
    main()
