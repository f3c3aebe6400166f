"""Cut a simulation log into WOMD-style scenarios around chosen egos.

A window is 91 steps (9.1 s at 10 Hz) with ``current_time_index = 10``. The
SDC of a window is a car or van valid at all 91 steps (a teleport gap makes it
ineligible) with at least one other agent within 10 m at the current step.
Each scenario keeps the tracks near the SDC, the map cropped around it, the
signal states of the cropped signalised lanes, ``tracks_to_predict`` and, when
the SDC interacts with someone, ``objects_of_interest`` (the interactive
split). Behaviour tags describe what the SDC does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowplan.core.constants import CURRENT_INDEX, DT
from flowplan.core.geometry import wrap_angle
from flowplan.data.sumo.convert import SIGNAL_TABLE
from flowplan.data.sumo.network import NetworkMap
from flowplan.data.sumo.simulate import SimLog
from flowplan.data.types import MapKind, Scenario, SignalStates, Tracks

WINDOW = 91
CURRENT = CURRENT_INDEX


@dataclass(frozen=True)
class SceneConfig:
    track_radius: float = 50.0  # agents within this of the SDC at the current step ...
    track_radius_any: float = 30.0  # ... or within this at any step of the window
    max_tracks: int = 40
    map_radius: float = 70.0
    neighbour_radius: float = 10.0  # an SDC needs an agent this close at the current step
    stationary_path_m: float = 2.0  # SDC path shorter than this over the window: stationary
    max_stationary_share: float = 0.15
    egos_per_window: int = 6
    window_stride: int = 10  # steps between window starts


@dataclass(frozen=True)
class Window:
    """Dense arrays of all actors present in steps [t0, t0 + 91)."""

    t0: int
    actors: np.ndarray  # (A,) actor ids in the log
    valid: np.ndarray  # (A, 91)
    xy: np.ndarray  # (A, 91, 2)
    heading: np.ndarray  # (A, 91)
    speed: np.ndarray  # (A, 91)
    lane: np.ndarray  # (A, 91) lane feature id or -1


def window(log: SimLog, t0: int) -> Window:
    lo, hi = log.step_starts[t0], log.step_starts[t0 + WINDOW]
    actor = log.actor[lo:hi]
    actors, inv = np.unique(actor, return_inverse=True)
    t = log.step[lo:hi] - t0
    a = len(actors)
    valid = np.zeros((a, WINDOW), bool)
    valid[inv, t] = True
    xy = np.zeros((a, WINDOW, 2))
    xy[inv, t, 0] = log.x[lo:hi]
    xy[inv, t, 1] = log.y[lo:hi]
    heading = np.zeros((a, WINDOW), np.float32)
    heading[inv, t] = log.heading[lo:hi]
    speed = np.zeros((a, WINDOW), np.float32)
    speed[inv, t] = log.speed[lo:hi]
    lane = np.full((a, WINDOW), -1, np.int32)
    lane[inv, t] = log.lane[lo:hi]
    return Window(t0, actors, valid, xy, heading, speed, lane)


def path_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def choose_egos(log: SimLog, w: Window, cfg: SceneConfig, rng: np.random.Generator,
                stationary_budget: float, stats: dict | None = None) -> list[int]:
    """Indices into ``w.actors`` of the SDCs for this window (seeded).

    Stationary candidates are taken only while ``stationary_budget`` lasts;
    ``stats`` counts eligible candidates and how many of them were stationary
    (the share before this cap)."""
    full = w.valid.all(axis=1) & log.sdc_ok[w.actors]
    cand = np.nonzero(full)[0]
    if len(cand) == 0:
        return []
    now = w.xy[:, CURRENT]
    present = w.valid[:, CURRENT]
    d = np.linalg.norm(now[cand, None] - now[None, present], axis=-1)
    d[d == 0] = np.inf  # itself
    cand = cand[(d < cfg.neighbour_radius).any(axis=1)]
    rng.shuffle(cand)
    chosen = []
    for c in cand:
        stationary = path_length(w.xy[c]) < cfg.stationary_path_m
        if stats is not None:
            stats["eligible"] = stats.get("eligible", 0) + 1
            stats["eligible_stationary"] = stats.get("eligible_stationary", 0) + stationary
        if stationary and stationary_budget < 1:
            continue
        stationary_budget -= stationary
        chosen.append(int(c))
        if len(chosen) == cfg.egos_per_window:
            break
    return chosen


def _near_tracks(w: Window, sdc: int, cfg: SceneConfig) -> np.ndarray:
    """Window actor indices to keep: SDC first, then by distance at the current step."""
    diff = w.xy - w.xy[sdc][None]
    dist = np.linalg.norm(diff, axis=-1)
    dist = np.where(w.valid & w.valid[sdc][None], dist, np.inf)
    now = dist[:, CURRENT]
    keep = (now <= cfg.track_radius) | (dist.min(axis=1) <= cfg.track_radius_any)
    keep[sdc] = False
    idx = np.nonzero(keep)[0]
    order = np.argsort(np.minimum(now[idx], dist[idx].min(axis=1) + 1e3), kind="stable")
    idx = idx[order][: cfg.max_tracks - 1]
    return np.concatenate([[sdc], idx]).astype(np.int64)


def build_scenario(log: SimLog, netmap: NetworkMap, w: Window, sdc: int, cfg: SceneConfig, *,
                   scenario_id: str, offset: np.ndarray) -> tuple[Scenario, dict]:
    """One scenario (world coordinates = network + ``offset``) and its manifest entry."""
    keep = _near_tracks(w, sdc, cfg)
    valid = w.valid[keep]
    actors = w.actors[keep]
    xy = w.xy[keep] + offset[:2]
    heading = w.heading[keep]
    speed = w.speed[keep]
    a = len(keep)
    size = np.broadcast_to(log.size[actors][:, None, :], (a, WINDOW, 3)).astype(np.float32)
    vel = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1).astype(np.float32)
    xyz = np.concatenate([xy, np.zeros((a, WINDOW, 1))], axis=-1)
    zero = ~valid
    xyz[zero] = 0.0
    tracks = Tracks(id=actors.astype(np.int64), object_type=log.object_type[actors].astype(np.int8), xyz=xyz,
                    size=np.where(zero[..., None], 0, size).astype(np.float32),
                    heading=np.where(zero, 0, heading).astype(np.float32),
                    velocity=np.where(zero[..., None], 0, vel).astype(np.float32), valid=valid)
    centre = w.xy[sdc, CURRENT]
    map_features = netmap.crop(centre, cfg.map_radius, offset)
    signals = _signals(log, netmap, w.t0, map_features.lanes.feature_id, offset)
    ttp = _tracks_to_predict(tracks)
    partner, interaction = _interaction(tracks)
    ooi = np.array([tracks.id[0], tracks.id[partner]], np.int64) if partner is not None else np.zeros(0, np.int64)
    scenario = Scenario(
        scenario_id=scenario_id, timestamps=np.round(np.arange(WINDOW) * DT, 6), current_time_index=CURRENT,
        tracks=tracks, map=map_features, signals=signals, sdc_index=0, tracks_to_predict=ttp,
        tracks_to_predict_difficulty=np.ones(len(ttp), np.int8), objects_of_interest=ooi,
    )
    tags = behaviour_tags(w, sdc, log, netmap, cfg)
    if interaction:
        tags.append(interaction)
    if "left_turn" in tags and interaction in ("yields", "is_yielded_to") and "protected" not in tags:
        tags.append("unprotected_left_with_yielding")
    tags = [t for t in tags if t != "protected"]
    entry = {"scenario_id": scenario_id, "tags": sorted(set(tags)), "interactive": partner is not None,
             "stationary": path_length(w.xy[sdc]) < cfg.stationary_path_m, "num_tracks": a,
             "sdc_vtype": str(log.vtype[w.actors[sdc]]), "t0_s": round(w.t0 * DT, 1)}
    return scenario, entry


def _signals(log: SimLog, netmap: NetworkMap, t0: int, lane_ids: np.ndarray, offset) -> SignalStates:
    sel = np.nonzero(np.isin(netmap.link_feature, lane_ids))[0]
    if len(sel) == 0 or log.tls_state.shape[1] == 0:
        return SignalStates.empty()
    cols = log.tls_offset[netmap.link_tls[sel]] + netmap.link_index[sel]
    chars = log.tls_state[t0 : t0 + WINDOW][:, cols]  # (T, K)
    # one record per (step, controlled lane); several links into one lane keep the first
    feats, first = np.unique(netmap.link_feature[sel], return_index=True)
    chars = chars[:, first]
    t, k = np.meshgrid(np.arange(WINDOW, dtype=np.int32), np.arange(len(feats)), indexing="ij")
    stop = netmap.link_stop[sel][first] + offset
    return SignalStates(step=t.reshape(-1), lane_id=feats[k.reshape(-1)].astype(np.int64),
                        state=SIGNAL_TABLE[chars.reshape(-1)], stop_point=stop[k.reshape(-1)])


def _tracks_to_predict(tracks: Tracks, max_n: int = 4, radius: float = 30.0) -> np.ndarray:
    ok = tracks.valid[:, CURRENT:].all(axis=1)
    ok[0] = False
    d = np.linalg.norm(tracks.xyz[:, CURRENT, :2] - tracks.xyz[0, CURRENT, :2], axis=1)
    idx = np.nonzero(ok & (d <= radius))[0]
    return idx[np.argsort(d[idx], kind="stable")][:max_n].astype(np.int64)


def _interaction(tracks: Tracks) -> tuple[int | None, str | None]:
    """The agent the SDC interacts with most, and how.

    * ``close_encounter``: centres within 3 m (vehicles: gap between boxes
      under 1 m) at the same step while not following in line;
    * ``yields`` / ``is_yielded_to``: the two paths cross (within 2 m) with a
      time gap of 0.5-4 s at the crossing point and headings > 30 deg apart;
      who passes first decides which.
    """
    xy = tracks.xyz[..., :2]
    v = tracks.valid
    sdc = xy[0, ::2]
    best, how, score = None, None, np.inf
    for i in range(1, tracks.num_agents):
        ok = v[i, ::2] & v[0, ::2]
        if not ok.any():
            continue
        d_same = np.linalg.norm(xy[i, ::2] - sdc, axis=1)
        dh = np.abs(wrap_angle(tracks.heading[i, ::2] - tracks.heading[0, ::2]))
        gap = d_same - 0.5 * (tracks.size[0, 0, 1] + tracks.size[i, ::2, 1])
        side = ok & (dh > np.radians(20)) & (gap < 1.0)
        if side.any() and gap[side].min() < score:
            best, how, score = i, "close_encounter", gap[side].min()
        pts_i = np.where(v[i, ::2, None], xy[i, ::2], np.nan)
        dd = np.linalg.norm(sdc[:, None] - pts_i[None], axis=-1)  # (T/2 sdc, T/2 agent)
        if not np.isfinite(dd).any():
            continue
        ts, ta = np.unravel_index(np.nanargmin(dd), dd.shape)
        if dd[ts, ta] > 2.0 or not (5 <= abs(int(ts) - int(ta)) * 2 <= 40):
            continue
        if abs(wrap_angle(tracks.heading[0, ts * 2] - tracks.heading[i, ta * 2])) < np.radians(30):
            continue
        metric = dd[ts, ta] + 1.0
        if metric < score:
            best, score = i, metric
            how = "yields" if ts > ta else "is_yielded_to"
    return best, how


def behaviour_tags(w: Window, sdc: int, log: SimLog, netmap: NetworkMap, cfg: SceneConfig) -> list[str]:
    """What the SDC does in the window (see docs/generator.md for the rules)."""
    v = w.speed[sdc]
    h = np.unwrap(w.heading[sdc].astype(np.float64))
    tags = []
    turn = h[-1] - h[0]
    if path_length(w.xy[sdc]) < cfg.stationary_path_m:
        tags.append("stationary")
    elif turn > np.radians(150) or turn < -np.radians(150):
        tags.append("u_turn")
    elif turn > np.radians(45):
        tags.append("left_turn")
    elif turn < -np.radians(45):
        tags.append("right_turn")
    stopped = v < 0.3
    moving = v > 3.0
    if stopped.any() and moving.any() and not stopped.all():
        first_stop, first_move = np.argmax(stopped), np.argmax(moving)
        last_move = len(v) - 1 - np.argmax(moving[::-1])
        if first_move < first_stop < last_move:
            tags.append("stop_and_go")
        elif first_stop < first_move:
            tags.append("start_from_stop")
        else:
            tags.append("stopping")
    if v.min() > 5 and v.max() - v.min() < 3 and abs(turn) < np.radians(20):
        tags.append("cruise")
    lanes = w.lane[sdc]
    names = netmap.lane_names
    normal = [(int(l), str(names[l]).rsplit("_", 1)[0]) for l in lanes if l >= 0 and not netmap.interpolating[l]]
    for (la, ea), (lb, eb) in zip(normal[:-1], normal[1:]):
        if ea == eb and la != lb:
            tags.append("lane_change")
            break
    # car following: another vehicle ahead in the same lane within 40 m at most sampled steps
    follow = 0
    samples = range(0, WINDOW, 10)
    for t in samples:
        same = (w.lane[:, t] == lanes[t]) & (lanes[t] >= 0) & w.valid[:, t]
        same[sdc] = False
        if not same.any():
            continue
        rel = w.xy[same, t] - w.xy[sdc, t]
        fwd = rel @ np.array([np.cos(w.heading[sdc, t]), np.sin(w.heading[sdc, t])])
        if ((fwd > 0) & (fwd < 40)).any():
            follow += 1
    if follow >= 0.6 * len(samples) and "stationary" not in tags:
        tags.append("car_following")
    if stopped.any():
        stop_xy = w.xy[sdc][stopped]
        if len(netmap.link_stop):
            d = np.linalg.norm(netmap.link_stop[None, :, :2] - stop_xy[:, None], axis=-1)
            near = d.min(axis=0) < 12
            if near.any():
                st = log.tls_state[w.t0 : w.t0 + WINDOW][:, log.tls_offset[netmap.link_tls[near]]
                                                         + netmap.link_index[near]]
                if np.isin(st[stopped], np.frombuffer(b"rR", np.uint8)).any():
                    tags.append("stop_at_light")
        stops = netmap.kind == MapKind.STOP_SIGN
        if stops.any():
            sp = netmap.points[netmap.offsets[:-1][stops], :2]
            if (np.linalg.norm(sp[None] - stop_xy[:, None], axis=-1) < 12).any():
                tags.append("stop_sign")
    # a left turn through a link that was protected green ('G') the whole time is not unprotected
    if "left_turn" in tags and len(netmap.link_feature):
        on_link = np.isin(netmap.link_feature, lanes[lanes >= 0])
        if on_link.any():
            st = log.tls_state[w.t0 : w.t0 + WINDOW][:, log.tls_offset[netmap.link_tls[on_link]]
                                                     + netmap.link_index[on_link]]
            if (st == ord("G")).all():
                tags.append("protected")
    return tags


