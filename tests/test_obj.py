"""Wavefront OBJ + MTL: one small file per edge case, round trips, bad input, the real corpus files."""

from __future__ import annotations

import logging
import random
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshreducer.errors import MeshFormatError
from meshreducer.io import load, obj, save
from meshreducer.io.mtl import read_mtl, split_texture_statement
from meshreducer.io.textures import find_file
from meshreducer.model import Mesh, Model

SQUARE = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
"""


def write(folder: Path, name: str, text: str | bytes) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8", newline="")
    else:
        path.write_bytes(text)
    return path


def corners(model: Model) -> np.ndarray:
    """(M, 3, 8) position, uv, normal of every triangle corner: vertex order does not matter."""
    m = model.mesh
    return np.concatenate([m.positions, m.uvs, m.normals], axis=1)[m.triangles]


def triangle_positions(model: Model) -> np.ndarray:
    return model.mesh.positions[model.mesh.triangles]


# ------------------------------------------------------------------------------------------ statements


def test_every_face_form(tmp_path):
    text = SQUARE + "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nvn 0 0 -1\n"
    text += "f 1 2 3\nf 1/1 2/2 3/3\nf 1//2 2//2 3//2\nf 1/1/1 2/2/1 3/3/1\n"
    m = obj.read(write(tmp_path, "forms.obj", text))
    assert m.mesh.triangle_count == 4
    c = corners(m)
    np.testing.assert_array_equal(c[:, :, :3], np.tile([[0, 0, 0], [1, 0, 0], [1, 1, 0]], (4, 1, 1)))
    np.testing.assert_array_equal(c[0, :, 3:5], 0)  # no vt: zeros
    np.testing.assert_array_equal(c[1, :, 3:5], [[0, 0], [1, 0], [1, 1]])
    np.testing.assert_array_equal(c[2, :, 5:], np.tile([0, 0, -1], (3, 1)))
    np.testing.assert_array_equal(c[3, :, 5:], np.tile([0, 0, 1], (3, 1)))
    np.testing.assert_array_equal(c[0, :, 5:], np.tile([0, 0, 1], (3, 1)))  # computed: ccw in xy
    # distinct (v, vt, vn) triplets: 3 per face form, all different
    assert m.mesh.vertex_count == 12


def test_negative_indices_count_from_the_elements_read_so_far(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.5 0.5\nf -3/-1 -2/-1 -1/-1\n"
    text += "v 5 0 0\nv 6 0 0\nv 5 1 0\nvt 0.25 0.75\nf -3/-1 -2/-1 -1/-1\nf 1 -2 -1\n"
    m = obj.read(write(tmp_path, "negative_indices.obj", text))
    p = triangle_positions(m)
    np.testing.assert_array_equal(p[0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(p[1], [[5, 0, 0], [6, 0, 0], [5, 1, 0]])
    np.testing.assert_array_equal(p[2], [[0, 0, 0], [6, 0, 0], [5, 1, 0]])
    np.testing.assert_array_equal(m.mesh.uvs[m.mesh.triangles[1]], [[0.25, 0.75]] * 3)


def test_positive_indices_may_point_further_down_the_file(tmp_path):
    m = obj.read(write(tmp_path, "faces_first.obj", "f 1 2 3\n" + SQUARE))
    np.testing.assert_array_equal(triangle_positions(m)[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])


def test_polygon_faces_become_fans(tmp_path):
    text = "v 0 0 0\nv 2 0 0\nv 3 1 0\nv 1 2 0\nv -1 1 0\nf 1 2 3 4 5\n"
    m = obj.read(write(tmp_path, "polygonfaces.obj", text))
    positions = np.array([[0, 0, 0], [2, 0, 0], [3, 1, 0], [1, 2, 0], [-1, 1, 0]], dtype=float)
    expected = positions[[[0, 1, 2], [0, 2, 3], [0, 3, 4]]]
    np.testing.assert_array_equal(triangle_positions(m), expected)


def test_continued_lines_crlf_tabs_comments_and_ignored_statements(tmp_path):
    text = (
        "# a comment\r\n"
        "o thing\r\n"
        "g group one\r\n"
        "s 1\r\n"
        "\r\n"
        "v\t0 0 0\r\n"
        "v 1 \\\r\n 0 0 # a trailing comment\r\n"
        "v 0 1 0\r\n"
        "s off\r\n"
        "f 1 \\\r\n2 \\\n 3\r\n"
        "   f\t1  3\t 2  \r\n"
    )
    m = obj.read(write(tmp_path, "crlf.obj", text))
    p = triangle_positions(m)
    np.testing.assert_array_equal(p[0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(p[1], [[0, 0, 0], [0, 1, 0], [1, 0, 0]])


def test_a_comment_or_blank_line_ending_in_a_backslash_does_not_swallow_the_next_line(tmp_path):
    text = "# C:\\models\\\nv 0 0 0\n  \\\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    assert obj.read(write(tmp_path, "c.obj", text)).mesh.triangle_count == 1


def test_vertex_colours_w_and_short_or_long_texture_coordinates(tmp_path):
    text = "v 0 0 0 1 0 0\nv 1 0 0 0 1 0 1\nv 0 1 0 0.5\nvt 0.25\nvt 0.5 0.75 0\nvt 1 1\n"
    text += "f 1/1 2/2 3/3\n"
    m = obj.read(write(tmp_path, "colours.obj", text))
    np.testing.assert_array_equal(triangle_positions(m)[0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.mesh.uvs[m.mesh.triangles[0]], [[0.25, 0], [0.5, 0.75], [1, 1]])


def test_numbers_are_read_exactly_as_python_reads_them(tmp_path):
    rng = random.Random(3)
    numbers = []
    for _ in range(3000):
        x = rng.uniform(-1, 1) * 10 ** rng.randint(-30, 30)
        numbers.append(
            rng.choice(
                [
                    repr(x),
                    f"{x:.6f}",
                    f"{x:.17g}",
                    f"{x:.3e}",
                    f"{x:.25f}",
                    f"{x:E}",
                    "-0",
                    "+.5",
                    "7.",
                    "1e0",
                ]
            )
        )
    numbers += ["0.000000000000000000001", "123456789012345678901234", "1.00000000000000000000", "4.9e-324"]
    while len(numbers) % 3:
        numbers.append("0")
    text = "".join(f"v {a} {b} {c}\n" for a, b, c in zip(*[iter(numbers)] * 3, strict=True))
    n = len(numbers) // 3
    text += "".join(f"f {i + 1} {i + 1} {i + 1}\n" for i in range(n))
    m = obj.read(write(tmp_path, "numbers.obj", text))
    expected = np.array([float(s) for s in numbers]).reshape(-1, 3)
    got = m.mesh.positions[m.mesh.triangles[:, 0]]
    np.testing.assert_array_equal(got.view(np.int64), expected.view(np.int64))  # bit for bit, -0 too


def test_corners_are_welded_by_index_triplet(tmp_path):
    text = SQUARE + "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 9 9\n"
    text += "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 3/5 4/4 1/1\n"  # the third face re-uses v3 with another uv
    m = obj.read(write(tmp_path, "weld.obj", text))
    assert m.mesh.vertex_count == 5
    assert m.mesh.unique_position_count() == 4
    # vertices follow the file's v order
    np.testing.assert_array_equal(m.mesh.positions[:, :2], [[0, 0], [1, 0], [1, 1], [1, 1], [0, 1]])


def test_missing_normals_are_computed_smooth_across_uv_seams(tmp_path):
    # a roof: two slopes at +-45 degrees meet at the ridge (v3, v4) with different uvs on each side;
    # a separate triangle carries a file normal that is not unit length
    text = "v 0 0 0\nv 1 0 0\nv 1 1 1\nv 0 1 1\nv 0 2 0\nv 1 2 0\nv 5 0 0\nv 6 0 0\nv 5 0 1\n"
    text += "vt 0 0\nvt 1 1\nvn 0 -3 0\n"
    text += "f 1/1 2/1 3/1 4/1\nf 4/2 3/2 6/2 5/2\nf 7//1 8//1 9//1\n"
    m = obj.read(write(tmp_path, "roof.obj", text))
    mesh = m.mesh
    ridge = np.flatnonzero(mesh.positions[:, 2] == 1)
    ridge = ridge[mesh.positions[ridge, 0] < 5]
    assert len(ridge) == 4  # two positions x two uvs
    np.testing.assert_allclose(mesh.normals[ridge], np.tile([0, 0, 1], (4, 1)), atol=1e-12)
    eaves = np.flatnonzero(
        (mesh.positions[:, 2] == 0) & (mesh.positions[:, 0] < 5) & (mesh.positions[:, 1] == 0)
    )
    np.testing.assert_allclose(mesh.normals[eaves], np.tile([0, -1, 1], (2, 1)) / np.sqrt(2), atol=1e-12)
    np.testing.assert_array_equal(mesh.normals[mesh.triangles[-1]], [[0, -1, 0]] * 3)


def test_model_fields(tmp_path):
    path = write(tmp_path, "t.obj", SQUARE + "f 1 2 3 4\n")
    m = obj.read(path)
    assert (m.format, m.up_axis, m.skeleton, m.source) == ("obj", "y", None, path)
    assert m.mesh.bone_ids is None and m.mesh.bone_weights is None
    m.mesh.validate()
    upper = write(tmp_path, "T.OBJ", SQUARE + "f 1 2 3 4\n")
    assert load(upper).mesh.triangle_count == 2


# ------------------------------------------------------------------------------------------- materials


def test_faces_before_usemtl_get_a_default_material_and_undefined_ones_an_entry(tmp_path, caplog):
    write(tmp_path, "m.mtl", "newmtl red\nKd 1 0 0\n")
    text = (
        "mtllib m.mtl\n"
        + SQUARE
        + "f 1 2 3\nusemtl red\nf 1 3 4\nusemtl ghost\nf 2 3 4\nusemtl red\nf 4 3 2\n"
    )
    with caplog.at_level(logging.WARNING):
        m = obj.read(write(tmp_path, "m.obj", text))
    names = [mat.name for mat in m.materials]
    assert names == ["red", "default", "ghost"]
    assert [names[i] for i in m.mesh.material_ids] == ["default", "red", "ghost", "red"]
    assert m.materials[0].diffuse == (1.0, 0.0, 0.0)
    assert "m.obj:9: material 'ghost'" in caplog.text


def test_several_material_libraries_and_names_with_spaces(tmp_path):
    write(tmp_path, "a.mtl", "newmtl a\nKd 0.1 0.2 0.3\n")
    write(tmp_path, "b.mtl", "newmtl b\n")
    write(tmp_path, "my lib.mtl", "newmtl c d\nKd 0.5\n")
    text = "mtllib a.mtl b.mtl\nmtllib my lib.mtl\n" + SQUARE
    text += "usemtl a\nf 1 2 3\nusemtl b\nf 1 3 4\nusemtl c d\nf 1 2 4\n"
    m = obj.read(write(tmp_path, "libs.obj", text))
    assert [mat.name for mat in m.materials] == ["a", "b", "c d"]
    assert m.materials[2].diffuse == (0.5, 0.5, 0.5)
    assert list(m.mesh.material_ids) == [0, 1, 2]


def test_missing_material_library_is_a_warning(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        m = obj.read(write(tmp_path, "x.obj", "mtllib nothere.mtl\n" + SQUARE + "usemtl q\nf 1 2 3\n"))
    assert "nothere.mtl" in caplog.text
    assert [mat.name for mat in m.materials] == ["q"]


@pytest.mark.parametrize(
    ("arguments", "name", "options"),
    [
        ("tex.png", "tex.png", {}),
        ("-bm 1 bump.png", "bump.png", {"-bm": ["1"]}),
        ("House-UV-Normals.png -bm 1", "House-UV-Normals.png", {"-bm": ["1"]}),
        (
            "-s 1 1 1 -o 0.5 my texture file.png",
            "my texture file.png",
            {"-s": ["1", "1", "1"], "-o": ["0.5"]},
        ),
        ("-s 2 2 tex.png", "tex.png", {"-s": ["2", "2"]}),
        ("-clamp on -blendu off -blendv on tex.png", "tex.png", {"-clamp": ["on"], "-blendu": ["off"]}),
        ("-mm 0 1 -t 0.1 0.2 0.3 t.png -texres 512", "t.png", {"-mm": ["0", "1"], "-texres": ["512"]}),
        (
            "-imfchan r -type sphere -boost 2 -cc on refl.png",
            "refl.png",
            {"-imfchan": ["r"], "-type": ["sphere"]},
        ),
        ("-o 1 2.png", "2.png", {"-o": ["1"]}),  # 2.png is not a number: the file name
    ],
)
def test_texture_statement_options(arguments, name, options):
    got_name, got_options = split_texture_statement(arguments)
    assert got_name == name
    for key, value in options.items():
        assert got_options[key] == value


def test_textures_are_found_relative_to_the_mtl_case_insensitively(tmp_path, caplog):
    (tmp_path / "mats" / "Tex").mkdir(parents=True)
    (tmp_path / "mats" / "Tex" / "Wood Floor.PNG").write_bytes(b"png")
    (tmp_path / "mats" / "stone.jpg").write_bytes(b"jpg")
    (tmp_path / "mats" / "metal.tga").write_bytes(b"tga")
    mtl = (
        "newmtl wood\nKd 0.1 0.1 0.1\nmap_Kd -s 1 1 1 tex/wood floor.png\n"
        "newmtl stone\nmmap_Kd C:\\Users\\artist\\STONE.JPG\n"
        "newmtl metal\nmap_Kd -bm 1 .\\metal.tga -clamp on\nmmap_Kd stone.jpg\n"
        "newmtl lost\nKd 0.2 0.3 0.4\nmap_Kd lost.png\n"
    )
    write(tmp_path, "mats/lib.mtl", mtl)
    text = "mtllib mats/lib.mtl\n" + SQUARE + "usemtl wood\nf 1 2 3\nusemtl lost\nf 1 3 4\n"
    with caplog.at_level(logging.WARNING):
        m = obj.read(write(tmp_path, "house.obj", text))
    by_name = {mat.name: mat for mat in m.materials}
    assert by_name["wood"].texture == tmp_path / "mats" / "Tex" / "Wood Floor.PNG"
    assert by_name["wood"].texture_name == "tex/wood floor.png"
    assert by_name["stone"].texture == tmp_path / "mats" / "stone.jpg"
    assert by_name["metal"].texture == tmp_path / "mats" / "metal.tga"  # map_Kd wins over mmap_Kd
    lost = by_name["lost"]
    assert lost.texture is None and lost.texture_name == "lost.png" and lost.diffuse == (0.2, 0.3, 0.4)
    assert "lost.png" in caplog.text
    assert not lost.texture_found


def test_find_file_needs_an_existing_file(tmp_path):
    (tmp_path / "sub").mkdir()
    assert find_file("sub", [tmp_path]) is None
    assert find_file("", [tmp_path]) is None
    assert find_file("missing.png", [tmp_path]) is None


def test_find_file_tries_every_form_where_it_points_before_the_base_name(tmp_path):
    # SMD material lines are looked up with studiomdl's image extensions; "sub/skin.tga" means the
    # sub folder's skin.bmp before a skin.tga beside the model.
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "skin.bmp").write_bytes(b"image")
    (tmp_path / "skin.tga").write_bytes(b"image")
    extensions = (".bmp", ".tga", ".png", ".jpg")
    assert find_file("sub/skin.tga", [tmp_path], extensions) == tmp_path / "sub" / "skin.bmp"
    assert find_file("sub/skin.tga", [tmp_path]) == tmp_path / "skin.tga"  # no extensions: the base name
    assert find_file('"SUB\\Skin"', [tmp_path], extensions) == tmp_path / "sub" / "skin.bmp"


def test_broken_mtl_lines_are_warnings(tmp_path, caplog):
    path = write(tmp_path, "bad.mtl", "Kd 1 1 1\nnewmtl a\nKd x y z\nKd 1 nan 1\nmap_Kd -bm 1\nnewmtl a\n")
    with caplog.at_level(logging.WARNING):
        materials = read_mtl(path)
    assert [m.name for m in materials] == ["a"]
    assert "bad.mtl:3" in caplog.text and "bad.mtl:1" in caplog.text


# ----------------------------------------------------------------------------------------------- writing


def textured_model(tmp_path: Path) -> Model:
    (tmp_path / "src" / "img").mkdir(parents=True)
    (tmp_path / "src" / "img" / "wood.png").write_bytes(b"wood")
    write(
        tmp_path,
        "src/a.mtl",
        "newmtl wood\nKd 0.3 0.2 0.1\nmap_Kd img/wood.png\nnewmtl plain\nKd 0.9 0.9 0.9\n",
    )
    text = (
        "mtllib a.mtl\n"
        + SQUARE
        + "v 0.1234567890123 1e-300 -7.25e12\nvt 0 0\nvt 1 0\nvt 0.3333333333333333 1\n"
    )
    text += "vn 0 0 1\nusemtl wood\nf 1/1 2/2 3/3 4/1\nusemtl plain\nf 1/1/1 5/3/1 2/2/1\nusemtl wood\nf 5/1 3/2 4/3\n"
    return obj.read(write(tmp_path, "src/model.obj", text))


def test_round_trip_keeps_every_corner_and_material(tmp_path):
    model = textured_model(tmp_path)
    out = tmp_path / "out" / "copy.obj"
    out.parent.mkdir()
    obj.write(model, out)
    assert (tmp_path / "out" / "copy.mtl").is_file()
    back = obj.read(out)
    order = np.argsort(model.mesh.material_ids, kind="stable")  # the writer groups by material
    np.testing.assert_allclose(corners(back), corners(model)[order], rtol=1e-6, atol=0)
    np.testing.assert_array_equal(corners(back), corners(model)[order])  # shortest repr: exact
    assert [m.name for m in back.materials] == ["wood", "plain"]
    assert back.materials[0].texture == (tmp_path / "src" / "img" / "wood.png")
    assert back.materials[0].diffuse == (0.3, 0.2, 0.1)
    names = [m.name for m in model.materials]
    assert [names[i] for i in model.mesh.material_ids[order]] == [
        [m.name for m in back.materials][i] for i in back.mesh.material_ids
    ]
    text = out.read_text()
    assert text.count("usemtl") == 2 and "mtllib copy.mtl" in text
    assert "../src/img/wood.png" in (tmp_path / "out" / "copy.mtl").read_text()


def test_copy_textures_puts_them_beside_the_written_file(tmp_path):
    model = textured_model(tmp_path)
    out = tmp_path / "out" / "lod.obj"
    out.parent.mkdir()
    save(model, out, copy_textures=True)
    assert (tmp_path / "out" / "wood.png").read_bytes() == b"wood"
    assert obj.read(out).materials[0].texture == tmp_path / "out" / "wood.png"


def test_writing_a_skinned_model_drops_the_skin(tmp_path):
    model = textured_model(tmp_path)
    n = model.mesh.vertex_count
    model.mesh.bone_ids = np.zeros((n, 1), np.int32)
    model.mesh.bone_weights = np.ones((n, 1))
    out = tmp_path / "skinned.obj"
    obj.write(model, out)
    back = obj.read(out)
    assert back.mesh.bone_ids is None and back.mesh.triangle_count == model.mesh.triangle_count


def test_a_model_without_materials_or_uvs_writes_plain_faces(tmp_path):
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    mesh = Mesh(p, np.tile([0, 0, 1.0], (3, 1)), np.zeros((3, 2)), np.array([[0, 1, 2]]), np.zeros(1))
    out = tmp_path / "plain.obj"
    obj.write(Model(mesh), out)
    text = out.read_text()
    assert "f 1//1 2//1 3//1" in text and "mtllib" not in text and "vt" not in text
    assert not (tmp_path / "plain.mtl").exists()
    back = obj.read(out)
    np.testing.assert_array_equal(corners(back), corners(Model(mesh)))


def test_cannot_write_what_cannot_be_read_back(tmp_path):
    with pytest.raises(MeshFormatError, match="without triangles"):
        obj.write(Model(Mesh.empty()), tmp_path / "e.obj")
    p = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]])
    mesh = Mesh(p, np.tile([0, 0, 1.0], (3, 1)), np.zeros((3, 2)), np.array([[0, 1, 2]]), np.zeros(1))
    with pytest.raises(MeshFormatError, match="non-finite"):
        obj.write(Model(mesh), tmp_path / "nan.obj")


def test_a_failed_write_leaves_the_existing_files_whole(tmp_path, monkeypatch):
    model = textured_model(tmp_path)
    out = tmp_path / "keep.obj"
    out.write_text("old obj")
    (tmp_path / "keep.mtl").write_text("old mtl")
    calls = {"n": 0}
    real = obj._write_rows

    def failing(f, row_format, rows):
        calls["n"] += 1
        if calls["n"] == 2:  # after the v lines went out
            raise OSError("disk full")
        real(f, row_format, rows)

    monkeypatch.setattr(obj, "_write_rows", failing)
    with pytest.raises(OSError, match="disk full"):
        obj.write(model, out)
    assert out.read_text() == "old obj"
    assert (tmp_path / "keep.mtl").read_text() == "old mtl"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


# ------------------------------------------------------------------------------------------- bad input

GOOD = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\n"


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        ("", 1, "no faces"),
        ("# only a comment\nv 1 2 3\n\n", 3, "no faces"),
        (GOOD + "f 0 1 2\n", 7, "index 0"),
        (GOOD + "f 1 2 4\n", 7, "out of range"),
        (GOOD + "f 1 2 -4\n", 7, "out of range"),
        ("v 0 0 0\nv 1 0 0\nf 1 2 -3\nv 0 1 0\n", 3, "out of range"),  # relative: counts so far
        (GOOD + "f 1 2\n", 7, "at least 3"),
        (GOOD + "f\n", 7, "at least 3"),
        (GOOD + "v 1 nan 0\n", 7, "non-finite"),
        (GOOD + "v 1 0 -inf\n", 7, "non-finite"),
        (GOOD + "v 1 0 1e999\n", 7, "infinity"),
        (GOOD + "vn 1e400 0 0\n", 7, "infinity"),
        (GOOD + "v 1 0 1.2.3\n", 7, "malformed number"),
        (GOOD + "v 1 0x10 0\n", 7, "malformed number"),
        (GOOD + "v 1 0\n", 7, "at least 3"),
        (GOOD + "vt\n", 7, "at least 1"),
        (GOOD + "f 1/2 2/1 3/1\n", 7, "texture coordinate out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n", 4, "has none"),
        (GOOD + "f 1//2 2 3\n", 7, "normal out of range"),
        (GOOD + "f 1/1/1/1 2 3\n", 7, "malformed face corner"),
        (GOOD + "f 1/x 2 3\n", 7, "texture coordinate index 'x' is not an integer"),
        (GOOD + "f 1/1/1/1 2 3\n", 7, "it has 4 fields"),
        (GOOD + "f /1 2 3\n", 7, "its vertex index is missing"),
        (GOOD + "v 1 abc 0 0.5 0.5 0.5\n", 7, "'abc' as the y of a 'v' statement"),
        (GOOD + "v 1 nan 0\n", 7, "values after them (w, a vertex colour) are not read"),
        (GOOD + "v 1 0 1e300\n", 7, "vertex coordinate 1e+300 is too large"),
        (GOOD + "v -2e154 0 0\n", 7, "up to ±1e+150"),
        (GOOD + "f a b c\n", 7, "malformed face corner"),
        (GOOD + "f 1 \\\n 2 \\\n 0\nf 1 2 3\n", 7, "index 0"),  # the line the statement starts on
        ("v 0 0 q\\\n 1\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", 1, "malformed number"),
        (GOOD + "3.5 2\n", 7, "not an OBJ statement"),
        (GOOD + "v 1 2 3\x00\n", 7, "binary"),
    ],
)
def test_bad_input_names_file_and_line(tmp_path, text, line, reason):
    path = write(tmp_path, "broken.obj", text)
    with pytest.raises(MeshFormatError) as info:
        obj.read(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: "), message
    assert reason in message
    assert info.value.line == line


@pytest.mark.parametrize("kind", ["random", "zip", "latin1", "utf16"])
def test_files_that_are_no_obj(tmp_path, kind):
    if kind == "random":
        data = bytes(random.Random(1).randrange(256) for _ in range(4096))
    elif kind == "zip":
        zpath = tmp_path / "a.zip"
        with zipfile.ZipFile(zpath, "w") as z:
            z.writestr("model.obj", GOOD)
        data = zpath.read_bytes()
    elif kind == "latin1":
        data = "¿Qué es esto? Ñandú\n".encode("latin-1") * 5
    else:
        data = GOOD.encode("utf-16-le")  # no byte order mark (with one, the file is read)
    path = write(tmp_path, "model.obj", data)
    with pytest.raises(MeshFormatError) as info:
        obj.read(path)
    assert str(path) in str(info.value) and info.value.line is not None and info.value.line >= 1
    if kind == "utf16":
        assert "UTF-16-LE text without a byte order mark" in str(info.value)


def test_unknown_statements_are_warned_about_once(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        m = obj.read(write(tmp_path, "u.obj", GOOD + "foo 1\nfoo 2\nl 1 2\nmg 1\n"))
    assert m.mesh.triangle_count == 1
    assert caplog.text.count("'foo'") == 1 and "'l'" in caplog.text and "'mg'" not in caplog.text


def test_a_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(MeshFormatError, match="cannot read"):
        obj.read(tmp_path / "nope.obj")


VALID = (
    b"mtllib m.mtl\n# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 0.5 0.5 0.5\nvt 0 0\nvt 1 0\nvt 1 1\n"
    b"vn 0 0 1\ng box\nusemtl red\nf 1/1/1 2/2/1 3/3/1\nf -4/-3/-1 -2/-1/-1 -1/-1/-1\n"
    b"s 1\nf 1//1 2//1 3//1 4//1\nf 1 2 \\\n 4\nusemtl blue\nf 4/1 3/2 2/3\n"
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_files_load_or_raise_the_format_error(tmp_path, data):
    text = bytearray(VALID)
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(
            st.sampled_from(["flip", "byte", "truncate", "delete_line", "duplicate_line", "insert"])
        )
        if not text:
            break
        i = data.draw(st.integers(0, len(text) - 1))
        lines = bytes(text).split(b"\n")
        k = data.draw(st.integers(0, len(lines) - 1))
        if op == "flip":
            text[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "byte":
            text[i] = data.draw(st.integers(0, 255))
        elif op == "truncate":
            del text[i:]
        elif op == "delete_line":
            text = bytearray(b"\n".join(lines[:k] + lines[k + 1 :]))
        elif op == "duplicate_line":
            text = bytearray(b"\n".join(lines[: k + 1] + lines[k:]))
        else:
            text[i:i] = data.draw(
                st.sampled_from([b"-", b"/", b"0", b"\\", b"\r", b"\t", b" ", b"#", b"e9", b"."])
            )
    path = tmp_path / "mutant.obj"
    path.write_bytes(bytes(text))
    (tmp_path / "m.mtl").write_text("newmtl red\nKd 1 0 0\n")
    try:
        model = obj.read(path)
    except MeshFormatError as exc:
        assert exc.path == str(path) and exc.line is not None and exc.line >= 1
        return
    model.mesh.validate()
    assert np.isfinite(model.mesh.positions).all()
    assert np.allclose(np.linalg.norm(model.mesh.normals, axis=1), 1.0)


# ---------------------------------------------------------------------------------------------- corpus


def test_corpus_cottage(corpus, caplog):
    with caplog.at_level(logging.WARNING):
        m = obj.read(corpus / "obj-cottage" / "cottage.obj")
    mesh = m.mesh
    assert mesh.triangle_count == 8688
    assert mesh.vertex_count == 6823  # distinct v/vt/vn triplets
    # The file has 4,362 `v` statements (the README's "positions"); two of them hold the same
    # numbers (2.977777 2.894263 -5.021852), so 4,361 positions are distinct by value.
    assert mesh.unique_position_count() == 4361
    assert [mat.name for mat in m.materials] == ["House:blinn3SG", "House:blinn4SG", "blinn1SG"]
    assert all(mat.texture is None for mat in m.materials)
    assert [mat.texture_name for mat in m.materials] == ["House-diff.png", "tramy-UVout.png", None]
    assert m.materials[2].diffuse == (0.6, 0.6, 0.6)
    lo, hi = mesh.bbox()
    np.testing.assert_allclose(lo, [-3.4652, 0.0054, -5.4986], atol=1e-4)
    np.testing.assert_allclose(hi, [6.0193, 5.9007, 5.4986], atol=1e-4)
    assert "House-diff.png" in caplog.text
    mesh.validate()


def test_corpus_cottage_position_statements(corpus):
    text = (corpus / "obj-cottage" / "cottage.obj").read_text()
    assert sum(line.startswith("v ") for line in text.splitlines()) == 4362


def test_corpus_bunny_against_trimesh(corpus):
    trimesh = pytest.importorskip("trimesh")
    path = corpus / "bunny" / "bunny.obj"
    m = obj.read(path)
    assert m.mesh.triangle_count == 56172
    assert m.mesh.vertex_count == 28088
    peer = trimesh.load(path, force="mesh", process=False)
    assert len(peer.faces) == m.mesh.triangle_count
    np.testing.assert_allclose(np.sort(m.mesh.positions, axis=0), np.sort(peer.vertices, axis=0), atol=1e-6)


def test_corpus_cottage_round_trip(corpus, tmp_path):
    m = obj.read(corpus / "obj-cottage" / "cottage.obj")
    out = tmp_path / "cottage.obj"
    obj.write(m, out)
    back = obj.read(out)
    order = np.argsort(m.mesh.material_ids, kind="stable")
    np.testing.assert_array_equal(corners(back), corners(m)[order])
    assert [x.texture_name for x in back.materials] == [x.texture_name for x in m.materials]


def test_byte_order_mark_and_classic_mac_line_ends(tmp_path):
    text = ("\ufeff" + SQUARE + "f 1 2 3\n").replace("\n", "\r")
    m = obj.read(write(tmp_path, "mac.obj", text))
    np.testing.assert_array_equal(triangle_positions(m)[0], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])


def test_latin1_material_names_are_read_with_a_warning(tmp_path, caplog):
    write(tmp_path, "h.mtl", "newmtl fém\nKd 0.5 0.5 0.5\n".encode("latin-1"))
    data = ("mtllib h.mtl\n" + SQUARE + "usemtl fém\nf 1 2 3\n").encode("latin-1")
    with caplog.at_level(logging.WARNING):
        m = obj.read(write(tmp_path, "h.obj", data))
    assert [mat.name for mat in m.materials] == ["fém"]
    assert m.materials[0].diffuse == (0.5, 0.5, 0.5)
    assert "Latin-1" in caplog.text


# ------------------------------------------------------------------- what other readers take (issue 15)


@pytest.mark.parametrize("codec", ["utf-8-sig", "utf-16", "utf-16-le", "utf-16-be", "utf-32"])
def test_unicode_files_with_a_byte_order_mark_are_read(tmp_path, codec):
    mtl = "newmtl fém\nKd 0.25 0.5 0.75\nmap_Kd fa.png\n"
    obj_text = "# modèle\nmtllib h.mtl\n" + SQUARE + "usemtl fém\nf 1 2 3\nf 1 3 4\n"
    bom = {"utf-16-le": "\ufeff", "utf-16-be": "\ufeff"}.get(codec, "")  # the plain codecs add none
    write(tmp_path, "h.mtl", (bom + mtl).encode(codec))
    write(tmp_path, "fa.png", b"png")
    m = obj.read(write(tmp_path, "h.obj", (bom + obj_text).encode(codec)))
    assert m.mesh.triangle_count == 2
    assert [mat.name for mat in m.materials] == ["fém"]
    assert m.materials[0].diffuse == (0.25, 0.5, 0.75) and m.materials[0].texture == tmp_path / "fa.png"


def test_an_error_in_a_utf16_file_names_its_line(tmp_path):
    path = write(tmp_path, "e.obj", ("\ufeff" + GOOD + "f 1 2 9\n").encode("utf-16-le"))
    with pytest.raises(MeshFormatError, match="out of range") as info:
        obj.read(path)
    assert info.value.line == 7


@pytest.mark.parametrize("codec", ["utf-16-le", "utf-16-be"])
def test_utf16_without_a_byte_order_mark_is_named_in_the_error(tmp_path, codec, caplog):
    path = write(tmp_path, "n.obj", GOOD.encode(codec))
    with pytest.raises(MeshFormatError, match=f"{codec.upper()} text without a byte order mark"):
        obj.read(path)
    write(tmp_path, "n.mtl", "newmtl red\nKd 1 0 0\n".encode(codec))
    with caplog.at_level(logging.WARNING):
        materials = read_mtl(tmp_path / "n.mtl")
    assert [(m.name, m.diffuse) for m in materials] == [("red", (1.0, 0.0, 0.0))]
    assert f"{codec.upper()} text without a byte order mark" in caplog.text


def test_vertex_colour_columns_are_not_read(tmp_path):
    text = "v 0 0 0 nan nan nan\nv 1 0 0 NaN 0.5 inf\nv 0 1 0 0.1 0.2 0.3 junk\nf 1 2 3\n"
    m = obj.read(write(tmp_path, "c.obj", text))
    np.testing.assert_array_equal(triangle_positions(m)[0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize(
    ("faces", "same_as"),
    [
        ("f 1// 2// 3//", "f 1 2 3"),
        ("f 1/ 2/ 3/", "f 1 2 3"),
        ("f 1/1/ 2/2/ 3/1/", "f 1/1 2/2 3/1"),
        ("f 1//1 2// 3/2/", "f 1//1 2 3/2"),
    ],
)
def test_empty_trailing_corner_fields_are_no_field(tmp_path, faces, same_as):
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 1\nvn 0 0 1\n"
    got = obj.read(write(tmp_path, "a.obj", head + faces + "\n"))
    want = obj.read(write(tmp_path, "b.obj", head + same_as + "\n"))
    np.testing.assert_array_equal(corners(got), corners(want))


def test_huge_coordinates_are_refused_without_a_numpy_warning(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for text, line in [
            (GOOD + "v 0 0 1e300\n", 7),
            ("v 1.5e154 0 0\n" + GOOD, 1),
            (GOOD.replace("v 1 0 0", "v 1 -3.4e200 0"), 2),
        ]:
            with pytest.raises(MeshFormatError, match="too large") as info:
                obj.read(write(tmp_path, "h.obj", text))
            assert info.value.line == line
        # the largest accepted, and a huge normal (a direction): read, no overflow
        m = obj.read(write(tmp_path, "ok.obj", GOOD.replace("v 1 0 0", "v 1e150 0 0") + "vn 1e300 0 1e300\n"))
        assert m.mesh.positions.max() == 1e150 and np.isfinite(m.mesh.diagonal())
        m = obj.read(write(tmp_path, "n.obj", GOOD.replace("vn 0 0 1", "vn 1e300 0 0")))
        np.testing.assert_array_equal(m.mesh.normals, [[1, 0, 0]] * 3)


RICH_MTL = """\
# a Blender-style library
newmtl wood
Ns 225.000000
Ka 1.000000 1.000000 1.000000
Kd 0.3 0.2 0.1
Ks 0.500000 0.500000 0.500000
Ke 0.000000 0.000000 0.000000
Ni 1.450000
d 1.000000
illum 2
map_Kd img/wood.png
mmap_Kd img/wood.png
map_Bump -bm 0.5 img/wood bump.png
map_Ks missing.png
Tr 0.0
"""


def test_mtl_statements_we_do_not_use_are_written_back(tmp_path):
    (tmp_path / "src" / "img").mkdir(parents=True)
    (tmp_path / "src" / "img" / "wood.png").write_bytes(b"wood")
    (tmp_path / "src" / "img" / "wood bump.png").write_bytes(b"bump")
    write(tmp_path, "src/a.mtl", RICH_MTL)
    model = obj.read(write(tmp_path, "src/m.obj", "mtllib a.mtl\n" + SQUARE + "usemtl wood\nf 1 2 3\n"))
    kept = [
        "Ns 225.000000",
        "Ka 1.000000 1.000000 1.000000",
        "Ks 0.500000 0.500000 0.500000",
        "Ke 0.000000 0.000000 0.000000",
        "Ni 1.450000",
        "d 1.000000",
        "illum 2",
        "map_Bump -bm 0.5 img/wood bump.png",
        "map_Ks missing.png",
        "Tr 0.0",
    ]
    assert model.materials[0].extra_mtl == kept

    out = tmp_path / "out" / "lod.obj"
    out.parent.mkdir()
    obj.write(model, out)
    text = (tmp_path / "out" / "lod.mtl").read_text()
    lines = text.splitlines()
    at = lines.index("newmtl wood")
    assert lines[at : at + 3] == ["newmtl wood", "Kd 0.3 0.2 0.1", "map_Kd ../src/img/wood.png"]
    # after the statements the writer makes, the others as the file wrote them; texture files named
    # relative to the written MTL; map_Kd (and its mmap_Kd misspelling) once
    assert lines[at + 3 :] == [*kept[:7], "map_Bump -bm 0.5 ../src/img/wood bump.png", *kept[8:]]
    assert text.lower().count("map_kd") == 1
    back = obj.read(out)
    assert back.materials[0].extra_mtl == lines[at + 3 :]
    assert back.materials[0].extra_textures == {
        "../src/img/wood bump.png": tmp_path / "src/img/wood bump.png"
    }

    obj.write(model, tmp_path / "out" / "copied.obj", copy_textures=True)
    text = (tmp_path / "out" / "copied.mtl").read_text()
    assert "map_Kd wood.png\n" in text and "map_Bump -bm 0.5 wood bump.png\n" in text
    assert (tmp_path / "out" / "wood bump.png").read_bytes() == b"bump"


def test_textures_of_materials_without_triangles_are_not_copied(tmp_path):
    model = textured_model(tmp_path)
    model.mesh.material_ids[:] = 1  # every triangle "plain": "wood" (with the texture) has none left
    out = tmp_path / "out" / "lod.obj"
    out.parent.mkdir()
    obj.write(model, out, copy_textures=True)
    assert not (tmp_path / "out" / "wood.png").exists()
    assert "map_Kd ../src/img/wood.png" in (tmp_path / "out" / "lod.mtl").read_text()


def test_copied_textures_never_replace_a_different_file(tmp_path, caplog):
    model = textured_model(tmp_path)
    out = tmp_path / "out" / "lod.obj"
    out.parent.mkdir()
    (tmp_path / "out" / "wood.png").write_bytes(b"someone else's wood")
    with caplog.at_level(logging.WARNING):
        obj.write(model, out, copy_textures=True)
    assert (tmp_path / "out" / "wood.png").read_bytes() == b"someone else's wood"
    assert (tmp_path / "out" / "wood_1.png").read_bytes() == b"wood"
    assert "map_Kd wood_1.png" in (tmp_path / "out" / "lod.mtl").read_text()
    assert "wood.png already exists with other content" in caplog.text
    assert obj.read(out).materials[0].texture == tmp_path / "out" / "wood_1.png"
