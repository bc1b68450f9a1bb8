"""The kernels compiled at install (meshreducer._kernels_build): used for the types they were built
for, the same results as numba's JIT, the JIT for anything else or when the sources changed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshreducer import _jit

# the read-only copy of the package as another user's install leaves it (the fixture `installed`),
# and how to run as that user
from test_kernel_cache import (  # noqa: F401
    _interpreter_runs_as_the_other_user,
    _owned_by_runner,
    installed,
    run_as_other_user,
)

PACKAGE = Path(_jit.__file__).parent


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, **env}
    for name in ("MESHREDUCER_JIT", "NUMBA_DISABLE_JIT", "MESHREDUCER_RECORD_KERNELS"):
        if name not in env:
            environment.pop(name, None)
    run = subprocess.run(
        [sys.executable, "-c", code], env=environment, capture_output=True, text=True, timeout=900
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def built() -> None:
    """The install compiles the kernels (setup.py); a tree without them was installed without."""
    if not (PACKAGE / _jit.COMPILED_INDEX).exists():
        pytest.fail(
            f"no compiled kernels in {PACKAGE}: the install did not build them (see pip's output), "
            "or build them with: python -m meshreducer._kernels_build"
        )
    if _jit._flag("MESHREDUCER_JIT"):
        pytest.skip("MESHREDUCER_JIT is set: the compiled kernels are off in this run")
    assert _jit._compiled(), "the compiled kernels are not of these sources: rebuild them"


# The demo's whole path in one process: the sample read, its LOD set made and measured in its poses,
# written in every format, read back, rendered. With the compiled kernels, numba is never imported;
# with the JIT, every compile of a kernel of ours is noted with its argument types as numba saw them.
DEMO = """
import json, os, sys, tempfile, hashlib
compiled = {}
if os.environ.get("MESHREDUCER_JIT"):
    from numba.core import event, types
    class Noted(event.Listener):
        def on_start(self, ev):
            pass
        def on_end(self, ev):
            f = ev.data["dispatcher"].py_func
            name = f"{f.__module__}.{f.__qualname__}"
            if name.startswith("meshreducer."):
                compiled.setdefault(name, []).append([str(a) for a in ev.data["args"]])
                compiled[name][-1].append(str(tuple(types.unliteral(a) for a in ev.data["args"])))
    event.register("numba:compile", Noted())
from meshreducer.cli import main
out = tempfile.mkdtemp()
main(["demo", "-o", out, "-q"], standalone_mode=False)
import meshreducer
from meshreducer import metrics, sample
paths = sample.write(tempfile.mkdtemp())
model = meshreducer.load(paths["reference"], animations=[paths["animation"]])
lod = meshreducer.simplify(model, ratio=0.25)
distance = metrics.posed_distance(model, lod, frames=3, samples=3000)
for name in ("lod.glb", "lod.obj", "lod.smd"):
    meshreducer.save(lod, out + "/" + name)
    meshreducer.load(out + "/" + name)
digest = hashlib.sha256(lod.mesh.positions.tobytes() + lod.mesh.triangles.tobytes()).hexdigest()
result = {"numba": "numba" in sys.modules, "digest": digest, "rms": distance["rms"], "compiled": compiled}
print(json.dumps(result))
"""


@pytest.mark.gl
def test_the_demos_path_runs_on_the_compiled_kernels_alone_with_the_jits_results(built, tmp_path):
    ahead = json.loads(_python(DEMO).stdout.splitlines()[-1])
    assert ahead["numba"] is False, "a kernel of the demo's path was not compiled ahead of time"
    jit = json.loads(
        _python(DEMO, MESHREDUCER_JIT="1", NUMBA_CACHE_DIR=str(tmp_path)).stdout.splitlines()[-1]
    )
    assert jit["numba"] is True
    assert (ahead["digest"], ahead["rms"]) == (jit["digest"], jit["rms"])

    # numba compiles a kernel called with a constant for its literal value; where the variable is an
    # int64 a moment later that is a second compile of the same code, seconds of a first run each
    assert "meshreducer.simplify.collapse.evaluate_edge" in jit["compiled"]  # the JIT reached the engine
    twice = {
        name: [args[:-1] for args in variants]
        for name, variants in jit["compiled"].items()
        if len({args[-1] for args in variants}) < len(variants)
    }
    assert twice == {}


PROBE = """
import json, sys
import numpy as np
from meshreducer import _jit, geometry
points = np.random.default_rng(1).normal(size=(50, 3))
print(json.dumps({
    "compiled": len(_jit._compiled()),
    "bounds": [b.tolist() for b in geometry.column_bounds(points)],
    "bounds32": [b.tolist() for b in geometry.column_bounds(points.astype(np.float32))],
    "numba": "numba" in sys.modules,
}))
"""


def test_other_argument_types_go_to_the_jit_with_the_same_answer(built, tmp_path):
    run = json.loads(_python(PROBE, NUMBA_CACHE_DIR=str(tmp_path)).stdout)
    points = np.random.default_rng(1).normal(size=(50, 3))
    expected = np.stack([points.min(axis=0), points.max(axis=0)])
    assert np.asarray(run["bounds"]).shape == expected.shape
    np.testing.assert_array_equal(run["bounds"], expected)
    np.testing.assert_allclose(run["bounds32"], expected, rtol=1e-6)
    assert run["numba"] is True, "float32 is not a compiled type: the JIT must have run it"


def test_a_changed_source_turns_the_compiled_kernels_off(built, tmp_path):
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "meshreducer", ignore=shutil.ignore_patterns("__pycache__"))
    check = "import json; from meshreducer import _jit; print(json.dumps(len(_jit._compiled())))"
    env = {"PYTHONPATH": str(site), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    assert json.loads(_python(check, **env).stdout) > 0, "an unchanged copy uses its compiled kernels"
    geometry = site / "meshreducer" / "geometry.py"
    geometry.write_text(geometry.read_text() + "\n# an edit\n")
    assert json.loads(_python(check, **env).stdout) == 0
    assert json.loads(_python(PROBE, **env).stdout)["bounds"]  # and the JIT runs the edited kernels


def test_recording_lists_each_kernel_with_the_types_it_was_called_with(tmp_path):
    record = tmp_path / "kernels.jsonl"
    _python(PROBE, MESHREDUCER_RECORD_KERNELS=str(record), NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    lines = [json.loads(line) for line in record.read_text().splitlines()]
    bounds = sorted(key for name, key in lines if name == "meshreducer.geometry.column_bounds")
    c_writeable = _jit._C_CONTIGUOUS | _jit._WRITEABLE
    assert bounds == [[["A", "<f4", 2, c_writeable]], [["A", "<f8", 2, c_writeable]]]


def test_a_type_key_is_what_numba_dispatches_on():
    from numba import typeof

    from meshreducer._kernels_build import numba_type

    rng = np.random.default_rng(0)
    buffer = np.frombuffer(b"\0" * 81, dtype=np.uint8)
    values = [
        rng.normal(size=(4, 3)),
        np.asfortranarray(rng.normal(size=(4, 3))),
        rng.normal(size=(4, 3))[:, 1],
        np.zeros(0, np.int32),
        buffer,
        buffer[1:].view(np.float64),  # read-only (and unaligned, which numba does not type)
        np.int64(3),
        np.float32(2.0),
        np.bool_(True),
        3,
        2.5,
        True,
        (np.zeros(2), np.zeros(3, np.int8)),
        (1, 2),
    ]
    for value in values:
        key = json.loads(json.dumps(_jit._json_key(_jit.type_key(value))))
        assert numba_type(key) == typeof(value), value
        assert _jit._frozen(key) == _jit.type_key(value)


READ_ONLY = """
import json, sys
import meshreducer
from meshreducer import _jit, sample
lod = meshreducer.simplify(sample.load(), ratio=0.5)
print(json.dumps({"package": meshreducer.__file__, "compiled": len(_jit._compiled()),
                  "numba": "numba" in sys.modules, "triangles": len(lod.mesh.triangles)}))
"""


def test_a_read_only_install_of_another_user_runs_its_compiled_kernels_and_writes_nothing(built, installed):  # noqa: F811
    top = installed
    _interpreter_runs_as_the_other_user()
    run = run_as_other_user(top, _owned_by_runner(top / "home"), READ_ONLY)
    facts = json.loads(run.stdout.splitlines()[-1])
    assert Path(facts["package"]).is_relative_to(top)
    assert facts["compiled"] > 0 and facts["numba"] is False and facts["triangles"] > 0
    written = [p for p in top.rglob("*") if p.is_file() and "site-packages" not in p.parts]
    assert written == [], "a run on compiled kernels has nothing to cache"
