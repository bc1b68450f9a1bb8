"""The `meshreducer` commands that draw: render (a PNG or JPEG of a model), view (the desktop viewer)
and demo (the built-in sample, its LODs and a before/after strip)."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import click

from ._atomic import atomic_write
from ._cli_common import (
    anim_option,
    animation_option,
    fail,
    force_option,
    input_files,
    load_model,
    no_triangles,
    parse_size,
    percent,
    pick_animation,
    refuse_overwriting,
)
from ._console import CompileClock, Progress

log = logging.getLogger("meshreducer")


@click.command()
@click.argument("src", metavar="IN", type=click.Path(dir_okay=False))
@click.option(
    "-o", "--output", "dst", required=True, type=click.Path(dir_okay=False), help="The image to write."
)
@anim_option
@click.option("--frame", type=float, help="Frame of the animation to show.")
@click.option("--time", "seconds", type=float, help="Time (seconds) of the animation to show.")
@animation_option
@click.option(
    "--mode", type=click.Choice(["textured", "wireframe", "both"]), default="textured", show_default=True
)
@click.option("--size", default="800x600", show_default=True, help="Image size, WIDTHxHEIGHT.")
@click.option("--yaw", type=float, default=30.0, show_default=True, help="Camera angle about the up axis.")
@click.option("--pitch", type=float, default=20.0, show_default=True, help="Camera elevation.")
@click.option("--bones", "show_bones", is_flag=True, help="Draw the skeleton over the model.")
@force_option
def render(
    src: str,
    dst: str,
    animations: tuple[str, ...],
    frame: float | None,
    seconds: float | None,
    animation_name: str | None,
    mode: str,
    size: str,
    yaw: float,
    pitch: float,
    show_bones: bool,
    force: bool,
) -> None:
    """Render IN to an image without a display (OpenGL 3.3 through EGL; Mesa's llvmpipe without a GPU).

    The image format is OUT's extension: .png, .jpg/.jpeg, .bmp, .tga or .webp.
    """
    from .render import render_image
    from .render.headless import GLUnavailableError

    if frame is not None and seconds is not None:
        raise click.UsageError("give --frame or --time, not both")
    image_format = _image_format(dst)
    width, height = parse_size(size)
    refuse_overwriting(input_files(src, animations), [Path(dst)], force)
    model = load_model(src, animations)
    if model.mesh.triangle_count == 0:
        no_triangles(src, "draw")
    refuse_overwriting(input_files(src, animations, model), [Path(dst)], force)
    animation = None
    if frame is not None or seconds is not None:
        animation = pick_animation(model, animation_name, frame, seconds)
    elif animation_name is not None:
        raise click.UsageError("--animation picks what --frame or --time poses: give one of them")
    try:
        image = render_image(
            model,
            size=(width, height),
            mode=mode,
            animation=animation,
            frame=frame,
            time=seconds,
            yaw=yaw,
            pitch=pitch,
            show_bones=show_bones,
        )
    except GLUnavailableError as e:
        fail(f"cannot render: {e}")
    with atomic_write(Path(dst), "wb") as f:
        image.save(f, format=image_format)


IMAGE_FORMATS = {
    ".png": "PNG",
    ".jpg": "JPEG",
    ".jpeg": "JPEG",
    ".bmp": "BMP",
    ".tga": "TGA",
    ".webp": "WEBP",
}


def _image_format(path: str) -> str:
    """Pillow's name of the format OUT's extension asks for; anything else is refused before drawing."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_FORMATS:
        known = ", ".join(IMAGE_FORMATS)
        raise click.BadParameter(
            f"{path}: the image type comes from the extension ({known})", param_hint="-o"
        )
    return IMAGE_FORMATS[suffix]


@click.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@anim_option
def view(file: str | None, animations: tuple[str, ...]) -> None:
    """Open the MeshReducer window (with FILE and its animations loaded; with no FILE, the sample)."""
    from .app import run

    if _no_display():
        fail(
            "no display found (neither DISPLAY nor WAYLAND_DISPLAY is set): the viewer needs a desktop "
            "session; `meshreducer render` draws images without one"
        )

    sys.exit(run(file, animations))


def _no_display() -> bool:
    """On Linux and the BSDs Qt needs an X or Wayland display (unless a platform such as offscreen is
    chosen); without one it aborts the process with plugin messages."""
    if sys.platform in ("win32", "darwin") or os.environ.get("QT_QPA_PLATFORM"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


DEMO_RATIOS = (0.5, 0.25, 0.1)


@click.command()
@click.option(
    "-o",
    "--output",
    "folder",
    default="meshreducer-demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="The folder to write into (made if absent).",
)
@click.option("--force", is_flag=True, help="Write into a folder that already holds files.")
@click.option("--frame", type=float, default=10.0, show_default=True, help="The pose of the strip.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
def demo(folder: str, force: bool, frame: float, quiet: bool) -> None:
    """The main job on the built-in sample: the LOD set of an animated, textured character, with no
    file of yours.

    Writes the sample (reference SMD, walk animation SMD, texture) into the folder and makes its LOD
    set as `meshreducer lod` does, at 50, 25 and 10% of the triangles, each measured against the
    original in the poses of the walk (lods.json, and the QC fragment with the $lod thresholds). Then
    draws them side by side in a pose of the walk (creature_lods.png) and prints a table of triangles,
    time and error.
    """
    from . import sample
    from .io import load
    from .lod import LodSet, lod_chain, placement_for, set_files, write_set

    out = Path(folder)
    if out.exists() and any(out.iterdir()) and not force:
        raise click.UsageError(f"{out} already holds files; give another --output, or --force")
    bar = Progress(quiet)
    bar.stage("demo")
    paths = sample.write(out)
    model = load(paths["reference"], animations=[paths["animation"]])
    walk = model.animations[0]
    frame = min(max(frame, 0.0), walk.frame_count - 1.0)
    lods = LodSet([], "source", 1.0, placement_for("source"), paths["reference"], [walk.name], 16)
    compiling = CompileClock()
    try:
        with compiling:
            lods.chain = lod_chain(
                model,
                ratios=DEMO_RATIOS,
                frames=lods.frames,
                placement=lods.placement,
                progress=bar.stage("making LODs"),
            )
    finally:
        bar.close()
    where = set_files(lods, out)
    write_set(lods, where)
    files = {0: paths["reference"], **where.files}
    strip_path = out / f"{sample.NAME}_lods.png"
    drawn = _draw_strip([(f"LOD{lod.level}", lod.model) for lod in lods.chain], walk, frame, strip_path)

    first = model.mesh
    click.echo(
        f"The built-in sample: a lizard of {first.triangle_count:,} triangles, {len(model.skeleton)} bones, "
        f"a {walk.frame_count}-frame walk; its LOD set in {out}/\n"
    )
    rows = [("", "kept", "triangles", "vertices", "time", "Hausdorff", "RMS", "$lod", "file")]
    for lod in lods.chain:
        measured = lod.level > 0
        rows.append(
            (
                f"LOD{lod.level}",
                percent(lod.ratio),
                f"{lod.triangles:,}",
                f"{lod.vertices:,}",
                f"{lod.seconds:.2f} s" if measured else "",
                percent(lod.hausdorff_rel) if measured else "",
                percent(lod.rms_rel) if measured else "",
                f"{lod.threshold:.3g}" if measured else "",
                files[lod.level].name,
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(
            c.ljust(w) if i in (0, len(row) - 1) else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ).rstrip()
        for row in rows
    ]
    lines.append(
        f"(Hausdorff and RMS: the worst distance to LOD0 over {lods.frames} frames of the walk, relative to"
        " its\nbounding-box diagonal; $lod: Source's switch threshold for an error of 1 pixel)"
    )
    if compiling.total:
        lines.append(
            f"(the times include {compiling.total:.0f} s of compiling kernels, which later runs skip)"
        )
    if where.qc is not None:
        lines.append(f"\nQC fragment for Source: {where.qc}; every figure in {where.json}")
    if drawn:
        lines.append(f"LOD0 to LOD{len(lods.chain) - 1} at frame {frame:g} of the walk: {strip_path}")
    lines.append(f"\nNext: meshreducer view {files[1]} --anim {paths['animation']}")
    click.echo("\n".join(lines))


def _draw_strip(rows, animation, frame: float, path: Path) -> bool:
    """The LODs side by side in one pose, as PNG at `path`; False (and a warning) without OpenGL."""
    from .render import GLUnavailableError, render_strip

    labels = [f"{name}: {m.mesh.triangle_count:,} triangles" for name, m, *_ in rows]
    try:
        image = render_strip(
            [m for _, m, *_ in rows],
            labels,
            size=(480, 210),
            modes=("textured", "both"),
            animation=animation.name,
            frame=frame,
            yaw=20.0,
            pitch=12.0,
            zoom=0.5,
        )
    except GLUnavailableError as e:
        log.warning("the LODs were made, but not drawn: %s", e)
        return False
    with atomic_write(path, "wb") as f:
        image.save(f, format="PNG")
    return True
