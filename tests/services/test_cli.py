"""The CLI's own error handling (commands themselves are tested where they live)."""

from __future__ import annotations

import subprocess
import types
from pathlib import Path

import pytest

from sensorimotor import experiments
from sensorimotor_services.cli import main as cli
from tests.services.conftest import spawn


def _experiment_missing(module_name: str) -> types.ModuleType:
    def run(seed: int, progress: bool) -> dict:
        raise ModuleNotFoundError(f"No module named {module_name!r}", name=module_name)

    return types.SimpleNamespace(run=run)


def test_a_missing_peer_package_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setattr(experiments, "load", lambda name: _experiment_missing("gmr"))
    assert cli.main(["reproduce", "hand-posture", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "'reproduce' needs the optional package 'gmr'" in err
    assert "pip install 'sensorimotor[peers]'" in err


def test_any_other_missing_module_is_a_bug_and_is_not_hidden(monkeypatch):
    monkeypatch.setattr(experiments, "load", lambda name: _experiment_missing("numpy_typo"))
    with pytest.raises(ModuleNotFoundError, match="numpy_typo"):
        cli.main(["reproduce", "hand-posture", "--no-progress"])


def test_no_command_prints_the_help(capsys):
    assert cli.main([]) == 2
    assert "reproduce" in capsys.readouterr().out


# -- wrong options: argparse errors naming the option, before anything runs ----------------

@pytest.mark.parametrize(("argv", "option"), [
    (["up", "--hand-rate", "-2"], "--hand-rate"),
    (["up", "--record", "r.mcap", "--record-rotate-size", "0"], "--record-rotate-size"),
    (["serve", "arm-sim", "--camera-rate", "-1"], "--camera-rate"),
    (["serve", "arm-sim", "--max-speed", "0"], "--max-speed"),
    (["serve", "arm-sim", "--scene-seed", "-5"], "--scene-seed"),
    (["serve", "arm-sim", "--state-rate", "nan"], "--state-rate"),
    (["serve", "vision", "--train-views", "0"], "--train-views"),
    (["serve", "attention", "--train-images", "-1"], "--train-images"),
    (["serve", "psom", "--workers", "0"], "--workers"),
    (["serve", "psom", "--batch-processes", "-1"], "--batch-processes"),
    (["serve", "psom", "--workers", "many"], "--workers"),
    (["record", "F", "--system-config", "{bad"], "--system-config"),
    (["record", "F", "--system-config", "[1]"], "--system-config"),
    (["record", "F", "--duration", "-1"], "--duration"),
    (["record", "F", "--rotate-size", "0"], "--rotate-size"),
    (["serve", "recorder", "F", "--duration", "0"], "--duration"),
    (["demo", "reach", "--clearance", "-5"], "--clearance"),
    (["demo", "completion", "--targets", "0"], "--targets"),
    (["demo", "completion", "--targets", "-3"], "--targets"),
    (["replay", "F", "--timeout", "0"], "--timeout"),
    (["up", "--port", "99999"], "--port"),
    (["serve", "gateway", "--port", "0"], "--port"),
    (["record", "F", "--rotate-size", "0.0005"], "--rotate-size"),
    # the benchmarks took any int or float: --rate 0 started the soak system to send nothing
    (["bench", "completion", "--queries", "-5"], "--queries"),
    (["bench", "completion", "--scipy-queries", "0"], "--scipy-queries"),
    (["bench", "gateway", "--concurrency", "0"], "--concurrency"),
    (["bench", "gateway", "--duration", "-1"], "--duration"),
    (["bench", "gateway", "--record-rounds", "0"], "--record-rounds"),
    (["bench", "soak", "--rate", "0"], "--rate"),
    (["bench", "soak", "--warmup", "-1"], "--warmup"),
    (["bench", "soak", "--max-in-flight", "0"], "--max-in-flight"),
])
def test_a_wrong_number_is_refused_naming_the_option(argv, option, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"error: argument {option}: expected " in err or f"argument {option}: not valid" in err
    assert "Traceback" not in err


def test_golden_refuses_an_unknown_set_before_making_any(monkeypatch, capsys):
    """The name was checked in the loop: '--set psom-http --set typo' started a system and
    wrote psom-http before refusing the typo, on stdout."""
    made = []
    monkeypatch.setattr("sensorimotor_services.cli.recordings.make_golden",
                        lambda name, out: made.append(name))
    with pytest.raises(SystemExit) as exit_:
        cli.main(["recordings", "golden", "--set", "psom-http", "--set", "typo"])
    assert exit_.value.code == 2 and made == []
    assert "argument --set: invalid choice: 'typo'" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["camera//image", "/camera/*/image", "camera/*/image/"])
def test_a_bad_input_key_is_an_option_error_not_a_traceback(bad, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["replay", "F", "--input", bad])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --input: not a key expression: {bad!r}" in err and "rs:" not in err


def test_a_wrong_constraint_is_refused_with_its_format(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["demo", "reach", "--constraint", "garbage"])
    assert exit_.value.code == 2
    assert ("argument --constraint: a constraint is NAME=VALUE:WEIGHT"
            in capsys.readouterr().err)


def test_the_number_types_give_back_the_value():
    from sensorimotor_services.common import (
        non_negative_float,
        non_negative_int,
        positive_float,
        positive_int,
    )

    assert (positive_int("3"), non_negative_int("0")) == (3, 0)
    assert (positive_float("0.5"), non_negative_float("0")) == (0.5, 0.0)


# -- wrong settings (options within range checks of the settings, or the environment) ------

@pytest.mark.parametrize(("argv", "env", "expected"), [
    (["serve", "psom"], {"SENSORIMOTOR_PSOM_WORKERS": "abc"},
     "invalid setting workers (from SENSORIMOTOR_PSOM_WORKERS): Input should "
     "be a valid integer"),
    (["serve", "psom"], {"SENSORIMOTOR_PSOM_MAX_NODES": "1"},
     "invalid setting max_nodes (from SENSORIMOTOR_PSOM_MAX_NODES)"),
    (["serve", "vision", "--train-views", "1"], {},
     "invalid setting train_views_per_class"),
    (["serve", "vision", "--model-dir", "/nonexistent"], {},
     "invalid setting model_dir (from its option): Path does "
     "not point to a directory; got '/nonexistent'"),
    (["serve", "attention", "--model-dir", "/nonexistent"], {},
     "invalid setting model_dir (from its option)"),
    (["serve", "gateway"], {"SENSORIMOTOR_GATEWAY_PORT": "abc"},
     "invalid setting port (from SENSORIMOTOR_GATEWAY_PORT): Input should be a "
     "valid integer"),
    (["serve", "attention", "--cameras", " , "], {},
     "invalid setting cameras (from its option): name at "
     "least one hand camera"),
    # infinite numbers: an infinite gateway timeout answered every query 500 (negative timeout)
    (["serve", "gateway"], {"SENSORIMOTOR_GATEWAY_TIMEOUT_S": "inf"},
     "invalid setting timeout_s (from SENSORIMOTOR_GATEWAY_TIMEOUT_S): Input "
     "should be a finite number; got 'inf'"),
    (["serve", "vision"], {"SENSORIMOTOR_VISION_TABLE_HEIGHT": "nan"},
     "invalid setting table_height (from SENSORIMOTOR_VISION_TABLE_HEIGHT): "
     "Input should be a finite number"),
    (["serve", "attention"], {"SENSORIMOTOR_ATTENTION_POSTURE_TIMEOUT_S": "inf"},
     "invalid setting posture_timeout_s"),
    (["serve", "psom"], {"SENSORIMOTOR_PSOM_MAX_WORK": "inf"}, "invalid setting max_work"),
    # camera names that are no key chunk: a traceback (vision) or warnings at every frame
    (["serve", "vision", "--cameras", "table,a//b"], {},
     "invalid setting cameras (from its option): 'a//b' cannot "
     "be a camera name"),
    # the variable set as well, to a good value: the bad one is the option's
    (["serve", "vision", "--cameras", "table,a//b"], {"SENSORIMOTOR_VISION_CAMERAS": "table"},
     "invalid setting cameras (from its option): 'a//b' cannot be a camera name"),
    (["serve", "attention", "--cameras", "hand/left"], {},
     "invalid setting cameras (from its option): 'hand/left' "
     "cannot be a camera name"),
    (["serve", "arm-sim"], {"SENSORIMOTOR_ARM_SIM_CAMERA": "x*"},
     "invalid setting camera (from SENSORIMOTOR_ARM_SIM_CAMERA): 'x*' cannot be a "
     "camera name"),
    (["serve", "arm-sim"], {"SENSORIMOTOR_ARM_SIM_HAND_CAMERA": ""},
     "invalid setting hand_camera (from SENSORIMOTOR_ARM_SIM_HAND_CAMERA): name "
     "the camera"),
    # the mode a service may take (--mode's choices): a router-mode service fought the router
    (["serve", "psom"], {"SENSORIMOTOR_ZENOH_MODE": "router"},
     "invalid setting zenoh_mode (from SENSORIMOTOR_ZENOH_MODE): Input should be "
     "'peer' or 'client'; got 'router'"),
])
def test_a_wrong_setting_is_one_line_naming_it(argv, env, expected, monkeypatch, capsys):
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"sensorimotor: error: {expected}" in err
    assert "Traceback" not in err


def test_a_validation_error_that_is_not_about_settings_is_a_bug_and_is_not_hidden(monkeypatch):
    from pydantic import BaseModel, ValidationError

    class Reply(BaseModel):
        x: int

    def run(seed: int, progress: bool) -> dict:
        return Reply(x="not a number").model_dump()

    monkeypatch.setattr(experiments, "load", lambda name: types.SimpleNamespace(run=run))
    with pytest.raises(ValidationError, match="validation error for Reply"):
        cli.main(["reproduce", "hand-posture", "--no-progress"])


# -- paths the user gave ------------------------------------------------------------------

def _recording(path):
    from sensorimotor.recording import RecordingWriter

    with RecordingWriter(path) as writer:
        writer.write_json("ns/topic", {"a": 1}, log_time=1)
    return path


def test_an_unusable_output_path_is_one_line(tmp_path, capsys):
    source = _recording(tmp_path / "source.mcap")
    output = tmp_path / "missing" / "x.mcap"
    assert cli.main(["recordings", "recover", str(source), "-o", str(output)]) == 2
    err = capsys.readouterr().err
    assert f"sensorimotor: error: cannot use {output}: No such file or directory" in err


def test_a_models_dir_that_cannot_be_a_folder_is_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    models = tmp_path / "file" / "models"
    assert cli.main(["serve", "psom", "--models-dir", str(models)]) == 2
    assert f"sensorimotor: error: cannot use {models}: Not a directory" in capsys.readouterr().err


def test_an_os_error_on_a_path_nobody_gave_is_a_bug_and_is_not_hidden(monkeypatch):
    def run(seed: int, progress: bool) -> dict:
        raise FileNotFoundError(2, "No such file or directory", "/elsewhere/data.npz")

    monkeypatch.setattr(experiments, "load", lambda name: types.SimpleNamespace(run=run))
    with pytest.raises(FileNotFoundError, match="/elsewhere/data.npz"):
        cli.main(["reproduce", "hand-posture", "--no-progress"])


@pytest.mark.parametrize("argv", [["recordings", "info"], ["recordings", "recover"],
                                  ["replay"]])
def test_an_empty_file_is_not_a_recording(argv, tmp_path, capsys):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert cli.main([*argv, str(empty)]) == 2
    assert (f"sensorimotor: error: {empty} is not an MCAP recording (the file is empty)"
            in capsys.readouterr().err)


# -- up: which services, and its help --------------------------------------------------

def _up_args(*argv: str):
    return cli.build_parser().parse_args(["up", *argv])


def test_up_record_adds_the_recorder_to_the_chosen_services():
    from sensorimotor_services.cli import up

    assert up._chosen(_up_args("--services", "psom,gateway", "--record", "r.mcap")) == [
        "psom", "gateway", "recorder"]
    assert up._chosen(_up_args("--services", "psom,gateway")) == ["psom", "gateway"]
    assert "recorder" in up._chosen(_up_args("--record", "r.mcap"))
    assert "recorder" not in up._chosen(_up_args())


def test_up_refuses_the_recorder_without_a_file_before_starting_anything(monkeypatch, capsys):
    from sensorimotor_services.cli import up

    def spawn(argv):
        raise AssertionError(f"started {argv}")

    monkeypatch.setattr(up, "_spawn", spawn)
    assert cli.main(["up", "--services", "psom,recorder"]) == 2
    assert "sensorimotor: error: the recorder needs --record FILE" in capsys.readouterr().err


def test_up_help_says_what_starts(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["up", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: psom,gateway,arm-sim,vision,attention); --record adds the recorder" in text
    assert "the recorder too with --record" in text
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--help"])
    assert exit_.value.code == 0
    help_line = " ".join(capsys.readouterr().out.split())
    assert "up start the whole system here (a Zenoh router and every service" in help_line


def test_recover_takes_a_rotated_recordings_base_name(tmp_path, capsys):
    """Each part without a footer is recovered beside itself; -o cannot name several."""
    from sensorimotor.recording import RecordingWriter, Rotation, WriterOptions

    options = WriterOptions(rotation=Rotation(max_bytes=4096), chunk_size=1024)
    with RecordingWriter(tmp_path / "rot.mcap", options=options) as writer:
        for i in range(300):
            writer.write_json("ns/topic", {"i": i, "pad": "x" * 40}, log_time=i + 1)
    parts = sorted(tmp_path.glob("rot_*.mcap"))
    assert len(parts) >= 3
    parts[1].write_bytes(parts[1].read_bytes()[:-200])  # as if killed: no footer
    assert cli.main(["recordings", "recover", str(tmp_path / "rot.mcap")]) == 0
    out = capsys.readouterr().out
    assert parts[1].name in out and "had no footer" in out and out.count("wrote") == 1
    assert (tmp_path / f"{parts[1].stem}.recovered.mcap").is_file()
    # the recovered part is not named as a part: the command says how to put it in place
    assert f"mv {tmp_path / parts[1].stem}.recovered.mcap {parts[1]}" in out
    assert cli.main(["recordings", "recover", str(tmp_path / "rot.mcap"), "-o",
                     str(tmp_path / "x.mcap")]) == 2
    assert "drop -o" in capsys.readouterr().err


def test_output_closed_early_is_no_traceback():
    """`sensorimotor recordings info FILE | head` ended in a BrokenPipeError traceback."""
    golden = Path(__file__).parents[2] / "recordings" / "psom-http.mcap"
    process = spawn("recordings", "info", str(golden), stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True)
    process.stdout.close()  # the reader is gone before the first line
    err = process.stderr.read()
    assert process.wait(60) == 1
    assert "Traceback" not in err and "BrokenPipe" not in err, err


@pytest.mark.parametrize("option", [["--connect", "tcp/127.0.0.1:1"], ["--mode", "client"]])
def test_the_router_refuses_the_services_options(option, capsys):
    """`serve router --connect ...` started a router and ignored the option; its --help
    listed both, which it cannot take (it listens, the services join it)."""
    with pytest.raises(SystemExit) as stopped:
        cli.main(["serve", "router", *option])
    assert stopped.value.code == 2
    assert f"unrecognized arguments: {option[0]}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["serve", "router", "--help"])
    text = capsys.readouterr().out
    assert "--listen" in text and option[0] not in text


# -- output files: refused before the work, not after it ------------------------------------

@pytest.fixture
def blockers(tmp_path):
    """A folder where a file is named, and a path through a file."""
    folder = tmp_path / "a-folder"
    folder.mkdir()
    (tmp_path / "a-file").write_text("")
    return {"folder": str(folder), "through a file": str(tmp_path / "a-file" / "out.json")}


@pytest.mark.parametrize("argv", [
    ["bench", "completion", "--json"], ["replay", "F", "--json"], ["replay", "F", "--junit"],
    ["demo", "reach", "--json"], ["demo", "reach", "--plot"],
])
@pytest.mark.parametrize("kind", ["folder", "through a file"])
def test_an_output_that_cannot_be_written_is_an_option_error(argv, kind, blockers, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main([*argv, blockers[kind]])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {argv[-1]}: cannot use " in err and "Traceback" not in err


@pytest.mark.parametrize(("experiment", "option", "kind"), [
    ("puma-position", "--json", "folder"), ("puma-position", "--plot", "through a file"),
    ("all", "--json", "through a file"),
])
def test_reproduce_refuses_its_outputs_before_running(experiment, option, kind, blockers,
                                                      monkeypatch, capsys):
    ran = []
    monkeypatch.setattr(experiments, "load", lambda name: types.SimpleNamespace(
        run=lambda seed, progress: ran.append(name)))
    assert cli.main(["reproduce", experiment, option, blockers[kind], "--no-progress"]) == 2
    assert ran == [] and "cannot use " in capsys.readouterr().err


def test_reproduce_all_refuses_a_file_where_its_folder_belongs(tmp_path, monkeypatch, capsys):
    (tmp_path / "results").write_text("")
    monkeypatch.setattr(experiments, "load", lambda name: pytest.fail("ran"))
    assert cli.main(["reproduce", "all", "--json", str(tmp_path / "results")]) == 2
    assert "a file where a folder is named" in capsys.readouterr().err


def test_check_output_makes_nothing_and_takes_what_can_be_written(tmp_path):
    from sensorimotor_services.common import check_output

    check_output(tmp_path / "new" / "deeper" / "result.json")
    check_output(tmp_path / "plots", folder=True)
    assert list(tmp_path.iterdir()) == []  # the writers make their folders, not the check
    (tmp_path / "old.json").write_text("{}")
    check_output(tmp_path / "old.json")  # an existing file is overwritten, as before
    assert (tmp_path / "old.json").read_text() == "{}"
    check_output("/dev/null")  # its folder is not writable for a user; the file is


def test_check_output_refuses_a_link_to_nothing(tmp_path):
    from sensorimotor_services.common import check_output

    (tmp_path / "link.json").symlink_to(tmp_path / "gone" / "x.json")
    with pytest.raises(FileNotFoundError, match="a link to nothing"):
        check_output(tmp_path / "link.json")


def test_options_that_never_ran_leave_no_folders(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["replay", "F", "--json", "a/r.json", "--help"],
                 ["bench", "completion", "--json", "b/c.json", "--bogus"],
                 ["replay", "F", "--junit", "c/r.xml", "--rtol", "-1"]):
        with pytest.raises(SystemExit):
            cli.main(argv)
    assert list(tmp_path.iterdir()) == []


def test_golden_refuses_a_file_as_its_folder_before_making_any(tmp_path, monkeypatch, capsys):
    made = []
    monkeypatch.setattr("sensorimotor_services.cli.recordings.make_golden",
                        lambda name, out: made.append(name))
    (tmp_path / "out").write_text("")
    assert cli.main(["recordings", "golden", "--out", str(tmp_path / "out")]) == 2
    assert made == [] and "a file where a folder is named" in capsys.readouterr().err
