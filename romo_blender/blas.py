"""Single-threaded BLAS for many small matrices: numpy's OpenBLAS threads cost far more than
they save on batched 3x3 SVDs or 159x159 solves, worst on a loaded machine (25x slower
measured with two busy cores). ``single_thread_blas()`` is a no-op where the library or
its setter cannot be found."""

import ctypes
import glob
import os
from contextlib import contextmanager

_LIB = None


def _lib():
    global _LIB
    if _LIB is None:
        import numpy
        libs = os.path.join(os.path.dirname(os.path.dirname(numpy.__file__)), "numpy.libs")
        _LIB = False
        for path in glob.glob(os.path.join(libs, "libopenblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for name in ("openblas_set_num_threads64_", "openblas_set_num_threads"):
                if hasattr(lib, name):
                    get = getattr(lib, name.replace("set", "get"), None)
                    _LIB = (getattr(lib, name), get)
                    break
            if _LIB:
                break
    return _LIB or None


@contextmanager
def single_thread_blas():
    lib = _lib()
    if lib is None:
        yield
        return
    setter, getter = lib
    before = int(getter()) if getter is not None else None
    setter(1)
    try:
        yield
    finally:
        if before:
            setter(before)
