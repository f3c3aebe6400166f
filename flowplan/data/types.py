"""Typed scenario model in the world frame (numpy, frozen dataclasses).

A :class:`Scenario` is what one WOMD record holds, decoded into arrays with
fixed dtypes. Shape letters (docs/design.md section 6): A agents (tracks), T time
steps of the whole scenario, N features of one kind, P points (all polylines
of one kind concatenated), R records. Ragged data (polylines, lane lists) use
CSR offsets: item ``i`` is ``values[offsets[i]:offsets[i + 1]]``.

Validity is always an explicit boolean mask (True = valid), never inferred
from zeros. ``Scenario.validate()`` checks every invariant the rest of the
project relies on and raises :class:`~flowplan.core.errors.ScenarioValidationError`
with a precise reason.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from flowplan.core.errors import ScenarioValidationError


class ObjectType(IntEnum):
    """WOMD ``Track.ObjectType``."""

    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class LaneType(IntEnum):
    """WOMD ``LaneCenter.LaneType``."""

    UNDEFINED = 0
    FREEWAY = 1
    SURFACE_STREET = 2
    BIKE_LANE = 3


class RoadLineType(IntEnum):
    """WOMD ``RoadLine.RoadLineType``."""

    UNKNOWN = 0
    BROKEN_SINGLE_WHITE = 1
    SOLID_SINGLE_WHITE = 2
    SOLID_DOUBLE_WHITE = 3
    BROKEN_SINGLE_YELLOW = 4
    BROKEN_DOUBLE_YELLOW = 5
    SOLID_SINGLE_YELLOW = 6
    SOLID_DOUBLE_YELLOW = 7
    PASSING_DOUBLE_YELLOW = 8


class RoadEdgeType(IntEnum):
    """WOMD ``RoadEdge.RoadEdgeType``."""

    UNKNOWN = 0
    BOUNDARY = 1
    MEDIAN = 2


class SignalState(IntEnum):
    """WOMD ``TrafficSignalLaneState.State``."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


class MapKind(IntEnum):
    """Map feature kinds (the WOMD ``MapFeature`` oneof)."""

    LANE = 0
    ROAD_LINE = 1
    ROAD_EDGE = 2
    STOP_SIGN = 3
    CROSSWALK = 4
    SPEED_BUMP = 5
    DRIVEWAY = 6


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ScenarioValidationError(msg)


def _check_array(name: str, a: np.ndarray, dtype, shape: tuple) -> None:
    """``shape`` entries: an int, or None for 'any'."""
    _check(isinstance(a, np.ndarray), f"{name}: expected numpy array, got {type(a).__name__}")
    _check(a.dtype == np.dtype(dtype), f"{name}: dtype {a.dtype}, expected {np.dtype(dtype)}")
    _check(a.ndim == len(shape), f"{name}: shape {a.shape}, expected {len(shape)} dims")
    for i, (got, want) in enumerate(zip(a.shape, shape)):
        _check(want is None or got == want, f"{name}: shape {a.shape}, axis {i} should be {want}")


def _check_offsets(name: str, offsets: np.ndarray, n: int, total: int) -> None:
    _check_array(name, offsets, np.int64, (n + 1,))
    _check(offsets[0] == 0 and offsets[-1] == total, f"{name}: must start at 0 and end at {total}")
    _check(bool(np.all(np.diff(offsets) >= 0)), f"{name}: offsets must be non-decreasing")


@dataclass(frozen=True)
class Ragged:
    """A list of N variable-length int64 lists in CSR form.

    values: (V,) int64; offsets: (N + 1,) int64.
    """

    values: np.ndarray
    offsets: np.ndarray

    @staticmethod
    def from_lists(lists) -> "Ragged":
        lists = list(lists)
        lens = np.fromiter(map(len, lists), np.int64, count=len(lists))
        offsets = np.zeros(len(lens) + 1, np.int64)
        np.cumsum(lens, out=offsets[1:])
        values = np.fromiter(itertools.chain.from_iterable(lists), np.int64, count=int(offsets[-1]))
        return Ragged(values, offsets)

    @staticmethod
    def empty(n: int = 0) -> "Ragged":
        return Ragged(np.zeros(0, np.int64), np.zeros(n + 1, np.int64))

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def __getitem__(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def validate(self, name: str, n: int) -> None:
        _check_array(f"{name}.values", self.values, np.int64, (None,))
        _check_offsets(f"{name}.offsets", self.offsets, n, len(self.values))


@dataclass(frozen=True)
class Tracks:
    """Object tracks: A agents over T steps (world frame, SI units).

    id: (A,) int64 track id, unique.   object_type: (A,) int8 :class:`ObjectType`.
    xyz: (A, T, 3) float64 box centre.  size: (A, T, 3) float32 length, width, height.
    heading: (A, T) float32 rad.       velocity: (A, T, 2) float32 vx, vy in m/s.
    valid: (A, T) bool; values at invalid steps are meaningless.
    """

    id: np.ndarray
    object_type: np.ndarray
    xyz: np.ndarray
    size: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    valid: np.ndarray

    @property
    def num_agents(self) -> int:
        return int(self.id.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[1]) if self.valid.ndim == 2 else 0

    def validate(self, num_steps: int) -> None:
        a = self.id.shape[0] if isinstance(self.id, np.ndarray) and self.id.ndim == 1 else None
        _check_array("tracks.id", self.id, np.int64, (None,))
        _check_array("tracks.object_type", self.object_type, np.int8, (a,))
        _check_array("tracks.xyz", self.xyz, np.float64, (a, num_steps, 3))
        _check_array("tracks.size", self.size, np.float32, (a, num_steps, 3))
        _check_array("tracks.heading", self.heading, np.float32, (a, num_steps))
        _check_array("tracks.velocity", self.velocity, np.float32, (a, num_steps, 2))
        _check_array("tracks.valid", self.valid, np.bool_, (a, num_steps))
        _check(len(np.unique(self.id)) == a, "tracks.id: track ids are not unique")
        known = np.isin(self.object_type, [t.value for t in ObjectType])
        _check(bool(known.all()), f"tracks.object_type: unknown value {self.object_type[~known][:1]}")
        v = self.valid
        for name, arr in (("xyz", self.xyz), ("size", self.size), ("heading", self.heading), ("velocity", self.velocity)):
            bad = ~np.isfinite(arr[v])
            if bad.any():
                agent, step = np.argwhere(v)[np.nonzero(bad.reshape(bad.shape[0], -1).any(axis=1))[0][0]]
                _check(False, f"tracks.{name}: NaN/inf in a valid state (track index {agent}, step {step})")


@dataclass(frozen=True)
class Polylines:
    """N polylines (or closed polygons) of one map kind.

    feature_id: (N,) int64 WOMD feature id.  type: (N,) int16 kind-specific
    sub-type enum (:class:`LaneType`, :class:`RoadLineType`,
    :class:`RoadEdgeType`; 0 for polygons).  points: (P, 3) float64 x, y, z of
    all polylines concatenated; offsets: (N + 1,) int64.
    """

    feature_id: np.ndarray
    type: np.ndarray
    points: np.ndarray
    offsets: np.ndarray

    @staticmethod
    def empty() -> "Polylines":
        return Polylines(np.zeros(0, np.int64), np.zeros(0, np.int16), np.zeros((0, 3)), np.zeros(1, np.int64))

    def __len__(self) -> int:
        return int(self.feature_id.shape[0])

    def polyline(self, i: int) -> np.ndarray:
        """(P_i, 3) points of polyline ``i``."""
        return self.points[self.offsets[i] : self.offsets[i + 1]]

    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def validate(self, name: str) -> None:
        n = self.feature_id.shape[0] if isinstance(self.feature_id, np.ndarray) else None
        _check_array(f"{name}.feature_id", self.feature_id, np.int64, (None,))
        _check_array(f"{name}.type", self.type, np.int16, (n,))
        _check_array(f"{name}.points", self.points, np.float64, (None, 3))
        _check_offsets(f"{name}.offsets", self.offsets, n, self.points.shape[0])
        _check(bool(np.isfinite(self.points).all()), f"{name}.points: NaN/inf in map points")


@dataclass(frozen=True)
class Lanes(Polylines):
    """Lane centrelines: :class:`Polylines` plus lane attributes (N lanes).

    speed_limit_mph: (N,) float32 (WOMD keeps mph; 0 = unknown).
    interpolating: (N,) bool.  entry_lanes / exit_lanes: :class:`Ragged` of
    feature ids of the lanes this lane is entered from / exits to.
    """

    speed_limit_mph: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    interpolating: np.ndarray = field(default_factory=lambda: np.zeros(0, np.bool_))
    entry_lanes: Ragged = field(default_factory=Ragged.empty)
    exit_lanes: Ragged = field(default_factory=Ragged.empty)

    @staticmethod
    def empty() -> "Lanes":
        p = Polylines.empty()
        return Lanes(p.feature_id, p.type, p.points, p.offsets)

    def validate(self, name: str = "lanes") -> None:
        super().validate(name)
        n = len(self)
        _check_array(f"{name}.speed_limit_mph", self.speed_limit_mph, np.float32, (n,))
        _check_array(f"{name}.interpolating", self.interpolating, np.bool_, (n,))
        self.entry_lanes.validate(f"{name}.entry_lanes", n)
        self.exit_lanes.validate(f"{name}.exit_lanes", n)


@dataclass(frozen=True)
class StopSigns:
    """N stop signs. feature_id: (N,) int64; position: (N, 3) float64;
    lanes: :class:`Ragged` ids of the lanes each sign controls."""

    feature_id: np.ndarray
    position: np.ndarray
    lanes: Ragged

    @staticmethod
    def empty() -> "StopSigns":
        return StopSigns(np.zeros(0, np.int64), np.zeros((0, 3)), Ragged.empty())

    def __len__(self) -> int:
        return int(self.feature_id.shape[0])

    def validate(self) -> None:
        n = self.feature_id.shape[0]
        _check_array("stop_signs.feature_id", self.feature_id, np.int64, (None,))
        _check_array("stop_signs.position", self.position, np.float64, (n, 3))
        _check(bool(np.isfinite(self.position).all()), "stop_signs.position: NaN/inf")
        self.lanes.validate("stop_signs.lanes", n)


@dataclass(frozen=True)
class MapFeatures:
    """The static map, by kind. Feature ids are unique across all kinds."""

    lanes: Lanes
    road_lines: Polylines
    road_edges: Polylines
    crosswalks: Polylines
    speed_bumps: Polylines
    driveways: Polylines
    stop_signs: StopSigns

    @staticmethod
    def empty() -> "MapFeatures":
        e = Polylines.empty
        return MapFeatures(Lanes.empty(), e(), e(), e(), e(), e(), StopSigns.empty())

    def counts(self) -> dict[str, int]:
        """Number of features per kind, keyed by :class:`MapKind` name (lower case)."""
        return {
            "lane": len(self.lanes),
            "road_line": len(self.road_lines),
            "road_edge": len(self.road_edges),
            "stop_sign": len(self.stop_signs),
            "crosswalk": len(self.crosswalks),
            "speed_bump": len(self.speed_bumps),
            "driveway": len(self.driveways),
        }

    @property
    def num_features(self) -> int:
        return sum(self.counts().values())

    def all_ids(self) -> np.ndarray:
        return np.concatenate(
            [self.lanes.feature_id, self.road_lines.feature_id, self.road_edges.feature_id,
             self.crosswalks.feature_id, self.speed_bumps.feature_id, self.driveways.feature_id,
             self.stop_signs.feature_id]
        )

    def validate(self) -> None:
        self.lanes.validate("lanes")
        for name in ("road_lines", "road_edges", "crosswalks", "speed_bumps", "driveways"):
            getattr(self, name).validate(name)
        self.stop_signs.validate()
        ids = self.all_ids()
        _check(len(np.unique(ids)) == len(ids), "map: feature ids are not unique")


@dataclass(frozen=True)
class SignalStates:
    """Dynamic map states (traffic lights) as R flat records, one per (step, lane).

    step: (R,) int32 time index into the scenario; lane_id: (R,) int64 lane
    feature id; state: (R,) int8 :class:`SignalState`; stop_point: (R, 3)
    float64. A lane without a record at a step has no known signal there.
    """

    step: np.ndarray
    lane_id: np.ndarray
    state: np.ndarray
    stop_point: np.ndarray

    @staticmethod
    def empty() -> "SignalStates":
        return SignalStates(np.zeros(0, np.int32), np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros((0, 3)))

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def at_step(self, t: int) -> dict[int, SignalState]:
        """{lane feature id: state} at time index ``t``."""
        sel = self.step == t
        return {int(l): SignalState(int(s)) for l, s in zip(self.lane_id[sel], self.state[sel])}

    def lane_matrix(self, lane_ids: np.ndarray, num_steps: int) -> np.ndarray:
        """(T, L) int8 state per step for the given lane ids (UNKNOWN where absent)."""
        out = np.zeros((num_steps, len(lane_ids)), np.int8)
        order = np.argsort(lane_ids)
        pos = np.searchsorted(lane_ids[order], self.lane_id)
        pos = np.clip(pos, 0, max(len(lane_ids) - 1, 0))
        hit = (len(lane_ids) > 0) & (lane_ids[order][pos] == self.lane_id) if len(lane_ids) else np.zeros(len(self), bool)
        out[self.step[hit], order[pos[hit]]] = self.state[hit]
        return out

    def validate(self, num_steps: int) -> None:
        r = self.step.shape[0]
        _check_array("signals.step", self.step, np.int32, (None,))
        _check_array("signals.lane_id", self.lane_id, np.int64, (r,))
        _check_array("signals.state", self.state, np.int8, (r,))
        _check_array("signals.stop_point", self.stop_point, np.float64, (r, 3))
        _check(bool(((self.step >= 0) & (self.step < num_steps)).all()), "signals.step: index out of range")
        known = np.isin(self.state, [s.value for s in SignalState])
        _check(bool(known.all()), "signals.state: unknown signal state value")


@dataclass(frozen=True)
class Scenario:
    """One driving scene in the world frame.

    timestamps: (T,) float64 seconds.  current_time_index: index of "now" in
    [0, T).  sdc_index: index into ``tracks`` of the self-driving car.
    tracks_to_predict: (K,) int64 track *indices*; tracks_to_predict_difficulty:
    (K,) int8.  objects_of_interest: (J,) int64 track *ids* (WOMD convention);
    non-empty marks an interactive scene.
    """

    scenario_id: str
    timestamps: np.ndarray
    current_time_index: int
    tracks: Tracks
    map: MapFeatures
    signals: SignalStates
    sdc_index: int
    tracks_to_predict: np.ndarray
    tracks_to_predict_difficulty: np.ndarray
    objects_of_interest: np.ndarray

    @property
    def num_steps(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.timestamps[-1] - self.timestamps[0]) if self.num_steps else 0.0

    @property
    def is_interactive(self) -> bool:
        return self.objects_of_interest.size > 0

    def validate(self) -> "Scenario":
        """Check shapes, dtypes, index ranges and finiteness; returns self."""
        _check(isinstance(self.scenario_id, str), "scenario_id: must be a string")
        _check_array("timestamps", self.timestamps, np.float64, (None,))
        t = self.num_steps
        _check(t > 0, "timestamps: scenario has no time steps")
        _check(bool(np.isfinite(self.timestamps).all()), "timestamps: NaN/inf")
        _check(bool(np.all(np.diff(self.timestamps) > 0)), "timestamps: not strictly increasing")
        _check(0 <= self.current_time_index < t, f"current_time_index {self.current_time_index} outside [0, {t})")
        _check(self.tracks.num_agents > 0, "tracks: scenario has zero tracks")
        self.tracks.validate(t)
        a = self.tracks.num_agents
        _check(0 <= self.sdc_index < a, f"sdc_index {self.sdc_index} out of range for {a} tracks")
        _check(self.map.num_features > 0, "map: scenario has an empty map")
        self.map.validate()
        self.signals.validate(t)
        _check_array("tracks_to_predict", self.tracks_to_predict, np.int64, (None,))
        _check_array("tracks_to_predict_difficulty", self.tracks_to_predict_difficulty, np.int8,
                     (self.tracks_to_predict.shape[0],))
        _check(bool(((self.tracks_to_predict >= 0) & (self.tracks_to_predict < a)).all()),
               "tracks_to_predict: track index out of range")
        _check_array("objects_of_interest", self.objects_of_interest, np.int64, (None,))
        return self
