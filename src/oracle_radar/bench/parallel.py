"""Benchmark helpers: sequences spread over worker processes, scores grouped by walk."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


class _Progress:
    """A one-line progress count on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, label: str | None, total: int) -> None:
        self.label, self.total, self.done = label, total, 0
        self.t0 = time.perf_counter()
        self.live = label is not None and sys.stderr.isatty()

    def tick(self) -> None:
        self.done += 1
        if self.live:
            el = time.perf_counter() - self.t0
            eta = el / self.done * (self.total - self.done)
            end = "\n" if self.done == self.total else ""
            print(
                f"\r{self.label}: {self.done}/{self.total} ({el:.0f} s, ~{eta:.0f} s left)",
                end=end,
                file=sys.stderr,
                flush=True,
            )


def flat_map(
    fn: Callable[[T], list[R]],
    items: Iterable[T],
    workers: int = 1,
    progress: str | None = None,
) -> list[R]:
    """``fn`` over ``items`` (results in input order), in ``workers`` processes when more
    than one, with the per-item lists concatenated. ``progress`` labels a count on stderr."""
    items = list(items)
    bar = _Progress(progress, len(items))
    parts: list[list[R]] = [[] for _ in items]
    if workers > 1 and len(items) > 1:
        with ProcessPoolExecutor(workers) as ex:
            futs = {ex.submit(fn, x): i for i, x in enumerate(items)}
            for f in as_completed(futs):
                parts[futs[f]] = f.result()
                bar.tick()
    else:
        for i, x in enumerate(items):
            parts[i] = fn(x)
            bar.tick()
    return [r for p in parts for r in p]


def by_walk(scores: list[R]) -> Iterator[tuple[str, list[R]]]:
    """``(walk, its scores)`` for each walk (``trajectory``) in order of appearance, then
    ``("all", every score)``: the rows of a per-walk table."""
    kinds = list(dict.fromkeys(s.trajectory for s in scores))
    for kind in kinds:
        yield kind, [s for s in scores if s.trajectory == kind]
    yield "all", list(scores)
