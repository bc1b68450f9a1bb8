"""A batch's memory: content hashes and cache keys, ``OUT/manifest.jsonl``, and the decision per model
(make, skip, or draw only its picture).

- **The cache**: a model is skipped when the manifest's last record of it was made by this package
  version with these settings from inputs (the model, its animations, material libraries, textures)
  whose SHA-256 is unchanged, and its outputs are all there. The inputs a model reads are only known
  once it is read (an OBJ's textures are named in its MTL), so the record lists them; a later run
  hashes those again. A hash is re-used from the record while the file's size, mtime, ctime and inode
  are the recorded ones and its mtime was at least a second older than the record (git's rule for
  "racily clean" files); otherwise the file is read and hashed again.
- **The manifest**: one JSON line per finished model (made or failed), appended as each finishes; the
  last line of a model is its state. A run killed at any point therefore loses only the models that
  had not finished. Skipped models add no line.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from . import __version__
from ._atomic import atomic_write
from ._batch_plan import ModelPlan, Plan
from ._batch_settings import MANIFEST, RACY_NS, STATE_FOLDER, THUMBNAILS, relative, stamp

_HASH_CHUNK = 1 << 20
ANIMATION = "smd-animation"  # an output's format: an animation a glTF holds, as an SMD beside its LODs


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def input_entry(role: str, path: Path, root: Path, **extra) -> dict:
    st = os.stat(path)
    entry = {"role": role, "path": relative(path, root), "sha256": sha256_file(path), "stat": stamp(st)}
    entry.update(extra)
    return entry


def cache_key(settings: dict, inputs: Sequence[dict]) -> str:
    """The content key of a model: package version, settings, and each input's role, name and hash
    (and an animation's fps)."""
    material = {
        "version": __version__,
        "settings": settings,
        "inputs": [[i["role"], i["path"], i["sha256"], i.get("fps")] for i in inputs],
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def _absolute(name: str, root: Path) -> Path:
    p = Path(name)
    return p if p.is_absolute() else root / p


def _current_hash(entry: dict, root: Path, recorded_ns: int) -> str | None:
    """The SHA-256 of a recorded input now (None when it is gone): the recorded one while its stat is
    unchanged and it was not modified within a second before the record."""
    path = _absolute(entry["path"], root)
    try:
        st = os.stat(path)
    except OSError:
        return None
    now = stamp(st)
    if entry.get("stat") == now and st.st_mtime_ns < recorded_ns - RACY_NS:
        return entry["sha256"]
    try:
        return sha256_file(path)
    except OSError:
        return None


# ------------------------------------------------------------------------------------------- manifest


class Manifest:
    """``OUT/manifest.jsonl``: records appended one line each; the last line of a model is its state.
    A line cut short by a kill is dropped (and the file rewritten without it before the next append)."""

    def __init__(self, out: Path):
        self.path = out / MANIFEST
        self.records: dict[str, dict] = {}
        self._lines = 0
        self._broken = False
        if self.path.is_file():
            with open(self.path, encoding="utf-8", errors="replace") as f:
                for line in f:
                    self._lines += 1
                    try:
                        record = json.loads(line)
                        self.records.pop(record["model"], None)  # keep file order of the last lines
                        self.records[record["model"]] = record
                    except (ValueError, KeyError, TypeError):
                        self._broken = True

    def latest(self, model_id: str) -> dict | None:
        return self.records.get(model_id)

    def compact(self) -> None:
        """Rewrite the file with the last line of each model only, when it holds more (a broken line,
        a model made twice)."""
        if not self._broken and self._lines == len(self.records):
            return

        with atomic_write(self.path, "w", encoding="utf-8", newline="\n") as f:
            f.writelines(_line(r) for r in self.records.values())
        self._lines, self._broken = len(self.records), False

    def append(self, record: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8", newline="\n") as f:
            f.write(_line(record))  # one write of one line: a kill leaves it whole or cut at the end
        self.records.pop(record["model"], None)
        self.records[record["model"]] = record
        self._lines += 1


def _line(record: dict) -> str:
    return json.dumps(record, sort_keys=True, separators=(",", ":")) + "\n"


# ---------------------------------------------------------------------------------------- the decision


@dataclass
class Job:
    """A planned model and what this run does with it: "make", "skip" (unchanged), or "thumbnail"
    (unchanged, but the report needs its picture)."""

    model: ModelPlan
    action: str
    reason: str
    previous: dict | None


def _expected_outputs(model: ModelPlan, record: dict) -> list[str]:
    """The outputs the plan gives the levels `record` made (all of plain reductions; a LOD chain may
    end sooner), its QC fragment if it wrote one, and the animation SMDs it wrote (their names follow
    the input's animations, which its hash covers)."""
    made = {0} | {lv.get("level") for lv in record.get("levels", [])}
    expected = [o.path.as_posix() for o in model.outputs if o.level in made]
    expected += [o["path"] for o in record.get("outputs", []) if o.get("format") == ANIMATION]
    if any(o.get("format") == "qc" for o in record.get("outputs", [])):
        expected.append(model.qc.as_posix() if model.qc is not None else "(no QC fragment planned)")
    return sorted(expected)


def freshness(plan: Plan, model: ModelPlan, record: dict | None) -> str | None:
    """None when `record` (the model's last) still holds, else why the model is to be made again."""
    if record is None:
        return "new"
    if record.get("status") != "ok":
        return "failed last time"
    if record.get("version") != __version__:
        return f"made by meshreducer {record.get('version')}"
    if record.get("settings") != plan.settings.to_json():
        return "settings changed"
    recorded = record.get("inputs", [])
    planned = [{"role": "model", "path": relative(model.path, plan.root)}] + [
        {"role": "animation", **a.to_json(plan.root)} for a in model.animations
    ]
    head = [
        {"role": i["role"], "path": i["path"], **({"fps": i.get("fps")} if i["role"] == "animation" else {})}
        for i in recorded[: len(planned)]
    ]
    if head != planned:
        return "animations changed"
    recorded_ns = int(record.get("finished_ns", 0))
    current = []
    for entry in recorded:
        digest = _current_hash(entry, plan.root, recorded_ns)
        if digest is None:
            return f"{entry['path']} is gone"
        if digest != entry["sha256"]:
            return f"{entry['path']} changed"
        current.append(entry)
    for folder, mtime in record.get("watch", {}).items():  # folders where a named file was missing
        try:
            if os.stat(_absolute(folder, plan.root)).st_mtime_ns != mtime:
                return f"{folder} changed (a file it lacked may be there now)"
        except OSError:
            return f"{folder} is gone"
    if cache_key(record["settings"], current) != record.get("key"):
        return "key differs"
    if sorted(o["path"] for o in record.get("outputs", [])) != _expected_outputs(model, record):
        return "outputs differ"
    for o in record.get("outputs", []):
        for f in o.get("files", []):
            try:
                if os.stat(plan.out / f["path"]).st_size != f["size"]:
                    return f"{f['path']} was changed"
            except OSError:
                return f"{f['path']} is missing"
    for t in record.get("textures", []):  # copied beside the LODs, which name them
        if not (plan.out / t["path"]).is_file():
            return f"{t['path']} is missing"
    return None


def decide(plan: Plan, manifest: Manifest, *, force: bool = False, thumbnails: bool = False) -> list[Job]:
    jobs = []
    for m in plan.models:
        record = manifest.latest(m.id)
        reason = "--force" if force else freshness(plan, m, record)
        if reason is not None:
            jobs.append(Job(m, "make", reason, record))
        elif thumbnails and not (plan.out / thumbnail_path(record)).is_file():
            jobs.append(Job(m, "thumbnail", "unchanged; its picture is missing", record))
        else:
            jobs.append(Job(m, "skip", "unchanged", record))
    return jobs


def thumbnail_path(record: dict) -> Path:
    """Where the LOD strip of a record is kept below OUT (by its key: a changed model gets a new one)."""
    return Path(STATE_FOLDER) / THUMBNAILS / f"{record['key'][:32]}.png"
