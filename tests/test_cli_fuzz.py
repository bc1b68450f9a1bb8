"""The command line as processes, on random files with random options: it either does the job (exit 0,
output that reads back) or says in one line what is wrong (exit 2). Never a traceback, never a crash.

Each example is a whole process (about a second with warm kernels), so the run is short; raise
MESHREDUCER_FUZZ_EXAMPLES to search longer.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import meshreducer
from conftest import stderr_lines

EXAMPLES = int(os.environ.get("MESHREDUCER_FUZZ_EXAMPLES", "20"))

numbers = st.one_of(
    st.integers(-5, 12).map(str),
    st.floats(-10, 10, allow_nan=False).map(lambda x: f"{x:.6g}"),
    st.sampled_from(["nan", "inf", "-inf", "1e300", "-1e308", "1e-320", "0x10", "1,5", "", "+", "."]),
)
obj_lines = st.one_of(
    st.lists(numbers, min_size=3, max_size=7).map(lambda xs: "v " + " ".join(xs)),
    st.lists(numbers, min_size=2, max_size=3).map(lambda xs: "vt " + " ".join(xs)),
    st.lists(numbers, min_size=3, max_size=3).map(lambda xs: "vn " + " ".join(xs)),
    st.lists(
        st.tuples(st.integers(-6, 8), st.sampled_from(["", "/", "//", "/1", "/1/1", "//1", "/x"])),
        min_size=1,
        max_size=6,
    ).map(lambda cs: "f " + " ".join(f"{i}{rest}" for i, rest in cs)),
    st.sampled_from(
        ["usemtl a", "usemtl", "mtllib missing.mtl", "o part", "g", "s off", "l 1 2", "# note", ""]
    ),
    st.text(max_size=12),
)
smd_lines = st.one_of(
    st.sampled_from(
        ["version 1", "nodes", "end", "skeleton", "triangles", "time 0", "time 1", "time -3", 'x "bone" -1']
    ),
    st.tuples(st.integers(-1, 3), st.sampled_from(['"root"', '"b1"', "noquote", '""'])).map(
        lambda t: f"{t[0]} {t[1]} {t[0] - 1}"
    ),
    st.lists(numbers, min_size=6, max_size=14).map(" ".join),
    st.sampled_from(["skin.bmp", "a b.tga", ""]),
)
# A valid start, so that the random lines reach past the header into the blocks.
SMD_START = [
    "version 1",
    "nodes",
    '0 "root" -1',
    "end",
    "skeleton",
    "time 0",
    "0 0 0 0 0 0 0",
    "end",
    "triangles",
]


@st.composite
def model_file(draw) -> tuple[str, bytes]:
    kind = draw(st.sampled_from(["obj", "smd", "bytes"]))
    if kind == "obj":
        lines = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "f 1 2 3", *draw(st.lists(obj_lines, max_size=25))]
        return ".obj", "\n".join(draw(st.permutations(lines))).encode()
    if kind == "smd":
        head = draw(st.integers(0, len(SMD_START)))
        return ".smd", "\n".join(SMD_START[:head] + draw(st.lists(smd_lines, max_size=25))).encode()
    return draw(st.sampled_from([".obj", ".smd"])), draw(st.binary(max_size=200))


commands = st.one_of(
    st.just(["info"]),
    st.just(["info", "--json"]),
    st.tuples(st.just("convert"), st.sampled_from(["out.obj", "out.smd", "out.txt"])).map(list),
    st.tuples(
        st.just("reduce"),
        st.sampled_from([["--ratio", "0.5"], ["--ratio", "0"], ["--ratio", "2"], ["--triangles", "1"], []]),
        st.sampled_from(["out.obj", "out.smd"]),
        st.sampled_from(["quadric", "shortest-edge"]),
    ).map(lambda t: [t[0], *t[1], "-o", t[2], "--method", t[3], "-q"]),
)


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("meshreducer")
    cmd = [exe] if exe else [sys.executable, "-m", "meshreducer"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(model_file(), commands)
def test_every_command_succeeds_or_fails_in_one_line(file, command):
    suffix, data = file
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        src = folder / f"model{suffix}"
        src.write_bytes(data)
        name, *rest = command
        args = [name, str(src), *rest]
        proc = _cli(args, folder)
        assert "Traceback" not in proc.stderr, proc.stderr
        assert proc.returncode in (0, 2), (args, proc.returncode, proc.stderr)
        problems = [
            line for line in stderr_lines(proc.stderr) if not line.startswith("meshreducer: WARNING: ")
        ]
        if proc.returncode == 2:
            assert len(problems) == 1 and problems[0].startswith("meshreducer: error: "), proc.stderr
            return
        assert problems == [], proc.stderr
        if command == ["info", "--json"]:
            facts = json.loads(proc.stdout)
            assert facts["triangles"] >= 0
            assert all(math.isfinite(v) for corner in facts["bbox"] for v in corner)
        outputs = [folder / a for a in rest if a.startswith("out.")]
        for out in outputs:
            model = meshreducer.load(out)  # what we wrote reads back
            if model.mesh.triangle_count == 0:  # an SMD without triangles converts to an animation SMD
                assert name == "convert" and out.suffix == ".smd", proc.stdout
                assert model.animations and model.animations[0].frame_count >= 1
