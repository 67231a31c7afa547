"""How many processes a stage spawns, by hand."""

import os

from nerfaug.workers import n_workers, spawn_pool


def test_n_workers_by_hand(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert [n_workers(0, 10), n_workers(0, 1), n_workers(3, 10), n_workers(3, 2), n_workers(0, 0)] == [2, 1, 3, 2, 1]
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert n_workers(0, 100) == 8
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert n_workers(0, 5) == 1


def _child_env() -> tuple:
    return os.environ.get("LP_NUM_THREADS"), os.environ.get("OMP_WAIT_POLICY")


def test_spawn_pool_sets_the_childrens_threads_and_restores_the_parents(monkeypatch):
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    with spawn_pool(1) as pool:
        assert pool.submit(_child_env).result() == ("0", "PASSIVE")
    with spawn_pool(1, passive=False) as pool:
        assert pool.submit(_child_env).result() == ("0", "ACTIVE")
    assert "LP_NUM_THREADS" not in os.environ and os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
    monkeypatch.setenv("LP_NUM_THREADS", "2")  # the user's choice is kept
    with spawn_pool(1) as pool:
        assert pool.submit(_child_env).result() == ("2", "PASSIVE")
    assert os.environ["LP_NUM_THREADS"] == "2"


_PARENT = """
import os, sys, time
from nerfaug.workers import spawn_pool
with spawn_pool(1) as pool:
    pool.submit(time.sleep, 0).result()  # the worker is up
    pid = pool.submit(os.getpid).result()
    open(sys.argv[1], "w").write(str(pid))
    pool.submit(time.sleep, 120)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    """Running (a zombie that no init reaps, as under a container's bare PID 1, has exited)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # Linux: the state letter follows the parenthesised command name
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def test_a_pool_worker_leaves_when_its_parent_is_killed(tmp_path):
    # `kill -9 PARENT` leaves its spawned workers running unless they watch for it (they did: two orphaned
    # trainings went on beside a benchmark's evaluations)
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "pid"
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(out)])
    try:
        t0 = time.monotonic()
        while not (out.is_file() and out.read_text()) and time.monotonic() - t0 < 60:
            time.sleep(0.1)
        worker = int(out.read_text())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        t0 = time.monotonic()
        while _alive(worker) and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        assert not _alive(worker), "the worker outlived its parent by 10 s"
    finally:
        parent.kill()
