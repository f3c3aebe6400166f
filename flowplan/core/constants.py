"""Named constants of the problem (docs/design.md section 2) and the vehicle limits
of the paper (section V-A). One home, so a literal 0.1 or 6.0 never drifts."""

from __future__ import annotations

from dataclasses import dataclass

#: seconds per step of WOMD (and of every plan)
DT = 0.1
#: history steps the model sees, the current one included (WOMD indices 1..10; 10 = now)
HISTORY = 10
#: index of the current step in a 91-step WOMD scenario
CURRENT_INDEX = 10
#: future steps planned and predicted (8 s)
FUTURE = 80
#: predicted agents besides the ego (the N_o nearest within ``AGENT_RADIUS``)
NUM_AGENTS = 5
#: metres: predicted agents are chosen within this distance of the ego now
AGENT_RADIUS = 10.0
#: channels of a planned / predicted state: x, y, vx, vy
STATE_DIM = 4
#: m/s at or below which a vehicle stands: a collision while the ego stands is not its fault
#: (the closed-loop metrics and the sample selector share it)
STOPPED = 0.05


@dataclass(frozen=True)
class VehicleLimits:
    """Kinematic limits a plan is held to (QP constraints, violation metrics).

    a_lim: m/s^2 on |tangential acceleration| (on braking when ``accel_lim`` is set);
    accel_lim: m/s^2 on speeding up (None: a_lim); w_lim: rad/s on |yaw rate|; lat_lim: m/s^2
    on |lateral acceleration| (None: only the yaw rate); min_speed: m/s below which yaw rate
    and curvature are ill-posed and skipped; max_curvature: 1/m on |curvature|, the tightest
    turn the car can steer at any speed (None: none)."""

    a_lim: float = 6.0
    w_lim: float = 0.3
    min_speed: float = 0.5
    accel_lim: float | None = None
    lat_lim: float | None = None
    max_curvature: float | None = None


#: the paper's limits (section V-A): a_lim = 6.0 m/s^2, w_lim = 0.3 rad/s. The evaluation's
#: violation metrics (Tables III-IV) are always measured against these.
PAPER_LIMITS = VehicleLimits()

#: named limit sets for the refinement. ``default``: nuPlan's comfort bounds (closed_loop.md):
#: braking 4.05 and speeding up 2.40 m/s^2, yaw rate 0.95 rad/s, lateral acceleration 4.89 m/s^2,
#: and the curvature the simulated car steers at most (0.3 1/m, Waymax's bicycle model).
#: The paper's 0.3 rad/s is exceeded at 8 % of the moving steps of the recorded SUMO egos (p99
#: 2.1 rad/s) and by an ordinary urban turn (5 m/s on a 10 m radius is 0.5 rad/s), so a plan held
#: to it cannot follow the road through a junction; the comfort bounds are what a driven plan is
#: scored against.
VEHICLE_LIMITS = {"paper": PAPER_LIMITS,
                  "default": VehicleLimits(a_lim=4.05, w_lim=0.95, accel_lim=2.40, lat_lim=4.89, max_curvature=0.3)}
