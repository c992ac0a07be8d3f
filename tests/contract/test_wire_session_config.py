"""One session helper for every service: config, environment and CLI, in that order."""

import argparse
import json

import pytest
import zenoh

from hddpg.config import from_mapping, to_mapping
from hddpg.errors import ConfigError
from protocol.errors import EndpointInUseError, SessionError
from protocol.session import (
    SessionConfig,
    add_session_arguments,
    build_zenoh_config,
    free_tcp_port,
    loopback_client_config,
    loopback_router_config,
    open_session,
    session_config_from_args,
    session_config_from_env,
)


def get(conf, key):
    return json.loads(conf.get_json(key))


def parse(argv, base=None, env=None):
    parser = argparse.ArgumentParser()
    add_session_arguments(parser)
    return session_config_from_args(parser.parse_args(argv), base, env or {})


def test_session_config_loads_from_an_experiment_table():
    table = {"mode": "client", "connect": ["tcp/10.0.0.1:7447"], "multicast_scouting": False}
    cfg = from_mapping(SessionConfig, table, where="session")
    assert cfg == SessionConfig(
        mode="client", connect=("tcp/10.0.0.1:7447",), multicast_scouting=False
    )
    assert from_mapping(SessionConfig, to_mapping(cfg)) == cfg


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"mode": "server"}, "session.mode: expected one of"),
        ({"connect": ["localhost"]}, r"session.connect\[0\]: expected an endpoint"),
        ({"listen": "tcp/1.2.3.4:1"}, "session.listen: expected a list"),
        ({"multicast": True}, "session.multicast: unknown key"),
    ],
)
def test_bad_session_values_name_the_key(table, message):
    with pytest.raises(ConfigError, match=message):
        from_mapping(SessionConfig, table, where="session")


def test_multicast_scouting_is_off_unless_asked():
    assert get(build_zenoh_config(SessionConfig()), "scouting/multicast/enabled") is False
    on = build_zenoh_config(SessionConfig(multicast_scouting=True))
    assert get(on, "scouting/multicast/enabled") is True


def test_environment_overrides_the_table_and_the_command_line_overrides_both():
    base = SessionConfig(mode="peer", connect=("tcp/1.1.1.1:1",))
    env = {
        "HDDPG_ZENOH_MODE": "client",
        "HDDPG_ZENOH_CONNECT": "tcp/2.2.2.2:2, tcp/3.3.3.3:3",
        "HDDPG_ZENOH_LISTEN": "tcp/127.0.0.1:9",
        "HDDPG_ZENOH_MULTICAST": "true",
        "HDDPG_ZENOH_CONFIG": "/x.json5",
    }
    from_env = session_config_from_env(base, env)
    assert from_env == SessionConfig(
        mode="client",
        connect=("tcp/2.2.2.2:2", "tcp/3.3.3.3:3"),
        listen=("tcp/127.0.0.1:9",),
        multicast_scouting=True,
        config_file="/x.json5",
    )
    cli = parse(
        ["--zenoh-mode", "router", "--zenoh-connect", "tcp/4.4.4.4:4", "--zenoh-connect",
         "tcp/5.5.5.5:5,tcp/6.6.6.6:6", "--no-zenoh-multicast"],
        base, env,
    )  # fmt: skip
    assert cli.mode == "router"
    assert cli.connect == ("tcp/4.4.4.4:4", "tcp/5.5.5.5:5", "tcp/6.6.6.6:6")
    assert cli.listen == ("tcp/127.0.0.1:9",) and cli.multicast_scouting is False
    assert parse([], base, {}) == base


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"HDDPG_ZENOH_MODE": "server"}, "HDDPG_ZENOH_MODE"),
        ({"HDDPG_ZENOH_MULTICAST": "maybe"}, "HDDPG_ZENOH_MULTICAST"),
    ],
)
def test_bad_environment_values_name_the_variable(env, message):
    with pytest.raises(ConfigError, match=message):
        session_config_from_env(None, env)


def test_a_zenoh_config_file_is_passed_through_and_explicit_values_win(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/9.9.9.9:7447"] },'
        " transport: { link: { tx: { lease: 4321 } } } }"
    )
    conf = build_zenoh_config(SessionConfig(config_file=str(path)))
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == ["tcp/9.9.9.9:7447"]
    assert get(conf, "transport/link/tx/lease") == 4321
    assert get(conf, "scouting/multicast/enabled") is False  # the file does not set it
    conf = build_zenoh_config(SessionConfig(config_file=str(path), connect=("tcp/8.8.8.8:1",)))
    assert get(conf, "connect/endpoints") == ["tcp/8.8.8.8:1"]
    path.write_text("{ scouting: { multicast: { enabled: true } } }")
    assert get(
        build_zenoh_config(SessionConfig(config_file=str(path))), "scouting/multicast/enabled"
    )


def test_a_bad_config_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"session\.config_file: cannot load"):
        build_zenoh_config(SessionConfig(config_file=str(tmp_path / "missing.json5")))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ moed: 'peer' }")
    with pytest.raises(ConfigError, match=r"session\.config_file"):
        build_zenoh_config(SessionConfig(config_file=str(bad)))


def test_an_endpoint_zenoh_rejects_is_a_config_error():
    with pytest.raises(ConfigError, match=r"session\.listen: Zenoh rejects"):
        build_zenoh_config(SessionConfig(listen=("tcp/",)))


def test_a_router_without_multicast_does_not_wait_for_scouting():
    conf = build_zenoh_config(loopback_router_config())
    assert get(conf, "scouting/delay") == 0
    assert get(build_zenoh_config(SessionConfig(mode="client")), "scouting/delay") is None


def test_a_client_retries_its_router_at_least_every_second_unless_the_file_says(tmp_path):
    client = build_zenoh_config(loopback_client_config("tcp/127.0.0.1:7447"))
    assert get(client, "connect/retry")["period_max_ms"] == 1000
    assert get(build_zenoh_config(loopback_router_config()), "connect/retry") is None
    f = tmp_path / "z.json5"
    f.write_text('{mode: "client", connect: {retry: {period_init_ms: 5000, period_max_ms: 9000,'
                 ' period_increase_factor: 1}}}')  # fmt: skip
    assert get(build_zenoh_config(SessionConfig(config_file=str(f))), "connect/retry") == {
        "period_init_ms": 5000, "period_max_ms": 9000, "period_increase_factor": 1.0
    }  # fmt: skip


def test_open_session_reports_an_endpoint_in_use_as_a_session_error():
    cfg = loopback_router_config()
    port = cfg.listen[0].rsplit(":", 1)[1]
    with open_session(cfg), pytest.raises(SessionError, match="is in use") as raised:
        open_session(cfg)
    assert isinstance(raised.value, EndpointInUseError)
    message = str(raised.value)
    assert f"port {port} is in use" in message and "\n" not in message
    assert ".rs" not in message  # no Rust source paths


def test_a_client_with_no_router_to_reach_is_a_session_error():
    cfg = loopback_client_config(f"tcp/127.0.0.1:{free_tcp_port()}")
    with pytest.raises(SessionError, match="mode=client"):
        open_session(cfg)


def test_open_session_returns_a_working_zenoh_session(zenoh_router):
    with open_session(loopback_client_config(zenoh_router)) as session:
        assert isinstance(session, zenoh.Session)
        assert session.info.routers_zid()


def test_router_process_serves_clients_and_reports_a_router_that_cannot_start():
    from protocol.router import router_process

    with router_process() as endpoint:
        with open_session(loopback_client_config(endpoint)) as session:
            assert session.info.routers_zid()
        with pytest.raises(SessionError, match="did not start"), router_process(endpoint):
            pass  # the endpoint is taken


def test_tools_and_services_are_clients_of_the_local_router_unless_told_otherwise():
    from protocol.session import LOCAL_ROUTER, SessionConfig, or_local_router

    assert or_local_router(SessionConfig()) == SessionConfig(mode="client", connect=(LOCAL_ROUTER,))
    told = [
        SessionConfig(mode="peer"),
        SessionConfig(connect=("tcp/10.0.0.1:7447",)),
        SessionConfig(config_file="zenoh.json5"),
    ]
    for cfg in told:
        assert or_local_router(cfg) == cfg
