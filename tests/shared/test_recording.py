"""MCAP recording library: files open in the mcap library's own reader, messages validate
against their channel's JSON Schema, footer-less files recover, rotation leaves no gap,
replies compare within tolerance."""

from __future__ import annotations

import base64
import collections
import errno
import json
import math
import random
import re
import struct
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer

from sensorimotor.errors import InvalidInputError
from sensorimotor.recording import (
    AmbiguousRecordingError,
    CorruptMessageError,
    InvalidMessageError,
    InvalidMetadataError,
    McapScan,
    MessageSchema,
    NotARecordingError,
    RecordedMessage,
    RecordingError,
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
from sensorimotor.recording import writer as writer_module
from sensorimotor.recording.compare import Tolerance, compare
from sensorimotor.recording.errors import InvalidRecordingOptionError
from sensorimotor.recording.info import format_info, summarize
from sensorimotor.recording.reader import damaged as damaged_parts
from sensorimotor.recording.recovery import lost_in_recovery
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


def test_a_missing_source_is_a_recording_not_found_error(tmp_path) -> None:
    """Named as such by a scan and by recover (whose partial output is removed), not an
    OSError of whatever open() met."""
    for missing in (tmp_path / "none.mcap", tmp_path):  # no file; a folder
        with pytest.raises(RecordingNotFoundError, match="no recording at"):
            list(McapScan(missing))
    with pytest.raises(RecordingNotFoundError):
        recover(tmp_path / "none.mcap", tmp_path / "out.mcap")
    assert list(tmp_path.iterdir()) == []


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


def test_a_message_larger_than_a_part_fills_one_part_and_leaves_none_empty(tmp_path) -> None:
    """A part holds at least one message: one too large for any part is the whole of the
    next one, and the first part is not left empty for it."""
    rng = np.random.default_rng(1)
    path = tmp_path / "big.mcap"
    options = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(path, options=options) as writer:
        for i in range(3):
            blob = base64.b64encode(rng.bytes(8000)).decode()  # does not compress
            writer.write_json("ns/big", {"i": i, "blob": blob}, log_time=T0 + i)
    assert [[json.loads(m.data)["i"] for _, _, m in mcap_messages(p)]
            for p in writer.paths] == [[0], [1], [2]]


def test_the_default_flush_interval_is_one_second(tmp_path) -> None:
    """What the documentation promises a killed writer loses at most."""
    clock = FakeClock()
    writer = RecordingWriter(tmp_path / "d.mcap", clock=clock)
    assert writer.options.flush_interval == 1.0
    writer.write_json("ns/a", {"v": 1}, log_time=T0)
    assert writer.message_count == 1
    clock.now = 0.999
    assert not writer.poll()
    clock.now = 1.0
    assert writer.poll() and [m.decoded() for m in McapScan(tmp_path / "d.mcap")] == [{"v": 1}]
    writer.close()


@pytest.mark.parametrize("fsync", [True, False])
def test_fsync_goes_with_every_flush_when_asked_and_only_then(tmp_path, monkeypatch,
                                                             fsync) -> None:
    """``fsync=True`` is what survives a power loss: each flush hands the file to the disk."""
    synced: list[int] = []
    monkeypatch.setattr(writer_module.os, "fsync", synced.append)
    with RecordingWriter(tmp_path / "s.mcap", options=WriterOptions(fsync=fsync)) as writer:
        for i in range(3):
            writer.write_json("ns/a", {"i": i}, log_time=T0 + i)
            writer.flush()
    assert len(synced) == (3 if fsync else 0)
    assert all(isinstance(fd, int) for fd in synced)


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


def test_info_states_library_duration_rates_and_what_each_cut_part_lacks(tmp_path) -> None:
    path = tmp_path / "i.mcap"
    with RecordingWriter(path, schemas=SCHEMAS) as w:
        for i in range(11):  # 10 Hz for one second
            w.write_json("ns/points/a", {"x": i, "y": 0, "stamp": time_msg(T0)},
                         log_time=T0 + i * 100_000_000)
        w.write_json("ns/other", {"a": 1}, log_time=T0 + 5)
    info = summarize(path)
    assert info.library == writer_module.LIBRARY and info.duration == 1.0
    assert {c.topic: c.rate_hz() for c in info.channels} == {"ns/other": 0.0,
                                                             "ns/points/a": pytest.approx(10.0)}
    assert [c["rate_hz"] for c in info.as_dict()["channels"]] == [0.0, 10.0]
    assert info.problems == {} and "duration:  1.000s" in format_info(info)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-40])
    scan = McapScan(cut)
    list(scan)
    assert summarize(cut).problems == {str(cut): scan.problem} and scan.problem
    empty = tmp_path / "empty.mcap"
    RecordingWriter(empty).close()
    nothing = summarize(empty)
    assert (nothing.messages, nothing.start_time, nothing.end_time, nothing.duration) == (
        0, None, None, 0.0)
    assert nothing.library == writer_module.LIBRARY and nothing.channels == []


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


@pytest.mark.parametrize("options, refused", [
    (lambda: Rotation(max_bytes=1024), None), (lambda: Rotation(max_bytes=1023), "1024"),
    (lambda: Rotation(max_duration=1e-3), None), (lambda: Rotation(max_duration=0), "> 0"),
    (lambda: Rotation(max_duration=-1.0), "> 0"), (lambda: Rotation(max_duration=math.nan), "> 0"),
    (lambda: Rotation(max_bytes=4096, max_duration=0), "> 0"),
    (lambda: WriterOptions(flush_interval=60), None),
    (lambda: WriterOptions(flush_interval=60.5), "(0, 60]"),
    (lambda: WriterOptions(flush_interval=-1), "(0, 60]"),
    (lambda: WriterOptions(flush_interval=0), "(0, 60]"),
    (lambda: WriterOptions(chunk_size=1024), None),
    (lambda: WriterOptions(chunk_size=1023), "1024"),
], ids=["1024 bytes", "1023 bytes", "1 ms", "0 s", "-1 s", "NaN s", "size and 0 s",
        "flush 60 s", "flush 60.5 s", "flush -1 s", "flush 0 s", "chunk 1024", "chunk 1023"])
def test_writer_options_are_refused_outside_their_range_and_kept_at_its_ends(
        options, refused) -> None:
    if refused is None:
        options()
        return
    with pytest.raises(InvalidRecordingOptionError, match=re.escape(refused)):
        options()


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


def test_the_default_tolerance_is_the_documented_one() -> None:
    """rtol 1e-6 and atol 1e-9 (the CLI's --rtol/--atol defaults): a replay that passes or
    fails must not change with a quiet change of the defaults."""
    assert compare(1000.0, 1000.0 + 0.5e-3) == []  # half of rtol * |recorded|
    assert compare(1000.0, 1000.0 + 1.5e-3) != []  # one and a half of it
    assert compare(0.0, 0.5e-9) == [] and compare(0.0, -0.5e-9) == []  # within atol
    assert compare(0.0, 1.5e-9) != [] and compare(0.0, -1.5e-9) != []


def test_a_number_on_the_tolerance_boundary_matches() -> None:
    """``|actual - expected| <= atol + rtol * |expected|``, boundary included: a zero
    tolerance asks for equal numbers, and equal numbers match."""
    exact = Tolerance(rtol=0.0, atol=0.0)
    assert compare({"x": [0.1, -2.5, 1e300]}, {"x": [0.1, -2.5, 1e300]}, exact) == []
    assert [d.path for d in compare({"x": 0.1}, {"x": 0.1 + 2**-56}, exact)] == ["$.x"]
    assert compare(1.0, 1.5, Tolerance(rtol=0.0, atol=0.5)) == []
    assert compare(2.0, 3.0, Tolerance(rtol=0.5, atol=0.0)) == []
    assert compare(2.0, 3.0 + 2**-51, Tolerance(rtol=0.5, atol=0.0)) != []


def test_an_infinity_matches_only_the_same_infinity() -> None:
    assert compare({"x": math.inf}, {"x": math.inf}) == []
    assert compare([-math.inf], [-math.inf]) == []
    assert compare(math.inf, -math.inf) != [] and compare(-math.inf, -1e308) != []
    assert compare(math.inf, math.nan) != [] and compare(math.nan, 1.0) != []


def test_a_long_string_difference_shows_where_the_strings_differ() -> None:
    served = "no model named 'nope'; served models: " + ", ".join(f"model-{i}" for i in range(9))
    more = served.replace("model-7,", "model-7, extra,")
    text = str(compare({"message": served}, {"message": more})[0])
    assert "extra" in text and text.count("model-7") == 2


def test_a_string_difference_marks_where_its_strings_are_cut() -> None:
    """Cut strings end (or start) with "...", whole ones do not: the reader must be able to
    tell a cut from the end of the text."""
    head = str(compare("A" + "x" * 100, "B" + "x" * 100)[0])
    assert head.endswith('(recorded "A' + "x" * 49 + '...", replayed "B' + "x" * 49 + '...")')
    tail = str(compare("x" * 100 + "A", "x" * 100 + "B")[0])
    assert tail.endswith('(recorded "...' + "x" * 25 + 'A", replayed "...' + "x" * 25 + 'B")')
    assert str(compare("abc", "abd")[0]) == '$: value differs (recorded "abc", replayed "abd")'
    fits = str(compare("A" + "x" * 49, "B" + "x" * 49)[0])  # the 50-character window, whole
    assert fits.endswith('(recorded "A' + "x" * 49 + '", replayed "B' + "x" * 49 + '")')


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


# -- a bad write, a bad constructor: refused, and nothing broken ------------------------
BAD_WRITES = {
    "negative log_time": {"log_time": -1},
    "log_time 2**64": {"log_time": 2**64},
    "float log_time": {"log_time": float(T0)},  # time.time() * 1e9
    "bool log_time": {"log_time": True},
    "str log_time": {"log_time": "1"},
    "negative publish_time": {"publish_time": -1},
    "publish_time 2**64": {"publish_time": 2**64},
    "float publish_time": {"publish_time": 1.0},
    "surrogate topic": {"topic": "cam\udcff"},
    "bytes topic": {"topic": b"ns/points/a"},
    "str payload": {"payload": "{}"},
}


@pytest.mark.parametrize("bad", BAD_WRITES.values(), ids=BAD_WRITES.keys())
def test_a_bad_write_is_refused_and_the_recording_stays_whole(tmp_path, bad) -> None:
    """mcap packs a record half-way before it fails: a bad publish time garbled the next 10
    messages, a bad log time or topic made every close() fail and lost the open chunk."""
    path = tmp_path / "r.mcap"
    writer = RecordingWriter(path, schemas=SCHEMAS)
    write_points(writer, 5)  # in the open chunk: what a broken writer lost
    call = {"topic": "ns/points/a", "payload": b'{"x": 0, "y": 0, "stamp": {}}',
            "log_time": T0, **bad}
    with pytest.raises(InvalidMessageError) as refused:
        writer.write(call.pop("topic"), call.pop("payload"), **call)
    assert isinstance(refused.value, InvalidInputError)
    write_points(writer, 10, start=5)
    writer.close()
    recording = open_recording(path, require_complete=True)
    assert not recording.damaged and recording.topics() == ["ns/points/a"]
    assert [json.loads(m.data)["x"] for m in recording.messages] == [i * 0.5 for i in range(15)]
    assert [m.sequence for m in recording.messages] == list(range(15))  # no gap either
    assert len(mcap_messages(path)) == 15


def test_numpy_integer_time_stamps_are_time_stamps(tmp_path) -> None:
    path = tmp_path / "np.mcap"
    with RecordingWriter(path) as writer:
        writer.write("ns/a", b"{}", log_time=np.int64(T0), publish_time=np.uint64(T0 - 1))
        writer.write_json("ns/a", {}, log_time=np.uint64(2**64 - 1))
    assert [(m.log_time, m.publish_time) for m in open_recording(path).messages] == [
        (T0, T0 - 1), (2**64 - 1, 2**64 - 1)]


@pytest.mark.parametrize("stated", [-1, 2**64, 1.5e18, True, "soon"])
def test_a_stated_publish_time_that_is_no_time_stamp_falls_back_to_the_log_time(
        tmp_path, stated) -> None:
    """An exchange's reply_time {"sec": -1, ...} became a publish time mcap could not pack.
    The message is kept (the recorder must not drop it for what it says); its publish time
    is the log time, as for a message that states none."""
    path = tmp_path / "stated.mcap"
    with RecordingWriter(path, publish_time_of=lambda topic, doc: doc.get("t")) as writer:
        writer.write_json("ns/ex", {"t": stated}, log_time=T0)
        writer.write_json("ns/ex", {"t": T0 - 5}, log_time=T0 + 1)
        writer.write_json("ns/ex", {}, log_time=T0 + 2)
    got = [(m.publish_time, m.sequence, m.decoded()) for m in open_recording(path).messages]
    assert got == [(T0, 0, {"t": stated}), (T0 - 5, 1, {"t": T0 - 5}), (T0 + 2, 2, {})]


def circular() -> list:
    loop: list = []
    loop.append(loop)
    return loop


@pytest.mark.parametrize("metadata", [
    {"run": {"started": object()}}, {"run": {"loop": circular()}},
    {"run": {"note": "bad \udcff"}}, {"run": "not a mapping"}, {1: {"k": "v"}}],
    ids=["not JSON", "circular", "surrogate", "not a mapping", "name not a str"])
def test_metadata_that_cannot_be_written_is_refused_before_any_file_is_made(
        tmp_path, metadata) -> None:
    """A bare TypeError left an open handle and a footer-less file, so the corrected retry
    was refused ("exists")."""
    path = tmp_path / "m.mcap"
    with pytest.raises(InvalidMetadataError) as refused:
        RecordingWriter(path, metadata=metadata)
    assert isinstance(refused.value, InvalidInputError)
    assert not path.exists()
    with RecordingWriter(path, metadata={"run": {"started": "now"}}) as writer:  # the retry
        with pytest.raises(InvalidMetadataError):
            writer.add_metadata(*next(iter(metadata.items())))
        writer.write_json("ns/a", {"v": 1}, log_time=T0)
    recording = open_recording(path, require_complete=True)
    assert recording.metadata == {"run": {"started": "now"}} and len(recording.messages) == 1


def test_a_constructor_that_fails_closes_and_removes_its_file(tmp_path, monkeypatch) -> None:
    made: list = []

    class Spy(writer_module._File):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(writer_module, "_File", Spy)
    monkeypatch.setattr(writer_module.Writer, "add_metadata", disk_full)
    path = tmp_path / "full.mcap"
    with pytest.raises(OSError, match="No space"):
        RecordingWriter(path, metadata={"run": {"k": "v"}})
    assert len(made) == 1 and made[0].stream.closed and not path.exists()
    monkeypatch.undo()
    RecordingWriter(path, metadata={"run": {"k": "v"}}).close()  # the retry is not refused


# -- names with glob characters ------------------------------------------------------------
@pytest.mark.parametrize("stem", ["run[1]", "take[*]?"])
def test_rotated_names_holding_glob_characters_are_found_and_guarded(tmp_path, stem) -> None:
    """The stem went to Path.glob unescaped: run[1]_0000.mcap was not found by its name, and a
    second recording of the name overwrote it."""
    path = tmp_path / f"{stem}.mcap"
    rotating = WriterOptions(rotation=Rotation(max_duration=1.0))
    with RecordingWriter(path, options=rotating) as writer:
        for i in range(5):
            writer.write_json("ns/x", {"i": i}, log_time=T0 + i * 500_000_000)
    assert len(writer.paths) == 3 and resolve_parts(path) == writer.paths
    assert [m.decoded()["i"] for m in open_recording(path).messages] == list(range(5))
    before = {p: p.read_bytes() for p in writer.paths}
    with pytest.raises(InvalidRecordingOptionError, match="already holds parts"):
        RecordingWriter(path, options=rotating)
    with pytest.raises(InvalidRecordingOptionError, match="would hide them"):
        RecordingWriter(path)
    assert {p: p.read_bytes() for p in sorted(tmp_path.iterdir())} == before


# -- recover: metadata, an existing output --------------------------------------------------
def killed_copy(writer: RecordingWriter, path: Path) -> Path:
    """What a SIGKILL would leave of ``writer``'s file now (flushed, no footer)."""
    writer.flush()
    path.write_bytes(writer.paths[-1].read_bytes())
    return path


def test_recover_keeps_the_metadata_written_after_the_first_message(tmp_path) -> None:
    """The recorder adds the models' content hashes once they are loaded; recover copied
    only the metadata seen before the first message, and replay's model check was skipped."""
    writer = RecordingWriter(tmp_path / "run.mcap", metadata={"sensorimotor": {"v": "1"},
                                                              "models": {"a": "sha256:0"}})
    write_points(writer, 3)
    writer.flush()
    writer.add_metadata("models", {"a": "sha256:1"})  # a newer value of a name: it wins
    write_points(writer, 3, start=3)
    writer.flush()
    writer.add_metadata("late", {"k": "v"})
    source = killed_copy(writer, tmp_path / "killed.mcap")
    writer.close()
    expected = open_recording(source).metadata
    assert expected["models"] == {"a": "sha256:1"} and "late" in expected
    report = recover(source, tmp_path / "fixed.mcap")
    assert report.messages == 6
    recovered = open_recording(tmp_path / "fixed.mcap", require_complete=True).metadata
    assert recovered.pop("recovered")["from"] == "killed.mcap"
    assert recovered == expected


def test_recover_refuses_an_existing_output_unless_told_to_overwrite(tmp_path) -> None:
    """recover(broken, "yesterday.mcap") replaced a complete recording with what it
    salvaged; so did a second recovery of a file."""
    yesterday = tmp_path / "yesterday.mcap"
    with RecordingWriter(yesterday, schemas=SCHEMAS) as writer:
        write_points(writer, 100)
    kept = yesterday.read_bytes()
    broken = tmp_path / "broken.mcap"
    chunked_points(broken, 20)
    broken.write_bytes(broken.read_bytes()[:-300])
    with pytest.raises(InvalidRecordingOptionError, match="exists"):
        recover(broken, yesterday)
    assert yesterday.read_bytes() == kept
    first = recover(broken)
    assert first.output == tmp_path / "broken.recovered.mcap"
    with pytest.raises(InvalidRecordingOptionError, match="overwrite"):
        recover(broken)  # the default output, made by the first recovery
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "broken.mcap", "broken.recovered.mcap", "yesterday.mcap"]  # no partial left
    assert recover(broken, yesterday, overwrite=True).messages == first.messages
    assert len(open_recording(yesterday).messages) == first.messages
    with pytest.raises(InvalidRecordingOptionError, match="the recording itself"):
        recover(broken, broken, overwrite=True)


def channel_records(path: Path) -> list[tuple[str, str | None, bytes | None]]:
    """(topic, schema name, schema data) of each channel a file's summary lists."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    schemas = summary.schemas
    return sorted((c.topic, schemas[c.schema_id].name if c.schema_id else None,
                   schemas[c.schema_id].data if c.schema_id else None)
                  for c in summary.channels.values())


def test_recover_keeps_the_header_the_schemas_and_says_why_the_source_ended(tmp_path) -> None:
    """What a reader sees in the recovered file: the source's profile and library, each
    channel with its own schema, and the ``recovered`` record's counts and problem."""
    path = tmp_path / "run.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=1024)
        writer.start(profile="x-test", library="test-writer/1")
        point = writer.register_schema("test.Point", "jsonschema", POINT.encoded())
        other = writer.register_schema("test.Other", "jsonschema", b'{"type":"object"}')
        channels = [writer.register_channel("ns/points/a", "json", point),
                    writer.register_channel("ns/other", "json", other),
                    writer.register_channel("ns/raw", "json", 0)]
        for i in range(90):
            writer.add_message(channels[i % 3], log_time=i, publish_time=i, sequence=i // 3,
                               data=json.dumps({"x": i, "y": 0, "stamp": time_msg(i)}).encode())
        writer.finish()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    scan = McapScan(cut)
    kept = len(list(scan))
    report = recover(cut, tmp_path / "saved.mcap")
    assert (report.messages, report.lost_bytes) == (kept, cut.stat().st_size - scan.end_offset)
    assert report.problem == scan.problem != ""
    with open(tmp_path / "saved.mcap", "rb") as stream:
        header = make_reader(stream).get_header()
    assert (header.profile, header.library) == ("x-test", "test-writer/1")
    assert set(channel_records(tmp_path / "saved.mcap")) == set(channel_records(path))
    saved = open_recording(tmp_path / "saved.mcap", require_complete=True)
    assert saved.metadata["recovered"] == {"from": "cut.mcap", "corrupt_chunks": "0",
                                           "lost_bytes": str(report.lost_bytes),
                                           "problem": scan.problem}
    assert lost_in_recovery(saved.metadata) == (
        f"recovered from cut.mcap: {report.lost_bytes} bytes after the last complete record "
        "dropped")


def test_recover_writes_each_channel_once(tmp_path) -> None:
    # setdefault evaluated the copy for every message: 200 channel records, 2.3 x the size
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, schemas=SCHEMAS) as writer:
        write_points(writer, 100)
        write_points(writer, 100, topic="ns/points/b", start=100)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    assert recover(cut, tmp_path / "saved.mcap").messages == 200
    assert channel_records(tmp_path / "saved.mcap") == channel_records(path)  # two, not 200


def test_a_channel_whose_schema_was_lost_is_recovered_without_one(tmp_path) -> None:
    """Two topics of one schema: its record is in the first chunk only. With that chunk
    corrupt, the second topic's channel (in a later chunk) goes on without a schema, and the
    recovered file reads in the mcap library's own reader."""
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, schemas=SCHEMAS, options=WriterOptions(chunk_size=1024)) as w:
        write_points(w, 30)
        write_points(w, 30, topic="ns/points/b", start=30)
    with open(path, "rb") as stream:
        first = make_reader(stream).get_summary().chunk_indexes[0]
    damaged = flip(path, first.chunk_start_offset + 9 + 8 + 8 + 8, 0)  # its CRC
    report = recover(damaged, tmp_path / "saved.mcap")
    assert report.corrupt_chunks == 1 and report.messages > 0
    assert {c[:2] for c in channel_records(tmp_path / "saved.mcap")} == {("ns/points/b", None)}
    triples = mcap_messages(tmp_path / "saved.mcap")
    assert len(triples) == report.messages and all(s is None for s, _, _ in triples)
    assert {m.schema_name for m in open_recording(tmp_path / "saved.mcap").messages} == {""}


def test_recover_into_a_missing_folder_names_the_output_given(tmp_path) -> None:
    path = tmp_path / "cut.mcap"
    chunked_points(path)
    path.write_bytes(path.read_bytes()[:-300])
    output = tmp_path / "no" / "such" / "saved.mcap"
    with pytest.raises(FileNotFoundError) as refused:
        recover(path, output)
    assert refused.value.filename == str(output)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]


# -- reading: twice, and damaged files -----------------------------------------------------
def test_a_cut_says_how_much_of_the_record_it_cut_into_is_there(tmp_path) -> None:
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:chunks[3].chunk_start_offset + 9 + 100])
    scan = McapScan(cut)
    list(scan)
    assert scan.problem == (f"cut inside a chunk record (100 of its {chunks[3].chunk_length - 9}"
                            " bytes; or a damaged length)")
    assert scan.end_offset == chunks[3].chunk_start_offset and scan.chunks == 3


def test_a_scan_of_a_file_being_written_reads_what_was_added_meanwhile(tmp_path) -> None:
    """The recorder's live file grows while it is read (``recordings info`` during a run):
    records flushed after the scan started are read, not taken for a cut."""
    path = tmp_path / "live.mcap"
    writer = RecordingWriter(path, schemas=SCHEMAS, options=WriterOptions(chunk_size=1024))
    write_points(writer, 50)
    writer.flush()
    scan = McapScan(path)
    messages = iter(scan)
    first = next(messages)
    write_points(writer, 50, start=50)
    writer.flush()
    xs = [first.decoded()["x"]] + [m.decoded()["x"] for m in messages]
    assert xs == [i * 0.5 for i in range(100)]
    assert not scan.complete and scan.problem == "file ends without a footer"
    writer.close()


def test_a_scan_read_twice_gives_the_same_messages_and_counts(tmp_path) -> None:
    """The second pass stopped at once (``complete`` was still True) and yielded nothing."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    data = bytearray(path.read_bytes())
    data[chunks[1].chunk_start_offset + 9 + 8 + 8 + 8] ^= 0xFF  # one CRC: a corrupt chunk
    path.write_bytes(bytes(data))
    scan = McapScan(path)
    first = list(scan)
    counts = (scan.chunks, scan.corrupt_chunks, scan.complete, scan.end_offset, scan.damage,
              len(scan.channels), scan.metadata)
    assert first and scan.corrupt_chunks == 1
    assert list(scan) == first
    assert (scan.chunks, scan.corrupt_chunks, scan.complete, scan.end_offset, scan.damage,
            len(scan.channels), scan.metadata) == counts


def record_offsets(data: bytes) -> dict[int, int]:
    """Offset of the first record of each opcode in an MCAP file."""
    offsets: dict[int, int] = {}
    offset = 8
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, offset)
        offsets.setdefault(opcode, offset)
        offset += 9 + length
    return offsets


def small_recording(path: Path) -> bytes:
    with RecordingWriter(path, options=WriterOptions(chunk_size=1024),
                         metadata={"run": {"note": "hello"}}) as writer:
        for i in range(60):
            writer.write_json("t/a", {"i": i, "pad": "x" * 20}, log_time=1 + i)
            if i == 30:
                writer.add_metadata("models", {"m": "sha256:ab"})
    return path.read_bytes()


def test_a_damaged_record_length_reads_as_a_cut_not_as_a_crash(tmp_path) -> None:
    """A flipped bit in a chunk's 64-bit length asked for petabytes: MemoryError."""
    data = bytearray(small_recording(tmp_path / "a.mcap"))
    data[record_offsets(bytes(data))[0x06] + 8] ^= 0x01  # the length's top byte
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    recording = open_recording(damaged)
    assert not recording.complete and recording.messages == []
    assert "or a damaged length" in recording.problems[damaged]
    with pytest.raises(TruncatedRecordingError):
        open_recording(damaged, require_complete=True)
    assert recover(damaged, tmp_path / "saved.mcap").messages == 0


def test_a_record_outside_chunks_that_does_not_decode_is_counted_as_damage(tmp_path) -> None:
    """A flipped bit in a metadata string gave a UnicodeDecodeError."""
    data = bytearray(small_recording(tmp_path / "a.mcap"))
    data[data.index(b"hello")] ^= 0x80
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    recording = open_recording(damaged)
    assert recording.complete and len(recording.messages) == 60
    assert "run" not in recording.metadata and "models" in recording.metadata
    assert "1 corrupt record(s) outside chunks" in recording.damaged[damaged]
    assert "UnicodeDecodeError in a metadata record" in recording.damaged[damaged]
    assert "damaged:   YES" in format_info(summarize(damaged))
    report = recover(damaged, tmp_path / "saved.mcap")
    assert (report.messages, report.corrupt_records) == (60, 1)
    assert lost_in_recovery(open_recording(tmp_path / "saved.mcap").metadata) == (
        "recovered from damaged.mcap: 1 corrupt record(s) outside chunks skipped")


def test_a_chunk_whose_uncompressed_size_is_damaged_is_read_not_a_crash(tmp_path) -> None:
    """zstd was asked for an output of the stated size: MemoryError or OverflowError."""
    clean = small_recording(tmp_path / "a.mcap")
    data = bytearray(clean)
    start = record_offsets(clean)[0x06]
    data[start + 9 + 8 + 8 + 7] ^= 0x80  # uncompressed_size's top bit: 2**63 bytes more
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    assert open_recording(damaged).messages == open_recording(tmp_path / "a.mcap").messages


def test_single_bit_flips_read_or_raise_a_recording_error(tmp_path) -> None:
    """Fuzz: 200 seeded single-bit flips of a small recording. Each reads (whole or as a
    damaged or cut file) or raises a RecordingError, never anything else (it gave
    MemoryError, OverflowError, UnicodeDecodeError and mcap's EndOfFile)."""
    data = small_recording(tmp_path / "a.mcap")
    rng = random.Random(1)
    damaged = tmp_path / "damaged.mcap"
    outcomes: collections.Counter[str] = collections.Counter()
    for trial in range(200):
        flipped = bytearray(data)
        flipped[rng.randrange(8, len(data))] ^= 1 << rng.randrange(8)
        damaged.write_bytes(bytes(flipped))
        try:
            recording = open_recording(damaged)
            for message in recording.messages:
                message.decoded()
            if trial % 4 == 0:
                recover(damaged, tmp_path / "saved.mcap", overwrite=True)
        except RecordingError as exc:
            outcomes[type(exc).__name__] += 1
        else:
            outcomes["read"] += 1
    assert outcomes["read"] > 150, outcomes


# -- what a complete file's summary states ------------------------------------------------
def records_of(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of every record outside chunks, in file order."""
    found = []
    offset = 8
    while offset + 9 <= len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, offset)
        found.append((offset, opcode))
        offset += 9 + length
    return found


def flip(path: Path, offset: int, bit: int, name: str = "damaged.mcap") -> Path:
    """A copy of ``path`` beside it with one bit flipped."""
    data = bytearray(path.read_bytes())
    data[offset] ^= 1 << bit
    damaged = path.with_name(name)
    damaged.write_bytes(bytes(data))
    return damaged


def info_output(path: Path, capsys) -> str:
    from sensorimotor_services.cli import main as cli

    assert cli.main(["recordings", "info", str(path)]) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("bit", range(8))
def test_a_chunk_whose_opcode_has_a_bit_flipped_is_read_by_its_index_and_called_damaged(
        tmp_path, bit, capsys) -> None:
    """The chunk read as an unknown record (skipped, as the spec says), a message index, a
    channel or a footer (which ended the scan: a complete file of 50 messages): its messages
    vanished and the file read as whole and sound."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    expected = [m.decoded()["x"] for m in McapScan(path)]
    damaged = flip(path, chunks[2].chunk_start_offset, bit)
    scan = McapScan(damaged)
    assert [m.decoded()["x"] for m in scan] == expected  # in order: read where it lies
    assert scan.complete and (scan.chunks, scan.hidden_chunks) == (len(chunks), 1)
    assert (scan.corrupt_chunks, scan.corrupt_records, scan.unaccounted_chunks,
            scan.unaccounted_messages, scan.index_damage) == (0, 0, 0, 0, "")
    text = open_recording(damaged).damaged[damaged]
    assert "1 chunk(s) with a damaged opcode" in text
    assert f"at byte {chunks[2].chunk_start_offset} has the opcode" in text
    assert "damaged:   YES" in info_output(damaged, capsys)
    assert "damaged" not in info_output(path, capsys)
    # recover writes the chunk back under its own opcode: a sound file that lost nothing
    report = recover(damaged, tmp_path / "saved.mcap")
    assert (report.messages, report.hidden_chunks, report.corrupt_chunks) == (200, 1, 0)
    assert len(mcap_messages(tmp_path / "saved.mcap")) == 200
    saved = open_recording(tmp_path / "saved.mcap")
    assert not saved.damaged and lost_in_recovery(saved.metadata) is None


def test_a_footer_that_the_closing_magic_does_not_follow_is_a_damaged_record(tmp_path) -> None:
    """In a cut file (no summary to go by) a chunk whose opcode turned into a footer's ended
    the scan as a complete file: the chunks after it were lost, silently."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:chunks[-1].chunk_start_offset])
    clean = McapScan(cut)
    whole = len(list(clean))
    damaged = flip(cut, chunks[2].chunk_start_offset, 2)  # 0x06 -> 0x02
    scan = McapScan(damaged)
    xs = [m.decoded()["x"] for m in scan]
    assert not scan.complete and scan.problem == clean.problem
    assert (scan.corrupt_records, scan.chunks) == (1, clean.chunks - 1)
    assert 0 < len(xs) < whole and xs[-1] == (whole - 1) * 0.5  # the chunks after it are read
    assert "a footer record before the end of the file" in open_recording(damaged).damaged[
        damaged]


def unindexed_points(path: Path, **options) -> None:
    """200 points written by the mcap writer itself, with ``options`` (no indexes, ...)."""
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=1024, **options)
        writer.start()
        channel = writer.register_channel("t/a", "json", 0)
        for i in range(200):
            writer.add_message(channel, log_time=i, publish_time=i,
                               data=json.dumps({"i": i}).encode())
        writer.finish()


def test_without_chunk_indexes_the_statistics_count_a_vanished_chunk(tmp_path) -> None:
    path = tmp_path / "full.mcap"
    unindexed_points(path, index_types=IndexType.NONE)
    chunk = [offset for offset, opcode in records_of(path.read_bytes()) if opcode == 0x06][2]
    damaged = flip(path, chunk, 7)  # 0x86: an unknown record, skipped
    scan = McapScan(damaged)
    assert len(list(scan)) < 200 and scan.complete
    assert (scan.unaccounted_chunks, scan.hidden_chunks, scan.corrupt_chunks) == (1, 0, 0)
    text = open_recording(damaged).damaged[damaged]
    assert "1 chunk(s) the summary lists not found, their messages lost" in text
    report = recover(damaged, tmp_path / "saved.mcap")
    assert report.unaccounted_chunks == 1
    assert lost_in_recovery(open_recording(tmp_path / "saved.mcap").metadata) == (
        "recovered from damaged.mcap: 1 chunk(s) its summary lists not found")


def test_a_message_outside_chunks_lost_to_a_flipped_opcode_is_counted(tmp_path) -> None:
    path = tmp_path / "full.mcap"
    unindexed_points(path, use_chunking=False)
    message = [offset for offset, opcode in records_of(path.read_bytes()) if opcode == 0x05][9]
    damaged = flip(path, message, 7)
    scan = McapScan(damaged)
    assert len(list(scan)) == 199 and scan.unaccounted_messages == 1
    assert "1 message(s) more or fewer found than the summary counts" in open_recording(
        damaged).damaged[damaged]
    assert not open_recording(path).damaged


@pytest.mark.parametrize("bit", range(8))
def test_a_message_index_whose_opcode_has_a_bit_flipped_makes_the_file_damaged(
        tmp_path, bit) -> None:
    """Read as an unknown record or a data end, the index vanished silently (readers that
    seek by it miss messages); read as a message, it added one that is none."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    index = min(chunks[2].message_index_offsets.values())
    damaged = flip(path, index, bit)
    recording = open_recording(damaged)
    assert recording.complete and recording.damaged
    scan = McapScan(damaged)
    xs = [m.decoded()["x"] for m in scan if m.data.startswith(b"{")]  # not the index's
    assert xs == [i * 0.5 for i in range(200)]
    assert scan.index_damage == (f"1 of the {len(chunks)} message indexes the summary's "
                                 "chunk indexes list are missing")
    assert scan.unaccounted_messages == (1 if bit == 1 else 0)  # 0x05: read as a message


@pytest.mark.parametrize("where", ["chunk index", "statistics", "summary start"])
def test_a_damaged_summary_is_index_damage_not_a_loss_of_messages(tmp_path, where) -> None:
    """A summary that fails its CRC is not held against the data: nothing is called lost."""
    path = tmp_path / "full.mcap"
    chunks = chunked_points(path)
    data = path.read_bytes()
    opcode = {"chunk index": 0x08, "statistics": 0x0B}.get(where)
    offset = (len(data) - 8 - 29 + 9 + 7 if opcode is None  # the start's top byte
              else next(o for o, op in records_of(data) if op == opcode) + 9 + 16)
    damaged = flip(path, offset, 6)
    scan = McapScan(damaged)
    assert [m.decoded()["x"] for m in scan] == [i * 0.5 for i in range(200)]
    assert (scan.hidden_chunks, scan.unaccounted_chunks, scan.unaccounted_messages,
            scan.chunks) == (0, 0, 0, len(chunks))
    assert scan.index_damage.startswith("the footer puts the summary at byte"
                                        if opcode is None else "the summary section fails")
    assert "the file's indexes are damaged" in open_recording(damaged).damaged[damaged]
    assert not open_recording(recover(damaged, tmp_path / "saved.mcap").output).damaged


def test_a_summary_that_does_not_decode_and_has_no_crc_is_no_damage(tmp_path) -> None:
    """Without a CRC a summary this reader cannot decode may be of another writer: it is not
    held against the data (nor does it crash the scan)."""
    path = tmp_path / "full.mcap"
    unindexed_points(path, enable_crcs=False)
    data = bytearray(path.read_bytes())
    index = next(o for o, op in records_of(bytes(data)) if op == 0x08)
    data[index + 9 + 32 + 3] = 0x7F  # its message index offsets' length: far past its end
    path.write_bytes(bytes(data))
    scan = McapScan(path)
    assert len(list(scan)) == 200 and not open_recording(path).damaged


def test_a_complete_file_without_a_summary_section_is_sound(tmp_path) -> None:
    """The summary is optional in MCAP (another writer may leave it out): a complete file
    without one reads whole and is not called damaged."""
    path = tmp_path / "bare.mcap"
    unindexed_points(path, index_types=IndexType.NONE, use_statistics=False,
                     repeat_channels=False, repeat_schemas=False, use_summary_offsets=False)
    scan = McapScan(path)
    assert [m.decoded()["i"] for m in scan] == list(range(200))
    assert scan.complete and scan._summary.statistics is None and scan.index_damage == ""
    assert not damaged_parts([scan]) and not open_recording(path).damaged


def test_a_payload_that_is_not_json_is_a_corrupt_message_error() -> None:
    """What a flipped opcode made into a message: an error naming it, not None or a bare
    JSONDecodeError."""
    message = RecordedMessage("ns/a", "", 1, 1, 7, b"\x00\x9fnot json")
    with pytest.raises(CorruptMessageError, match="#7 on 'ns/a'") as refused:
        message.decoded()
    assert isinstance(refused.value, ValueError) and isinstance(refused.value, RecordingError)
    assert RecordedMessage("ns/a", "", 1, 1, 8, b'{"v": [1]}').decoded() == {"v": [1]}


def test_a_chunk_index_whose_offsets_run_past_its_end_is_no_damage(tmp_path) -> None:
    """A message index offsets' length that is a whole number of entries (10 bytes each)
    but runs past the record: the summary does not decode, and without a CRC it is not held
    against the data (it would state millions of missing message indexes)."""
    path = tmp_path / "full.mcap"
    unindexed_points(path, enable_crcs=False)
    data = bytearray(path.read_bytes())
    index = next(o for o, op in records_of(bytes(data)) if op == 0x08)
    struct.pack_into("<I", data, index + 9 + 32, 1_000_000 * 10)
    path.write_bytes(bytes(data))
    scan = McapScan(path)
    assert len(list(scan)) == 200 and scan.index_damage == ""
    assert not open_recording(path).damaged


def test_intact_recordings_agree_with_their_summaries(tmp_path) -> None:
    paths = sorted((Path(__file__).parents[2] / "recordings").glob("*.mcap"))
    chunked_points(tmp_path / "full.mcap")
    unindexed_points(tmp_path / "plain.mcap", use_chunking=False)
    recover(tmp_path / "full.mcap", tmp_path / "saved.mcap")
    paths += sorted(tmp_path.glob("*.mcap"))
    for path in paths:
        scan = McapScan(path)
        list(scan)
        assert scan.complete and scan._summary.statistics is not None, path
        assert not damaged_parts([scan]), path


def test_recover_takes_the_parts_with_a_hidden_chunk(tmp_path, capsys) -> None:
    from sensorimotor_services.cli import main as cli

    options = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(tmp_path / "rot.mcap", options=options) as writer:
        for i in range(300):
            writer.write_json("ns/topic", {"i": i, "pad": "x" * 40}, log_time=i + 1)
    parts = sorted(tmp_path.glob("rot_*.mcap"))
    data = parts[1].read_bytes()
    chunk = next(o for o, op in records_of(data) if op == 0x06)
    flip(parts[1], chunk, 7, parts[1].name)
    assert cli.main(["recordings", "recover", str(tmp_path / "rot.mcap")]) == 0
    out = capsys.readouterr().out
    assert out.count("wrote") == 1 and parts[1].name in out
    assert "1 chunk(s) with a damaged opcode found by its chunk index and copied" in out


def test_a_scan_takes_the_path_as_text_too(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, schemas=SCHEMAS) as writer:
        write_points(writer, 3)
    assert len(list(McapScan(str(path)))) == 3
