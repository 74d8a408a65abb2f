"""numba for navsofe's compiled kernels: whether it is there, and the one decorator they use.

``NAVSOFE_NO_NUMBA=1`` disables it (every kernel then has a NumPy fallback, which CI runs:
``make test-nonumba``). Kernels are compiled at their first call for each argument type and
cached on disk (``cache=True``): beside the package in ``__pycache__`` when that folder is
writable, else in numba's user-wide cache (``~/.cache/numba``, or ``NUMBA_CACHE_DIR`` when set);
``navsofe compile`` (:mod:`navsofe.kernels`) fills the cache ahead of the first run.

Importing this module imports numba (about 0.3 s), so only the kernel modules import it.
"""

from __future__ import annotations

import os

try:  # pragma: no cover - exercised when numba is installed
    if os.environ.get("NAVSOFE_NO_NUMBA"):
        raise ImportError
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    numba = None
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "jit"]


def jit(func):
    """``numba.njit(cache=True, nogil=True, error_model="numpy")``; the function itself without numba."""
    if not HAVE_NUMBA:
        return func
    return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
