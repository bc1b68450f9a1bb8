"""The package's top level: what `import meshreducer` offers stays what it documents."""

from __future__ import annotations

import importlib
import subprocess
import sys


def test_simplify_stays_callable_after_submodule_imports():
    # A regression: importing a module of the simplify package rebound the top-level name to the package.
    code = (
        "import meshreducer.simplify.quadric, meshreducer.simplify.weights, meshreducer.simplify.api\n"
        "import meshreducer\n"
        "assert callable(meshreducer.simplify), meshreducer.simplify\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_public_names_exist():
    mr = importlib.import_module("meshreducer")
    for name in mr.__all__:
        assert hasattr(mr, name), name
    assert issubclass(mr.MeshFormatError, ValueError)
