"""TLS settings of a zenoh session (services/zenoh_bus.py), from the environment: the config
they make, the errors for bad ones, and a router and clients on loopback ``tls/``: a client
with a certificate of the authority gets messages through, one without is refused."""
import pytest

from conftest import spin_until, unique_prefix
from flatnav.messages import MISSION_STATUS, MissionStatus
from services.processes import free_port
from services.zenoh_bus import ZenohBus, ZenohConfigError, ZenohSettings, open_session
from tls_certs import make_certificates

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return make_certificates(tmp_path_factory.mktemp("tls") / "certs", "127.0.0.1", ["client"])


def _tls(settings: ZenohSettings) -> dict:
    import json
    return json.loads(settings.to_config().get_json("transport/link/tls"))


def test_a_router_with_the_authority_asks_for_client_certificates(certs):
    r = certs["router"]
    tls = _tls(ZenohSettings.from_env({"ZENOH_LISTEN": "tls/127.0.0.1:7447", **r}, "router"))
    assert tls["listen_certificate"] == r["ZENOH_TLS_CERT"]
    assert tls["listen_private_key"] == r["ZENOH_TLS_KEY"]
    assert tls["root_ca_certificate"] == r["ZENOH_TLS_ROOT_CA"]
    assert tls["enable_mtls"] is True and tls["connect_certificate"] is None


def test_a_client_presents_its_certificate_and_checks_the_router(certs):
    c = certs["client"]
    tls = _tls(ZenohSettings.from_env({"ZENOH_CONNECT": "tls/127.0.0.1:7447", **c}))
    assert tls["connect_certificate"] == c["ZENOH_TLS_CERT"] and tls["enable_mtls"] is True
    assert tls["listen_certificate"] is None
    only_ca = {"ZENOH_TLS_ROOT_CA": c["ZENOH_TLS_ROOT_CA"]}
    tls = _tls(ZenohSettings.from_env({"ZENOH_CONNECT": "tls/127.0.0.1:7447", **only_ca}))
    assert tls["root_ca_certificate"] == c["ZENOH_TLS_ROOT_CA"] and not tls["enable_mtls"]


@pytest.mark.parametrize("env, message", [
    ({"ZENOH_LISTEN": "tls/127.0.0.1:7447"}, "needs ZENOH_TLS_CERT and ZENOH_TLS_KEY"),
    ({"ZENOH_CONNECT": "tls/127.0.0.1:7447", "ZENOH_TLS_CERT": "x.pem"}, "go together"),
    ({"ZENOH_CONNECT": "tls/127.0.0.1:7447", "ZENOH_TLS_ROOT_CA": "/nonexistent/ca.pem"},
     "ZENOH_TLS_ROOT_CA /nonexistent/ca.pem: no such file"),
])
def test_bad_tls_settings_are_refused_with_the_variable_named(env, message):
    mode = "router" if "ZENOH_LISTEN" in env else "client"
    with pytest.raises(ZenohConfigError, match=message):
        ZenohSettings.from_env(env, mode).to_config()


def test_messages_over_mutual_tls_and_a_client_without_a_certificate_is_refused(certs):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = open_session(ZenohSettings.from_env({"ZENOH_LISTEN": endpoint, **certs["router"]},
                                                 "router"))
    buses = []
    try:
        prefix = unique_prefix()
        env = {"ZENOH_CONNECT": endpoint, **certs["client"]}
        for name in ("sender", "receiver"):
            buses.append(ZenohBus(open_session(ZenohSettings.from_env(env)), prefix, name))
        got = []
        buses[1].subscribe(MISSION_STATUS, got.append)
        sent = MissionStatus(t=1.5, phase="track", detail="over tls")
        assert spin_until(buses[1], lambda: buses[0].publish(MISSION_STATUS, sent) or got, 10.0)
        assert got[0] == sent
        stranger = {"ZENOH_CONNECT": endpoint,
                    "ZENOH_TLS_ROOT_CA": certs["client"]["ZENOH_TLS_ROOT_CA"]}
        with pytest.raises(ZenohConfigError, match="cannot open a zenoh session"):
            open_session(ZenohSettings.from_env(stranger)).close()
    finally:
        for bus in buses:
            bus.close()
        router.close()
