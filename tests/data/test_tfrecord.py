import struct

import pytest

from flowplan.data.womd.tfrecord import TFRecordWriter, frame, iter_records, masked_crc32c
from flowplan.core.errors import RecordError


def test_masked_crc_known_value():
    # CRC32C("123456789") = 0xE3069283 (RFC 3720 check value); masked by the TFRecord rule
    crc = 0xE3069283
    assert masked_crc32c(b"123456789") == (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def test_round_trip_and_lazy_iteration(tmp_path):
    path = tmp_path / "x.tfrecord"
    payloads = [b"", b"a", bytes(range(256)) * 10]
    with TFRecordWriter(path) as w:
        for p in payloads:
            w.write(p)
    assert [d for _, d in iter_records(path)] == payloads
    assert [i for i, _ in iter_records(path, start=1)] == [1, 2]


def test_writer_is_atomic(tmp_path):
    path = tmp_path / "x.tfrecord"
    path.write_bytes(frame(b"old"))
    with pytest.raises(RuntimeError):
        with TFRecordWriter(path) as w:
            w.write(b"new")
            raise RuntimeError("killed")
    assert [d for _, d in iter_records(path)] == [b"old"]
    assert list(tmp_path.iterdir()) == [path]  # no temp file left behind


def _err(path) -> RecordError:
    with pytest.raises(RecordError) as e:
        list(iter_records(path))
    return e.value


def test_empty_file(tmp_path):
    p = tmp_path / "empty.tfrecord"
    p.write_bytes(b"")
    e = _err(p)
    assert e.kind == "empty_file" and e.index == 0 and str(p) in str(e)


def test_random_bytes_are_not_a_tfrecord(tmp_path):
    p = tmp_path / "r.tfrecord"
    p.write_bytes(bytes(range(7, 250)) * 3)
    e = _err(p)
    assert e.kind == "length_crc" and "not a TFRecord" in str(e) and e.fatal_for_file


def test_truncated_record_names_the_record(tmp_path):
    p = tmp_path / "t.tfrecord"
    data = frame(b"first") + frame(b"second record payload")
    p.write_bytes(data[:-10])
    got = []
    with pytest.raises(RecordError) as e:
        for i, d in iter_records(p):
            got.append(d)
    assert got == [b"first"]
    assert e.value.kind == "truncated" and e.value.index == 1 and "record 1" in str(e.value)


def test_truncated_header(tmp_path):
    p = tmp_path / "t.tfrecord"
    p.write_bytes(frame(b"x") + b"\x01\x02\x03")
    e = _err(p)
    assert e.kind == "truncated" and e.index == 1


def test_absurd_length_with_valid_crc_never_allocates(tmp_path):
    p = tmp_path / "a.tfrecord"
    length = struct.pack("<Q", 1 << 60)
    p.write_bytes(length + struct.pack("<I", masked_crc32c(length)) + b"tiny")
    e = _err(p)
    assert e.kind == "truncated" and "exceeds" in str(e)


def test_data_crc_mismatch_is_never_returned(tmp_path):
    p = tmp_path / "c.tfrecord"
    good, bad = frame(b"good"), bytearray(frame(b"flipped"))
    bad[14] ^= 0xFF
    p.write_bytes(good + bytes(bad) + good)
    it = iter_records(p)
    assert next(it) == (0, b"good")
    with pytest.raises(RecordError) as e:
        next(it)
    assert e.value.kind == "data_crc" and e.value.index == 1 and not e.value.fatal_for_file
    assert list(iter_records(p, start=2)) == [(2, b"good")]
