"""`meshreducer batch`: LODs of every model below folders, on a pool of processes or a Dask cluster.

The command only parses, prints and sets the exit status; the work is `meshreducer.batch`, the page
`meshreducer.report`. Added to the command group by `cli.py` (``cli.add_command(batch)``).
"""

from __future__ import annotations

import contextlib
import logging
import sys
from pathlib import Path

import click

from ._cli_common import method_option, set_placement_option
from ._cli_lod import (
    frames_option,
    levels_option,
    max_error_option,
    parse_ratios,
    pixels_option,
    poses_option,
    ratios_option,
)
from ._console import Progress, count

EXIT_FAILED = 1  # a model failed (its line says why)


def _numbers(values: tuple[str, ...], kind: type, option: str) -> list:
    """`--ratio 0.5 --ratio 0.25,0.1` -> [0.5, 0.25, 0.1]."""
    out = []
    for value in values:
        for part in value.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                out.append(kind(part))
            except ValueError:
                what = "a number" if kind is float else "a whole number"
                raise click.BadParameter(f"{part!r} is not {what}", param_hint=option) from None
    return out


def _settings(ctx: click.Context, ratio, triangles, lod_options: dict, common: dict):
    """Plain reductions (--ratio/--triangles) or a LOD set (the lod options; the default: 3 levels)."""
    from .batch import BatchUsageError, Level, LodOptions, Settings

    r = _numbers(ratio, float, "--ratio")
    t = _numbers(triangles, int, "--triangles")
    if r and t:
        raise click.UsageError("give --ratio or --triangles, not both")
    given = [
        f"--{name.replace('_', '-')}"
        for name in ("levels", "ratios", "max_error", "pixels", "frames")
        if ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT
    ]
    if (r or t) and given:
        raise click.UsageError(
            f"--ratio/--triangles make plain reductions, {' and '.join(given)} a LOD set: not both"
        )
    names = tuple(f.strip().lower() for f in (common.pop("formats") or "").split(",") if f.strip())
    try:
        if r or t:
            levels = tuple(Level(ratio=x) for x in r) + tuple(Level(triangles=n) for n in t)
            return Settings(levels, formats=names, **common)
        lod = LodOptions(
            levels=lod_options["levels"],
            ratios=parse_ratios(lod_options["ratios"]),
            max_error=lod_options["max_error"],
            pixels=lod_options["pixels"],
            frames=lod_options["frames"],
        )
        return Settings(formats=names, lod=lod, **common)
    except BatchUsageError as e:
        raise click.UsageError(str(e)) from None


class _Lines:
    """Lines above the progress bar (tqdm redraws it below them), or plain lines without one."""

    def __init__(self, bar: Progress):
        self.bar = bar

    def __call__(self, line: str, err: bool = False) -> None:
        if self.bar.enabled:
            from tqdm import tqdm

            tqdm.write(line, file=sys.stderr if err else sys.stdout)
        else:
            click.echo(line, err=err)


def _made_line(outcome) -> str:
    """A made model's line (-v), and below it a line for each level whose uv seams had to move."""
    from .simplify.api import seams_said

    record = outcome.record
    levels = record.get("levels", [])
    lods = ", ".join(f"{lv['triangles']:,}" for lv in levels) or "no LOD (none would be 1.5x smaller)"
    line = f"made {outcome.model.id} ({outcome.reason}): {record.get('triangles', 0):,} -> {lods} triangles"
    if any(o.get("format") == "qc" for o in record.get("outputs", [])):  # (not for GoldSrc, glTF, OBJ)
        line += "; $lod " + ", ".join(f"{lv['source_threshold']:.4g}" for lv in levels)
    line += f", {record.get('seconds') or 0:.2f} s"
    return "\n".join([line, *(f"  LOD{lv['level']}: {said}" for lv in levels if (said := seams_said(lv)))])


def _print_plan(plan, jobs) -> None:
    click.echo(f"levels: {plan.settings.describe_levels()}")
    counts = {"make": 0, "skip": 0, "thumbnail": 0}
    for note in plan.notes:
        click.echo(f"meshreducer: warning: {note}", err=True)
    for job in jobs:
        m = job.model
        counts[job.action] += 1
        anims = ""
        if m.animations:
            names = ", ".join(
                f"{a.path.name}" + (f" ({a.via}" + (f", {a.fps:g} fps" if a.fps else "") + ")")
                for a in m.animations
            )
            anims = f"; animations: {names}"
        click.echo(f"{m.id} ({m.kind}{anims})")
        outputs = ", ".join(o.path.as_posix() for o in m.outputs)
        if m.qc is not None:
            outputs += f", {m.qc.as_posix()} (Source only)"
        if plan.settings.lod is not None:
            outputs += " (at most: the chain ends where a level would add little)"
        if job.action == "make":
            click.echo(f"  make ({job.reason}): {outputs}")
        elif job.action == "thumbnail":
            click.echo(f"  unchanged, skip (only its picture is drawn for the report): {outputs}")
        else:
            click.echo(f"  unchanged, skip: {outputs}")
    for a in plan.unattached:
        click.echo(f"animation of no model (its bones match none in its folder, no .qc names it): {a}")
    click.echo(
        f"{count(len(jobs), 'model')}: {counts['make']} to make, {counts['skip'] + counts['thumbnail']} unchanged "
        f"-> {plan.out}"
    )


@click.command("batch")
@click.argument("sources", metavar="SRC...", nargs=-1, required=True, type=click.Path(exists=True))
@click.option(
    "-o", "--output", "out", required=True, type=click.Path(file_okay=False), help="The folder to write into."
)
@levels_option
@ratios_option
@max_error_option
@pixels_option
@frames_option
@click.option(
    "--ratio",
    "ratio",
    multiple=True,
    help="Plain reductions instead of a LOD set: fractions of the triangles, one LOD each, each made as "
    "'meshreducer reduce --ratio' makes it (not measured unless --measure; no switch points, no QC "
    "fragment); repeatable or a comma list (0.5,0.25,0.1).",
)
@click.option(
    "--triangles",
    "triangle_counts",
    multiple=True,
    help="Plain reductions to these triangle counts, one LOD each (as --ratio).",
)
@method_option
@poses_option
@click.option("--formats", help="Output formats, a comma list of smd, obj, glb [default: each model's own].")
@click.option(
    "--smd-flavor",
    type=click.Choice(["goldsrc", "source"]),
    help="SMD output flavor [default: the input's; source for OBJ and glTF].",
)
@set_placement_option
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (shortest-edge sampling).")
@click.option(
    "--measure",
    is_flag=True,
    help="With --ratio/--triangles: also measure each LOD's Hausdorff and RMS distance (a LOD set always is).",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    help="Worker processes [default: the cores this process may use].",
)
@click.option(
    "--backend",
    type=click.Choice(["process", "dask"]),
    help="A pool of local processes (default), or Dask distributed (pip install 'meshreducer[dask]').",
)
@click.option(
    "--scheduler", metavar="ADDRESS", help="A Dask scheduler (tcp://host:8786); implies --backend dask."
)
@click.option("-k", "--keep-going", is_flag=True, help="Go on after a model fails.")
@click.option("--force", is_flag=True, help="Make every model again, unchanged or not.")
@click.option("-n", "--dry-run", is_flag=True, help="Print the plan (models, animations, outputs) only.")
@click.option(
    "--report", type=click.Path(dir_okay=False), help="Write an HTML report (one self-contained page)."
)
@click.option(
    "-q", "--quiet", is_flag=True, help="No progress bar and no summary line (failures are printed)."
)
@click.option("-v", "--verbose", is_flag=True, help="A line per model, and its warnings.")
@click.pass_context
def batch(
    ctx: click.Context,
    sources: tuple[str, ...],
    out: str,
    levels: int | None,
    ratios: str | None,
    max_error: float | None,
    pixels: float,
    frames: int,
    ratio: tuple[str, ...],
    triangle_counts: tuple[str, ...],
    method: str,
    poses: str,
    formats: str | None,
    smd_flavor: str | None,
    placement: str,
    seed: int,
    measure: bool,
    jobs: int | None,
    backend: str | None,
    scheduler: str | None,
    keep_going: bool,
    force: bool,
    dry_run: bool,
    report: str | None,
    quiet: bool,
    verbose: bool,
) -> None:
    """LOD sets of every model below the SRC folders (OBJ, SMD, glTF), written into OUT.

    Each model gets the LOD set 'meshreducer lod' makes with the same options (--levels, --ratios,
    --max-error, --pixels, --frames, --poses; default 3 levels): each LOD measured against LOD0 in
    the poses of its animations, with its switch points, and for Source SMDs the QC fragment
    NAME_lod.qc; the manifest and the report carry every LOD's triangles, errors and thresholds.
    --ratio/--triangles make plain reductions instead, each as 'meshreducer reduce' makes it (exact
    targets, no measurement but with --measure, no switch points).

    An SMD with triangles is a model, one without an animation; a model's animations are the
    $sequence files of a .qc that names it, else the animation SMDs of its folder whose bones match.
    Outputs are OUT/<folder>/<name>_lod<i>.<ext>, one per level and format, with their textures.
    A model whose inputs (files, animations, textures), settings and meshreducer version are those of
    its last run is skipped (--force makes it again); OUT/manifest.jsonl gets a line per finished
    model, so a killed run, started again, makes only what was not finished.

    Exit status: 0 when every model was made or unchanged, 1 when one failed (each failure is one
    line naming its file), 2 for wrong usage.
    """
    from . import batch as b

    lod_options = {
        "levels": levels,
        "ratios": ratios,
        "max_error": max_error,
        "pixels": pixels,
        "frames": frames,
    }
    common = {
        "method": method,
        "formats": formats,
        "seed": seed,
        "smd_flavor": smd_flavor,
        "measure": measure,
        "placement": placement,
        "poses": poses,
    }
    settings = _settings(ctx, ratio, triangle_counts, lod_options, common)
    if scheduler and backend == "process":
        raise click.UsageError("--scheduler is a Dask scheduler: it goes with --backend dask")
    backend = "dask" if scheduler else (backend or "process")
    verbose = verbose or logging.getLogger("meshreducer").getEffectiveLevel() <= logging.INFO
    if verbose:
        logging.getLogger("meshreducer").setLevel(logging.INFO)
    # a first run's workers start now, importing what they need while the folders are read
    try:
        early = b.early_pool(out, jobs, backend, scheduler) if not dry_run else contextlib.nullcontext()
    except b.BatchUsageError as e:
        raise click.UsageError(str(e)) from None
    with early as pool:
        try:
            plan = b.plan_batch(sources, out, settings)
            if dry_run:
                manifest = b.Manifest(plan.out)
                _print_plan(plan, b.decide(plan, manifest, force=force, thumbnails=report is not None))
                return
            for note in plan.notes:
                click.echo(f"meshreducer: warning: {note}", err=True)
            if not plan.models:
                if not quiet:
                    click.echo(f"no models found in {', '.join(sources)}")
                return
            bar = Progress(quiet)
            say = _Lines(bar)
            step = bar.stage("batch")
            done = 0

            def on_outcome(outcome: b.Outcome) -> None:
                nonlocal done
                done += 1
                step(done / len(plan.models))
                record = outcome.record or {}
                if outcome.status == "failed":
                    say(f"meshreducer: error: {record.get('error') or outcome.reason}", err=True)
                elif verbose:
                    say(_made_line(outcome) if outcome.status == "made" else f"unchanged {outcome.model.id}")
                if verbose and outcome.status != "skipped":
                    for w in record.get("warnings", []):
                        say(f"meshreducer: warning: {outcome.model.id}: {w}", err=True)

            try:
                result = b.run_batch(
                    plan,
                    jobs=jobs,
                    backend=backend,
                    scheduler=scheduler,
                    force=force,
                    keep_going=keep_going,
                    report=report,
                    on_outcome=on_outcome,
                    pool=pool,
                )
            finally:
                bar.close()
        except b.BatchUsageError as e:
            raise click.UsageError(str(e)) from None
    if not quiet:
        _summary(result, plan, keep_going, verbose)
    if result.failed:
        ctx.exit(EXIT_FAILED)


def _summary(result, plan, keep_going: bool, verbose: bool) -> None:
    made, skipped, failed = result.count("made"), result.count("skipped"), result.count("failed")
    left = len(plan.models) - len(result.outcomes)
    parts = [f"{made} made", f"{skipped} unchanged", f"{failed} failed"]
    if left:
        parts.append(f"{left} not started (stopped at the first failure; --keep-going goes on)")
    files = result.files_written
    line = f"{count(len(plan.models), 'model')}: {', '.join(parts)}; {count(files, 'file')} written into {plan.out}"
    line += f" ({result.seconds:.1f} s)"
    if result.report is not None:
        line += f"; report: {result.report}"
    warned = [o for o in result.outcomes if o.status == "made" and o.record.get("warnings")]
    if warned and not verbose:
        warnings = sum(len(o.record["warnings"]) for o in warned)
        line += f"\n{count(warnings, 'warning')} in {count(len(warned), 'model')} (in {Path(plan.out) / 'manifest.jsonl'}; -v prints them)"
    click.echo(line)
