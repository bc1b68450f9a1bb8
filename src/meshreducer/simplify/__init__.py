"""Mesh simplification: quadric edge collapse (default) and the original shortest-edge method.

``meshreducer.simplify`` is this package and also the function of its name: calling it runs
`meshreducer.simplify.api.simplify` (``meshreducer.simplify(model, ratio=0.5)``). A callable package,
rather than a function that shadows the package, keeps ``import meshreducer.simplify.quadric`` working.
"""

from __future__ import annotations

import sys
import types


class _CallablePackage(types.ModuleType):
    def __call__(self, model, **options):
        from .api import simplify

        return simplify(model, **options)


sys.modules[__name__].__class__ = _CallablePackage
