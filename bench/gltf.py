"""glTF side by side in one run: reading and writing against trimesh, reducing against gltfpack.

    python bench/gltf.py [BIG_OBJ] [--corpus DIR] [--runs N]

- read: `meshreducer.io.gltf.read` against `trimesh.load(path, force="mesh", process=False)` on the
  corpus goblin.glb (2,363 triangles, a 35-joint skin, an 800-key animation: ours reads all of it,
  trimesh the geometry only) and on the 898,752-triangle mesh of ../shared/tools/make_bigmesh.py,
  written as .glb by our writer into a temporary folder (goal: ours at least 3x faster on both);
- write: `meshreducer.io.gltf_write.write` against trimesh's exporter
  (``trimesh.Trimesh.export(path, file_type="glb")``) of the same mesh (positions, normals, triangles);
  the goblin as each reads it (ours with its skin and animation), as trimesh's content (ours without
  skin and animation), and that again with trimesh's bytes saved as ours are (atomic and fsync'd);
- reduce to half: gltfpack 1.3 (``-si 0.5 -se 1 -noq -sv``, as PEERS.md runs it; wall time of the
  process, Node start-up included) beside ``meshreducer reduce goblin.glb -o out.glb --ratio 0.5``
  (wall time of the process, and in-process the `simplify` call alone).

Times are the best of N runs (ours and the peer's alternating, so both see the same machine load) after
one warm-up run of each (numba kernels load from their cache, files enter the page cache). gltfpack is
`bench/node_modules/.bin/gltfpack` or `node bench/node_modules/gltfpack/cli.js` (``npm install
--prefix bench gltfpack@1.3``), else one on PATH; without it that row is skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from _common import SHARED, big_obj, gltfpack, gltfpack_reduce, side_by_side


def best_of(fn: Callable[[], object], runs: int) -> float:
    fn()
    best = float("inf")
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")


def meshreducer_cli() -> list[str]:
    script = Path(sys.executable).with_name("meshreducer")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "meshreducer"]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("obj", nargs="?", help="the 898,752-triangle OBJ (default: see bench/_common.py)")
    parser.add_argument("--corpus", default=str(SHARED / "corpus"))
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()

    import trimesh

    import meshreducer
    from meshreducer._atomic import atomic_write
    from meshreducer.io import gltf, gltf_write, obj

    goblin = Path(args.corpus) / "gltf-goblin-blender" / "goblin.glb"
    if not goblin.is_file():
        sys.exit(f"needs the corpus: {goblin} is absent")
    rows: list[tuple[str, str, float, str, float]] = []

    def trimesh_read(path: Path):
        return trimesh.load(path, force="mesh", process=False)

    with tempfile.TemporaryDirectory(prefix="meshreducer-gltf-") as tmp:
        out = Path(tmp)
        ours, peer = side_by_side(lambda: gltf.read(goblin), lambda: trimesh_read(goblin), args.runs)
        rows.append(("read goblin.glb (2,363 tris, skin, 800 keys)", "ours", ours, "trimesh", peer))

        big = obj.read(big_obj(args.obj))
        big_glb = out / "big.glb"
        gltf_write.write(big, big_glb)
        ours, peer = side_by_side(lambda: gltf.read(big_glb), lambda: trimesh_read(big_glb), args.runs)
        rows.append((f"read {big.mesh.triangle_count:,}-triangle glb", "ours", ours, "trimesh", peer))

        mesh = trimesh.Trimesh(
            big.mesh.positions, big.mesh.triangles, vertex_normals=big.mesh.normals, process=False
        )
        ours, peer = side_by_side(
            lambda: gltf_write.write(big, out / "ours.glb"),
            lambda: mesh.export(out / "trimesh.glb", file_type="glb"),
            args.runs,
        )
        rows.append((f"write {big.mesh.triangle_count:,}-triangle glb", "ours", ours, "trimesh", peer))
        goblin_model = gltf.read(goblin)
        g_mesh = trimesh_read(goblin)
        ours, peer = side_by_side(
            lambda: gltf_write.write(goblin_model, out / "goblin_ours.glb"),
            lambda: g_mesh.export(out / "goblin_trimesh.glb", file_type="glb"),
            args.runs,
        )
        rows.append(("write goblin.glb (ours: skin, animation too)", "ours", ours, "trimesh", peer))
        # The same content as trimesh writes (mesh, normals, uvs, material, texture: no skin, no
        # animation), and trimesh's bytes saved the way ours are (atomic, synced to the disk: an fsync
        # of the goblin's 1.3 MB cost 6 ms of our 21 here), so that the rows compare like with like.
        still = dataclasses.replace(
            goblin_model,
            mesh=dataclasses.replace(goblin_model.mesh, bone_ids=None, bone_weights=None),
            skeleton=None,
            animations=[],
        )

        def trimesh_saved() -> None:
            data = g_mesh.export(file_type="glb")
            with atomic_write(out / "goblin_trimesh_saved.glb", "wb") as f:
                f.write(data)

        ours, peer = side_by_side(
            lambda: gltf_write.write(still, out / "goblin_still.glb"),
            lambda: g_mesh.export(out / "goblin_trimesh.glb", file_type="glb"),
            args.runs,
        )
        rows.append(("write goblin, trimesh's content", "ours", ours, "trimesh", peer))
        ours, peer = side_by_side(
            lambda: gltf_write.write(still, out / "goblin_still.glb"), trimesh_saved, args.runs
        )
        rows.append(("write goblin, trimesh's content, both synced", "ours", ours, "trimesh", peer))

        simplify = best_of(lambda: meshreducer.simplify(goblin_model, ratio=0.5), args.runs)
        cli = [*meshreducer_cli(), "reduce", str(goblin), "-o", str(out / "half.glb"), "--ratio", "0.5", "-q"]
        process = best_of(lambda: run(cli), args.runs)
        packer = gltfpack()
        packed = None
        if packer:
            cmd = gltfpack_reduce(packer, goblin, out / "packed.glb", 0.5)
            packed = best_of(lambda: run(cmd), args.runs)

    print(f"best of {args.runs} runs; ratio = peer time / our time (higher is better for us)")
    print(f"{'task':<46} {'ours ms':>9} {'peer':>8} {'peer ms':>9} {'ratio':>7}")
    for name, _, ours, who, peer in rows:
        print(f"{name:<46} {ours * 1e3:9.1f} {who:>8} {peer * 1e3:9.1f} {peer / ours:6.2f}x")
    print()
    print(
        f"reduce goblin.glb to 50%: simplify() in-process {simplify * 1e3:.1f} ms, whole process {process * 1e3:.0f} ms"
    )
    if packed is None:
        print("gltfpack: not installed (npm install --prefix bench gltfpack@1.3), no peer ratio")
    else:
        print(
            f"gltfpack -si 0.5 -se 1 -noq -sv: {packed * 1e3:.0f} ms (whole process);"
            f" gltfpack / our process {packed / process:.2f}x, gltfpack / our simplify() {packed / simplify:.2f}x"
        )


if __name__ == "__main__":
    main()
