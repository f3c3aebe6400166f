import numpy as np
import pytest

from flowplan.data.sumo.convert import (
    front_to_centre,
    offset_polyline,
    resample_polyline,
    signal_states,
    sumo_angle_to_heading,
)
from flowplan.core.geometry import wrap_angle
from flowplan.data.types import SignalState


@pytest.mark.parametrize("angle, heading", [(0, np.pi / 2), (90, 0.0), (180, -np.pi / 2), (270, -np.pi),
                                            (45, np.pi / 4), (359, np.pi / 2 + np.radians(1))])
def test_sumo_angle_to_womd_heading(angle, heading):
    got = sumo_angle_to_heading(angle)
    assert -np.pi <= got < np.pi
    assert abs(wrap_angle(got - heading)) < 1e-12


def test_front_bumper_to_centre():
    x, y = front_to_centre(10.0, 5.0, 0.0, 4.0)
    assert (x, y) == (8.0, 5.0)
    x, y = front_to_centre(0.0, 0.0, np.pi / 2, 5.0)  # heading north: centre is south of the bumper
    assert abs(x) < 1e-12 and abs(y + 2.5) < 1e-12


def test_signal_mapping():
    got = signal_states("GgyYurRsoO").tolist()
    S = SignalState
    assert got == [S.GO, S.GO, S.CAUTION, S.CAUTION, S.CAUTION, S.STOP, S.STOP, S.FLASHING_STOP,
                   S.FLASHING_CAUTION, S.UNKNOWN]


def test_resample_keeps_vertices_and_spacing():
    p = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 3.5]])
    r = resample_polyline(p, 1.0)
    steps = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert steps.max() <= 1.0 + 1e-9
    assert any(np.allclose(q, [10.0, 0.0]) for q in r)
    assert np.allclose(r[0], p[0]) and np.allclose(r[-1], p[-1])
    assert len(r) == 11 + 4


def test_offset_polyline_left_is_positive():
    p = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    assert np.allclose(offset_polyline(p, 1.5)[:, 1], 1.5)
    assert np.allclose(offset_polyline(p, -2.0)[:, 1], -2.0)
