"""The package's top level: what `import meshreducer` offers stays what it documents."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np


def test_simplify_stays_callable_after_submodule_imports():
    # A regression: importing a module of the simplify package rebound the top-level name to the package.
    code = (
        "import meshreducer.simplify.quadric, meshreducer.simplify.weights, meshreducer.simplify.api\n"
        "import meshreducer.simplify.shortest_edge as se\n"
        "import meshreducer\n"
        "assert callable(meshreducer.simplify), meshreducer.simplify\n"
        "assert callable(se.simplify_mesh)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_simplify_called_from_the_top_level():
    import meshreducer
    from meshreducer.model import Mesh, Model

    grid = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), indexing="ij"), -1).reshape(-1, 2)
    positions = np.c_[grid, np.zeros(len(grid))]
    quads = [
        (i * 5 + j, (i + 1) * 5 + j, (i + 1) * 5 + j + 1, i * 5 + j + 1) for i in range(4) for j in range(4)
    ]
    triangles = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    mesh = Mesh(positions, np.tile([0.0, 0, 1], (25, 1)), grid / 4, triangles, np.zeros(32))
    out = meshreducer.simplify(Model(mesh), triangles=8)
    assert abs(out.mesh.triangle_count - 8) <= 2


def test_public_names_exist():
    mr = importlib.import_module("meshreducer")
    for name in mr.__all__:
        assert hasattr(mr, name), name
    assert issubclass(mr.MeshFormatError, ValueError)


def test_importing_the_package_and_starting_the_cli_load_no_kernels():
    # numba and the kernel modules cost most of a start; a command imports them when it needs them
    code = (
        "import sys, meshreducer, meshreducer.cli\n"
        "assert 'numba' not in sys.modules, 'numba'\n"
        "assert meshreducer.Model.__name__ == 'Model' and 'numba' not in sys.modules\n"
        "assert callable(meshreducer.simplify) and callable(meshreducer.load)\n"
        "assert 'meshreducer._jit' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_every_exported_name_resolves():
    import meshreducer

    for name in meshreducer.__all__:
        assert getattr(meshreducer, name) is not None, name
    assert set(meshreducer.__all__) <= set(dir(meshreducer))
    assert set(meshreducer.__all__) == {*meshreducer._EXPORTS, "__version__", "simplify"}
