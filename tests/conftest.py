"""Shared fixtures. Real models come from ../shared/corpus; tests that need them skip, with the reason
shown in the summary (-ra), when the folder is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORPUS = Path(os.environ.get("MESHREDUCER_CORPUS", ROOT.parent / "shared" / "corpus"))


@pytest.fixture(scope="session")
def corpus() -> Path:
    if not CORPUS.is_dir():
        pytest.skip(f"corpus folder {CORPUS} is absent (set MESHREDUCER_CORPUS to its path)")
    return CORPUS
