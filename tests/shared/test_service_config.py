"""Zenoh configurations and key expressions: one place each."""

from __future__ import annotations

import json

import pytest

from sensorimotor.service.config import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohSettings,
    check_endpoint,
    local_settings,
    remote_settings,
    router_settings,
    zenoh_config,
)
from sensorimotor.service.errors import ConfigError
from sensorimotor.service.keys import Keys, is_valid_name


def config_value(settings: ZenohSettings, key: str):
    return json.loads(zenoh_config(settings).get_json(key))


def test_defaults_stay_on_loopback_without_multicast():
    settings = ZenohSettings()
    assert config_value(settings, "mode") == "peer"
    assert config_value(settings, "connect/endpoints") == [DEFAULT_ROUTER_ENDPOINT]
    assert config_value(settings, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert config_value(settings, "scouting/multicast/enabled") is False
    assert DEFAULT_ROUTER_ENDPOINT == "tcp/127.0.0.1:7447"


def test_router_client_and_peer_factories():
    router = router_settings("tcp/127.0.0.1:9999", "ns")
    assert config_value(router, "mode") == "router"
    assert config_value(router, "listen/endpoints") == ["tcp/127.0.0.1:9999"]
    client = remote_settings("tcp/10.1.2.3:7447")
    assert config_value(client, "mode") == "client"
    assert config_value(client, "listen/endpoints") == []
    assert local_settings().mode == "peer" and local_settings().keys.namespace == "sensorimotor"


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp:127.0.0.1", "", "http://x",
                                 "tcp/127.0.0.1:7447\n"])
def test_bad_endpoints_are_refused(bad):
    with pytest.raises(ConfigError, match="PROTOCOL/HOST:PORT"):
        check_endpoint(bad)


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="'router2' is not one of peer, client, router"):
        ZenohSettings(mode="router2")
    with pytest.raises(ConfigError, match="client mode needs a router endpoint"):
        ZenohSettings(mode="client", connect=())
    with pytest.raises(ConfigError, match="namespace"):
        ZenohSettings(namespace="a/*/b")
    with pytest.raises(ConfigError, match="namespace"):
        ZenohSettings(namespace="lab\n")


def test_keys_are_namespaced():
    keys = Keys("lab/one")
    assert keys.psom_complete("puma-ik") == "lab/one/psom/puma-ik/complete"
    assert keys.psom_any_model("complete-batch") == "lab/one/psom/*/complete-batch"
    assert keys.alive("psom") == "lab/one/alive/psom"
    assert keys.exchange("psom", "complete") == "lab/one/exchange/psom/complete"
    assert keys.http_exchange() == "lab/one/gateway/http"
    assert keys.everything() == "lab/one/**"
    assert keys.psom_model_of_key("lab/one/psom/puma-ik/info") == "puma-ik"
    assert keys.service_of_alive_key("lab/one/alive/gateway") == "gateway"
    assert keys.service_of_alive_key("lab/two/alive/gateway") is None
    for bad in ("", "*", "a/b", "a$b", "-x", "x" * 65, "puma\n", "x\n"):
        assert not is_valid_name(bad), bad
    assert is_valid_name("puma-ik") and is_valid_name("a.b_c-1")


@pytest.mark.parametrize("good", ["tcp/127.0.0.1:7447", "udp/10.0.0.1:7447", "tls/localhost:7447",
                                  "quic/lab.example:7447", "ws/127.0.0.1:8080",
                                  "unixsock-stream//tmp/zenoh.sock", "tcp/[::1]:7447"])
def test_every_zenoh_protocol_is_accepted(good):
    assert check_endpoint(good) == good


@pytest.mark.parametrize("bad", ["tcp/", "tcp/127.0.0.1 :7447", "tcp/127.0.0.1:7447 ",
                                 "smtp/127.0.0.1:25"])
def test_endpoints_with_blanks_or_unknown_protocols_are_refused(bad):
    with pytest.raises(ConfigError, match="PROTOCOL/HOST:PORT"):
        check_endpoint(bad)


def test_mode_defaults_and_options_reach_the_zenoh_configuration():
    assert config_value(ZenohSettings(mode="router"), "listen/endpoints") == [
        DEFAULT_ROUTER_ENDPOINT]
    assert config_value(ZenohSettings(mode="client"), "listen/endpoints") == []
    assert config_value(ZenohSettings(multicast_scouting=True),
                        "scouting/multicast/enabled") is True
    assert config_value(ZenohSettings(timestamping=False), "timestamping/enabled") is False
    extra = ZenohSettings(extra=(("scouting/timeout", "1234"),))
    assert config_value(extra, "scouting/timeout") == 1234


def test_names_keys_and_their_parsers_at_the_edges():
    assert is_valid_name("x" * 64) and is_valid_name("7")  # 64 characters, one digit
    keys = Keys("lab/one")
    assert Keys("a/b/c").namespace == "a/b/c"
    for bad in ("a//b", "a/", "/a", "a/-b"):
        with pytest.raises(ConfigError, match="namespace"):
            Keys(bad)
    assert keys.service_of_alive_key("lab/one/alive/psom/extra") is None
    assert keys.service_of_alive_key("lab/one/alive/") is None
    # the arm simulator's, vision's and attention's keys are part of the interface too
    assert keys.arms() == "lab/one/arms"
    assert keys.arm_op("puma", "move") == "lab/one/arm/puma/move"
    assert keys.arm_any("fk") == "lab/one/arm/*/fk"
    assert keys.arm_joint_command("puma") == "lab/one/arm/puma/joints/cmd"
    assert keys.arm_joint_rejected("puma") == "lab/one/arm/puma/joints/rejected"
    assert keys.arm_state("puma") == "lab/one/arm/puma/state"
    assert keys.camera_image("table") == "lab/one/camera/table/image"
    assert keys.scene_objects() == "lab/one/scene/objects"
    assert keys.vision_objects("table") == "lab/one/vision/table/objects"
    assert keys.vision_detect() == "lab/one/vision/detect"
    assert keys.attention_latest("hand") == "lab/one/attention/hand/latest"
    assert keys.arm_of_key("lab/one/arm/redundant/joints/cmd") == "redundant"
    assert keys.camera_of_key("lab/one/vision/table/latest", "vision") == "table"
    assert keys.psom_model_of_key("lab/two/psom/puma-ik/info") == ""
