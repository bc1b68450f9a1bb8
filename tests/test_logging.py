"""Warnings a person can read: one line per kind of problem per file, every line again with -v."""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import threading

import meshreducer
from conftest import stderr_lines
from meshreducer._logging import summarised
from meshreducer.model import Material, Mesh, Model

SQUARE = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"


def many_materials(folder, count: int = 50, present: int = 7):
    """An OBJ with `count` materials, each with its own texture; only texture `present` exists."""
    mtl = "".join(f"newmtl mat_{i}\nKd 0.5 0.5 0.5\nmap_Kd tex_{i}.bmp\n" for i in range(count))
    (folder / "many.mtl").write_text(mtl)
    faces = "".join(f"usemtl mat_{i}\nf 1 2 3\n" for i in range(count))
    (folder / "many.obj").write_text("mtllib many.mtl\n" + SQUARE + faces)
    (folder / f"tex_{present}.bmp").write_bytes(b"BM")
    return folder / "many.obj"


def cli(*args) -> subprocess.CompletedProcess:
    """The console script as a user runs it: its own logging set-up, real stderr."""
    exe = shutil.which("meshreducer")
    cmd = [exe] if exe else [sys.executable, "-m", "meshreducer"]
    proc = subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc


def warnings(records) -> list[str]:
    return [r.getMessage() for r in records if r.levelno == logging.WARNING]


def test_missing_textures_are_one_warning_and_listed_with_verbose(tmp_path):
    path = many_materials(tmp_path)
    lines = stderr_lines(cli("info", path).stderr)
    assert lines == [
        f"meshreducer: WARNING: {path}: 49 of 50 textures not found (first: tex_0.bmp); -v lists them"
    ]

    verbose = cli("-v", "info", path).stderr
    listed = [i for i in range(50) if f"texture 'tex_{i}.bmp' of material 'mat_{i}' not found" in verbose]
    assert listed == [i for i in range(50) if i != 7]
    assert verbose.count("WARNING") == 1
    assert f"WARNING: {path}: 49 of 50 textures not found (first: tex_0.bmp)\n" in verbose


def test_one_missing_texture_is_named_in_one_plain_warning(tmp_path, caplog):
    (tmp_path / "a.png").write_bytes(b"png")
    (tmp_path / "m.mtl").write_text("newmtl a\nmap_Kd a.png\nnewmtl b\nmap_Kd lost.png\nnewmtl c\n")
    path = tmp_path / "m.obj"
    path.write_text("mtllib m.mtl\n" + SQUARE + "usemtl a\nf 1 2 3\nusemtl b\nf 1 3 4\nusemtl c\nf 2 3 4\n")
    with caplog.at_level(logging.INFO):
        meshreducer.load(path)
    assert warnings(caplog.records) == [
        f"{tmp_path / 'm.mtl'}: texture 'lost.png' of material 'b' not found; the material keeps its colour"
    ]
    assert not [r for r in caplog.records if r.levelno == logging.INFO and "not found" in r.getMessage()]


def test_repeated_warnings_collapse_into_the_first_and_a_count(tmp_path, caplog):
    path = tmp_path / "u.obj"
    path.write_text(SQUARE + "f 1 2 3\n" + "".join(f"odd{i} 1\n" for i in range(100)))
    with caplog.at_level(logging.WARNING):
        meshreducer.load(path)
    assert warnings(caplog.records) == [
        f"{path}:6: unknown statement 'odd0' ignored",
        f"{path}: 99 more like \"{path}:6: unknown statement 'odd0' ignored\"; -v lists them",
    ]

    caplog.clear()
    with caplog.at_level(logging.INFO):
        meshreducer.load(path)
    infos = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert infos == [f"{path}:{7 + i}: unknown statement 'odd{i + 1}' ignored" for i in range(99)]
    assert (
        warnings(caplog.records)[-1] == f"{path}: 99 more like \"{path}:6: unknown statement 'odd0' ignored\""
    )


def test_cli_collapses_repeats(tmp_path):
    path = tmp_path / "u.obj"
    path.write_text(SQUARE + "f 1 2 3\n" + "".join(f"odd{i} 1\n" for i in range(100)))
    assert len(stderr_lines(cli("info", path).stderr)) == 2
    assert len(stderr_lines(cli("-v", "info", path).stderr)) == 101


def test_each_template_is_counted_apart_and_a_lone_warning_gets_no_summary(tmp_path, caplog):
    (tmp_path / "bad.mtl").write_text("newmtl a\nKd x\nKd y\nKd z\nmap_Kd -bm 1\n")
    path = tmp_path / "b.obj"
    path.write_text("mtllib bad.mtl\n" + SQUARE + "usemtl a\nf 1 2 3\nusemtl q\nf 1 2 4\nusemtl r\nf 1 3 4\n")
    with caplog.at_level(logging.WARNING):
        meshreducer.load(path)
    got = warnings(caplog.records)
    assert len(got) == 5, got
    assert "bad.mtl:2: cannot read the colour 'x'" in got[0]
    assert "map_kd names no file" in got[1]
    assert "material 'q' is defined in no material library" in got[2]
    assert got[3].startswith(f"{path}: 2 more like ") and "'x'" in got[3]
    assert got[4].startswith(f"{path}: 1 more like ") and "'q'" in got[4]


def test_smd_writer_names_are_collapsed(tmp_path, caplog):
    n = 20
    mesh = Mesh(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 0]] * 3, [[0, 1, 2]] * n, list(range(n))
    )
    long = "a material name too long for studiomdl, which skips lines of 64 bytes"
    model = Model(mesh, [Material(f"{long} {i:02}") for i in range(n)])
    out = tmp_path / "out.smd"
    with caplog.at_level(logging.WARNING):
        meshreducer.save(model, out)
    first = (
        f"SMD material name '{long} 00' is too long for studiomdl: a material line of 64 bytes or more "
        "(its line break included; this one has 73) is skipped by Source's and overflows GoldSrc's"
    )
    assert warnings(caplog.records) == [first, f'{out}: 19 more like "{first}"; -v lists them']
    assert [m.name for m in meshreducer.load(out).materials] == [f"{long} {i:02}" for i in range(n)]


def test_a_block_collects_only_its_own_thread_and_leaves_nothing_behind(caplog):
    obj_log = logging.getLogger("meshreducer.io.obj")

    def warn_twice():
        obj_log.warning("%s: same %d", "other", 1)
        obj_log.warning("%s: same %d", "other", 2)

    with caplog.at_level(logging.WARNING), summarised("here"):
        thread = threading.Thread(target=warn_twice)
        thread.start()
        thread.join()
    assert warnings(caplog.records) == ["other: same 1", "other: same 2"]

    caplog.clear()
    with caplog.at_level(logging.WARNING):
        warn_twice()  # after the block: no collector
    assert warnings(caplog.records) == ["other: same 1", "other: same 2"]


def test_the_summary_comes_also_when_the_read_fails(tmp_path, caplog):
    path = tmp_path / "bad.obj"
    path.write_text(SQUARE + "odd0\nodd1\nodd2\n")  # no faces: an error after the statements are read
    with caplog.at_level(logging.WARNING):
        try:
            meshreducer.load(path)
        except meshreducer.MeshFormatError:
            pass
        else:
            raise AssertionError("a file without faces is an error")
    assert warnings(caplog.records)[-1].startswith(f"{path}: 2 more like ")


def test_the_dwarf_loads_without_warnings(corpus, caplog):
    with caplog.at_level(logging.WARNING):
        model = meshreducer.load(corpus / "goldsrc-dwarf" / "ref.SMD", [corpus / "goldsrc-dwarf" / "run.SMD"])
    assert warnings(caplog.records) == []
    assert all(m.texture is not None for m in model.materials)
