"""Compile the package's kernels ahead of time, for the argument types in ``_kernels_signatures.json``.

    python -m meshreducer._kernels_build [FOLDER]

writes extension modules ``_kernels_N`` and their index ``_kernels.json`` into FOLDER (default: the
package's own folder, which is what a development tree wants after a change to a kernel). The install
runs it (setup.py's ``build_ext``); `meshreducer._jit` then runs a kernel's compiled code for the
argument types it was built for, and numba's JIT for any other.

numba's pycc does the compiling: every listed kernel with the flags its decorator gives the JIT
(error model, reference counting, the GIL released), against numba's own dispatchers of the kernels
it calls, so that the code is the JIT's. The kernels are split into parts compiled side by side, one
process each, as many at once as there are cores.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent

# Parts compiled side by side, by kernel-name prefix (the last takes the rest). The collapse loops
# (run_pass, rank_span) are most of the work, so they have a part of their own.
_PARTS = (
    ("meshreducer.simplify.candidates.",),
    ("meshreducer.simplify.",),
    ("",),
)


def _load_kernels() -> None:
    """Import the kernel modules with the JIT's dispatchers and without the rest of the package (the
    build has numpy and numba, not the package's other dependencies)."""
    os.environ["MESHREDUCER_JIT"] = "1"  # kernels made now must not use an earlier build's code
    for sub in ("io", "simplify"):
        name = f"meshreducer.{sub}"
        if name not in sys.modules:
            stub = types.ModuleType(name)
            stub.__path__ = [str(_PACKAGE / sub)]
            stub.__package__ = name
            sys.modules[name] = stub


def _kernel(name: str):
    from ._jit import Kernel

    module_name, _, qualname = name.rpartition(".")
    found = importlib.import_module(module_name)
    for attribute in qualname.split("."):
        found = getattr(found, attribute)
    if not isinstance(found, Kernel):
        raise TypeError(f"{name} is not a kernel")
    return found


def numba_type(key):
    """The numba type of a `meshreducer._jit.type_key` read back from JSON."""
    import numpy as np
    from numba.core import types as nt
    from numba.np.numpy_support import from_dtype

    from . import _jit

    scalars = {"int": nt.int64, "float": nt.float64, "bool": nt.boolean, "none": nt.none}
    if isinstance(key, str):
        return scalars[key]
    tag, *rest = key
    if tag == "A":
        dtype, ndim, flags = rest
        layout = "C" if flags & _jit._C_CONTIGUOUS else "F" if flags & _jit._F_CONTIGUOUS else "A"
        return nt.Array(from_dtype(np.dtype(dtype)), ndim, layout, readonly=not flags & _jit._WRITEABLE)
    if tag == "S":
        return from_dtype(np.dtype(rest[0]))
    if tag == "T":
        return nt.BaseTuple.from_types([numba_type(item) for item in rest])
    raise ValueError(f"no numba type for {key!r}")


def _use_kernel_flags(flags_of: dict) -> None:
    """pycc compiles every export with one set of flags; ours need their decorator's (error model,
    reference counting, nogil for the wrapper), as the JIT would give them."""
    from numba.core.compiler import Flags
    from numba.core.registry import cpu_target
    from numba.pycc import compiler

    pycc_compile = compiler.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, library):
        options = flags_of.get(func)
        if options is not None:
            own = Flags()
            cpu_target.options.parse_as_flags(own, options)
            own.no_compile = flags.no_compile
            own.no_cpython_wrapper = flags.no_cpython_wrapper
            own.no_cfunc_wrapper = flags.no_cfunc_wrapper
            flags = own
        return pycc_compile(
            typingctx, targetctx, func, args, return_type, flags, locals=locals, library=library
        )

    compiler.compile_extra = compile_extra


def _use_host_features() -> None:
    """pycc targets a CPU by name and leaves its features to what LLVM assumes of that model; the JIT
    gives LLVM the features the machine reports. Take the JIT's: the same instructions (a virtual
    machine may hide some its model name implies), so the same code and results."""
    from numba.core import codegen

    codegen.AOTCPUCodegen._customize_tm_features = codegen.JITCPUCodegen._customize_tm_features


def _part_of(name: str) -> int:
    return next(i for i, prefixes in enumerate(_PARTS) if name.startswith(prefixes))


def build_part(part: int, folder: Path) -> dict:
    """Compile one part into ``folder/_kernels_{part}``; returns its index entries."""
    import warnings

    _load_kernels()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's deprecation notice: it is what we use, knowingly
        from numba.pycc import CC

    from ._jit import SIGNATURES

    signatures = json.loads((_PACKAGE / SIGNATURES).read_text())["kernels"]
    module = f"_kernels_{part}"
    _use_host_features()  # before the CC makes its code generator
    cc = CC(module)
    cc.output_dir = str(folder)
    cc.target_cpu = "host"  # the JIT's target: the same code, and it is built on the machine it runs on
    flags_of = {}
    entries: dict[str, list] = {}
    for name, keys in signatures.items():
        if _part_of(name) != part:
            continue
        kernel = _kernel(name)
        dispatcher = kernel.dispatcher
        flags_of[dispatcher.py_func] = dispatcher.targetoptions
        for key in keys:
            symbol = f"k{len(flags_of)}_{len(entries.get(name, ()))}"
            cc.export(symbol, tuple(numba_type(k) for k in key))(dispatcher.py_func)
            entries.setdefault(name, []).append([key, module, symbol])
    if not entries:
        return {}
    _use_kernel_flags(flags_of)
    cc.compile()
    return entries


def build(folder: Path = _PACKAGE, jobs: int | None = None) -> Path:
    """Compile every part, side by side, and write the index last (a failed part leaves none)."""
    from ._jit import COMPILED_INDEX, kernel_modules, sources_digest

    folder.mkdir(parents=True, exist_ok=True)
    index_path = folder / COMPILED_INDEX
    index_path.unlink(missing_ok=True)  # no index while the modules are being replaced
    jobs = jobs or len(os.sched_getaffinity(0))
    started = time.perf_counter()

    def run(part: int) -> dict:
        done = subprocess.run(command(["--part", str(part), str(folder)]), capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"kernel part {part} did not compile:\n{done.stderr[-4000:]}")
        return json.loads(done.stdout.splitlines()[-1])

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        parts = list(pool.map(run, range(len(_PARTS))))
    kernels = {name: entries for part in parts for name, entries in part.items()}
    modules = sorted({module for entries in kernels.values() for _, module, _ in entries})
    files = [path.relative_to(_PACKAGE).as_posix() for path in kernel_modules()]
    index = {"sources": sources_digest(files), "source_files": files, "modules": modules, "kernels": kernels}
    index_path.write_text(json.dumps(index))
    print(
        f"compiled {sum(map(len, kernels.values()))} kernel signatures into {len(modules)} modules "
        f"in {time.perf_counter() - started:.0f} s",
        file=sys.stderr,
    )
    return index_path


def command(argv: list[str]) -> list[str]:
    """How to run this module with `argv` in a new process, from the sources beside it. Not by
    PYTHONPATH: pip's build environment drops from sys.path every folder the environment's .pth files
    name, and an editable install's .pth names this very folder (a reinstall then found no package)."""
    start = f"import sys; sys.path.insert(0, {str(_PACKAGE.parent)!r}); from meshreducer._kernels_build import main"
    return [sys.executable, "-c", f"{start}; main({argv!r})"]


def main(argv: list[str]) -> None:
    if argv[:1] == ["--part"]:
        print(json.dumps(build_part(int(argv[1]), Path(argv[2]))))
        return
    build(Path(argv[0]) if argv else _PACKAGE)


if __name__ == "__main__":
    main(sys.argv[1:])
