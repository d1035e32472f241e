"""Who may join a run's link and what each side may publish (protocol/access.py): per-run
credentials and their hand-over, and zenoh's authentication and access control on real
sessions over loopback, for one host (the bridge's session is the hub) and for the router
set-up that session.py documents."""

import shutil
import stat
import subprocess
import threading
import time

import pytest
import zenoh

from controller_service.protocol.access import (BRIDGE_USER, access_control, bridge_settings, controller_settings,
                                                credentials_settings, dictionary_file, dump_credentials,
                                                load_credentials, new_credentials, parse_credentials,
                                                RunCredentials)
from controller_service.protocol.keys import keys
from controller_service.protocol.session import (TransportConfigError, free_tcp_port, loopback_endpoint,
                                                 open_session, zenoh_config)

RUN = "access-test"
K = keys(RUN)
NAMES = ("sensors", "command", "hello", "status", "other")  # the run's keys, and one the protocol has not


def key(name: str) -> str:
    return f"hil/{RUN}/{name}"


def test_credentials_are_fresh_and_round_trip_as_one_json_line():
    a, b = new_credentials(), new_credentials()
    assert a.user == b.user == "controller" and a.password != b.password and len(a.password) >= 40
    line = dump_credentials(a)
    assert line.endswith("\n") and line.count("\n") == 1
    assert parse_credentials(line) == a
    assert a.password not in repr(a)


@pytest.mark.parametrize("text,why", [
    ("user=controller", "not JSON"), ('{"user": "controller"}', "expected"),
    ('{"user": "a:b", "password": "x"}', "no ':'"), ('{"user": "c", "password": ""}', "non-empty"),
    ('{"user": "c", "password": 5}', "strings"), ('["c", "p"]', "expected"),
])
def test_bad_credentials_are_refused_with_the_reason(text, why):
    with pytest.raises(TransportConfigError, match=why):
        parse_credentials(text)


def test_a_credentials_file_must_be_private(tmp_path):
    c = new_credentials()
    path = tmp_path / "link.json"
    path.write_text(dump_credentials(c))
    path.chmod(0o644)
    with pytest.raises(TransportConfigError, match="readable by others.*chmod 600"):
        load_credentials(str(path))
    path.chmod(0o600)
    assert load_credentials(str(path)) == c
    with pytest.raises(TransportConfigError, match="No such file"):
        load_credentials(str(tmp_path / "none.json"))


def test_the_dictionary_file_is_private_and_gone_after_the_block():
    c = new_credentials()
    with dictionary_file(c) as path:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
        assert path.read_text() == f"controller:{c.password}\n"
    assert not path.exists() and not path.parent.exists()


def _bridge(credentials: RunCredentials, endpoint):
    with dictionary_file(*credentials.all()) as users:
        return open_session(config=zenoh_config(listen=[endpoint], extra=bridge_settings(RUN, credentials, users)))


def test_only_the_runs_credentials_get_in():
    run = RunCredentials.new()
    good = run.controller
    endpoint = loopback_endpoint(free_tcp_port())
    with _bridge(run, endpoint) as bridge:
        for extra in ({}, credentials_settings(new_credentials()),  # none, another run's
                      {"transport/auth/usrpwd/user": "controller", "transport/auth/usrpwd/password": "guess"}):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh_config(connect=[endpoint], mode="client", extra=extra))
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh_config(connect=[endpoint], extra={**extra, "connect/exit_on_failure": True,
                                                                   "connect/timeout_ms": 0}))
        with open_session(config=zenoh_config(connect=[endpoint], extra=controller_settings(good))) as controller:
            assert len(controller.info.transports()) == 1
            assert len(bridge.info.transports()) == 1


def _reaches(sender, receiver, expected: set[str], names=NAMES) -> set[str]:
    """The ``names`` (default NAMES) on which the sender's puts reach the receiver's subscribers:
    every key is published every 20 ms until the expected ones arrived (or 5 s passed),
    then for 0.2 s more."""
    got, lock = set(), threading.Lock()

    def on(name):
        def callback(_sample):
            with lock:
                got.add(name)
        return callback

    subs = [receiver.declare_subscriber(key(n), on(n)) for n in names]
    deadline, settled = time.monotonic() + 5.0, None
    while time.monotonic() < (settled or deadline):
        for n in names:
            sender.put(key(n), b"x")
        time.sleep(0.02)
        if settled is None and expected <= got:
            settled = time.monotonic() + 0.2
    for s in subs:
        s.undeclare()
    return got


def _sees_bridge_token(session) -> bool:
    seen = threading.Event()
    sub = session.liveliness().declare_subscriber(K.bridge, lambda s: seen.set(), history=True)
    try:
        return seen.wait(5.0)
    finally:
        sub.undeclare()


def test_on_one_host_the_controller_publishes_only_command_and_hello_and_gets_only_sensors_and_status():
    credentials = RunCredentials.new()
    endpoint = loopback_endpoint(free_tcp_port())
    with _bridge(credentials, endpoint) as bridge, \
            open_session(config=zenoh_config(connect=[endpoint],
                                             extra=controller_settings(credentials.controller))) as controller:
        token = bridge.liveliness().declare_token(K.bridge)
        assert _reaches(controller, bridge, {"command", "hello"}) == {"command", "hello"}
        assert _reaches(bridge, controller, {"sensors", "status"}) == {"sensors", "status"}
        assert _sees_bridge_token(controller)
        token.undeclare()


LIVE_NAMES = NAMES + ("swap/command", "swap/hello", "view", "control")


def _answers_control(session) -> bool:
    """Whether a query from ``session`` to the run's control key gets the bridge's answer."""
    return any(reply.ok is not None for reply in session.get(K.control, timeout=2.0))


def test_the_swap_slot_publishes_only_its_command_and_hello_and_the_operator_only_asks_control():
    credentials = RunCredentials.new()
    endpoint = loopback_endpoint(free_tcp_port())

    def joined(c):
        return open_session(config=zenoh_config(connect=[endpoint], extra=controller_settings(c)))

    with _bridge(credentials, endpoint) as bridge, joined(credentials.swap) as swap, \
            joined(credentials.operator) as operator:
        queryable = bridge.declare_queryable(K.control, lambda query: query.reply(K.control, b"ok"))
        assert _reaches(swap, bridge, {"swap/command", "swap/hello"}, LIVE_NAMES) == {"swap/command", "swap/hello"}
        assert _reaches(bridge, swap, {"sensors", "status"}, LIVE_NAMES) == {"sensors", "status"}
        assert _reaches(operator, bridge, set(), LIVE_NAMES) == set()
        assert _reaches(bridge, operator, {"view", "status"}, LIVE_NAMES) == {"view", "status"}
        time.sleep(0.2)  # the queryable's declaration reaches the operator's session
        assert _answers_control(operator)
        assert not _answers_control(swap)
        queryable.undeclare()


def test_through_a_router_the_same_rules_hold_for_both_sides():
    """The multi-host set-up of session.py's docstring, on loopback: a router (zenohd's
    role; here a session in router mode) admits the two users and enforces
    ``access_control(run, {"controller": ..., "bridge": ...})``; both ends are its clients."""
    controller_c, bridge_c = new_credentials(), new_credentials(BRIDGE_USER)
    endpoint = loopback_endpoint(free_tcp_port())
    with dictionary_file(controller_c, bridge_c) as users:
        router = open_session(config=zenoh_config(listen=[endpoint], mode="router", extra={
            "transport/auth/usrpwd/dictionary_file": str(users),
            "access_control": access_control(RUN, {"controller": controller_c.user, "bridge": bridge_c.user})}))
    client = {"connect": [endpoint], "mode": "client"}
    with router, open_session(config=zenoh_config(**client, extra=credentials_settings(bridge_c))) as bridge, \
            open_session(config=zenoh_config(**client, extra=credentials_settings(controller_c))) as controller:
        with pytest.raises(zenoh.ZError):  # no credentials: refused by the router
            zenoh.open(zenoh_config(**client))
        token = bridge.liveliness().declare_token(K.bridge)
        assert _reaches(controller, bridge, {"command", "hello"}) == {"command", "hello"}
        assert _reaches(bridge, controller, {"sensors", "status"}) == {"sensors", "status"}
        assert _sees_bridge_token(controller)
        token.undeclare()


def _run_certificates(directory):
    """A certificate authority made for one run, and certificates it signs for the router
    (valid for 127.0.0.1), the bridge and the controller (common names "bridge" and
    "controller"), as the multi-host set-up in session.py makes them."""
    def openssl(*args):
        subprocess.run(["openssl", *args], cwd=directory, check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-days", "1",
            "-keyout", "ca.key", "-out", "ca.pem", "-subj", "/CN=hil-run-ca")
    for name in ("router", "bridge", "controller"):
        openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key",
                "-out", f"{name}.csr", "-subj", f"/CN={name}")
        (directory / f"{name}.ext").write_text("subjectAltName=IP:127.0.0.1\n")
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                "-days", "1", "-out", f"{name}.pem", "-extfile", f"{name}.ext")


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make certificates")
def test_through_a_tls_router_with_per_run_certificates_the_same_rules_hold(tmp_path):
    """The TLS variant of the router set-up: mutual TLS with certificates of a per-run CA,
    the access-control subjects by certificate common name; no certificate, no link."""
    _run_certificates(tmp_path)
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    tls = {"transport/link/tls/root_ca_certificate": str(tmp_path / "ca.pem"), "transport/link/tls/enable_mtls": True}

    def client(name):
        return {**tls, "transport/link/tls/connect_private_key": str(tmp_path / f"{name}.key"),
                "transport/link/tls/connect_certificate": str(tmp_path / f"{name}.pem")}

    router = open_session(config=zenoh_config(listen=[endpoint], mode="router", extra={
        **tls, "transport/link/tls/listen_private_key": str(tmp_path / "router.key"),
        "transport/link/tls/listen_certificate": str(tmp_path / "router.pem"),
        "access_control": access_control(RUN, {"controller": "controller", "bridge": "bridge"},
                                         subject="cert_common_names")}))
    with router, open_session(config=zenoh_config(connect=[endpoint], mode="client", extra=client("bridge"))) as bridge, \
            open_session(config=zenoh_config(connect=[endpoint], mode="client", extra=client("controller"))) as controller:
        with pytest.raises(zenoh.ZError):  # no client certificate: refused by the router
            zenoh.open(zenoh_config(connect=[endpoint], mode="client", extra={"transport/link/tls/root_ca_certificate":
                                                                              str(tmp_path / "ca.pem")}))
        token = bridge.liveliness().declare_token(K.bridge)
        assert _reaches(controller, bridge, {"command", "hello"}) == {"command", "hello"}
        assert _reaches(bridge, controller, {"sensors", "status"}) == {"sensors", "status"}
        assert _sees_bridge_token(controller)
        token.undeclare()


def test_the_rules_name_only_the_runs_keys():
    acl = access_control(RUN, {"controller": "controller"})
    assert acl["default_permission"] == "deny"
    keys_named = {k for rule in acl["rules"] for k in rule["key_exprs"]}
    assert keys_named == {K.sensors, K.command, K.hello, K.layout, K.status, K.bridge}
    puts = {rule["flows"][0]: rule["key_exprs"] for rule in acl["rules"] if rule["messages"] == ["put"]}
    assert puts == {"ingress": [K.command, K.hello], "egress": [K.sensors, K.layout, K.status]}
    assert acl["subjects"] == [{"id": "controller", "usernames": ["controller"]}]
    with pytest.raises(TransportConfigError):
        access_control("a/*", {"controller": "controller"})
