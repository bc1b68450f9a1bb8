"""The viewer's LODs tab as a user drives it: make a set in the background, look at each LOD animating or
let Auto switch them by camera distance as HLMV does, cancel, and save the set as `meshreducer lod` does.

The window runs as in test_viewer.py (its fixtures: a private Xvfb server when there is one, else Qt's
offscreen platform; message boxes recorded, never shown).
"""

from __future__ import annotations

import itertools
import json
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

import meshreducer
import test_viewer as tv
from meshreducer import sample
from meshreducer.app.lodset import (
    AUTO,
    LodSet,
    level_for_metric,
    lod_metric,
    parse_ratios,
    set_files,
)
from meshreducer.lod import lod_chain

# the fixtures of test_viewer.py (assigned, so that a test's argument does not shadow an import)
_qt_platform = tv._qt_platform
messages = tv.messages


@pytest.fixture(scope="module")
def creature():
    """The built-in sample and its chain as `meshreducer lod` makes it for Source (made once: seconds)."""
    model = sample.load()
    chain = lod_chain(model, levels=3, placement="vertex")
    assert len(chain) >= 3, "the sample should give at least two LODs"
    return model, chain


@pytest.fixture
def lod_window(qtbot, tmp_path, messages):
    """A factory of shown windows; `lod_maker` stands in for lod_chain when given."""
    from PySide6.QtCore import QSettings

    from meshreducer.app.main_window import MainWindow

    made = []

    def make(lod_maker=None, simplifier=None):
        w = MainWindow(
            settings=QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat),
            simplifier=simplifier,
            lod_maker=lod_maker,
        )
        qtbot.addWidget(w)
        w.resize(1000, 700)
        w.show()
        qtbot.waitExposed(w)
        made.append(w)
        return w

    yield make
    for w in made:
        w.state.shutdown()


def ready_made(chain, calls=None):
    """A lod_chain stand-in that returns `chain` (made for the same model object) at once."""

    def maker(model, **options):
        assert model is chain[0].model
        if calls is not None:
            calls.append(options)
        options["progress"](1.0)
        return chain

    return maker


def with_set(qtbot, w, model, chain, path: Path) -> None:
    """`model` loaded as if from `path`, and its set made through the LODs tab."""
    w.state._set_model(model, path)
    w.lod_panel.make_button.click()
    qtbot.waitUntil(lambda: w.state.lod_set is not None, timeout=10_000)


def wheel(view, clicks: int) -> None:
    """Turn the mouse wheel over the view: forward (> 0) zooms in."""
    from PySide6.QtCore import QPoint, QPointF, Qt
    from PySide6.QtGui import QWheelEvent
    from PySide6.QtWidgets import QApplication

    p = QPointF(100, 100)
    event = QWheelEvent(
        p, view.mapToGlobal(p), QPoint(0, 0), QPoint(0, 120 * clicks),
        Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase, False,
    )  # fmt: skip
    QApplication.sendEvent(view, event)


def table_rows(panel) -> list[list[str]]:
    t = panel.table
    return [[t.item(r, c).text() for c in range(t.columnCount())] for r in range(t.rowCount())]


# ---- rules without a window --------------------------------------------------------------------------


def test_metric_is_100_over_the_pixels_a_unit_spans_at_the_origin():
    from meshreducer.render import Camera

    camera = Camera.frame(
        np.array([-1.0, -2.0, 0.0]), np.array([3.0, 2.0, 5.0]), up_axis="z", yaw=40, pitch=15
    )
    width, height = 800, 600
    origin = np.array([0.3, -0.2, 0.1])
    # a small step across the view at the origin, projected with the camera's own matrices
    right = camera.view_matrix()[0, :3].astype(float)
    step = 1e-3
    mvp = camera.view_projection(width / height).astype(float)

    def pixels(p):
        clip = mvp @ np.append(p, 1.0)
        return clip[:2] / clip[3] * np.array([width, height]) / 2.0

    per_unit = np.linalg.norm(pixels(origin + step * right) - pixels(origin)) / step
    assert lod_metric(camera, height, origin) == pytest.approx(100.0 / per_unit, rel=1e-4)
    assert lod_metric(camera, 2 * height, origin) == pytest.approx(lod_metric(camera, height, origin) / 2)
    near = lod_metric(camera, height, origin)
    camera.zoom(3.0)
    assert lod_metric(camera, height, origin) > 2.0 * near  # farther: fewer pixels per unit
    assert lod_metric(camera, height, camera.eye() + 0.0) == 0.0  # at the eye: the finest LOD


def test_auto_picks_the_last_lod_whose_threshold_the_metric_reaches():
    thresholds = [0.0, 10.0, 20.0, 40.0]
    picks = [level_for_metric(thresholds, m) for m in (0.0, 9.99, 10.0, 25.0, 39.9, 40.0, 1e9)]
    assert picks == [0, 0, 1, 2, 2, 3, 3]
    assert level_for_metric([0.0, 5.0, 5.0], 5.0) == 2  # equal thresholds: the coarser one
    assert level_for_metric([0.0], 1e9) == 0


def test_ratios_are_read_as_people_type_them():
    assert parse_ratios("0.5, 0.25 0.12") == [0.5, 0.25, 0.12]
    assert parse_ratios("50%, 25%") == [0.5, 0.25]
    for bad in ("", "half", "0.5,,x"):
        with pytest.raises(ValueError):
            parse_ratios(bad)


def test_set_files_as_meshreducer_lod_names_them(creature, tmp_path):
    _, chain = creature
    n = len(chain) - 1
    smd = set_files(LodSet(chain, "source", 1.0, "vertex", tmp_path / "in" / "creature.smd"), tmp_path)
    assert sorted(smd.files) == list(range(1, n + 1))  # LOD0 is the reference itself
    assert smd.files[1] == tmp_path / "creature_lod1.smd" and smd.qc == tmp_path / "creature_lod.qc"
    assert smd.reference == str(tmp_path / "in" / "creature.smd")
    assert tmp_path / "creature_lod7.smd" in smd.possible  # an earlier, longer set is found too
    goldsrc = set_files(LodSet(chain, "goldsrc", 1.0, "optimal", tmp_path / "creature.smd"), tmp_path)
    assert goldsrc.qc is None
    # another kind than the reference's: LOD0 is written too, so that the set stands on its own
    obj = set_files(LodSet(chain, "obj", 1.0, "optimal", tmp_path / "creature.smd"), tmp_path)
    assert sorted(obj.files) == list(range(n + 1)) and obj.reference == "creature_lod0.obj"
    assert tmp_path / "creature_lod0.mtl" in obj.possible
    glb = set_files(LodSet(chain, "glb", 1.0, "optimal", tmp_path / "creature.glb"), tmp_path)
    assert sorted(glb.files) == list(range(n + 1))  # a glTF set holds every level, as the CLI's


# ---- the window --------------------------------------------------------------------------------------


def test_make_a_set_through_the_panel(lod_window, qtbot, tmp_path, messages):
    from PySide6.QtCore import Qt

    paths = sample.write(tmp_path / "creature")
    threads, options_seen = [], []

    def recording(model, **options):
        threads.append(threading.current_thread() is threading.main_thread())
        options_seen.append({k: v for k, v in options.items() if k not in ("progress", "cancel")})
        return lod_chain(model, **options)

    w = lod_window(recording)
    assert w.open_path(paths["reference"], [paths["animation"]])
    state, panel = w.state, w.lod_panel
    assert panel.target_combo.currentData() == "source"  # a Source SMD's set is for Source
    assert not panel.save_button.isEnabled() and not panel.auto_box.isEnabled()
    panel.levels_spin.setValue(3)
    panel.pixels_spin.setValue(2.0)
    qtbot.mouseClick(panel.make_button, Qt.MouseButton.LeftButton)
    assert state.making_lods and not panel.make_button.isEnabled() and panel.cancel_button.isEnabled()
    assert not w.reduce_panel.reduce_button.isEnabled()  # one job at a time
    frame = state.frame
    qtbot.waitUntil(lambda: state.frame != frame, timeout=5000)  # the animation plays on meanwhile
    qtbot.waitUntil(lambda: not state.busy, timeout=180_000)
    assert messages == [] and threads == [False]
    assert options_seen == [{"pixels": 2.0, "placement": "vertex", "levels": 3}]
    chain = state.lod_set.chain
    assert chain[0].model is state.original and len(chain) >= 3
    rows = table_rows(panel)
    assert [r[0] for r in rows] == [f"LOD{k}" for k in range(len(chain))]
    triangles = [int(r[1].replace(",", "")) for r in rows]
    assert triangles == [lod.triangles for lod in chain] and triangles == sorted(triangles, reverse=True)
    assert [int(r[2].replace(",", "")) for r in rows] == [lod.vertices for lod in chain]
    assert rows[0][3:] == ["-"] * 4
    thresholds = [float(r[5]) for r in rows[1:]]
    assert all(a < b for a, b in itertools.pairwise(thresholds)) and thresholds[0] > 0
    assert thresholds == pytest.approx([lod.threshold for lod in chain[1:]], rel=1e-3)
    hausdorff = [float(r[3].rstrip(" %")) for r in rows[1:]]
    assert hausdorff == pytest.approx([100 * lod.hausdorff_rel for lod in chain[1:]], rel=1e-2)
    assert all(float(r[4].rstrip(" %")) <= float(r[3].rstrip(" %")) for r in rows[1:])  # RMS <= worst
    assert all(0 < float(r[6].rstrip(" %")) <= 100 for r in rows[1:])
    assert panel.progress.value() == 100 and panel.save_button.isEnabled()
    # the new set is shown in Auto, which picks the LOD for the camera now
    assert state.lod_choice == AUTO and panel.auto_box.isChecked()
    assert state.auto_level == level_for_metric(state.lod_set.thresholds, w.view.lod_metric())
    assert state.displayed() == [chain[state.auto_level].model]
    assert f"LOD{state.auto_level} (auto, metric" in w.lod_label.text()
    assert "measured in 1 animation" in panel.info_label.text()


def test_selecting_a_lod_shows_it_animating(lod_window, qtbot, creature, tmp_path, messages):
    model, chain = creature
    w = lod_window(ready_made(chain), simplifier=lambda m, **options: m.copy())
    state, panel = w.state, w.lod_panel
    with_set(qtbot, w, model, chain, tmp_path / "creature.smd")
    last = len(chain) - 1
    panel.table.selectRow(last)
    assert state.lod_choice == last and not panel.auto_box.isChecked()
    assert state.displayed() == [chain[last].model] and state.current_model is chain[last].model
    counts = w.counts_label.text()
    assert (
        counts.startswith(f"{chain[last].triangles:,} triangles")
        and f"original {chain[0].triangles:,}" in counts
    )
    assert w.lod_label.text() == f"LOD{last}"
    # it plays the animation at the window's clock, posed as the original is
    assert state.playing and state.animation is not None
    frame = state.frame
    qtbot.waitUntil(lambda: state.frame != frame, timeout=5000)
    state.set_playing(False)
    state.set_frame(17)
    expected = meshreducer.pose_model(model, state.animation_index, state.time)
    assert np.allclose(state.bone_matrices(chain[last].model), expected)
    # zooming does not switch a LOD chosen by hand
    wheel(w.view, -20)
    assert state.shown_level == last
    # side by side: the original and the LOD, named under each
    w.reduce_panel.compare_buttons["both"].click()
    assert state.displayed() == [model, chain[last].model]
    assert w.view._labels[1].text() == f"LOD{last}: {chain[last].triangles:,} triangles"
    state.set_compare("result")
    panel.table.selectRow(1)
    assert state.displayed() == [chain[1].model]
    # a reduction shows its result; the LODs stay listed and come back when one is chosen
    assert state.reduce()
    qtbot.waitUntil(lambda: not state.busy, timeout=10_000)
    assert state.shown is state.result and state.shown_level is None
    assert panel.table.selectedItems() == [] and panel.table.rowCount() == len(chain)
    panel.auto_box.setChecked(True)
    assert state.lod_choice == AUTO and state.shown is chain[state.auto_level].model
    assert messages == []


def test_auto_switches_lods_by_camera_distance(lod_window, qtbot, creature, tmp_path, messages):
    model, chain = creature
    w = lod_window(ready_made(chain))
    state, view, panel = w.state, w.view, w.lod_panel
    with_set(qtbot, w, model, chain, tmp_path / "creature.smd")
    thresholds = state.lod_set.thresholds

    def check() -> int:
        metric = view.lod_metric()
        assert state.lod_metric == pytest.approx(metric)
        level = level_for_metric(thresholds, metric)
        assert state.shown_level == level and state.displayed()[-1] is chain[level].model
        assert f"Auto shows LOD{level}" in panel.metric_label.text()
        assert w.lod_label.text().startswith(f"LOD{level} (auto")
        return level

    levels = [check()]
    assert levels[0] < len(chain) - 1  # framed, the model is big on the screen
    for _ in range(40):  # zoom out, step by step
        wheel(view, -2)
        levels.append(check())
        if levels[-1] == len(chain) - 1:
            break
    assert levels == sorted(levels) and levels[-1] == len(chain) - 1  # coarser and coarser
    assert len(set(levels)) >= 2
    for _ in range(80):  # and back, up close
        wheel(view, 2)
        if check() == 0:
            break
    assert state.shown_level == 0
    # the metric follows the view's size too: a smaller view shows fewer pixels per unit
    metric = state.lod_metric
    w.resize(700, 450)
    qtbot.waitUntil(lambda: state.lod_metric > metric * 1.1, timeout=3000)
    check()
    # Auto off keeps the LOD it shows; the table shows which
    w.reduce_panel.compare_buttons["both"].click()
    check()  # the LOD's origin is now beside the original: its own metric
    panel.auto_box.setChecked(False)
    kept = state.shown_level
    wheel(view, -30)
    assert state.shown_level == kept and state.lod_choice == kept
    assert {i.row() for i in panel.table.selectedItems()} == {kept}
    assert messages == []


@pytest.mark.gl
def test_the_view_draws_the_chosen_lod(lod_window, qtbot, creature, tmp_path):
    model, chain = creature
    w = lod_window(ready_made(chain))
    tv.require_gl(w, qtbot)
    with_set(qtbot, w, model, chain, tmp_path / "creature.smd")
    state = w.state
    state.set_playing(False)
    state.set_mode("wireframe")
    pictures = {}
    for level in (0, len(chain) - 1):
        w.lod_panel.table.selectRow(level)
        qtbot.waitUntil(lambda lv=level: id(chain[lv].model) in w.view._gpu, timeout=5000)
        qtbot.wait(100)
        pictures[level] = tv.drawn_mask(w)
    fine, coarse = pictures[0], pictures[len(chain) - 1]
    assert fine.sum() > 1000 and coarse.sum() > 1000
    assert fine.sum() > coarse.sum()  # fewer edges drawn
    assert (fine != coarse).sum() > 500


def test_making_lods_runs_in_the_background_and_cancels(lod_window, qtbot, messages):
    from PySide6.QtCore import Qt

    from meshreducer.errors import Cancelled, SimplifyError

    started = threading.Event()

    def slow(model, *, progress, cancel, **options):
        progress(0.5)
        started.set()
        if cancel.wait(20):
            raise Cancelled()
        raise AssertionError("not cancelled")

    w = lod_window(slow)
    state, panel = w.state, w.lod_panel
    state._set_model(tv.tiny_animated_model(), Path("tiny.smd"))
    qtbot.mouseClick(panel.make_button, Qt.MouseButton.LeftButton)
    assert started.wait(5)
    qtbot.waitUntil(lambda: panel.progress.value() == 50, timeout=2000)
    assert panel.cancel_button.isEnabled() and not panel.make_button.isEnabled()
    assert not w.make_lods_action.isEnabled() and not w.reduce_action.isEnabled()
    assert not w.reduce_panel.cancel_button.isEnabled()  # that one stops a reduction
    frame = state.frame
    qtbot.waitUntil(lambda: state.frame != frame, timeout=2000)  # the window keeps animating
    qtbot.mouseClick(panel.cancel_button, Qt.MouseButton.LeftButton)
    assert not state.busy and panel.make_button.isEnabled() and panel.progress.value() == 0
    qtbot.waitUntil(lambda: not state._old_workers, timeout=5000)  # the thread saw the event and ended
    assert state.lod_set is None and messages == []

    def failing(model, **options):
        raise SimplifyError("the model has no triangles to make LODs of")

    w2 = lod_window(failing)
    w2.state._set_model(tv.tiny_animated_model(), Path("tiny.smd"))
    w2.make_lods_action.trigger()
    qtbot.waitUntil(lambda: not w2.state.busy, timeout=5000)
    assert messages == [("Cannot make LODs", "the model has no triangles to make LODs of")]
    w2.lod_panel.ratios_radio.setChecked(True)
    w2.lod_panel.ratios_edit.setText("half, a quarter")
    assert not w2.lod_panel.make() and messages[-1][0] == "Cannot make LODs" and not w2.state.busy


def test_cancelling_the_real_chain_leaves_no_set(lod_window, qtbot, messages):
    w = lod_window()
    state = w.state
    state._set_model(sample.load(), Path("creature.smd"))
    assert w.make_lods()
    qtbot.waitUntil(lambda: w.lod_panel.progress.value() > 0, timeout=60_000)
    state.cancel_lods()
    assert not state.busy
    qtbot.waitUntil(lambda: not state._old_workers, timeout=60_000)
    assert state.lod_set is None and w.lod_panel.table.rowCount() == 0 and messages == []


def test_save_writes_the_set_and_asks_before_overwriting(
    lod_window, qtbot, creature, tmp_path, monkeypatch, messages
):
    from click.testing import CliRunner
    from PySide6.QtWidgets import QMessageBox

    from meshreducer.cli import main

    model, chain = creature
    paths = sample.write(tmp_path / "in")
    w = lod_window(ready_made(chain))
    with_set(qtbot, w, model, chain, paths["reference"])
    out = tmp_path / "set"
    out.mkdir()
    folders = []
    monkeypatch.setattr(w, "ask_folder", lambda start: folders.append(start) or str(out))
    questions = []
    answer = [QMessageBox.StandardButton.No]
    monkeypatch.setattr(
        QMessageBox,
        "question",
        staticmethod(lambda parent, title, text, *a: questions.append(text) or answer[0]),
    )
    assert w.save_lods_action.isEnabled()
    w.save_lods_action.trigger()
    assert folders == [str(paths["reference"].parent)] and questions == [] and messages == []
    n = len(chain) - 1
    names = {f"creature_lod{k}.smd" for k in range(1, n + 1)} | {"lods.json", "creature_lod.qc"}
    assert names <= {p.name for p in out.iterdir()}
    facts = json.loads((out / "lods.json").read_text())
    assert [lv["level"] for lv in facts["levels"]] == list(range(n + 1))
    assert [lv["source_threshold"] for lv in facts["levels"]] == pytest.approx(
        [lod.threshold for lod in chain]
    )
    assert facts["levels"][0]["file"] == str(paths["reference"])
    assert facts["animations"] == [a.name for a in model.animations] and facts["placement"] == "vertex"
    for lod in chain[1:]:
        again = meshreducer.load(out / facts["levels"][lod.level]["file"])
        assert again.mesh.triangle_count == lod.triangles
        assert {m.name for m in again.materials} <= {m.name for m in model.materials}
    qc = (out / "creature_lod.qc").read_text()
    assert qc.count("$lod ") == n and "$shadowlod" in qc and f'"creature_lod{n}.smd"' in qc

    # the same files as `meshreducer lod` writes for this model
    cli = tmp_path / "cli"
    result = CliRunner().invoke(
        main, ["lod", str(paths["reference"]), "--anim", str(paths["animation"]), "-o", str(cli), "-q"]
    )
    assert result.exit_code == 0, result.output
    # and the walk: the window's model is the built-in sample, whose own file holds it (the CLI's
    # came in an animation SMD, which exists already)
    assert {p.name for p in cli.iterdir() if p.suffix != ".png"} | {"creature_walk.smd"} == {
        p.name for p in out.iterdir() if p.suffix != ".png"
    }
    walk = meshreducer.load(out / "creature_lod1.smd", animations=[out / "creature_walk.smd"]).animations[0]
    assert walk.frame_count == model.animations[0].frame_count
    cli_facts = json.loads((cli / "lods.json").read_text())
    assert set(cli_facts) == set(facts) and set(cli_facts["levels"][1]) == set(facts["levels"][1])
    assert [lv["triangles"] for lv in cli_facts["levels"]] == [lv["triangles"] for lv in facts["levels"]]

    # again into the same folder: asked first; No leaves the files as they are
    (out / "lods.json").write_text("mine")
    (out / "creature_lod7.smd").write_text("an earlier, longer set's")
    w.lod_panel.save_button.click()
    assert len(questions) == 1
    replaced, _, kept = questions[0].partition("not part of the new set")
    assert "replaced:" in replaced and "lods.json" in replaced and "creature_lod1.smd" in replaced
    assert "creature_lod7.smd" in kept and "creature_lod7.smd" not in replaced
    assert (out / "lods.json").read_text() == "mine"
    answer[0] = QMessageBox.StandardButton.Yes
    assert w.save_lods_dialog()
    assert len(questions) == 2 and json.loads((out / "lods.json").read_text()) == facts
    assert (out / "creature_lod7.smd").read_text() == "an earlier, longer set's"
    assert messages == []

    # a folder that cannot be made: a message, no traceback, nothing changes
    (tmp_path / "file").write_text("x")
    monkeypatch.setattr(w, "ask_folder", lambda start: str(tmp_path / "file" / "set"))
    assert not w.save_lods_dialog()
    assert len(messages) == 1 and messages[0][0] == "Cannot save the LOD set" and "file" in messages[0][1]
    # a cancelled folder dialog does nothing
    monkeypatch.setattr(w, "ask_folder", lambda start: "")
    assert not w.save_lods_dialog() and len(messages) == 1


def test_a_new_model_drops_the_set_and_new_animations_reach_the_lods(
    lod_window, qtbot, creature, tmp_path, messages
):
    model, chain = creature
    paths = sample.write(tmp_path / "in")
    w = lod_window(ready_made(chain))
    with_set(qtbot, w, model, chain, tmp_path / "creature.smd")
    before = len(model.animations)
    try:
        assert w.state.add_animations([paths["animation"]])
        assert all(len(lod.model.animations) == before + 1 for lod in chain)
        w.lod_panel.table.selectRow(2)
        assert w.state.bone_matrices(chain[2].model) is not None
    finally:
        for lod in chain:  # the module's chain is shared by the other tests
            del lod.model.animations[before:]
    w.state._set_model(tv.tiny_animated_model(), Path("tiny.smd"))
    assert w.state.lod_set is None and w.lod_panel.table.rowCount() == 0
    assert not w.save_lods_action.isEnabled() and not w.lod_panel.save_button.isEnabled()
    assert w.lod_label.text() == "" and w.state.displayed() == [w.state.original]
    assert not w.save_lods_dialog() and messages[-1][0] == "Save LOD set"
