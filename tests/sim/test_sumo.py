"""The SUMO closed loop: a catalogue scene, the expert and a planner driving it (short)."""

from __future__ import annotations

import numpy as np
import pytest

from flowplan.planner.registry import build_planner
from flowplan.sim.metrics import rollout_metrics
from flowplan.sim.replay import NotDrivable
from flowplan.sim.rollout import rollout

pytest.importorskip("libsumo")


def test_catalogue_is_seeded():
    from flowplan.sim.sumo import CATALOGUE, catalogue

    a, b = catalogue(7, seed=3), catalogue(7, seed=3)
    assert a == b and [s.kind for s in a[:5]] == list(CATALOGUE) and catalogue(7, seed=4) != a


def test_sumo_rollout_expert_then_planner():
    from flowplan.sim.sumo import SumoSession, catalogue

    scene = next(s for s in catalogue(10, seed=0) if s.kind == "stop-and-go")
    try:
        session = SumoSession(scene, ticks=15)
    except NotDrivable as e:
        pytest.fail(f"the seeded scene found no ego: {e}")
    with session:
        expert = rollout(session.sim(expert=True), build_planner("log"))
        session.set_expert(expert.ego_xy)
        sim = session.sim()
        assert sim.world.observe(sim.t).tracks.valid[sim.ego, : sim.t + 1].all()
        r = rollout(sim, build_planner("idm"))
        again = rollout(session.sim(), build_planner("idm"))  # the saved start: the same drive again
    for x in (expert, r):
        assert x.meta["status"] == "ok" and x.num_steps == 16 and np.isfinite(x.ego_xy).all()
    assert np.allclose(r.ego_xy, again.ego_xy)
    assert np.allclose(r.ego_xy[0], expert.ego_xy[0])  # both start where the scene starts
    m = rollout_metrics(r)
    assert np.isfinite(m["score"]) and m["expert_progress_m"] >= 0.0
    assert len(r.latency_ms) == 15 and np.isfinite(r.latency_ms).all()
