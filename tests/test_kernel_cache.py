"""The kernel cache as users meet it: an installed package they cannot write, a first run that says
what it is doing, later runs that load instead of compiling."""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from meshreducer._console import KernelNotice

PACKAGE = Path(__import__("meshreducer").__file__).parent

# One small kernel, called in a fresh process; prints where numba found it and whether it compiled.
PROBE = """
import json, logging, sys
import numpy as np
logging.basicConfig(level=logging.DEBUG, stream=sys.stderr, format="%(name)s %(message)s")
import meshreducer
from meshreducer import geometry as k
assert k.canonical_bits(np.int64(-2**63)) == 0  # the bits of -0.0
print(json.dumps({
    "package": meshreducer.__file__,
    "hits": sum(k.canonical_bits.stats.cache_hits.values()),
    "misses": sum(k.canonical_bits.stats.cache_misses.values()),
}))
"""


def _other_user() -> list[str]:
    """How to run a command as a user who cannot write the copied package: `nobody` when we are root
    (root writes through any mode bits), ourselves otherwise (the copy is made read-only)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.fail("running as root needs util-linux's setpriv to test as another user")
    return [setpriv, "--reuid=nobody", "--regid=nogroup", "--clear-groups"]


def _owned_by_runner(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() == 0:
        os.chown(path, 65534, 65534)
    return path


@pytest.fixture
def installed() -> Iterator[Path]:
    """A read-only copy of the package, as a non-editable install of another user leaves it."""
    top = Path(tempfile.mkdtemp(prefix="meshreducer-ro-"))
    top.chmod(0o755)  # mkdtemp's 0700 would keep the other user out altogether
    site = top / "site-packages"
    shutil.copytree(PACKAGE, site / "meshreducer", ignore=shutil.ignore_patterns("__pycache__"))
    for p in [site, *site.rglob("*")]:
        mode = p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
        p.chmod(mode | stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    try:
        yield top
    finally:
        for p in [site, *site.rglob("*")]:
            p.chmod(p.stat().st_mode | stat.S_IWUSR)
        shutil.rmtree(top)


def _interpreter_runs_as_the_other_user() -> None:
    """This interpreter must start for the other user: one installed in root's home, or linked to a
    libpython there, does not (pyenv's shared builds), and that says nothing about our cache."""
    proc = subprocess.run([*_other_user(), sys.executable, "-c", "pass"], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"{sys.executable} does not start as another user: {proc.stderr.strip()[-200:]}")


def run_as_other_user(top: Path, home: Path, code: str, **env: str) -> subprocess.CompletedProcess:
    """`code` run by the other user on the read-only copy under `top`, with `home` as its home."""
    env = {
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
        "HOME": str(home),
        "TMPDIR": str(_owned_by_runner(top / "tmp")),
        "PYTHONPATH": str(top / "site-packages"),
        "PYTHONDONTWRITEBYTECODE": "1",
        **env,
    }
    proc = subprocess.run(
        [*_other_user(), sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _probe(top: Path, home: Path) -> dict:
    # these tests are of the JIT's cache, not of the kernels compiled ahead of time
    proc = run_as_other_user(top, home, PROBE, MESHREDUCER_JIT="1")
    facts = json.loads(proc.stdout.splitlines()[-1])
    facts["stderr"] = proc.stderr
    assert Path(facts["package"]).is_relative_to(top), "the probe must run the read-only copy"
    return facts


def test_a_read_only_install_caches_its_kernels_in_the_users_cache_folder(installed):
    _interpreter_runs_as_the_other_user()
    home = _owned_by_runner(installed / "home")
    first = _probe(installed, home)
    second = _probe(installed, home)
    assert (first["misses"], first["hits"]) == (1, 0)
    assert (second["misses"], second["hits"]) == (0, 1), "the second run compiled again"
    cached = list((home / ".cache" / "numba").rglob("*.nbi"))
    assert any("canonical_bits" in p.name for p in cached), cached
    assert not list((installed / "site-packages").rglob("__pycache__")), "wrote into the installed package"


def test_with_no_writable_cache_folder_the_kernels_are_cached_in_a_private_temporary_one(installed):
    _interpreter_runs_as_the_other_user()
    home = installed / "no-such-home"  # as for a service account: nothing of the user's can be written
    first = _probe(installed, home)
    second = _probe(installed, home)
    assert (first["misses"], second["misses"], second["hits"]) == (1, 0, 1)
    private = [p for p in (installed / "tmp").iterdir() if p.name.startswith("meshreducer-kernels-")]
    assert len(private) == 1 and stat.S_IMODE(private[0].stat().st_mode) == 0o700
    assert "using " + str(private[0]) in first["stderr"]


def test_a_compile_is_logged_once_with_its_kernel_and_a_cache_load_is_not(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "MESHREDUCER_JIT": "1"}
    runs = [
        subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=300)
        for _ in range(2)
    ]
    compiling = [
        [line for line in r.stderr.splitlines() if line.startswith("meshreducer.kernels")] for r in runs
    ]
    assert compiling[0][0] == "meshreducer.kernels compiling geometry.canonical_bits"
    assert compiling[0][1].startswith("meshreducer.kernels compiled geometry.canonical_bits in ")
    assert len(compiling[0]) == 2, "nested compiles belong to their caller"
    assert compiling[1] == []


def _record(level: int, message: str, name: str) -> logging.LogRecord:
    return logging.LogRecord("meshreducer.kernels", level, __file__, 0, message, (name,), None)


class _Terminal(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


@pytest.mark.parametrize("tty", [False, True])
def test_the_cli_says_once_that_it_compiles_and_when_it_is_done(tty):
    stream = _Terminal(tty)
    notice = KernelNotice(stream)
    notice.finish()
    assert stream.getvalue() == "", "no compile, no word"
    for name in ("io.smd._scan", "simplify.quadric.run_pass"):
        notice.emit(_record(logging.INFO, "compiling %s", name))
        notice.emit(_record(logging.DEBUG, "compiled %s in 1.0 s", name))
    notice.finish()
    text = stream.getvalue()
    assert text.count("first run: compiling the kernels") == 1
    assert "compiled 2 kernels in" in text.splitlines()[-1]
    if tty:
        assert "simplify.quadric.run_pass" in text, "the live line names the kernel under way"
    else:
        assert "\r" not in text and len(text.splitlines()) == 2, "a log gets two clean lines"


def test_the_notice_counts_one_kernel_in_the_singular():
    stream = _Terminal(False)
    notice = KernelNotice(stream)
    notice.emit(_record(logging.INFO, "compiling %s", "io.smd._scan"))
    notice.emit(_record(logging.DEBUG, "compiled %s in 1.0 s", "io.smd._scan"))
    notice.finish()
    assert "compiled 1 kernel in" in stream.getvalue().splitlines()[-1]


STALE_PROBE = """
import json
import numpy as np
from meshreducer.simplify import wedges
# 1 and 2 are different bits; equal only if canonical_bits (geometry.py, another module) says so
print(json.dumps({"equal": bool(wedges._canonical_equal(np.int64(1), np.int64(2)))}))
"""


def test_a_change_in_a_module_a_kernel_calls_into_compiles_the_kernel_anew(tmp_path):
    # numba checks only the stamp of a kernel's own file; ours must also see the modules it calls into
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "meshreducer", ignore=shutil.ignore_patterns("__pycache__"))
    env = {
        **os.environ,
        "PYTHONPATH": str(site),
        "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
        "MESHREDUCER_JIT": "1",
    }
    env.pop("NUMBA_DISABLE_JIT", None)

    def probe() -> bool:
        proc = subprocess.run([sys.executable, "-c", STALE_PROBE], env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return json.loads(proc.stdout.splitlines()[-1])["equal"]

    assert probe() is False
    assert probe() is False  # now from the cache
    geometry = site / "meshreducer" / "geometry.py"
    text = geometry.read_text()
    marker = '    a signalling NaN quiet, as the addition would make them, without a pass that copies the array."""\n'
    assert marker in text
    geometry.write_text(text.replace(marker, marker + "    return 7\n"))
    assert probe() is True, "the kernel in wedges.py ran its stale cached code"


BLAS_PROBE = """
import json, sys
import numpy as np
import numba
from meshreducer import geometry as k
k.canonical_bits(np.int64(5))
loaded_scipy = "scipy.linalg" in sys.modules
dot = numba.njit(lambda a, b: np.dot(a, b))(np.eye(2), np.ones(2))  # numba's BLAS, asked for
print(json.dumps({"scipy_linalg_before_blas": loaded_scipy, "dot": dot.tolist()}))
"""


def test_a_kernel_loads_without_numbas_blas_probe_and_blas_still_works_when_asked(tmp_path):
    pytest.importorskip("scipy.linalg", reason="the probe only costs anything where scipy is installed")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "MESHREDUCER_JIT": "1"}
    run = subprocess.run(
        [sys.executable, "-c", BLAS_PROBE], env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result == {"scipy_linalg_before_blas": False, "dot": [1.0, 1.0]}
