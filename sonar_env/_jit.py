"""The project's one numba configuration, shared by every compiled kernel."""

from __future__ import annotations

from numba import njit

#: ``cache=True``: compiled once per machine, the machine code kept beside the module (a
#: kernel that calls one in another module is not recompiled when only that one changes:
#: ``make clean-jit`` drops the caches). ``nogil``: callers may run kernels in threads.
#: ``error_model="numpy"``: a float division by zero gives inf or nan as numpy does, not a
#: ZeroDivisionError; the kernels guard what must stay finite.
jit = njit(cache=True, nogil=True, error_model="numpy")
