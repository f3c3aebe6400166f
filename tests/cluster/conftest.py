"""A real Ray cluster for the ``--ray`` tests: a head and a second node on 127.0.0.1, one CPU
each, started with ``ray start`` (token authentication, a fresh token) and stopped after the
session. Skipped, with the reason, where Ray (the ``flowplan[ray]`` extra) is not installed."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ray_cluster():
    """The head's address; the driver (this process) joins it through ``--ray``."""
    ray = pytest.importorskip("ray", reason="Ray is the optional extra: pip install 'flowplan[ray]'")
    exe = Path(sys.executable).with_name("ray")
    port = _free_port()
    temp = Path(tempfile.mkdtemp(prefix="fp-ray-", dir="/tmp"))  # short: Ray's socket paths must be
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(16)
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--object-store-memory", str(200 * 2**20),
              "--disable-usage-stats"]
    try:
        subprocess.run([exe, "start", "--head", "--port", str(port), "--include-dashboard", "false",
                        "--temp-dir", str(temp), *common], check=True, capture_output=True, timeout=120)
        subprocess.run([exe, "start", "--address", f"127.0.0.1:{port}", *common], check=True, capture_output=True,
                       timeout=120)
        yield f"127.0.0.1:{port}"
    finally:
        ray.shutdown()
        subprocess.run([exe, "stop", "--force"], capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


class WorkerKiller(threading.Thread):
    """Kills (SIGKILL) the first Ray worker process found running one of flowplan's tasks, once,
    after ``delay`` s; ``killed`` holds its pid. Ray names a busy worker ``ray::<task>``."""

    def __init__(self, delay: float = 0.0, task: str = "ray::_task"):
        super().__init__(daemon=True)
        self.delay, self.task, self.killed, self._done = delay, task, None, threading.Event()

    def run(self) -> None:
        time.sleep(self.delay)
        while not self._done.is_set():
            out = subprocess.run(["pgrep", "-f", self.task], capture_output=True, text=True).stdout.split()
            if out:
                pid = int(out[0])
                os.kill(pid, 9)
                self.killed = pid
                return
            time.sleep(0.01)

    def stop(self) -> None:
        self._done.set()
        self.join(5)


@pytest.fixture
def worker_killer():
    return WorkerKiller
