"""One decorator for every numba kernel of the package.

Kernels are compiled once and cached on disk (`cache=True`); set ``NUMBA_DISABLE_JIT=1`` to run the
same kernels as plain Python, which tests can use to compare.
"""

from __future__ import annotations

import functools

import numba

jit = functools.partial(numba.njit, cache=True, nogil=True)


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
