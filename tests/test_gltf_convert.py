"""glTF through the command line, every direction the issue asks for, on the corpus models."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import meshreducer
from meshreducer.cli import main

scipy_spatial = pytest.importorskip("scipy.spatial")


def run(*args) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def worst_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from a point of b to the nearest point of a (vertex orders differ)."""
    return float(scipy_spatial.cKDTree(a).query(b)[0].max())


@pytest.fixture
def goblin(corpus):
    folder = corpus / "source-goblin"
    return folder / "Goblin_Reference.smd", folder / "Goblin_Anim.smd"


def test_glb_to_smd_gives_back_the_source_goblin_in_its_own_axes(corpus, goblin, tmp_path):
    # Blender wrote goblin.glb from these SMDs; converted back, both pose alike at every frame tried
    code, out, err = run("convert", corpus / "gltf-goblin-blender" / "goblin.glb", tmp_path / "back.smd")
    assert code == 0, err
    assert "back_Goblin_Anim.smd: animation 'Goblin_Anim', 800 frames" in out
    original = meshreducer.load(goblin[0], animations=[goblin[1]])
    back = meshreducer.load(tmp_path / "back.smd", animations=[tmp_path / "back_Goblin_Anim.smd"])
    assert back.skeleton.names == original.skeleton.names  # the armature node above them is no bone
    diagonal = original.mesh.diagonal()
    for frame in (0, 240, 799):
        a, _ = meshreducer.skin_model(original, 0, frame=frame)
        b, _ = meshreducer.skin_model(back, 0, frame=frame)
        assert worst_gap(a, b) < 1e-5 * diagonal  # float32 in the glb


def test_smd_to_glb_and_back_keeps_the_poses(goblin, tmp_path):
    code, _, err = run("convert", goblin[0], tmp_path / "g.glb", "--anim", goblin[1])
    assert code == 0, err
    glb = meshreducer.load(tmp_path / "g.glb")
    assert glb.up_axis == "y" and glb.animations[0].frame_count == 800
    code, _, err = run("convert", tmp_path / "g.glb", tmp_path / "again.smd")
    assert code == 0, err
    original = meshreducer.load(goblin[0], animations=[goblin[1]])
    again = meshreducer.load(tmp_path / "again.smd", animations=[tmp_path / "again_Goblin_Anim.smd"])
    diagonal = original.mesh.diagonal()
    for frame in (0, 400):
        a, _ = meshreducer.skin_model(original, 0, frame=frame)
        b, _ = meshreducer.skin_model(again, 0, frame=frame)
        assert worst_gap(a, b) < 1e-5 * diagonal
        # and the glb itself poses as the SMD turned Y-up, (x, y, z) -> (x, z, -y)
        c, _ = meshreducer.skin_model(glb, 0, frame=frame)
        assert worst_gap(a @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).T, c) < 1e-5 * diagonal


def test_obj_to_glb_and_glb_to_a_posed_obj(corpus, tmp_path):
    code, _, err = run("convert", corpus / "obj-cottage" / "cottage.obj", tmp_path / "cottage.glb")
    assert code == 0, err
    cottage = meshreducer.load(tmp_path / "cottage.glb")
    assert cottage.mesh.triangle_count == 8688 and len(cottage.materials) == 3
    glb = corpus / "gltf-goblin-blender" / "goblin.glb"
    code, _, err = run("convert", glb, tmp_path / "posed.obj", "--time", "4")
    assert code == 0, err
    posed = meshreducer.load(tmp_path / "posed.obj")
    model = meshreducer.load(glb)
    expected, _ = meshreducer.skin_model(model, 0, 4.0)
    assert worst_gap(expected, posed.mesh.positions) < 1e-6 * model.mesh.diagonal()


def test_reduce_and_lod_take_glb_in_and_write_glb_out(corpus, tmp_path):
    glb = corpus / "gltf-goblin-blender" / "goblin.glb"
    code, out, err = run("reduce", glb, "-o", tmp_path / "half.glb", "--ratio", "0.5")
    assert code == 0, err
    assert "poses weighed" in out
    half = meshreducer.load(tmp_path / "half.glb")
    assert abs(half.mesh.triangle_count - 1181) <= 2
    assert half.animations[0].frame_count == 800 and len(half.skeleton) == 35
    code, _, err = run("lod", glb, "-o", tmp_path / "set", "--levels", "2", "--frames", "4", "-q")
    assert code == 0, err
    facts = json.loads((tmp_path / "set" / "lods.json").read_text())
    assert [lv["file"] for lv in facts["levels"]] == ["goblin_lod0.glb", "goblin_lod1.glb", "goblin_lod2.glb"]
    assert facts["measured"] == "posed" and facts["placement"] == "optimal"
    for lv in facts["levels"]:
        assert meshreducer.load(tmp_path / "set" / lv["file"]).mesh.triangle_count == lv["triangles"]


def test_compare_lays_a_characters_smd_and_its_glb_on_each_other(corpus, goblin, tmp_path):
    """compare turns B into A's up axis where both formats fix one (the Source goblin is Z-up, Blender's
    glb of it Y-up), and plays B's own animation at A's frames (the SMD reads at an assumed 30 fps,
    the glb holds 24): both lie on each other, bind and posed. An OBJ keeps its coordinates as they are
    (ours of an SMD stays Z-up), so it is not turned."""
    glb = corpus / "gltf-goblin-blender" / "goblin.glb"
    code, out, err = run("compare", goblin[0], glb, "--json", "--samples", "20000")
    assert code == 0, err
    assert json.loads(out)["hausdorff_rel"] < 1e-6
    code, out, err = run("compare", goblin[0], glb, "--samples", "20000")
    assert code == 0 and "B turned from Y-up into A's Z-up" in out, err
    code, out, err = run(
        "compare", goblin[0], glb, "--anim", goblin[1], "--frames", "4", "--json", "--samples", "20000"
    )
    assert code == 0, err
    posed = json.loads(out)
    assert len(posed["frames"]) == 4 and posed["hausdorff_rel"] < 1e-5  # float32 in the glb
    code, _, err = run("convert", goblin[0], tmp_path / "g.obj")
    assert code == 0, err
    code, out, err = run("compare", goblin[0], tmp_path / "g.obj", "--samples", "20000")
    assert code == 0 and "turned" not in out, err
    code, out, err = run("compare", goblin[0], tmp_path / "g.obj", "--json", "--samples", "20000")
    assert json.loads(out)["hausdorff_rel"] < 1e-9


def test_an_smd_animation_plays_on_a_gltf_character_in_its_axes(tmp_path):
    """An animation SMD (Z-up keys) attached to a glTF model (Y-up) is turned into the model's axes: the
    sample written as glb with its walk, and the walk's SMD attached to it, pose alike at every frame
    (they stood 90 degrees apart before)."""
    from meshreducer import sample

    paths = sample.write(tmp_path)
    glb = tmp_path / "lizard.glb"
    meshreducer.save(sample.load(), glb)
    model = meshreducer.load(glb, animations=[paths["animation"]])
    own, attached = model.animations
    assert own.frame_count == attached.frame_count == 41 and model.up_axis == "y"
    diagonal = model.mesh.diagonal()
    for frame in (0, 13, 40):
        a, _ = meshreducer.skin_model(model, 0, frame=frame)
        b, _ = meshreducer.skin_model(model, 1, frame=frame)
        assert np.abs(a - b).max() < 1e-5 * diagonal  # float32 in the glb
    code, _, err = run(
        "reduce", glb, "-o", tmp_path / "lod.glb", "--ratio", "0.5", "--anim", paths["animation"]
    )
    assert code == 0, err
    assert [a.name for a in meshreducer.load(tmp_path / "lod.glb").animations] == [own.name, attached.name]


def test_the_source_goblins_animation_on_blenders_goblin_glb(corpus, goblin):
    model = meshreducer.load(corpus / "gltf-goblin-blender" / "goblin.glb", animations=[goblin[1]])
    diagonal = model.mesh.diagonal()
    for frame in (0, 240, 799):  # the SMD's frames are the glb's (Blender exported at 24 fps)
        a, _ = meshreducer.skin_model(model, 0, frame=frame)
        b, _ = meshreducer.skin_model(model, 1, frame=frame)
        assert np.abs(a - b).max() < 1e-5 * diagonal


def _posed_gap(glb_model, smd_model, frame: float) -> float:
    """Largest distance between the two models' skinned vertices at `frame` of their first animations,
    the SMD's turned into the glb's Y-up as convert turns it ((x, y, z) -> (x, z, -y))."""
    a, _ = meshreducer.skin_model(glb_model, 0, frame=frame)
    b, _ = meshreducer.skin_model(smd_model, 0, frame=frame)
    return worst_gap(a, b[:, [0, 2, 1]] * [1.0, 1.0, -1.0])


def test_reduce_and_lod_of_a_glb_to_smd_write_its_animation_beside(tmp_path):
    """An SMD reference holds no animation, so `reduce` and `lod` of a glTF that holds one write it as
    an animation SMD beside the SMDs, as convert does (they once wrote none: a Source set made from
    a glb had nothing to play). Played on the LOD, it poses as the glb's LOD does."""
    from meshreducer import sample

    glb = tmp_path / "lizard.glb"
    meshreducer.save(sample.load(), glb)
    code, out, err = run("reduce", glb, "-o", tmp_path / "half.smd", "--ratio", "0.5", "-q")
    assert code == 0, err
    walk = tmp_path / f"half_{sample.ANIMATION}.smd"
    assert walk.is_file()
    code, out, err = run("reduce", glb, "-o", tmp_path / "half.glb", "--ratio", "0.5")
    assert code == 0, err
    lod_glb = meshreducer.load(tmp_path / "half.glb")
    lod_smd = meshreducer.load(tmp_path / "half.smd", animations=[walk])
    assert lod_smd.animations[0].frame_count == 41
    diagonal = lod_glb.mesh.diagonal()
    for frame in (0, 20, 40):
        assert _posed_gap(lod_glb, lod_smd, frame) < 1e-5 * diagonal

    code, out, err = run("lod", glb, "-o", tmp_path / "set", "--format", "smd", "--levels", "2")
    assert code == 0, err
    anim = tmp_path / "set" / f"lizard_{sample.ANIMATION}.smd"
    assert f"{anim}: animation '{sample.ANIMATION}'" in out
    facts = json.loads((tmp_path / "set" / "lods.json").read_text())
    assert facts["animation_files"] == [{"animation": sample.ANIMATION, "file": anim.name}]
    for level in (0, 1, 2):
        lod = meshreducer.load(tmp_path / "set" / f"lizard_lod{level}.smd", animations=[anim])
        assert lod.animations[0].frame_count == 41
    # and the QC plays it at the glb's rate (studiomdl's default is 30 fps), as srctools reads it
    tokenizer = pytest.importorskip("srctools.tokenizer")
    qc = (tmp_path / "set" / "lizard_lod.qc").read_text()
    words = [v for t, v in tokenizer.Tokenizer(qc, string_bracket=False) if t is tokenizer.Token.STRING]
    fps = sample.load().animations[0].fps
    at = words.index("$sequence")
    assert words[at : at + 5] == ["$sequence", sample.ANIMATION, anim.name, "fps", f"{fps:g}"]
    code, out, err = run("lod", glb, "-o", tmp_path / "glbs", "--format", "glb", "--levels", "2")
    assert code == 0, err  # a glTF set holds the animation in every file: none beside
    assert sorted(p.name for p in (tmp_path / "glbs").iterdir()) == [
        "lizard_lod0.glb", "lizard_lod1.glb", "lizard_lod2.glb", "lods.json"
    ]  # fmt: skip
    assert json.loads((tmp_path / "glbs" / "lods.json").read_text())["animation_files"] == []


def test_an_animation_named_like_a_lod_file_gets_another_name(tmp_path):
    """set_files never gives an animation SMD the name of a LOD file of the set."""
    from meshreducer import sample
    from meshreducer.lod import LodSet, set_files

    glb = tmp_path / "lizard.glb"
    model = sample.load()
    model.animations[0].name = "lod1"
    meshreducer.save(model, glb)
    model = meshreducer.load(glb)
    where = set_files(LodSet([], "source", 1.0, "vertex", glb, ["lod1"]), tmp_path / "set", model)
    assert where.animations == {0: tmp_path / "set" / "lizard_lod1_animation.smd"}
    assert where.animations[0] in where.possible


def test_compare_of_an_animated_glb_with_a_static_model_is_in_the_bind_pose(tmp_path):
    """A glb's own animations against an OBJ (no skin): compared in the bind pose, which both have,
    and said so (it was an error that asked to leave out an --anim nobody gave). With --anim the
    user asks for poses, and B cannot take them: an error."""
    from meshreducer import sample

    paths = sample.write(tmp_path)
    glb, obj = tmp_path / "lizard.glb", tmp_path / "lizard.obj"
    meshreducer.save(sample.load(), glb)
    code, _, err = run("convert", glb, obj)
    assert code == 0, err
    code, out, err = run("compare", glb, obj)
    assert code == 0, err
    assert "in the bind pose: B has no skin to play A's animations" in out
    assert float(out.split("Hausdorff:")[1].split()[0]) < 1e-5
    code, out, err = run("compare", glb, obj, "--anim", paths["animation"])
    assert code == 2 and "has no skin to pose with the --anim animations" in err
