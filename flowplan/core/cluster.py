"""Units of work on a Ray cluster: the ``--ray ADDRESS`` of ``generate``, ``preprocess``,
``evaluate`` and ``drive``.

Each of those commands splits its work into units (a generator job, a cache shard, a chunk of
evaluated scenes, one scene's drives). Without ``--ray`` the units run in local processes, as
they always did, and Ray is never imported. With it, :func:`run_units` runs each unit as a Ray
task of one CPU and a bounded memory (Ray's ``memory`` resource: a task is placed only where
that much is free). A task returns its unit's output as data; the caller -- the driver, this
process -- writes it, atomically, with the same code as a local run, so the outputs are the
same. A task writes nothing.

Faults: when a task's worker process or its node dies, or Ray's memory monitor kills it, the
unit is submitted again (up to ``retries`` times). Its output is written once, when a result
arrives, so nothing is lost and nothing is counted twice; a killed driver resumes from what it
had written, as a local run does. An error raised by the unit's own code is not retried: it is
the command's error, raised here.

Needs ``pip install 'flowplan[ray]'`` on the driver and on every node (the same flowplan
version), and the inputs at the same paths on every node (a shared file system). Ray is
imported only inside this module's functions (an optional dependency, like SUMO).
"""

from __future__ import annotations

import os
import resource
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter, deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

from flowplan.core.errors import FlowplanError


@dataclass(frozen=True)
class RayConfig:
    """``--ray`` and its limits.

    address: ``auto`` (the cluster this machine belongs to) or ``host:port`` of its head.
    memory_mb: memory reserved for each task (placement only: Ray's memory monitor, not this
    number, stops a task that outgrows its node). retries: resubmissions of a unit whose worker
    or node died. inflight: units submitted at once (0: twice the cluster's CPUs), which bounds
    the results held in the object store before the driver writes them."""

    address: str
    memory_mb: int = 2048
    retries: int = 3
    inflight: int = 0

    def check(self) -> None:
        if not self.address:
            raise FlowplanError("--ray: give 'auto' or the head's host:port")
        if self.memory_mb < 1 or self.retries < 0 or self.inflight < 0:
            raise FlowplanError("--ray-memory-mb must be >= 1, retries and inflight >= 0")


@dataclass
class ClusterStats:
    """What :func:`run_units` saw: units done per node, units resubmitted after a worker or node
    died, and per finished unit where it ran (``tasks``: node, host, pid, the worker's resident
    memory after the unit and its peak, in MB, and the unit's wall time)."""

    per_node: Counter = field(default_factory=Counter)
    failures: int = 0
    tasks: list = field(default_factory=list)

    @property
    def peak_rss_mb(self) -> float:
        return max((t["peak_rss_mb"] for t in self.tasks), default=0.0)

    def postfix(self) -> dict:
        nodes = " ".join(f"{k}:{v}" for k, v in sorted(self.per_node.items()))
        return {"nodes": nodes, "failed": self.failures, "rss_mb": round(self.peak_rss_mb)}

    def as_dict(self) -> dict:
        return {"per_node": dict(self.per_node), "failures": self.failures, "peak_rss_mb": self.peak_rss_mb,
                "tasks": self.tasks}


def _ray():
    try:
        import ray
    except ImportError:
        raise FlowplanError("--ray needs Ray: pip install 'flowplan[ray]'") from None
    return ray


#: the address this process joined (Ray's connection is one per process)
_JOINED: list[str] = []


def connect(cfg: RayConfig):
    """Join the cluster at ``cfg.address`` (once per process and address: asked for another, this
    process leaves the one it is in); returns the ``ray`` module."""
    ray = _ray()
    if ray.is_initialized() and _JOINED != [cfg.address]:
        ray.shutdown()
    if not ray.is_initialized():
        _JOINED.clear()
        host, _, port = cfg.address.rpartition(":")
        if host and port.isdigit():  # Ray retries a wrong address for minutes: ask once, quickly
            try:
                socket.create_connection((host, int(port)), timeout=5).close()
            except OSError as e:
                raise FlowplanError(f"--ray {cfg.address}: no Ray head answers there ({e}); start one with "
                                    f"'ray start --head --port {port}'") from None
        try:
            ray.init(address=cfg.address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise FlowplanError(f"--ray {cfg.address}: cannot join the cluster ({e})") from None
        _JOINED.append(cfg.address)
    return ray


#: what a worker process built for the current run (:func:`worker_cached`)
_BUILT: dict = {}


def worker_cached(key, build: Callable):
    """Inside a Ray task: ``build()``, once per worker process and ``key`` (a planner for the run's
    settings); a new key drops what the last one built."""
    if key not in _BUILT:
        _BUILT.clear()
        _BUILT[key] = build()
    return _BUILT[key]


def _task(fn: Callable, args: tuple) -> tuple[object, dict]:
    """Inside a worker: one unit, and where it ran (node, host, pid), the worker's resident memory
    after it and at its peak (MB), and its wall time."""
    ray = _ray()
    t = time.perf_counter()
    out = fn(*args)
    with open("/proc/self/statm") as f:  # Linux: pages; the resident set is the second number
        rss = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    info = {"node": ray.get_runtime_context().get_node_id()[:8], "host": socket.gethostname(), "pid": os.getpid(),
            "rss_mb": rss, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "wall_s": time.perf_counter() - t}
    return out, info


def run_units(fn: Callable, units: Iterable[tuple], cfg: RayConfig, *, bar=None, weight: Callable | None = None,
              stats: ClusterStats | None = None) -> Iterator[tuple[tuple, object]]:
    """Run ``fn(*unit)`` for every unit as Ray tasks; yield ``(unit, result)`` as each arrives (in
    completion order). ``units`` is read lazily, ``cfg.inflight`` at a time. ``bar``: a progress
    bar advanced by ``weight(unit)`` (default 1) per unit, its postfix the per-node counts,
    failures and peak RSS. ``stats``: filled as units finish."""
    cfg.check()
    ray = connect(cfg)
    stats = stats if stats is not None else ClusterStats()
    remote = ray.remote(num_cpus=1, memory=cfg.memory_mb * 2**20, max_retries=0)(_task)
    inflight = cfg.inflight or max(2, 2 * int(ray.cluster_resources().get("CPU", 1)))
    fn_ref = ray.put(fn)
    todo, retry, pending = iter(units), deque(), {}
    try:
        while True:
            while len(pending) < inflight:
                nxt = retry.popleft() if retry else next(((u, 0) for u in todo), None)
                if nxt is None:
                    break
                pending[remote.remote(fn_ref, nxt[0])] = nxt
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                unit, attempt = pending.pop(ref)
                try:
                    out, info = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # the unit's own error is the command's, as locally
                    cause = getattr(e, "cause", None)
                    if isinstance(cause, FlowplanError):
                        raise FlowplanError(str(cause)) from None  # one line
                    raise (cause if isinstance(cause, BaseException) else e) from e  # with the worker's traceback
                except ray.exceptions.RayError as e:  # its worker or node died: run it again
                    stats.failures += 1
                    if attempt >= cfg.retries:
                        raise FlowplanError(f"a unit failed {attempt + 1} times on the cluster: {e}") from None
                    retry.append((unit, attempt + 1))
                    if bar is not None:
                        bar.set_postfix(**stats.postfix())
                    continue
                stats.per_node[info["node"]] += 1
                stats.tasks.append(info)
                if bar is not None:
                    bar.set_postfix(**stats.postfix())
                    bar.update(weight(unit) if weight else 1)
                yield unit, out
    finally:
        for ref in pending:  # the driver stops (an error, Ctrl-C): what runs is of no use
            ray.cancel(ref, force=True)
    if bar is not None and not getattr(bar, "disable", False):
        print(f"ray: {sum(stats.per_node.values())} units on {len(stats.per_node)} node(s) "
              f"({', '.join(f'{k} {v}' for k, v in sorted(stats.per_node.items()))}), {stats.failures} resubmitted "
              f"after a worker or node died, peak worker RSS {stats.peak_rss_mb:.0f} MB", file=sys.stderr, flush=True)


@contextmanager
def local_cluster(nodes: int = 2, cpus: int = 1, object_store_mb: int = 200) -> Iterator[str]:
    """A throwaway cluster on this machine: a head and ``nodes - 1`` more nodes on 127.0.0.1,
    ``cpus`` CPUs each, started with ``ray start`` under a fresh token (Ray's token
    authentication); yields the head's address for :class:`RayConfig`. On exit, this process
    leaves the cluster and ``ray stop`` stops the Ray processes of this machine. For the tests,
    the benchmarks, and to try ``--ray`` on one machine."""
    ray = _ray()
    exe = Path(sys.executable).with_name("ray")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    temp = Path(tempfile.mkdtemp(prefix="fp-ray-", dir="/tmp"))  # short: Ray's socket paths are bounded
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(16)  # the nodes and this process share it
    common = ["--node-ip-address", "127.0.0.1", "--num-cpus", str(cpus),
              "--object-store-memory", str(object_store_mb * 2**20), "--disable-usage-stats"]
    try:
        for k in range(nodes):
            where = ["--head", "--port", str(port), "--include-dashboard", "false", "--temp-dir", str(temp)] if k == 0 \
                else ["--address", f"127.0.0.1:{port}"]
            done = subprocess.run([str(exe), "start", *where, *common], capture_output=True, text=True, timeout=180)
            if done.returncode:
                raise FlowplanError(f"ray start failed: {done.stderr.strip()[-500:]}")
        yield f"127.0.0.1:{port}"
    finally:
        ray.shutdown()
        _JOINED.clear()
        subprocess.run([str(exe), "stop", "--force"], capture_output=True, timeout=180)
        shutil.rmtree(temp, ignore_errors=True)


__all__ = ["ClusterStats", "RayConfig", "connect", "local_cluster", "run_units", "worker_cached"]
