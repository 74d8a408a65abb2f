"""A cache of the inputs that scenario builds read or generate, for building many variants.

A parameter sweep builds the same scenario file once per point with a few scalars changed;
the trajectory (generated or read) and the almanac rarely depend on them. Inside
:func:`shared_inputs` the loader keeps each such input by the exact specification that made
it and hands out deep copies (a model that changed its input in place cannot reach the next
build). Outside it nothing is kept.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["cached", "shared_inputs"]

_STORE: dict[str, Any] | None = None


@contextlib.contextmanager
def shared_inputs() -> Iterator[None]:
    """Keep the scenario builds' inputs (trajectory, almanac) while the block runs.

    Yields
    ------
    None
        The builds inside the block share their inputs; the cache is dropped at its end.
    """
    global _STORE
    outer = _STORE
    if outer is None:
        _STORE = {}
    try:
        yield
    finally:
        _STORE = outer


def cached(kind: str, spec: Any, make: Callable[[], Any]) -> Any:
    """``make()``, or inside :func:`shared_inputs` a deep copy of what it gave for ``spec``.

    Parameters
    ----------
    kind : str
        What the input is (``"trajectory"``, ``"almanac"``).
    spec : object
        Everything the input depends on (JSON-serialisable, values as strings otherwise).
    make : callable
        Builds the input (its errors pass through and nothing is kept).

    Returns
    -------
    object
        The input (an ``xarray.Dataset`` or anything with ``copy(deep=True)``).
    """
    if _STORE is None:
        return make()
    key = kind + ":" + json.dumps(spec, sort_keys=True, default=str)
    hit = _STORE.get(key)
    if hit is None:
        hit = _STORE[key] = make()
    return hit.copy(deep=True) if hasattr(hit, "copy") else hit
