"""Process pools for the stages that run several episodes or evaluations at once.

Spawned, not forked (MuJoCo's GL contexts and torch's thread pools do not survive a fork), and with OpenMP told
to sleep instead of spin in the children: alone, a process is fastest with OpenMP's default short spin
(measured 1.6x faster NeRF training and 2-3x faster rendering on 2 idle cores than with passive waiting), but
several processes on the same cores lose that and more to each other's spinning threads. Likewise Mesa's
llvmpipe rasterises in the children's own thread (LP_NUM_THREADS=0) instead of one helper thread per core: two
processes rendering the lab's 128x128 wrist camera at once took 27-34 ms a frame each so, 51-53 ms with the helpers
(the pixels are the same).
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context


def n_workers(requested: int, jobs: int) -> int:
    """Processes for `jobs` jobs: `requested`, or with 0 one per core (at most 8); never more than the jobs."""
    return max(1, min(requested or min(os.cpu_count() or 1, 8), jobs))


@contextmanager
def spawn_pool(workers: int, initializer=None, initargs: tuple = (), passive: bool = True):
    """A ProcessPoolExecutor of `workers` spawned processes, with OMP_WAIT_POLICY=PASSIVE unless `passive` is
    False (children that run one thread each, or take turns) and LP_NUM_THREADS=0 unless the user set it; the
    parent's own OpenMP and Mesa (started) are left as they are."""
    child_env = {"LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "0")}
    if passive:
        child_env["OMP_WAIT_POLICY"] = "PASSIVE"
    old = {k: os.environ.get(k) for k in child_env}
    os.environ.update(child_env)  # read by each child's OpenMP and Mesa when they start
    try:
        with ProcessPoolExecutor(workers, get_context("spawn"), _exit_with_parent,
                                 (os.getpid(), initializer, initargs)) as pool:
            yield pool
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _exit_with_parent(parent_pid: int, initializer, initargs: tuple) -> None:
    """A pool worker's initializer: leave when the parent is gone. A worker outlives a parent killed by a signal that
    reaches the parent alone (`kill PID`, an OOM kill; Ctrl-C reaches the whole process group) and would go on training or
    evaluating on the cores, unseen (two such trainings halved a benchmark's evaluation speed)."""
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
    if initializer is not None:
        initializer(*initargs)
