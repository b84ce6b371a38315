"""MCAP recording library: files open in the mcap library's own reader, messages validate
against their channel's JSON Schema, footer-less files recover, rotation leaves no gap,
replies compare within tolerance."""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from sensorimotor.recording import (
    AmbiguousRecordingError,
    McapScan,
    MessageSchema,
    NotARecordingError,
    RecordingNotFoundError,
    RecordingWriter,
    Rotation,
    TopicSchemas,
    TruncatedRecordingError,
    WriterClosedError,
    WriterOptions,
    open_recording,
    recover,
    resolve_parts,
    time_msg,
)
from sensorimotor.recording.compare import Tolerance, compare
from sensorimotor.recording.errors import InvalidRecordingOptionError
from sensorimotor.recording.info import format_info, summarize
from sensorimotor.recording.reader import lost_in_recovery
from sensorimotor.recording.writer import rotated_parts

T0 = 1_700_000_000_000_000_000

POINT = MessageSchema("test.Point", {
    "type": "object", "title": "test.Point",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                   "stamp": {"type": "object",
                             "properties": {"sec": {"type": "integer"},
                                            "nsec": {"type": "integer"}},
                             "required": ["sec", "nsec"]}},
    "required": ["x", "y", "stamp"], "additionalProperties": False,
})
SCHEMAS = TopicSchemas([("ns/points/**", POINT)])


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def mcap_messages(path: Path) -> list[tuple]:
    """(schema, channel, message) triples as the mcap library itself reads them."""
    with open(path, "rb") as stream:
        return list(make_reader(stream).iter_messages(log_time_order=False))


def write_points(writer: RecordingWriter, n: int, topic: str = "ns/points/a",
                 start: int = 0) -> None:
    for i in range(start, start + n):
        writer.write_json(topic, {"x": i * 0.5, "y": -i, "stamp": time_msg(T0 + i)},
                          log_time=T0 + i * 1000, publish_time=T0 + i * 1000 - 7)


def test_file_reads_back_with_mcap_reader_and_validates(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    with RecordingWriter(path, schemas=SCHEMAS,
                         metadata={"sensorimotor": {"version": "1", "config": {"k": 2}}}) as w:
        write_points(w, 50)
        w.write_json("ns/other", {"anything": [1, 2]}, log_time=T0 + 10**6)
        w.write("ns/blob", b"\x00\xffbinary", log_time=T0 + 2 * 10**6, encoding="image/png")
    triples = mcap_messages(path)
    assert len(triples) == 52
    for schema, channel, message in triples:
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    by_topic = {c.topic: s.name for s, c, _ in triples}
    assert by_topic == {"ns/points/a": "test.Point", "ns/other": "sensorimotor.AnyObject",
                        "ns/blob": "sensorimotor.RawPayload"}
    first = triples[0][2]
    assert (first.log_time, first.publish_time, first.sequence) == (T0, T0 - 7, 0)
    blob = json.loads(triples[-1][2].data)
    assert base64.b64decode(blob["data"]) == b"\x00\xffbinary"
    assert blob["encoding"] == "image/png"
    with open(path, "rb") as stream:
        meta = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert meta == {"sensorimotor": {"version": "1", "config": '{"k": 2}'}}


def test_flush_interval_bounds_what_a_kill_loses(tmp_path: Path) -> None:
    """The file on disk, never finished, holds everything written before the last flush."""
    clock = FakeClock()
    path = tmp_path / "killed.mcap"
    writer = RecordingWriter(path, schemas=SCHEMAS, clock=clock,
                             options=WriterOptions(flush_interval=1.0))
    write_points(writer, 30)
    assert list(McapScan(path)) == []  # nothing flushed yet: the chunk is in memory
    clock.now = 1.0
    assert writer.poll()
    write_points(writer, 5, start=30)  # newer than the flush: may be lost
    snapshot = tmp_path / "snapshot.mcap"
    snapshot.write_bytes(path.read_bytes())  # what a SIGKILL would leave
    scan = McapScan(snapshot)
    got = [m.decoded()["x"] for m in scan]
    assert got == [i * 0.5 for i in range(30)]
    assert not scan.complete and scan.problem
    with pytest.raises(TruncatedRecordingError, match="recover"):
        open_recording(snapshot, require_complete=True)
    report = recover(snapshot, tmp_path / "fixed.mcap")
    assert (report.messages, report.was_complete) == (30, False)
    assert len(mcap_messages(tmp_path / "fixed.mcap")) == 30
    writer.close()
    assert len(open_recording(path).messages) == 35
    with pytest.raises(WriterClosedError):
        writer.write_json("ns/x", {}, log_time=T0)


@settings(max_examples=40, deadline=None)
@given(cut=st.floats(0.0, 1.0))
def test_any_truncation_recovers_every_complete_chunk(tmp_path_factory, cut) -> None:
    path = tmp_path_factory.mktemp("cut") / "full.mcap"
    with RecordingWriter(path, schemas=SCHEMAS,
                         options=WriterOptions(chunk_size=2048)) as writer:
        write_points(writer, 200)
    data = path.read_bytes()
    size = max(8, int(len(data) * cut))
    cut_path = path.with_name("cut.mcap")
    cut_path.write_bytes(data[:size])
    xs = [m.decoded()["x"] for m in McapScan(cut_path)]
    assert xs == [i * 0.5 for i in range(len(xs))]
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) > 5
    times = [m.log_time for _, _, m in mcap_messages(path)]
    expected = sum(sum(c.message_start_time <= t <= c.message_end_time for t in times)
                   for c in chunks if c.chunk_start_offset + c.chunk_length <= size)
    assert len(xs) == expected


def chunked_points(path: Path, n: int = 200) -> list:
    """Write ``n`` points in chunks of ~2 KB; the file's chunk indexes."""
    with RecordingWriter(path, schemas=SCHEMAS,
                         options=WriterOptions(chunk_size=2048)) as writer:
        write_points(writer, n)
    with open(path, "rb") as stream:
        return list(make_reader(stream).get_summary().chunk_indexes)


@pytest.mark.parametrize("where", ["crc", "compressed"])
def test_a_corrupt_chunk_is_skipped_and_reported_and_the_rest_kept(tmp_path, where) -> None:
    """A flipped byte in one chunk (its CRC field, or its zstd data) loses that chunk only."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    bad = chunks[2]
    data = bytearray(path.read_bytes())
    # a chunk record: opcode, length, start, end, uncompressed size, CRC, compression...
    offset = bad.chunk_start_offset + 9 + 8 + 8 + 8 + (0 if where == "crc" else 4 + 4 + 4 + 40)
    data[offset] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    scan = McapScan(damaged)
    xs = [m.decoded()["x"] for m in scan]
    assert scan.complete and scan.corrupt_chunks == 1 and scan.chunks == len(chunks) - 1
    lost = sum(1 for _, _, m in mcap_messages(path)
               if bad.message_start_time <= m.log_time <= bad.message_end_time)
    assert len(xs) == 200 - lost and xs[-1] == 199 * 0.5  # the chunks after it are read
    recording = open_recording(damaged)
    assert recording.damaged and "1 corrupt chunk" in recording.damaged[damaged]
    info = summarize(damaged)
    assert info.complete and "damaged:   YES" in format_info(info)
    report = recover(damaged, tmp_path / "saved.mcap")
    assert report.corrupt_chunks == 1 and report.messages == len(xs)
    assert len(mcap_messages(tmp_path / "saved.mcap")) == len(xs)
    # the recovered file is whole, but says what it lost (replay warns with it)
    saved = open_recording(tmp_path / "saved.mcap")
    assert not saved.damaged
    assert lost_in_recovery(saved.metadata) == \
        "recovered from damaged.mcap: 1 corrupt chunk(s) skipped"
    assert lost_in_recovery(recording.metadata) is None


def test_recover_never_writes_over_its_source_nor_leaves_a_part_behind(tmp_path) -> None:
    path = tmp_path / "cut.mcap"
    chunked_points(path)
    path.write_bytes(path.read_bytes()[:-300])  # no footer
    before = path.read_bytes()
    for output in (path, tmp_path / "." / "cut.mcap"):
        with pytest.raises(InvalidRecordingOptionError, match="the recording itself"):
            recover(path, output)
        assert path.read_bytes() == before
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(NotARecordingError):
        recover(junk)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "junk.mcap"]


def test_rotation_by_size_leaves_no_gap(tmp_path: Path) -> None:
    path = tmp_path / "rot.mcap"
    options = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(path, schemas=SCHEMAS, options=options,
                         metadata={"sensorimotor": {"version": "1"}}) as writer:
        write_points(writer, 400)
        write_points(writer, 100, topic="ns/points/b", start=400)
    parts = resolve_parts(path)
    assert parts == writer.paths and len(parts) > 3
    seen = []
    for part in parts:
        assert part.stat().st_size <= 4096 + 1024  # one chunk of slack at most
        triples = mcap_messages(part)  # each part is a complete file on its own
        assert triples
        seen += [(c.topic, m.sequence, m.log_time) for _, c, m in triples]
        with open(part, "rb") as stream:
            assert [m.name for m in make_reader(stream).iter_metadata()] == ["sensorimotor"]
    assert [s for t, s, _ in seen if t == "ns/points/a"] == list(range(400))
    assert [s for t, s, _ in seen if t == "ns/points/b"] == list(range(100))
    times = [t for _, _, t in seen]
    assert times == sorted(times)
    assert len(open_recording(path).messages) == 500


def test_rotation_by_duration(tmp_path: Path) -> None:
    path = tmp_path / "dur.mcap"
    with RecordingWriter(path, options=WriterOptions(rotation=Rotation(max_duration=1.0))) as w:
        for i in range(35):  # one message every 0.1 s of log time
            w.write_json("ns/t", {"i": i}, log_time=T0 + i * 100_000_000)
    parts = resolve_parts(path)
    counts = [len(mcap_messages(p)) for p in parts]
    assert counts == [10, 10, 10, 5]
    assert [m.decoded()["i"] for m in open_recording(path).messages] == list(range(35))


def test_info_counts_and_time_range(tmp_path: Path) -> None:
    path = tmp_path / "i.mcap"
    with RecordingWriter(path, schemas=SCHEMAS, metadata={"models": {"puma-ik": "sha256:ab"}}) as w:
        write_points(w, 11)
        w.write_json("ns/other", {"a": 1}, log_time=T0 + 5000)
    info = summarize(path)
    assert info.messages == 12 and info.complete
    assert (info.start_time, info.end_time) == (T0, T0 + 10_000)
    assert [(c.topic, c.messages, c.schema_name) for c in info.channels] == [
        ("ns/other", 1, "sensorimotor.AnyObject"), ("ns/points/a", 11, "test.Point")]
    assert info.metadata == {"models": {"puma-ik": "sha256:ab"}}
    text = format_info(info)
    assert "ns/points/a" in text and "test.Point [jsonschema]" in text
    assert json.loads(json.dumps(info.as_dict()))["messages"] == 12
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-40])
    assert summarize(cut).messages == 12 and not summarize(cut).complete


def test_bad_inputs_raise_errors_that_say_what_to_fix(tmp_path: Path) -> None:
    with pytest.raises(RecordingNotFoundError):
        open_recording(tmp_path / "none.mcap")
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(NotARecordingError):
        open_recording(tmp_path / "x.mcap")
    with pytest.raises(InvalidRecordingOptionError):
        Rotation()
    with pytest.raises(InvalidRecordingOptionError):
        WriterOptions(flush_interval=0)


# -- compare ------------------------------------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6)
    | st.floats(allow_nan=False, allow_infinity=False, width=64) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner,
                                                                 max_size=4),
    max_leaves=20)


@given(json_values)
def test_compare_value_with_itself_is_clean(value) -> None:
    assert compare(value, value) == []
    assert compare(value, json.loads(json.dumps(value))) == []


@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=8), st.integers(0, 7),
       st.floats(-1.0, 1.0))
def test_compare_numbers_within_and_beyond_tolerance(xs, index, direction) -> None:
    i = index % len(xs)
    tol = Tolerance(rtol=1e-6, atol=1e-9)
    inside = list(xs)
    inside[i] = xs[i] + direction * 0.5 * (tol.atol + tol.rtol * abs(xs[i]))
    assert compare({"x": xs}, {"x": inside}, tol) == []
    outside = list(xs)
    outside[i] = xs[i] + (1 if direction >= 0 else -1) * 3 * (tol.atol + tol.rtol * abs(xs[i]))
    diffs = compare({"x": xs}, {"x": outside}, tol)
    assert [d.path for d in diffs] == [f"$.x[{i}]"]


def test_compare_rules() -> None:
    recorded = {"reply": {"x": [1, 2.0], "converged": True, "name": "a"},
                "request_time": {"sec": 1, "nsec": 2}}
    same = {"reply": {"x": [1.0, 2], "converged": True, "name": "a"},
            "request_time": {"sec": 9, "nsec": 9}}
    assert compare(recorded, same) == []
    diffs = compare(recorded, {"reply": {"x": [1, 2], "converged": 1, "extra": 0},
                               "request_time": 0})
    reasons = {d.path: d.reason for d in diffs}
    assert reasons["$.reply.converged"] == "type boolean became number"
    assert reasons["$.reply.name"] == "missing in replay"
    assert reasons["$.reply.extra"] == "not in recording"
    assert "$.request_time" not in reasons  # varying field: presence only
    assert compare([1, 2], [1])[0].reason == "array length 2 became 1"
    assert compare(math.nan, math.nan) == [] and compare(math.inf, 1e308) != []
    assert compare({"a": 1.0}, {"a": 1.5}, Tolerance(atol=1.0)) == []
    assert "$.a" in str(compare({"a": "x"}, {"a": "y"})[0])
    assert compare({"t_ms": 1}, {"t_ms": 2}, Tolerance(ignore=("*_ms",))) == []
    # integers are counts and statuses: equal or not, whatever the tolerance
    assert [d.reason for d in compare({"status": 200}, {"status": 201},
                                      Tolerance(atol=5, rtol=0.1))] == ["integers differ"]
    assert compare({"n": 2}, {"n": 2.0}) == []  # a number that is whole either way


def test_a_long_string_difference_shows_where_the_strings_differ() -> None:
    served = "no model named 'nope'; served models: " + ", ".join(f"model-{i}" for i in range(9))
    more = served.replace("model-7,", "model-7, extra,")
    text = str(compare({"message": served}, {"message": more})[0])
    assert "extra" in text and text.count("model-7") == 2


def test_a_rotated_recording_does_not_start_beside_an_earlier_ones_parts(tmp_path) -> None:
    """Its parts are found by name, so old ones would be read as part of the new one."""
    options = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(tmp_path / "rot.mcap", schemas=SCHEMAS, options=options) as writer:
        write_points(writer, 200)
    parts = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(InvalidRecordingOptionError, match="already holds parts"):
        RecordingWriter(tmp_path / "rot.mcap", schemas=SCHEMAS, options=options)
    assert sorted(p.name for p in tmp_path.iterdir()) == parts  # nothing touched
    RecordingWriter(tmp_path / "other.mcap", schemas=SCHEMAS, options=options).close()


def test_an_existing_file_is_refused_unless_overwriting_is_asked(tmp_path):
    """The writer opened its file "wb": a second recording under a name wiped the first."""
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, schemas=SCHEMAS) as writer:
        writer.write_json("ns/a", {"v": 1}, log_time=1)
    before = path.read_bytes()
    with pytest.raises(InvalidRecordingOptionError, match="exists"):
        RecordingWriter(path, schemas=SCHEMAS)
    assert path.read_bytes() == before
    RecordingWriter(path, schemas=SCHEMAS, options=WriterOptions(overwrite=True)).close()
    assert path.read_bytes() != before


def test_a_plain_and_a_rotated_recording_of_one_name_never_hide_each_other(tmp_path):
    """Readers take the file of the name before any parts: a plain file beside parts hid
    them, and parts written beside a plain file could not be found by name."""
    rotating = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(tmp_path / "rot.mcap", schemas=SCHEMAS, options=rotating) as writer:
        write_points(writer, 50)
    with pytest.raises(InvalidRecordingOptionError, match="would hide them"):
        RecordingWriter(tmp_path / "rot.mcap", schemas=SCHEMAS,
                        options=WriterOptions(overwrite=True))
    with RecordingWriter(tmp_path / "plain.mcap", schemas=SCHEMAS) as writer:
        write_points(writer, 5)
    with pytest.raises(InvalidRecordingOptionError, match="could not be found by name"):
        RecordingWriter(tmp_path / "plain.mcap", schemas=SCHEMAS, options=rotating)
    assert not list(tmp_path.glob("plain_*.mcap"))
    # made by hand (or by an older version): a reader refuses to guess
    (tmp_path / "rot.mcap").write_bytes((tmp_path / "plain.mcap").read_bytes())
    with pytest.raises(AmbiguousRecordingError, match="pass one part's name"):
        open_recording(tmp_path / "rot.mcap")
    assert open_recording(tmp_path / "rot_0000.mcap").messages


def test_parts_beyond_9999_are_found_in_order(tmp_path):
    for index in (9998, 9999, 10000, 10001):
        with RecordingWriter(tmp_path / f"m_{index:04d}.mcap", schemas=SCHEMAS) as writer:
            writer.write_json("ns/a", {"v": index}, log_time=index)
    (tmp_path / "m_x123.mcap").write_bytes(b"")  # not a part
    assert [p.name for p in rotated_parts(tmp_path / "m.mcap")] == [
        "m_9998.mcap", "m_9999.mcap", "m_10000.mcap", "m_10001.mcap"]
    values = [json.loads(m.data)["v"] for m in open_recording(tmp_path / "m.mcap").messages]
    assert values == [9998, 9999, 10000, 10001]


def test_rotated_parts_come_out_near_the_size_asked(tmp_path):
    """The size check counted the open chunk uncompressed: asked for 0.3 MB, parts were
    25-54 kB. It now counts it at the compression seen so far (the first part, which has
    seen none, comes out small)."""
    rng = np.random.default_rng(0)
    max_bytes = 20_000
    options = WriterOptions(rotation=Rotation(max_bytes=max_bytes))
    with RecordingWriter(tmp_path / "r.mcap", schemas=SCHEMAS, options=options) as writer:
        for i in range(6000):
            writer.write_json("ns/state", {"joints": rng.random(6).round(6).tolist(), "seq": i},
                              log_time=i + 1)
            if i % 100 == 0:
                writer.flush()  # as the recorder's flush interval does
    sizes = [p.stat().st_size for p in writer.paths]
    assert len(sizes) > 5 and max(sizes) <= 1.02 * max_bytes, sizes
    assert min(sizes[2:-1]) >= 0.8 * max_bytes, sizes
