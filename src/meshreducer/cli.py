"""The `meshreducer` command line: info, convert, reduce, compare, render, view, demo.

Every command only calls the library. A user's bad file is one line on stderr and exit status 2, never
a traceback; long work shows a progress bar on stderr (hidden with --quiet or when stderr is not a tty).
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import click
import numpy as np

from . import __version__
from ._console import CompileClock, KernelNotice, Progress
from .errors import Cancelled, MeshFormatError, SimplifyError
from .model import Model

EXIT_BAD_INPUT = 2

log = logging.getLogger("meshreducer")


def _fail(message: str) -> None:
    click.echo(f"meshreducer: error: {message}", err=True)
    sys.exit(EXIT_BAD_INPUT)


class _Group(click.Group):
    """Turns the library's user-facing errors, and wrong usage, into one line and exit status 2."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            status = super().main(*args, standalone_mode=False, **kwargs)
        except click.UsageError as e:  # click's own form is three lines, the usage first
            where = f" (see '{e.ctx.command_path} -h')" if e.ctx is not None else ""
            _fail(f"{e.format_message()}{where}")
        except click.ClickException as e:
            _fail(e.format_message())
        except click.Abort:
            _fail("aborted")
        sys.exit(status if isinstance(status, int) else 0)

    def invoke(self, ctx):
        notice = KernelNotice()
        kernels = logging.getLogger("meshreducer.kernels")
        kernels.addHandler(notice)
        kernels.setLevel(logging.DEBUG)
        kernels.propagate = False  # the notice says it; the DEBUG lines must not reach the -v handler
        try:
            return super().invoke(ctx)
        except (MeshFormatError, SimplifyError) as e:
            _fail(str(e))
        except Cancelled:
            _fail("cancelled")
        except OSError as e:
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            _fail(f"{where}{e.strerror or e}")
        finally:
            notice.finish()
            kernels.removeHandler(notice)
            kernels.propagate = True


def _load(path: str, animations: tuple[str, ...] = ()) -> Model:
    from .io import load

    return load(path, animations=animations)


def _outputs(dst: str) -> list[Path]:
    """The files that writing `dst` writes (an OBJ's material library beside it)."""
    out = Path(dst)
    return [out, out.with_suffix(".mtl")] if out.suffix.lower() == ".obj" else [out]


def _inputs(src: str, animations: tuple[str, ...], model: Model | None = None) -> list[Path]:
    """The files a command reads: the model, its animations, and once loaded its material library
    (an OBJ's, named like it) and textures."""
    paths = [Path(src), *map(Path, animations)]
    if Path(src).suffix.lower() == ".obj":
        paths.append(Path(src).with_suffix(".mtl"))
    if model is not None:
        paths += [m.texture for m in model.materials if m.texture is not None]
    return paths


def _refuse_overwriting(inputs: list[Path], outputs: list[Path], force: bool) -> None:
    """Nothing is written over a file the command reads, unless --force says so."""
    if force:
        return
    for out in outputs:
        for src in inputs:
            if out.exists() and src.exists() and os.path.samefile(out, src):
                _fail(f"{out} is an input of this command; give another output, or --force")


force_option = click.option("--force", is_flag=True, help="Write even over a file the command reads.")


def _no_triangles(path: str, what: str) -> None:
    raise MeshFormatError(
        f"has no triangles to {what} (an animation SMD? use its reference SMD, with --anim {Path(path).name})",
        path,
    )


def _smd_flavor(model: Model, requested: str | None) -> str:
    if requested:
        return requested
    return "goldsrc" if model.format == "smd-goldsrc" else "source"


def _save(model: Model, path: str, flavor: str | None) -> None:
    from .io import save

    options = {}
    if Path(path).suffix.lower() == ".smd":
        options["flavor"] = _smd_flavor(model, flavor)
    save(model, path, **options)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="meshreducer")
@click.option("-v", "--verbose", is_flag=True, help="Log what the library does (warnings are always shown).")
def main(verbose: bool) -> None:
    """Load, animate and simplify game models (Wavefront OBJ, Valve SMD)."""
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="meshreducer: %(levelname)s: %(message)s",
        stream=sys.stderr,
    )


anim_option = click.option(
    "--anim",
    "animations",
    multiple=True,
    type=click.Path(dir_okay=False),
    help="An animation SMD (repeatable).",
)
flavor_option = click.option(
    "--smd-flavor",
    type=click.Choice(["goldsrc", "source"]),
    help="SMD output: goldsrc (Half-Life 1, one bone per vertex) or source (Half-Life 2, weighted links). "
    "Default: the input's flavour, source for OBJ input.",
)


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
                "found": m.texture is not None,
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
    model = _load(file, animations)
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
        status = "found" if m["found"] else ("missing" if m["texture"] else "no texture")
        lines.append(f"  {m['name']}  ({int(n):,} triangles)  texture: {m['texture'] or '-'} [{status}]")
    lines.append(f"animations: {len(facts['animations'])}")
    for a in facts["animations"]:
        lines.append(f"  {a['name']}: {a['frames']} frames at {a['fps']:g} fps, {a['duration']:.3f} s")
    lo, hi = facts["bbox"]
    lo, hi = (", ".join(f"{v:.4f}" if abs(v) < 1e9 else f"{v:.6g}" for v in corner) for corner in (lo, hi))
    lines.append(f"bbox:       ({lo}) - ({hi})")
    click.echo("\n".join(lines))


def _pick_animation(model: Model, name: str | None, frame: float | None, seconds: float | None):
    """The animation to pose with, after checking that the frame or time lies inside it."""
    if not model.animations:
        raise click.UsageError("posing needs an animation: add --anim A.smd")
    if name is None:
        animation = model.animations[0]
    else:
        try:
            animation = model.animation(name)
        except KeyError as e:
            raise click.UsageError(str(e.args[0])) from None
    last = animation.frame_count - 1
    if frame is not None and not 0 <= frame <= last:
        raise click.BadParameter(f"{animation.name} has frames 0..{last}", param_hint="--frame")
    if seconds is not None and not 0 <= seconds <= animation.duration:
        raise click.BadParameter(
            f"{animation.name} lasts {animation.duration:.4g} s at {animation.fps:g} fps", param_hint="--time"
        )
    return animation


@main.command()
@click.argument("src", metavar="IN", type=click.Path(dir_okay=False))
@click.argument("dst", metavar="OUT", type=click.Path(dir_okay=False))
@anim_option
@flavor_option
@click.option("--frame", type=float, help="Write the mesh posed at this frame of the animation.")
@click.option("--time", "seconds", type=float, help="Write the mesh posed at this time (seconds).")
@click.option(
    "--animation", "animation_name", help="Which --anim to pose with (file stem); default the first."
)
@click.option("--fps", type=float, help="Frame rate of the animations (SMD files carry none; default 30).")
@force_option
def convert(
    src: str,
    dst: str,
    animations: tuple[str, ...],
    smd_flavor: str | None,
    frame: float | None,
    seconds: float | None,
    animation_name: str | None,
    fps: float | None,
    force: bool,
) -> None:
    """Convert IN to OUT (OBJ or SMD, by extension), in the reference pose or posed by an animation.

    An animation SMD (skeleton frames, no triangles) converts to an animation SMD, every frame kept.
    """
    if frame is not None and seconds is not None:
        raise click.UsageError("give --frame or --time, not both")
    _refuse_overwriting(_inputs(src, animations), _outputs(dst), force)
    model = _load(src, animations)
    _refuse_overwriting(_inputs(src, animations, model), _outputs(dst), force)
    _set_fps(model, fps)
    if model.mesh.triangle_count == 0 and model.animations and frame is None and seconds is None:
        if Path(dst).suffix.lower() != ".smd":
            raise MeshFormatError("has no triangles, only skeleton frames: it converts to an SMD only", src)
        from .io import save

        animation = model.animations[0]
        save(model, dst, flavor=_smd_flavor(model, smd_flavor), animation=animation.name)
        return
    if frame is not None or seconds is not None:
        from . import anim

        animation = _pick_animation(model, animation_name, frame, seconds)
        if frame is not None:
            model = anim.posed_model(model, animation, frame=frame)
        else:
            model = anim.posed_model(model, animation, time=seconds)
    _save(model, dst, smd_flavor)


def _set_fps(model: Model, fps: float | None) -> None:
    if fps is None:
        return
    if fps <= 0:
        raise click.BadParameter("must be positive", param_hint="--fps")
    for a in model.animations:
        a.fps = fps


def _percent(x: float) -> str:
    return f"{100 * x:.3g}%"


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
@click.option(
    "--method",
    type=click.Choice(["quadric", "shortest-edge"]),
    default="quadric",
    show_default=True,
    help="quadric edge collapse, or the original program's shortest-edge collapse.",
)
@anim_option
@flavor_option
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (shortest-edge sampling).")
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
    measure: bool,
    quiet: bool,
    force: bool,
) -> None:
    """Make a lower-polygon IN: materials, textures, skeleton and skin weights are kept.

    Give --ratio, --triangles or --max-error (this one also with one of the others, as a limit).
    """
    from .simplify.api import simplify_with_info

    if ratio is None and triangles is None and max_error is None:
        raise click.UsageError("give --ratio, --triangles or --max-error")
    _refuse_overwriting(_inputs(src, animations), _outputs(dst), force)
    bar = Progress(quiet)
    started = time.perf_counter()
    bar.stage("loading")
    model = _load(src, animations)
    bar(1.0)
    if model.mesh.triangle_count == 0:
        bar.close()
        _no_triangles(src, "reduce")
    _refuse_overwriting(_inputs(src, animations, model), _outputs(dst), force)
    reduced, facts = simplify_with_info(
        model,
        ratio=ratio,
        triangles=triangles,
        max_error=max_error,
        method=method,
        seed=seed,
        progress=bar.stage("reducing"),
    )
    bar(1.0)
    bar.stage("saving")
    _save(reduced, dst, smd_flavor)
    bar.close()
    elapsed = time.perf_counter() - started
    if quiet:
        return
    before, after = model.mesh.triangle_count, reduced.mesh.triangle_count
    error = ""
    if measure:
        from .metrics import surface_distance

        d = surface_distance(model.mesh, reduced.mesh, samples=100_000, seed=seed)
        error = f", Hausdorff {_percent(d['hausdorff_rel'])} / RMS {_percent(d['rms_rel'])} of the diagonal"
    elif "error" in facts:
        error = f", error {_percent(facts['error'])} of the diagonal ({method} estimate)"
    click.echo(
        f"{Path(src).name}: {before:,} -> {after:,} triangles ({_percent(after / before if before else 0)}), "
        f"{model.mesh.vertex_count:,} -> {reduced.mesh.vertex_count:,} vertices{error}, {elapsed:.2f} s -> {dst}"
    )


@main.command()
@click.argument("a", type=click.Path(dir_okay=False))
@click.argument("b", type=click.Path(dir_okay=False))
@click.option(
    "--samples", type=click.IntRange(min=100), default=200_000, show_default=True, help="Points per surface."
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def compare(a: str, b: str, samples: int, seed: int, as_json: bool) -> None:
    """Surface distance between A and B: symmetric Hausdorff, mean and RMS (Metro's method).

    Area-uniform samples on both surfaces, exact point-to-triangle distances; relative figures are
    divided by A's bounding-box diagonal.
    """
    from .metrics import surface_distance

    ma, mb = _load(a), _load(b)
    for path, m in ((a, ma), (b, mb)):
        if m.mesh.triangle_count == 0:
            raise MeshFormatError("has no triangles to compare", path)
    d = surface_distance(ma.mesh, mb.mesh, samples=samples, seed=seed)
    if not all(math.isfinite(d[k]) for k in ("hausdorff", "mean", "rms", "diagonal")):
        _fail(f"{a}, {b}: the distance is not finite (coordinates too large to measure)")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(
        "\n".join(
            [
                f"A: {a} ({ma.mesh.triangle_count:,} triangles)",
                f"B: {b} ({mb.mesh.triangle_count:,} triangles)",
                f"diagonal of A: {d['diagonal']:.6g}",
                f"Hausdorff: {d['hausdorff']:.6g} ({_percent(d['hausdorff_rel'])})",
                f"mean:      {d['mean']:.6g} ({_percent(d['mean_rel'])})",
                f"RMS:       {d['rms']:.6g} ({_percent(d['rms_rel'])})",
                f"A->B max {d['a_to_b']['max']:.6g}, B->A max {d['b_to_a']['max']:.6g} ({samples:,} samples each)",
            ]
        )
    )


def _size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WIDTHxHEIGHT, e.g. 800x600", param_hint="--size") from None
    if not (0 < w <= 16384 and 0 < h <= 16384):
        raise click.BadParameter("width and height must be 1..16384", param_hint="--size")
    return w, h


@main.command()
@click.argument("src", metavar="IN", type=click.Path(dir_okay=False))
@click.option(
    "-o", "--output", "dst", required=True, type=click.Path(dir_okay=False), help="The image to write."
)
@anim_option
@click.option("--frame", type=float, help="Frame of the (first) animation to show.")
@click.option("--time", "seconds", type=float, help="Time (seconds) of the (first) animation to show.")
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
    from .io._atomic import atomic_write
    from .render import render_image
    from .render.headless import GLUnavailableError

    if frame is not None and seconds is not None:
        raise click.UsageError("give --frame or --time, not both")
    image_format = _image_format(dst)
    width, height = _size(size)
    _refuse_overwriting(_inputs(src, animations), [Path(dst)], force)
    model = _load(src, animations)
    if model.mesh.triangle_count == 0:
        _no_triangles(src, "draw")
    _refuse_overwriting(_inputs(src, animations, model), [Path(dst)], force)
    animation = None
    if frame is not None or seconds is not None:
        animation = _pick_animation(model, None, frame, seconds)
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
        _fail(f"cannot render: {e}")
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


@main.command()
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@anim_option
def view(file: str | None, animations: tuple[str, ...]) -> None:
    """Open the MeshReducer window (with FILE and its animations loaded; with no FILE, the sample)."""
    from .app import run

    if _no_display():
        _fail(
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


@main.command()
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
    """The main job on the built-in sample: LODs of an animated, textured character, with no file of yours.

    Writes the sample (reference SMD, walk animation SMD, texture) into the folder, makes its LODs at
    50, 25 and 10% of the triangles, draws them side by side in a pose of the walk (creature_lods.png)
    and prints a table of triangles, time and surface distance to the original.
    """
    from . import sample
    from .io import load
    from .metrics import surface_distance
    from .simplify.api import simplify_with_info

    out = Path(folder)
    if out.exists() and any(out.iterdir()) and not force:
        raise click.UsageError(f"{out} already holds files; give another --output, or --force")
    bar = Progress(quiet)
    step = bar.stage("demo")
    steps = 2 + 2 * len(DEMO_RATIOS)
    paths = sample.write(out)
    model = load(paths["reference"], animations=[paths["animation"]])
    walk = model.animations[0]
    frame = min(max(frame, 0.0), walk.frame_count - 1.0)
    step(1 / steps)
    rows = [("LOD0", model, None, None, paths["reference"])]
    compiling = CompileClock()
    for i, ratio in enumerate(DEMO_RATIOS, 1):
        started = time.perf_counter()
        with compiling:
            lod, _ = simplify_with_info(model, ratio=ratio)
        seconds = time.perf_counter() - started - compiling.seconds
        target = out / f"{sample.NAME}_lod{i}.smd"
        _save(lod, str(target), "source")
        step((2 * i) / steps)
        distance = surface_distance(model.mesh, lod.mesh, samples=50_000)
        rows.append((f"LOD{i}", lod, seconds, distance, target))
        step((2 * i + 1) / steps)
    strip_path = out / f"{sample.NAME}_lods.png"
    drawn = _draw_strip(rows, walk, frame, strip_path)
    bar.close()

    first = model.mesh
    click.echo(
        f"The built-in sample: a lizard of {first.triangle_count:,} triangles, {len(model.skeleton)} bones, "
        f"a {walk.frame_count}-frame walk; its LODs in {out}/\n"
    )
    header = (
        f"{'':5} {'kept':>5} {'triangles':>10} {'vertices':>9} {'time':>8} {'Hausdorff':>10} {'RMS':>8}  file"
    )
    lines = [header]
    for name, m, seconds, d, path in rows:
        kept = m.mesh.triangle_count / first.triangle_count
        timing = "" if seconds is None else f"{seconds:.2f} s"
        h = "" if d is None else _percent(d["hausdorff_rel"])
        rms = "" if d is None else _percent(d["rms_rel"])
        lines.append(
            f"{name:5} {_percent(kept):>5} {m.mesh.triangle_count:>10,} {m.mesh.vertex_count:>9,} "
            f"{timing:>8} {h:>10} {rms:>8}  {path.name}"
        )
    lines.append("(surface distances to LOD0, relative to its bounding-box diagonal)")
    if compiling.total:
        lines.append(
            f"(the times leave out {compiling.total:.0f} s of compiling kernels, which later runs skip)"
        )
    if drawn:
        lines.append(f"\nLOD0 to LOD{len(DEMO_RATIOS)} at frame {frame:g} of the walk: {strip_path}")
    lines.append(f"\nNext: meshreducer view {out / f'{sample.NAME}_lod1.smd'} --anim {paths['animation']}")
    click.echo("\n".join(lines))


def _draw_strip(rows, animation, frame: float, path: Path) -> bool:
    """The LODs side by side in one pose, as PNG at `path`; False (and a warning) without OpenGL."""
    from .io._atomic import atomic_write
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


if __name__ == "__main__":  # pragma: no cover
    main()
