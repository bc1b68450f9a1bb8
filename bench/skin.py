"""Skinning throughput, in skinned vertices x frames per second, on ONE core.

    python bench/skin.py [--corpus ../shared/corpus] [--vertices 1000000] [--repeat 5]

Cases: a synthetic mesh (1,000,000 vertices, 3 weighted links each, 40 bones) and the goblin
(Goblin_Reference.smd + Goblin_Anim.smd, all 800 frames). Methods, measured side by side in this run:
- python: a plain per-vertex Python loop (timed on a small subset of vertices and extrapolated: said so);
- numpy: gather the link matrices, blend them with einsum, apply with einsum (vectorised, no kernel);
- numba: meshreducer.anim.skin / skin_batch / bake_model (the library's kernels).
Times are the best of --repeat runs. "cpu" is the thread's CPU time (fair on a machine shared with other
jobs), "wall" the elapsed time. BLAS and numba are held to one thread.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import meshreducer  # noqa: E402
from meshreducer import anim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def measure(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Best (wall, cpu) seconds of `repeat` calls, after one warm-up call (numba compiles on first use)."""
    fn()
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.thread_time()
        fn()
        cpus.append(time.thread_time() - c)
        walls.append(time.perf_counter() - w)
    return min(walls), min(cpus)


def python_loop(positions, normals, bone_ids, bone_weights, matrices):
    """The textbook per-vertex loop (as the 2017 program did it), one frame."""
    n = len(positions)
    out_p = np.empty((n, 3))
    out_n = np.empty((n, 3))
    top = matrices[:, :3, :]
    for v in range(n):
        m = np.zeros((3, 4))
        for j in range(bone_ids.shape[1]):
            m += bone_weights[v, j] * top[bone_ids[v, j]]
        m /= bone_weights[v].sum()
        out_p[v] = m[:, :3] @ positions[v] + m[:, 3]
        nn = m[:, :3] @ normals[v]
        out_n[v] = nn / np.linalg.norm(nn)
    return out_p, out_n


def numpy_skin(positions, normals, bone_ids, bone_weights, matrices):
    """Gather-and-einsum: (N, K, 3, 4) link matrices blended to (N, 3, 4), then applied."""
    w = bone_weights / bone_weights.sum(axis=1, keepdims=True)
    blended = np.einsum("nk,nkij->nij", w, matrices[:, :3, :][bone_ids])
    out_p = np.einsum("nij,nj->ni", blended[:, :, :3], positions) + blended[:, :, 3]
    out_n = np.einsum("nij,nj->ni", blended[:, :, :3], normals)
    out_n /= np.linalg.norm(out_n, axis=1, keepdims=True)
    return out_p, out_n


def numpy_positions(positions, bone_ids, bone_weights, matrices):
    w = bone_weights / bone_weights.sum(axis=1, keepdims=True)
    blended = np.einsum("nk,nkij->nij", w, matrices[:, :3, :][bone_ids])
    return np.einsum("nij,nj->ni", blended[:, :, :3], positions) + blended[:, :, 3]


class Table:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, float, float, str]] = []

    def add(self, case: str, method: str, work: float, times: tuple[float, float], note: str = "") -> float:
        wall, cpu = times
        self.rows.append((case, method, work / cpu, work / wall, note))
        return work / cpu

    def print(self) -> None:
        print(f"\n{'case':<28} {'method':<44} {'M/s cpu':>9} {'M/s wall':>9}  note")
        for case, method, cpu_rate, wall_rate, note in self.rows:
            print(f"{case:<28} {method:<44} {cpu_rate / 1e6:9.2f} {wall_rate / 1e6:9.2f}  {note}")


def synthetic(n: int, bones: int = 40, links: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(n, 3)) * 10
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    bone_ids = rng.integers(0, bones, (n, links)).astype(np.int32)
    bone_weights = rng.dirichlet(np.ones(links), n)
    frames = 4
    matrices = anim.local_matrices(
        rng.normal(size=(frames, bones, 3)), rng.uniform(-3, 3, (frames, bones, 3))
    )
    return positions, normals, bone_ids, bone_weights, matrices


def bench_synthetic(table: Table, n: int, repeat: int, subset: int) -> dict[str, float]:
    p, nrm, ids, w, mats = synthetic(n)
    case = f"synthetic {n:,} v, K=3"
    one = mats[0]
    rates = {}
    small = slice(0, subset)
    t = measure(lambda: python_loop(p[small], nrm[small], ids[small], w[small], one), 1)
    rates["python"] = table.add(
        case, "python per-vertex loop, pos+normals", subset, t, f"{subset:,} v, extrapolated"
    )
    rates["numpy"] = table.add(
        case, "numpy gather+einsum, pos+normals", n, measure(lambda: numpy_skin(p, nrm, ids, w, one), repeat)
    )
    out64 = (np.empty((n, 3)), np.empty((n, 3)))
    rates["numba"] = table.add(
        case,
        "numba anim.skin, pos+normals, float64 out",
        n,
        measure(lambda: anim.skin(p, nrm, ids, w, one, out=out64), repeat),
    )
    out32 = (np.empty((n, 3), np.float32), np.empty((n, 3), np.float32))
    table.add(
        case,
        "numba anim.skin, pos+normals, float32 out",
        n,
        measure(lambda: anim.skin(p, nrm, ids, w, one, out=out32), repeat),
    )
    batch = np.empty((len(mats), n, 3))
    rates["numba batch"] = table.add(
        case,
        f"numba anim.skin_batch, positions, {len(mats)} frames",
        n * len(mats),
        measure(lambda: anim.skin_batch(p, ids, w, mats, out=batch), repeat),
    )
    table.add(
        case,
        "numpy gather+einsum, positions, per frame",
        n,
        measure(lambda: numpy_positions(p, ids, w, one), repeat),
    )
    # the kernels agree with the numpy reference
    np.testing.assert_allclose(out64[0], numpy_skin(p, nrm, ids, w, one)[0], atol=1e-9)
    return rates


def bench_goblin(table: Table, corpus: Path, repeat: int) -> dict[str, float] | None:
    ref, anim_file = corpus / "source-goblin/Goblin_Reference.smd", corpus / "source-goblin/Goblin_Anim.smd"
    if not ref.is_file():
        print(f"goblin: {ref} not found, skipped")
        return None
    try:
        model = meshreducer.load(ref, animations=[anim_file])
    except NotImplementedError:
        print("goblin: the SMD reader is not written yet, skipped")
        return None
    a = model.animations[0]
    mesh = model.mesh
    n, f = mesh.vertex_count, a.frame_count
    case = f"goblin {n:,} v x {f} frames, K={mesh.influences}"
    frames = np.arange(f, dtype=float)
    p, nrm, ids, w = mesh.positions, mesh.normals, mesh.bone_ids, mesh.bone_weights
    matrices = anim.pose_model(model, a, frame=frames)  # (F, B, 4, 4)
    rates = {}
    sub = 2
    t = measure(lambda: [python_loop(p, nrm, ids, w, matrices[i]) for i in range(sub)], 1)
    rates["python"] = table.add(
        case, "python per-vertex loop, pos+normals", n * sub, t, f"{sub} frames, extrapolated"
    )
    rates["numpy"] = table.add(
        case,
        "numpy gather+einsum, pos+normals, per frame",
        n * f,
        measure(lambda: [numpy_skin(p, nrm, ids, w, m) for m in matrices], repeat),
    )
    rates["numba"] = table.add(
        case,
        "numba anim.skin, pos+normals, per frame",
        n * f,
        measure(lambda: [anim.skin(p, nrm, ids, w, m) for m in matrices], repeat),
    )
    rates["numba batch"] = table.add(
        case,
        "numba anim.skin_batch, positions, 800 frames",
        n * f,
        measure(lambda: anim.skin_batch(p, ids, w, matrices), repeat),
    )
    rates["bake"] = table.add(
        case,
        "bake_model (poses + skinning), 800 frames",
        n * f,
        measure(lambda: anim.bake_model(model, a, None, frames=frames), repeat),
    )
    table.add(
        case,
        "skin_model per frame (poses + skinning)",
        n * f,
        measure(lambda: [anim.skin_model(model, a, None, frame=i) for i in range(f)], max(1, repeat // 2)),
        "the viewer's path",
    )
    table.add(
        case,
        "anim.pose_model only, 800 frames",
        n * f,
        measure(lambda: anim.pose_model(model, a, frame=frames), repeat),
        "(rate in vertex-frames)",
    )
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--corpus", type=Path, default=ROOT.parent / "shared" / "corpus")
    parser.add_argument("--vertices", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--python-subset", type=int, default=5_000, help="vertices the Python loop is timed on"
    )
    args = parser.parse_args()

    table = Table()
    synth = bench_synthetic(table, args.vertices, args.repeat, args.python_subset)
    goblin = bench_goblin(table, args.corpus, args.repeat)
    table.print()

    print("\nratios (cpu time):")
    for name, rates in (("synthetic", synth), ("goblin", goblin)):
        if rates is None:
            continue
        for method in ("numba", "numba batch", "bake"):
            if method in rates:
                print(
                    f"  {name:<10} {method:<12} {rates[method] / rates['python']:8.0f}x python loop"
                    f"  {rates[method] / rates['numpy']:6.1f}x numpy"
                )
    goal = synth["numba"] / 1e6
    print(
        f"\ngoal: >= 50 M skinned vertices/s on one core (1M mesh, K=3, positions+normals): {goal:.1f} M/s cpu"
    )


if __name__ == "__main__":
    main()
