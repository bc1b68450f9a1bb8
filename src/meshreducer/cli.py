"""The `meshreducer` command line: info, convert, reduce, compare here; lod in `_cli_lod`, batch in
`_cli_batch`, render, view and demo in `_cli_show`; what they share in `_cli_common`.

Every command only calls the library. A user's bad file is one line on stderr and exit status 2, never
a traceback; long work shows a progress bar on stderr (hidden with --quiet or when stderr is not a tty).
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path

import click
import numpy as np

from . import __version__
from ._cli_common import (
    Group,
    anim_option,
    animation_option,
    fail,
    flavor_for,
    flavor_option,
    force_option,
    input_files,
    load_model,
    method_option,
    no_triangles,
    output_files,
    percent,
    pick_animation,
    refuse_overwriting,
    save_model,
    set_fps,
)
from ._console import Progress
from .errors import MeshFormatError
from .model import Animation, Model
from .simplify.names import PLACEMENTS


@click.group(cls=Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="meshreducer")
@click.option("-v", "--verbose", is_flag=True, help="Log what the library does (warnings are always shown).")
def main(verbose: bool) -> None:
    """Load, animate and simplify game models (Wavefront OBJ, Valve SMD, glTF 2.0) and make their LOD sets."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("meshreducer: %(levelname)s: %(message)s"))
    handler.addFilter(_ours_or_warnings)
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING, handlers=[handler])


def _ours_or_warnings(record: logging.LogRecord) -> bool:
    """What stderr shows: the package's records at the level asked for, other libraries' warnings and
    errors only. Dask sets its own loggers to INFO when it is imported: a batch on Dask printed 33
    lines of its cluster's comings and goings, even with -q."""
    return record.levelno >= logging.WARNING or record.name.split(".", 1)[0] == "meshreducer"


def describe(model: Model) -> dict:
    """The facts `info` prints, as the JSON object it documents."""
    mesh = model.mesh
    lo, hi = mesh.bbox()
    return {
        "format": model.format,
        "vertices": mesh.vertex_count,
        "triangles": mesh.triangle_count,
        "materials": [
            {
                "name": m.name,
                "texture": str(m.texture) if m.texture is not None else m.texture_name,
                "found": m.texture_found,
                "embedded": m.image is not None,
            }
            for m in model.materials
        ],
        "bones": 0 if model.skeleton is None else len(model.skeleton),
        "animations": [
            {"name": a.name, "frames": a.frame_count, "fps": a.fps, "duration": round(a.duration, 6)}
            for a in model.animations
        ],
        "bbox": [[float(v) for v in lo], [float(v) for v in hi]],
    }


@main.command()
@click.argument("file", type=click.Path(dir_okay=False))
@anim_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def info(file: str, animations: tuple[str, ...], as_json: bool) -> None:
    """Describe FILE: format, counts, materials and textures, bones, animations, bounding box."""
    model = load_model(file, animations)
    facts = describe(model)
    if as_json:
        click.echo(json.dumps(facts, indent=2))
        return
    counts = np.bincount(model.mesh.material_ids, minlength=len(model.materials)) if model.materials else []
    lines = [
        f"file:       {file}",
        f"format:     {facts['format']}",
        f"vertices:   {facts['vertices']:,}",
        f"triangles:  {facts['triangles']:,}",
        f"bones:      {facts['bones']}",
        f"materials:  {len(facts['materials'])}",
    ]
    for m, n in zip(facts["materials"], counts, strict=False):
        status = (
            "embedded"
            if m["embedded"]
            else "found"
            if m["found"]
            else "missing"
            if m["texture"]
            else "no texture"
        )
        lines.append(f"  {m['name']}  ({int(n):,} triangles)  texture: {m['texture'] or '-'} [{status}]")
    lines.append(f"animations: {len(facts['animations'])}")
    for a in facts["animations"]:
        lines.append(f"  {a['name']}: {a['frames']} frames at {a['fps']:g} fps, {a['duration']:.3f} s")
    lo, hi = facts["bbox"]
    lo, hi = (", ".join(f"{v:.4f}" if abs(v) < 1e9 else f"{v:.6g}" for v in corner) for corner in (lo, hi))
    lines.append(f"bbox:       ({lo}) - ({hi})")
    click.echo("\n".join(lines))


@main.command()
@click.argument("src", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("dst", metavar="[OUT]", required=False, type=click.Path(dir_okay=False))
@click.option(
    "-o", "--output", "output", type=click.Path(dir_okay=False), help="OUT, as reduce and lod take it."
)
@anim_option
@flavor_option
@click.option("--frame", type=float, help="Write the mesh posed at this frame of the animation.")
@click.option("--time", "seconds", type=float, help="Write the mesh posed at this time (seconds).")
@animation_option
@click.option("--fps", type=float, help="Frame rate of the animations (SMD files carry none; default 30).")
@force_option
def convert(
    src: str,
    dst: str | None,
    output: str | None,
    animations: tuple[str, ...],
    smd_flavor: str | None,
    frame: float | None,
    seconds: float | None,
    animation_name: str | None,
    fps: float | None,
    force: bool,
) -> None:
    """Convert IN to OUT (OBJ, SMD, GLB or glTF, by extension), in the reference pose or posed.

    A glTF file keeps the skeleton and every animation. To SMD, the animations a glTF file holds are
    also written, one animation SMD each beside OUT (OUT_<animation>.smd). An animation SMD (skeleton
    frames, no triangles) converts to an animation SMD, every frame kept.
    """
    if (dst is None) == (output is None):
        raise click.UsageError("give the output file once: convert IN OUT, or convert IN -o OUT")
    dst = dst if dst is not None else output
    assert dst is not None
    if frame is not None and seconds is not None:
        raise click.UsageError("give --frame or --time, not both")
    refuse_overwriting(input_files(src, animations), output_files(dst), force)
    model = load_model(src, animations)
    refuse_overwriting(input_files(src, animations, model), output_files(dst), force)
    set_fps(model, fps)
    if model.mesh.triangle_count == 0 and model.animations and frame is None and seconds is None:
        if Path(dst).suffix.lower() != ".smd":
            raise MeshFormatError("has no triangles, only skeleton frames: it converts to an SMD only", src)
        from .io import save

        animation = model.animations[0]
        save(model, dst, flavor=flavor_for(model, smd_flavor), animation=animation.name)
        return
    if frame is not None or seconds is not None:
        from . import anim

        animation = pick_animation(model, animation_name, frame, seconds)
        if frame is not None:
            model = anim.posed_model(model, animation, frame=frame)
        else:
            model = anim.posed_model(model, animation, time=seconds)
        save_model(model, dst, smd_flavor)
        return
    embedded = _embedded_animation_files(model, dst)
    refuse_overwriting(input_files(src, animations, model), [path for _, path in embedded], force)
    _save_with_animations(model, dst, smd_flavor, embedded)
    _echo_animation_files(embedded)


def _embedded_animation_files(model: Model, dst: str) -> list[tuple[Animation, Path]]:
    """(animation, the animation SMD it goes to) for the animations IN itself holds (glTF), when OUT
    is an SMD: an SMD reference holds none (`io.animation_smd_paths`). --anim files exist already."""
    from .io import animation_smd_paths, own_animations

    if Path(dst).suffix.lower() != ".smd":
        return []
    own = own_animations(model)
    return list(zip(own, animation_smd_paths(dst, [a.name for a in own], [Path(dst).name]), strict=True))


def _save_with_animations(
    model: Model, dst: str, smd_flavor: str | None, embedded: list[tuple[Animation, Path]]
) -> None:
    """Save `model` to `dst`, and its own animations to the SMDs beside it (`_embedded_animation_files`)."""
    save_model(model, dst, smd_flavor)
    if embedded:
        from .io import save

        flavor = flavor_for(model, smd_flavor)
        for a, path in embedded:
            save(model, path, flavor=flavor, animation=a)


def _echo_animation_files(embedded: list[tuple[Animation, Path]]) -> None:
    for a, path in embedded:
        click.echo(f"{path}: animation {a.name!r}, {a.frame_count} frames at {a.fps:g} fps")


@main.command()
@click.argument("src", metavar="IN", type=click.Path(dir_okay=False))
@click.option(
    "-o", "--output", "dst", required=True, type=click.Path(dir_okay=False), help="The output file."
)
@click.option("--ratio", type=float, help="Fraction of triangles to keep, in (0, 1].")
@click.option("--triangles", type=int, help="Number of triangles to keep.")
@click.option(
    "--max-error", type=float, help="Largest error allowed, as a fraction of the bounding-box diagonal."
)
@method_option
@anim_option
@flavor_option
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (shortest-edge sampling).")
@click.option(
    "--poses",
    type=click.Choice(["auto", "bind"]),
    default="auto",
    show_default=True,
    help="With animations (--anim, or a glTF's own): weigh frames covering their motion (auto), or the bind pose only.",
)
@click.option(
    "--placement",
    type=click.Choice(PLACEMENTS),
    default="optimal",
    show_default=True,
    help="Where the kept vertices go (quadric method): where each collapse's error is least, then fitted "
    "to the input surface as a whole (optimal); the collapses' places alone (quadric, faster); or on "
    "the input's own vertices (vertex).",
)
@click.option(
    "--allow-drop-parts",
    is_flag=True,
    help="Let small separate parts and materials vanish; by default each keeps its simplest closed shape.",
)
@click.option("--measure", is_flag=True, help="Also measure the real Hausdorff distance (Metro's method).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no summary line.")
@force_option
def reduce(
    src: str,
    dst: str,
    ratio: float | None,
    triangles: int | None,
    max_error: float | None,
    method: str,
    animations: tuple[str, ...],
    smd_flavor: str | None,
    seed: int,
    poses: str,
    placement: str,
    allow_drop_parts: bool,
    measure: bool,
    quiet: bool,
    force: bool,
) -> None:
    """Make a lower-polygon IN: materials, textures, skeleton and skin weights are kept.

    Give --ratio, --triangles or --max-error (this one also with one of the others, as a limit).
    With animations the quadric method weighs their poses, so the LOD holds up in motion.
    """
    from .simplify.api import seams_said, simplify_with_info

    if ratio is None and triangles is None and max_error is None:
        raise click.UsageError("give --ratio, --triangles or --max-error")
    refuse_overwriting(input_files(src, animations), output_files(dst), force)
    bar = Progress(quiet)
    started = time.perf_counter()
    bar.stage("loading")
    model = load_model(src, animations)
    bar(1.0)
    if model.mesh.triangle_count == 0:
        bar.close()
        no_triangles(src, "reduce")
    embedded = _embedded_animation_files(model, dst)
    beside = [path for _, path in embedded]
    refuse_overwriting(input_files(src, animations, model), [*output_files(dst), *beside], force)
    reduced, facts = simplify_with_info(
        model,
        ratio=ratio,
        triangles=triangles,
        max_error=max_error,
        method=method,
        seed=seed,
        poses="auto" if poses == "auto" else None,
        progress=bar.stage("reducing"),
        allow_drop_parts=allow_drop_parts,
        **({"placement": placement} if method == "quadric" else {}),
    )
    bar(1.0)
    bar.stage("saving")
    _save_with_animations(reduced, dst, smd_flavor, embedded)
    bar.close()
    elapsed = time.perf_counter() - started
    if quiet:
        return
    before, after = model.mesh.triangle_count, reduced.mesh.triangle_count
    error = ""
    if measure:
        from .metrics import surface_distance

        d = surface_distance(model.mesh, reduced.mesh, samples=100_000, seed=seed)
        error = f", Hausdorff {percent(d['hausdorff_rel'])} / RMS {percent(d['rms_rel'])} of the diagonal"
    elif "error" in facts:
        how = "measured Hausdorff" if facts.get("error_is") == "hausdorff" else f"{method} estimate"
        error = f", error {percent(facts['error'])} of the diagonal ({how})"
    if facts.get("poses"):
        error += f", {len(facts['poses'])} poses weighed"
    seams = seams_said(facts)
    if seams:
        error += f", {seams}"
    click.echo(
        f"{Path(src).name}: {before:,} -> {after:,} triangles ({percent(after / before if before else 0)}), "
        f"{model.mesh.vertex_count:,} -> {reduced.mesh.vertex_count:,} vertices{error}, {elapsed:.2f} s -> {dst}"
    )
    _echo_animation_files(embedded)


def _frames(value: str) -> str | int:
    if value == "all":
        return "all"
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise click.BadParameter("expected 'all' or a number of frames >= 1", param_hint="--frames")
    return n


@main.command()
@click.argument("a", type=click.Path(dir_okay=False))
@click.argument("b", type=click.Path(dir_okay=False))
@anim_option
@click.option(
    "--frames",
    default="16",
    show_default=True,
    help="With animations: 'all', or N evenly spaced frames of each animation.",
)
@click.option(
    "--samples", type=click.IntRange(min=100), help="Points per surface [default: 200,000; 50,000 posed]."
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def compare(
    a: str, b: str, animations: tuple[str, ...], frames: str, samples: int | None, seed: int, as_json: bool
) -> None:
    """Surface distance between A and B: symmetric Hausdorff, mean and RMS (Metro's method).

    Area-uniform samples on both surfaces, exact point-to-triangle distances; relative figures are
    divided by A's bounding-box diagonal. With --anim (or animations A holds, as a glTF file does), both
    are skinned at the same frames and compared in each: the worst frame's Hausdorff distance and the
    RMS over the frames.
    """
    from .axes import aligned
    from .metrics import posed_distance, surface_distance

    ma, mb = load_model(a, animations), load_model(b)
    for path, m in ((a, ma), (b, mb)):
        if m.mesh.triangle_count == 0:
            raise MeshFormatError("has no triangles to compare", path)
    turned = aligned(mb, ma)  # a character's SMD against its glb: both in A's axes
    turn_note = (
        f"B turned from {mb.up_axis.upper()}-up into A's {ma.up_axis.upper()}-up"
        if turned is not mb
        else None
    )
    mb = turned
    posed = bool(ma.animations)
    bind_note = None
    if posed and (mb.skeleton is None or mb.mesh.bone_ids is None):
        if animations:
            raise MeshFormatError(
                "has no skin to pose with the --anim animations; compare it without --anim", b
            )
        # A's own animations (a glTF's) against a static B (an OBJ, a glb without its skin): the
        # bind pose is what the two share
        posed = False
        bind_note = "in the bind pose: B has no skin to play A's animations"
    if posed:
        bar = Progress(as_json)
        try:
            d = posed_distance(
                ma,
                mb,
                frames=_frames(frames),
                samples=samples or 50_000,
                seed=seed,
                progress=bar.stage("comparing"),
            )
        finally:
            bar.close()
    else:
        d = surface_distance(ma.mesh, mb.mesh, samples=samples or 200_000, seed=seed)
    if not all(math.isfinite(d[k]) for k in ("hausdorff", "mean", "rms", "diagonal")):
        fail(f"{a}, {b}: the distance is not finite (coordinates too large to measure)")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    lines = [
        f"A: {a} ({ma.mesh.triangle_count:,} triangles)",
        f"B: {b} ({mb.mesh.triangle_count:,} triangles)",
        f"diagonal of A: {d['diagonal']:.6g}",
    ]
    lines += [note for note in (turn_note, bind_note) if note]
    if posed:
        worst = max(d["frames"], key=lambda r: r["hausdorff"])
        names = sorted({r["animation"] for r in d["frames"]})
        lines.append(f"posed: {len(d['frames'])} frames of {', '.join(names)}")
        lines.append(
            f"Hausdorff: {d['hausdorff']:.6g} ({percent(d['hausdorff_rel'])}), worst at {worst['animation']}"
            f" frame {worst['frame']:g}"
        )
    else:
        lines.append(f"Hausdorff: {d['hausdorff']:.6g} ({percent(d['hausdorff_rel'])})")
    lines += [
        f"mean:      {d['mean']:.6g} ({percent(d['mean_rel'])})",
        f"RMS:       {d['rms']:.6g} ({percent(d['rms_rel'])})",
    ]
    if not posed:
        lines.append(
            f"A->B max {d['a_to_b']['max']:.6g}, B->A max {d['b_to_a']['max']:.6g} ({d['samples']:,} samples each)"
        )
    click.echo("\n".join(lines))


def _add_commands() -> None:
    from ._cli_batch import batch
    from ._cli_lod import lod
    from ._cli_show import demo, render, view

    for command in (lod, batch, render, view, demo):
        main.add_command(command)


_add_commands()

if __name__ == "__main__":  # pragma: no cover
    main()
