"""One way to spread benchmark sequences over worker processes."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def flat_map(fn: Callable[[T], list[R]], items: Iterable[T], workers: int = 1) -> list[R]:
    """``fn`` over ``items`` (in order), in ``workers`` processes when more than one, with the
    per-item lists concatenated."""
    items = list(items)
    if workers > 1 and len(items) > 1:
        with ProcessPoolExecutor(workers) as ex:
            parts = list(ex.map(fn, items))
    else:
        parts = [fn(x) for x in items]
    return [r for p in parts for r in p]
