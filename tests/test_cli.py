"""The command line as a user runs it: real corpus files in, files and one-line errors out."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import meshreducer
from conftest import stderr_lines
from meshreducer.cli import main


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def info_json(path, *anims) -> dict:
    args = ["info", path, "--json"]
    for a in anims:
        args += ["--anim", a]
    code, out, err = run(*args)
    assert code == 0, err
    return json.loads(out)


def test_info_json_goblin(corpus):
    ref = corpus / "source-goblin" / "Goblin_Reference.smd"
    facts = info_json(ref, corpus / "source-goblin" / "Goblin_Anim.smd")
    assert facts["format"] == "smd-source"
    assert facts["triangles"] == 2363
    assert facts["vertices"] == 1679
    assert facts["bones"] == 35
    assert facts["materials"] == [
        {
            "name": "goblin.jpg",
            "texture": str(corpus / "source-goblin" / "goblin.jpg"),
            "found": True,
            "embedded": False,
        }
    ]
    assert facts["animations"] == [
        {"name": "Goblin_Anim", "frames": 800, "fps": 30.0, "duration": pytest.approx(799 / 30)}
    ]
    np.testing.assert_allclose(facts["bbox"], [[-5.728, -4.320, -0.189], [4.570, 8.044, 17.152]], atol=1e-3)


def test_info_on_an_animation_smd_alone(corpus):
    facts = info_json(corpus / "goldsrc-dwarf" / "run.SMD")
    assert facts["triangles"] == 0
    assert facts["bones"] == 47
    assert [(a["name"], a["frames"]) for a in facts["animations"]] == [("run", 13)]
    assert facts["animations"][0]["duration"] == pytest.approx(12 / 30)


def test_info_text_lists_materials_and_missing_textures(corpus):
    code, out, _ = run("info", corpus / "obj-cottage" / "cottage.obj")
    assert code == 0
    assert "8,688" in out
    assert "House:blinn3SG" in out and "missing" in out


def test_convert_smd_to_obj_and_back(corpus, tmp_path):
    ref = corpus / "goldsrc-dwarf" / "ref.SMD"
    obj = tmp_path / "dwarf.obj"
    code, _, err = run("convert", ref, obj)
    assert code == 0, err
    assert (tmp_path / "dwarf.mtl").is_file()
    back = meshreducer.load(obj)
    orig = meshreducer.load(ref)
    assert back.mesh.triangle_count == orig.mesh.triangle_count
    assert [m.name for m in back.materials] == [m.name for m in orig.materials]
    assert all(m.texture is not None for m in back.materials), "textures must resolve from the written OBJ"

    smd = tmp_path / "dwarf_again.smd"
    code, _, err = run("convert", ref, smd, "--smd-flavor", "goldsrc")
    assert code == 0, err
    again = meshreducer.load(smd)
    assert again.format == "smd-goldsrc"
    assert again.mesh.triangle_count == orig.mesh.triangle_count
    assert again.skeleton.names == orig.skeleton.names


def test_convert_takes_out_as_an_argument_or_as_o_once(tmp_path):
    from meshreducer import sample

    files = sample.write(tmp_path / "in")
    ref, walk = files["reference"], files["animation"]
    code, _, err = run("convert", ref, "-o", tmp_path / "a.glb", "--anim", walk)
    assert code == 0, err
    assert len(meshreducer.load(tmp_path / "a.glb").animations) == 1
    code, _, err = run("convert", ref, tmp_path / "b.obj", "-o", tmp_path / "c.obj")
    assert code == 2 and "give the output file once" in err
    code, _, err = run("convert", ref)
    assert code == 2 and "give the output file once" in err
    assert not (tmp_path / "b.obj").exists() and not (tmp_path / "c.obj").exists()


def test_convert_obj_to_smd_has_one_root_bone(corpus, tmp_path):
    out = tmp_path / "cottage.smd"
    code, _, err = run("convert", corpus / "obj-cottage" / "cottage.obj", out)
    assert code == 0, err
    facts = info_json(out)
    assert facts["bones"] == 1
    assert facts["triangles"] == 8688


def test_convert_posed_frame_differs_from_reference(corpus, tmp_path):
    ref = corpus / "goldsrc-dwarf" / "ref.SMD"
    run_smd = corpus / "goldsrc-dwarf" / "run.SMD"
    out = tmp_path / "posed.obj"
    code, _, err = run("convert", ref, out, "--anim", run_smd, "--frame", "6")
    assert code == 0, err
    posed = meshreducer.load(out)
    model = meshreducer.load(ref, animations=[run_smd])
    expected, _ = meshreducer.skin_model(model, model.animations[0], 6 / model.animations[0].fps)
    assert posed.mesh.triangle_count == model.mesh.triangle_count
    lo, hi = posed.mesh.bbox()
    np.testing.assert_allclose(lo, expected.min(axis=0), atol=1e-5)
    np.testing.assert_allclose(hi, expected.max(axis=0), atol=1e-5)
    assert not np.allclose(hi, model.mesh.bbox()[1], atol=1e-3)


def test_convert_frame_needs_an_animation(corpus, tmp_path):
    code, _, err = run("convert", corpus / "goldsrc-dwarf" / "ref.SMD", tmp_path / "x.obj", "--frame", "1")
    assert code == 2
    assert "--anim" in err


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("noise.obj", bytes(range(256)) * 8),
        ("archive.obj", b"PK\x03\x04" + b"\x00" * 200),
        ("empty.smd", b""),
        ("text.smd", b"hello world\nthis is not a model\n"),
    ],
)
def test_bad_file_is_one_line_and_status_2(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    code, out, err = run("info", path)
    assert code == 2
    assert out == ""
    lines = stderr_lines(err)
    assert len(lines) == 1, err
    assert name in lines[0]
    assert "Traceback" not in err


def test_missing_file_and_unknown_extension(tmp_path):
    code, _, err = run("info", tmp_path / "nope.smd")
    assert code == 2 and "nope.smd" in err and "no such file" in err
    other = tmp_path / "model.fbx"
    other.write_text("x")
    code, _, err = run("convert", other, tmp_path / "out.obj")
    assert code == 2 and "unknown file type" in err


def test_impossible_output_path_is_a_clean_error(corpus, tmp_path):
    out = tmp_path / "keep.smd"
    out.write_text("precious")
    code, _, _ = run("convert", corpus / "obj-cottage" / "cottage.obj", out / "sub.smd")
    assert code == 2
    assert out.read_text() == "precious"


def test_console_script_runs_without_traceback(tmp_path):
    exe = shutil.which("meshreducer")
    cmd = [exe] if exe else [sys.executable, "-m", "meshreducer"]
    bad = tmp_path / "bad.SMD"
    bad.write_text('version 1\nnodes\n0 "root" -1\nend\nskeleton\ntime 0\n0 1 2\n')
    proc = subprocess.run([*cmd, "info", str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "bad.SMD:7" in proc.stderr


def test_reduce_to_another_folder_keeps_textures_and_animations(corpus, tmp_path):
    ref = corpus / "goldsrc-dwarf" / "ref.SMD"
    anim = corpus / "goldsrc-dwarf" / "run.SMD"
    out = tmp_path / "lod" / "dwarf_lod1.smd"
    out.parent.mkdir()
    code, out_text, err = run("reduce", ref, "-o", out, "--ratio", "0.5", "--anim", anim)
    assert code == 0, err
    summary = re.search(r"1,896 -> ([\d,]+) triangles", out_text)
    assert summary and abs(int(summary[1].replace(",", "")) - 948) <= 2, out_text
    lod = meshreducer.load(out, animations=[anim])
    assert lod.format == "smd-goldsrc"
    assert [m.name for m in lod.materials] == ["axe.bmp", "dwarf2.bmp"]
    assert all(m.texture is not None and m.texture.parent == out.parent for m in lod.materials)
    assert abs(lod.mesh.triangle_count - 948) <= 2
    positions, _ = meshreducer.skin_model(lod, lod.animations[0], frame=6)
    assert np.isfinite(positions).all()


def test_reduce_says_where_the_uv_seams_moved(corpus, tmp_path):
    # the dwarf's seams stop the strict rules at about 250 triangles: at 10% (189) the run with seams
    # free from the start is kept, and the summary says so; at 50% the seams hold and it says nothing
    ref = corpus / "goldsrc-dwarf" / "ref.SMD"
    code, low, err = run("reduce", ref, "-o", tmp_path / "low.smd", "--ratio", "0.1", "--poses", "bind")
    assert code == 0, err
    assert re.search(
        r"uv seams free from the start \(held, they stop the reduction at [\d,]+ triangles\)", low
    )
    assert "the texture may slide along them" in low
    code, half, err = run("reduce", ref, "-o", tmp_path / "half.smd", "--ratio", "0.5", "--poses", "bind")
    assert code == 0, err
    assert "seams" not in half and "texture" not in half, half
    # and `lod` says it of each level where they moved, below its table
    args = ("lod", ref, "-o", tmp_path / "set", "--ratios", "0.5,0.1", "--poses", "bind", "--frames", "2")
    code, table, err = run(*args)
    assert code == 0, err
    assert re.search(r"^LOD2: uv seams free from the start \(held, they stop the reduction at", table, re.M)
    assert "LOD1:" not in table, table
    # lods.json says it too, for a pipeline to read
    levels = json.loads((tmp_path / "set" / "lods.json").read_text())["levels"]
    assert [(lv["seams_free_from_start"], lv["seams_relaxed_at"] is None) for lv in levels[1:]] == [
        (False, True),
        (True, False),
    ]
    assert "seams_free_from_start" not in levels[0], "LOD0 is the input"


def test_obj_to_smd_names_materials_after_their_textures(tmp_path):
    from PIL import Image

    Image.new("RGB", (4, 4), (200, 10, 10)).save(tmp_path / "Brick Wall.png")
    (tmp_path / "wall.mtl").write_text("newmtl wall:blinn1SG\nKd 1 0 0\nmap_Kd Brick Wall.png\n")
    (tmp_path / "wall.obj").write_text(
        "mtllib wall.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl wall:blinn1SG\nf 1/1 2/2 3/3\n"
    )
    out = tmp_path / "smd" / "wall.smd"
    out.parent.mkdir()
    code, _, err = run("convert", tmp_path / "wall.obj", out)
    assert code == 0, err
    model = meshreducer.load(out)
    assert [m.name for m in model.materials] == ["Brick Wall.png"]
    assert model.materials[0].texture == out.parent / "Brick Wall.png"


def test_demo_makes_the_samples_lods_with_no_file_of_the_user(tmp_path, gl_context):
    from PIL import Image

    out = tmp_path / "demo"
    code, stdout, err = run("demo", "-o", out, "-q")
    assert code == 0, err
    reference = meshreducer.load(out / "creature.smd", animations=[out / "creature_walk.smd"])
    full = reference.mesh.triangle_count
    table = {line.split()[0]: line.split() for line in stdout.splitlines() if line.startswith("LOD")}
    assert list(table) == ["LOD0", "LOD1", "LOD2", "LOD3"]
    for level, ratio in ((1, 0.5), (2, 0.25), (3, 0.1)):
        lod = meshreducer.load(out / f"creature_lod{level}.smd", animations=[out / "creature_walk.smd"])
        triangles = lod.mesh.triangle_count
        assert abs(triangles - ratio * full) <= 0.01 * full
        assert table[f"LOD{level}"][2] == f"{triangles:,}"
        assert table[f"LOD{level}"][-1] == f"creature_lod{level}.smd"
        assert [m.name for m in lod.materials] == [m.name for m in reference.materials]
        np.testing.assert_allclose(lod.mesh.bone_weights.sum(axis=1), 1.0, atol=1e-5)
        meshreducer.skin_model(lod, "creature_walk", frame=20)  # the walk plays on every LOD
    hausdorff = [float(table[f"LOD{i}"][6].rstrip("%")) for i in (1, 2, 3)]  # after "0.31 s"
    assert hausdorff == sorted(hausdorff) and 0 < hausdorff[0] < 1, "errors rise with the level"
    # measured in the walk's poses, as `meshreducer lod` measures: the set's lods.json says the same
    facts = json.loads((out / "lods.json").read_text())
    assert facts["measured"] == "posed" and facts["animations"] == ["creature_walk"]
    for level, h in zip((1, 2, 3), hausdorff, strict=True):
        assert f"{100 * facts['levels'][level]['hausdorff_rel']:.3g}" == f"{h:g}"
    thresholds = [float(table[f"LOD{i}"][8]) for i in (1, 2, 3)]
    assert thresholds == sorted(thresholds) and thresholds[0] > 0
    qc = (out / "creature_lod.qc").read_text()
    assert qc.count("$lod") == 3 and '"creature.smd" "creature_lod3.smd"' in qc and "$shadowlod" in qc
    with Image.open(out / "creature_lods.png") as strip:
        assert strip.size == (4 * 480, 2 * 210)
        lit = np.asarray(strip.convert("L"))[:210].reshape(210, 4, 480).transpose(1, 0, 2)
        assert all((panel > 80).mean() > 0.02 for panel in lit), "every panel shows the creature"
    assert "creature_lods.png" in stdout and "meshreducer view" in stdout


def test_demo_does_not_write_into_a_folder_that_holds_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, err = run("demo", "-o", tmp_path, "-q")
    assert code == 2 and "already holds files" in err and "--force" in err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


# --- nothing lost, nothing surprising -------------------------------------------------------------


def _console(*args, env=None) -> subprocess.CompletedProcess:
    exe = shutil.which("meshreducer")
    cmd = [exe] if exe else [sys.executable, "-m", "meshreducer"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, timeout=300, env=env)


def _tiny_obj(folder) -> object:
    path = folder / "quad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 0.1\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n")
    return path


@pytest.mark.parametrize("command", ["reduce", "convert"])
def test_the_input_is_not_written_over_without_force(tmp_path, command):
    src = _tiny_obj(tmp_path)
    before = src.read_bytes()
    args = [command, src, "-o", src, "--ratio", "0.5"] if command == "reduce" else [command, src, src]
    code, _, err = run(*args)
    assert code == 2 and "is an input of this command" in err and "--force" in err
    assert len(stderr_lines(err)) == 1
    assert src.read_bytes() == before
    code, _, err = run(*args, "--force")
    assert code == 0, err


def test_an_animation_smd_converts_whole_and_is_not_reduced_or_drawn(corpus, tmp_path):
    anim = corpus / "goldsrc-dwarf" / "run.SMD"
    out = tmp_path / "run_copy.smd"
    code, _, err = run("convert", anim, out)
    assert code == 0, err
    original, copy = meshreducer.load_animation(anim), meshreducer.load_animation(out)
    assert copy.frame_count == original.frame_count == 13
    np.testing.assert_allclose(copy.translations, original.translations, atol=5e-7)
    np.testing.assert_allclose(copy.rotations, original.rotations, atol=5e-7)
    for command in (
        ["reduce", anim, "-o", tmp_path / "r.smd", "--ratio", "0.5"],
        ["render", anim, "-o", tmp_path / "r.png"],
    ):
        code, _, err = run(*command)
        assert code == 2 and "has no triangles" in err and "--anim" in err, err
        assert not (tmp_path / "r.smd").exists() and not (tmp_path / "r.png").exists()
    code, _, err = run("convert", anim, tmp_path / "run.obj")
    assert code == 2 and "converts to an SMD only" in err


@pytest.mark.parametrize(
    ("suffix", "magic"), [(".jpg", b"\xff\xd8\xff"), (".bmp", b"BM"), (".webp", b"RIFF")]
)
def test_render_writes_what_the_extension_says(tmp_path, gl_context, suffix, magic):
    out = tmp_path / f"quad{suffix}"
    code, _, err = run("render", _tiny_obj(tmp_path), "-o", out, "--size", "64x48")
    assert code == 0, err
    assert out.read_bytes().startswith(magic)
    from PIL import Image

    with Image.open(out) as image:
        assert image.size == (64, 48)


def test_render_and_convert_pose_with_the_animation_asked_for(tmp_path, gl_context):
    """--animation picks by name or by number (a glb's own animation and an --anim SMD may share a
    name): the sample with its walk and the walk played backwards, at frame 10 of each."""
    from dataclasses import replace

    from PIL import Image

    from meshreducer import sample
    from meshreducer.io import save

    paths = sample.write(tmp_path)
    model = sample.load()
    walk = model.animations[0]
    back = replace(walk, name="back", translations=walk.translations[::-1], rotations=walk.rotations[::-1])
    model.animations.append(back)
    save(model, tmp_path / "back.smd", animation="back")
    common = [
        paths["reference"],
        "--anim",
        paths["animation"],
        "--anim",
        tmp_path / "back.smd",
        "--frame",
        "10",
    ]
    images = {}
    for pick in ("0", "1", "back"):
        out = tmp_path / f"r{pick}.png"
        code, _, err = run("render", *common, "--animation", pick, "-o", out, "--size", "200x150")
        assert code == 0, err
        with Image.open(out) as image:
            images[pick] = np.asarray(image).copy()
    assert np.array_equal(images["1"], images["back"]) and not np.array_equal(images["0"], images["1"])
    code, _, err = run("render", *common[:-2], "--animation", "1", "-o", tmp_path / "x.png")
    assert code == 2 and "--frame or --time" in err
    code, _, err = run("convert", *common, "--animation", "1", tmp_path / "posed.obj")
    assert code == 0, err
    posed = meshreducer.load(tmp_path / "posed.obj").mesh.positions
    want, _ = meshreducer.skin_model(sample.load(), 0, frame=walk.frame_count - 11)  # back's frame 10
    assert np.abs(np.sort(posed, axis=0) - np.sort(want, axis=0)).max() < 1e-4


def test_render_refuses_an_image_type_it_does_not_write(tmp_path):
    code, _, err = run("render", _tiny_obj(tmp_path), "-o", tmp_path / "quad.gif")
    assert code == 2 and ".png" in err and len(stderr_lines(err)) == 1
    assert not (tmp_path / "quad.gif").exists()


def test_view_without_a_display_says_so_in_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    proc = _console("view", _tiny_obj(tmp_path), env=env)
    assert proc.returncode == 2
    assert stderr_lines(proc.stderr) == [
        "meshreducer: error: no display found (neither DISPLAY nor WAYLAND_DISPLAY is set): the viewer "
        "needs a desktop session; `meshreducer render` draws images without one"
    ]


@pytest.mark.parametrize(
    "args",
    [["reduce", "x.obj"], ["bogus"], ["info"], ["reduce", "x.obj", "-o", "y.obj", "--ratio", "abc"]],
)
def test_wrong_usage_is_one_line_and_status_2(args):
    proc = _console(*args)
    assert proc.returncode == 2
    lines = stderr_lines(proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("meshreducer: error: ") and " -h'" in lines[0], lines
