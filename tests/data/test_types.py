import dataclasses

import numpy as np
import pytest

from conftest import make_scenario
from flowplan.data.types import Ragged, SignalState
from flowplan.core.errors import ScenarioValidationError


def test_valid_scenario_passes(scenario):
    assert scenario.validate() is scenario
    assert scenario.is_interactive
    assert scenario.map.counts()["lane"] == 2


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: dataclasses.replace(s, current_time_index=91), "current_time_index"),
        (lambda s: dataclasses.replace(s, timestamps=s.timestamps[::-1].copy()), "strictly increasing"),
        (lambda s: dataclasses.replace(s, tracks=dataclasses.replace(s.tracks, heading=s.tracks.heading[:, :5])),
         "tracks.heading"),
        (lambda s: dataclasses.replace(s, tracks=dataclasses.replace(s.tracks, xyz=s.tracks.xyz.astype(np.float32))),
         "dtype"),
        (lambda s: dataclasses.replace(s, tracks_to_predict=np.array([50], np.int64)), "tracks_to_predict"),
    ],
)
def test_validation_names_the_problem(scenario, change, message):
    with pytest.raises(ScenarioValidationError, match=message):
        change(scenario).validate()


def test_ragged_round_trip():
    r = Ragged.from_lists([[1, 2], [], [3]])
    assert [r[i].tolist() for i in range(len(r))] == [[1, 2], [], [3]]


def test_signal_lane_matrix(scenario):
    m = scenario.signals.lane_matrix(np.array([2, 1], np.int64), scenario.num_steps)
    assert m.shape == (91, 2)
    assert (m[:, 0] == 0).all()
    assert m[0, 1] == SignalState.GO and m[50, 1] == SignalState.STOP
    assert scenario.signals.at_step(0) == {1: SignalState.GO}


def test_duplicate_track_ids_rejected():
    s = make_scenario()
    ids = s.tracks.id.copy()
    ids[1] = ids[0]
    with pytest.raises(ScenarioValidationError, match="not unique"):
        dataclasses.replace(s, tracks=dataclasses.replace(s.tracks, id=ids)).validate()
