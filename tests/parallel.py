"""A statistical test's independent runs on every core.

A test runs in one process, on one of the machine's cores (in one of pytest-xdist's
workers under `make test`). The runs of a Monte Carlo test (each seeded, so what it gives
does not depend on where it runs) need not wait for each other: :func:`map_on_cores` runs
them in worker processes, one per core, and returns their results in the order of their
inputs.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def map_on_cores(function: Callable[[T], R], inputs: Iterable[T]) -> list[R]:
    """``[function(x) for x in inputs]``, computed in one worker process per core
    (``function`` must be importable: a module's top-level function)."""
    items = list(inputs)
    workers = min(os.cpu_count() or 1, len(items))
    context = multiprocessing.get_context("spawn")  # no fork of a process with threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return list(pool.map(function, items))
