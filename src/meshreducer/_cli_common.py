"""What the `meshreducer` commands share: failing with one line, loading and saving, refusing to
overwrite inputs, the common options."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import click

from ._console import KernelNotice
from .errors import Cancelled, MeshFormatError, SimplifyError
from .model import Model
from .simplify.names import METHODS, PLACEMENTS

EXIT_BAD_INPUT = 2

log = logging.getLogger("meshreducer")


def fail(message: str) -> None:
    click.echo(f"meshreducer: error: {message}", err=True)
    sys.exit(EXIT_BAD_INPUT)


class Group(click.Group):
    """Turns the library's user-facing errors, and wrong usage, into one line and exit status 2."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            status = super().main(*args, standalone_mode=False, **kwargs)
        except click.UsageError as e:  # click's own form is three lines, the usage first
            where = f" (see '{e.ctx.command_path} -h')" if e.ctx is not None else ""
            fail(f"{e.format_message()}{where}")
        except click.ClickException as e:
            fail(e.format_message())
        except click.Abort:
            fail("aborted")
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
            fail(str(e))
        except Cancelled:
            fail("cancelled")
        except OSError as e:
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            fail(f"{where}{e.strerror or e}")
        finally:
            notice.finish()
            kernels.removeHandler(notice)
            kernels.propagate = True


def load_model(path: str, animations: tuple[str, ...] = ()) -> Model:
    from .io import load

    return load(path, animations=animations)


def output_files(dst: str) -> list[Path]:
    """The files that writing `dst` writes (an OBJ's material library, a .gltf's buffer beside it)."""
    out = Path(dst)
    beside = {".obj": ".mtl", ".gltf": ".bin"}.get(out.suffix.lower())
    return [out, out.with_suffix(beside)] if beside else [out]


def input_files(src: str, animations: tuple[str, ...], model: Model | None = None) -> list[Path]:
    """The files a command reads: the model, its animations, and once loaded its material library
    (an OBJ's, named like it) and textures."""
    paths = [Path(src), *map(Path, animations)]
    if Path(src).suffix.lower() == ".obj":
        paths.append(Path(src).with_suffix(".mtl"))
    if model is not None:
        paths += [m.texture for m in model.materials if m.texture is not None]
    return paths


def refuse_overwriting(inputs: list[Path], outputs: list[Path], force: bool) -> None:
    """Nothing is written over a file the command reads, unless --force says so."""
    if force:
        return
    for out in outputs:
        for src in inputs:
            if out.exists() and src.exists() and os.path.samefile(out, src):
                fail(f"{out} is an input of this command; give another output, or --force")


force_option = click.option("--force", is_flag=True, help="Write even over a file the command reads.")


def no_triangles(path: str, what: str) -> None:
    raise MeshFormatError(
        f"has no triangles to {what} (an animation SMD? use its reference SMD, with --anim {Path(path).name})",
        path,
    )


def flavor_for(model: Model, requested: str | None) -> str:
    if requested:
        return requested
    return "goldsrc" if model.format == "smd-goldsrc" else "source"


def save_model(model: Model, path: str, flavor: str | None) -> None:
    from .io import save

    options = {}
    if Path(path).suffix.lower() == ".smd":
        options["flavor"] = flavor_for(model, flavor)
    save(model, path, **options)


anim_option = click.option(
    "--anim",
    "animations",
    multiple=True,
    type=click.Path(dir_okay=False),
    help="An animation SMD (repeatable).",
)
animation_option = click.option(
    "--animation",
    "animation_name",
    help="Which animation to pose with: its name (an --anim file's stem, or one the model holds) or its "
    "number from 0 in the order `info` lists them; default the first.",
)
flavor_option = click.option(
    "--smd-flavor",
    type=click.Choice(["goldsrc", "source"]),
    help="SMD output: goldsrc (Half-Life 1, one bone per vertex) or source (Half-Life 2, weighted links). "
    "Default: the input's flavour, source for OBJ input.",
)


def pick_animation(model: Model, name: str | None, frame: float | None, seconds: float | None):
    """The animation to pose with, after checking that the frame or time lies inside it."""
    if not model.animations:
        raise click.UsageError("posing needs an animation: add --anim A.smd")
    if name is None:
        animation = model.animations[0]
    else:
        try:
            animation = model.animation(name)
        except KeyError as e:
            # (a number picks by position: a glb's own animation and an --anim SMD may share a name)
            if not (name.isdigit() and int(name) < len(model.animations)):
                raise click.UsageError(str(e.args[0])) from None
            animation = model.animations[int(name)]
    last = animation.frame_count - 1
    if frame is not None and not 0 <= frame <= last:
        raise click.BadParameter(f"{animation.name} has frames 0..{last}", param_hint="--frame")
    if seconds is not None and not 0 <= seconds <= animation.duration:
        raise click.BadParameter(
            f"{animation.name} lasts {animation.duration:.4g} s at {animation.fps:g} fps", param_hint="--time"
        )
    return animation


def set_fps(model: Model, fps: float | None) -> None:
    if fps is None:
        return
    if fps <= 0:
        raise click.BadParameter("must be positive", param_hint="--fps")
    for a in model.animations:
        a.fps = fps


def percent(x: float) -> str:
    return f"{100 * x:.3g}%"


def parse_size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WIDTHxHEIGHT, e.g. 800x600", param_hint="--size") from None
    if not (0 < w <= 16384 and 0 < h <= 16384):
        raise click.BadParameter("width and height must be 1..16384", param_hint="--size")
    return w, h


method_option = click.option(
    "--method",
    type=click.Choice(METHODS),
    default="quadric",
    show_default=True,
    help="quadric edge collapse, or the original program's shortest-edge collapse.",
)
# for commands that write LOD sets: Source SMDs need every LOD vertex on a LOD0 vertex
set_placement_option = click.option(
    "--placement",
    type=click.Choice(["auto", *PLACEMENTS]),
    default="auto",
    show_default=True,
    help="Where the kept vertices go: on the input's own vertices (vertex), where each collapse's error is "
    "least (quadric), or that fitted to the input surface as a whole (optimal). auto: vertex for Source "
    "SMDs, whose studiomdl matches LOD vertices to LOD0's, else optimal.",
)
