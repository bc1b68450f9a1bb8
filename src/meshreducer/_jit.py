"""One decorator for every numba kernel of the package.

Kernels are compiled once and cached on disk (`cache=True`); set ``NUMBA_DISABLE_JIT=1`` to run the
same kernels as plain Python, which tests can use to compare.

Numba keeps the cache beside the sources (``__pycache__``) and, where that folder is read-only (an
installed package of another user), in the user's cache folder (``$XDG_CACHE_HOME/numba``, else
``~/.cache/numba``); ``NUMBA_CACHE_DIR`` overrides both. Where none of them can be written (a user
with no home, a read-only container), numba refuses to define a cached kernel at all; we then cache in
a folder of this user's under the temporary directory instead (`_cache_fallback`).

A cached kernel is only as fresh as the stamp numba checks, which is that of the kernel's own source
file; but our kernels inline helpers of other modules (the collapse loop of candidates.py inlines
collapse.py and quadrics.py), so a change there left a stale kernel in use. Our kernels' stamp is
therefore that of every kernel module of the package together (`_kernel_sources_stamp`): a change to
any of them, or a new version installed, compiles them all anew.

numba types a constant as its literal value (``Literal[int](0)``), and a kernel called with one is
compiled for that value: once more per constant passed, and once more even where the variable is an
int64 a moment later (a counter that starts at 0; type inference passes through the literal first,
and each pass compiles what it sees). Such variables therefore start as ``np.int64(0)``, and
constant arguments are passed as ``np.int64``, ``np.float64`` or ``np.bool_``; the duplicates had
cost about 6 s of the demo's first run.

A kernel missing from the cache is compiled on first use, which takes seconds. Each such compile is
logged to the ``meshreducer.kernels`` logger (INFO ``compiling NAME`` when it starts, DEBUG
``compiled NAME in S s`` when it ends; nested kernels are part of their caller), so that a front end
can say what the wait is for.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import numba
from numba.core import caching, event

log = logging.getLogger(__name__)
compile_log = logging.getLogger("meshreducer.kernels")


def _cache_fallback() -> None:
    """Point numba at a private folder under the temporary directory when it finds no cache folder
    it can write for this package (it would raise on the first ``cache=True`` kernel)."""
    try:
        caching.FunctionCache(_cache_fallback)  # numba's own search, for a function of this package
        return
    except RuntimeError:
        pass
    folder = Path(tempfile.gettempdir()) / f"meshreducer-kernels-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    numba.config.CACHE_DIR = str(folder)
    log.info("no writable kernel cache beside the package or in the user's cache folder; using %s", folder)


_PACKAGE = Path(__file__).resolve().parent


@functools.cache
def _kernel_sources_stamp() -> str:
    """One stamp for every module of the package that defines kernels (those that import this one)."""
    parts = []
    for path in sorted(_PACKAGE.rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
            stat = path.stat()
        except OSError:
            continue
        if path.name == "_jit.py" or "_jit import" in text:
            parts.append((path.relative_to(_PACKAGE).as_posix(), stat.st_mtime_ns, stat.st_size))
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _package_stamped(locator: type) -> type:
    """`locator` (one of numba's cache locators) with the package's stamp for our kernels."""

    class PackageStamped(locator):
        def get_source_stamp(self):
            return _kernel_sources_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                ours = Path(py_file).resolve().is_relative_to(_PACKAGE)
            except (OSError, ValueError):
                ours = False
            return super().from_function(py_func, py_file) if ours else None

    PackageStamped.__name__ = PackageStamped.__qualname__ = f"PackageStamped{locator.__name__}"
    return PackageStamped


def _stamp_kernels_by_package() -> None:
    impl = caching.CompileResultCacheImpl
    ours = []
    for name in ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator"):
        locator = getattr(caching, name, None) or getattr(caching, "_" + name, None)  # numba < 0.61: private
        if locator is not None:
            ours.append(_package_stamped(locator))
    impl._locator_classes = ours + [
        c for c in impl._locator_classes if not c.__name__.startswith("PackageStamped")
    ]


def _skip_blas_probe() -> None:
    """Import numba's array maths without its BLAS probe.

    Where scipy is installed, that module imports scipy.linalg to learn whether BLAS is there. The
    first kernel of every process, compiled or loaded from the cache, imports the module, and that
    probe cost 0.38 s of a warm `reduce` (cProfile of `meshreducer reduce` on the goblin, this
    2-core machine). No kernel of ours calls BLAS. The one function that consults the probe's answer
    falls back to a plain loop, and numba's linear algebra still imports scipy when it is used."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return  # imported already: nothing left to save
    from numba.np import linalg

    probe = linalg.ensure_blas

    def not_probed() -> None:
        raise ImportError("BLAS not probed")

    linalg.ensure_blas = not_probed
    try:
        from numba.np import arraymath
    finally:
        linalg.ensure_blas = probe
    arraymath.ensure_blas = probe


_cache_fallback()
_stamp_kernels_by_package()
_skip_blas_probe()

jit = functools.partial(numba.njit, cache=True, nogil=True)

# The simplifier's three kinds of kernel. Divisions are guarded where it matters: no Python exception
# checks in the kernels (error_model="numpy").
kernel = jit(error_model="numpy")
# the loops over candidates and collapses: without reference counting (they allocate nothing; their
# callers pass scratch space), which had cost a fifth of their time in atomic increments and decrements
loop_kernel = jit(error_model="numpy", _nrt=False)
# the per-collapse helpers: a numba call that passes arrays costs as much as a helper's work, so LLVM
# is told to inline them into their loops. Compiled once each, rather than typed anew into every caller
# (numba's own inline="always"), they cut the compile time of a goblin `reduce`'s simplify kernels
# from 67.2 and 67.9 s to 63.2 and 57.1 s (empty cache, two rounds alternating with the old way; this
# 2-core machine), and the loops ran in the same time (bunny to 10% and the 900k mesh to 2%, best of 3,
# side by side). numba compiles each with the flags of its first caller: in the loops, without
# reference counting.
inline_kernel = jit(error_model="numpy", forceinline=True)


class _CompileLog(event.Listener):
    """Logs the outermost compile of each of our kernels (a cache miss: loads from the cache send no
    event). numba compiles under one lock, so one stack serves every thread."""

    def __init__(self) -> None:
        self._started: list[tuple[str, float]] = []

    def on_start(self, ev: event.Event) -> None:
        function = ev.data["dispatcher"].py_func
        name = f"{function.__module__}.{function.__qualname__}"
        if not self._started and name.startswith("meshreducer."):
            compile_log.info("compiling %s", name.removeprefix("meshreducer."))
        self._started.append((name, time.perf_counter()))

    def on_end(self, ev: event.Event) -> None:
        name, started = self._started.pop()
        if not self._started and name.startswith("meshreducer."):
            compile_log.debug(
                "compiled %s in %.1f s", name.removeprefix("meshreducer."), time.perf_counter() - started
            )


event.register("numba:compile", _CompileLog())


def _prefetch_python(array, index):
    """Without the JIT a prefetch is nothing."""


def _make_prefetch():
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def prefetch(typingctx, array, index):
        """Start loading the cache line of array[index] (its row, for a 2-D array) without waiting for it.

        The collapse loop reads candidates in cost order, which is random in memory, and a collapse's
        reads depend on one another (vertex, then its corner list, then its triangles): prefetching them
        level by level puts them in flight together."""
        if not isinstance(array, types.Array) or not isinstance(index, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            array_type = signature.args[0]
            view = context.make_array(array_type)(context, builder, args[0])
            first = context.cast(builder, args[1], signature.args[1], types.intp)
            zero = context.get_constant(types.intp, 0)
            indices = [first] + [zero] * (array_type.ndim - 1)
            pointer = cgutils.get_item_pointer(context, builder, array_type, view, indices, wraparound=False)
            byte_pointer = ir.IntType(8).as_pointer()
            i32 = ir.IntType(32)
            function_type = ir.FunctionType(ir.VoidType(), [byte_pointer, i32, i32, i32])
            function = cgutils.get_or_insert_function(builder.module, function_type, "llvm.prefetch.p0")
            # read access, high temporal locality, data cache
            builder.call(function, [builder.bitcast(pointer, byte_pointer), i32(0), i32(3), i32(1)])
            return context.get_dummy_value()

        return types.void(array, index), codegen

    return prefetch


prefetch = _prefetch_python if numba.config.DISABLE_JIT else _make_prefetch()
