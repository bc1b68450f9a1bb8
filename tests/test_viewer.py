"""The desktop viewer, driven as a user would: open, animate, reduce in the background, save, and fail politely.

The window runs on a private Xvfb server with Qt's xcb platform (GLX on Mesa llvmpipe) when Xvfb and
Qt's xcb libraries are present, else on Qt's offscreen platform, where only the pixel checks cannot run:
they skip with the reason, or fail when the CI variable is set.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import meshreducer

pytest.importorskip("pytestqt")

from meshreducer.app.display import start_xvfb, xcb_usable

GOBLIN_TRIANGLES = 2363  # ../shared/corpus/README.md
GOBLIN_CORNERS = 1679
GOBLIN_FRAMES = 800


@pytest.fixture(scope="session", autouse=True)
def _qt_platform(tmp_path_factory):
    """Choose the Qt platform before pytest-qt's QApplication exists (autouse, session: instantiated first)."""
    if not os.environ.get("DISPLAY") and shutil.which("Xvfb"):
        # the server ends with this process, after pytest-qt's QApplication (which lives until exit)
        _, os.environ["DISPLAY"] = start_xvfb()
    if "QT_QPA_PLATFORM" not in os.environ:
        os.environ["QT_QPA_PLATFORM"] = "xcb" if xcb_usable() else "offscreen"
    from PySide6.QtCore import QSettings

    from meshreducer.app.gl_view import configure_default_format

    configure_default_format()
    # recent files of the tests must not reach the user's settings
    QSettings.setPath(
        QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(tmp_path_factory.mktemp("qs"))
    )


@pytest.fixture
def window(qtbot, tmp_path, messages):
    """A factory of shown main windows; their message boxes never block (see `messages`)."""
    from PySide6.QtCore import QSettings

    from meshreducer.app.main_window import MainWindow

    def make(simplifier=None):
        w = MainWindow(
            settings=QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat),
            simplifier=simplifier,
        )
        qtbot.addWidget(w)
        w.resize(900, 600)
        w.show()
        qtbot.waitExposed(w)
        made.append(w)
        return w

    made = []
    yield make
    for w in made:
        w.state.shutdown()


@pytest.fixture
def messages(monkeypatch):
    """Every message box the window shows, instead of showing it."""
    from PySide6.QtWidgets import QMessageBox

    shown: list[tuple[str, str]] = []
    monkeypatch.setattr(
        QMessageBox, "critical", staticmethod(lambda parent, title, text, *a: shown.append((title, text)))
    )
    monkeypatch.setattr(
        QMessageBox, "about", staticmethod(lambda parent, title, text: shown.append((title, text)))
    )
    return shown


def require_gl(w, qtbot):
    """The GL view got its context; else skip with the reason (fail under CI)."""
    with contextlib.suppress(Exception):
        qtbot.waitUntil(lambda: w.view.gl_ready or w.view.gl_error is not None, timeout=5000)
    if not w.view.gl_ready:
        reason = w.view.gl_error or (
            f"no OpenGL context for QOpenGLWidget on Qt platform {os.environ['QT_QPA_PLATFORM']!r} "
            "(install xvfb and Mesa's GLX so that the tests can start a private X server)"
        )
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)


def drawn_mask(w) -> np.ndarray:
    """(H, W) True where the view differs from the background."""
    from PySide6.QtGui import QImage

    from meshreducer.app.gl_view import BACKGROUND

    image = w.view.grabFramebuffer().convertToFormat(QImage.Format.Format_RGB888)
    a = np.frombuffer(image.constBits(), np.uint8).reshape(image.height(), image.bytesPerLine())
    rgb = a[:, : image.width() * 3].reshape(image.height(), image.width(), 3).astype(int)
    background = np.round(np.array(BACKGROUND) * 255).astype(int)
    return np.abs(rgb - background).sum(axis=2) > 12


def tiny_animated_model():
    """Two bones, two triangles, a 20-frame bend: enough for the clock and the worker."""
    from meshreducer.model import Animation, Mesh, Model, Skeleton

    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    mesh = Mesh(
        positions,
        np.tile([0.0, 0.0, 1.0], (4, 1)),
        positions[:, :2],
        np.array([[0, 1, 2], [1, 3, 2]]),
        np.zeros(2, np.int32),
        np.array([[0], [0], [1], [1]]),
        np.ones((4, 1)),
    )
    skeleton = Skeleton(
        ["root", "tip"], np.array([-1, 0]), np.array([[0, 0, 0], [0, 1, 0]]), np.zeros((2, 3))
    )
    rotations = np.zeros((20, 2, 3))
    rotations[:, 1, 2] = np.linspace(0, 1, 20)
    anim = Animation(
        "bend", ["root", "tip"], np.array([-1, 0]), np.tile(skeleton.translations, (20, 1, 1)), rotations
    )
    model = Model(mesh, skeleton=skeleton, format="smd-source", up_axis="z")
    model.add_animations([anim])
    return model


# ---- logic without a window --------------------------------------------------------------------------


def test_save_name_is_proposed_next_to_the_input_and_does_not_overwrite(tmp_path):
    from meshreducer.app.state import proposed_save_path

    source = tmp_path / "model.SMD"
    assert proposed_save_path(source) == tmp_path / "model_lod1.smd"
    (tmp_path / "model_lod1.smd").write_text("x")
    assert proposed_save_path(source) == tmp_path / "model_lod2.smd"
    assert proposed_save_path(source, ".obj") == tmp_path / "model_lod1.obj"


def test_save_filter_chooses_the_flavour_and_the_extension_decides_the_format():
    from meshreducer.app.main_window import SAVE_FILTERS, save_choice

    goldsrc, source, obj = (
        next(f for f, (ext, fl) in SAVE_FILTERS.items() if (ext, fl) == want)
        for want in ((".smd", "goldsrc"), (".smd", "source"), (".obj", None))
    )
    assert save_choice("/d/lod", goldsrc, "source") == (Path("/d/lod.smd"), "goldsrc")
    assert save_choice("/d/lod.SMD", source, "goldsrc") == (Path("/d/lod.SMD"), "source")
    assert save_choice("/d/lod", obj, "source") == (Path("/d/lod.obj"), None)
    assert save_choice("/d/lod.obj", goldsrc, "source") == (Path("/d/lod.obj"), None)
    assert save_choice("/d/lod.smd", obj, "goldsrc") == (Path("/d/lod.smd"), "goldsrc")


def test_clock_loops_or_stops_at_the_last_frame(qapp):
    from meshreducer.app.state import ViewerState

    state = ViewerState()
    model = tiny_animated_model()
    state._set_model(model, Path("tiny.smd"))
    assert state.playing and state.frame_count == 20
    state.set_speed(10.0)
    state.advance(2.5)  # 25 frames: one cycle of 19 frames, then 6 more
    assert state.frame == pytest.approx(6.0)
    assert state.time == pytest.approx(6.0 / 30.0)  # the library's clock uses the animation's own fps
    state.set_loop(False)
    state.advance(10.0)
    assert state.frame == 19.0 and not state.playing
    state.set_playing(True)  # playing a finished clip starts it again
    assert state.frame == 0.0 and state.playing
    assert not np.allclose(state.bone_matrices(model), meshreducer.pose_model(model, 0, 0.5))
    state.set_frame(15)
    assert np.allclose(state.bone_matrices(model), meshreducer.pose_model(model, 0, 0.5))


# ---- the window --------------------------------------------------------------------------------------


@pytest.mark.corpus
def test_goblin_open_animate_reduce_save_reload(window, qtbot, corpus, tmp_path, monkeypatch, messages):
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QFileDialog

    import meshreducer

    goblin = corpus / "source-goblin"
    w = window()
    state, panel = w.state, w.reduce_panel

    monkeypatch.setattr(w, "ask_open_path", lambda: str(goblin / "Goblin_Reference.smd"))
    assert w.open_dialog()
    assert state.original.mesh.triangle_count == GOBLIN_TRIANGLES
    assert int(w.counts_label.text().split()[0].replace(",", "")) == GOBLIN_TRIANGLES
    assert w.recent.paths()[0] == (goblin / "Goblin_Reference.smd").resolve()
    w._fill_recent_menu()
    assert any("Goblin_Reference.smd" in a.text() for a in w.recent_menu.actions())
    assert not w.animation_panel.play_button.isEnabled()  # a reference without animations

    monkeypatch.setattr(w, "ask_animation_paths", lambda: [str(goblin / "Goblin_Anim.smd")])
    assert w.add_animation_dialog()
    assert w.animation_panel.list.count() == 1 and state.frame_count == GOBLIN_FRAMES
    assert state.playing  # choosing an animation plays it, as the original did
    w.animation_panel.speed_spin.setValue(60)
    assert state.speed == 60
    qtbot.waitUntil(lambda: state.frame > 3, timeout=5000)
    qtbot.waitUntil(lambda: w.animation_panel.timeline.value() > 3, timeout=2000)

    panel.slider.setValue(30)
    assert (
        panel.triangles_label.text() == f"Triangles: {round(0.3 * GOBLIN_TRIANGLES):,} / {GOBLIN_TRIANGLES:,}"
    )
    assert panel.vertices_label.text() == f"Vertices: ~{round(0.3 * GOBLIN_CORNERS):,} / {GOBLIN_CORNERS:,}"
    panel.slider.setValue(50)
    assert state.percent == 50 and panel.spin.value() == 50
    target = round(0.5 * GOBLIN_TRIANGLES)
    assert panel.triangles_label.text() == f"Triangles: {target:,} / {GOBLIN_TRIANGLES:,}"

    qtbot.mouseClick(panel.reduce_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not state.busy, timeout=120_000)
    assert messages == []
    result = state.result.mesh
    assert abs(result.triangle_count - target) <= 2
    assert result.vertex_count < GOBLIN_CORNERS
    assert (
        panel.vertices_label.text() == f"Vertices: {result.vertex_count:,} / {GOBLIN_CORNERS:,}"
    )  # exact now
    assert panel.triangles_label.text() == f"Triangles: {result.triangle_count:,} / {GOBLIN_TRIANGLES:,}"
    assert state.displayed() == [state.result] and panel.progress.value() == 100
    frame = state.frame
    qtbot.waitUntil(lambda: state.frame != frame, timeout=2000)  # the result keeps animating
    panel.compare_buttons["both"].click()
    assert state.displayed() == [state.original, state.result]
    panel.compare_buttons["original"].click()
    assert state.displayed() == [state.original]
    panel.compare_buttons["result"].click()

    proposals = []

    def fake_save(parent, caption, proposed, filters, selected):
        proposals.append((proposed, filters.split(";;"), selected))
        return str(tmp_path / "goblin_low"), next(f for f in filters.split(";;") if "GoldSrc" in f)

    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(fake_save))
    assert w.save_dialog()
    assert proposals[0][0] == str(goblin / "Goblin_Reference_lod1.smd")
    assert "Source" in proposals[0][2]  # the input's flavour is the default
    saved = tmp_path / "goblin_low.smd"
    again = meshreducer.load(saved)
    assert again.mesh.triangle_count == result.triangle_count
    assert again.mesh.influences == 1  # the GoldSrc filter wrote one bone per vertex
    assert len(again.skeleton) == len(state.original.skeleton)
    assert messages == []

    broken = tmp_path / "broken.smd"
    broken.write_bytes(bytes(range(256)) * 8)
    kept_original, kept_result = state.original, state.result
    assert not w.open_path(broken)
    assert len(messages) == 1 and "broken.smd" in messages[0][1]
    assert state.original is kept_original and state.result is kept_result
    assert state.path == goblin / "Goblin_Reference.smd"

    assert not state.add_animations([corpus / "goldsrc-dwarf" / "run.SMD"])  # the dwarf's bones
    assert len(messages) == 2 and "run.SMD" in messages[1][1]
    assert len(state.original.animations) == 1 and len(state.result.animations) == 1

    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(lambda *a: ("/no/such/dir/x.obj", "")))
    assert not w.save_dialog()
    assert len(messages) == 3 and messages[2][0] == "Cannot save file"
    assert state.result is kept_result


@pytest.mark.gl
def test_view_gets_its_context_after_headless_rendering(window, qtbot):
    # A regression: an EGL context left current by render_image made Qt's GLX context fail to bind.
    from meshreducer.render import render_image

    image = render_image(tiny_animated_model(), size=(32, 24))
    assert image.size == (32, 24)
    w = window()
    require_gl(w, qtbot)


@pytest.mark.corpus
@pytest.mark.gl
def test_view_draws_the_model_and_the_result_side_by_side(window, qtbot, corpus):
    w = window()
    require_gl(w, qtbot)
    assert not drawn_mask(w).any()
    goblin = corpus / "source-goblin"
    assert w.open_path(goblin / "Goblin_Reference.smd", [goblin / "Goblin_Anim.smd"])
    qtbot.waitUntil(lambda: drawn_mask(w).sum() > 1000, timeout=5000)
    state = w.state
    state.set_playing(False)
    state.set_frame(0)
    qtbot.wait(100)
    alone = drawn_mask(w)
    middle = slice(alone.shape[1] * 48 // 100, alone.shape[1] * 52 // 100)
    assert alone[:, middle].any()  # one model, in the middle of the view
    state.set_reduction(20)
    state.reduce()
    qtbot.waitUntil(lambda: not state.busy, timeout=120_000)
    state.set_compare("both")
    qtbot.wait(100)
    both = drawn_mask(w)
    third = both.shape[1] // 3
    assert both[:, :third].sum() > 500 and both[:, -third:].sum() > 500  # one model on each side
    assert not both[:, middle].any()  # and a gap between them
    state.set_mode("wireframe")
    qtbot.wait(100)
    assert (drawn_mask(w) != both).sum() > 500
    qtbot.waitUntil(lambda: w.view.draw_ms > 0, timeout=3000)


def test_reduction_runs_in_the_background_and_cancels(window, qtbot, messages):
    from PySide6.QtCore import Qt

    from meshreducer.errors import Cancelled

    calls = []
    started = threading.Event()

    def slow(model, *, ratio, method, progress, cancel):
        calls.append((ratio, method, threading.current_thread() is threading.main_thread()))
        progress(0.5)
        started.set()
        if cancel.wait(20):
            raise Cancelled()
        return model

    w = window(slow)
    state, panel = w.state, w.reduce_panel
    state._set_model(tiny_animated_model(), Path("tiny.smd"))
    panel.method_combo.setCurrentIndex(panel.method_combo.findData("shortest-edge"))
    panel.spin.setValue(25)
    qtbot.mouseClick(panel.reduce_button, Qt.MouseButton.LeftButton)
    assert started.wait(5)
    assert calls == [(0.25, "shortest-edge", False)]
    qtbot.waitUntil(lambda: panel.progress.value() == 50, timeout=2000)
    assert state.busy and panel.cancel_button.isEnabled() and not panel.reduce_button.isEnabled()
    frame = state.frame
    qtbot.waitUntil(lambda: state.frame != frame, timeout=2000)  # the animation plays on
    qtbot.mouseClick(panel.cancel_button, Qt.MouseButton.LeftButton)
    assert not state.busy and panel.reduce_button.isEnabled()
    qtbot.waitUntil(lambda: not state._old_workers, timeout=5000)  # the thread saw the event and ended
    assert state.result is None and messages == []


def test_failed_reduction_is_a_message_and_keeps_the_model(window, qtbot, messages):
    from meshreducer.errors import SimplifyError

    def failing(model, **options):
        raise SimplifyError("topology forbids going below 2 triangles")

    w = window(failing)
    model = tiny_animated_model()
    w.state._set_model(model, Path("tiny.smd"))
    assert w.state.reduce()
    qtbot.waitUntil(lambda: not w.state.busy, timeout=5000)
    assert messages == [("Reduction failed", "topology forbids going below 2 triangles")]
    assert w.state.original is model and w.state.result is None


@pytest.mark.corpus
def test_dropping_a_reference_then_its_animation(window, qtbot, corpus, messages):
    from PySide6.QtCore import QMimeData, QPointF, Qt, QUrl
    from PySide6.QtGui import QDropEvent

    w = window()
    goblin = corpus / "source-goblin"

    def drop(*paths):
        mime = QMimeData()
        mime.setUrls([QUrl.fromLocalFile(str(p)) for p in paths])
        event = QDropEvent(
            QPointF(50, 50),
            Qt.DropAction.CopyAction,
            mime,
            Qt.MouseButton.LeftButton,
            Qt.KeyboardModifier.NoModifier,
        )
        w.dropEvent(event)

    drop(goblin / "Goblin_Anim.smd")  # an animation alone has nothing to play on
    qtbot.waitUntil(lambda: len(messages) == 1, timeout=10_000)
    assert "no triangles" in messages[0][1] and w.state.original is None
    drop(goblin / "Goblin_Reference.smd")
    qtbot.waitUntil(lambda: w.state.original is not None, timeout=10_000)
    assert w.state.animation is None
    drop(goblin / "Goblin_Anim.smd")
    qtbot.waitUntil(lambda: w.state.animation is not None, timeout=10_000)
    assert w.state.original.mesh.triangle_count == GOBLIN_TRIANGLES  # still the reference
    assert w.state.animation.frame_count == GOBLIN_FRAMES and w.state.playing
    assert w.open_path(goblin / "Goblin_Anim.smd")  # File > Open of an animation adds it too
    assert w.animation_panel.list.count() == 2 and w.state.animation_index == 1
    drop(goblin / "Goblin_Anim.smd", goblin / "Goblin_Reference.smd")  # both at once: a fresh model
    qtbot.waitUntil(lambda: len(w.state.original.animations) == 1, timeout=10_000)
    assert w.state.original.mesh.triangle_count == GOBLIN_TRIANGLES
    assert len(messages) == 1


@pytest.mark.corpus
def test_an_smd_animation_added_to_a_glb_stands_as_its_own(window, qtbot, corpus):
    """The goblin's animation SMD (Z-up) added to Blender's goblin.glb (Y-up) plays in the glb's axes."""
    from meshreducer.anim import skin_model

    w = window()
    assert w.open_path(corpus / "gltf-goblin-blender" / "goblin.glb")
    qtbot.waitUntil(lambda: w.state.original is not None, timeout=10_000)
    assert w.state.add_animations([corpus / "source-goblin" / "Goblin_Anim.smd"])
    model = w.state.original
    assert len(model.animations) == 2
    a, _ = skin_model(model, 0, frame=240)
    b, _ = skin_model(model, 1, frame=240)
    assert np.abs(a - b).max() < 1e-5 * model.mesh.diagonal()


@pytest.mark.corpus
def test_camera_mouse_keys_wheel_and_reset(window, qtbot, corpus):
    from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
    from PySide6.QtGui import QMouseEvent, QWheelEvent
    from PySide6.QtWidgets import QApplication

    w = window()
    assert w.open_path(corpus / "source-goblin" / "Goblin_Reference.smd")
    view = w.view
    yaw, pitch, distance = view.camera.yaw, view.camera.pitch, view.camera.distance

    def mouse(kind, x, y, button, buttons, modifiers=Qt.KeyboardModifier.NoModifier):
        p = QPointF(x, y)
        QApplication.sendEvent(view, QMouseEvent(kind, p, view.mapToGlobal(p), button, buttons, modifiers))

    left, none = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton
    mouse(QEvent.Type.MouseButtonPress, 100, 100, left, left)
    mouse(QEvent.Type.MouseMove, 150, 80, none, left)
    mouse(QEvent.Type.MouseButtonRelease, 150, 80, left, none)
    assert view.camera.yaw != pytest.approx(yaw) and view.camera.pitch < pitch  # orbit
    target = view.camera.target.copy()
    right = Qt.MouseButton.RightButton
    mouse(QEvent.Type.MouseButtonPress, 100, 100, right, right)
    mouse(QEvent.Type.MouseMove, 130, 100, none, right)
    mouse(QEvent.Type.MouseButtonRelease, 130, 100, right, none)
    assert not np.allclose(view.camera.target, target)  # pan
    wheel = QWheelEvent(
        QPointF(100, 100), view.mapToGlobal(QPointF(100, 100)), QPoint(0, 0), QPoint(0, 120),
        none, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase, False,
    )  # fmt: skip
    before = view.camera.distance
    QApplication.sendEvent(view, wheel)
    assert view.camera.distance < before  # wheel forward zooms in

    w.view_panel.reset_button.click()
    assert view.camera.yaw == pytest.approx(yaw) and view.camera.distance == pytest.approx(distance)
    qtbot.keyClick(view, Qt.Key.Key_Left)  # the arrow keys walk around the model, as in the original
    assert view.camera.yaw == pytest.approx((yaw + 5.0) % 360)
    qtbot.keyClick(view, Qt.Key.Key_Up)
    assert view.camera.distance < distance
    target = view.camera.target.copy()
    qtbot.keyClick(view, Qt.Key.Key_Right, Qt.KeyboardModifier.ShiftModifier)
    assert not np.allclose(view.camera.target, target)
    qtbot.keyClick(view, Qt.Key.Key_Home)
    assert view.camera.yaw == pytest.approx(yaw) and view.camera.distance == pytest.approx(distance)

    w.view_panel.rotation_sliders[2].setValue(90)
    lo, hi = w.state.original.mesh.bbox()
    r = w.state.rotation_matrix((lo + hi) / 2)
    assert np.allclose(r[:3, :3] @ [1, 0, 0], [0, 1, 0])
    centre = np.append((lo + hi) / 2, 1.0)
    assert np.allclose(r @ centre, centre)  # turned about its own centre, so it stays in view
    w.view_panel.up_combo.setCurrentIndex(w.view_panel.up_combo.findData("y"))
    assert w.state.up_axis == "y" and view.camera.up_axis == "y"


@pytest.mark.corpus
def test_an_obj_has_no_animation_and_saves_as_obj_by_default(window, corpus, monkeypatch, messages):
    w = window()
    assert w.open_path(corpus / "obj-cottage" / "cottage.obj")
    assert w.state.up_axis == "y" and w.view.camera.up_axis == "y"
    assert not w.animation_panel.isEnabled() and not w.add_animation_action.isEnabled()
    assert not w.add_animation_dialog() and messages[0][0] == "Add animation"
    seen = []
    monkeypatch.setattr(
        w, "ask_save_path", lambda proposed, filters, selected: seen.append((proposed, selected)) or ("", "")
    )
    assert not w.save_dialog()  # the dialog was cancelled: nothing written, no message
    assert (
        seen == [(corpus / "obj-cottage" / "cottage_lod1.obj", "Wavefront OBJ (*.obj)")]
        and len(messages) == 1
    )


def test_about_names_version_and_licence(window, messages):
    import meshreducer

    w = window()
    w.about_action.trigger()
    assert meshreducer.__version__ in messages[0][1] and "MIT" in messages[0][1]


def _run_and_look(qapp, *args) -> dict:
    """`run(*args)` as the console script calls it; once its window animates, the facts a user sees,
    then the window closes (or after 20 s, nothing)."""
    from PySide6.QtCore import QEventLoop, QTimer

    from meshreducer.app import run
    from meshreducer.app.main_window import MainWindow

    seen = {}
    deadline = time.monotonic() + 20

    def look_and_close():
        windows = [w for w in qapp.topLevelWidgets() if isinstance(w, MainWindow) and w.isVisible()]
        if windows and windows[0].state.animation is not None:
            state = windows[0].state
            seen.update(
                triangles=state.original.mesh.triangle_count,
                animation=state.animation.name,
                playing=state.playing,
                path=state.path,
            )
            windows[0].close()
            qapp.quit()
        elif time.monotonic() > deadline:
            qapp.quit()
        else:
            QTimer.singleShot(50, look_and_close)

    QTimer.singleShot(50, look_and_close)
    assert run(*args) == 0
    # Qt is left quitting after run(): every later event loop (qtbot.wait, waitUntil) would return at
    # once and the next tests' timers and queued signals would never arrive. One more exec() ends with
    # its quit state cleared.
    QTimer.singleShot(0, qapp.quit)
    qapp.exec()
    loop = QEventLoop()
    QTimer.singleShot(1, loop.quit)
    assert loop.exec() == 0, "Qt still quits every event loop"
    return seen


@pytest.mark.corpus
def test_run_opens_the_file_from_the_command_line(qapp, corpus, monkeypatch, messages):
    goblin = corpus / "source-goblin"
    seen = _run_and_look(qapp, goblin / "Goblin_Reference.smd", [goblin / "Goblin_Anim.smd"])
    assert (seen["triangles"], seen["animation"]) == (GOBLIN_TRIANGLES, "Goblin_Anim") and messages == []


def test_run_with_no_file_opens_the_sample_walking(qapp, monkeypatch, messages, tmp_path):
    from meshreducer import sample

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))  # where Qt's AppDataLocation lies on Linux
    seen = _run_and_look(qapp)
    assert messages == []
    assert seen["triangles"] == sample.load().mesh.triangle_count
    assert seen["animation"] == "creature_walk" and seen["playing"]
    assert seen["path"].is_relative_to(tmp_path) and seen["path"].name == "creature.smd"


def test_the_file_menu_opens_the_sample(window, monkeypatch, messages, tmp_path):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    w = window()
    w.open_sample_action.trigger()
    assert messages == []
    assert w.state.original.skeleton is not None and w.state.animation.name == "creature_walk"
    assert w.state.proposed_save_path(".smd").parent == w.state.path.parent  # saved beside the sample
