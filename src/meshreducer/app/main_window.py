"""The MeshReducer window: the 3D view, the side panels, menus, toolbar, status bar, drag and drop.

Every dialog is reached through one small method (`ask_open_path`, `ask_animation_paths`,
`ask_save_path`, `ask_folder`, `ask_confirm`, `show_error`) so that tests can replace it.
"""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QElapsedTimer, QSettings, QStandardPaths, Qt, QTimer
from PySide6.QtGui import QAction, QActionGroup, QKeySequence
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QScrollArea,
    QStyle,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from .. import __version__
from .gl_view import GLView
from .lod_panel import LodPanel
from .lodset import AUTO
from .panels import COMPARE_LABELS, MODE_LABELS, AnimationPanel, ReducePanel, ViewPanel
from .settings import RecentFiles, open_settings
from .state import MODEL_SUFFIXES, ViewerState
from .worker import LodMaker, Simplifier

log = logging.getLogger(__name__)

OPEN_FILTER = (
    "Models (*.obj *.smd *.glb *.gltf *.OBJ *.SMD *.GLB *.GLTF);;Wavefront OBJ (*.obj *.OBJ);;"
    "Valve SMD (*.smd *.SMD);;glTF 2.0 (*.glb *.gltf *.GLB *.GLTF);;All files (*)"
)
ANIMATION_FILTER = "Animation SMD (*.smd *.SMD);;All files (*)"
# save filter -> (extension, SMD flavour)
SAVE_FILTERS = {
    "SMD for Half-Life 2 / Source (*.smd)": (".smd", "source"),
    "SMD for Half-Life 1 / GoldSrc (*.smd)": (".smd", "goldsrc"),
    "Wavefront OBJ (*.obj)": (".obj", None),
    "glTF 2.0 binary (*.glb)": (".glb", None),
    "glTF 2.0 with .bin and images (*.gltf)": (".gltf", None),
}
FRAME_INTERVAL_MS = 16
ABOUT_HTML = """<h3>MeshReducer {version}</h3>
<p>Loads Wavefront OBJ, Valve SMD (Half-Life 1 and 2) and glTF 2.0 models, plays their skeletal animations and
makes lower-poly levels of detail that keep textures and still animate.</p>
<p>Released under the MIT licence.</p>
<p>After the 2017 MeshReducer by Zoltán Erdős (EZSZOFTVER).</p>"""


def save_choice(path: str, selected_filter: str, default_flavor: str) -> tuple[Path, str | None]:
    """The file to write and its SMD flavour from what the save dialog returned.

    A name typed without a known extension gets the filter's; the extension decides the format.
    """
    ext, flavor = SAVE_FILTERS.get(selected_filter, (".smd", None))
    p = Path(path)
    if p.suffix.lower() not in MODEL_SUFFIXES:
        p = p.with_name(p.name + ext)
    if p.suffix.lower() != ".smd":
        return p, None
    return p, flavor or default_flavor


class MainWindow(QMainWindow):
    def __init__(
        self,
        settings: QSettings | None = None,
        simplifier: Simplifier | None = None,
        lod_maker: LodMaker | None = None,
    ):
        super().__init__()
        self.state = ViewerState(simplifier=simplifier, parent=self, lod_maker=lod_maker)
        self.settings = settings if settings is not None else open_settings()
        self.recent = RecentFiles(self.settings)
        self.setWindowTitle("MeshReducer")
        self.setAcceptDrops(True)
        self.resize(1280, 800)

        self.view = GLView(self.state)
        self.setCentralWidget(self.view)
        self.animation_panel = AnimationPanel(self.state)
        self.reduce_panel = ReducePanel(self.state)
        self.view_panel = ViewPanel(self.state)
        self.lod_panel = LodPanel(self.state)
        # reducing once and making a LOD set are two ways to the same end: tabs side by side
        self.tasks = QTabWidget()
        self.tasks.setObjectName("tasks")
        for panel, name in ((self.reduce_panel, "Reduce"), (self.lod_panel, "LODs")):
            panel.setTitle("")
            panel.setFlat(True)
            self.tasks.addTab(panel, name)
        side = QWidget()
        column = QVBoxLayout(side)
        column.addWidget(self.tasks)
        column.addWidget(self.animation_panel)
        column.addWidget(self.view_panel)
        column.addStretch(1)
        scroll = QScrollArea()
        scroll.setWidget(side)
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.dock = QDockWidget("Model", self)
        self.dock.setObjectName("modelDock")
        self.dock.setWidget(scroll)
        self.dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable)
        side.setMinimumWidth(340)
        # room for the panels and a vertical scroll bar, so that nothing is cut off on a short screen
        scroll.setMinimumWidth(
            side.minimumSizeHint().width()
            + scroll.verticalScrollBar().sizeHint().width()
            + 2 * scroll.frameWidth()
        )
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)

        self._make_actions()
        self._make_menus()
        self._make_toolbar()
        self._make_status_bar()

        self.animation_panel.add_requested.connect(self.add_animation_dialog)
        self.view_panel.reset_requested.connect(self.view.reset_camera)
        self.lod_panel.save_requested.connect(self.save_lods_dialog)
        self.state.error.connect(self._on_error)
        self.state.model_changed.connect(self._model_changed)
        self.state.result_changed.connect(self._show_counts)
        self.state.view_changed.connect(self._sync_view_actions)
        self.state.playing_changed.connect(self._sync_play_action)
        self.state.reduce_started.connect(self._sync_busy)
        self.state.reduce_finished.connect(self._reduce_finished)
        self.state.lod_started.connect(self._sync_busy)
        self.state.lod_finished.connect(self._lods_finished)
        self.state.lods_changed.connect(self._sync_busy)
        self.state.lod_shown_changed.connect(self._show_counts)
        self.state.lod_shown_changed.connect(self._sync_view_actions)
        self.state.lod_metric_changed.connect(lambda _: self._show_lod())
        self.state.saved.connect(lambda p: self.statusBar().showMessage(f"Saved {p}", 5000))
        self.view.stats.connect(self._show_fps)
        self.view.gl_failed.connect(lambda msg: self.statusBar().showMessage(msg))

        self._clock = QElapsedTimer()
        self._clock.start()
        self.timer = QTimer(self)
        self.timer.setInterval(FRAME_INTERVAL_MS)
        self.timer.timeout.connect(self._tick)
        self.timer.start()
        self._model_changed()
        self._restore_layout()

    # ---- building ----------------------------------------------------------------------------------

    def _action(self, text: str, slot, shortcut=None, icon=None, tip: str | None = None) -> QAction:
        a = QAction(text, self)
        if shortcut is not None:
            a.setShortcut(QKeySequence(shortcut))
        if icon is not None:
            a.setIcon(self.style().standardIcon(icon))
        if tip:
            a.setStatusTip(tip)
        a.triggered.connect(slot)
        return a

    def _make_actions(self) -> None:
        sp = QStyle.StandardPixmap
        self.open_action = self._action(
            "&Open...",
            self.open_dialog,
            QKeySequence.StandardKey.Open,
            sp.SP_DialogOpenButton,
            "Open an OBJ or SMD model",
        )
        self.open_sample_action = self._action(
            "Open the &sample", self.open_sample, tip="The built-in sample: a textured lizard that walks"
        )
        self.add_animation_action = self._action(
            "Add &animation...",
            self.add_animation_dialog,
            "Ctrl+Shift+O",
            sp.SP_FileDialogNewFolder,
            "Add animation SMDs to the loaded reference model",
        )
        self.save_action = self._action(
            "&Save as...",
            self.save_dialog,
            QKeySequence.StandardKey.SaveAs,
            sp.SP_DialogSaveButton,
            "Save the reduced model as OBJ or SMD",
        )
        self.save_action.setShortcuts([QKeySequence("Ctrl+S"), QKeySequence(QKeySequence.StandardKey.SaveAs)])
        self.save_lods_action = self._action(
            "Save &LOD set...",
            self.save_lods_dialog,
            tip="Write the LOD set into a folder: NAME_lodK files, lods.json and for Source the QC $lod blocks",
        )
        self.make_lods_action = self._action(
            "Make &LODs",
            self.make_lods,
            "Ctrl+L",
            tip="Make the LOD set with the LODs tab's settings",
        )
        self.exit_action = self._action("E&xit", self.close, QKeySequence.StandardKey.Quit)
        self.reduce_action = self._action(
            "&Reduce", self.state.reduce, "Ctrl+R", sp.SP_MediaSeekForward, "Reduce to the chosen percentage"
        )
        self.play_action = self._action("&Play", self.state.set_playing, "Space", sp.SP_MediaPlay)
        self.play_action.setCheckable(True)
        self.reset_camera_action = self._action("Reset &camera", self.view.reset_camera, "Home")
        self.bones_action = self._action("Show &bones", self.state.set_show_bones, "B")
        self.bones_action.setCheckable(True)
        self.about_action = self._action("&About MeshReducer", self.about_dialog)

        self.mode_group = QActionGroup(self)
        self.mode_actions: dict[str, QAction] = {}
        for i, (key, label) in enumerate(MODE_LABELS.items()):
            a = self._action(label, lambda _=False, k=key: self.state.set_mode(k), f"F{i + 5}")
            a.setCheckable(True)
            self.mode_group.addAction(a)
            self.mode_actions[key] = a
        self.compare_group = QActionGroup(self)
        self.compare_actions: dict[str, QAction] = {}
        for i, (key, label) in enumerate(COMPARE_LABELS.items()):
            a = self._action(
                f"Show {label.lower()}", lambda _=False, k=key: self.state.set_compare(k), f"Ctrl+{i + 1}"
            )
            a.setCheckable(True)
            self.compare_group.addAction(a)
            self.compare_actions[key] = a

    def _make_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        file.addAction(self.open_action)
        self.recent_menu = file.addMenu("Open &recent")
        self.recent_menu.aboutToShow.connect(self._fill_recent_menu)
        file.addAction(self.open_sample_action)
        file.addAction(self.add_animation_action)
        file.addSeparator()
        file.addAction(self.save_action)
        file.addAction(self.save_lods_action)
        file.addSeparator()
        file.addAction(self.exit_action)
        model = bar.addMenu("&Model")
        model.addAction(self.reduce_action)
        model.addAction(self.make_lods_action)
        model.addAction(self.play_action)
        view = bar.addMenu("&View")
        for a in self.mode_actions.values():
            view.addAction(a)
        view.addSeparator()
        for a in self.compare_actions.values():
            view.addAction(a)
        view.addSeparator()
        view.addAction(self.bones_action)
        view.addAction(self.reset_camera_action)
        view.addAction(self.dock.toggleViewAction())
        help_menu = bar.addMenu("&Help")
        help_menu.addAction(self.about_action)

    def _make_toolbar(self) -> None:
        tb = self.addToolBar("Main")
        tb.setObjectName("mainToolbar")
        tb.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        for a in (self.open_action, self.add_animation_action, self.save_action):
            tb.addAction(a)
        tb.addSeparator()
        tb.addAction(self.play_action)
        tb.addAction(self.reduce_action)

    def _make_status_bar(self) -> None:
        bar = self.statusBar()
        self.file_label = QLabel()
        self.counts_label = QLabel()
        self.fps_label = QLabel()
        self.lod_label = QLabel()
        self.lod_label.setToolTip(
            "The LOD shown; in Auto, Source's LOD metric: 100 / (screen pixels per unit)"
        )
        bar.addWidget(self.file_label)
        bar.addPermanentWidget(self.lod_label)
        bar.addPermanentWidget(self.counts_label)
        bar.addPermanentWidget(self.fps_label)

    # ---- dialogs (small so that tests can replace them) ---------------------------------------------

    def _start_dir(self) -> str:
        if self.state.path is not None:
            return str(self.state.path.parent)
        recent = self.recent.paths()
        return str(recent[0].parent) if recent else ""

    def ask_open_path(self) -> str:
        path, _ = QFileDialog.getOpenFileName(self, "Open model", self._start_dir(), OPEN_FILTER)
        return path

    def ask_animation_paths(self) -> list[str]:
        paths, _ = QFileDialog.getOpenFileNames(self, "Add animation", self._start_dir(), ANIMATION_FILTER)
        return list(paths)

    def ask_save_path(self, proposed: Path, filters: list[str], selected: str) -> tuple[str, str]:
        return QFileDialog.getSaveFileName(self, "Save model as", str(proposed), ";;".join(filters), selected)

    def ask_folder(self, start: str) -> str:
        return QFileDialog.getExistingDirectory(self, "Save LOD set into folder", start)

    def ask_confirm(self, title: str, message: str) -> bool:
        answer = QMessageBox.question(
            self,
            title,
            message,
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No,
        )
        return answer == QMessageBox.StandardButton.Yes

    def show_error(self, title: str, message: str) -> None:
        QMessageBox.critical(self, title, message)

    def _on_error(self, title: str, message: str) -> None:
        self.show_error(title, message)  # looked up at call time, so that a replaced show_error is used

    def about_dialog(self) -> None:
        QMessageBox.about(self, "About MeshReducer", ABOUT_HTML.format(version=__version__))

    # ---- commands ----------------------------------------------------------------------------------

    def open_path(self, path: str | Path, animations=()) -> bool:
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        try:
            ok = self.state.open_file(path, animations)
        finally:
            QApplication.restoreOverrideCursor()
        if ok and self.state.path == Path(path):  # not for an animation added to the model
            self.recent.add(path)
        return ok

    def open_sample(self) -> bool:
        """The built-in sample, walking: its files are written into the application's data folder
        (kept, so that a LOD saved beside them stays where the Save dialog put it)."""
        from .. import sample

        folder = Path(QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation))
        try:
            paths = sample.write(folder / "sample")
        except OSError as e:
            self.show_error("Open sample", f"cannot write the sample into {folder}: {e.strerror or e}")
            return False
        return self.open_path(paths["reference"], [paths["animation"]])

    def open_dialog(self) -> bool:
        path = self.ask_open_path()
        return bool(path) and self.open_path(path)

    def add_animation_dialog(self) -> bool:
        if not self.state.can_animate:
            self.show_error("Add animation", "Open a reference SMD (a model with a skeleton) first.")
            return False
        paths = self.ask_animation_paths()
        return bool(paths) and self.state.add_animations(paths)

    def save_dialog(self) -> bool:
        s = self.state
        if s.current_model is None:
            self.show_error("Save", "Open a model first.")
            return False
        proposed = s.proposed_save_path()
        filters = list(SAVE_FILTERS)
        if proposed.suffix.lower() == ".obj":
            selected = "Wavefront OBJ (*.obj)"
        else:
            selected = next(f for f, (_, fl) in SAVE_FILTERS.items() if fl == s.default_flavor)
        path, chosen = self.ask_save_path(proposed, filters, selected)
        if not path:
            return False
        target, flavor = save_choice(path, chosen or selected, s.default_flavor)
        return s.save(target, flavor)

    def make_lods(self) -> bool:
        """Make the LOD set with the LODs tab's settings (and bring the tab to the front)."""
        self.tasks.setCurrentWidget(self.lod_panel)
        return self.lod_panel.make()

    def save_lods_dialog(self) -> bool:
        """Choose a folder and write the LOD set there; files of an earlier set are replaced only
        after asking."""
        s = self.state
        if s.lod_set is None:
            self.show_error("Save LOD set", "Make LODs first (the LODs tab).")
            return False
        folder = self.ask_folder(self._start_dir())
        if not folder:
            return False
        files = s.lod_files(folder)
        existing = files.existing()
        if existing:
            written = {*files.files.values(), *files.animations.values(), files.json, files.qc}
            written |= {p.with_suffix(".mtl") for p in files.files.values() if p.suffix == ".obj"}
            replaced = [p for p in existing if p in written]
            kept = [p for p in existing if p not in written]

            def listed(paths: list[Path]) -> str:
                return "\n".join(p.name for p in paths[:8]) + ("\n..." if len(paths) > 8 else "")

            message = f"{folder} already has files of a LOD set of {s.lod_set.stem}."
            if replaced:
                message += f"\n\nThese are replaced:\n{listed(replaced)}"
            if kept:
                message += f"\n\nThese are not part of the new set and stay as they are:\n{listed(kept)}"
            if not self.ask_confirm("Replace the LOD set?", message + "\n\nSave the set here?"):
                return False
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        try:
            return s.save_lods(folder)
        finally:
            QApplication.restoreOverrideCursor()

    def open_files(self, paths: list[str]) -> bool:
        QApplication.setOverrideCursor(Qt.CursorShape.WaitCursor)
        try:
            ok = self.state.open_files(paths)
        finally:
            QApplication.restoreOverrideCursor()
        if ok and self.state.path is not None:
            self.recent.add(self.state.path)
        return ok

    def _fill_recent_menu(self) -> None:
        self.recent_menu.clear()
        paths = self.recent.paths()
        for i, p in enumerate(paths, 1):
            a = self.recent_menu.addAction(f"&{i % 10} {p.name}  ({p.parent})")
            a.triggered.connect(lambda _=False, q=p: self.open_path(q))
        if not paths:
            self.recent_menu.addAction("(none)").setEnabled(False)
        else:
            self.recent_menu.addSeparator()
            self.recent_menu.addAction("Clear list", self.recent.clear)

    # ---- drag and drop -----------------------------------------------------------------------------

    @staticmethod
    def _dropped_paths(mime) -> list[str]:
        if not mime.hasUrls():
            return []
        return [u.toLocalFile() for u in mime.urls() if u.isLocalFile()]

    def dragEnterEvent(self, event) -> None:
        paths = self._dropped_paths(event.mimeData())
        if paths and all(Path(p).suffix.lower() in MODEL_SUFFIXES for p in paths):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dropEvent(self, event) -> None:
        paths = self._dropped_paths(event.mimeData())
        if paths:
            event.acceptProposedAction()
            # after the drop returns, so that the source application is not blocked by the load
            QTimer.singleShot(0, lambda: self.open_files(paths))

    # ---- keeping the widgets in step ---------------------------------------------------------------

    def _tick(self) -> None:
        seconds = self._clock.restart() / 1000.0
        if self.state.playing:
            self.state.advance(min(seconds, 0.25))  # a stalled event loop must not jump the animation

    def _model_changed(self) -> None:
        s = self.state
        if s.path is not None:
            self.setWindowTitle(f"{s.path.name} – MeshReducer")
            self.file_label.setText(str(s.path))
        loaded = s.original is not None
        self.save_action.setEnabled(loaded)
        self.add_animation_action.setEnabled(s.can_animate)
        self._sync_busy()
        self._sync_view_actions()
        self._sync_play_action(s.playing)
        self._show_counts()

    def _sync_busy(self) -> None:
        s = self.state
        self.reduce_action.setEnabled(s.original is not None and not s.busy)
        self.make_lods_action.setEnabled(s.original is not None and not s.busy)
        self.save_lods_action.setEnabled(s.lod_set is not None)

    def _lods_finished(self, how: str) -> None:
        self._sync_busy()
        if how == "done":
            n = len(self.state.lod_set.chain) - 1
            self.statusBar().showMessage(
                f"Made {n} LOD{'s' if n != 1 else ''}; Auto switches them by distance", 5000
            )
            self.tasks.setCurrentWidget(self.lod_panel)
        elif how == "cancelled":
            self.statusBar().showMessage("LOD set cancelled", 5000)

    def _reduce_finished(self, how: str) -> None:
        self._sync_busy()
        self._sync_view_actions()
        if how == "done":
            m = self.state.result.mesh
            self.statusBar().showMessage(f"Reduced to {m.triangle_count:,} triangles", 5000)
        elif how == "cancelled":
            self.statusBar().showMessage("Reduction cancelled", 5000)

    def _sync_view_actions(self) -> None:
        s = self.state
        self.mode_actions[s.mode].setChecked(True)
        for a in self.compare_actions.values():
            a.setEnabled(s.shown is not None)
        self.compare_actions[s.compare].setChecked(True)
        self.bones_action.setChecked(s.show_bones)
        self.bones_action.setEnabled(s.can_animate)

    def _sync_play_action(self, playing: bool) -> None:
        self.play_action.setEnabled(self.state.animation is not None)
        blocked = self.play_action.blockSignals(True)
        self.play_action.setChecked(playing)
        self.play_action.blockSignals(blocked)
        self.play_action.setText("&Pause" if playing else "&Play")
        icon = QStyle.StandardPixmap.SP_MediaPause if playing else QStyle.StandardPixmap.SP_MediaPlay
        self.play_action.setIcon(self.style().standardIcon(icon))

    def _show_counts(self) -> None:
        s = self.state
        m = s.current_model
        if m is None:
            self.counts_label.setText("No model: open an OBJ or SMD file (File > Open, or drop it here)")
            return
        text = f"{m.mesh.triangle_count:,} triangles, {m.mesh.vertex_count:,} vertices"
        if m is not s.original:
            text += f" (original {s.original.mesh.triangle_count:,})"
        if s.original.skeleton is not None:
            text += f", {len(s.original.skeleton)} bones"
        self.counts_label.setText(text)
        self._show_lod()

    def _show_lod(self) -> None:
        s = self.state
        level = s.shown_level
        if level is None:
            self.lod_label.setText("")
        elif s.lod_choice == AUTO:
            metric = "" if s.lod_metric is None else f", metric {s.lod_metric:.3g}"
            self.lod_label.setText(f"LOD{level} (auto{metric})")
        else:
            self.lod_label.setText(f"LOD{level}")

    def _show_fps(self, fps: float, ms: float) -> None:
        if fps > 0:
            self.fps_label.setText(f"{fps:.0f} fps, {ms:.1f} ms per draw")
        elif ms > 0:
            self.fps_label.setText(f"idle, {ms:.1f} ms per draw")

    def _restore_layout(self) -> None:
        geometry = self.settings.value("window/geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
        layout = self.settings.value("window/state")
        if layout is not None:
            self.restoreState(layout)

    def closeEvent(self, event) -> None:
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("window/state", self.saveState())
        self.settings.sync()
        self.timer.stop()
        self.state.shutdown()
        super().closeEvent(event)
