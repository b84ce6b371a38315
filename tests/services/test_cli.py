"""The CLI's own error handling (commands themselves are tested where they live)."""

from __future__ import annotations

import types

import pytest

from sensorimotor import experiments
from sensorimotor_services.cli import main as cli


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
    with pytest.raises(ModuleNotFoundError):
        cli.main(["reproduce", "hand-posture", "--no-progress"])


def test_no_command_prints_the_help(capsys):
    assert cli.main([]) == 2
    assert "reproduce" in capsys.readouterr().out
