"""docker-compose.yml names every service the CLI knows, and runs commands that exist.

Docker does not run here: the file is checked against the CLI's own parser.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
import yaml

from sensorimotor_services import registry
from sensorimotor_services.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def command_of(service: dict) -> list[str]:
    command = service["command"]
    return shlex.split(command) if isinstance(command, str) else list(command)


def test_every_known_service_has_a_container(compose):
    assert set(compose["services"]) == {registry.ROUTER, *registry.available()}


def test_every_command_is_a_valid_sensorimotor_command(compose):
    parser = build_parser()
    for name, service in compose["services"].items():
        command = command_of(service)
        assert command[0] == "sensorimotor", name
        args = parser.parse_args(command[1:])  # exits (fails the test) on a bad option
        assert args.command == "serve" and args.service == name and callable(args.func)


def test_services_are_wired_through_the_router(compose):
    parser = build_parser()
    router = parser.parse_args(command_of(compose["services"]["router"])[1:])
    port = router.listen.rsplit(":", 1)[1]
    for name in registry.available():
        args = parser.parse_args(command_of(compose["services"][name])[1:])
        assert args.connect == f"tcp/router:{port}", name
        assert args.mode == "client", name
        assert registry.ROUTER in compose["services"][name]["depends_on"], name


def test_exposed_gateway_needs_a_token_and_the_image_builds_from_this_repo(compose):
    gateway = compose["services"]["gateway"]
    assert "SENSORIMOTOR_API_TOKEN" in gateway["environment"]
    assert all(port.startswith("127.0.0.1:") for s in compose["services"].values()
               for port in s.get("ports", []))
    for service in compose["services"].values():
        assert service["build"] == "."
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "pip install /app" in dockerfile and "COPY . /app" in dockerfile
