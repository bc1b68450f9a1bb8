"""Start-up: the CLI as whole processes, as a user meets it, cold (kernels not yet compiled) and warm.

    python bench/startup.py [--repeat 5] [--cold 1]

Cold: each of the `--cold` rounds gives the commands an empty NUMBA_CACHE_DIR and runs them in the
order a new user would (info, then reduce, then render), so each compiles what the ones before it left
uncompiled: the sum is the first run after install. Warm: the same commands again with that cache,
`--repeat` times each, median quoted.

Both ways a kernel runs are measured in the same run: the kernels the install compiled ahead of time
(meshreducer._kernels_build), and numba's JIT alone (MESHREDUCER_JIT=1), which is what an install
without a C compiler gets. Peer: gltfpack (npm `gltfpack`, Node start-up included) reducing
the same character to half, from ../shared/corpus's glb, when it is installed
(`npm install --prefix bench gltfpack@1.3`, or on PATH).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import SHARED, gltfpack, gltfpack_reduce

GOBLIN = SHARED / "corpus" / "source-goblin" / "Goblin_Reference.smd"
GOBLIN_GLB = SHARED / "corpus" / "gltf-goblin-blender" / "goblin.glb"

# The goals of the first-run issue (seconds, wall time of the whole process, 2 cores).
GOALS = {"info": 0.25, "reduce": 0.4, "first run": 15.0}


def meshreducer() -> list[str]:
    script = Path(sys.executable).with_name("meshreducer")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "meshreducer"]


def commands(out: Path) -> dict[str, list[str]]:
    exe = meshreducer()
    return {
        "help": [*exe, "--help"],
        "info": [*exe, "info", "--json", str(GOBLIN)],
        "reduce": [*exe, "reduce", str(GOBLIN), "-o", str(out / "lod.smd"), "--ratio", "0.5", "-q"],
        "render": [*exe, "render", str(GOBLIN), "-o", str(out / "goblin.png")],
    }


def timed(cmd: list[str], env: dict[str, str]) -> float:
    started = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=5, help="warm runs of each command (median quoted)")
    parser.add_argument("--cold", type=int, default=1, help="cold rounds (each compiles everything)")
    args = parser.parse_args()
    if not GOBLIN.is_file():
        sys.exit(f"needs the corpus: {GOBLIN} is absent")

    from meshreducer import _jit

    compiled = sum(map(len, _jit._compiled().values()))
    print(f"compiled ahead of time: {compiled} kernel signatures" if compiled else "no compiled kernels")
    tables = {}
    with tempfile.TemporaryDirectory(prefix="meshreducer-startup-") as tmp:
        out = Path(tmp)
        cmds = commands(out)
        for mode in ("compiled", "jit") if compiled else ("jit",):
            extra = {"MESHREDUCER_JIT": "1"} if mode == "jit" else {}
            cold: dict[str, list[float]] = {name: [] for name in ("info", "reduce", "render")}
            for round_ in range(args.cold):
                cache = out / f"{mode}-cache{round_}"
                env = {**os.environ, **extra, "NUMBA_CACHE_DIR": str(cache)}
                for name in cold:
                    cold[name].append(timed(cmds[name], env))
                    print(f"{mode} cold {name}: {cold[name][-1]:.2f} s", file=sys.stderr)
            env = {**os.environ, **extra, "NUMBA_CACHE_DIR": str(out / f"{mode}-cache0")}
            warm: dict[str, float] = {}
            for name, cmd in cmds.items():
                timed(cmd, env)  # the page cache and, for --help, nothing to compile
                warm[name] = statistics.median(timed(cmd, env) for _ in range(args.repeat))
            tables[mode] = cold, warm
        peer = None
        packer = gltfpack()
        if packer and GOBLIN_GLB.is_file():
            cmd = gltfpack_reduce(packer, GOBLIN_GLB, out / "packed.glb", 0.5)
            timed(cmd, dict(os.environ))
            peer = statistics.median(timed(cmd, dict(os.environ)) for _ in range(args.repeat))

    print(
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores; goblin ({GOBLIN.name}), wall time of whole processes"
    )
    for mode, (cold, warm) in tables.items():
        first_run = sum(statistics.median(v) for v in cold.values())
        print()
        print(
            "kernels compiled at install" if mode == "compiled" else "numba's JIT alone (MESHREDUCER_JIT=1)"
        )
        print()
        print(
            f"| command | cold (median of {args.cold}) | warm (median of {args.repeat}) | goal | warm / goal |"
        )
        print("|---|---|---|---|---|")
        for name in ("help", "info", "reduce", "render"):
            c = f"{statistics.median(cold[name]):.2f} s" if name in cold else ""
            goal = GOALS.get(name)
            ratio = f"{warm[name] / goal:.2f}x" if goal else ""
            print(f"| {name} | {c} | {warm[name]:.3f} s | {f'{goal} s' if goal else ''} | {ratio} |")
        print(f"| first run (info + reduce + render, cold) | {first_run:.1f} s | | {GOALS['first run']} s "
              f"| {first_run / GOALS['first run']:.2f}x |")  # fmt: skip
    print()
    warm = tables["compiled" if "compiled" in tables else "jit"][1]
    if peer is None:
        print("gltfpack: not installed (npm install --prefix bench gltfpack@1.3), no peer ratio")
    else:
        print(
            f"gltfpack -si 0.5 on goblin.glb: {peer:.3f} s; warm reduce / gltfpack = {warm['reduce'] / peer:.2f}x"
        )


if __name__ == "__main__":
    main()
