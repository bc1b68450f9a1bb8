"""Shared fixtures. Real models come from ../shared/corpus; tests that need them skip, with the reason
shown in the summary (-ra), when the folder is absent."""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import stat
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORPUS = Path(os.environ.get("MESHREDUCER_CORPUS", ROOT.parent / "shared" / "corpus"))


@pytest.fixture(scope="session")
def corpus() -> Path:
    if not CORPUS.is_dir():
        pytest.skip(f"corpus folder {CORPUS} is absent (set MESHREDUCER_CORPUS to its path)")
    return CORPUS


@pytest.fixture(scope="module")
def gl_context():
    """A headless OpenGL 3.3 context (EGL, Mesa llvmpipe without a GPU). Without one the test skips,
    except on CI (CI=true), which installs Mesa: there a missing context is a failure."""
    from meshreducer.render import GLUnavailableError, create_offscreen_context
    from meshreducer.render.headless import release_offscreen_context

    try:
        ctx = create_offscreen_context()
    except GLUnavailableError as e:
        if os.environ.get("CI", "").strip().lower() in ("true", "1", "yes"):
            pytest.fail(f"CI has no OpenGL context: {e}")
        pytest.skip(str(e))
    yield ctx
    release_offscreen_context(ctx)


def stderr_lines(text: str) -> list[str]:
    """The lines a command wrote on stderr, less the first-run kernel notice (which depends on what
    earlier tests left in the kernel cache, not on the command)."""
    from meshreducer._console import NOTICE

    return [line for line in text.strip().splitlines() if not line.startswith(NOTICE)]


@functools.cache
def model_tool():
    """tools/make_test_models.py as a module: the engine tests' made models (spider, chair, fans)."""
    spec = importlib.util.spec_from_file_location("make_test_models", ROOT / "tools" / "make_test_models.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@contextlib.contextmanager
def umask(mask: int):
    """The process's umask set to `mask` within the block (the tests of saved files' modes)."""
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)
