"""The install's one build step: the package's numba kernels, compiled ahead of time.

Everything else is in pyproject.toml. `build_ext` runs ``meshreducer._kernels_build``, which compiles
the kernels (numba's pycc and a C compiler) into extension modules beside the sources. Where that
fails (no compiler, no Python headers), the install goes on without them and numba compiles each
kernel on its first use instead, as before: slower to start, the same results.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

SRC = Path(__file__).resolve().parent / "src"


class BuildKernels(build_ext):
    def run(self) -> None:
        folder = SRC / "meshreducer" if self.inplace or getattr(self, "editable_mode", False) else None
        folder = folder or Path(self.build_lib) / "meshreducer"
        self._made = []
        sys.path.insert(0, str(SRC))
        from meshreducer._kernels_build import command

        print("building meshreducer's kernels (about a minute)", file=sys.stderr, flush=True)
        done = subprocess.run(command([str(folder)]))
        if done.returncode != 0:
            print(
                "warning: meshreducer's kernels were not compiled ahead of time; numba will compile "
                "each on its first use",
                file=sys.stderr,
            )
            return
        self._made = [
            p
            for p in folder.iterdir()
            if p.name == "_kernels.json" or (p.name.startswith("_kernels_") and p.suffix in (".so", ".pyd"))
        ]

    def get_outputs(self) -> list[str]:
        return [str(p) for p in getattr(self, "_made", [])]


# A placeholder: setuptools runs build_ext (and tags the wheel for this platform) only for a
# distribution that has an extension; `BuildKernels` makes the real ones.
setup(ext_modules=[Extension("meshreducer._kernels", sources=[])], cmdclass={"build_ext": BuildKernels})
