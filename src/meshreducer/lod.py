"""LOD chains: a model's levels of detail, each measured while the model moves, with its switch points.

A chain is LOD0 (the model) and up to `MAX_LODS` reductions of it. Each is judged by its worst posed
distance to LOD0 (`metrics.posed_distance` over the animations' frames; the bind pose for a static
model), and that distance gives its switch points:

- Source's `$lod <threshold>`: the engine switches when the model's screen size falls below the
  threshold, a threshold being 100 / (screen pixels per model unit) (Valve Developer Community, "$lod").
  An error of e model units shows as e x pixels-per-unit pixels, so it stays under P pixels as long as
  threshold >= 100 e / P; that is the LOD's threshold.
- For engines that switch by the model's share of the screen height (Unity's LODGroup, Unreal's
  screen size): on a 1080-pixel-high screen, a model of height H (its largest extent) drawn at a
  fraction f of the screen has 1080 f / H pixels per unit, so its error stays under P pixels while
  f <= P H / (1080 e): that fraction, capped at 1.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ._atomic import atomic_write
from .errors import Cancelled, SimplifyError
from .model import Animation, Model
from .simplify.api import seam_facts, simplify_with_info

log = logging.getLogger(__name__)

MAX_LODS = 7  # below LOD0: Source takes 8 levels in all
MIN_SHRINK = 1.5  # a LOD that is not at least this many times smaller than the one before adds little
SCREEN_HEIGHT = 1080  # pixels, for the screen-height fractions
SIMPLIFY_SHARE = 0.6  # of each level's progress; the posed measurement takes the rest (about as long)


@dataclass
class Lod:
    """One level of a chain: its model and what it measured against LOD0."""

    level: int
    model: Model
    ratio: float  # triangles kept, as a fraction of LOD0's
    hausdorff: float  # worst posed (or bind-pose) Hausdorff distance to LOD0, model units
    rms: float  # RMS distance over the frames measured, model units
    diagonal: float  # LOD0's bounding-box diagonal: the relative figures are divided by it
    threshold: float  # Source's $lod switch threshold (0 for LOD0)
    screen_fraction: float  # the largest screen-height share at which the error stays under the pixels
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def triangles(self) -> int:
        return self.model.mesh.triangle_count

    @property
    def vertices(self) -> int:
        return self.model.mesh.vertex_count

    @property
    def hausdorff_rel(self) -> float:
        return self.hausdorff / self.diagonal if self.diagonal > 0 else 0.0

    @property
    def rms_rel(self) -> float:
        return self.rms / self.diagonal if self.diagonal > 0 else 0.0

    def facts(self) -> dict:
        """The LOD's figures as `lods.json` lists them."""
        return {
            "level": self.level,
            "triangles": self.triangles,
            "vertices": self.vertices,
            "ratio": round(self.ratio, 6),
            "hausdorff": self.hausdorff,
            "hausdorff_rel": self.hausdorff_rel,
            "rms": self.rms,
            "rms_rel": self.rms_rel,
            "source_threshold": self.threshold,
            "screen_fraction": self.screen_fraction,
            "seconds": round(self.seconds, 4),
            **seam_facts(self.info),  # where its uv seams had to move (LOD0 and shortest-edge: none)
        }


def default_ratios(levels: int) -> list[float]:
    """Each level half the triangles of the one before."""
    return [0.5**k for k in range(1, levels + 1)]


def switch_points(error: float, height: float, pixels: float) -> tuple[float, float]:
    """(Source threshold, screen-height fraction) at which an error of `error` model units on a model
    `height` units tall stays under `pixels` pixels (see the module docstring)."""
    if pixels <= 0:
        raise SimplifyError(f"pixels must be > 0, got {pixels!r}")
    threshold = 100.0 * error / pixels
    fraction = 1.0 if error <= 0 else min(1.0, pixels * height / (SCREEN_HEIGHT * error))
    return threshold, fraction


def lod_chain(
    model: Model,
    *,
    levels: int | None = None,
    ratios: Sequence[float] | None = None,
    max_error: float | None = None,
    pixels: float = 1.0,
    poses="auto",
    method: str = "quadric",
    base: str = "lod0",
    frames: int | str = 16,
    samples: int = 30_000,
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
    **method_options,
) -> list[Lod]:
    """LOD0 and its reductions, measured, with switch points (module docstring).

    The levels: `ratios` (fractions of LOD0's triangles, falling), or `levels` halvings (default 3), or
    with `max_error` alone halvings for as long as the worst posed Hausdorff distance stays within it
    (relative to the diagonal; with ratios or levels it drops the levels beyond it). The chain stops
    early where a level would not be `MIN_SHRINK` times smaller than the one before, and never has
    more than `MAX_LODS` levels below LOD0. `base`: "lod0" makes every level from LOD0, "previous" from
    the level before (faster; the error then accumulates; on the goblin at 50/25/10% it gave 8.4% and
    10.2% posed Hausdorff at 25 and 10% against 7.7% and 9.8% from LOD0). `poses` as `simplify` takes
    them. Setting `cancel` raises `Cancelled`.
    """
    from .metrics import PosedReference

    if ratios is not None and levels is not None:
        raise SimplifyError("give levels or ratios, not both")
    if base not in ("lod0", "previous"):
        raise SimplifyError(f"base must be 'lod0' or 'previous', not {base!r}")
    if levels is not None and not (1 <= levels <= MAX_LODS):
        raise SimplifyError(f"levels must be 1..{MAX_LODS}, got {levels!r}")
    if ratios is not None:
        ratios = [float(r) for r in ratios]
        if not ratios or any(not (0.0 < r < 1.0) for r in ratios) or sorted(ratios, reverse=True) != ratios:
            raise SimplifyError(f"ratios must fall, each in (0, 1): got {ratios}")
    elif levels is not None or max_error is None:
        ratios = default_ratios(levels or 3)
    else:
        ratios = default_ratios(MAX_LODS)
    if max_error is not None and not (math.isfinite(max_error) and max_error > 0):
        raise SimplifyError(f"max_error must be > 0, got {max_error!r}")
    mesh = model.mesh
    if mesh.triangle_count == 0:
        raise SimplifyError("the model has no triangles to make LODs of")
    lo, hi = mesh.bbox()
    height = float((hi - lo).max())
    diagonal = mesh.diagonal()
    animated = bool(model.animations) and model.skeleton is not None and mesh.bone_ids is not None

    # LOD0's posed surfaces (skinned, in a hierarchy, sampled) once for the chain, not once per level
    reference = PosedReference(model, None if animated else (), frames=frames, samples=samples)

    def measure(lod_model: Model, report: Callable[[float], None]) -> tuple[float, float]:
        d = reference.distance(lod_model, progress=report)
        return d["hausdorff"], d["rms"]

    chain = [Lod(0, model, 1.0, 0.0, 0.0, diagonal, 0.0, 1.0)]
    steps = ratios[:MAX_LODS]
    for k, ratio in enumerate(steps, start=1):
        if cancel is not None and cancel.is_set():
            raise Cancelled("making LODs cancelled")
        previous = chain[-1]
        source = model if base == "lod0" else previous.model
        target = max(1, round(ratio * mesh.triangle_count))
        if previous.triangles / max(target, 1) < MIN_SHRINK:
            log.info(
                "LOD%d would keep %d of %d triangles: less than %.1fx smaller; the chain ends",
                k,
                target,
                previous.triangles,
                MIN_SHRINK,
            )
            break

        # of each level's share of the bar, simplifying takes the first 60% and measuring the rest
        def step_progress(f: float, k: int = k, start: float = 0.0, share: float = SIMPLIFY_SHARE) -> None:
            if progress is not None:
                progress((k - 1 + start + share * f) / len(steps))

        started = time.perf_counter()
        reduced, info = simplify_with_info(
            source,
            triangles=min(target, source.mesh.triangle_count),
            method=method,
            poses=poses,
            progress=step_progress,
            cancel=cancel,
            **method_options,
        )
        seconds = time.perf_counter() - started
        if previous.triangles / max(reduced.mesh.triangle_count, 1) < MIN_SHRINK:
            log.info(
                "LOD%d stopped at %d triangles (%s); the chain ends",
                k,
                reduced.mesh.triangle_count,
                info["reason"],
            )
            break
        if cancel is not None and cancel.is_set():
            raise Cancelled("making LODs cancelled")
        hausdorff, rms = measure(
            reduced, functools.partial(step_progress, start=SIMPLIFY_SHARE, share=1 - SIMPLIFY_SHARE)
        )
        if max_error is not None and hausdorff > max_error * diagonal:
            log.info("LOD%d's error %.3g%% is over the limit; the chain ends", k, 100 * hausdorff / diagonal)
            break
        # a coarser level must not switch in before a finer one: thresholds never fall
        threshold, fraction = switch_points(max(hausdorff, previous.hausdorff), height, pixels)
        chain.append(
            Lod(
                k,
                reduced,
                reduced.mesh.triangle_count / mesh.triangle_count,
                hausdorff,
                rms,
                diagonal,
                threshold,
                fraction,
                seconds,
                info,
            )
        )
    if progress is not None:
        progress(1.0)
    return chain


def qc_fragment(
    reference: str,
    files: Sequence[tuple[float, str]],
    shadow: str | None = None,
    sequences: Sequence[tuple[str, str, float]] = (),
) -> str:
    """A Source QC fragment: one `$lod` block per (threshold, LOD file), each replacing the reference
    mesh, and `$shadowlod` with `shadow` (usually the coarsest); then a `$sequence` per (name, animation
    SMD, fps) written with the set. Numbers and names are quoted."""
    lines = []
    for threshold, name in files:
        lines += [f'$lod "{threshold:.6g}"', "{", f'    replacemodel "{reference}" "{name}"', "}"]
    if shadow is not None:
        lines += ["$shadowlod", "{", f'    replacemodel "{reference}" "{shadow}"', "}"]
    if sequences:
        # an SMD holds no frame rate and studiomdl plays one at 30 fps unless told: a glTF's 24 fps
        # walk would run 1.25x too fast
        lines.append("// the animations the model's file holds, written beside the LODs")
        lines += [f'$sequence "{name}" "{file}" fps "{fps:.6g}"' for name, file, fps in sequences]
    return "\n".join(lines) + "\n"


def chain_qc(
    chain: Sequence[Lod],
    files: Mapping[int, Path],
    reference: str,
    animations: Sequence[tuple[Animation, Path]] = (),
) -> str:
    """The QC fragment of a chain whose levels were written to `files` (level -> path): a `$lod` block
    per level below LOD0, replacing `reference`, `$shadowlod` with the coarsest level, and a
    `$sequence` per (animation, animation SMD) written with it."""
    blocks = [(lod.threshold, files[lod.level].name) for lod in chain[1:]]
    sequences = [(a.name, p.name, a.fps) for a, p in animations]
    return qc_fragment(reference, blocks, shadow=files[chain[-1].level].name, sequences=sequences)


# ---------------------------------------------------------------- saving a set


@dataclass(frozen=True)
class Target:
    label: str
    suffix: str
    flavor: str | None  # the SMD flavour


# what a set is made for: it decides the files and, for Source, where collapsed vertices may go
TARGETS = {
    "source": Target("Source SMD ($lod QC)", ".smd", "source"),
    "goldsrc": Target("GoldSrc SMD (no $lod)", ".smd", "goldsrc"),
    "obj": Target("Wavefront OBJ", ".obj", None),
    "glb": Target("glTF binary (.glb)", ".glb", None),
    "gltf": Target("glTF with .bin and images (.gltf)", ".gltf", None),
}


def default_target(model: Model, path: Path | None) -> str:
    """The input's own kind, as ``meshreducer lod`` chooses it (an SMD keeps its flavour)."""
    suffix = path.suffix.lower() if path is not None else ""
    if suffix in (".glb", ".gltf"):
        return "glb"
    if suffix == ".obj":
        return "obj"
    return "goldsrc" if model.format == "smd-goldsrc" else "source"


def placement_for(target: str) -> str:
    # studiomdl gives a LOD vertex the weights of the LOD0 vertex it matches, else silently those of
    # the nearest LOD0 vertex of any material: only LOD vertices that are LOD0 vertices are safe
    return "vertex" if target == "source" else "optimal"


@dataclass
class LodSet:
    """A chain from `meshreducer.lod_chain` and what it was made with."""

    chain: list  # list[Lod], LOD0 first
    target: str
    pixels: float
    placement: str
    source: Path | None  # the reference file
    animations: list[str] = field(default_factory=list)  # measured in these
    frames: int = 16

    @property
    def thresholds(self) -> list[float]:
        return [lod.threshold for lod in self.chain]

    @property
    def stem(self) -> str:
        return self.source.stem if self.source is not None else "model"

    def models(self) -> list[Model]:
        return [lod.model for lod in self.chain]


@dataclass
class SetFiles:
    """Where a set goes in `folder`."""

    folder: Path
    files: dict[int, Path]  # level -> the file written for it
    reference: str  # LOD0 as lods.json and the QC name it
    json: Path
    qc: Path | None
    # every name a set of this model and kind could have (an earlier set with more levels too)
    possible: list[Path]
    # an SMD set of a model whose file holds animations (a glTF's): each, by its place in the model's
    # animations, and the animation SMD it is written to (an SMD reference holds none)
    animations: dict[int, Path] = field(default_factory=dict)

    def existing(self) -> list[Path]:
        return [p for p in self.possible if p.exists()]


def set_files(lods: LodSet, folder: str | os.PathLike[str], model: Model | None = None) -> SetFiles:
    """The files `lods` is saved as in `folder`: NAME_lodK.ext per level (from 1, as ``meshreducer lod``;
    from 0 for glTF, and when the set's kind is not the reference's, so that the set is complete),
    lods.json, and for Source NAME_lod.qc. An SMD set of a model whose file holds animations (`model`,
    else LOD0's) has NAME_<animation>.smd for each too, so that a glTF character's set is complete."""
    out = Path(folder)
    target = TARGETS[lods.target]
    stem, suffix = lods.stem, target.suffix
    same_kind = lods.source is not None and lods.source.suffix.lower() == suffix
    first = 0 if suffix in (".glb", ".gltf") or not same_kind else 1
    files = {lod.level: out / f"{stem}_lod{lod.level}{suffix}" for lod in lods.chain[first:]}
    reference = files[0].name if 0 in files else str(lods.source)
    qc = out / f"{stem}_lod.qc" if lods.target == "source" else None
    possible = [out / f"{stem}_lod{k}{suffix}" for k in range(first, MAX_LODS + 1)]
    if suffix == ".obj":
        possible += [p.with_suffix(".mtl") for p in possible]
    possible += [out / "lods.json"] + ([qc] if qc is not None else [])
    animations = {}
    if model is None and lods.chain:
        model = getattr(lods.chain[0], "model", None)  # batch plans with levels only
    if suffix == ".smd" and model is not None:
        from .io import animation_smd_paths, own_animations

        own = {id(a) for a in own_animations(model)}  # not an animation SMD given with the model
        places = [i for i, a in enumerate(model.animations) if id(a) in own]
        names = [model.animations[i].name for i in places]
        paths = animation_smd_paths(out / f"{stem}.smd", names, [p.name for p in possible])
        animations = dict(zip(places, paths, strict=True))
        possible += paths
    return SetFiles(out, files, reference, out / "lods.json", qc, possible, animations)


def write_set(lods: LodSet, where: SetFiles) -> list[Path]:
    """Write the set's files (atomically, each); the paths written. Raises MeshFormatError or OSError."""
    from . import io as mio
    from .errors import MeshFormatError

    out = where.folder
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MeshFormatError(f"cannot make the folder: {e.strerror or e}", out) from None
    if lods.source is not None and lods.source.exists():
        for p in where.files.values():
            if p.exists() and os.path.samefile(p, lods.source):
                raise MeshFormatError("is the model the set is made of; choose another folder", p)
    flavor = TARGETS[lods.target].flavor
    written = []
    for level, path in where.files.items():
        mio.save(lods.chain[level].model, path, **({"flavor": flavor} if flavor else {}))
        written.append(path)
    reference = lods.chain[0].model
    animations = [(reference.animations[i], path) for i, path in where.animations.items()]
    for animation, path in animations:
        mio.save(reference, path, flavor=flavor, animation=animation)
        written.append(path)
    facts = {
        "source": str(lods.source) if lods.source is not None else "",
        "animations": list(lods.animations),
        "measured": "posed" if lods.animations else "bind pose",
        "frames_per_animation": lods.frames if lods.animations else 0,
        # the animation SMDs written beside an SMD set of a glTF (its own animations)
        "animation_files": [{"animation": a.name, "file": os.path.relpath(p, out)} for a, p in animations],
        "pixels": lods.pixels,
        "placement": lods.placement,
        "screen_height": SCREEN_HEIGHT,
        "levels": [
            {
                **lod.facts(),
                "file": os.path.relpath(where.files[lod.level], out)
                if lod.level in where.files
                else where.reference,
            }
            for lod in lods.chain
        ],
    }
    with atomic_write(where.json, "w", encoding="utf-8") as f:
        json.dump(facts, f, indent=2)
        f.write("\n")
    written.append(where.json)
    if where.qc is not None and len(lods.chain) > 1:
        with atomic_write(where.qc, "w", encoding="utf-8") as f:
            f.write(chain_qc(lods.chain, where.files, Path(where.reference).name, animations))
        written.append(where.qc)
    log.info("LOD set written to %s: %s", out, ", ".join(p.name for p in written))
    return written
