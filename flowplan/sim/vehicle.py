"""How the ego moves in the closed loop: a kinematic bicycle driven by (acceleration,
curvature) actions through first-order actuator lags, and the tracker that turns a plan into
those actions. Plans are tracked, never teleported (closed_loop.md, "Ego actuation").

The model is Waymax's invertible bicycle (action: acceleration and curvature, |a| <= 6 m/s^2,
|curvature| <= 0.3 1/m) with nuPlan's actuator lags (acceleration 0.2 s, steering 0.05 s).
The tracker is a speed-preview controller (the plan's speed 0.5 s ahead) plus pure pursuit
on the plan's path (look-ahead 0.9 s of travel, 3-20 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowplan.core.constants import DT, VEHICLE_LIMITS
from flowplan.core.geometry import wrap_angle


@dataclass(frozen=True)
class VehicleModel:
    """Limits and lags of the simulated ego."""

    max_accel: float = 6.0  # |a| bound of an action, m/s^2 (Waymax)
    max_curvature: float = VEHICLE_LIMITS["default"].max_curvature  # |kappa| bound, 1/m (Waymax's 0.3)
    max_speed: float = 40.0
    accel_lag: float = 0.2  # s (nuPlan)
    steer_lag: float = 0.05  # s (nuPlan)


@dataclass(frozen=True)
class EgoState:
    """The ego at one step: centre x, y (m, world), heading (rad), speed v (m/s, >= 0), the
    applied acceleration a (m/s^2) and curvature kappa (1/m) after the lags."""

    x: float
    y: float
    heading: float
    v: float
    a: float = 0.0
    kappa: float = 0.0

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y], np.float64)

    @property
    def velocity(self) -> np.ndarray:
        return self.v * np.array([np.cos(self.heading), np.sin(self.heading)])


def step(state: EgoState, accel_cmd: float, kappa_cmd: float, model: VehicleModel = VehicleModel(),
         dt: float = DT) -> EgoState:
    """One step of the bicycle: lag the commands, clip them, integrate exactly along the arc."""
    a_cmd = float(np.clip(accel_cmd, -model.max_accel, model.max_accel))
    k_cmd = float(np.clip(kappa_cmd, -model.max_curvature, model.max_curvature))
    a = state.a + (1 - np.exp(-dt / model.accel_lag)) * (a_cmd - state.a)
    kappa = state.kappa + (1 - np.exp(-dt / model.steer_lag)) * (k_cmd - state.kappa)
    v_new = float(np.clip(state.v + a * dt, 0.0, model.max_speed))
    ds = 0.5 * (state.v + v_new) * dt
    if v_new == 0.0 and state.v + a * dt < 0:  # braking to a stop within the step
        a = -state.v / dt
    dh = kappa * ds
    mid = state.heading + 0.5 * dh
    return EgoState(state.x + ds * np.cos(mid), state.y + ds * np.sin(mid), float(wrap_angle(state.heading + dh)),
                    v_new, float(a), float(kappa))


def inverse(xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """Waymax's bicycle inverse between consecutive states (T,) -> (T - 1,) accelerations
    a = dv/dt and curvatures kappa = dyaw / (v dt + a dt^2 / 2), 0 below 0.6 m/s."""
    v = np.asarray(speed, np.float64)
    a = np.diff(v) / dt
    dist = v[:-1] * dt + 0.5 * a * dt ** 2
    dyaw = wrap_angle(np.diff(np.asarray(heading, np.float64)))
    kappa = np.where(v[:-1] >= 0.6, dyaw / np.maximum(np.abs(dist), 1e-6), 0.0)
    return a, kappa


@dataclass(frozen=True)
class Tracker:
    """Plan (Tf, 2) world positions at t + dt, t + 2 dt, ... -> (acceleration, curvature)."""

    preview_s: float = 0.5  # speed target: the plan's speed this far ahead
    lookahead_s: float = 0.9  # pure pursuit look-ahead distance = speed x this ...
    lookahead_min: float = 3.0  # ... clipped to [min, max] metres
    lookahead_max: float = 20.0
    stop_length: float = 0.3  # a plan shorter than this over its horizon means "stand still"

    def command(self, state: EgoState, plan: np.ndarray, dt: float = DT) -> tuple[float, float]:
        plan = np.asarray(plan, np.float64)
        path = np.concatenate([state.xy[None], plan])
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        if seg.sum() < self.stop_length or len(plan) < 2:
            return -state.v / max(self.preview_s, dt), 0.0
        k = int(np.clip(round(self.preview_s / dt), 1, len(seg) - 1))
        v_ref = float(seg[k - 1: k + 1].mean()) / dt
        accel = (v_ref - state.v) / self.preview_s
        # pure pursuit towards the path point one look-ahead distance along the plan
        ld = float(np.clip(state.v * self.lookahead_s, self.lookahead_min, self.lookahead_max))
        s = np.r_[0.0, np.cumsum(seg)]
        if s[-1] < 1.0:
            return accel, 0.0
        target_s = min(ld, s[-1])
        tx = np.interp(target_s, s, path[:, 0])
        ty = np.interp(target_s, s, path[:, 1])
        dx, dy = tx - state.x, ty - state.y
        c, sn = np.cos(state.heading), np.sin(state.heading)
        lx, ly = c * dx + sn * dy, -sn * dx + c * dy
        dist2 = lx * lx + ly * ly
        if lx < 0 and state.v < 0.5:  # the plan lies behind a standing ego: do not turn on the spot
            return accel, 0.0
        kappa = 2.0 * ly / max(dist2, 1e-6)
        return float(accel), float(kappa)


def track(state: EgoState, plan: np.ndarray, steps: int = 1, tracker: Tracker = Tracker(),
          model: VehicleModel = VehicleModel(), dt: float = DT) -> list[EgoState]:
    """Follow ``plan`` for ``steps`` steps (the plan is re-read from the new position each step);
    returns the states after each step."""
    out = []
    plan = np.asarray(plan, np.float64)
    for i in range(steps):
        a, k = tracker.command(state, plan[i:] if i < len(plan) - 1 else plan[-2:], dt)
        state = step(state, a, k, model, dt)
        out.append(state)
    return out


def from_track(xy: np.ndarray, heading: float, velocity: np.ndarray) -> EgoState:
    """The ego state of a logged track step (speed = |velocity|)."""
    return EgoState(float(xy[0]), float(xy[1]), float(heading), float(np.hypot(*np.asarray(velocity, np.float64))))


__all__ = ["EgoState", "Tracker", "VehicleModel", "from_track", "inverse", "step", "track"]
