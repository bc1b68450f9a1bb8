"""Build a dense skinned character for the pose-aware timing goal (issue 11: a 100k-triangle skinned mesh
simplified with its poses in at most 5 s), as a Source reference SMD that plays the goblin's animation:

    python tools/make_skinned_mesh.py OUT.smd [--triangles 100000] [--corpus DIR]
    meshreducer reduce OUT.smd --anim CORPUS/source-goblin/Goblin_Anim.smd -o lod.smd --ratio 0.1

The corpus goblin (2,363 triangles, 35 bones, up to 3 links a vertex) is split 1-to-4 until it has at
least the triangles asked for (three times: 151,232): every edge gets a midpoint whose position, normal,
uv and bone weights are its ends' averaged (the 3 heaviest bones kept, rescaled to sum to 1, as Source
allows). With fewer triangles asked, meshoptimizer (index-only, uv seams kept: every vertex keeps its
blended weights) then brings it to that count, so the mesh is irregular as a sculpted one is, not a
perfect subdivision. Deterministic: the same file on every machine. Nothing of the goblin is stored in the
repository; it is read from the corpus (MESHREDUCER_CORPUS, else ../shared/corpus).

`dense_goblin(model, triangles)` gives the same model in memory (bench/lod.py uses it).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CORPUS = Path(os.environ.get("MESHREDUCER_CORPUS", ROOT.parent / "shared" / "corpus"))
LINKS = 3  # Source's most bones per vertex


def subdivided(model, times: int):
    """The model with every triangle split in four `times` times (module docstring)."""
    from meshreducer.model import Mesh

    mesh = model.mesh
    bones = len(model.skeleton)
    pos, nrm, uv, tri = mesh.positions, mesh.normals, mesh.uvs, mesh.triangles
    dense = np.zeros((len(pos), bones))
    np.add.at(
        dense,
        (np.repeat(np.arange(len(pos)), mesh.influences), mesh.bone_ids.ravel()),
        mesh.bone_weights.ravel(),
    )
    mats = mesh.material_ids
    for _ in range(times):
        edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = len(pos) + inverse.reshape(3, -1).T  # (M, 3): midpoints of edges 01, 12, 20
        a, b = unique[:, 0], unique[:, 1]
        pos = np.concatenate([pos, (pos[a] + pos[b]) / 2])
        n = nrm[a] + nrm[b]
        nrm = np.concatenate([nrm, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)])
        uv = np.concatenate([uv, (uv[a] + uv[b]) / 2])
        dense = np.concatenate([dense, (dense[a] + dense[b]) / 2])
        t0, t1, t2 = tri.T
        m01, m12, m20 = mid.T
        tri = np.concatenate(
            [np.stack(x, 1) for x in ((t0, m01, m20), (m01, t1, m12), (m20, m12, t2), (m01, m12, m20))]
        )
        mats = np.tile(mats, 4)
    ids = np.argsort(-dense, axis=1, kind="stable")[:, :LINKS]
    w = np.take_along_axis(dense, ids, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    return model.with_mesh(Mesh(pos, nrm, uv, tri, mats, np.where(w > 0, ids, 0), w))


def dense_goblin(model, triangles: int):
    """`model` (the corpus goblin) subdivided to at least `triangles`, then brought to that count by
    meshoptimizer's index-only simplification (module docstring)."""
    import meshoptimizer

    from meshreducer.model import Mesh

    times = 0
    while model.mesh.triangle_count * 4**times < triangles:
        times += 1
    big = subdivided(model, times)
    mesh = big.mesh
    if mesh.triangle_count == triangles:
        return big
    indices = np.ascontiguousarray(mesh.triangles, np.uint32).ravel()
    dest = np.empty_like(indices)
    count = meshoptimizer.simplify(
        dest, indices, np.ascontiguousarray(mesh.positions, np.float32), target_index_count=3 * triangles,
        target_error=1.0,
    )  # fmt: skip
    kept = dest[:count].reshape(-1, 3).astype(np.int64)
    # each output triangle's material: that of an input triangle at its first corner
    material_at = np.zeros(len(mesh.positions), np.int64)
    material_at[mesh.triangles[:, 0]] = mesh.material_ids
    used, compact = np.unique(kept, return_inverse=True)
    out = Mesh(
        mesh.positions[used],
        mesh.normals[used],
        mesh.uvs[used],
        compact.reshape(-1, 3),
        material_at[kept[:, 0]],
        mesh.bone_ids[used],
        mesh.bone_weights[used],
    )
    return big.with_mesh(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="the reference SMD to write")
    parser.add_argument("--triangles", type=int, default=100_000)
    parser.add_argument("--corpus", type=Path, default=CORPUS)
    args = parser.parse_args()
    import meshreducer

    goblin = args.corpus / "source-goblin" / "Goblin_Reference.smd"
    if not goblin.is_file():
        sys.exit(f"{goblin} not found (give --corpus or set MESHREDUCER_CORPUS)")
    model = dense_goblin(meshreducer.load(goblin), args.triangles)
    meshreducer.save(model, args.out, flavor="source")
    mesh = model.mesh
    print(
        f"{args.out}: {mesh.triangle_count:,} triangles, {mesh.vertex_count:,} vertices, {len(model.skeleton)} bones"
    )


if __name__ == "__main__":
    main()
