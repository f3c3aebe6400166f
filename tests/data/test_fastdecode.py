import numpy as np

from flowplan.data.womd import schema
from flowplan.data.womd.decode import POINT_FIELDS, STATE_FIELDS, _slow_point, _slow_state
from flowplan.data.womd.fastdecode import decode_messages, decode_spans, encode_fixed


def test_mixed_layouts_match_protobuf():
    """Rows with missing fields, other field orders and multi-byte varints decode exactly."""
    rng = np.random.default_rng(0)
    rows, want = [], []
    for i in range(300):
        m = schema.ObjectState()
        kind = i % 5
        if kind != 1:
            m.center_x, m.center_y = rng.normal(size=2) * 1e4
            m.heading = float(rng.normal())
            m.valid = True
        if kind != 2:
            m.center_z = float(rng.normal())
            m.length, m.width, m.height = rng.uniform(1, 5, 3)
            m.velocity_x, m.velocity_y = rng.normal(size=2)
        data = m.SerializeToString()
        if kind == 3:  # same message, last field written first: a different layout of the same length
            tail = schema.ObjectState(valid=m.valid).SerializeToString()
            rest = schema.ObjectState()
            rest.CopyFrom(m)
            rest.ClearField("valid")
            data = tail + rest.SerializeToString()
        rows.append(data)
        want.append({f.name: getattr(m, f.name) for f in STATE_FIELDS})
    got = decode_messages(rows, STATE_FIELDS, _slow_state)
    for f in STATE_FIELDS:
        expected = np.array([w[f.name] for w in want], got[f.name].dtype)
        np.testing.assert_array_equal(got[f.name], expected, err_msg=f.name)
    # the same rows as spans of one buffer, fields grouped into (N, k) blocks
    lengths = np.array([len(r) for r in rows])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    blocks = {"xyz": ("center_x", "center_y", "center_z"), "vel": ("velocity_x", "velocity_y"), "valid": ("valid",)}
    spans = decode_spans(np.frombuffer(b"".join(rows), np.uint8), starts, lengths, STATE_FIELDS, _slow_state, blocks)
    assert spans["xyz"].shape == (300, 3) and spans["valid"].shape == (300,)
    assert set(spans) == set(blocks)  # fields in no block (sizes, heading) are not returned
    np.testing.assert_array_equal(spans["xyz"], np.stack([got["center_x"], got["center_y"], got["center_z"]], 1))
    np.testing.assert_array_equal(spans["vel"], np.stack([got["velocity_x"], got["velocity_y"]], 1))
    np.testing.assert_array_equal(spans["valid"], got["valid"])


def test_encode_fixed_is_protobuf_bytes():
    pts = np.array([[1.5, -2.25, 3.0], [1e6, 2e6, -0.0]])
    rows = encode_fixed({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}, POINT_FIELDS, 8)
    for row, p in zip(rows, pts):
        assert row[0] == (8 << 3) | 2 and row[1] == len(row) - 2
        m = schema.MapPoint.FromString(row[2:].tobytes())
        assert (m.x, m.y, m.z) == tuple(p)
    got = decode_messages([r[2:].tobytes() for r in rows], POINT_FIELDS, _slow_point)
    np.testing.assert_array_equal(np.stack([got["x"], got["y"], got["z"]], 1), pts)


def test_empty_and_default_rows():
    got = decode_messages([b"", schema.ObjectState(valid=False).SerializeToString()], STATE_FIELDS, _slow_state)
    assert not got["valid"].any() and (got["center_x"] == 0).all()
