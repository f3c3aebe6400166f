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
import socket
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass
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
    died, and the largest peak RSS (MB) a task's worker process reported."""

    per_node: Counter
    failures: int = 0
    peak_rss_mb: float = 0.0

    def postfix(self) -> dict:
        nodes = " ".join(f"{k}:{v}" for k, v in sorted(self.per_node.items()))
        return {"nodes": nodes, "failed": self.failures, "rss_mb": round(self.peak_rss_mb)}


def _ray():
    try:
        import ray
    except ImportError:
        raise FlowplanError("--ray needs Ray: pip install 'flowplan[ray]'") from None
    return ray


def connect(cfg: RayConfig):
    """Join the cluster at ``cfg.address`` (once per process); returns the ``ray`` module."""
    ray = _ray()
    if not ray.is_initialized():
        try:
            ray.init(address=cfg.address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise FlowplanError(f"--ray {cfg.address}: cannot join the cluster ({e})") from None
    return ray


def _task(fn: Callable, args: tuple) -> tuple[object, dict]:
    """Inside a worker: one unit, and where it ran (node, host, pid, the process's peak RSS)."""
    ray = _ray()
    t = time.perf_counter()
    out = fn(*args)
    info = {"node": ray.get_runtime_context().get_node_id()[:8], "host": socket.gethostname(), "pid": os.getpid(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "wall_s": time.perf_counter() - t}
    return out, info


def run_units(fn: Callable, units: Iterable[tuple], cfg: RayConfig, *, bar=None, weight: Callable | None = None,
              stats: ClusterStats | None = None) -> Iterator[tuple[tuple, object]]:
    """Run ``fn(*unit)`` for every unit as Ray tasks; yield ``(unit, result)`` as each arrives (in
    completion order). ``units`` is read lazily, ``cfg.inflight`` at a time. ``bar``: a progress
    bar advanced by ``weight(unit)`` (default 1) per unit, its postfix the per-node counts,
    failures and peak RSS. ``stats``: filled as units finish."""
    ray = connect(cfg)
    cfg.check()
    stats = stats if stats is not None else ClusterStats(Counter())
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
                except ray.exceptions.RayTaskError as e:  # the unit's own error: the command's
                    cause = e.as_instanceof_cause()
                    raise (cause if isinstance(cause, FlowplanError) else FlowplanError(str(e))) from None
                except ray.exceptions.RayError as e:  # its worker or node died: run it again
                    stats.failures += 1
                    if attempt >= cfg.retries:
                        raise FlowplanError(f"a unit failed {attempt + 1} times on the cluster: {e}") from None
                    retry.append((unit, attempt + 1))
                    if bar is not None:
                        bar.set_postfix(**stats.postfix())
                    continue
                stats.per_node[info["node"]] += 1
                stats.peak_rss_mb = max(stats.peak_rss_mb, info["peak_rss_mb"])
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


__all__ = ["ClusterStats", "RayConfig", "connect", "run_units"]
