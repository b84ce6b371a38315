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


def test_every_volume_is_a_folder_the_image_gives_its_user(compose):
    # a named volume starts as a copy of the image's folder, owner included; a folder the
    # image lacks is root's, and the services run as an unprivileged user (the cache of
    # vision and attention at /data/cache was not writable)
    dockerfile = (ROOT / "Dockerfile").read_text()
    made = dockerfile.split("mkdir -p", 1)[1].split("&&", 1)[0].split()
    owned = dockerfile.split("chown sensorimotor", 1)[1].split("\n", 1)[0].split()
    assert "USER sensorimotor" in dockerfile
    for name, service in compose["services"].items():
        for volume in service.get("volumes", []):
            target = volume.split(":")[1]
            assert target in made and target in owned, (name, target)


def test_healthchecks_check_what_the_services_serve(compose):
    parser = build_parser()
    services = compose["services"]
    router_port = parser.parse_args(command_of(services["router"])[1:]).listen.rsplit(":")[1]
    gateway_port = parser.parse_args(command_of(services["gateway"])[1:]).port
    for name, wanted in (("router", f"('127.0.0.1', {router_port})"),
                         ("gateway", f"http://127.0.0.1:{gateway_port}/healthz")):
        kind, program, flag, code = services[name]["healthcheck"]["test"]
        assert (kind, program, flag) == ("CMD", "python", "-c"), name
        compile(code, name, "exec")
        assert wanted in code, name
    for name in registry.available():
        assert services[name]["depends_on"][registry.ROUTER] == {"condition": "service_healthy"}
