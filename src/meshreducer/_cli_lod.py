"""`meshreducer lod`: a model's LOD set in one go: the LOD files, `lods.json`, a table, and for Source
the QC `$lod` blocks. Its chain options (levels, ratios, max error, pixels, poses, frames) are defined
here once; `meshreducer batch` takes the same ones (`_cli_batch`)."""

from __future__ import annotations

from pathlib import Path

import click

from ._cli_common import (
    flavor_for,
    flavor_option,
    load_model,
    no_triangles,
    percent,
    refuse_overwriting,
    set_placement_option,
)
from ._console import Progress

FORMATS = {"smd": ".smd", "obj": ".obj", "glb": ".glb", "gltf": ".gltf"}


def parse_ratios(value: str | None) -> list[float] | None:
    """The --ratios list: "0.5,0.25,0.12" -> [0.5, 0.25, 0.12]."""
    if value is None:
        return None
    try:
        return [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(
            "expected fractions separated by commas, e.g. 0.5,0.25,0.12", param_hint="--ratios"
        ) from None


# the options of a LOD chain (`lod.lod_chain`), shared with `meshreducer batch`
levels_option = click.option(
    "--levels",
    type=click.IntRange(1, 7),
    help="Number of LODs below LOD0, each half the one before [default: 3].",
)
ratios_option = click.option("--ratios", help="The LODs' fractions of LOD0's triangles, e.g. 0.5,0.25,0.12.")
max_error_option = click.option(
    "--max-error",
    type=float,
    help="Worst posed Hausdorff distance a LOD may have, a fraction of the diagonal.",
)
pixels_option = click.option(
    "--pixels", type=float, default=1.0, show_default=True, help="Screen error the switch points allow."
)
poses_option = click.option(
    "--poses",
    type=click.Choice(["auto", "bind"]),
    default="auto",
    show_default=True,
    help="Weigh the animations' poses (auto) or the bind pose only.",
)
frames_option = click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=16,
    show_default=True,
    help="Frames per animation the errors are measured in.",
)


def _output_format(src: str, requested: str | None) -> str:
    if requested:
        return requested
    suffix = Path(src).suffix.lower()
    return {".smd": "smd", ".obj": "obj", ".glb": "glb", ".gltf": "glb"}.get(suffix, "smd")


@click.command()
@click.argument("ref", metavar="REF", type=click.Path(dir_okay=False))
@click.option(
    "--anim",
    "animations",
    multiple=True,
    type=click.Path(dir_okay=False),
    help="An animation SMD (repeatable).",
)
@click.option(
    "-o", "--output", "folder", required=True, type=click.Path(file_okay=False), help="Folder for the set."
)
@levels_option
@ratios_option
@max_error_option
@pixels_option
@click.option(
    "--qc",
    "qc_file",
    type=click.Path(dir_okay=False),
    help="Write the QC fragment here [default: DIR/NAME_lod.qc].",
)
@flavor_option
@click.option(
    "--format", "out_format", type=click.Choice(sorted(FORMATS)), help="LOD files' format [default: REF's]."
)
@poses_option
@set_placement_option
@frames_option
@click.option("--force", is_flag=True, help="Write over the files of an earlier set.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no table.")
def lod(
    ref: str,
    animations: tuple[str, ...],
    folder: str,
    levels: int | None,
    ratios: str | None,
    max_error: float | None,
    pixels: float,
    qc_file: str | None,
    smd_flavor: str | None,
    out_format: str | None,
    poses: str,
    placement: str,
    frames: int,
    force: bool,
    quiet: bool,
) -> None:
    """Make REF's LOD set in DIR: NAME_lod1, NAME_lod2 ... (each measured against LOD0 in the poses of
    its animations), lods.json with every LOD's figures and switch points, and for Source SMDs a QC
    fragment with the $lod and $shadowlod blocks.

    The chain ends where a LOD would not be 1.5x smaller than the one before, or (--max-error) where
    its error would pass the limit; at most 7 LODs below LOD0.
    """
    from .lod import LodSet, lod_chain, placement_for, set_files, write_set
    from .simplify.api import seams_said

    if levels is not None and ratios is not None:
        raise click.UsageError("give --levels or --ratios, not both")
    if pixels <= 0:
        raise click.BadParameter("must be > 0", param_hint="--pixels")
    if max_error is not None and not max_error > 0:
        raise click.BadParameter("must be > 0", param_hint="--max-error")
    fmt = _output_format(ref, out_format)
    bar = Progress(quiet)
    bar.stage("loading")
    model = load_model(ref, animations)
    bar(1.0)
    if model.mesh.triangle_count == 0:
        bar.close()
        no_triangles(ref, "make LODs of")
    target = flavor_for(model, smd_flavor) if fmt == "smd" else fmt
    if placement == "auto":
        placement = placement_for(target)
    lods = LodSet([], target, pixels, placement, Path(ref), [a.name for a in model.animations], frames)
    # checked before the work: every name a set of this model could have (an earlier, longer one too)
    planned = _with_qc(set_files(lods, folder, model), qc_file)
    existing = planned.existing()
    if existing and not force:
        bar.close()
        raise click.UsageError(f"{existing[0]} exists (an earlier set?); give another -o folder, or --force")
    refuse_overwriting([Path(ref), *map(Path, animations)], planned.possible, force=False)
    try:
        lods.chain = lod_chain(
            model,
            levels=levels,
            ratios=parse_ratios(ratios),
            max_error=max_error,
            pixels=pixels,
            poses="auto" if poses == "auto" else None,
            frames=frames,
            placement=placement,
            progress=bar.stage("making LODs"),
        )
    finally:
        bar.close()
    where = _with_qc(set_files(lods, folder), qc_file)
    write_set(lods, where)
    notes = []
    if where.qc is not None and len(lods.chain) > 1:
        notes.append(f"QC fragment: {where.qc} (paste it into your model's .qc, beside $body)")
    elif target == "goldsrc":
        notes.append("GoldSrc has no $lod: the LOD SMDs are written for use as separate models")
    notes += [
        f"{p}: animation {lods.chain[0].model.animations[i].name!r}" for i, p in where.animations.items()
    ]
    if len(lods.chain) == 1:
        notes.append("no LOD was made: the first level would not be 1.5x smaller (or passed --max-error)")
    notes += [f"LOD{x.level}: {said}" for x in lods.chain[1:] if (said := seams_said(x.info))]
    if quiet:
        return
    click.echo(_table(lods.chain, where.files, where.reference))
    for note in notes:
        click.echo(note)


def _with_qc(where, qc_file: str | None):
    """The set's files with the QC fragment where --qc says (Source sets only)."""
    if qc_file and where.qc is not None:
        where.possible[where.possible.index(where.qc)] = Path(qc_file)
        where.qc = Path(qc_file)
    return where


def _table(chain, files, reference: str) -> str:
    rows = [("LOD", "triangles", "vertices", "Hausdorff", "RMS", "$lod", "screen", "file")]
    for lod in chain:
        name = files[lod.level].name if lod.level in files else Path(reference).name
        if lod.level == 0:
            rows.append(("0", f"{lod.triangles:,}", f"{lod.vertices:,}", "-", "-", "-", "-", name))
            continue
        rows.append(
            (
                str(lod.level),
                f"{lod.triangles:,}",
                f"{lod.vertices:,}",
                f"{lod.hausdorff:.4g} ({percent(lod.hausdorff_rel)})",
                f"{lod.rms:.4g} ({percent(lod.rms_rel)})",
                f"{lod.threshold:.4g}",
                f"{percent(lod.screen_fraction)}",
                name,
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
