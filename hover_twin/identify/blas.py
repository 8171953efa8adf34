"""One BLAS thread while the fit's dense linear algebra runs.

The final fit's trust-region steps take an SVD of a tall Jacobian (about 30,000 x 62 for a 20 s
log): measured on this 2-core machine with other work running, 0.11 s on one OpenBLAS thread
and 0.70 s on two (the threads wait for each other). numpy and scipy each bundle their own
OpenBLAS; :func:`single_threaded_blas` sets both to one thread for the block and restores them.
Where the libraries are not found (another BLAS build) it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os

import numpy
import scipy

_LIBRARIES = (  # (file pattern beside the package, setter, getter)
    (os.path.join(os.path.dirname(os.path.dirname(numpy.__file__)), "numpy.libs", "libscipy_openblas64_*.so"),
     "scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    (os.path.join(os.path.dirname(os.path.dirname(scipy.__file__)), "scipy.libs", "libscipy_openblas*.so"),
     "scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
)  # fmt: skip


def _controls() -> list[tuple]:
    out = []
    for pattern, setter, getter in _LIBRARIES:
        for path in glob.glob(pattern):
            try:
                lib = ctypes.CDLL(path)  # already loaded by numpy / scipy: the same handle
                set_, get = getattr(lib, setter), getattr(lib, getter)
            except (OSError, AttributeError):
                continue
            set_.argtypes, set_.restype, get.restype = [ctypes.c_int], None, ctypes.c_int
            out.append((set_, get))
    return out


@contextlib.contextmanager
def single_threaded_blas():
    controls = _controls()
    previous = [get() for _, get in controls]
    for set_, _ in controls:
        set_(1)
    try:
        yield
    finally:
        for (set_, _), n in zip(controls, previous):
            set_(n)
