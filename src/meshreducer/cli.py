"""The `meshreducer` command line: info, convert, reduce, compare, render, view.

Every command only calls the library. A user's bad file is one line on stderr and exit status 2, never
a traceback; long work shows a progress bar on stderr (hidden with --quiet or when stderr is not a tty).
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import click
import numpy as np

from . import __version__
from .errors import Cancelled, MeshFormatError, SimplifyError
from .model import Model

EXIT_BAD_INPUT = 2

log = logging.getLogger("meshreducer")


class Progress:
    """A one-line progress bar on stderr: ``reducing [########----------]  41%``."""

    width = 30

    def __init__(self, quiet: bool = False, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = not quiet and self.stream.isatty()
        self.label = ""
        self._last = -1

    def stage(self, label: str) -> Callable[[float], None]:
        self.label = label
        self._last = -1
        self(0.0)
        return self

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        pct = int(max(0.0, min(1.0, fraction)) * 100)
        if pct == self._last:
            return
        self._last = pct
        filled = pct * self.width // 100
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{self.label:<10} [{bar}] {pct:3d}%")
        if pct == 100:
            self.stream.write("\n")
        self.stream.flush()


def _fail(message: str) -> None:
    click.echo(f"meshreducer: error: {message}", err=True)
    sys.exit(EXIT_BAD_INPUT)


class _Group(click.Group):
    """Turns the library's user-facing errors into one line and exit status 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (MeshFormatError, SimplifyError) as e:
            _fail(str(e))
        except Cancelled:
            _fail("cancelled")
        except OSError as e:
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            _fail(f"{where}{e.strerror or e}")


def _load(path: str, animations: tuple[str, ...] = ()) -> Model:
    from .io import load

    return load(path, animations=animations)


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
    lines.append("bbox:       ({:.4f}, {:.4f}, {:.4f}) - ({:.4f}, {:.4f}, {:.4f})".format(*lo, *hi))
    click.echo("\n".join(lines))


def _pick_animation(model: Model, name: str | None):
    if not model.animations:
        raise click.UsageError("posing needs an animation: add --anim A.smd")
    if name is None:
        return model.animations[0]
    try:
        return model.animation(name)
    except KeyError as e:
        raise click.UsageError(str(e.args[0])) from None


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
def convert(
    src: str,
    dst: str,
    animations: tuple[str, ...],
    smd_flavor: str | None,
    frame: float | None,
    seconds: float | None,
    animation_name: str | None,
    fps: float | None,
) -> None:
    """Convert IN to OUT (OBJ or SMD, by extension), in the reference pose or posed by an animation."""
    if frame is not None and seconds is not None:
        raise click.UsageError("give --frame or --time, not both")
    model = _load(src, animations)
    _set_fps(model, fps)
    if frame is not None or seconds is not None:
        from . import anim

        animation = _pick_animation(model, animation_name)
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


if __name__ == "__main__":  # pragma: no cover
    main()
