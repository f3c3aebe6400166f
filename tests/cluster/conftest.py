"""A real Ray cluster for the ``--ray`` tests: a head and a second node on 127.0.0.1, one CPU
each (:func:`flowplan.core.cluster.local_cluster`), stopped after the session. Skipped, with the
reason, where Ray (the ``flowplan[ray]`` extra) is not installed."""

from __future__ import annotations

import os
import subprocess
import threading
import time

import pytest

from flowplan.core.cluster import local_cluster


@pytest.fixture(scope="session")
def ray_cluster():
    """The head's address of a two-node cluster on 127.0.0.1 (one CPU each)."""
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install 'flowplan[ray]'")
    with local_cluster(nodes=2, cpus=1) as address:
        yield address


class WorkerKiller(threading.Thread):
    """Kills (SIGKILL) the first Ray worker process found running one of flowplan's tasks, once,
    after ``delay`` s; ``killed`` holds its pid. Ray names a busy worker ``ray::<task>``."""

    def __init__(self, delay: float = 0.0, task: str = "ray::_task"):
        super().__init__(daemon=True)
        self.delay, self.task, self.killed, self._done = delay, task, None, threading.Event()

    def _busy(self) -> list[int]:
        return [int(p) for p in subprocess.run(["pgrep", "-f", self.task], capture_output=True, text=True).stdout.split()]

    def run(self) -> None:
        time.sleep(self.delay)
        seen: set[int] = set()
        while not self._done.is_set():
            busy = self._busy()
            still = [p for p in busy if p in seen]  # busy at two looks in a row: mid-unit, not at its end
            if still:
                os.kill(still[0], 9)
                self.killed = still[0]
                return
            seen = set(busy)
            time.sleep(0.005)

    def stop(self) -> None:
        self._done.set()
        self.join(5)


@pytest.fixture
def worker_killer():
    return WorkerKiller
