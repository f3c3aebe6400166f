"""The IDM law (flowplan.data.idm), the IDM planner and the route corridor (flowplan.planner.idm, .refiners)."""

from __future__ import annotations

import numpy as np
import pytest

from flowplan.data.features import FEATURE_PRESETS
from flowplan.data.lanes import Polyline
from flowplan.data.idm import IDM_PRESETS, IdmParams, curve_speed_cap, idm_accel, idm_profile, route_leader
from flowplan.planner.idm import IdmPlanner

from conftest import make_scenario
from roads import road_scene


def test_idm_law_closed_forms():
    p = IdmParams(desired_speed=10.0, min_gap=2.0, headway=1.5, max_accel=1.0, decel=2.0)
    assert float(idm_accel(10.0, np.inf, 0.0, p)) == pytest.approx(0.0)  # at the desired speed, free road
    assert float(idm_accel(0.0, 2.0, 0.0, p)) == pytest.approx(0.0)  # standing at the minimum gap
    assert float(idm_accel(0.0, np.inf, 0.0, p)) == pytest.approx(1.0)  # free start
    s, v = idm_profile(10.0, 30.0, 0.0, p, 10.0, 150)  # brake for a standing car 30 m ahead
    assert v[-1] < 0.05 and 30.0 - 2.0 - 1.0 < s[-1] < 30.0


def test_the_profile_steps_idm_law_exactly():
    """idm_accel -- one driver, or many as arrays -- gives the IDM law written out on numpy
    float64 scalars to the bit (free road and leaders, gaps under the 0.1 m floor, desired
    speeds under 0.1 m/s, hard braking), and idm_profile integrates it: each speed the last
    plus a dt, floored at 0."""
    def law(v, gap, v_lead, p, v0):  # the module docstring's formula, numpy scalars
        v, gap, v_lead, v0 = (np.float64(x) for x in (v, gap, v_lead, v0))
        v0, gap = np.maximum(v0, 0.1), np.maximum(gap, 0.1)
        s_star = p.min_gap + np.maximum(0.0, v * p.headway + v * (v - v_lead) / (2 * np.sqrt(p.max_accel * p.decel)))
        a = p.max_accel * (1 - (v / v0) ** p.exponent - ((s_star / gap) ** 2 if np.isfinite(gap) else 0.0))
        return float(np.clip(a, -p.max_brake, p.max_accel))

    rng = np.random.default_rng(0)
    for p in IDM_PRESETS.values():
        v, v_lead, v0 = rng.uniform(0, 35, 500), rng.uniform(0, 35, 500), rng.uniform(-1, 35, 500)
        gap = np.where(rng.random(500) < 0.3, np.inf, rng.uniform(-5, 150, 500))
        many = idm_accel(v, gap, v_lead, p, v0)
        for i, (a, g, b, c) in enumerate(zip(v.tolist(), gap.tolist(), v_lead.tolist(), v0.tolist())):
            assert idm_accel(a, g, b, p, c) == law(a, g, b, p, c) == many[i]
    p = IDM_PRESETS["planner"]
    s, speed = idm_profile(12.0, 25.0, 3.0, p, 15.0, 80)
    prev, x, lead = 12.0, 0.0, 25.0
    for k in range(80):
        a = float(idm_accel(prev, lead - x, 3.0, p, 15.0))
        nv = max(0.0, prev + a * 0.1)
        x += 0.5 * (prev + nv) * 0.1
        lead += 3.0 * 0.1
        assert speed[k] == nv and s[k] == x
        prev = nv


def test_curve_cap():
    theta = np.linspace(0, np.pi / 2, 40)  # a quarter circle of radius 10 m after 100 m straight
    arc = np.stack([100 + 10 * np.sin(theta), 10 - 10 * np.cos(theta)], 1)
    line = Polyline.of(np.concatenate([np.stack([np.arange(0.0, 100.0), np.zeros(100)], 1), arc]))
    cap = curve_speed_cap(line, 0.0, 20.0, lat_accel=2.5, decel=2.0)
    assert cap[108] == pytest.approx(np.sqrt(2.5 * 10), rel=0.1)  # sqrt(a R) = 5 m/s in the curve
    assert cap[0] == 20.0 and np.all(np.diff(cap[:100]) <= 1e-9)  # slows down towards it


def test_leader_on_route_and_idm_plan_stops_behind_it():
    sc = road_scene(agents=[(30.0, 0.3, 0.0, 1), (15.0, 3.6, 0.0, 1)], ego_speed=10.0)  # one ahead, one beside
    route = Polyline.of(np.stack([np.arange(-50.0, 400.0), np.zeros(450)], 1))
    lead = route_leader(route, sc, 0)
    assert lead.kind == "agent" and lead.gap == pytest.approx(30.0 - 4.6) and lead.speed == 0.0
    plan = IdmPlanner(FEATURE_PRESETS["cpu-small"]).plan(sc)
    end = plan.ego_plan_world[-1]
    assert 30.0 - 4.6 - 2.5 < end[0] < 30.0 - 4.6 and abs(end[1]) < 1e-6
    assert IDM_PRESETS["waymax"].desired_speed == 30.0 and IDM_PRESETS["nuplan"].min_gap == 1.0


def test_leader_in_the_egos_lane_counts_where_the_route_changes_lanes():
    sc = road_scene(agents=[(20.0, 0.0, 2.0, 1)], ego_speed=10.0)
    other_lane = Polyline.of(np.stack([np.arange(-50.0, 400.0), np.full(450, 3.6)], 1))  # the route 3.6 m left
    lead = route_leader(other_lane, sc, 0)
    assert lead.kind == "agent" and lead.gap == pytest.approx(20.0 - 4.6) and lead.speed == pytest.approx(2.0)


def test_route_corridor_keeps_the_speed_profile_and_the_envelope_caps_it():
    from flowplan.planner.refiners import NoRefinement, RouteRefinement

    # an L-shaped route (east 20 m, then north); the plan cuts the corner at 10 m/s
    route = np.concatenate([np.stack([np.arange(0.0, 20.0), np.zeros(20)], 1),
                            np.stack([np.full(60, 20.0), np.arange(0.0, 60.0)], 1)])
    t = np.arange(1, 81) * 0.1
    plan = np.stack([10 * t * np.cos(0.6), 10 * t * np.sin(0.6)], 1)[None]  # straight across the corner
    from flowplan.planner.refiners import RefineContext

    out = RouteRefinement(NoRefinement(), half_width=0.25).refine(plan, RefineContext(plan[0, -1], route=route)).positions
    line = Polyline.of(route)
    s, d = line.project(out[0])
    assert s[:60] == pytest.approx(10 * t[:60], abs=0.2)  # the distance covered by each step is the plan's (0.2: the corner)
    assert np.abs(d[:60]).max() <= 0.25 + 1e-6  # (past the route's end it goes on straight)
    cap = np.minimum(10 * t, 15.0)  # stop 15 m along the route
    guarded = RouteRefinement(NoRefinement(), envelope=lambda *args: cap)  # the envelope function's answer
    scene = make_scenario(seed=0)
    ctx = RefineContext(plan[0, -1], route=route, scene=scene, route_world=route)
    out = guarded.refine(plan, ctx).positions
    s, _ = line.project(out[0])
    assert s.max() == pytest.approx(15.0, abs=0.05) and s[10] == pytest.approx(11.0, abs=0.05)
