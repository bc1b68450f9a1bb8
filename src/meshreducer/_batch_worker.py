"""A batch's worker side: one model made from a `Task` (pickled to a pool worker or a Dask worker), never
raising for a bad file (its record says what went wrong).

A worker reads the model and its animations, makes its LOD set (`meshreducer.lod.lod_chain`, as
``meshreducer lod`` makes it) or its plain reductions (`simplify_with_info` per level, as ``meshreducer
reduce``), writes each output atomically (`meshreducer.io.save`), the QC fragment of a Source set,
copies the textures beside them, and returns the record the manifest gets. Outputs go to
``OUT/<folder of the model below the sources' common folder>/<stem>_lod<i>.<ext>``.

Test hooks (environment variables read by workers; for the test suite only):
``MESHREDUCER_BATCH_TEST_CRASH=<file name>`` makes the worker that takes that model call os.abort();
``MESHREDUCER_BATCH_TEST_DELAY=<seconds>`` makes a worker sleep that long after each output it writes.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import time
import traceback
from dataclasses import dataclass
from glob import escape as glob_escape
from pathlib import Path
from typing import Any

from . import __version__
from ._atomic import atomic_write
from ._batch_cache import ANIMATION, cache_key, input_entry, sha256_file, thumbnail_path
from ._batch_settings import CRASH_HOOK, DELAY_HOOK, Settings, relative

log = logging.getLogger("meshreducer.batch")


@dataclass
class Task:
    """One model for a worker (pickled to it): everything it needs, no open files."""

    kind: str  # "make" or "thumbnail"
    model_id: str
    path: str
    root: str
    out: str
    animations: list[tuple[str, float | None]]
    outputs: list[tuple[int, str, str]]  # (level, format, path below OUT)
    settings: Settings
    previous: dict | None = None
    thumbnail: bool = False
    qc: str | None = None  # where a Source LOD set's QC fragment goes (below OUT)


class _Capture(logging.Handler):
    """The warnings the library logs while a worker makes one model, for its record."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        with contextlib.suppress(Exception):
            self.lines.append(record.getMessage())


@contextlib.contextmanager
def _capturing() -> Any:
    capture = _Capture()
    package = logging.getLogger("meshreducer")
    package.addHandler(capture)
    propagate = package.propagate
    package.propagate = False  # in a worker, nothing of a model reaches stderr but through its record
    try:
        yield capture
    finally:
        package.removeHandler(capture)
        package.propagate = propagate


def prepare() -> None:
    """What every task needs, imported before a worker is handed its first (0.7 s on 2 cores): a pool
    started early does it while the batch process reads the folders."""
    from . import io, lod, metrics, simplify  # noqa: F401


def run_task(task: Task) -> dict:
    """Make one model's LODs (or only its thumbnail); never raises for a bad file: the record says."""
    started = time.perf_counter()
    record: dict = {"model": task.model_id, "version": __version__, "settings": task.settings.to_json()}
    with _capturing() as capture:
        try:
            if task.kind == "thumbnail":
                record = dict(task.previous or {})
                record["status"] = "thumbnail"
                try:
                    _draw_from_outputs(task)
                except Exception as e:  # the model is unchanged; only its picture is missing
                    log.warning("%s: no thumbnail: %s", task.path, e)
            else:
                _make(task, record)
                record["status"] = "ok"
                record["error"] = None
        except Exception as e:  # a model's failure is its record, whatever it was
            record["status"] = "failed"
            record["error"] = _failure_line(task, e)
            if not _is_users_file_error(e):
                record["traceback"] = traceback.format_exc()
    record["warnings"] = capture.lines
    record["seconds"] = round(time.perf_counter() - started, 4)
    record["finished_ns"] = time.time_ns()
    return record


def _is_users_file_error(e: BaseException) -> bool:
    from .errors import MeshFormatError, SimplifyError

    return isinstance(e, MeshFormatError | SimplifyError | OSError)


def _failure_line(task: Task, e: BaseException) -> str:
    """What went wrong, naming the model's file first (the readers' messages name the file they read:
    an animation's, or a line of the model)."""
    if isinstance(e, OSError) and not _has_message_from_reader(e):
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        text = f"{where}{e.strerror or e}"
    elif _is_users_file_error(e):
        text = str(e)
    else:
        text = f"internal error ({type(e).__name__}: {e}); please report it"
    return text if text.startswith(task.path) else f"{task.path}: {text}"


def _has_message_from_reader(e: BaseException) -> bool:
    from .errors import MeshFormatError

    return isinstance(e, MeshFormatError)


def _test_hooks(task: Task) -> None:
    crash = os.environ.get(CRASH_HOOK)
    if crash and Path(task.path).name == crash:
        os.abort()


def _delay_hook() -> None:
    delay = os.environ.get(DELAY_HOOK)
    if delay:
        time.sleep(float(delay))


def _load(task: Task):
    from .errors import MeshFormatError
    from .io import load

    model = load(task.path, animations=[a for a, _ in task.animations])
    # the attached files' animations follow the model's own (a glTF's), which keep their rates
    attached = model.animations[len(model.animations) - len(task.animations) :]
    for animation, (_, fps) in zip(attached, task.animations, strict=True):
        if fps is not None and fps > 0:
            animation.fps = float(fps)
    if model.mesh.triangle_count == 0:
        raise MeshFormatError("has no triangles (an animation file of no model?)", task.path)
    return model


def _dependencies(task: Task, model) -> tuple[list[tuple[str, Path]], set[Path]]:
    """(the files besides model and animations that reading the model used: material libraries,
    textures, glTF buffers and images; folders where a file it names was not found)."""
    from .io.textures import find_file

    path = Path(task.path)
    deps: list[tuple[str, Path]] = []
    missing: set[Path] = set()
    if path.suffix.lower() == ".obj":
        for name in _mtllib_names(path):
            found = find_file(name, [path.parent])
            if found is None and len(name.split()) > 1:
                for part in name.split():
                    found_part = find_file(part, [path.parent])
                    if found_part is None:
                        missing.add(path.parent)
                    else:
                        deps.append(("material library", found_part))
                continue
            if found is None:
                missing.add(path.parent)
            else:
                deps.append(("material library", found))
    elif path.suffix.lower() == ".gltf":
        for uri in _gltf_uris(path):
            file = path.parent / uri
            if file.is_file():
                deps.append(("buffer", file))
            else:
                missing.add(path.parent)
    for material in model.materials:
        if material.texture is not None and Path(material.texture).is_file():
            deps.append(("texture", Path(material.texture)))
        elif material.texture_name and getattr(material, "image", None) is None:
            missing.add(path.parent)
        for extra in material.extra_textures.values():
            if Path(extra).is_file():
                deps.append(("texture", Path(extra)))
    seen: set[tuple[str, Path]] = set()
    unique = []
    for role, p in deps:
        p = Path(os.path.abspath(p))
        if (role, p) not in seen:
            seen.add((role, p))
            unique.append((role, p))
    return unique, missing


def _mtllib_names(path: Path) -> list[str]:
    data = path.read_bytes()
    names = []
    for m in re.finditer(rb"^[ \t]*mtllib[ \t]+([^\r\n]+)", data, re.MULTILINE):
        names.append(m.group(1).decode("utf-8", errors="replace").strip())
    return names


def _gltf_uris(path: Path) -> list[str]:
    from urllib.parse import unquote

    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    uris = []
    for kind in ("buffers", "images"):
        for item in document.get(kind, []) if isinstance(document, dict) else []:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                uris.append(unquote(uri))
    return uris


def _make(task: Task, record: dict) -> None:
    from .lod import placement_for

    _test_hooks(task)
    root, out = Path(task.root), Path(task.out)
    path = Path(task.path)
    inputs = [input_entry("model", path, root)]
    inputs += [input_entry("animation", Path(a), root, fps=fps) for a, fps in task.animations]
    model = _load(task)
    deps, missing = _dependencies(task, model)
    inputs += [input_entry(role, p, root) for role, p in deps]
    record["inputs"] = inputs
    record["watch"] = {relative(f, root): os.stat(f).st_mtime_ns for f in sorted(missing)}
    record["key"] = cache_key(record["settings"], inputs)
    record["triangles"] = model.mesh.triangle_count
    record["vertices"] = model.mesh.vertex_count
    record["animations"] = [a.name for a in model.animations]

    settings = task.settings
    targets = {fmt: _target(fmt, settings, model) for _, fmt, _ in task.outputs}
    options: dict = {}
    poses: Any = None
    if settings.method == "quadric":
        from .simplify.poses import resolve_poses

        placement = settings.placement
        if placement == "auto":  # one chain for every format: vertex placement if one of them needs it
            needs_vertex = any(placement_for(t) == "vertex" for t in targets.values())
            placement = "vertex" if needs_vertex else "optimal"
        options["placement"] = record["placement"] = placement
        # the poses simplify weighs ("auto"), picked once for all the levels rather than once each
        poses = (resolve_poses(model, "auto") or None) if settings.poses == "auto" else None
    if settings.lod is None:
        lods, record["levels"] = _reductions(model, settings, poses, options)
        chain = None
    else:
        chain = _chain(model, settings, poses, options)
        lods = {lod.level: lod.model for lod in chain[1:]}
        record["levels"] = [_chain_figures(lod) for lod in chain[1:]]
        record["measured"] = "posed" if _animated(model) else "bind pose"
    lods[0] = model  # LOD0, which a set in another format holds too

    previous_textures = {t["path"] for t in (task.previous or {}).get("textures", [])}
    outputs, textures = [], {}
    written: dict[tuple[str, int], Path] = {}
    for level, fmt, name in task.outputs:
        if level not in lods:  # a level the chain did not reach
            continue
        target_path = out / name
        target_path.parent.mkdir(parents=True, exist_ok=True)
        lod = lods[level]
        if fmt in ("smd", "obj"):
            for t in _publish_textures(lod, target_path.parent, out, previous_textures):
                textures[t] = {"path": relative(t, out), "sha256": sha256_file(t)}
        _remove_temporaries(target_path)
        _save(lod, target_path, fmt, settings, model)
        written[(fmt, level)] = target_path
        beside = {"obj": ".mtl", "gltf": ".bin"}.get(fmt)  # the file each of these writes beside it
        files = [target_path] + ([target_path.with_suffix(beside)] if beside else [])
        outputs.append(_output(out, name, level, fmt, files))
        _delay_hook()
    animations = _animation_outputs(model, out, [p for (fmt, _), p in written.items() if fmt == "smd"],
                                    {o[2] for o in task.outputs}, settings)  # fmt: skip
    outputs += [o for _, o in animations]
    if chain is not None and task.qc is not None and targets.get("smd") == "source" and len(chain) > 1:
        qc = out / task.qc
        _remove_temporaries(qc)
        smds = {level: p for (fmt, level), p in written.items() if fmt == "smd"}
        _write_qc(chain, smds, path, qc, [(a, out / o["path"]) for a, o in animations])
        outputs.append(_output(out, task.qc, None, "qc", [qc]))
    record["outputs"] = outputs
    record["textures"] = sorted(textures.values(), key=lambda t: t["path"])
    _remove_stale(task, out, outputs)
    if task.thumbnail:
        _draw(model, [lods[k] for k in sorted(lods) if k > 0], out / thumbnail_path(record))


def _animation_outputs(
    model, out: Path, smds: list[Path], planned: set[str], settings: Settings
) -> list[tuple[Any, dict]]:
    """The animations the model's own file holds (a glTF's), each written as an animation SMD beside
    its SMD LODs (STEM_<animation>.smd, `io.animation_smd_paths`, never a name the plan gives another
    output): an SMD reference holds none. Returns (animation, output) pairs."""
    from .io import animation_smd_paths, own_animations, save

    own = own_animations(model) if smds else []
    if not own:
        return []
    first = smds[0]
    reference = first.with_name(re.sub(r"_lod\d+$", "", first.stem) + ".smd")
    beside = [Path(p).name for p in planned if Path(p).parent == Path(relative(first.parent, out))]
    outputs = []
    for a, path in zip(own, animation_smd_paths(reference, [a.name for a in own], beside), strict=True):
        _remove_temporaries(path)
        save(model, path, flavor=_flavor(settings, model), animation=a)
        outputs.append((a, _output(out, relative(path, out), None, ANIMATION, [path])))
    return outputs


def _output(out: Path, name: str, level: int | None, fmt: str, files: list[Path]) -> dict:
    return {
        "path": Path(name).as_posix(),
        "level": level,
        "format": fmt,
        "files": [
            {"path": relative(f, out), "sha256": sha256_file(f), "size": f.stat().st_size}
            for f in files
            if f.is_file()
        ],
    }


def _animated(model) -> bool:
    # what lod_chain measures posed (else in the bind pose)
    return bool(model.animations) and model.skeleton is not None and model.mesh.bone_ids is not None


def _target(fmt: str, settings: Settings, model) -> str:
    """A format's kind of LOD set as `meshreducer.lod.TARGETS` names them (an SMD's by its flavour)."""
    return _flavor(settings, model) if fmt == "smd" else fmt


def _reductions(model, settings: Settings, poses, options: dict) -> tuple[dict, list[dict]]:
    """Plain reductions: each level made from the model as ``meshreducer reduce`` makes it."""
    from .simplify.api import seam_facts, simplify_with_info

    if settings.method == "quadric":
        options = {**options, "poses": poses}
    lods, levels = {}, []
    for i, level in enumerate(settings.levels, 1):
        target = {"ratio": level.ratio} if level.ratio is not None else {}
        if level.triangles is not None:  # more than the model has: the model as it is
            target = {"triangles": min(level.triangles, model.mesh.triangle_count)}
        lod, info = simplify_with_info(model, method=settings.method, seed=settings.seed, **target, **options)
        figures = {
            "level": i,
            "target": level.to_json(),
            "triangles": lod.mesh.triangle_count,
            "vertices": lod.mesh.vertex_count,
            "error": _finite_or_none(info.get("error")),
            "reason": str(info.get("reason", "")),
            "seconds": round(float(info.get("seconds", 0.0)), 4),
            **seam_facts(info),
        }
        if settings.measure:
            from .metrics import surface_distance

            d = surface_distance(model.mesh, lod.mesh, samples=50_000, seed=settings.seed)
            figures["hausdorff"] = _finite_or_none(d["hausdorff_rel"])
            figures["rms"] = _finite_or_none(d["rms_rel"])
        lods[i] = lod
        levels.append(figures)
    return lods, levels


def _chain(model, settings: Settings, poses, options: dict) -> list:
    """The LOD set ``meshreducer lod`` makes with these options (`lod_chain`); the poses, picked once,
    are those its "auto" picks at each level."""
    from .lod import lod_chain

    assert settings.lod is not None
    if settings.method != "quadric":
        poses = "auto" if settings.poses == "auto" else None
    return lod_chain(model, **settings.lod.chain_options(), poses=poses, method=settings.method,
                     seed=settings.seed, **options)  # fmt: skip


def _chain_figures(lod) -> dict:
    """A LOD's figures as `lods.json` has them (`Lod.facts`), and why its reduction stopped."""
    figures = {k: _finite_or_none(v) if isinstance(v, float) else v for k, v in lod.facts().items()}
    figures["error"] = _finite_or_none(lod.info.get("error"))  # the method's own estimate
    figures["reason"] = str(lod.info.get("reason", ""))
    return figures


def _write_qc(chain: list, files: dict[int, Path], source: Path, path: Path, animations=()) -> None:
    """The set's QC fragment, as `lod.write_set` writes it: `$lod` blocks replacing the reference (LOD0's
    file when the set holds one, else the model's), `$shadowlod` with the coarsest level, and a
    `$sequence` per (animation, animation SMD) written with the set."""
    from .lod import chain_qc

    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(chain_qc(chain, files, files[0].name if 0 in files else source.name, animations))


def _finite_or_none(x) -> float | None:
    import math

    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _flavor(settings: Settings, model) -> str:
    return settings.smd_flavor or ("goldsrc" if model.format == "smd-goldsrc" else "source")


def _save(model, path: Path, fmt: str, settings: Settings, source) -> None:
    from .io import save

    options: dict = {}
    if fmt == "smd":
        options["flavor"] = _flavor(settings, source)
    elif fmt == "obj":
        options["copy_textures"] = True  # OUT is one tree that holds everything its models name
    save(model, path, **options)


def _used_textures(model) -> list[tuple[str, Path | bytes]]:
    """(file name in the output folder, texture file or embedded image bytes) of the materials that
    triangles use, as the writers put them beside an SMD or OBJ."""
    import numpy as np

    ids = model.mesh.material_ids
    used = np.bincount(ids[ids >= 0], minlength=len(model.materials)) > 0
    textures: list[tuple[str, Path | bytes]] = []
    for material, in_use in zip(model.materials, used[: len(model.materials)], strict=True):
        if not in_use:
            continue
        if material.texture is not None and Path(material.texture).is_file():
            textures.append((Path(material.texture).name, Path(material.texture)))
        elif material.image is not None:
            textures.append((material.texture_name or f"{material.name}.png", material.image))
        textures += [(Path(p).name, Path(p)) for p in material.extra_textures.values() if Path(p).is_file()]
    return textures


def _content(source: Path | bytes) -> bytes:
    return source if isinstance(source, bytes) else source.read_bytes()


def _publish_textures(model, folder: Path, out: Path, replaceable: set[str]) -> list[Path]:
    """Put the textures the model's triangles use into `folder` ahead of the writer, which then finds
    them there. The writers never replace a file of another content (they make ``stem_1.ext``); here a
    texture this model put there on an earlier run (`replaceable`, paths below OUT) is replaced by the
    new content, so that a changed texture gives the output a clean run gives. Returns the paths."""
    from .io.textures import copy_texture, save_texture_bytes

    placed = []
    for name, source in _used_textures(model):
        try:
            names = {n.lower(): n for n in os.listdir(folder)}
        except OSError:
            names = {}
        existing = names.get(name.lower())
        if existing is not None and relative(folder / existing, out) in replaceable:
            target = folder / existing
            data = _content(source)
            if target.read_bytes() != data:
                with atomic_write(target, "wb") as f:
                    f.write(data)
        # the writer's rule, which finds the file that holds it (or copies it)
        if isinstance(source, bytes):
            placed.append(save_texture_bytes(source, name, folder))
        else:
            placed.append(copy_texture(source, folder))
    return placed


def _remove_temporaries(target: Path) -> None:
    """Remove the temporary files `atomic_write` left beside `target` (and the file its writer puts
    beside it) when a run was killed while writing them: hidden, never a half-written output, but
    litter."""
    for path in (target, target.with_suffix(".mtl"), target.with_suffix(".bin")):
        for tmp in path.parent.glob(f".{glob_escape(path.name[:200])}.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()


def _remove_stale(task: Task, out: Path, outputs: list[dict]) -> None:
    """Remove the model files an earlier run made for this model that this run did not make again
    (levels or formats no longer asked for). Textures stay: other models may name them."""
    if not task.previous:
        return
    now = {f["path"] for o in outputs for f in o["files"]}
    for o in task.previous.get("outputs", []):
        for f in o.get("files", []):
            if f["path"] not in now:
                with contextlib.suppress(OSError):
                    (out / f["path"]).unlink()
    old = task.previous.get("key")
    if old:
        with contextlib.suppress(OSError):
            (out / thumbnail_path(task.previous)).unlink()


THUMB_SIZE = (160, 120)


def _draw(model, lods: list, path: Path) -> None:
    """The LOD strip (LOD0..n side by side, one pose: the middle of the first animation) as a PNG;
    a warning instead when there is no OpenGL."""
    from .render.headless import GLUnavailableError, render_strip

    models = [model, *lods]
    labels = [f"LOD{i}: {m.mesh.triangle_count:,}" for i, m in enumerate(models)]
    animation = model.animations[0] if model.animations else None
    if animation is not None and not all(any(a.name == animation.name for a in m.animations) for m in lods):
        animation = None  # a LOD without the skeleton (an OBJ of a character): all in the reference pose
    frame = None if animation is None else animation.duration * animation.fps / 2.0  # the middle
    try:
        image = render_strip(
            models, labels, size=THUMB_SIZE, modes=("textured",),
            animation=None if animation is None else animation.name, frame=frame, zoom=0.75,
        )  # fmt: skip
    except GLUnavailableError as e:
        log.warning("no thumbnail: %s", e)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as f:
        image.save(f, format="PNG")


def _draw_from_outputs(task: Task) -> None:
    """The thumbnail of an unchanged model: its input and its LODs as written (first format)."""
    from .io import load

    record = task.previous or {}
    model = _load(task)
    first = {}
    for o in record.get("outputs", []):
        if o.get("level"):  # not LOD0 (drawn from the model) nor the QC fragment
            first.setdefault(o["level"], o)
    lods = [load(Path(task.out) / first[level]["path"]) for level in sorted(first)]
    for lod in lods:
        if model.skeleton is not None and lod.skeleton is not None:
            lod.animations = list(model.animations)
    _draw(model, lods, Path(task.out) / thumbnail_path(record))
