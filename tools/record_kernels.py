"""List the kernels the commands call and the argument types they call them with, for the install to
compile ahead of time: writes src/meshreducer/_kernels_signatures.json.

Runs the command line's jobs as a user would (the built-in sample, the hard-surface test models of
tools/make_test_models.py, and the corpus models where ../shared/corpus is present: SMD from both
engines, glTF, OBJ), each as a process with
MESHREDUCER_RECORD_KERNELS set (see meshreducer._jit). A kernel called with types not listed still
runs, compiled by numba's JIT on first use; rerun this after a change to what a command passes its
kernels, and commit the file.

    python tools/record_kernels.py [--corpus DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from meshreducer._jit import SIGNATURES

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "src" / "meshreducer" / SIGNATURES


def jobs(corpus: Path, work: Path) -> list[list[str]]:
    """The commands, as argument lists of `meshreducer`."""
    from meshreducer import sample

    demo = work / "demo"
    sample_ref = demo / sample.MESH_FILE.with_suffix(".smd").name
    sample_anim = demo / f"{sample_ref.stem}_{sample.ANIMATION}.smd"
    runs = [["demo", "-o", str(demo)]]
    models: list[tuple[Path, list[Path]]] = [(sample_ref, [sample_anim])]
    found = {
        "goblin": (
            corpus / "source-goblin" / "Goblin_Reference.smd",
            [corpus / "source-goblin" / "Goblin_Anim.smd"],
        ),
        "dwarf": (corpus / "goldsrc-dwarf" / "ref.SMD", [corpus / "goldsrc-dwarf" / "run.SMD"]),
        "glb": (corpus / "gltf-goblin-blender" / "goblin.glb", []),
        "bunny": (corpus / "bunny" / "bunny.obj", []),
        "cottage": (corpus / "obj-cottage" / "cottage.obj", []),
    }
    models += [pair for pair in found.values() if pair[0].exists()]
    # hard-surface OBJs of our own (tools/make_test_models.py): separate parts, back-to-back faces,
    # n-gons with no normals (the readers then compute them)
    made = work / "made"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "make_test_models.py"),
            str(made),
            "--only",
            "boxes,chair,props",
        ],
        check=True,
        capture_output=True,
    )
    models += [(made / f"{name}.obj", []) for name in ("boxes", "chair", "props")]
    for i, (model, anims) in enumerate(models):
        with_anims = [a for anim in anims for a in ("--anim", str(anim))]
        out = work / f"m{i}"
        out.mkdir()
        stem = out / model.stem
        ext = model.suffix.lower()
        runs += [
            ["info", str(model), *with_anims],
            ["info", "--json", str(model)],
            ["reduce", str(model), *with_anims, "--ratio", "0.5", "-o", f"{stem}_half{ext}", "--measure"],
            ["reduce", str(model), "--poses", "bind", "--ratio", "0.25", "-o", f"{stem}_q{ext}", "-q"],
            ["reduce", str(model), "--max-error", "0.01", "-o", f"{stem}_e{ext}", "-q"],
            ["reduce", str(model), "--placement", "vertex", "--ratio", "0.3", "-o", f"{stem}_v{ext}", "-q"],
            [
                "reduce",
                str(model),
                "--method",
                "shortest-edge",
                "--ratio",
                "0.5",
                "-o",
                f"{stem}_s{ext}",
                "-q",
            ],
            ["compare", str(model), f"{stem}_half{ext}", *with_anims, "--frames", "4", "--samples", "20000"],
            [
                "render",
                str(model),
                *with_anims,
                *(["--frame", "3"] if anims else []),
                "-o",
                f"{stem}.png",
                "--size",
                "320x240",
            ],
            ["render", str(model), "--mode", "both", "--bones", "-o", f"{stem}_w.png", "--size", "160x120"],
            ["lod", str(model), *with_anims, "-o", str(out / "lods"), "--levels", "2", "-q"],
            ["convert", str(model), *with_anims, f"{stem}.glb"],
            ["convert", f"{stem}.glb", f"{stem}_back.smd"],
            ["convert", f"{stem}.glb", f"{stem}_back.obj"],
            ["convert", str(model), f"{stem}_conv.obj"],
            ["info", f"{stem}_back.obj"],
            ["reduce", f"{stem}.glb", "--ratio", "0.5", "-o", f"{stem}_half.glb", "-q"],
        ]
        if anims:
            runs += [
                ["convert", str(model), *with_anims, "--frame", "2", f"{stem}_posed.obj"],
                ["info", str(anims[0])],
            ]
    folder = work / "batch"
    folder.mkdir()
    sample.write(folder)
    for model, anims in models[1:2]:
        for path in (model, *anims):
            shutil.copy(path, folder)
    runs.append(["batch", str(folder), "-o", str(work / "batch_out"), "--levels", "2", "-j", "1", "-q"])
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", type=Path, default=ROOT.parent / "shared" / "corpus")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="meshreducer-record-") as tmp:
        work = Path(tmp)
        record = work / "kernels.jsonl"
        env = {**os.environ, "MESHREDUCER_RECORD_KERNELS": str(record)}
        env.pop("NUMBA_DISABLE_JIT", None)
        for argv in jobs(args.corpus, work):
            command = [sys.executable, "-m", "meshreducer.cli", *argv]
            run = subprocess.run(command, env=env, capture_output=True, text=True)
            status = "ok" if run.returncode == 0 else f"exit {run.returncode}: {run.stderr.strip()[-300:]}"
            print(f"{' '.join(argv[:2])}: {status}", flush=True)
        kernels: dict[str, list] = {}
        for line in record.read_text().splitlines():
            name, key = json.loads(line)
            if key not in kernels.setdefault(name, []):
                kernels[name].append(key)
    table = {name: sorted(keys, key=json.dumps) for name, keys in sorted(kernels.items())}
    # a line a kernel, so that a change of what a command passes shows as that kernel's line
    lines = ",\n".join(f"  {json.dumps(name)}: {json.dumps(keys)}" for name, keys in table.items())
    OUTPUT.write_text('{"kernels": {\n' + lines + "\n}}\n")
    print(f"{OUTPUT.relative_to(ROOT)}: {len(table)} kernels, {sum(map(len, table.values()))} signatures")


if __name__ == "__main__":
    main()
