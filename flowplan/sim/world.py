"""The simulated world: every object's state at every step so far, in the shapes of a
:class:`~flowplan.data.types.Tracks`, written step by step by a simulator.

A planner sees the world through :meth:`World.observe`: a :class:`Scenario` whose current
step is the simulator's and whose later steps are invalid, so the one feature function of
training (:func:`flowplan.data.features.make_sample`) builds its input and nothing recorded
after "now" can leak into a plan.

Shapes: A objects (grows as a simulator adds them), T steps of the whole rollout.
"""

from __future__ import annotations

import numpy as np

from flowplan.core.constants import DT
from flowplan.data.types import MapFeatures, Scenario, SignalStates, Tracks


class World:
    """Mutable tracks of a rollout (world frame, SI units): id (A,), object_type (A,),
    xyz (A, T, 3), size (A, T, 3), heading (A, T), velocity (A, T, 2), valid (A, T);
    ``sdc`` the ego's row; signals as flat records (step, lane id, state, stop point)."""

    def __init__(self, scenario_id: str, num_steps: int, map_features: MapFeatures, *, capacity: int = 64):
        self.scenario_id = scenario_id
        self.num_steps = int(num_steps)
        self.map = map_features
        self.num_agents = 0
        self.sdc = 0
        t = self.num_steps
        self.id = np.zeros(capacity, np.int64)
        self.object_type = np.zeros(capacity, np.int8)
        self.xyz = np.zeros((capacity, t, 3))
        self.size = np.zeros((capacity, t, 3), np.float32)
        self.heading = np.zeros((capacity, t), np.float32)
        self.velocity = np.zeros((capacity, t, 2), np.float32)
        self.valid = np.zeros((capacity, t), bool)
        self._signals: list[SignalStates] = []
        self._row: dict[int, int] = {}

    # ------------------------------------------------------------------ building
    @staticmethod
    def of_scenario(scenario: Scenario) -> "World":
        """A world holding a copy of a scenario's tracks and signals (log replay)."""
        tr = scenario.tracks
        w = World(scenario.scenario_id, scenario.num_steps, scenario.map, capacity=max(tr.num_agents, 1))
        n = tr.num_agents
        w.num_agents = n
        w.id[:n], w.object_type[:n] = tr.id, tr.object_type
        w.xyz[:n], w.size[:n], w.heading[:n] = tr.xyz, tr.size, tr.heading
        w.velocity[:n], w.valid[:n] = tr.velocity, tr.valid
        w._row = {int(t): i for i, t in enumerate(tr.id)}
        w.sdc = scenario.sdc_index
        w._signals = [scenario.signals]
        return w

    def row(self, track_id: int, object_type: int = 1) -> int:
        """The row of ``track_id``, added (all steps invalid) when new."""
        r = self._row.get(int(track_id))
        if r is not None:
            return r
        if self.num_agents == len(self.id):
            grow = len(self.id)
            pad = lambda a: np.concatenate([a, np.zeros((grow,) + a.shape[1:], a.dtype)])  # noqa: E731
            for name in ("id", "object_type", "xyz", "size", "heading", "velocity", "valid"):
                setattr(self, name, pad(getattr(self, name)))
        r = self.num_agents
        self.num_agents += 1
        self.id[r], self.object_type[r] = track_id, object_type
        self._row[int(track_id)] = r
        return r

    def set(self, row: int, t: int, xy, heading: float, velocity, size) -> None:
        """The state of object ``row`` at step ``t`` (and mark it valid there)."""
        self.xyz[row, t, :2] = xy
        self.xyz[row, t, 2] = 0.0
        self.heading[row, t] = heading
        self.velocity[row, t] = velocity
        self.size[row, t] = size
        self.valid[row, t] = True

    def add_signals(self, signals: SignalStates) -> None:
        if len(signals):
            self._signals.append(signals)

    def signals(self) -> SignalStates:
        parts = [s for s in self._signals if len(s)]
        if not parts:
            return SignalStates.empty()
        if len(parts) > 1:
            parts = [SignalStates(np.concatenate([p.step for p in parts]), np.concatenate([p.lane_id for p in parts]),
                                  np.concatenate([p.state for p in parts]),
                                  np.concatenate([p.stop_point for p in parts]))]
            self._signals = parts
        return parts[0]

    # ------------------------------------------------------------------ viewing
    def tracks(self, upto: int | None = None) -> Tracks:
        """The tracks so far; steps after ``upto`` are marked invalid."""
        n = self.num_agents
        valid = self.valid[:n].copy()
        if upto is not None:
            valid[:, upto + 1:] = False
        return Tracks(id=self.id[:n].copy(), object_type=self.object_type[:n].copy(), xyz=self.xyz[:n],
                      size=self.size[:n], heading=self.heading[:n], velocity=self.velocity[:n], valid=valid)

    def observe(self, t: int) -> Scenario:
        """The scene a planner sees at step ``t``: its SDC is the ego, nothing after ``t`` is valid."""
        sig = self.signals()
        keep = sig.step <= t
        if not keep.all():
            sig = SignalStates(sig.step[keep], sig.lane_id[keep], sig.state[keep], sig.stop_point[keep])
        return Scenario(scenario_id=self.scenario_id, timestamps=np.round(np.arange(self.num_steps) * DT, 6),
                        current_time_index=int(t), tracks=self.tracks(upto=t), map=self.map, signals=sig,
                        sdc_index=self.sdc, tracks_to_predict=np.zeros(0, np.int64),
                        tracks_to_predict_difficulty=np.zeros(0, np.int8), objects_of_interest=np.zeros(0, np.int64))


__all__ = ["World"]
