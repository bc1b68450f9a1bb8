"""Reading speed against the peer readers, side by side in one run.

    python bench/read.py [BIG_OBJ] [--corpus DIR] [--runs N]

SMD: our `smd.read` (references) and `smd.read_animation` (animations) against
`srctools.smd.Mesh.parse_smd(open(path, 'rb'))` on the same files: the Source goblin (reference and
800-frame animation) and the GoldSrc dwarf (reference and run). Goal: at least 10x faster than
srctools' compiled build; the script says whether its compiled modules are the ones in use
(`srctools.smd` does its arithmetic in `srctools.math`, compiled as `srctools._math`; the tokenizer is
`srctools._tokenizer`). The corpus is --corpus, else $MESHREDUCER_CORPUS, else ../shared/corpus.
OBJ: our `obj.read` against `trimesh.load(path, force='mesh', process=False)` on the 898,752-triangle
mesh of ../shared/tools/make_bigmesh.py (goal: at least as fast). The mesh is taken from BIG_OBJ,
else $MESHREDUCER_BIGMESH, else generated once into a cache folder.
Times are the best of N runs, ours and the peer's alternating so that both see the same machine load,
after one warm-up run of every reader (numba compiles or loads its cache).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
from pathlib import Path

from _common import SHARED, big_obj, side_by_side


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("obj", nargs="?", help="the 898,752-triangle OBJ (default: see above)")
    parser.add_argument("--corpus", default=os.environ.get("MESHREDUCER_CORPUS", str(SHARED / "corpus")))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--smd-only", action="store_true", help="skip the OBJ comparison")
    args = parser.parse_args()

    import srctools.math
    import srctools.smd
    import srctools.tokenizer
    import trimesh

    from meshreducer.io import obj, smd

    compiled_math = srctools.math.Vec is not srctools.math.Py_Vec
    compiled_tokenizer = srctools.tokenizer.Tokenizer is not srctools.tokenizer.Py_Tokenizer
    version = importlib.metadata.version("srctools")
    print(
        f"srctools {version}: compiled math {'loaded' if compiled_math else 'NOT loaded (pure Python)'}, "
        f"compiled tokenizer {'loaded' if compiled_tokenizer else 'NOT loaded (pure Python)'}"
    )

    def srctools_read(path: Path):
        with open(path, "rb") as f:
            return srctools.smd.Mesh.parse_smd(f)

    corpus = Path(args.corpus)
    pairs = [
        ("Goblin_Reference.smd (2,363 tris)", corpus / "source-goblin/Goblin_Reference.smd", smd.read),
        ("Goblin_Anim.smd (800 frames)", corpus / "source-goblin/Goblin_Anim.smd", smd.read_animation),
        ("dwarf ref.SMD (1,896 tris)", corpus / "goldsrc-dwarf/ref.SMD", smd.read),
        ("dwarf run.SMD (13 frames)", corpus / "goldsrc-dwarf/run.SMD", smd.read_animation),
    ]
    rows: list[tuple[str, float | None, float, str]] = []
    for k, (name, path, ours) in enumerate(pairs):
        t, p = side_by_side(
            lambda ours=ours, path=path: ours(path), lambda path=path: srctools_read(path), args.runs
        )
        rows.append((name, t, p, "srctools"))
        if k % 2 == 1:  # after each model's animation: the model's reference + animation
            (_, t_ref, p_ref, _), (_, t_anim, p_anim, _) = rows[-2:]
            rows.append(("  reference + animation", t_ref + t_anim, p_ref + p_anim, "srctools"))

    t_obj: float | None = None
    if not args.smd_only:
        path = big_obj(args.obj)

        def trimesh_read():
            return trimesh.load(path, force="mesh", process=False)

        try:
            t_obj, p_obj = side_by_side(lambda: obj.read(path), trimesh_read, args.runs)
        except NotImplementedError:
            t_obj, p_obj = None, side_by_side(trimesh_read, trimesh_read, 1)[0]
        rows.append((f"{path.name} (898,752 tris)", t_obj, p_obj, "trimesh"))

    print(f"best of {args.runs} runs; ratio = peer time / our time (higher is better for us)")
    print(f"{'input':<38} {'ours ms':>9} {'peer':>9} {'peer ms':>9} {'ratio':>7}")
    for name, ours, peer, who in rows:
        o = "n/a" if ours is None else f"{ours * 1e3:9.1f}"
        r = "n/a" if ours is None else f"{peer / ours:6.1f}x"
        print(f"{name:<38} {o:>9} {who:>9} {peer * 1e3:9.1f} {r:>7}")
    if t_obj is None and not args.smd_only:
        print("(meshreducer.io.obj.read is still a placeholder)")


if __name__ == "__main__":
    main()
