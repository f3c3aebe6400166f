"""Conventions that differ between SUMO and WOMD, as small pure functions.

* SUMO angle: degrees, 0 = north (+y), clockwise. WOMD heading: radians,
  counter-clockwise from +x, in [-pi, pi).
* SUMO reports a vehicle's *front bumper* centre; WOMD stores the box centre.
  (Persons are reported at their centre.)
* SUMO signal characters per controlled link map to WOMD lane signal states.
"""

from __future__ import annotations

import numpy as np

from flowplan.core.geometry import wrap_angle

from flowplan.data.types import SignalState

MPS_TO_MPH = 2.2369362920544


def sumo_angle_to_heading(angle_deg):
    """SUMO navigational degrees -> WOMD heading (rad, CCW from +x, [-pi, pi))."""
    return wrap_angle(np.radians(90.0 - np.asarray(angle_deg, np.float64)))


def front_to_centre(x, y, heading, length):
    """Box centre from the front-bumper position: move back half a length."""
    half = 0.5 * np.asarray(length)
    return np.asarray(x) - half * np.cos(heading), np.asarray(y) - half * np.sin(heading)


#: SUMO link state character -> WOMD lane signal state (sumo.dlr.de, "Traffic Lights"):
#: G protected green, g permissive green (must yield), y amber, r red, u red+amber,
#: s green right-turn-on-red (stop first), o/O off (blinking / no signal).
SIGNAL_CHAR = {
    "G": SignalState.GO,
    "g": SignalState.GO,
    "y": SignalState.CAUTION,
    "Y": SignalState.CAUTION,
    "u": SignalState.CAUTION,
    "r": SignalState.STOP,
    "R": SignalState.STOP,
    "s": SignalState.FLASHING_STOP,
    "o": SignalState.FLASHING_CAUTION,
    "O": SignalState.UNKNOWN,
}

#: bytes lookup table for vectorised conversion of state strings
SIGNAL_TABLE = np.zeros(256, np.int8)
for _c, _s in SIGNAL_CHAR.items():
    SIGNAL_TABLE[ord(_c)] = int(_s)


def signal_states(state_string: str) -> np.ndarray:
    """(L,) int8 :class:`SignalState` for a SUMO ``getRedYellowGreenState`` string."""
    return SIGNAL_TABLE[np.frombuffer(state_string.encode("ascii"), np.uint8)]


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a (P, D) polyline so consecutive points are at most ``spacing`` apart.

    Original vertices are kept (corners stay sharp); long segments get evenly
    spaced intermediate points.
    """
    points = np.asarray(points, np.float64)
    if len(points) < 2:
        return points
    seg = np.diff(points, axis=0)
    length = np.linalg.norm(seg[:, :2], axis=1)
    n = np.maximum(np.ceil(length / spacing - 1e-9).astype(np.int64), 1)
    frac = np.concatenate([np.arange(k) / k for k in n])
    start = np.repeat(np.arange(len(seg)), n)
    out = points[start] + frac[:, None] * seg[start]
    return np.concatenate([out, points[-1:]], axis=0)


def offset_polyline(points: np.ndarray, offset: float) -> np.ndarray:
    """Shift a (P, 2|3) polyline sideways by ``offset`` metres (positive = left).

    Uses per-vertex normals averaged over the adjacent segments (mitred
    corners without the mitre length correction, fine for lane widths).
    """
    p = np.asarray(points, np.float64)
    if len(p) < 2:
        return p.copy()
    d = np.diff(p[:, :2], axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    t = np.concatenate([d[:1], d[:-1] + d[1:], d[-1:]], axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-t[:, 1], t[:, 0]], axis=1)
    out = p.copy()
    out[:, :2] += offset * normal
    return out
