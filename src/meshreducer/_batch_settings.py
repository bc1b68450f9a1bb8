"""What every model of a batch gets (`Settings`: a LOD set as `meshreducer lod` makes it, or plain
reductions), the names of OUT's files, and the small helpers the batch modules share. Imported by the
planning process and by every worker: nothing heavy at import time (no numpy, no numba)."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

from .simplify.names import METHODS, PLACEMENTS

MANIFEST = "manifest.jsonl"
STATE_FOLDER = ".meshreducer-batch"  # in OUT: what discovery learnt of SMD files, the thumbnails
FACTS_FILE = "smd-facts.json"
THUMBNAILS = "thumbnails"

# format name -> extension of its files; glTF only where this installation has its reader/writer
FORMAT_EXTENSIONS = {"smd": ".smd", "obj": ".obj", "glb": ".glb", "gltf": ".gltf"}
MODEL_EXTENSIONS = {".obj": "obj", ".smd": "smd", ".glb": "gltf", ".gltf": "gltf"}
RACY_NS = 1_000_000_000  # a file modified within this of its hash being recorded is hashed again

CRASH_HOOK = "MESHREDUCER_BATCH_TEST_CRASH"
DELAY_HOOK = "MESHREDUCER_BATCH_TEST_DELAY"


class BatchUsageError(ValueError):
    """A request that cannot be run as given (the CLI's exit status 2)."""


def gltf_available() -> bool:
    """Whether this installation reads and writes glTF. Looked up as a file: importing (or finding the
    spec of) a module of `meshreducer.io` imports the readers, which load numba (0.5 s) into a
    process that may have nothing to do."""
    io = Path(__file__).resolve().parent / "io"
    return (io / "gltf.py").is_file() or (io / "gltf" / "__init__.py").is_file()


def available_formats() -> list[str]:
    return [f for f in FORMAT_EXTENSIONS if f in ("smd", "obj") or gltf_available()]


def relative(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def stamp(st: os.stat_result) -> list[int]:
    """What says a file is unchanged without reading it: size, mtime, ctime, inode."""
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


# --------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Level:
    """One plain reduction (`--ratio`/`--triangles`): the fraction of triangles kept or their number.
    `to_json` leaves out what is unset, so that a field added later keeps existing cache keys valid."""

    ratio: float | None = None
    triangles: int | None = None

    def __post_init__(self) -> None:
        if (self.ratio is None) == (self.triangles is None):
            raise BatchUsageError("a level has either a ratio or a triangle count")
        if self.ratio is not None and not (0.0 < self.ratio <= 1.0):
            raise BatchUsageError(f"ratio must be in (0, 1], got {self.ratio:g}")
        if self.triangles is not None and self.triangles < 1:
            raise BatchUsageError(f"a triangle count must be at least 1, got {self.triangles}")

    def to_json(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def describe(self) -> str:
        return f"{100 * self.ratio:.3g}%" if self.ratio is not None else f"{self.triangles:,} triangles"


@dataclass(frozen=True)
class LodOptions:
    """A LOD set as ``meshreducer lod`` makes it, by `meshreducer.lod.lod_chain` with these arguments:
    `levels` halvings or falling `ratios` (neither, and no `max_error`: 3 halvings), `max_error` (worst
    posed Hausdorff distance, a fraction of the diagonal) ending the chain, `pixels` for the switch
    points, `frames` per animation the errors are measured in. Checked here, before any worker starts,
    as the lod command checks them."""

    levels: int | None = None
    ratios: tuple[float, ...] | None = None
    max_error: float | None = None
    pixels: float = 1.0
    frames: int = 16

    def __post_init__(self) -> None:
        from .lod import MAX_LODS

        if self.levels is not None and self.ratios is not None:
            raise BatchUsageError("give --levels or --ratios, not both")
        if self.levels is not None and not (1 <= self.levels <= MAX_LODS):
            raise BatchUsageError(f"levels must be 1..{MAX_LODS}, got {self.levels}")
        if self.ratios is not None:
            r = tuple(float(x) for x in self.ratios)
            if not r or any(not (0.0 < x < 1.0) for x in r) or sorted(r, reverse=True) != list(r):
                raise BatchUsageError(
                    f"ratios must fall, each in (0, 1): got {', '.join(f'{x:g}' for x in r)}"
                )
            object.__setattr__(self, "ratios", r)
        if self.max_error is not None and not (math.isfinite(self.max_error) and self.max_error > 0):
            raise BatchUsageError(f"max error must be > 0, got {self.max_error:g}")
        if not (math.isfinite(self.pixels) and self.pixels > 0):
            raise BatchUsageError(f"pixels must be > 0, got {self.pixels:g}")
        if self.frames < 1:
            raise BatchUsageError(f"frames must be at least 1, got {self.frames}")

    def chain_options(self) -> dict:
        """The keyword arguments of `lod_chain` these stand for."""
        ratios = list(self.ratios) if self.ratios is not None else None
        return {
            "levels": self.levels,
            "ratios": ratios,
            "max_error": self.max_error,
            "pixels": self.pixels,
            "frames": self.frames,
        }

    def max_levels(self) -> int:
        """The most levels below LOD0 a chain can have (it ends sooner where a level adds little):
        `lod_chain`'s rule for its arguments."""
        from .lod import MAX_LODS

        if self.ratios is not None:
            return min(len(self.ratios), MAX_LODS)
        if self.levels is not None:
            return self.levels
        return 3 if self.max_error is None else MAX_LODS

    def to_json(self) -> dict:
        out = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        if "ratios" in out:
            out["ratios"] = list(out["ratios"])
        return out

    def describe(self) -> str:
        if self.ratios is not None:
            what = "LODs at " + ", ".join(f"{100 * r:.3g}%" for r in self.ratios)
        else:
            what = f"up to {self.max_levels()} halvings"
        if self.max_error is not None:
            what += f" within {100 * self.max_error:.3g}% posed error"
        return f"{what}, switch points for {self.pixels:g} px"


@dataclass(frozen=True)
class Settings:
    """What every model of a batch gets: a LOD set (`lod`, the default: ``meshreducer lod``'s chain,
    measured in motion, with switch points and for Source a QC fragment), or plain reductions
    (`levels`: each made as ``meshreducer reduce`` makes it; no measurement but with `measure`, no
    switch points). `formats` empty: each model's own format (a .gltf gives .glb when asked for glb
    only)."""

    levels: tuple[Level, ...] = ()
    method: str = "quadric"
    formats: tuple[str, ...] = ()
    seed: int = 0
    smd_flavor: str | None = None
    measure: bool = False  # plain reductions: measure each one's Hausdorff and RMS distance
    # where a quadric collapse puts its vertex; "auto": on an input vertex ("vertex") when the LODs
    # are written as Source SMDs (studiomdl gives a LOD vertex the weights of the LOD0 vertex it
    # matches, else silently the nearest one's), else "optimal" (or one of simplify.names.PLACEMENTS)
    placement: str = "auto"
    lod: LodOptions | None = None
    poses: str = "auto"  # "auto": weigh the animations' poses; "bind": the bind pose only

    def __post_init__(self) -> None:
        if self.levels and self.lod is not None:
            raise BatchUsageError(
                "give plain reductions (--ratio/--triangles) or a LOD set (--levels, --ratios, "
                "--max-error, --pixels, --frames), not both"
            )
        if not self.levels and self.lod is None:
            object.__setattr__(self, "lod", LodOptions())
        if self.lod is not None and self.measure:
            raise BatchUsageError("--measure goes with --ratio/--triangles: a LOD set is always measured")
        known = available_formats()
        for f in self.formats:
            if f not in FORMAT_EXTENSIONS:
                raise BatchUsageError(f"unknown format {f!r} (known: {', '.join(FORMAT_EXTENSIONS)})")
            if f not in known:
                raise BatchUsageError(f"format {f!r}: this installation has no glTF writer")
        if len(set(self.formats)) != len(self.formats):
            raise BatchUsageError("a format is named twice")
        if self.method not in METHODS:
            raise BatchUsageError(f"unknown method {self.method!r}")
        if self.smd_flavor not in (None, "source", "goldsrc"):
            raise BatchUsageError(f"unknown SMD flavor {self.smd_flavor!r}")
        if self.placement != "auto" and self.placement not in PLACEMENTS:
            raise BatchUsageError(f"unknown placement {self.placement!r}")
        if self.poses not in ("auto", "bind"):
            raise BatchUsageError(f"unknown poses {self.poses!r} (auto or bind)")

    def to_json(self) -> dict:
        """The settings as the manifest records them (and the cache key hashes them). Plain
        reductions with the bind pose unasked for give the keys they gave before LOD sets were added,
        so that their records stay valid."""
        out: dict = {
            "method": self.method,
            "formats": list(self.formats),
            "seed": self.seed,
            "smd_flavor": self.smd_flavor,
            "placement": self.placement,
        }
        if self.lod is None:
            out["levels"] = [lv.to_json() for lv in self.levels]
            out["measure"] = self.measure
        else:
            out["lod"] = self.lod.to_json()
        if self.poses != "auto":
            out["poses"] = self.poses
        return out

    def describe_levels(self) -> str:
        if self.lod is not None:
            return self.lod.describe()
        return ", ".join(lv.describe() for lv in self.levels)

    def formats_for(self, model_kind: str, suffix: str) -> tuple[str, ...]:
        if self.formats:
            return self.formats
        if model_kind == "gltf":
            return ("gltf",) if suffix == ".gltf" else ("glb",)
        return (model_kind,)
