"""``--ray`` with a wrong address or bad limits fails at once with one clear line."""

from __future__ import annotations

import socket

import pytest

from flowplan.core.cluster import RayConfig, connect, run_units
from flowplan.core.errors import FlowplanError


def test_an_address_with_no_head_fails_at_once():
    pytest.importorskip("ray", reason="Ray is the optional extra: pip install 'flowplan[ray]'")
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(FlowplanError, match=f"--ray 127.0.0.1:{port}: no Ray head answers there"):
        connect(RayConfig(f"127.0.0.1:{port}"))


def test_limits_are_checked():
    with pytest.raises(FlowplanError, match="--ray-memory-mb"):
        RayConfig("auto", memory_mb=0).check()
    with pytest.raises(FlowplanError, match="'auto' or the head"):
        RayConfig("").check()


def test_a_units_own_error_is_the_commands_in_one_line(ray_cluster):
    # RayConfig.check on a bad config raises a FlowplanError inside the worker
    with pytest.raises(FlowplanError, match="^--ray: give 'auto' or the head's host:port$"):
        list(run_units(RayConfig.check, [(RayConfig(""),)], RayConfig(ray_cluster)))
