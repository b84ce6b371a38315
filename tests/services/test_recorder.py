"""The recorder as a process: nothing lost at a high rate, every message valid against its
channel's schema (read back with the mcap library's own reader), SIGTERM finishes the file,
SIGKILL loses at most the last second, rotation leaves no gap."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import jsonschema
import pytest
import zenoh
from mcap.reader import make_reader

from sensorimotor.recording import McapScan, RecordingWriter, resolve_parts, time_msg
from sensorimotor.service import messages
from sensorimotor_services.recorder.service import stated_publish_time
from tests.services.conftest import run_cli

N_FAST = 20_000
T = 1_800_000_000_000_000_000


@pytest.fixture(scope="module")
def router(new_system, tmp_path_factory):
    system = new_system(tmp_path_factory.mktemp("recorder"))
    system.start_router()
    yield system
    system.close()


def start_recorder(system, tools, path: Path, *extra: str) -> subprocess.Popen:
    system.wait_alive("recorder", None, alive=False)  # the previous test's one is gone
    process = tools.spawn("record", str(path), *system.common(), *extra)
    system.wait_alive("recorder", process)
    return process


def publisher(system, key: str) -> zenoh.Publisher:
    return system.session.declare_publisher(
        key, congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE)


def mcap_triples(path: Path) -> list[tuple]:
    with open(path, "rb") as stream:
        return list(make_reader(stream).iter_messages(log_time_order=False))


def exchange(i: int) -> dict:
    return {"service": "test", "operation": "echo", "key": "k", "parameters": "", "model": None,
            "request_time": messages.stamp(i), "reply_time": messages.stamp(i + 5),
            "latency_ms": 0.0, "request": {"i": i}, "reply": {"i": i}}


def test_high_rate_nothing_lost_and_every_message_validates(router, tools, tmp_path):
    path = tmp_path / "fast.mcap"
    process = start_recorder(router, tools, path)
    ns = router.namespace
    stream = publisher(router, f"{ns}/test/stream")
    for i in range(N_FAST):
        stream.put(messages.dumps({"i": i, "pad": "x" * (i % 50)}))
    exchanges = publisher(router, f"{ns}/exchange/test/echo")
    for i in range(20):
        exchanges.put(messages.dumps(exchange(i)))
    publisher(router, f"{ns}/test/blob").put(b"\x00\x01\xfe binary")
    assert tools.stop(process, signal.SIGTERM) == 0
    with open(path, "rb") as f:  # a finished file: footer and statistics
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == N_FAST + 21
    triples = mcap_triples(path)
    validators = {}
    for schema, channel, message in triples:
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        if schema.id not in validators:
            doc = json.loads(schema.data)
            validators[schema.id] = jsonschema.validators.validator_for(doc)(doc)
        validators[schema.id].validate(json.loads(message.data))
    topics = {c.topic: s.name for s, c, _ in triples}
    assert topics == {f"{ns}/test/stream": "sensorimotor.AnyObject",
                      f"{ns}/exchange/test/echo": "sensorimotor.exchange",
                      f"{ns}/test/blob": "sensorimotor.RawPayload"}
    got = [json.loads(m.data)["i"] for _, c, m in triples if c.topic.endswith("/test/stream")]
    assert got == list(range(N_FAST))
    # Samples routed through the router carry its Zenoh timestamp: the publish time
    assert all(0 < m.log_time - m.publish_time < 5e9 for _, _, m in triples)
    with open(path, "rb") as f:
        metadata = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert metadata["sensorimotor"]["version"]
    assert json.loads(metadata["configuration"]["connect"]) == [router.endpoint]


def test_sigkill_loses_at_most_the_last_second(router, tools, tmp_path):
    path = tmp_path / "killed.mcap"
    process = start_recorder(router, tools, path)
    stream = publisher(router, f"{router.namespace}/test/ticks")
    start = time.monotonic()
    sent: list[float] = []
    while time.monotonic() - start < 4.0:  # 400 messages/s for 4 s
        sent.append(time.monotonic())
        stream.put(messages.dumps({"i": len(sent) - 1}))
        time.sleep(0.0025)  # pacing the publisher, not waiting for anything
    killed = time.monotonic()
    process.send_signal(signal.SIGKILL)
    process.wait(10)
    scan = McapScan(path)
    kept = [m.decoded()["i"] for m in scan]
    assert not scan.complete
    assert kept == list(range(len(kept)))  # a prefix: whole chunks, no holes
    lost_window = killed - sent[len(kept)] if len(kept) < len(sent) else 0.0
    # At most the last flush interval (1 s), plus delivery and scheduling on a busy machine
    # (1 s of slack; without periodic flushes all 4 s could be lost).
    assert lost_window <= 2.0, f"lost the last {lost_window:.2f} s"
    assert len(kept) > 0.3 * len(sent)
    out = tmp_path / "fixed.mcap"
    run = run_cli("recordings", "recover", str(path), "-o", str(out), timeout=60)
    assert run.returncode == 0, run.stderr
    assert f"wrote {len(kept)} messages" in run.stdout
    assert [json.loads(m.data)["i"] for _, _, m in mcap_triples(out)] == kept


def test_rotation_by_size_and_duration_flag(router, tools, tmp_path):
    path = tmp_path / "rot.mcap"
    process = start_recorder(router, tools, path, "--rotate-size", "0.02", "--duration", "4")
    stream = publisher(router, f"{router.namespace}/test/rot")
    n = 4000
    for i in range(n):
        stream.put(messages.dumps({"i": i, "text": f"message number {i}"}))
    assert process.wait(60) == 0  # --duration ends it by itself, finishing the last part
    parts = resolve_parts(path)
    assert len(parts) >= 3
    got, log_times = [], []
    for part in parts:
        triples = mcap_triples(part)  # each part is a finished file of its own
        got += [json.loads(m.data)["i"] for _, _, m in triples]
        log_times.append((triples[0][2].log_time, triples[-1][2].log_time))
        assert [m.sequence for _, _, m in triples] == [json.loads(m.data)["i"]
                                                       for _, _, m in triples]
    assert got == list(range(n))
    assert all(a[1] <= b[0] for a, b in zip(log_times, log_times[1:], strict=False))


def test_duration_ends_on_time_while_a_stream_never_pauses(router, tools, tmp_path):
    # The stop's drain once waited for a quiet moment, which a 10 Hz arm state never
    # gives: --duration 5 recorded for 10 s. Samples published after the stop are now
    # left out, so the drain ends once those sent before it have arrived.
    path = tmp_path / "steady.mcap"
    stream = publisher(router, f"{router.namespace}/test/steady")
    done = threading.Event()

    def publish() -> None:
        i = 0
        while not done.is_set():
            stream.put(messages.dumps({"i": i}))
            i += 1
            done.wait(0.005)  # pacing the publisher at ~200 messages/s

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        process = start_recorder(router, tools, path, "--duration", "2")
        started = time.monotonic()
        assert process.wait(30) == 0
        took = time.monotonic() - started
    finally:
        done.set()
        thread.join(5)
    # The recording's own span is what --duration bounds (a drain waiting for a quiet
    # moment recorded on); the process's exit after it (closing its Zenoh session) can take
    # seconds on a loaded machine, so its wall clock only guards against a hang.
    assert took < 2.0 + 10.0, f"--duration 2 took {took:.1f} s"
    times = [m.publish_time for _, _, m in mcap_triples(path)]
    assert len(times) > 100
    assert (max(times) - min(times)) / 1e9 < 2.0 + 1.0


def test_info_command_on_a_recording(tmp_path):
    source = Path(__file__).resolve().parents[2] / "recordings" / "psom-zenoh.mcap"
    copy = tmp_path / "copy.mcap"
    shutil.copy(source, copy)
    run = run_cli("recordings", "info", str(copy), "--json", timeout=60)
    assert run.returncode == 0, run.stderr
    info = json.loads(run.stdout)
    with open(copy, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert info["messages"] == stats.message_count and info["complete"]
    assert sum(c["messages"] for c in info["channels"]) == stats.message_count
    assert "models" in info["metadata"]


def test_publish_time_stated_by_the_message(tmp_path):
    path = tmp_path / "p.mcap"
    with RecordingWriter(path, publish_time_of=stated_publish_time) as w:
        w.write_json("ns/exchange/a/b", {"reply_time": time_msg(T - 5)}, log_time=T)
        w.write_json("ns/exchange/a/b", {"reply_time": "bad"}, log_time=T + 1)
        w.write_json("ns/exchange/a/b", {"reply_time": time_msg(T)}, log_time=T + 2,
                     publish_time=T - 9)  # a Zenoh timestamp wins
    assert [m.publish_time for _, _, m in mcap_triples(path)] == [T - 5, T + 1, T - 9]


def test_every_published_stream_is_recorded_with_its_own_schema():
    """The rules come from Keys: each stream's real key finds its schema, not AnyObject."""
    from sensorimotor.service.keys import Keys
    from sensorimotor_services.recorder.topics import topic_schemas

    keys = Keys("ns/deep")
    resolve = topic_schemas(keys)
    expected = {
        keys.exchange("psom", "complete"): "exchange",
        keys.http_exchange(): "http-exchange",
        keys.arm_state("puma"): "arm-state",
        keys.arm_joint_command("redundant"): "arm-joint-command",
        keys.arm_joint_rejected("puma"): "arm-joint-rejection",
        keys.camera_image("hand"): "camera-image",
        keys.scene_hand(): "hand-truth",
        keys.vision_objects("table"): "vision-objects",
        keys.attention_fingertips("hand"): "fingertips",
        keys.attention_posture("hand"): "hand-posture",
    }
    assert {key: resolve(key).name for key in expected} == {
        key: f"sensorimotor.{name}" for key, name in expected.items()}
    assert resolve(Keys("other").arm_state("puma")) is None  # another namespace's key


def test_a_sample_still_in_its_callback_at_the_stop_is_recorded(tmp_path, monkeypatch):
    """Undeclaring a subscriber does not wait for a callback that is running: the stop used to
    close the file under it, and the sample (published before the stop) was lost."""
    import sensorimotor_services.recorder.service as recorder
    from sensorimotor.service.config import ZenohSettings
    from sensorimotor_services.recorder.sink import RecordingSink
    from sensorimotor_services.recorder.topics import topic_schemas

    settings = recorder.RecorderSettings(path=tmp_path / "r.mcap", models_wait=0,
                                         drain_quiet=0.05, drain_limit=1)
    rec = recorder.Recorder(ZenohSettings(connect=()), settings)
    rec.sink = RecordingSink(RecordingWriter(settings.path, schemas=topic_schemas(rec.keys),
                                             options=settings.writer_options()))
    rec._subscriber = type("Subscriber", (), {"undeclare": lambda self: None})()

    class Sample:  # what Zenoh hands the callback, published now
        kind, encoding, key_expr = zenoh.SampleKind.PUT, "application/json", "ns/demo/x"

        def __init__(self, i):
            self.i, self.payload, self.timestamp, self.ns = i, self, self, time.time_ns()

        def to_bytes(self):
            return json.dumps({"i": self.i}).encode()

        def get_time_as_ntp64(self):
            return self

        def as_nanos(self):
            return self.ns

    receiving, go_on = threading.Event(), threading.Event()
    received = recorder.Received

    def slow(*args):  # the callback loses the CPU while copying the sample out
        receiving.set()
        assert go_on.wait(10)
        return received(*args)

    rec._on_sample(Sample(0))
    monkeypatch.setattr(recorder, "Received", slow)
    late = threading.Thread(target=rec._on_sample, args=(Sample(1),))
    late.start()
    assert receiving.wait(10)
    stopper = threading.Thread(target=rec.teardown)
    stopper.start()
    stopper.join(0.5)  # the stop must wait for the callback, not close the file under it
    go_on.set()
    late.join(10)
    stopper.join(10)
    assert [m.decoded()["i"] for m in McapScan(settings.path)] == [0, 1]


def test_recorder_settings_make_the_writer_options():
    from sensorimotor.recording import Rotation
    from sensorimotor.recording.writer import Compression
    from sensorimotor_services.recorder.service import RecorderSettings

    plain = RecorderSettings(path=Path("r.mcap")).writer_options()
    assert plain.rotation is None and plain.compression is Compression.ZSTD
    assert plain.flush_interval == 0.5 and not plain.overwrite
    for rotate, rotation in (({"rotate_bytes": 10**6}, Rotation(10**6, None)),
                             ({"rotate_seconds": 60.0}, Rotation(None, 60.0)),
                             ({"rotate_bytes": 10**6, "rotate_seconds": 60.0},
                              Rotation(10**6, 60.0))):
        assert RecorderSettings(path=Path("r.mcap"), **rotate).writer_options().rotation == \
            rotation, rotate
    options = RecorderSettings(path=Path("r.mcap"), flush_interval=2.0, compression="lz4",
                               overwrite=True).writer_options()
    assert (options.flush_interval, options.compression, options.overwrite) == (
        2.0, Compression.LZ4, True)


class FullDisk:
    """A writer (as the sink uses it) whose disk fills up after its first message."""

    def __init__(self, path: Path) -> None:
        self.path, self.paths = path, [path]
        self.options = type("Options", (), {"flush_interval": 1.0})()
        self.written: list[str] = []
        self.closed = False

    def write(self, topic, payload, **_stamps) -> None:
        if self.written:
            raise OSError(28, "No space left on device")
        self.written.append(topic)

    def poll(self) -> None:
        pass

    def add_metadata(self, name, data) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def test_after_a_write_failure_the_sink_says_so_once_and_queues_nothing_more(tmp_path):
    from sensorimotor.recording.errors import RecordingError
    from sensorimotor_services.recorder.sink import Received, RecordingSink

    failures, failed = [], threading.Event()
    writer = FullDisk(tmp_path / "full.mcap")
    sink = RecordingSink(writer, on_failure=lambda exc: (failures.append(exc), failed.set()))
    for i in range(2):
        sink.put(Received("ns/x", b"{}", "application/json", i, None))
    assert failed.wait(10), "the sink did not report the failure"
    sink.put(Received("ns/x", b"{}", "application/json", 2, None))
    assert sink.queued == 0  # it could never be written: not kept
    with pytest.raises(RecordingError, match="No space left"):
        sink.close()
    assert writer.closed and sink.written == 1 and len(failures) == 1


class FakeSample:
    """What Zenoh hands the recorder's callback: a sample published now."""

    encoding, key_expr = "application/json", "ns/demo/x"

    def __init__(self, i: int, kind=zenoh.SampleKind.PUT) -> None:
        self.i, self.kind, self.ns = i, kind, time.time_ns()
        self.payload = self.timestamp = self

    def to_bytes(self) -> bytes:
        return json.dumps({"i": self.i}).encode()

    def get_time_as_ntp64(self):
        return self

    def as_nanos(self) -> int:
        return self.ns


def test_a_delete_sample_is_not_recorded(tmp_path):
    import sensorimotor_services.recorder.service as recorder
    from sensorimotor.service.config import ZenohSettings
    from sensorimotor_services.recorder.sink import RecordingSink
    from sensorimotor_services.recorder.topics import topic_schemas

    settings = recorder.RecorderSettings(path=tmp_path / "d.mcap", models_wait=0,
                                         drain_quiet=0.05, drain_limit=1)
    rec = recorder.Recorder(ZenohSettings(connect=()), settings)
    rec.sink = RecordingSink(RecordingWriter(settings.path, schemas=topic_schemas(rec.keys),
                                             options=settings.writer_options()))
    for sample in (FakeSample(0), FakeSample(1, zenoh.SampleKind.DELETE), FakeSample(2)):
        rec._on_sample(sample)
    rec.teardown()
    assert [m.decoded()["i"] for m in McapScan(settings.path)] == [0, 2]
