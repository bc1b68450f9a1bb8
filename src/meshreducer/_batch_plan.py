"""Finding a batch's models: the folder trees walked for OBJ, SMD and glTF files, reference SMDs told
from animation SMDs by their triangles, animations attached (by a .qc that names the model, else by
matching bones in its folder), and what each model is to write into OUT.

An SMD with a ``triangles`` block is a model; one without is an animation. A model's animations are
the ``$sequence`` files of a ``.qc`` that names it (``$body``, ``$model``, ``$bodygroup``), else the
animation SMDs of its folder whose bones are all bones of the model (what attaching them needs). What
discovery learns of an SMD (its kind and bones) is kept in OUT, keyed by the file's size and times, so
that a second run reads no SMD at all. Nothing here loads numba: planning reads SMDs as text.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from ._atomic import atomic_write
from ._batch_settings import (
    FACTS_FILE,
    FORMAT_EXTENSIONS,
    MANIFEST,
    MODEL_EXTENSIONS,
    RACY_NS,
    STATE_FOLDER,
    BatchUsageError,
    Settings,
    gltf_available,
    relative,
    stamp,
)


@dataclass
class AnimationRef:
    path: Path
    fps: float | None = None  # a .qc's `fps` for the sequence; None: the model's default (30)
    via: str = "bones"  # "bones" (matched in its folder) or the .qc that names it

    def to_json(self, root: Path) -> dict:
        return {"path": relative(self.path, root), "fps": self.fps}


@dataclass
class OutputPlan:
    level: int  # 1..n; 0: LOD0 itself, which a LOD set in another format than the input's holds too
    format: str
    path: Path  # relative to OUT


@dataclass
class ModelPlan:
    id: str  # the model's path below the common folder, with "/"
    path: Path  # absolute
    kind: str  # "obj", "smd" or "gltf"
    animations: list[AnimationRef]
    # every file the model may write: of a LOD set, every level it can reach (the chain may end sooner)
    outputs: list[OutputPlan]
    qc: Path | None = None  # a Source LOD set's QC fragment (relative to OUT), when it has one


@dataclass
class Plan:
    sources: list[Path]
    root: Path  # the sources' common folder: model ids and output folders are relative to it
    out: Path
    settings: Settings
    models: list[ModelPlan]
    unattached: list[Path] = field(default_factory=list)  # animation SMDs of no model
    notes: list[str] = field(default_factory=list)  # what discovery could not use, in words
    facts: _FactsCache | None = field(default=None, repr=False)  # saved by run_batch, not by a dry run


@dataclass
class _SmdFacts:
    kind: str  # "reference", "animation" or "unknown" (left to the reader to say what is wrong)
    bones: list[str]


_NODE_LINE = re.compile(rb'^\s*-?\d+\s+"([^"]*)"\s+-?\d+', re.MULTILINE)


def _smd_facts(path: Path) -> _SmdFacts:
    """Whether an SMD has triangles, and its bone names, from its text (without the reader, which
    would load numba into the planning process). Anything unexpected is "unknown": the file is then
    treated as a model, and the reader names what is wrong with it."""
    data = path.read_bytes()
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            data = data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError:
            return _SmdFacts("unknown", [])
    lower = data.lower()
    blocks = _block_starts(lower)
    if "nodes" not in blocks:
        return _SmdFacts("unknown", [])
    start = blocks["nodes"]
    end = re.compile(rb"^[ \t]*end\b", re.MULTILINE).search(lower, start)
    if end is None:
        return _SmdFacts("unknown", [])
    names = []
    for m in _NODE_LINE.finditer(data, start, end.start()):
        raw = m.group(1)
        try:
            names.append(raw.decode("utf-8"))
        except UnicodeDecodeError:
            names.append(raw.decode("latin-1"))
    return _SmdFacts("reference" if "triangles" in blocks else "animation", names)


def _block_starts(lower: bytes) -> dict[str, int]:
    """Offsets just after the `nodes` and `triangles` lines of an SMD's lower-cased bytes. A plain
    find per keyword (fast on megabytes), each hit checked to stand alone on its line."""
    found: dict[str, int] = {}
    for word in (b"nodes", b"triangles"):
        at = lower.find(word)
        while at >= 0:
            line_start = lower.rfind(b"\n", 0, at) + 1
            line_end = lower.find(b"\n", at)
            line_end = len(lower) if line_end < 0 else line_end
            line = lower[line_start:line_end].split(b"//", 1)[0].strip()
            if line == word:
                found[word.decode()] = line_end
                break
            at = lower.find(word, at + len(word))
    return found


class _FactsCache:
    """What `_smd_facts` found per SMD, keyed by path and valid while the file's stat is the same.
    Kept in OUT; written only when it changed."""

    def __init__(self, path: Path | None):
        self.path = path
        self.entries: dict[str, dict] = {}
        self.changed = False
        if path is not None and path.is_file():
            with contextlib.suppress(OSError, ValueError):
                self.entries = json.loads(path.read_text(encoding="utf-8"))

    def facts(self, smd: Path) -> _SmdFacts:
        key = str(smd)
        st = os.stat(smd)
        now = stamp(st)
        entry = self.entries.get(key)
        if entry is not None and entry.get("stat") == now:
            return _SmdFacts(entry["kind"], entry["bones"])
        facts = _smd_facts(smd)
        if st.st_mtime_ns < time.time_ns() - RACY_NS:  # a file still being written is read again
            self.entries[key] = {"stat": now, "kind": facts.kind, "bones": facts.bones}
            self.changed = True
        return facts

    def save(self) -> None:
        if self.path is None or not self.changed:
            return

        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.path, "w", encoding="utf-8") as f:
            json.dump(self.entries, f)
        self.changed = False


# .qc files: tokens are quoted strings, braces and bare words; // and /* */ are comments
_QC_PART = re.compile(r'"([^"\n]*)"?|(//[^\n]*)|(/\*.*?(?:\*/|\Z))|([{}])|([^\s{}"]+)', re.DOTALL)
_QC_FILE_COMMANDS = {"$body": 2, "$model": 2}  # command -> position of the file after it


def _qc_tokens(text: str) -> list[str]:
    tokens = []
    for m in _QC_PART.finditer(text):
        quoted, _line_comment, _block_comment, brace, word = m.groups()
        if quoted is not None:
            tokens.append(quoted)
        elif brace is not None:
            tokens.append(brace)
        elif word is not None:
            tokens.append(word)
    return tokens


@dataclass
class _Qc:
    path: Path
    bodies: list[Path] = field(default_factory=list)
    sequences: list[tuple[Path, float | None]] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


def _resolve_case_insensitive(folder: Path, name: str, suffix: str = ".smd") -> Path | None:
    """`name` relative to `folder` as a .qc means it: with or without its extension, any case."""
    name = name.replace("\\", "/")
    candidates = [name] if name.lower().endswith(suffix) else [name + suffix, name]
    for candidate in candidates:
        current = folder
        for part in [p for p in candidate.split("/") if p]:
            if part in (".", ".."):
                current = current / part
                continue
            exact = current / part
            if exact.exists():
                current = exact
                continue
            try:
                match = next((e for e in os.listdir(current) if e.lower() == part.lower()), None)
            except OSError:
                match = None
            if match is None:
                break
            current = current / match
        else:
            if current.is_file():
                return Path(os.path.abspath(current))
    return None


def parse_qc(path: Path, _depth: int = 0) -> _Qc:
    """The reference SMDs a .qc compiles ($body, $model, $bodygroup's studio lines) and its sequences'
    files with their fps ($sequence, directly or through $animation; $cd and $include followed)."""
    qc = _Qc(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as e:
        qc.missing.append(f"{path}: cannot read: {e.strerror or e}")
        return qc
    tokens = _qc_tokens(text)
    folder = path.parent
    animations: dict[str, tuple[Path, float | None]] = {}

    def file(name: str) -> Path | None:
        found = _resolve_case_insensitive(folder, name)
        if found is None:
            qc.missing.append(f"{path}: names {name!r}, which is not there")
        return found

    def arguments(i: int) -> tuple[list[str], int]:
        """The words after the command at i up to the next command, a brace block taken whole."""
        j, depth, out = i + 1, 0, []
        while j < len(tokens) and (depth or not tokens[j].startswith("$")):
            t = tokens[j]
            depth += (t == "{") - (t == "}")
            out.append(t)
            j += 1
            if depth < 0:
                break
        return out, j

    def fps_of(args: list[str]) -> float | None:
        for k, a in enumerate(args[:-1]):
            if a.lower() == "fps":
                with contextlib.suppress(ValueError):
                    return float(args[k + 1])
        return None

    i = 0
    while i < len(tokens):
        command = tokens[i].lower()
        if not command.startswith("$"):
            i += 1
            continue
        args, nxt = arguments(i)
        if command == "$cd" and args:
            folder = (folder / args[0].replace("\\", "/")).resolve()
        elif command == "$include" and args and _depth < 8:
            included = _resolve_case_insensitive(folder, args[0], ".qci") or _resolve_case_insensitive(
                folder, args[0], ".qc"
            )
            if included is not None:
                inner = parse_qc(included, _depth + 1)
                qc.bodies += inner.bodies
                qc.sequences += inner.sequences
                qc.missing += inner.missing
        elif command in _QC_FILE_COMMANDS and len(args) >= _QC_FILE_COMMANDS[command]:
            found = file(args[_QC_FILE_COMMANDS[command] - 1])
            if found is not None:
                qc.bodies.append(found)
        elif command == "$bodygroup":
            for k, a in enumerate(args[:-1]):
                if a.lower() == "studio":
                    found = file(args[k + 1])
                    if found is not None:
                        qc.bodies.append(found)
        elif command == "$animation" and len(args) >= 2:
            found = file(args[1])
            if found is not None:
                animations[args[0].lower()] = (found, fps_of(args))
        elif command == "$sequence" and len(args) >= 2:
            words = [a for a in args[1:] if a not in ("{", "}")]
            fps = fps_of(words)
            if words:
                first = words[0]
                if first.lower() in animations:
                    found, anim_fps = animations[first.lower()]
                    qc.sequences.append((found, fps if fps is not None else anim_fps))
                else:
                    found = file(first)
                    if found is not None:
                        qc.sequences.append((found, fps))
        i = nxt if nxt > i else i + 1
    return qc


def _common_root(sources: Sequence[Path]) -> Path:
    folders = [s if s.is_dir() else s.parent for s in sources]
    return Path(os.path.commonpath([str(f) for f in folders]))


def _earlier_out(folder: Path) -> bool:
    """Whether `folder` is another batch's OUT (its state folder and manifest): LODs, not models."""
    return (folder / STATE_FOLDER).is_dir() and (folder / MANIFEST).is_file()


def _lod_set_files(folder: Path, names: Sequence[str]) -> set[str]:
    """The names in `folder` that the LOD set its lods.json describes (`meshreducer lod`, the window's
    Save LOD set) wrote: the levels below LOD0, LOD0 where the set holds a copy (NAME_lod0), the
    animation SMDs beside them, and an OBJ's or .gltf's files beside those. LOD0 as the reference
    itself stays a model. An unreadable lods.json is no set's."""
    try:
        with open(folder / "lods.json", encoding="utf-8") as f:
            facts = json.load(f)
        listed = [lv["file"] for lv in facts["levels"] if lv["level"] > 0 or "_lod0." in lv["file"]]
        listed += [a["file"] for a in facts.get("animation_files", [])]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return set()
    present = set(names)
    written = {n for n in listed if isinstance(n, str) and n in present}  # names in this folder only
    stems = {Path(n).stem for n in written}
    written |= {n for n in present if Path(n).stem in stems and Path(n).suffix.lower() in (".mtl", ".bin")}
    return written


def _walk(
    sources: Sequence[Path], out: Path, skipped: list[str] | None = None
) -> tuple[list[Path], list[Path], set[Path]]:
    """(model-like files, .qc files, files that are only context) below `sources`, sorted; hidden
    folders, OUT, an earlier batch's OUT below a source and the files of a LOD set (lods.json) left
    out, each with a note in `skipped`. A source that is a file brings the SMD and .qc files beside it
    as context: its animations, not models of the batch."""
    extensions = {".obj", ".smd", ".qc"} | ({".glb", ".gltf"} if gltf_available() else set())
    files: set[Path] = set()
    context: set[Path] = set()
    out_resolved = out.resolve()
    for source in sources:
        if source.is_file():
            if source.suffix.lower() in extensions:
                files.add(source)
            with contextlib.suppress(OSError):
                context.update(
                    source.parent / n
                    for n in os.listdir(source.parent)
                    if Path(n).suffix.lower() in (".smd", ".qc") and (source.parent / n).is_file()
                )
            continue
        for folder, dirs, names in os.walk(source):
            here = Path(folder)
            dirs[:] = sorted(
                d for d in dirs if not d.startswith(".") and (here / d).resolve() != out_resolved
            )
            earlier = [d for d in dirs if _earlier_out(here / d)]
            if earlier:
                dirs[:] = [d for d in dirs if d not in earlier]
                if skipped is not None:
                    skipped += [
                        f"{here / d}: an earlier batch's output (its manifest is there); its files are left out"
                        for d in earlier
                    ]
            lods = _lod_set_files(here, names) if "lods.json" in names else set()
            if lods and skipped is not None:
                skipped.append(f"{here}: a LOD set (lods.json); its {len(lods)} files are left out")
            files.update(here / n for n in names if Path(n).suffix.lower() in extensions and n not in lods)
    context -= files
    ordered = sorted(files | context)
    return (
        [f for f in ordered if f.suffix.lower() != ".qc"],
        [f for f in ordered if f.suffix.lower() == ".qc"],
        context,
    )


def _bones_match(animation: list[str], reference: list[str]) -> bool:
    """Whether an animation attaches to a reference: every bone of it is one of the reference's
    (case-insensitively, as studiomdl and `attach_animation` match them)."""
    ref = {b.lower() for b in reference}
    return bool(animation) and all(b.lower() in ref for b in animation)


def plan_batch(
    sources: Iterable[str | os.PathLike[str]], out: str | os.PathLike[str], settings: Settings
) -> Plan:
    """Find the models below `sources` and what each is to write into `out` (see the module docstring)."""
    srcs = [Path(os.path.abspath(s)) for s in sources]
    if not srcs:
        raise BatchUsageError("give at least one source folder or file")
    for s in srcs:
        if not s.exists():
            raise BatchUsageError(f"{s}: no such file or folder")
    out_path = Path(os.path.abspath(out))
    if out_path.exists() and not out_path.is_dir():
        raise BatchUsageError(f"{out}: not a folder")
    for s in srcs:
        if s.is_dir() and (out_path == s or s.is_relative_to(out_path)):
            raise BatchUsageError(f"{out}: the output folder must not be a source folder nor hold one")
    root = _common_root(srcs)
    plan = Plan(srcs, root, out_path, settings, [])
    facts_cache = _FactsCache(out_path / STATE_FOLDER / FACTS_FILE)
    candidates, qcs, context = _walk(srcs, out_path, plan.notes)

    references: list[Path] = []
    animations: dict[Path, list[str]] = {}
    bones: dict[Path, list[str]] = {}
    models: list[tuple[Path, str]] = []
    for path in candidates:
        kind = MODEL_EXTENSIONS[path.suffix.lower()]
        if kind != "smd":
            if path not in context:
                models.append((path, kind))
            continue
        try:
            facts = facts_cache.facts(path)
        except OSError as e:
            facts = _SmdFacts("unknown", [])
            plan.notes.append(f"{path}: cannot read: {e.strerror or e}")
        if facts.kind == "animation":
            animations[path] = facts.bones
        elif path not in context:
            references.append(path)
            bones[path] = facts.bones
            models.append((path, kind))
    plan.facts = facts_cache

    by_qc: dict[Path, list[AnimationRef]] = {}
    for qc_path in qcs:
        qc = parse_qc(qc_path)
        plan.notes += qc.missing
        for body in qc.bodies:
            refs = by_qc.setdefault(body, [])
            for seq, fps in qc.sequences:
                if all(r.path != seq for r in refs):
                    refs.append(AnimationRef(seq, fps, relative(qc_path, root)))
    beside: dict[Path, list[Path]] = {}  # the animations of each folder, in the walk's order
    for a in animations:
        beside.setdefault(a.parent, []).append(a)
    used: set[Path] = set()
    for path, kind in models:
        anims: list[AnimationRef] = []
        if kind == "smd":
            if path in by_qc:
                anims = by_qc[path]
            else:
                anims = [
                    AnimationRef(a)
                    for a in beside.get(path.parent, [])
                    if _bones_match(animations[a], bones[path])
                ]
        used.update(a.path for a in anims)
        plan.models.append(ModelPlan(relative(path, root), path, kind, anims, []))
    plan.unattached = [a for a in animations if a not in used and a not in context]
    _plan_outputs(plan)
    return plan


def _plan_outputs(plan: Plan) -> None:
    """`<stem>_lod<i>.<ext>` in the model's folder below OUT; models of one folder with one stem (an
    .obj and an .smd) get their input's extension in the name too, so that no two write one file. A
    LOD set's files are named as ``meshreducer lod`` names them (`lod.set_files`)."""
    stems: dict[tuple[str, str], int] = {}
    for m in plan.models:
        key = (str(Path(m.id).parent), m.path.stem.lower())
        stems[key] = stems.get(key, 0) + 1
    settings = plan.settings
    for m in plan.models:
        folder = Path(m.id).parent
        stem = m.path.stem
        if stems[(str(folder), stem.lower())] > 1:
            stem = f"{stem}_{m.path.suffix.lower().lstrip('.')}"
        formats = settings.formats_for(m.kind, m.path.suffix.lower())
        if settings.lod is None:
            m.outputs = [
                OutputPlan(i, f, folder / f"{stem}_lod{i}{FORMAT_EXTENSIONS[f]}")
                for i in range(1, len(settings.levels) + 1)
                for f in formats
            ]
        else:
            m.outputs, m.qc = _set_outputs(settings, folder, m.path.with_name(stem + m.path.suffix), formats)


def _set_outputs(
    settings: Settings, folder: Path, source: Path, formats: Sequence[str]
) -> tuple[list[OutputPlan], Path | None]:
    """A LOD set's possible files in each format, by `lod.set_files` for a chain of every level the
    settings can reach, and its QC fragment's: planned for an SMD output unless GoldSrc is asked for
    (whether a model is GoldSrc is known once it is read; a GoldSrc set then writes none)."""
    from .lod import LodSet, set_files

    assert settings.lod is not None
    levels = [SimpleNamespace(level=k) for k in range(settings.lod.max_levels() + 1)]  # all set_files reads
    outputs, qc = [], None
    for f in formats:
        target = f if f != "smd" else (settings.smd_flavor or "source")
        where = set_files(LodSet(levels, target, settings.lod.pixels, settings.placement, source), folder)
        outputs += [OutputPlan(level, f, path) for level, path in where.files.items()]
        qc = qc or where.qc
    order = {f: i for i, f in enumerate(formats)}
    outputs.sort(key=lambda o: (o.level, order[o.format]))
    return outputs, qc
