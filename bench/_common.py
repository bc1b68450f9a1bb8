"""What the benchmark scripts share: where the corpus and the 898,752-triangle mesh are."""

from __future__ import annotations

import os
import subprocess
import sys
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
