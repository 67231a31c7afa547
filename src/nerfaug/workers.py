"""Process pools for the stages that run several episodes or evaluations at once.

Spawned, not forked (MuJoCo's GL contexts and torch's thread pools do not survive a fork), and with OpenMP told
to sleep instead of spin in the children: alone, a process is fastest with OpenMP's default short spin
(measured 1.6x faster NeRF training and 2-3x faster rendering on 2 idle cores than with passive waiting), but
several processes on the same cores lose that and more to each other's spinning threads.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context


def n_workers(requested: int, jobs: int) -> int:
    """Processes for `jobs` jobs: `requested`, or with 0 one per core (at most 8); never more than the jobs."""
    return max(1, min(requested or min(os.cpu_count() or 1, 8), jobs))


@contextmanager
def spawn_pool(workers: int, initializer=None, initargs: tuple = (), passive: bool = True):
    """A ProcessPoolExecutor of `workers` spawned processes, with OMP_WAIT_POLICY=PASSIVE unless `passive` is
    False (children that run one thread each, or take turns); the parent's own OpenMP (started) is left as it is."""
    old = os.environ.get("OMP_WAIT_POLICY")
    if passive:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"  # read by each child's OpenMP when it starts
    try:
        with ProcessPoolExecutor(workers, get_context("spawn"), initializer, initargs) as pool:
            yield pool
    finally:
        if old is None:
            os.environ.pop("OMP_WAIT_POLICY", None)
        else:
            os.environ["OMP_WAIT_POLICY"] = old
