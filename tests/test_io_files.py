"""What every writer does to the file system, whatever the format: the mode of the files it makes, the
error when the output folder is missing, and the one rule for texture copies (`io.textures`)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import mode, umask
from meshreducer._atomic import atomic_write
from meshreducer.io import obj, save, smd
from meshreducer.io.textures import copy_texture
from meshreducer.model import Material, Mesh, Model

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX file modes")


def textured_model(folder: Path) -> Model:
    """One textured triangle and one untextured, texture file in `folder`/src."""
    (folder / "src").mkdir(exist_ok=True)
    texture = folder / "src" / "skin.png"
    texture.write_bytes(b"\x89PNG skin")
    mesh = Mesh(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
        [[0, 0, 1]] * 4,
        [[0, 0], [1, 0], [0, 1], [1, 1]],
        [[0, 1, 2], [1, 3, 2]],
        [0, 1],
    )
    return Model(mesh, [Material("skin.png", texture, "skin.png"), Material("plain")])


def write_everything(model: Model, out: Path) -> list[Path]:
    """Every kind of file the library writes, into `out`: OBJ + MTL + a texture copy, SMD, a PNG."""
    save(model, out / "m.obj", copy_textures=True)
    save(model, out / "m.smd")
    with atomic_write(out / "shot.png", "wb") as f:  # how the CLI's render and demo write images
        f.write(b"\x89PNG image")
    return [out / "m.obj", out / "m.mtl", out / "skin.png", out / "m.smd", out / "shot.png"]


@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_get_the_mode_the_umask_gives(tmp_path, mask, expected):
    model = textured_model(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with umask(mask):
        written = write_everything(model, out)
        (out / "touched").touch()
    assert mode(out / "touched") == expected  # what `touch` gives: the reference
    assert {p.name: oct(mode(p)) for p in written} == {p.name: oct(expected) for p in written}


def test_an_overwritten_file_keeps_its_mode(tmp_path):
    model = textured_model(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with umask(0o022):
        written = write_everything(model, out)
    for p in written:
        if p.name != "skin.png":  # a copy of the same content is not written again
            p.chmod(0o640)
    for mask in (0o022, 0o077):
        with umask(mask):
            write_everything(model, out)
        assert {p.name: oct(mode(p)) for p in written} == {
            p.name: oct(0o644 if p.name == "skin.png" else 0o640) for p in written
        }


@pytest.mark.parametrize(
    "kind", ["obj", "obj-copying", "obj-no-materials", "smd", "smd-animation", "texture", "png"]
)
def test_a_missing_output_folder_is_named_not_our_temporary_file(tmp_path, kind, monkeypatch):
    monkeypatch.chdir(tmp_path)
    model = textured_model(tmp_path)
    target = Path("nodir") / "x"
    with pytest.raises(FileNotFoundError) as info:
        if kind == "obj":  # the MTL is written first
            obj.write(model, target.with_suffix(".obj"))
        elif kind == "obj-copying":  # the texture copy comes first
            obj.write(model, target.with_suffix(".obj"), copy_textures=True)
        elif kind == "obj-no-materials":
            obj.write(Model(model.mesh), target.with_suffix(".obj"))
        elif kind == "smd":
            smd.write(model, target.with_suffix(".smd"))
        elif kind == "smd-animation":
            m = smd.read(smd_with_frames(tmp_path))
            smd.write(m, target.with_suffix(".smd"), animation=0)
        elif kind == "texture":
            copy_texture(tmp_path / "src" / "skin.png", "nodir")
        else:
            with atomic_write(target.with_suffix(".png"), "wb") as f:
                f.write(b"png")
    e = info.value
    assert (e.filename, e.strerror) == ("nodir", "the folder does not exist")
    assert f"{e.filename}: {e.strerror}" == "nodir: the folder does not exist"  # what the CLI prints
    assert ".tmp" not in str(e)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["a.smd", "src"] if kind == "smd-animation" else ["src"])  # no temporary file


def smd_with_frames(folder: Path) -> Path:
    path = folder / "a.smd"
    path.write_text(
        'version 1\nnodes\n0 "root" -1\nend\nskeleton\ntime 0\n0 0 0 0 0 0 0\ntime 1\n0 1 0 0 0 0 0\nend\n'
    )
    return path


def test_a_path_through_a_file_is_named_too(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(NotADirectoryError) as info:
        smd.write(textured_model(tmp_path), tmp_path / "file" / "x.smd")
    assert info.value.filename == str(tmp_path / "file") and "not a folder" in info.value.strerror


def test_copy_texture_rule(tmp_path, caplog):
    source = tmp_path / "a" / "wood.png"
    source.parent.mkdir()
    source.write_bytes(b"wood")
    out = tmp_path / "out"
    out.mkdir()
    with caplog.at_level(logging.WARNING):
        assert copy_texture(source, out) == out / "wood.png"  # absent: copied
        assert copy_texture(source, out) == out / "wood.png"  # the same bytes: used as it is
        assert copy_texture(source, source.parent) == source  # already there: nothing to copy
    assert caplog.text == ""
    (out / "wood.png").write_bytes(b"WOOD")  # the same size, other bytes
    (out / "wood_1.png").write_bytes(b"longer wood")  # another size
    with caplog.at_level(logging.WARNING):
        assert copy_texture(source, out) == out / "wood_2.png"
    assert (out / "wood.png").read_bytes() == b"WOOD" and (out / "wood_1.png").read_bytes() == b"longer wood"
    assert (out / "wood_2.png").read_bytes() == b"wood"
    assert (
        "wood.png already exists with other content" in caplog.text and "copied as wood_2.png" in caplog.text
    )
    assert copy_texture(source, out) == out / "wood_2.png"  # stable: the earlier copy is found again
    assert sorted(p.name for p in out.iterdir()) == ["wood.png", "wood_1.png", "wood_2.png"]


def test_obj_and_smd_writers_follow_the_same_copy_rule(tmp_path, caplog):
    model = textured_model(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "skin.png").write_bytes(b"another skin")
    with caplog.at_level(logging.WARNING):
        obj.write(model, out / "m.obj", copy_textures=True)
        smd.write(model, out / "m.smd")
    assert (out / "skin.png").read_bytes() == b"another skin"
    assert (out / "skin_1.png").read_bytes() == b"\x89PNG skin"
    assert obj.read(out / "m.obj").materials[0].texture == out / "skin_1.png"
    assert smd.read(out / "m.smd").materials[0].texture == out / "skin_1.png"
    assert caplog.text.count("already exists with other content") == 2
    np.testing.assert_array_equal(smd.read(out / "m.smd").mesh.material_ids, [0, 1])
