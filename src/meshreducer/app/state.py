"""What the viewer shows and does, without any widget: the window's panels only call this object.

It holds the loaded model, its reduced version, its LOD set, the animation clock and the view options;
it calls the library (load, load_animation, add_animations, pose, simplify, lod_chain, save) and reports
through Qt signals.
A failure never changes what is loaded: it is emitted as `error(title, message)` and the call returns
False.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from os import PathLike
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Signal

from .. import io as mio
from ..anim import euler_to_matrix, pose_model
from ..axes import attach_animations
from ..errors import MeshFormatError
from ..model import Model
from ..simplify.names import METHODS
from .lodset import (
    AUTO,
    TARGETS,
    LodSet,
    SetFiles,
    default_target,
    level_for_metric,
    placement_for,
    set_files,
    write_set,
)
from .worker import LodMaker, LodWorker, ReductionWorker, Simplifier, Worker

log = logging.getLogger(__name__)

MODEL_SUFFIXES = (".obj", ".smd", ".glb", ".gltf")
MODES = ("textured", "wireframe", "both")
COMPARE = ("result", "original", "both")  # what the view shows once a result exists
FLAVORS = ("source", "goldsrc")


def _message(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    return str(e) or type(e).__name__


def proposed_save_path(source: Path | None, suffix: str | None = None, exists=Path.exists) -> Path:
    """``model_lod1.smd`` next to the input (``_lod2`` if that exists, and so on)."""
    if source is None:
        return Path.cwd() / f"model_lod1{suffix or '.obj'}"
    suffix = suffix or source.suffix.lower() or ".obj"
    for n in range(1, 1000):
        candidate = source.with_name(f"{source.stem}_lod{n}{suffix}")
        if not exists(candidate):
            return candidate
    return source.with_name(f"{source.stem}_lod1{suffix}")


class ViewerState(QObject):
    model_changed = Signal()  # a new original model (a file was opened)
    result_changed = Signal()  # the reduced model was set or cleared
    animations_changed = Signal()  # the list of animations or the current one changed
    frame_changed = Signal()  # the animation clock moved
    playing_changed = Signal(bool)
    reduction_changed = Signal()  # percent or method changed (the counts to show)
    view_changed = Signal()  # drawing options changed: redraw
    reduce_started = Signal()
    reduce_progress = Signal(float)
    reduce_finished = Signal(str)  # "done", "cancelled" or "failed"
    error = Signal(str, str)  # title, message
    saved = Signal(str)  # path
    lods_changed = Signal()  # a LOD set was made or dropped
    lod_shown_changed = Signal()  # which LOD the view shows changed (a choice, or Auto switching)
    lod_metric_changed = Signal(float)  # the camera's Auto LOD metric
    lod_started = Signal()
    lod_progress = Signal(float)
    lod_finished = Signal(str)  # "done", "cancelled" or "failed"

    def __init__(
        self,
        simplifier: Simplifier | None = None,
        parent: QObject | None = None,
        lod_maker: LodMaker | None = None,
    ):
        super().__init__(parent)
        self._simplifier = simplifier  # None: meshreducer.simplify (tests may pass a stand-in)
        self._lod_maker = lod_maker  # None: meshreducer.lod_chain
        self.original: Model | None = None
        self.result: Model | None = None
        self.result_settings: tuple[int, str] | None = None  # (percent, method) that made `result`
        self.path: Path | None = None
        # animation clock: a frame position, so that the speed is in frames per second as the original's
        self.animation_index = -1
        self.frame = 0.0
        self.playing = False
        self.speed = 30.0
        self.loop = True
        # reduction
        self.percent = 50
        self.method = "quadric"
        self._worker: ReductionWorker | None = None
        self._old_workers: list[Worker] = []
        # LODs
        self.lod_set: LodSet | None = None
        self.lod_choice: int | str | None = None  # a level, AUTO, or None: the LODs are not shown
        self.lod_metric: float | None = None  # None until the view has a camera
        self.auto_level = 0  # the level Auto picks at the current metric
        self._lod_worker: LodWorker | None = None
        # view options
        self.mode = "textured"
        self.compare = "result"
        self.rotation = [0.0, 0.0, 0.0]  # degrees about model X, Y, Z (the original's Options tab)
        self.up_axis = "y"
        self.show_bones = False

    # ---- files -------------------------------------------------------------------------------------

    def open_file(self, path: str | PathLike[str], animations: Iterable[str | PathLike[str]] = ()) -> bool:
        """Load a model (and animation SMDs for it); on failure keep the current model.

        An animation SMD opened on its own (no triangles) is added to the loaded model, as a drop is.
        """
        p = Path(path)
        animations = list(animations)
        try:
            model = mio.load(p, animations=animations)
        except Exception as e:
            self._fail("Cannot open file", e)
            return False
        if model.mesh.triangle_count == 0 and not animations:
            return self._add_or_refuse(p)
        self._set_model(model, p)
        return True

    def _add_or_refuse(self, path: Path) -> bool:
        if self.can_animate:
            return self.add_animations([path])
        self.error.emit(
            "Cannot open file",
            f"{path}: has no triangles (an animation?). Open its reference SMD first, then add it as an animation.",
        )
        return False

    def _set_model(self, model: Model, path: Path) -> None:
        self.cancel_reduce()
        self.cancel_lods()
        self.original = model
        self.path = path
        self.result = None
        self.result_settings = None
        self.lod_set = None
        self.lod_choice = None
        self.auto_level = 0
        self.compare = "result"
        self.up_axis = model.up_axis
        self.rotation = [0.0, 0.0, 0.0]
        self.frame = 0.0
        self.animation_index = 0 if model.animations else -1
        if model.animations:
            self.speed = float(model.animations[0].fps)
        self.model_changed.emit()
        self.result_changed.emit()
        self.lods_changed.emit()
        self.lod_shown_changed.emit()
        self.animations_changed.emit()
        self.reduction_changed.emit()
        self.set_playing(bool(model.animations))

    @property
    def can_animate(self) -> bool:
        return self.original is not None and self.original.skeleton is not None

    def add_animations(self, paths: Sequence[str | PathLike[str]]) -> bool:
        """Attach animation SMDs to the loaded model; all or none (a mismatch names the file and bone)."""
        if not paths:
            return False
        if self.original is None:
            self.error.emit("No model", "Open a reference model before adding animations.")
            return False
        model = self.original
        before = list(model.animations)
        # the result and the LODs share the skeleton: they play the same animations
        others = [m for m in [self.result, *(self.lod_set.models() if self.lod_set else [])] if m is not None]
        others = [m for i, m in enumerate(others) if m is not model and all(m is not o for o in others[:i])]
        counts = [len(m.animations) for m in others]
        try:
            anims = [mio.load_animation(p) for p in paths]
            attach_animations(model, anims)  # (an SMD's keys turned into a glTF's axes)
            for m in others:
                attach_animations(m, anims)
        except Exception as e:
            model.animations[:] = before
            for m, n in zip(others, counts, strict=True):
                del m.animations[n:]
            self._fail("Cannot add animation", e)
            return False
        first_new = len(before)
        self.animations_changed.emit()
        self.select_animation(first_new)
        self.set_playing(True)
        return True

    def open_files(self, paths: Sequence[str | PathLike[str]]) -> bool:
        """Files dropped on the window: a model opens; animation SMDs are added to the model (new or loaded).

        An SMD is an animation when the library reads it as a model without triangles (or only as an
        animation): what a "reference" is stays the SMD reader's business.
        """
        reference: tuple[Path, Model] | None = None
        animations: list[Path] = []
        for raw in paths:
            p = Path(raw)
            if p.suffix.lower() not in MODEL_SUFFIXES:
                self.error.emit("Cannot open file", f"{p}: not an OBJ or SMD file")
                return False
            try:
                model = mio.load(p)
            except Exception as e:
                if p.suffix.lower() == ".smd" and self._reads_as_animation(p):
                    animations.append(p)
                    continue
                self._fail("Cannot open file", e)
                return False
            if model.mesh.triangle_count == 0:
                animations.append(p)
            elif reference is None:
                reference = (p, model)
            else:
                log.info("several models dropped; opening %s only", reference[0])
        if reference is not None:
            self._set_model(reference[1], reference[0])
        if not animations:
            return reference is not None
        if not self.can_animate:
            return self._add_or_refuse(animations[0])
        return self.add_animations(animations)

    @staticmethod
    def _reads_as_animation(path: Path) -> bool:
        try:
            mio.load_animation(path)
        except (MeshFormatError, OSError):
            return False
        return True

    def save(self, path: str | PathLike[str], flavor: str | None = None) -> bool:
        """Write the reduced model (the loaded one when nothing is reduced); format from the extension."""
        model = self.current_model
        if model is None:
            self.error.emit("Nothing to save", "Open a model first.")
            return False
        p = Path(path)
        options = {}
        if p.suffix.lower() == ".smd":
            options["flavor"] = flavor or self.default_flavor
        try:
            mio.save(model, p, **options)
        except Exception as e:
            self._fail("Cannot save file", e)
            return False
        self.saved.emit(str(p))
        return True

    @property
    def default_flavor(self) -> str:
        return "goldsrc" if self.original is not None and self.original.format == "smd-goldsrc" else "source"

    def proposed_save_path(self, suffix: str | None = None) -> Path:
        return proposed_save_path(self.path, suffix)

    def _fail(self, title: str, e: BaseException) -> None:
        if not isinstance(e, (MeshFormatError, OSError)):
            log.exception(title)
        self.error.emit(title, _message(e))

    # ---- what is shown -----------------------------------------------------------------------------

    @property
    def shown_level(self) -> int | None:
        """The LOD the view shows (Auto's pick in Auto), or None when it shows no LOD."""
        if self.lod_set is None or self.lod_choice is None:
            return None
        return self.auto_level if self.lod_choice == AUTO else int(self.lod_choice)

    @property
    def shown(self) -> Model | None:
        """What the view shows instead of the original: the chosen LOD, else the reduced result."""
        level = self.shown_level
        if level is not None:
            return self.lod_set.chain[level].model
        return self.result

    @property
    def current_model(self) -> Model | None:
        """What is shown and what Save writes: the chosen LOD or the result, else the original."""
        shown = self.shown
        return shown if shown is not None else self.original

    def displayed(self) -> list[Model]:
        """Models to draw, left to right."""
        if self.original is None:
            return []
        shown = self.shown
        if shown is None or self.compare == "original":
            return [self.original]
        if self.compare == "both":
            return [self.original, shown]
        return [shown]

    def is_lod_model(self, model: Model) -> bool:
        return self.lod_set is not None and any(model is m for m in self.lod_set.models())

    def set_compare(self, compare: str) -> None:
        if compare not in COMPARE:
            raise ValueError(f"compare must be one of {COMPARE}")
        if compare != self.compare:
            self.compare = compare
            self.view_changed.emit()

    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}")
        self.mode = mode
        self.view_changed.emit()

    def set_rotation(self, axis: int, degrees: float) -> None:
        self.rotation[axis] = float(degrees)
        self.view_changed.emit()

    def set_up_axis(self, axis: str) -> None:
        if axis not in ("y", "z"):
            raise ValueError("up axis must be 'y' or 'z'")
        self.up_axis = axis
        self.view_changed.emit()

    def set_show_bones(self, show: bool) -> None:
        self.show_bones = bool(show)
        self.view_changed.emit()

    def rotation_matrix(self, centre: np.ndarray) -> np.ndarray:
        """(4, 4) rotation Rz · Ry · Rx about `centre` (the model's bounding-box centre keeps it in view)."""
        centre = np.asarray(centre, dtype=np.float64)
        m = np.eye(4)
        m[:3, :3] = euler_to_matrix(np.radians(self.rotation))
        m[:3, 3] = centre - m[:3, :3] @ centre
        return m

    # ---- animation ---------------------------------------------------------------------------------

    @property
    def animation(self):
        if self.original is None or not (0 <= self.animation_index < len(self.original.animations)):
            return None
        return self.original.animations[self.animation_index]

    @property
    def frame_count(self) -> int:
        a = self.animation
        return 0 if a is None else a.frame_count

    @property
    def time(self) -> float:
        """Seconds into the current animation (the library's clock: frame / the animation's fps)."""
        a = self.animation
        return 0.0 if a is None else self.frame / a.fps

    def select_animation(self, index: int) -> None:
        if self.original is None or not (-1 <= index < len(self.original.animations)):
            return
        self.animation_index = index
        self.frame = 0.0
        self.animations_changed.emit()
        self.frame_changed.emit()

    def set_playing(self, playing: bool) -> None:
        playing = bool(playing) and self.animation is not None and self.frame_count > 1
        if playing and not self.loop and self.frame >= self.frame_count - 1:
            self.frame = 0.0  # play again from the start, as a media player does
        if playing != self.playing:
            self.playing = playing
            self.playing_changed.emit(playing)

    def set_speed(self, fps: float) -> None:
        self.speed = max(0.0, float(fps))

    def set_loop(self, loop: bool) -> None:
        self.loop = bool(loop)

    def set_frame(self, frame: float) -> None:
        last = max(self.frame_count - 1, 0)
        self.frame = float(min(max(frame, 0.0), last))
        self.frame_changed.emit()

    def advance(self, seconds: float) -> None:
        """Move the clock by `seconds` of wall time at the current speed (called by the window's timer)."""
        if not self.playing or self.animation is None:
            return
        last = self.frame_count - 1
        frame = self.frame + seconds * self.speed
        if frame >= last:
            if self.loop:
                frame = math.fmod(frame, last) if last > 0 else 0.0
            else:
                frame = float(last)
                self.set_playing(False)
        self.frame = frame
        self.frame_changed.emit()

    def bone_matrices(self, model: Model) -> np.ndarray | None:
        """Skinning matrices for `model` now; None draws the reference pose."""
        if model.skeleton is None or self.animation is None or not model.animations:
            return None
        return pose_model(model, self.animation_index, self.time)

    # ---- reduction ---------------------------------------------------------------------------------

    def set_reduction(self, percent: int) -> None:
        percent = int(min(max(percent, 1), 100))
        if percent != self.percent:
            self.percent = percent
            self.reduction_changed.emit()

    def set_method(self, method: str) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}")
        if method != self.method:
            self.method = method
            self.reduction_changed.emit()

    def counts(self) -> dict:
        """Triangle and vertex counts for the slider: target / total; vertices estimated until reduced.

        ``exact`` is True when the shown numbers are those of a result made with the current settings.
        """
        if self.original is None:
            return {"triangles": 0, "total_triangles": 0, "vertices": 0, "total_vertices": 0, "exact": False}
        mesh = self.original.mesh
        total_t, total_v = mesh.triangle_count, mesh.vertex_count
        if self.result is not None and self.result_settings == (self.percent, self.method):
            t, v, exact = self.result.mesh.triangle_count, self.result.mesh.vertex_count, True
        else:
            t = round(total_t * self.percent / 100)
            v = round(total_v * self.percent / 100)
            exact = False
        return {
            "triangles": t,
            "total_triangles": total_t,
            "vertices": v,
            "total_vertices": total_v,
            "exact": exact,
        }

    @property
    def busy(self) -> bool:
        """A reduction or a LOD set is being made (one job at a time: the machine's cores are shared)."""
        return self._worker is not None or self._lod_worker is not None

    @property
    def reducing(self) -> bool:
        return self._worker is not None

    @property
    def making_lods(self) -> bool:
        return self._lod_worker is not None

    def reduce(self) -> bool:
        """Start reducing the loaded model in a worker thread; the result arrives with `result_changed`."""
        if self.original is None or self.busy:
            return False
        worker = ReductionWorker(self.original, self.percent / 100.0, self.method, self._simplifier)
        settings = (self.percent, self.method)
        worker.progressed.connect(self.reduce_progress)
        worker.succeeded.connect(lambda model, w=worker: self._reduced(w, model, settings))
        worker.failed.connect(lambda message, w=worker: self._reduce_ended(w, "failed", message))
        worker.cancelled.connect(lambda w=worker: self._reduce_ended(w, "cancelled"))
        worker.finished.connect(lambda w=worker: self._forget(w))
        self._worker = worker
        self.reduce_started.emit()
        worker.start()
        return True

    def cancel_reduce(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            # a new file or a closing window must not wait for the kernel; its result is dropped
            self._old_workers.append(self._worker)
            self._worker = None
            self.reduce_finished.emit("cancelled")

    def shutdown(self, timeout_ms: int = 10_000) -> None:
        """Cancel a running reduction or LOD set and wait for its thread (before the application quits)."""
        self.cancel_reduce()
        self.cancel_lods()
        for w in list(self._old_workers):
            w.wait(timeout_ms)

    def _reduced(self, worker: ReductionWorker, model: Model, settings: tuple[int, str]) -> None:
        if worker is not self._worker:
            return
        self._worker = None
        # animations added while the worker ran belong to the result too (same skeleton)
        model.animations = list(self.original.animations)
        self.result = model
        self.result_settings = settings
        if self.compare == "original":
            self.compare = "result"
        if self.lod_choice is not None:  # a new result is what the user wants to see
            self.lod_choice = None
            self.lod_shown_changed.emit()
        self.result_changed.emit()
        self.reduction_changed.emit()
        self.reduce_finished.emit("done")

    def _reduce_ended(self, worker: ReductionWorker, how: str, message: str = "") -> None:
        if worker is not self._worker:
            return
        self._worker = None
        self.reduce_finished.emit(how)
        if how == "failed":
            self.error.emit("Reduction failed", message)

    def _forget(self, worker: Worker) -> None:
        if worker in self._old_workers:
            self._old_workers.remove(worker)
        worker.deleteLater()

    # ---- LODs --------------------------------------------------------------------------------------

    @property
    def default_lod_target(self) -> str:
        return "source" if self.original is None else default_target(self.original, self.path)

    def make_lods(
        self,
        *,
        levels: int | None = None,
        ratios: list[float] | None = None,
        max_error: float | None = None,
        pixels: float = 1.0,
        target: str | None = None,
    ) -> bool:
        """Start making the loaded model's LOD set (`meshreducer.lod_chain`) in a worker thread; it
        arrives with `lods_changed`, and the view then shows it in Auto. `max_error` is a fraction
        of the diagonal; `target` a key of `TARGETS` (it decides where collapsed vertices may go)."""
        if self.original is None:
            self.error.emit("No model", "Open a model before making LODs.")
            return False
        if self.busy:
            return False
        target = target or self.default_lod_target
        if target not in TARGETS:
            raise ValueError(f"target must be one of {tuple(TARGETS)}")
        placement = placement_for(target)
        options = {"pixels": float(pixels), "placement": placement}
        if ratios is not None:
            options["ratios"] = list(ratios)
        elif levels is not None:
            options["levels"] = int(levels)
        if max_error is not None:
            options["max_error"] = float(max_error)
        animated = self.original.skeleton is not None and bool(self.original.animations)
        made = {
            "target": target,
            "pixels": float(pixels),
            "placement": placement,
            "source": self.path,
            "animations": [a.name for a in self.original.animations] if animated else [],
        }
        worker = LodWorker(self.original, options, self._lod_maker)
        worker.progressed.connect(self.lod_progress)
        worker.succeeded.connect(lambda chain, w=worker: self._lods_made(w, chain, made))
        worker.failed.connect(lambda message, w=worker: self._lods_ended(w, "failed", message))
        worker.cancelled.connect(lambda w=worker: self._lods_ended(w, "cancelled"))
        worker.finished.connect(lambda w=worker: self._forget(w))
        self._lod_worker = worker
        self.lod_started.emit()
        worker.start()
        return True

    def cancel_lods(self) -> None:
        if self._lod_worker is not None:
            self._lod_worker.cancel()
            self._old_workers.append(self._lod_worker)
            self._lod_worker = None
            self.lod_finished.emit("cancelled")

    def _lods_made(self, worker: LodWorker, chain: list, made: dict) -> None:
        if worker is not self._lod_worker:
            return
        self._lod_worker = None
        for lod in chain[1:]:  # animations added while the worker ran belong to the LODs too
            lod.model.animations = list(self.original.animations)
        self.lod_set = LodSet(chain, **made)
        self.lod_choice = AUTO
        self.auto_level = level_for_metric(self.lod_set.thresholds, self.lod_metric or 0.0)
        if self.compare == "original":
            self.compare = "result"
        self.lods_changed.emit()
        self.lod_shown_changed.emit()
        self.view_changed.emit()
        self.lod_finished.emit("done")

    def _lods_ended(self, worker: LodWorker, how: str, message: str = "") -> None:
        if worker is not self._lod_worker:
            return
        self._lod_worker = None
        self.lod_finished.emit(how)
        if how == "failed":
            self.error.emit("Cannot make LODs", message)

    def select_lod(self, level: int | None) -> None:
        """Show LOD `level` (Auto off), or no LOD (None: the result or the original, as before)."""
        if level is not None and (self.lod_set is None or not 0 <= level < len(self.lod_set.chain)):
            return
        if level == self.lod_choice:
            return
        self.lod_choice = level
        if level is not None and self.compare == "original":
            self.compare = "result"
            self.view_changed.emit()
        self.lod_shown_changed.emit()

    def set_lod_auto(self, on: bool) -> None:
        """Auto on: the camera picks the LOD; off: the LOD Auto shows now stays."""
        if self.lod_set is None:
            return
        if on:
            self.lod_choice = AUTO
            if self.compare == "original":
                self.compare = "result"
                self.view_changed.emit()
        elif self.lod_choice == AUTO:
            self.lod_choice = self.auto_level
        else:
            return
        self.lod_shown_changed.emit()

    def set_lod_metric(self, metric: float) -> None:
        """The view's Auto LOD metric (100 / screen pixels per unit at the model's origin) changed."""
        self.lod_metric = float(metric)
        level = level_for_metric(self.lod_set.thresholds, self.lod_metric) if self.lod_set else 0
        changed = level != self.auto_level
        self.auto_level = level
        self.lod_metric_changed.emit(self.lod_metric)
        if changed and self.lod_choice == AUTO:
            self.lod_shown_changed.emit()

    def lod_files(self, folder: str | PathLike[str]) -> SetFiles | None:
        """Where Save LOD set writes in `folder` (None without a set)."""
        return None if self.lod_set is None else set_files(self.lod_set, folder)

    def save_lods(self, folder: str | PathLike[str]) -> bool:
        """Write the set into `folder` (over an earlier one: the window asks first)."""
        if self.lod_set is None:
            self.error.emit("Nothing to save", "Make LODs first.")
            return False
        try:
            write_set(self.lod_set, set_files(self.lod_set, folder))
        except Exception as e:
            self._fail("Cannot save the LOD set", e)
            return False
        self.saved.emit(str(folder))
        return True
