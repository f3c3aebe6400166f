"""A real Ray cluster for the ``--ray`` tests: a head and a second node on 127.0.0.1, one CPU
each (:func:`flowplan.core.cluster.local_cluster`), stopped after the session. Skipped, with the
reason, where Ray (the ``flowplan[ray]`` extra) is not installed."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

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


class NodeKiller(WorkerKiller):
    """Starts one more node in the cluster at ``address`` (one CPU), and once one of flowplan's
    tasks runs on it, kills (SIGKILL) that node's raylet and the task's worker: the node dies
    mid-unit. ``killed`` holds the raylet's pid."""

    def __init__(self, address: str):
        super().__init__()
        before = set(self._raylets())
        exe = str(Path(sys.executable).with_name("ray"))  # as local_cluster starts its nodes
        done = subprocess.run([exe, "start", "--address", address, "--node-ip-address", "127.0.0.1", "--num-cpus",
                               "1", "--object-store-memory", str(100 * 2**20), "--disable-usage-stats"],
                              capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, done.stderr[-500:]
        new = set(self._raylets()) - before
        assert len(new) == 1, f"no single new raylet: {new}"
        self.raylet = new.pop()

    @staticmethod
    def _raylets() -> list[int]:
        return [int(p) for p in subprocess.run(["pgrep", "-f", "raylet/raylet"], capture_output=True,
                                               text=True).stdout.split()]

    def run(self) -> None:
        while not self._done.is_set():
            for pid in self._busy():
                try:
                    with open(f"/proc/{pid}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except OSError:
                    continue
                if ppid == self.raylet:  # a worker of the new node runs a unit
                    os.kill(self.raylet, 9)
                    os.kill(pid, 9)
                    self.killed = self.raylet
                    return
            time.sleep(0.005)


@pytest.fixture
def node_killer():
    return NodeKiller
