"""The reference WOMD decoder of the tests: exact but slow decoding through the full
``Scenario`` message, one Python attribute access per field, against which the package's bulk
decoder (:func:`flowplan.data.womd.decode.decode_scenario`) and its fallbacks are checked."""

from __future__ import annotations

import numpy as np

from flowplan.data.types import Scenario, Tracks
from flowplan.data.womd import schema
from flowplan.data.womd.decode import _decode_map, _decode_signals


def _points_reference(rows) -> np.ndarray:
    msgs = [schema.MapPoint.FromString(r) for r in rows]
    return np.array([(p.x, p.y, p.z) for p in msgs], np.float64).reshape(-1, 3)


def decode_scenario_reference(data: bytes) -> Scenario:
    """The scenario of ``data`` (a serialised Scenario), field by field."""
    s = schema.Scenario.FromString(data)
    t = len(s.timestamps_seconds)
    st = [[x for x in tr.states] for tr in s.tracks]

    def arr(fn, dtype, *shape):
        return np.array([[fn(x) for x in row] for row in st], dtype).reshape(len(st), t, *shape)

    tracks = Tracks(
        id=np.array([tr.id for tr in s.tracks], np.int64),
        object_type=np.array([tr.object_type for tr in s.tracks], np.int8),
        xyz=arr(lambda x: (x.center_x, x.center_y, x.center_z), np.float64, 3),
        size=arr(lambda x: (x.length, x.width, x.height), np.float32, 3),
        heading=arr(lambda x: x.heading, np.float32),
        velocity=arr(lambda x: (x.velocity_x, x.velocity_y), np.float32, 2),
        valid=arr(lambda x: x.valid, np.bool_),
    )
    view = schema.ScenarioView.FromString(data)
    map_features, _ = _decode_map(view, points=_points_reference)
    return Scenario(
        scenario_id=s.scenario_id,
        timestamps=np.array(s.timestamps_seconds, np.float64),
        current_time_index=s.current_time_index,
        tracks=tracks,
        map=map_features,
        signals=_decode_signals(view, points=_points_reference),
        sdc_index=s.sdc_track_index,
        tracks_to_predict=np.array([r.track_index for r in s.tracks_to_predict], np.int64),
        tracks_to_predict_difficulty=np.array([r.difficulty for r in s.tracks_to_predict], np.int8),
        objects_of_interest=np.array(s.objects_of_interest, np.int64),
    )
