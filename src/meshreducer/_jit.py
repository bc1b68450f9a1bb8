"""One decorator for every numba kernel of the package, and the two ways a kernel runs.

**Compiled ahead of time.** The install compiles the kernels into extension modules
(`meshreducer._kernels_build`, numba's pycc) for the argument types the commands pass them, listed in
``_kernels_signatures.json``. A kernel called with one of those types runs that code, and a process
that needs no other never imports numba: numba's import and its first kernel had cost about 0.9 s of
every warm command, and the first run after an install compiled for a minute. The compiled code is
only used while it matches the sources it was built from (`sources_digest`, over the text of the
kernel modules), so an edit in a development tree falls back to the JIT until the next build.
``MESHREDUCER_JIT=1`` ignores the compiled kernels.

**numba's JIT**, for any other argument types, where the extension could not be built (no C
compiler), and in development. Imported on the first call that needs it (`_numba`), it compiles once
and caches on disk (`cache=True`); ``NUMBA_DISABLE_JIT=1`` runs the same kernels as plain Python.

A kernel is a `Kernel`, not numba's dispatcher, in both cases. numba compiles a kernel against the
other kernels it calls, found among its module's globals, and those must be numba's own dispatchers;
so each kernel's dispatcher is made from a twin of its Python function whose globals are a copy of the
module's with every `Kernel` replaced by its dispatcher and every `Intrinsic` by numba's intrinsic
(`_shadow_globals`). The module keeps the `Kernel` objects, for Python to call.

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

``MESHREDUCER_RECORD_KERNELS=FILE`` appends to FILE, at the end of the process, every kernel called
from Python with the types of its arguments: how ``tools/record_kernels.py`` lists what to compile.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import importlib
import inspect
import json
import logging
import os
import sys
import tempfile
import threading
import time
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
compile_log = logging.getLogger("meshreducer.kernels")

_PACKAGE = Path(__file__).resolve().parent
COMPILED_INDEX = "_kernels.json"  # written by the build beside its extension modules
SIGNATURES = "_kernels_signatures.json"  # what the build compiles (tools/record_kernels.py)


def _flag(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def kernel_modules() -> list[Path]:
    """Every module of the package that defines kernels (those that import this one, but for the
    build's), and this one."""
    found = []
    for path in sorted(_PACKAGE.rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            continue
        if path.name == "_jit.py" or ("_jit import" in text and path.name != "_kernels_build.py"):
            found.append(path)
    return found


@functools.cache
def _kernel_sources_stamp() -> str:
    """numba's cache stamp for our kernels: every kernel module's time and size together."""
    parts = []
    for path in kernel_modules():
        try:
            stat = path.stat()
        except OSError:
            continue
        parts.append((path.relative_to(_PACKAGE).as_posix(), stat.st_mtime_ns, stat.st_size))
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def sources_digest(files: list[str]) -> str:
    """The compiled kernels' stamp: the text of the kernel modules they were built from (`files`,
    relative to the package; an install need not keep file times). The build lists the files in its
    index, so a start reads only those, not every module of the package to find them."""
    digest = hashlib.sha256()
    for name in files:
        digest.update(name.encode() + b"\0" + (_PACKAGE / name).read_bytes() + b"\0")
    return digest.hexdigest()


def _cache_fallback(numba, caching) -> None:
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


def _stamp_kernels_by_package(caching) -> None:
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


# Making dispatchers (and numba's set-up) is done under one lock: two threads' first calls would make
# two of each. Re-entrant, as a dispatcher's globals need the dispatchers of the kernels it calls.
_making = threading.RLock()


@functools.cache
def _numba():
    """numba, imported and set up for our kernels on the first call that needs the JIT (under
    `_making`)."""
    import numba
    from numba.core import caching, event

    _cache_fallback(numba, caching)
    _stamp_kernels_by_package(caching)
    _skip_blas_probe()
    listener = type("CompileLog", (_CompileLog, event.Listener), {})()
    event.register("numba:compile", listener)
    return numba


# -- argument types, as a key that needs no numba ------------------------------------------------------


# numpy's array flags (ndarray.flags.num): layout and writability are what numba types an array by
# (not alignment: numba's typeof leaves every array aligned)
_C_CONTIGUOUS, _F_CONTIGUOUS, _WRITEABLE = 0x1, 0x2, 0x400
_TYPED_FLAGS = _C_CONTIGUOUS | _F_CONTIGUOUS | _WRITEABLE


def type_key(value) -> object:
    """What numba's dispatch sees of an argument, as plain data: an array's dtype, dimensions and
    flags (layout, writability); a scalar's type; a tuple's items. Anything else gives a
    key no compiled kernel has, so that call goes to the JIT. About 0.2 us an array (the flags as one
    integer: reading them one by one took 0.57 us; timeit, this machine), as a call passes up to 40."""
    kind = type(value)
    if kind is np.ndarray:
        flags = value.flags.num & _TYPED_FLAGS
        if flags & _C_CONTIGUOUS:
            flags &= ~_F_CONTIGUOUS  # numba calls an array both C and F (1-D) C
        return ("A", value.dtype, value.ndim, flags)
    if kind is int or kind is float or kind is bool:
        return kind.__name__
    if kind is tuple:
        return ("T", *map(type_key, value))
    if value is None:
        return "none"
    if isinstance(value, np.generic):
        return ("S", value.dtype)
    return ("?", kind.__qualname__)


def _json_key(key):
    """A `type_key` as JSON data: dtypes by their string."""
    if isinstance(key, tuple):
        return [_json_key(item) for item in key]
    return key.str if isinstance(key, np.dtype) else key


def _frozen(key):
    """A key read back from JSON as `type_key` makes it."""
    if not isinstance(key, list):
        return key
    if key and key[0] in ("A", "S"):
        return (key[0], np.dtype(key[1]), *key[2:])
    return tuple(map(_frozen, key))


@functools.cache
def _compiled() -> dict[str, dict[object, Callable]]:
    """Kernel name -> {argument types: compiled function}, from the build's index; empty where there
    is no build, it is not of these sources, or the JIT is asked for."""
    if _flag("MESHREDUCER_JIT") or _flag("NUMBA_DISABLE_JIT") or _flag("MESHREDUCER_RECORD_KERNELS"):
        return {}
    try:
        index = json.loads((_PACKAGE / COMPILED_INDEX).read_bytes())
    except FileNotFoundError:
        log.debug("no compiled kernels (%s): numba compiles them on first use", COMPILED_INDEX)
        return {}
    except (OSError, ValueError) as error:
        log.warning("compiled kernels not used: %s: %s", COMPILED_INDEX, error)
        return {}
    try:
        fresh = index["sources"] == sources_digest(index["source_files"])
    except (OSError, KeyError, TypeError):  # a file gone, or an index of another layout
        fresh = False
    if not fresh:
        log.info("the compiled kernels are of other sources; numba compiles instead (rebuild: pip install)")
        return {}
    table: dict[str, dict[object, Callable]] = {}
    try:
        modules = {name: importlib.import_module(f"{__package__}.{name}") for name in index["modules"]}
        for name, entries in index["kernels"].items():
            table[name] = {_frozen(key): getattr(modules[module], symbol) for key, module, symbol in entries}
    except (ImportError, AttributeError, KeyError, ValueError) as error:
        log.warning("compiled kernels not used: %s", error)
        return {}
    return table


_recorded: dict[str, set] = {}


def _save_recorded(path: str) -> None:
    lines = [json.dumps([name, _json_key(key)]) + "\n" for name, keys in _recorded.items() for key in keys]
    with open(path, "a", encoding="utf-8") as out:
        out.writelines(lines)


# -- kernels ------------------------------------------------------------------------------------------


class Intrinsic:
    """A numba intrinsic (LLVM code the kernels inline), made when numba first compiles a kernel that
    uses it; under ``NUMBA_DISABLE_JIT``, and if Python ever calls it, its plain-Python twin."""

    def __init__(self, make: Callable[[], object], python: Callable) -> None:
        self._make = make
        self.python = python

    @functools.cached_property
    def compiled(self) -> object:
        return self.python if _numba().config.DISABLE_JIT else self._make()

    def __call__(self, *args):
        return self.python(*args)


_shadows: dict[str, dict] = {}


def _shadow_globals(module_name: str) -> None:
    """Fill the globals numba compiles a module's kernels with (`_shadows`): the module's, with
    numba's objects for ours. Filled on each new dispatcher, so names a module defines later are there
    too."""
    shadow = _shadows.setdefault(module_name, {})
    for name, value in list(vars(sys.modules[module_name]).items()):
        if name not in shadow:
            if isinstance(value, Kernel):
                value = value.dispatcher
            elif isinstance(value, Intrinsic):
                value = value.compiled
            shadow.setdefault(name, value)


class Kernel:
    """A kernel: its compiled-ahead code for the argument types it was built for, else numba's JIT.

    Attributes of numba's dispatcher (``stats``, ``signatures``) are the JIT dispatcher's."""

    def __init__(self, py_func: Callable, options: dict) -> None:
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self.name = f"{py_func.__module__}.{py_func.__qualname__}"
        self._options = options
        self._dispatcher = None
        self._arity = py_func.__code__.co_argcount
        self._compiled = _compiled().get(self.name, {})
        self._recorded = None
        record = os.environ.get("MESHREDUCER_RECORD_KERNELS")
        if record:
            if not _recorded:
                atexit.register(_save_recorded, record)
            self._recorded = _recorded.setdefault(self.name, set())

    @property
    def dispatcher(self):
        """numba's dispatcher of this kernel, made (and numba imported) on first need."""
        if self._dispatcher is None:
            with _making:
                if self._dispatcher is None:
                    self._make_dispatcher()
        return self._dispatcher

    def _make_dispatcher(self) -> None:
        numba = _numba()
        f = self.py_func
        shadow = _shadows.setdefault(f.__module__, {})
        twin = types.FunctionType(f.__code__, shadow, f.__name__, f.__defaults__, f.__closure__)
        twin.__kwdefaults__, twin.__qualname__, twin.__doc__ = f.__kwdefaults__, f.__qualname__, f.__doc__
        twin.__module__ = f.__module__
        self._dispatcher = numba.njit(**self._options)(twin)
        _shadow_globals(f.__module__)

    def __call__(self, *args, **kwargs):
        if kwargs or len(args) != self._arity:
            bound = inspect.signature(self.py_func).bind(*args, **kwargs)
            bound.apply_defaults()
            args, kwargs = bound.args, {}
        if self._compiled or self._recorded is not None:
            key = tuple(map(type_key, args))
            if self._recorded is not None:
                self._recorded.add(key)
            run = self._compiled.get(key)
            if run is not None:
                return run(*args)
        return self.dispatcher(*args)

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("_dispatcher", "_options", "py_func"):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __repr__(self) -> str:
        return f"<kernel {self.name}>"


def jit(function: Callable | None = None, **options) -> Kernel | Callable[[Callable], Kernel]:
    """``@jit`` or ``@jit(**numba options)``: a `Kernel`, cached and without the GIL by default."""
    options = {"cache": True, "nogil": True, **options}
    if function is None:
        return functools.partial(jit, **options)
    return Kernel(function, options)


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


class _CompileLog:
    """Logs the outermost compile of each of our kernels (a cache miss: loads from the cache send no
    event). numba compiles under one lock, so one stack serves every thread."""

    def __init__(self) -> None:
        self._started: list[tuple[str, float]] = []

    def on_start(self, ev) -> None:
        function = ev.data["dispatcher"].py_func
        name = f"{function.__module__}.{function.__qualname__}"
        if not self._started and name.startswith("meshreducer."):
            compile_log.info("compiling %s", name.removeprefix("meshreducer."))
        self._started.append((name, time.perf_counter()))

    def on_end(self, ev) -> None:
        name, started = self._started.pop()
        if not self._started and name.startswith("meshreducer."):
            compile_log.debug(
                "compiled %s in %.1f s", name.removeprefix("meshreducer."), time.perf_counter() - started
            )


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


prefetch = Intrinsic(_make_prefetch, _prefetch_python)
