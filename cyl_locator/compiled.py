"""Compiled numeric kernels (numba): one decorator, and the warm-up that compiles them before the first pair.

numba compiles a kernel on its first call and keeps the machine code in its cache (``__pycache__`` beside
the module, else ``NUMBA_CACHE_DIR`` or the user's cache directory): a fresh install or an edited module
compiles once, some tens of seconds for all; later processes load the cache in a fraction of a second.
:func:`compile_all` does that for the argument types each kernel declares (the locator's
``warm_up``), so no measurement waits for it. Only the modules of :data:`MODULES` import this one (and
numba): the lens model's kernels are imported at their first use.
Arrays are C-contiguous; a call with other types still runs, compiled on its first call.
"""

import importlib
import time
from collections.abc import Callable

import numba
from numba import types


def _array(dtype: types.Type, ndim: int, readonly: bool = False) -> types.Array:
    return types.Array(dtype, ndim, "C", readonly=readonly)


F8, I8, B1 = types.float64, types.int64, types.boolean
F81, F82, F83 = _array(F8, 1), _array(F8, 2), _array(F8, 3)
I81, B11, U12 = _array(I8, 1), _array(B1, 1), _array(types.uint8, 2)
U22, B12 = _array(types.uint16, 2), _array(B1, 2)
F4, F41 = types.float32, _array(types.float32, 1)
RO_I81 = _array(I8, 1, readonly=True)  # the consensus searches' kept random draws
RO_F82 = _array(F8, 2, readonly=True)  # the line searches' kept uniform draws

MODULES = ("cyl_locator.calibration.lens_kernels", "cyl_locator.locate.circle", "cyl_locator.locate.cross",
           "cyl_locator.locate.ends", "cyl_locator.locate.light_planes", "cyl_locator.locate.lines",
           "cyl_locator.locate.pipeline", "cyl_locator.locate.rim",
           "cyl_locator.locate.stripes")  # every kernel's
_KERNELS: list[tuple[Callable, tuple[tuple, ...]]] = []


def kernel(*signatures: tuple) -> Callable[[Callable], Callable]:
    """A kernel compiled by numba (cached, releasing the GIL) and by :func:`compile_all` for ``signatures``.

    numpy's error model: a float division by zero gives inf or NaN as numpy would, it does not raise.

    Each signature is a tuple of argument types; a helper only other kernels call declares none.
    """
    def compiled(function: Callable) -> Callable:
        dispatcher = numba.njit(cache=True, nogil=True, error_model="numpy")(function)
        _KERNELS.append((dispatcher, signatures))
        return dispatcher
    return compiled


def compile_all() -> float:
    """Compile, or load from the cache, every kernel of :data:`MODULES` for its types; the seconds it took."""
    start = time.perf_counter()
    for module in MODULES:
        importlib.import_module(module)
    for dispatcher, signatures in _KERNELS:
        for signature in signatures:
            dispatcher.compile(signature)
    return time.perf_counter() - start


def kernels() -> list[tuple[Callable, tuple[tuple, ...]]]:
    """Every kernel declared so far and its signatures."""
    return list(_KERNELS)
