"""Every Numba kernel is compiled once per argument-type signature, never for a literal constant.

A jitted caller that passes a constant (``f(x, True)``, or ``m = 0`` before a loop ``m = g(.., m, ..)``)
makes Numba compile the callee, with everything it calls, again for ``Literal[bool](True)`` /
``Literal[int](0)``. On a cold cache that cost a third of the start-up compile (measured on the 2-D
pipeline: update_particles three times, the neighbour scan four times, the 2-D union area twice), in
every fresh process: every test worker, every workflow script, every user's first run. Callers pass
``bool(True)`` / ``int(0)`` instead (chemcompact/geometry.py, _NOT_LITERAL).
"""

import sys

import pytest
from numba.core import types
from numba.core.registry import CPUDispatcher

PACKAGES = ("chemcompact_core", "dem", "porescale", "chemcompact")


def _kernels():
    seen = {}
    for name, mod in list(sys.modules.items()):
        if mod is None or name.split(".")[0] not in PACKAGES:
            continue
        for obj in list(vars(mod).values()):
            if isinstance(obj, CPUDispatcher):
                seen[id(obj)] = obj
    return list(seen.values())


def _literal(sig) -> bool:
    return any(isinstance(a, types.Literal) for a in sig)


@pytest.mark.parametrize("dim", [2, 3])
def test_no_kernel_is_compiled_for_a_literal_argument(dim):
    """A small study through the pipeline (pack, loading, chemistry, porosity, networks; the warm-up's own,
    tests/warm_numba.py), then every kernel this process has compiled or loaded so far: none has a literal
    in its signature."""
    from warm_numba import study

    study(dim)
    kernels = _kernels()
    assert sum(len(k.signatures) for k in kernels) > 20, "the study compiled almost nothing: the scan is broken"
    bad = [f"{k.py_func.__module__}.{k.py_func.__qualname__}{tuple(str(a) for a in sig)}"
           for k in kernels for sig in k.signatures if _literal(sig)]
    assert bad == [], "kernels compiled for a literal argument (pass bool(..)/int(..)):\n" + "\n".join(bad)
