"""A whole asset folder in one call: find the models, plan their LOD sets, skip what is unchanged, run
the rest on a pool of worker processes (or a Dask cluster), and keep a manifest of what was made.

The parts, in the order a run uses them, each in its module (all re-exported here):

- **Settings** (`_batch_settings`: `Settings`, `LodOptions`, `Level`): what every model gets: its LOD
  set as ``meshreducer lod`` makes it (`meshreducer.lod.lod_chain`: levels or ratios, max error,
  pixels; measured in motion, with switch points and a Source QC fragment), or plain reductions (a
  ratio or a triangle count per level, as ``meshreducer reduce``); the method, the output formats.
- **Discovery** (`_batch_plan`: `plan_batch`): the folder trees walked for OBJ, SMD and glTF files,
  reference SMDs told from animations, animations attached (a .qc, else matching bones), the outputs.
- **The cache and the manifest** (`_batch_cache`: `Manifest`, `cache_key`, `freshness`, `decide`): a
  model is skipped when its inputs (by SHA-256), settings and package version are those of its last
  record and its outputs are there; ``OUT/manifest.jsonl`` gets a line per finished model, so a killed
  run loses only the models that had not finished.
- **Workers** (`_batch_worker`: `Task`, `run_task`): one model read, its LODs made and written
  atomically with their textures, its record returned.
- **Pools** (`_batch_pools`): spawned worker processes (a worker that dies fails only its model and is
  replaced), or Dask distributed (``backend="dask"``: a ``LocalCluster``, or the scheduler at an
  address).
- **The run** (here: `run_batch`): the decisions, the tasks on a pool, the manifest appended as each
  model ends, the report (`meshreducer.report`).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ._batch_cache import Job, Manifest, cache_key, decide, freshness, sha256_file, thumbnail_path
from ._batch_plan import AnimationRef, ModelPlan, OutputPlan, Plan, parse_qc, plan_batch
from ._batch_pools import DaskPool, ProcessPool, make_task
from ._batch_settings import (
    CRASH_HOOK,
    DELAY_HOOK,
    FORMAT_EXTENSIONS,
    MANIFEST,
    MODEL_EXTENSIONS,
    STATE_FOLDER,
    THUMBNAILS,
    BatchUsageError,
    Level,
    LodOptions,
    Settings,
    available_formats,
    gltf_available,
)
from ._batch_worker import THUMB_SIZE, Task, run_task
from ._cores import core_count


@dataclass
class Outcome:
    """One model's end in this run, for the front end: `status` "made", "skipped" or "failed";
    `reason`: why it was made (or skipped), or what went wrong."""

    model: ModelPlan
    status: str
    record: dict | None
    reason: str = ""


@dataclass
class BatchResult:
    outcomes: list[Outcome]
    seconds: float
    report: Path | None = None

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def files_written(self) -> int:
        return sum(
            len(o_["files"]) for o in self.outcomes if o.status == "made" for o_ in o.record["outputs"]
        )


@contextlib.contextmanager
def _locked(out: Path) -> Any:
    """One batch at a time writes into OUT: an exclusive lock on a file in its state folder (the
    kernel drops it when the process ends, however it ends, so a killed run leaves none behind)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    folder = out / STATE_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "lock", "a") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise BatchUsageError(f"{out}: another batch is writing into this folder") from None
        yield


def default_jobs() -> int:
    """All the cores this process may use."""
    return core_count()


def open_pool(
    backend: str = "process", jobs: int | None = None, scheduler: str | None = None
) -> ProcessPool | DaskPool:
    """The workers a batch runs on (not started yet): `jobs` processes (all the cores by default), or
    Dask (``backend="dask"``: a LocalCluster of `jobs` workers, or the scheduler at `scheduler`)."""
    if backend not in ("process", "dask"):
        raise BatchUsageError(f"unknown backend {backend!r} (process or dask)")
    if jobs is not None and jobs < 1:
        raise BatchUsageError("jobs must be at least 1")
    jobs = jobs or default_jobs()
    return DaskPool(jobs, scheduler) if backend == "dask" else ProcessPool(jobs)


def early_pool(
    out: str | os.PathLike[str],
    jobs: int | None = None,
    backend: str = "process",
    scheduler: str | None = None,
) -> ProcessPool | DaskPool:
    """A pool for `run_batch` (`open_pool`), already starting when `out` has no manifest (a first run,
    which makes every model): the workers' imports (0.7 s; Dask's import and cluster, 1.4 s) then
    overlap the reading of the folders (0.6-1.1 s for the bench's 200 models); the kernels load with
    the first model. A later run starts its workers only for models that changed, so that an unchanged
    folder costs no worker."""
    pool = open_pool(backend, jobs, scheduler)
    if not (Path(out) / MANIFEST).is_file():
        pool.start()
    return pool


def run_batch(
    plan: Plan,
    *,
    jobs: int | None = None,
    backend: str = "process",
    scheduler: str | None = None,
    force: bool = False,
    keep_going: bool = False,
    report: str | os.PathLike[str] | None = None,
    on_outcome: Callable[[Outcome], None] | None = None,
    pool: ProcessPool | DaskPool | None = None,
) -> BatchResult:
    """Make the plan's models that are not unchanged (all with `force`); see the module docstring.

    Without `keep_going` no model is started after the first failure. `on_outcome` is called in this
    process for each model as it ends (skipped ones first). With `report`, the HTML report is written
    there at the end (`meshreducer.report`) and every model gets its thumbnail. `pool`: the workers,
    when the caller opened them already (`early_pool`; `jobs`, `backend` and `scheduler` are then its);
    else they are opened here, and closed.
    """
    started = time.perf_counter()
    # the caller's pool stays open for the caller to close; one opened here is closed here
    own = open_pool(backend, jobs, scheduler) if pool is None else contextlib.nullcontext(pool)
    manifest = Manifest(plan.out)
    thumbnails = report is not None
    decisions = decide(plan, manifest, force=force, thumbnails=thumbnails)
    outcomes: dict[str, Outcome] = {}

    def tell(outcome: Outcome) -> None:
        outcomes[outcome.model.id] = outcome
        if on_outcome is not None:
            on_outcome(outcome)

    by_id = {m.id: m for m in plan.models}
    why = {job.model.id: job.reason for job in decisions}
    for job in decisions:
        if job.action == "skip":
            tell(Outcome(job.model, "skipped", job.previous, job.reason))
    tasks = [make_task(plan, job, thumbnails) for job in decisions if job.action != "skip"]
    lock = contextlib.ExitStack()
    if tasks:
        plan.out.mkdir(parents=True, exist_ok=True)
        lock.enter_context(_locked(plan.out))
        manifest = Manifest(plan.out)  # read again under the lock
        manifest.compact()
    failed_once = False

    def on_record(task: Task, record: dict) -> bool:
        nonlocal failed_once
        model = by_id[task.model_id]
        if record.get("status") == "thumbnail":
            tell(Outcome(model, "skipped", task.previous, "unchanged"))
            return True
        manifest.append(record)
        ok = record.get("status") == "ok"
        reason = why[task.model_id] if ok else record.get("error", "")
        tell(Outcome(model, "made" if ok else "failed", record, reason))
        failed_once = failed_once or not ok
        return ok or keep_going

    with lock, own as workers:
        if tasks:
            workers.run(tasks, on_record)
        if plan.facts is not None and plan.out.is_dir():
            plan.facts.save()
    result = BatchResult([outcomes[m.id] for m in plan.models if m.id in outcomes], 0.0)
    if report is not None:
        from .report import write_report

        result.report = Path(report)
        result.seconds = time.perf_counter() - started
        write_report(result.report, plan, result)
    result.seconds = time.perf_counter() - started
    return result


__all__ = [
    "CRASH_HOOK",
    "DELAY_HOOK",
    "FORMAT_EXTENSIONS",
    "MANIFEST",
    "MODEL_EXTENSIONS",
    "STATE_FOLDER",
    "THUMBNAILS",
    "THUMB_SIZE",
    "AnimationRef",
    "BatchResult",
    "BatchUsageError",
    "DaskPool",
    "Job",
    "Level",
    "LodOptions",
    "Manifest",
    "ModelPlan",
    "Outcome",
    "OutputPlan",
    "Plan",
    "ProcessPool",
    "Settings",
    "Task",
    "available_formats",
    "cache_key",
    "decide",
    "default_jobs",
    "early_pool",
    "freshness",
    "gltf_available",
    "open_pool",
    "parse_qc",
    "plan_batch",
    "run_batch",
    "run_task",
    "sha256_file",
    "thumbnail_path",
]
