"""One decorator for every numba kernel of the package.

Kernels are compiled once and cached on disk (`cache=True`); set ``NUMBA_DISABLE_JIT=1`` to run the
same kernels as plain Python, which tests can use to compare.
"""

from __future__ import annotations

import functools

import numba

jit = functools.partial(numba.njit, cache=True, nogil=True)
