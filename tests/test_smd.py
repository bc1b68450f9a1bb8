"""SMD reader and writer: tiny hand-written files with exact expectations, bad input, round trips,
a mutation fuzz test, and the real corpus files against the counts in its README."""

from __future__ import annotations

import io
import logging
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshreducer import load
from meshreducer.errors import MeshFormatError
from meshreducer.io import smd
from meshreducer.model import Animation, Material, Mesh, Model, Skeleton

# Two triangles sharing an edge (corners 1-2 of the first = corners 0-2 of the second):
#
#   (0,1,0) 1 ---- 3 (1,1,1)
#           | \    |
#           |  \   |
#   (0,0,0) 0 ---- 2 (1,0,1)
GOLDSRC = """version 1
nodes
0 "root" -1
1 "arm bone" 0
end
skeleton
time 0
0 0.5 0 0 0 0 0
1 1 2 3 0.1 0.2 1.5
end
triangles
skin.bmp
0 0 0 0 0 0 1 0 0
0 0 1 0 0 0 1 0 1
1 1 0 1 0 0 1 1 0
skin.bmp
0 0 1 0 0 0 1 0 1
1 1 1 1 0 0 1 1 1
1 1 0 1 0 0 1 1 0
end
"""

NODES = """version 1
nodes
0 "root" -1
1 "b1" 0
2 "b2" 0
end
skeleton
time 0
0 0 0 0 0 0 0
1 0 0 0 0 0 0
2 0 0 0 0 0 0
end
"""


def source_file(*vertex_lines: str) -> str:
    """A Source SMD with one triangle per three vertex lines, on the 3-bone skeleton of NODES."""
    body = []
    for i in range(0, len(vertex_lines), 3):
        body.append("mat")
        body.extend(vertex_lines[i : i + 3])
    return NODES + "triangles\n" + "\n".join(body) + "\nend\n"


def put(tmp_path: Path, text: str | bytes, name: str = "model.smd") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


# ---------------------------------------------------------------------------------------------------
# Reading hand-written files


def test_goldsrc_tiny(tmp_path):
    m = smd.read(put(tmp_path, GOLDSRC))
    assert m.format == "smd-goldsrc" and m.up_axis == "z"
    mesh = m.mesh
    np.testing.assert_array_equal(mesh.positions, [[0, 0, 0], [0, 1, 0], [1, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(mesh.uvs, [[0, 0], [0, 1], [1, 0], [1, 1]])
    np.testing.assert_array_equal(mesh.normals[:, 2], [1, 1, 1, 1])
    np.testing.assert_array_equal(mesh.bone_ids, [[0], [0], [1], [1]])
    np.testing.assert_array_equal(mesh.bone_weights, np.ones((4, 1)))
    np.testing.assert_array_equal(mesh.material_ids, [0, 0])
    assert [x.name for x in m.materials] == ["skin.bmp"]
    assert m.materials[0].texture is None and m.materials[0].texture_name == "skin.bmp"
    assert m.skeleton.names == ["root", "arm bone"]
    np.testing.assert_array_equal(m.skeleton.parents, [-1, 0])
    np.testing.assert_array_equal(m.skeleton.translations, [[0.5, 0, 0], [1, 2, 3]])
    np.testing.assert_array_equal(m.skeleton.rotations, [[0, 0, 0], [0.1, 0.2, 1.5]])
    assert m.animations == []


def test_source_links_merge_rescale_and_order(tmp_path):
    text = source_file(
        "0 0 0 0 0 0 1 0 0 2 1 0.2 2 0.4",  # sum 0.6: rescaled to 1/3, 2/3; heaviest (bone 2) first
        "0 1 0 0 0 0 1 0 0 0",  # count 0: the parent bone, weight 1
        "2 0 1 0 0 0 1 0 0 3 1 0.25 1 0.25 0 0.5",  # bone 1 twice: merged into 0.5, tie broken by id
        "0 0 0 0 0 0 1 0 0 2 1 0 2 0",  # sum 0: shared equally
        "1 5 0 0 0 0 1 0 0 1 2 1",  # the link overrides the parent column
        "1 6 0 0 0 0 1 0 0",  # GoldSrc form in a Source file: the parent bone
    )
    m = smd.read(put(tmp_path, text))
    assert m.format == "smd-source"
    mesh = m.mesh
    assert mesh.influences == 2  # the largest count after merging (3 listed, 2 distinct)
    np.testing.assert_array_equal(mesh.bone_ids, [[2, 1], [0, 0], [0, 1], [1, 2], [2, 0], [1, 0]])
    np.testing.assert_allclose(
        mesh.bone_weights, [[2 / 3, 1 / 3], [1, 0], [0.5, 0.5], [0.5, 0.5], [1, 0], [1, 0]], rtol=1e-15
    )
    np.testing.assert_allclose(mesh.bone_weights.sum(axis=1), 1.0)


def test_long_and_exponent_numbers_read_exactly(tmp_path):
    tokens = ["20.409191213851827", "-2.3193237764418946", "1e-320", "123456789012345678901", "7.5E+30"]
    line = f"0 {tokens[0]} {tokens[1]} {tokens[2]} {tokens[3]} {tokens[4]} 1 0.30000000000000004 0"
    m = smd.read(put(tmp_path, source_file(line, TRI, TRI)))
    expected = [float(t) for t in tokens]
    np.testing.assert_array_equal(m.mesh.positions[0], expected[:3])
    np.testing.assert_array_equal(m.mesh.normals[0], [*expected[3:], 1.0])
    assert m.mesh.uvs[0, 0] == 0.30000000000000004


def test_nineteen_digit_numbers_do_not_overflow(tmp_path):
    # The SMD parser once took 19 digits into an int64: 9999999999999999999 wrapped round to
    # -8.4e18 (and passed as exact); the shared parser (`_numbers`) takes 18 and re-reads the rest.
    tokens = ["9999999999999999999", "09289090353307920.424", "999999999999999999", "9007199254740993"]
    line = f"0 {tokens[0]} {tokens[1]} {tokens[2]} 0 0 1 0 0 1 0 {tokens[0]}"
    m = smd.read(put(tmp_path, source_file(line, f"0 {tokens[3]} 0 0 0 0 1 0 0", TRI)))
    np.testing.assert_array_equal(m.mesh.positions[0], [float(t) for t in tokens[:3]])
    assert m.mesh.positions[1, 0] == float(tokens[3])
    np.testing.assert_array_equal(m.mesh.bone_weights[:, 0], 1.0)  # a weight, not a negative one


_DECIMAL = st.builds(
    lambda sign, whole, frac, exp: sign + whole + frac + exp,
    st.sampled_from(["", "-", "+"]),
    st.text("0123456789", max_size=22),
    st.none().map(lambda _: "") | st.text("0123456789", max_size=22).map(lambda d: "." + d),
    st.none().map(lambda _: "")
    | st.tuples(st.sampled_from("eE"), st.sampled_from(["", "-", "+"]), st.integers(0, 400)).map(
        lambda t: f"{t[0]}{t[1]}{t[2]}"
    ),
).filter(lambda t: any(c.isdigit() for c in t.split("e")[0].split("E")[0]))


@settings(max_examples=500, deadline=None)
@given(_DECIMAL)
def test_the_shared_number_parser_agrees_with_python(text):
    # `_numbers`, used by both scanners: EXACT means float()'s double bit for bit, in both entry points;
    # INEXACT (re-read by the callers) an approximation of it.
    from meshreducer.io import _numbers

    buf = np.frombuffer(text.encode(), np.uint8)
    value, status = _numbers.parse_float(buf, 0, len(buf))
    token_value, end, token_status = _numbers.float_token(buf, 0, len(buf))
    expected = float(text)
    assert end == len(buf) and token_status == status
    assert status in (_numbers.EXACT, _numbers.INEXACT)
    if status == _numbers.EXACT:
        assert (
            np.float64(value).tobytes() == np.float64(expected).tobytes() == np.float64(token_value).tobytes()
        )
    elif np.isfinite(expected) and abs(expected) > 1e-300:
        assert value == pytest.approx(expected, rel=1e-13)


def test_long_numbers_in_an_animation_smd_read_exactly(tmp_path):
    # An animation SMD has no vertex rows: the exact re-read of long numbers once indexed them anyway.
    text = 'version 1\nnodes\n0 "a" -1\nend\nskeleton\ntime 0\n0 5.87830476005991e-17 0 0 0 0 0\nend\n'
    path = put(tmp_path, text)
    assert smd.read(path).skeleton.translations[0, 0] == 5.87830476005991e-17
    assert smd.read_animation(path).translations[0, 0, 0] == 5.87830476005991e-17


def test_many_links_and_many_long_numbers(tmp_path):
    # More links than the file has lines and more long numbers than the kernel's first buffers hold.
    links = " 12" + " 0 0.125 1 0.125 2 0.25" * 4  # bones 0, 1, 2 four times each: merged
    long = "0.12345678901234567"
    lines = [f"0 {i} {long} {long} {long} {long} {long} {long} {long}" + links for i in range(9)]
    m = smd.read(put(tmp_path, source_file(*lines)))
    assert m.mesh.influences == 3 and m.mesh.vertex_count == 9
    np.testing.assert_array_equal(m.mesh.bone_ids, np.tile([2, 0, 1], (9, 1)))
    np.testing.assert_allclose(m.mesh.bone_weights, np.tile([0.5, 0.25, 0.25], (9, 1)), rtol=1e-15)
    assert (m.mesh.normals == float(long)).all() and (m.mesh.uvs == float(long)).all()


def test_more_links_than_the_first_buffer_holds(tmp_path):
    # The scanner's first link buffer holds 4 per line of the file: 30 per vertex line outgrow it,
    # and the file is scanned again with room for them.
    links = " 30" + " 0 0.125 1 0.125 2 0.25" * 10
    lines = [f"0 {i} 0 0 0 0 1 0 0" + links for i in range(9)]
    text = source_file(*lines)
    assert 4 * (text.count("\n") + 1) + 16 < 9 * 30
    m = smd.read(put(tmp_path, text))
    assert m.mesh.influences == 3 and m.mesh.vertex_count == 9
    np.testing.assert_array_equal(m.mesh.bone_ids, np.tile([2, 0, 1], (9, 1)))
    np.testing.assert_allclose(m.mesh.bone_weights, np.tile([0.5, 0.25, 0.25], (9, 1)), rtol=1e-15)


def test_weld_key_includes_links_and_ignores_negative_zero(tmp_path):
    text = source_file(
        "0 0 0 0 0 0 1 0 0 1 1 1",
        "0 0 0 0 0 0 1 0 0 1 2 1",  # same position/normal/uv, other bone: a vertex of its own
        "0 -0.0 0 0 0 0 1 0 0 1 1 1",  # -0.0 == 0.0 and the same links as the first: welded
    )
    mesh = smd.read(put(tmp_path, text)).mesh
    assert mesh.vertex_count == 2
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 0]])


def test_non_contiguous_node_ids(tmp_path):
    text = """version 1
nodes
7 "b" 5
5 "a" -1
end
skeleton
time 0
5 1 1 1 0 0 0
7 2 2 2 0 0 0
end
triangles
m
7 0 0 0 0 0 1 0 0
5 1 0 0 0 0 1 0 0
7 0 1 0 0 0 1 0 0 1 5 1
end
"""
    m = smd.read(put(tmp_path, text))
    assert m.skeleton.names == ["b", "a"]  # the order of the nodes block
    np.testing.assert_array_equal(m.skeleton.parents, [1, -1])
    np.testing.assert_array_equal(m.skeleton.translations, [[2, 2, 2], [1, 1, 1]])
    np.testing.assert_array_equal(m.mesh.bone_ids[:, 0], [0, 1, 1])


def test_skeleton_frames_hold_missing_bones_and_skipped_frames(tmp_path, caplog):
    text = """version 1
nodes
0 "a" -1
1 "b" 0
2 "c" 1
end
skeleton
time 0
0 1 0 0 0 0 0
1 2 0 0 0 0 0
time 1
0 3 0 0 0 0 0
time 3
1 4 0 0 0 0 0.5
2 5 0 0 0 0 0
end
"""
    p = put(tmp_path, text, "walk.smd")
    with caplog.at_level(logging.WARNING, logger="meshreducer.io.smd"):
        a = smd.read_animation(p)
    assert "missing from the first frame" in caplog.text  # bone c: zeros until time 3
    assert a.name == "walk" and a.fps == 30 and a.source == p
    assert a.bone_names == ["a", "b", "c"]
    np.testing.assert_array_equal(a.parents, [-1, 0, 1])
    assert a.frame_count == 4
    np.testing.assert_array_equal(
        a.translations[:, :, 0],
        [
            [1, 2, 0],  # c never given yet: zeros
            [3, 2, 0],  # b missing: keeps 2
            [3, 2, 0],  # time 2 skipped: the whole of frame 1
            [3, 4, 5],
        ],
    )
    np.testing.assert_array_equal(a.rotations[:, 1, 2], [0, 0, 0, 0.5])


def test_frames_numbered_from_first_time(tmp_path):
    text = NODES.replace("time 0", "time 10") + ""
    a = smd.read_animation(put(tmp_path, text))
    assert a.frame_count == 1


def test_animation_smd_gives_model_with_empty_mesh(tmp_path):
    text = NODES + "triangles\nend\n"  # an empty triangles block
    p = put(tmp_path, text, "idle.smd")
    m = smd.read(p)
    assert m.mesh.triangle_count == 0 and m.mesh.vertex_count == 0
    assert len(m.skeleton) == 3 and [a.name for a in m.animations] == ["idle"]
    assert m.animations[0].frame_count == 1
    m2 = smd.read(put(tmp_path, NODES, "idle2.smd"))  # no triangles block at all
    assert m2.mesh.triangle_count == 0 and m2.animations[0].frame_count == 1


def test_reference_as_animation_is_one_frame(tmp_path):
    a = smd.read_animation(put(tmp_path, GOLDSRC))
    assert a.frame_count == 1
    np.testing.assert_array_equal(a.translations[0], [[0.5, 0, 0], [1, 2, 3]])


def test_vertexanimation_block_is_skipped_with_warning(tmp_path, caplog):
    text = GOLDSRC + "vertexanimation\ntime 0\n0 0 0 0 0 0 1\n1 1 0 0 0 0 1\nend\n"
    with caplog.at_level(logging.WARNING, logger="meshreducer.io.smd"):
        m = smd.read(put(tmp_path, text))
    assert "vertexanimation" in caplog.text and ":21:" in caplog.text
    assert m.mesh.triangle_count == 2


def test_comments_crlf_tabs_exponents_blank_lines(tmp_path):
    plain = smd.read(put(tmp_path, GOLDSRC, "plain.smd"))
    lines = GOLDSRC.splitlines()
    noisy = ["// exported by hand", "# another comment", ""]
    for line in lines:
        line = line.replace(" 0.5 0 0", " 5e-1 0 0").replace("1 2 3 0.1", "1E0 2.0e+0 30E-1 0.1")
        spaced = line if '"' in line else line.replace(" ", " \t ")  # names keep their own spaces
        noisy.append("\t" + spaced + "  // trailing comment")
        noisy.append("   ")
    text = "\r\n".join(noisy) + "\r\n"
    m = smd.read(put(tmp_path, text, "noisy.smd"))
    np.testing.assert_array_equal(m.mesh.positions, plain.mesh.positions)
    np.testing.assert_array_equal(m.mesh.triangles, plain.mesh.triangles)
    np.testing.assert_array_equal(m.skeleton.translations, plain.skeleton.translations)
    assert [x.name for x in m.materials] == ["skin.bmp"]
    assert m.skeleton.names == ["root", "arm bone"]


def test_comment_marks_inside_quoted_names_are_kept(tmp_path):
    text = GOLDSRC.replace('"arm bone" 0', '"arm//bone #2" 0  # the arm').replace(
        "skin.bmp", "my skin // dup"
    )
    m = smd.read(put(tmp_path, text))
    assert m.skeleton.names == ["root", "arm//bone #2"]
    assert [x.name for x in m.materials] == ["my skin"]


def test_materials_in_order_of_first_use_names_kept(tmp_path):
    text = source_file(
        *["0 0 0 0 0 0 1 0 0"] * 3,
        *["0 1 0 0 0 0 1 0 0"] * 3,
        *["0 2 0 0 0 0 1 0 0"] * 3,
    )
    text = (
        text.replace("mat\n", "zeta.JPG\n", 1)
        .replace("mat\n", "body side\n", 1)
        .replace("mat\n", "zeta.JPG\n")
    )
    m = smd.read(put(tmp_path, text))
    assert [x.name for x in m.materials] == ["zeta.JPG", "body side"]
    np.testing.assert_array_equal(m.mesh.material_ids, [0, 1, 0])


@pytest.mark.parametrize(
    ("material", "file_name"),
    [
        ("skin.bmp", "skin.bmp"),  # the name itself
        ("skin", "skin.tga"),  # the name + an image extension
        ("skin.bmp", "SKIN.BMP"),  # case-insensitive
        ("Skin", "skin.PNG"),
        ("skin.tga", "skin.jpg"),  # the extension replaced
    ],
)
def test_texture_lookup(tmp_path, material, file_name):
    (tmp_path / file_name).write_bytes(b"image")
    p = put(tmp_path, GOLDSRC.replace("skin.bmp", material))
    mat = smd.read(p).materials[0]
    assert mat.name == material and mat.texture_name == material
    assert mat.texture == tmp_path / file_name


def test_texture_lookup_in_a_sub_folder_and_with_backslashes(tmp_path):
    # The readers' one lookup (`textures.find_file`): every part case-insensitively, Windows separators.
    (tmp_path / "Maps").mkdir()
    (tmp_path / "Maps" / "Skin.TGA").write_bytes(b"image")
    for material in ("maps/skin.tga", "MAPS\\skin", "maps\\SKIN.bmp"):
        mat = smd.read(put(tmp_path, GOLDSRC.replace("skin.bmp", material))).materials[0]
        assert mat.texture == tmp_path / "Maps" / "Skin.TGA", material


def test_texture_missing_is_none(tmp_path):
    (tmp_path / "other.bmp").write_bytes(b"image")
    assert smd.read(put(tmp_path, GOLDSRC)).materials[0].texture is None


def test_non_ascii_names(tmp_path):
    text = GOLDSRC.replace("arm bone", "kar csont ő").replace("skin.bmp", "bőr.bmp")
    m = smd.read(put(tmp_path, text.encode("utf-8")))
    assert m.skeleton.names[1] == "kar csont ő" and m.materials[0].name == "bőr.bmp"
    m = smd.read(put(tmp_path, text.encode("cp1250"), "ansi.smd"))  # not UTF-8: decoded as latin-1
    assert m.skeleton.names[1].startswith("kar csont") and m.materials[0].name.endswith(".bmp")


# ---------------------------------------------------------------------------------------------------
# Bad input: always MeshFormatError naming the file and the 1-based line

TRI = "0 0 0 0 0 0 1 0 0"
BAD = {
    "empty": ("", 1, "version"),
    "not smd text": ("hello world\nthis is text\n", 1, "not an SMD"),
    "missing version": (NODES.replace("version 1\n", ""), 1, "version"),
    "version 2": (NODES.replace("version 1", "version 2"), 1, "version"),
    "missing end of nodes": ('version 1\nnodes\n0 "a" -1\n', 3, "missing 'end'"),
    "truncated triangles": (source_file(TRI, TRI, TRI).rsplit("\n", 4)[0] + "\n", 15, "missing 'end'"),
    "missing end of triangles": (source_file(TRI, TRI, TRI)[: -len("end\n")], 17, "missing 'end'"),
    "triangle of 2 vertex lines": (NODES + f"triangles\nm\n{TRI}\n{TRI}\nend\n", 17, "2 vertex line"),
    "vertex line of 8 numbers": (source_file(TRI, TRI, "0 0 0 0 0 0 1 0"), 17, "8 fields, expected 9"),
    "vertex parent out of range": (source_file(TRI, TRI, "3 0 0 0 0 0 1 0 0"), 17, "vertex parent bone 3"),
    "link bone out of range": (source_file(TRI, TRI + " 1 9 1", TRI), 16, "link bone 9"),
    "node parent out of range": (NODES.replace('2 "b2" 0', '2 "b2" 4'), 5, "parent 4"),
    "skeleton bone out of range": (NODES.replace("2 0 0 0 0 0 0", "6 0 0 0 0 0 0"), 11, "bone 6"),
    "duplicate node id": (NODES.replace('2 "b2" 0', '1 "b2" 0'), 5, "duplicate node id 1"),
    "link count too high": (source_file(TRI, TRI + " 2 1 1", TRI), 16, "link count 2"),
    "link count negative": (source_file(TRI, TRI + " -1", TRI), 16, "link count -1"),
    "nan": (source_file(TRI, "0 0 nan 0 0 0 1 0 0", TRI), 16, "not a finite number"),
    "inf": (NODES.replace("1 0 0 0 0 0 0", "1 0 inf 0 0 0 0"), 10, "not a finite number"),
    "overflow": (source_file(TRI, "0 0 1e999 0 0 0 1 0 0", TRI), 16, "number"),
    "msvc nan": (source_file(TRI, "0 0 -1.#IND00 0 0 0 1 0 0", TRI), 16, "not a finite number"),
    "junk in number": (source_file(TRI, "0 0 1.0abc 0 0 0 1 0 0", TRI), 16, "bad number"),
    "float bone id": (source_file(TRI, "0.5 0 0 0 0 0 1 0 0", TRI), 16, "integer"),
    "unclosed name": (NODES.replace('"b1"', '"b1'), 4, "quote"),
    "bone line before time": (NODES.replace("time 0\n", ""), 8, "before any 'time'"),
    "bad time": (NODES.replace("time 0", "time zero"), 8, "integer"),
    "skeleton line of 5 numbers": (NODES.replace("1 0 0 0 0 0 0", "1 0 0 0 0"), 10, "5 fields, expected 7"),
    "node line without parent": (NODES.replace('1 "b1" 0', '1 "b1"'), 4, "fields"),
    "negative weight": (source_file(TRI, TRI + " 1 1 -0.5", TRI), 16, "negative"),
    "unknown block": (NODES + "bogus\nend\n", 13, "unexpected 'bogus'"),
    "huge time": (NODES.replace("time 0", "time 0\nend\nskeleton\ntime 99999999"), 11, "span"),
    "parent cycle": (NODES.replace('0 "root" -1', '0 "root" 2').replace('2 "b2" 0', '2 "b2" 1'), 3, "cycle"),
    "binary": (b"version 1\nnodes\n\x00\x01\x02\xff\n", 3, "binary"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input(tmp_path, case):
    text, line, fragment = BAD[case]
    p = put(tmp_path, text, "broken.smd")
    with pytest.raises(MeshFormatError) as info:
        smd.read(p)
    message = str(info.value)
    assert message.startswith(f"{p}:{line}: "), message
    assert info.value.line == line and fragment in message, message


_FORBIDDEN = [c for c in range(32) if c not in (9, 10, 11, 12, 13)]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_a_control_byte_anywhere_is_refused_on_its_line(tmp_path, data):
    # the scan looks for line ends 8 bytes at a time: a control byte in any place of a word, and in
    # the last bytes of the file where no whole word is left, is found on its own line
    text = NODES.encode()
    at = data.draw(st.integers(0, len(text)), label="at")
    byte = data.draw(st.sampled_from(_FORBIDDEN), label="byte")
    broken = text[:at] + bytes([byte]) + text[at:]
    p = put(tmp_path, broken, "control.smd")
    with pytest.raises(MeshFormatError) as info:
        smd.read_animation(p)
    assert info.value.line == text[:at].count(b"\n") + 1 and "binary" in str(info.value), str(info.value)


def test_random_bytes_and_zip(tmp_path):
    noise = np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("ref.smd", GOLDSRC * 20)
    for name, data in (("noise.smd", noise), ("archive.smd", buf.getvalue())):
        p = put(tmp_path, data, name)
        with pytest.raises(MeshFormatError) as info:
            smd.read(p)
        assert str(info.value).startswith(f"{p}:") and info.value.line == 1
        with pytest.raises(MeshFormatError):
            smd.read_animation(p)


def test_missing_file(tmp_path):
    with pytest.raises(MeshFormatError, match="cannot read"):
        smd.read(tmp_path / "nope.smd")


def test_read_animation_without_frames(tmp_path):
    p = put(tmp_path, 'version 1\nnodes\n0 "a" -1\nend\n')
    with pytest.raises(MeshFormatError, match="no skeleton frames"):
        smd.read_animation(p)


_MUTATION_BASE = (
    source_file(
        "0 0 0 0 0 0 1 0 0 2 1 0.2 2 0.8",
        "1 1 0 0 0 0 1 1 0",
        "2 0 1 0 0 0 1 0 1 1 2 1",
    )
    + "vertexanimation\ntime 0\n0 0 0 0 0 0 0\nend\n"
).encode()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["delete", "insert", "replace", "duplicate", "truncate"]),
            st.integers(0, len(_MUTATION_BASE)),
            st.integers(1, 40),
            st.binary(min_size=1, max_size=12)
            | st.sampled_from([b" ", b"\n", b"-", b"end\n", b"time 3\n", b'"', b"9", b"1e", b"#", b"//"]),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_mutations_succeed_or_raise_format_error(tmp_path, edits):
    data = bytearray(_MUTATION_BASE)
    for kind, at, length, blob in edits:
        at = min(at, len(data))
        if kind == "delete":
            del data[at : at + length]
        elif kind == "insert":
            data[at:at] = blob
        elif kind == "replace":
            data[at : at + len(blob)] = blob
        elif kind == "duplicate":
            data[at:at] = data[at : at + length]
        else:
            del data[at:]
    p = put(tmp_path, bytes(data), "mutant.smd")
    for reader in (smd.read, smd.read_animation):
        try:
            result = reader(p)
        except MeshFormatError as exc:
            assert str(exc).startswith(str(p))
            continue
        if isinstance(result, Model):
            result.mesh.validate()
            if result.mesh.bone_weights is not None and result.mesh.vertex_count:
                np.testing.assert_allclose(result.mesh.bone_weights.sum(axis=1), 1.0)


# ---------------------------------------------------------------------------------------------------
# Writing


def skinned_model(links: int = 4) -> Model:
    """Three vertices with `links` influences each (weights 0.4, 0.3, 0.2, 0.1 rotated per vertex)."""
    rng = np.random.default_rng(3)
    positions = rng.normal(size=(3, 3)) * 10
    normals = rng.normal(size=(3, 3))
    uvs = rng.random((3, 2))
    base = np.array([0.4, 0.3, 0.2, 0.1])[:links]
    ids = np.array([[0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2]])[:, :links]
    weights = np.stack([np.roll(base, i) for i in range(3)])
    weights /= weights.sum(axis=1, keepdims=True)
    mesh = Mesh(positions, normals, uvs, [[0, 1, 2]], [0], ids, weights)
    names = ["root", "spine", "arm", "hand"]
    skeleton = Skeleton(names, [-1, 0, 1, 2], rng.normal(size=(4, 3)), rng.normal(size=(4, 3)))
    return Model(mesh, [Material("skin.bmp")], skeleton, format="smd-source")


def test_source_round_trip_is_exact(tmp_path):
    m = smd.read(
        put(tmp_path, source_file("0 0.1 0.2 0.3 0 0 1 0.5 0.25 2 1 0.25 2 0.75", TRI, "1 1 1 1 0 1 0 1 1"))
    )
    out = tmp_path / "out.smd"
    smd.write(m, out)
    back = smd.read(out)
    assert back.format == "smd-source"
    for attr in ("positions", "normals", "uvs", "triangles", "material_ids", "bone_ids", "bone_weights"):
        np.testing.assert_array_equal(getattr(back.mesh, attr), getattr(m.mesh, attr), err_msg=attr)
    assert back.skeleton.names == m.skeleton.names
    np.testing.assert_array_equal(back.skeleton.translations, m.skeleton.translations)
    assert [x.name for x in back.materials] == ["mat"]


def test_round_trip_of_computed_values(tmp_path):
    m = skinned_model(3)
    out = tmp_path / "out.smd"
    smd.write(m, out)
    back = smd.read(out)
    np.testing.assert_allclose(back.mesh.positions, m.mesh.positions, rtol=1e-12)
    np.testing.assert_allclose(back.mesh.normals, m.mesh.normals, rtol=1e-12)
    np.testing.assert_allclose(back.skeleton.rotations, m.skeleton.rotations, rtol=1e-12)
    order = np.argsort(-m.mesh.bone_weights, axis=1, kind="stable")
    np.testing.assert_array_equal(back.mesh.bone_ids, np.take_along_axis(m.mesh.bone_ids, order, axis=1))


def test_goldsrc_round_trip_keeps_heaviest_bone(tmp_path):
    m = skinned_model(4)
    out = tmp_path / "out.smd"
    smd.write(m, out, flavor="goldsrc")
    vertex_lines = out.read_text().split("triangles\n")[1].splitlines()[1:4]
    assert all(len(line.split()) == 9 for line in vertex_lines)
    back = smd.read(out)
    assert back.format == "smd-goldsrc" and back.mesh.influences == 1
    # the bone of weight 0.4 in each vertex
    np.testing.assert_array_equal(back.mesh.bone_ids[:, 0], [0, 2, 0])
    np.testing.assert_array_equal(back.mesh.bone_weights, np.ones((3, 1)))
    np.testing.assert_allclose(back.mesh.positions, m.mesh.positions, rtol=1e-14)


def test_source_writer_keeps_three_heaviest_links_renormalised(tmp_path):
    m = skinned_model(4)
    out = tmp_path / "out.smd"
    smd.write(m, out, flavor="source")
    first = out.read_text().split("triangles\n")[1].splitlines()[1].split()
    assert first[0] == "0"  # the parent column is the heaviest bone
    assert first[9] == "3" and len(first) == 16
    links = [(int(first[i]), float(first[i + 1])) for i in range(10, 16, 2)]
    assert [b for b, _ in links] == [0, 1, 2]
    np.testing.assert_allclose([w for _, w in links], np.array([0.4, 0.3, 0.2]) / 0.9)
    back = smd.read(out)
    assert back.mesh.influences == 3
    np.testing.assert_allclose(back.mesh.bone_weights.sum(axis=1), 1.0)


def test_model_without_skeleton_gets_root_bone(tmp_path):
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 0]] * 3, [[0, 1, 2]], [0])
    mesh.bone_ids = np.array([[4], [5], [6]], np.int32)  # stale links without a skeleton are ignored
    mesh.bone_weights = np.ones((3, 1))
    m = Model(mesh, [Material("House:blinn3SG")], format="obj")
    out = tmp_path / "out.smd"
    smd.write(m, out)
    back = smd.read(out)
    assert back.skeleton.names == ["root"]
    np.testing.assert_array_equal(back.mesh.bone_ids, np.zeros((3, 1)))
    assert [x.name for x in back.materials] == ["House:blinn3SG"]


def test_writer_warns_about_awkward_material_names(tmp_path, caplog):
    # What studiomdl (GoldSrc's and Source's Grab_Triangles) does not take as it is: a line of 64
    # bytes or more with its line break (skipped by Source's), trailing blanks and control characters
    # (stripped), "end" (ends the block), an empty name. Spaces inside are fine: Valve's own headcrab
    # has "transparent section.bmp".
    names = ["transparent section.bmp", "end", "", "skin.bmp \t", "x" * 62, "y" * 63, "bad\x01name"]
    n = len(names)
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 0]] * 3, [[0, 1, 2]] * n, range(n))
    m = Model(mesh, [Material(name) for name in names])
    out = tmp_path / "out.smd"
    with caplog.at_level(logging.WARNING, logger="meshreducer.io.smd"):
        smd.write(m, out)
    messages = [r.getMessage() for r in caplog.records]
    assert not [x for x in messages if "transparent section" in x or "x" * 62 + "'" in x], messages
    assert any("'end'" in x and "'end_'" in x for x in messages)
    assert any("is empty" in x for x in messages)
    assert any("ends in blanks" in x and "'skin.bmp'" in x for x in messages)
    assert any("y" * 63 in x and "too long for studiomdl" in x and "has 64" in x for x in messages)
    assert any("control characters" in x and "'bad name'" in x for x in messages)
    assert len(messages) == 5, messages
    back = smd.read(out)
    assert [x.name for x in back.materials] == [
        "transparent section.bmp",
        "end_",
        "default",
        "skin.bmp",
        "x" * 62,
        "y" * 63,
        "bad name",
    ]
    assert back.mesh.triangle_count == n


def test_animation_smd_round_trip(tmp_path):
    src = put(
        tmp_path,
        NODES + "skeleton\ntime 0\n0 1 2 3 0.1 0.2 0.3\ntime 1\n1 4 5 6 0 0 1.25\nend\n",
        "anim_in.smd",
    )
    anim = smd.read_animation(src)
    model = smd.read(put(tmp_path, GOLDSRC))
    model.animations.append(anim)
    out = tmp_path / "walk.smd"
    smd.write(model, out, animation="anim_in")
    text = out.read_text()
    assert "triangles" not in text and "time 1" in text
    back = smd.read_animation(out)
    assert back.frame_count == anim.frame_count == 2 and back.bone_names == anim.bone_names
    np.testing.assert_array_equal(back.translations, anim.translations)
    np.testing.assert_array_equal(back.rotations, anim.rotations)
    assert smd.read(out).animations[0].frame_count == 2


def test_writer_rejects_bone_ids_outside_the_skeleton(tmp_path):
    m = skinned_model(2)
    m.mesh.bone_ids[0, 0] = 7
    with pytest.raises(MeshFormatError, match="outside the skeleton") as info:
        smd.write(m, tmp_path / "x.smd")
    assert "x.smd" in str(info.value) and not (tmp_path / "x.smd").exists()


def test_writer_rejects_non_finite_and_bad_flavor(tmp_path):
    m = skinned_model(2)
    m.mesh.positions[0, 0] = np.nan
    with pytest.raises(MeshFormatError, match="non-finite"):
        smd.write(m, tmp_path / "x.smd")
    assert not (tmp_path / "x.smd").exists()
    with pytest.raises(ValueError, match="flavor"):
        smd.write(skinned_model(2), tmp_path / "x.smd", flavor="hl3")


def test_failed_write_keeps_existing_file(tmp_path, monkeypatch):
    out = tmp_path / "keep.smd"
    out.write_text(GOLDSRC)

    def broken_fsync(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="disk full"):
        smd.write(skinned_model(3), out)
    assert out.read_text() == GOLDSRC
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.smd"]  # no temporary left behind


# ---------------------------------------------------------------------------------------------------
# The real corpus (counts from ../shared/corpus/README.md)

CORPUS_MODELS = {
    # file: (bones, triangles, corners, positions, {material: triangles}, bbox min, bbox max, format)
    "goldsrc-dwarf/ref.SMD": (
        47,
        1896,
        1479,
        979,
        {"axe.bmp": 232, "dwarf2.bmp": 1664},
        (-18.654, -9.739, 0.029),
        (19.990, 41.914, 58.480),
        "smd-goldsrc",
    ),
    "source-goblin/Goblin_Reference.smd": (
        35,
        2363,
        1679,
        1200,
        {"goblin.jpg": 2363},
        (-5.728, -4.320, -0.189),
        (4.570, 8.044, 17.152),
        "smd-source",
    ),
}


@pytest.mark.corpus
@pytest.mark.parametrize("name", sorted(CORPUS_MODELS))
def test_corpus_reference(corpus, name):
    bones, tris, corners, positions, materials, lo, hi, fmt = CORPUS_MODELS[name]
    m = smd.read(corpus / name)
    assert m.format == fmt
    assert len(m.skeleton) == bones and m.mesh.triangle_count == tris
    assert m.mesh.vertex_count == corners and m.mesh.unique_position_count() == positions
    counts = np.bincount(m.mesh.material_ids, minlength=len(m.materials))
    assert {x.name: int(c) for x, c in zip(m.materials, counts, strict=True)} == materials
    assert all(x.texture is not None and x.texture.is_file() for x in m.materials)
    bb_lo, bb_hi = m.mesh.bbox()
    np.testing.assert_allclose(bb_lo, lo, atol=1e-3)
    np.testing.assert_allclose(bb_hi, hi, atol=1e-3)
    m.mesh.validate()
    np.testing.assert_allclose(m.mesh.bone_weights.sum(axis=1), 1.0)


@pytest.mark.corpus
@pytest.mark.parametrize(
    ("name", "bones", "frames", "first", "last"),
    [
        ("goldsrc-dwarf/run.SMD", 47, 13, "base", "smdimport"),
        ("source-goblin/Goblin_Anim.smd", 35, 800, "Bip01 Pelvis", None),
    ],
)
def test_corpus_animation(corpus, name, bones, frames, first, last):
    a = smd.read_animation(corpus / name)
    assert a.frame_count == frames and len(a.bone_names) == bones
    assert a.translations.shape == a.rotations.shape == (frames, bones, 3)
    assert a.bone_names[0] == first and (last is None or a.bone_names[-1] == last)
    m = smd.read(corpus / name)
    assert m.mesh.triangle_count == 0 and m.animations[0].frame_count == frames


@pytest.mark.corpus
def test_corpus_written_animation_reads_in_srctools(corpus, tmp_path):
    srctools_smd = pytest.importorskip("srctools.smd")
    m = load(corpus / "goldsrc-dwarf/ref.SMD", animations=[corpus / "goldsrc-dwarf/run.SMD"])
    out = tmp_path / "run_written.smd"
    smd.write(m, out, animation="run")
    with open(out, "rb") as f:
        theirs = srctools_smd.Mesh.parse_smd(f)
    assert len(theirs.animation) == 13 and len(theirs.bones) == 47 and len(theirs.triangles) == 0
    back = smd.read_animation(out)
    np.testing.assert_array_equal(back.translations, m.animations[0].translations)


@pytest.mark.corpus
def test_corpus_animation_attaches_by_name(corpus):
    m = load(
        corpus / "source-goblin/Goblin_Reference.smd", animations=[corpus / "source-goblin/Goblin_Anim.smd"]
    )
    assert isinstance(m.animations[0], Animation) and m.animations[0].frame_count == 800
    assert m.animations[0].bone_names == m.skeleton.names


@pytest.mark.corpus
@pytest.mark.parametrize("name", sorted(CORPUS_MODELS))
@pytest.mark.parametrize("flavor", ["source", "goldsrc"])
def test_corpus_written_smd_reads_in_srctools(corpus, tmp_path, name, flavor):
    srctools_smd = pytest.importorskip("srctools.smd")
    m = smd.read(corpus / name)
    out = tmp_path / "written.smd"
    smd.write(m, out, flavor=flavor)
    with open(out, "rb") as f:
        theirs = srctools_smd.Mesh.parse_smd(f)
    assert len(theirs.triangles) == m.mesh.triangle_count
    assert len(theirs.bones) == len(m.skeleton)
    back = smd.read(out)
    assert back.mesh.triangle_count == m.mesh.triangle_count
    if flavor == "source":
        assert back.mesh.vertex_count == m.mesh.vertex_count
        np.testing.assert_array_equal(back.mesh.positions, m.mesh.positions)


def test_writer_groups_triangles_so_material_order_survives(tmp_path):
    # The simplifier may leave materials interleaved in any order; a reader meets materials in file order.
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    mesh = Mesh(
        positions,
        np.tile([0.0, 0, 1], (4, 1)),
        positions[:, :2],
        [[0, 1, 2], [1, 3, 2], [2, 3, 0]],
        [1, 0, 1],
    )
    model = Model(mesh, [Material("first.bmp"), Material("second.bmp")])
    smd.write(model, tmp_path / "m.smd")
    back = smd.read(tmp_path / "m.smd")
    assert [m.name for m in back.materials] == ["first.bmp", "second.bmp"]
    assert np.bincount(back.mesh.material_ids).tolist() == [1, 2]


# ---------------------------------------------------------------------------------------------------
# Issue 15: nothing lost and nothing surprising


@pytest.mark.parametrize(
    ("old", "new", "line", "what"),
    [
        ("0 0 1 0 0 0 1 0 1\n1 1 1", "0 0 1 0 0 0 1 0 1\n1 1e300 1", 18, "vertex coordinate 1e+300"),
        ("0 0 0 0 0 0 1 0 0", "0 0 0 -2e154 0 0 1 0 0", 13, "vertex coordinate -2e+154"),
        ("1 1 2 3 0.1", "1 1 2 3e200 0.1", 9, "bone translation 3e+200"),
    ],
)
def test_huge_coordinates_are_refused_with_their_line(tmp_path, old, new, line, what):
    import warnings

    text = GOLDSRC.replace(old, new, 1)
    assert text != GOLDSRC
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # never a numpy overflow warning
        with pytest.raises(MeshFormatError, match="too large") as info:
            smd.read(put(tmp_path, text))
        assert info.value.line == line and what in str(info.value)
        if what.startswith("bone"):
            with pytest.raises(MeshFormatError, match="too large"):
                smd.read_animation(put(tmp_path, text))
        else:
            assert smd.read_animation(put(tmp_path, text)).frame_count == 1  # vertices are not read
        m = smd.read(put(tmp_path, GOLDSRC.replace("0 0 0 0 0 0 1 0 0", "0 1e150 0 0 0 0 1 0 0", 1)))
        assert np.isfinite(m.mesh.diagonal())


@pytest.mark.parametrize("codec", ["utf-8-sig", "utf-16", "utf-32"])
def test_smd_with_a_byte_order_mark_is_read(tmp_path, codec):
    text = GOLDSRC.replace("arm bone", "kar csont ő")
    m = smd.read(put(tmp_path, text.encode(codec)))
    assert m.skeleton.names == ["root", "kar csont ő"] and m.mesh.triangle_count == 2
    with pytest.raises(MeshFormatError, match="UTF-16-LE text without a byte order mark"):
        smd.read(put(tmp_path, text.encode("utf-16-le"), "plain16.smd"))


def textured(tmp_path: Path, content: bytes = b"grail", name: str = "holygrail.tga") -> Model:
    src = tmp_path / "src"
    src.mkdir(exist_ok=True)
    (src / name).write_bytes(content)
    return smd.read(put(src, GOLDSRC.replace("skin.bmp", name)))


def test_a_second_lod_in_the_same_folder_copies_nothing_and_says_nothing(tmp_path, caplog):
    model = textured(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with caplog.at_level(logging.WARNING):
        smd.write(model, out / "lod1.smd")
        smd.write(model, out / "lod2.smd")
    assert caplog.text == ""
    assert sorted(p.name for p in out.iterdir()) == ["holygrail.tga", "lod1.smd", "lod2.smd"]
    assert smd.read(out / "lod2.smd").materials[0].texture == out / "holygrail.tga"


def test_a_different_texture_of_the_same_name_is_not_replaced_but_copied_beside_it(tmp_path, caplog):
    model = textured(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "HolyGrail.TGA").write_bytes(b"another grail")  # case-insensitively the same name
    with caplog.at_level(logging.WARNING):
        smd.write(model, out / "lod1.smd")
    assert (out / "HolyGrail.TGA").read_bytes() == b"another grail"
    assert (out / "holygrail_1.tga").read_bytes() == b"grail"
    assert "HolyGrail.TGA already exists with other content" in caplog.text
    back = smd.read(out / "lod1.smd")
    assert (
        back.materials[0].name == "holygrail_1.tga" and back.materials[0].texture == out / "holygrail_1.tga"
    )
    caplog.clear()
    smd.write(model, out / "lod2.smd")  # the copy made the first time is used again
    assert sorted(p.name for p in out.iterdir()) == [
        "HolyGrail.TGA",
        "holygrail_1.tga",
        "lod1.smd",
        "lod2.smd",
    ]


def test_textures_of_materials_without_triangles_are_not_copied(tmp_path):
    model = textured(tmp_path)
    (tmp_path / "src" / "unused.bmp").write_bytes(b"unused")
    model.materials.append(Material("unused.bmp", tmp_path / "src" / "unused.bmp", "unused.bmp"))
    model.mesh.material_ids[:] = 1  # "holygrail.tga" has no triangle left
    out = tmp_path / "out"
    out.mkdir()
    smd.write(model, out / "lod.smd")
    assert sorted(p.name for p in out.iterdir()) == ["lod.smd", "unused.bmp"]


def test_an_animation_smd_loads_with_its_whole_animation(tmp_path):
    text = NODES.replace("time 0\n", "time 3\n") + (
        "skeleton\ntime 0\n0 1 2 3 0.1 0.2 0.3\ntime 1\n1 4 5 6 0 0 1.25\ntime 3\n2 7 8 9 0.5 0 0\nend\n"
    )
    src = put(tmp_path, text, "idle.smd")
    model = load(src)
    anim = smd.read_animation(src)
    assert model.mesh.triangle_count == 0 and [a.name for a in model.animations] == ["idle"]
    assert model.animations[0].frame_count == anim.frame_count == 4
    out = tmp_path / "again.smd"
    smd.write(model, out, animation="idle")
    back = smd.read_animation(out)
    np.testing.assert_array_equal(back.translations, anim.translations)
    np.testing.assert_array_equal(back.rotations, anim.rotations)
    assert back.bone_names == anim.bone_names


def test_corpus_animations_load_with_every_frame(corpus, tmp_path):
    for name in ("goldsrc-dwarf/run.SMD", "source-goblin/Goblin_Anim.smd"):
        model = load(corpus / name)
        anim = smd.read_animation(corpus / name)
        assert [a.frame_count for a in model.animations] == [anim.frame_count]
        out = tmp_path / "out.smd"
        smd.write(model, out, animation=model.animations[0].name)
        back = smd.read_animation(out)
        np.testing.assert_array_equal(back.translations, anim.translations)
        np.testing.assert_array_equal(back.rotations, anim.rotations)


@pytest.mark.parametrize("text", ["version 1\n", "version 1\nnodes\nend\n", "version 1\n// a comment\n"])
def test_a_file_with_no_bones_and_no_triangles_is_refused(tmp_path, text):
    with pytest.raises(MeshFormatError, match=r"no bones .* and no triangles") as info:
        smd.read(put(tmp_path, text))
    assert str(info.value).startswith(str(tmp_path))
