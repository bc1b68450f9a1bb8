"""What the benchmark scripts share: where the corpus and the 898,752-triangle mesh are, timing side by
side, and gltfpack."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BUNNY = SHARED / "corpus" / "bunny" / "bunny.obj"
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "meshreducer-bench"


def big_obj(arg: str | None = None) -> Path:
    """The benchmark mesh: `arg`, else $MESHREDUCER_BIGMESH, else made once by make_bigmesh.py into a cache."""
    given = arg or os.environ.get("MESHREDUCER_BIGMESH")
    if given:
        return Path(given)
    target = CACHE / "bunny900k.obj"
    if not target.is_file():
        CACHE.mkdir(parents=True, exist_ok=True)
        tool = SHARED / "tools" / "make_bigmesh.py"
        print(f"generating {target} with {tool} ...", file=sys.stderr)
        subprocess.run(
            [sys.executable, str(tool), str(BUNNY), str(target)], check=True, stdout=subprocess.DEVNULL
        )
    return target


def side_by_side(ours: Callable[[], object], peer: Callable[[], object], runs: int) -> tuple[float, float]:
    """Best times of `ours` and `peer`, run alternately so that both see the same machine load."""
    ours()  # warm-up: numba kernels compile or load from their cache, files enter the page cache
    peer()
    best = [float("inf"), float("inf")]
    for _ in range(runs):
        for k, fn in enumerate((ours, peer)):
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best[0], best[1]


def gltfpack() -> list[str] | None:
    """The gltfpack command: bench/node_modules' (``npm install --prefix bench gltfpack@1.3``), else one on
    PATH; None without either."""
    local = ROOT / "bench" / "node_modules" / ".bin" / "gltfpack"
    if local.is_file():
        return [str(local)]
    script = ROOT / "bench" / "node_modules" / "gltfpack" / "cli.js"
    node = shutil.which("node")
    if script.is_file() and node:
        return [node, str(script)]
    found = shutil.which("gltfpack")
    return [found] if found else None


def gltfpack_reduce(packer: list[str], src: Path, dst: Path, ratio: float) -> list[str]:
    """gltfpack simplifying `src` to `ratio` of its triangles as PEERS.md runs it: no error limit, no
    quantisation, no simplification of the vertex attributes away."""
    return [*packer, "-i", str(src), "-o", str(dst), "-si", f"{ratio:g}", "-se", "1", "-noq", "-sv"]
