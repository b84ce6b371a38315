"""The closed loop: ``sensorimotor demo reach`` against real services (recorded), its JSON and
picture; the golden recordings that need the simulator replay clean against a fresh one."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import pytest
from trained_models import small_models_env  # tests/services/

from sensorimotor.recording import open_recording
from sensorimotor.service.client import AliveServices
from sensorimotor.service.keys import Keys
from sensorimotor_services.demos.reach import Constraint, ReachOptions, ik_request
from sensorimotor_services.recorder.golden import SYSTEMS, golden_files, recorded_services
from sensorimotor_services.recorder.plan import make_plan
from sensorimotor_services.recorder.replay import ReplayOptions, replay
from tests.services.conftest import run_cli

ROOT = Path(__file__).resolve().parents[2]
PSOM_ONLY = {"psom", "gateway", "recorder"}
NEEDS_SIM = [p for p in golden_files(ROOT / "recordings")
             if (recorded_services(p) or PSOM_ONLY) - PSOM_ONLY]


@pytest.fixture(scope="module")
def loop(new_system, tools, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("reach")
    system = new_system(tmp)
    env = small_models_env(tmp_path_factory)
    procs = []
    system.recording = tmp / "demo.mcap"
    try:
        system.start_router()
        procs.append(tools.spawn("serve", "recorder", str(system.recording), *system.common()))
        system.wait_alive("recorder", procs[0])
        system.start_psom()
        procs.append(tools.spawn("serve", "arm-sim", *system.common(), "--camera-rate", "5",
                                 "--hand-rate", "0", "--state-rate", "2"))
        procs.append(tools.spawn("serve", "vision", *system.common(), env=env))
        for name, process in zip(("arm-sim", "vision"), procs[1:], strict=True):
            system.wait_alive(name, process)
        system.procs = procs
        yield system
    finally:
        for process in reversed(procs):
            tools.stop(process)
        system.close()


def test_demo_names_and_reaches_every_toy_and_is_recorded(loop, tools, tmp_path):
    out, picture = tmp_path / "reach.json", tmp_path / "reach.png"
    run = run_cli("demo", "reach", "--connect", loop.endpoint, "--namespace", loop.namespace,
                  "--json", str(out), "--plot", str(picture), "--max-objects", "2",
                  "--timeout", "120", timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    rows = result["results"]
    assert [r["arm"] for r in rows] == ["puma", "puma", "redundant", "redundant"]
    for r in rows:
        assert r["class"] == r["true_class"], r
        assert r["target_error_mm"] < 6.0 and r["reach_error_mm"] < 10.0, r
        # capture to command in ms: a figure, not a speed test; the bound only catches a
        # wrong unit or clock (a loaded 2-core machine can take seconds per frame)
        assert r["outcome"] == "settled" and 0 < r["latency_ms"] < 60_000
        # the tool is where the arm's forward kinematics puts the commanded joints
        assert np.linalg.norm(np.subtract(r["tool"], r["estimate"])) * 1e3 == pytest.approx(
            100.0, abs=r["target_error_mm"] + r["reach_error_mm"] + 1.0)
    summary = result["summary"]
    assert summary["named_correctly"] == summary["reached_within_10mm"] == 4
    assert "latency_ms_p50" in summary and picture.stat().st_size > 20_000
    assert "reached within 10 mm" in run.stdout
    # everything went into the recording
    tools.stop(loop.procs[0])
    recording = open_recording(loop.recording, require_complete=True)
    topics = [m.topic for m in recording.messages]
    ns = loop.namespace
    assert topics.count(f"{ns}/exchange/psom/complete") >= 4 + 2  # reaches and warm-ups
    assert topics.count(f"{ns}/exchange/arm-sim/move") >= 4 * 3
    assert f"{ns}/camera/table/image" in topics and f"{ns}/vision/table/objects" in topics
    schemas = {m.topic: m.schema_name for m in recording.messages}
    assert schemas[f"{ns}/vision/table/objects"] == "sensorimotor.vision-objects"
    assert schemas[f"{ns}/camera/table/image"] == "sensorimotor.camera-image"


def test_the_redundant_arm_takes_the_chosen_soft_constraint():
    class Arm:
        urdf, model, scale = "redundant_arm", "redundant-arm", 0.25
        rotation, base = np.eye(3), np.array([0.5, -0.35, 0.725])

        def to_base(self, p):
            return (np.asarray(p) - self.base) @ self.rotation / self.scale

    options = ReachOptions(constraint=Constraint.parse("distal_from_vertical=0:0.05"))
    model, request = ik_request(Arm(), np.array([0.5, 0.0, 0.725]), options)
    assert model == "redundant-arm"
    assert request == {"given": {"x": 0.0, "y": pytest.approx(1.4), "z": 0.0,
                                 "distal_from_vertical": 0.0},
                       "weights": {"distal_from_vertical": 0.05}}
    with pytest.raises(ValueError, match="NAME=VALUE:WEIGHT"):
        Constraint.parse("joint_variance")


def test_there_is_a_golden_demo_recording():
    assert any(p.stem == "reach-demo" for p in NEEDS_SIM), NEEDS_SIM
    assert SYSTEMS["reach-demo"][0].split(",") >= ["psom", "gateway", "recorder", "arm-sim"]


@pytest.mark.parametrize("path", NEEDS_SIM, ids=lambda p: p.stem)
def test_golden_recordings_with_the_simulator_replay_clean(loop, tools, path):
    # a fresh simulator and PSOM server in a namespace of their own, on the same router
    namespace = f"smgold-{uuid.uuid4().hex[:8]}"
    common = ["--connect", loop.endpoint, "--namespace", namespace, "--log-level", "WARNING"]
    needed = sorted((recorded_services(path) or set()) & {"psom", "arm-sim"})
    extra = {"psom": ["--models-dir", str(loop.models_dir.parent / namespace)],
             "arm-sim": ["--camera-rate", "0", "--hand-rate", "0", "--state-rate", "0"]}
    procs = [tools.spawn("serve", name, *common, *extra[name]) for name in needed]
    try:
        with AliveServices(loop.session, Keys(namespace)) as alive:
            assert alive.wait_for(needed, 60), needed
        report = replay(open_recording(path), loop.session, namespace=namespace,
                        options=ReplayOptions(via="zenoh", timeout=60.0), source=str(path))
    finally:
        for process in procs:
            tools.stop(process)
    assert report.exit_code() == 0, report.format()
    steps = make_plan(open_recording(path), via="zenoh").steps
    assert len(report.outcomes) == len(steps) >= 6
    assert not report.warnings, report.warnings
