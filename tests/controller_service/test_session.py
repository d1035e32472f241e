"""zenoh transport: loopback-only configs, and a real pub/sub exchange between two processes."""

import json
import os
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from testkit import ROOT

from controller_service.protocol import messages as wire
from controller_service.protocol import session as transport
from controller_service.protocol.keys import keys
from controller_service.protocol.session import (TransportConfigError, config_value, free_tcp_port,
                                                 loopback_endpoint, zenoh_config)



def test_keys_and_run_id():
    k = keys("stewart-pi_2026")
    assert (k.sensors, k.command, k.hello, k.status) == (
        "hil/stewart-pi_2026/sensors", "hil/stewart-pi_2026/command",
        "hil/stewart-pi_2026/hello", "hil/stewart-pi_2026/status")
    for bad in ["", "a/b", "a*", "run id", "x$", "ü", "a.b", "**", None]:
        with pytest.raises(TransportConfigError):
            keys(bad)


def test_config_is_loopback_only():
    port = free_tcp_port()
    ep = loopback_endpoint(port)
    cfg = zenoh_config(listen=[ep])
    # read back from zenoh's own JSON of the config
    scouting = json.loads(cfg.get_json("scouting"))
    assert scouting["multicast"]["enabled"] is False
    assert scouting["multicast"]["listen"] is False
    assert scouting["gossip"]["enabled"] is False
    assert config_value(cfg, "listen/endpoints") == [ep]
    assert config_value(cfg, "connect/endpoints") == []
    assert config_value(cfg, "mode") == "peer"
    transport.assert_loopback_only(cfg)
    # no endpoints given: listens on nothing (not zenoh's default tcp/[::]:0)
    cfg = zenoh_config()
    assert config_value(cfg, "listen/endpoints") == []
    transport.assert_loopback_only(cfg)


def test_zenoh_default_config_would_not_pass():
    import zenoh
    with pytest.raises(TransportConfigError):
        transport.assert_loopback_only(zenoh.Config())


@pytest.mark.parametrize("ep", ["tcp/0.0.0.0:7447", "tcp/192.168.1.2:7447", "tcp/[::]:0",
                                "udp/127.0.0.1:7447", "tcp/localhost:7447", "tcp/10.0.0.1:1",
                                "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "127.0.0.1:7447", "tls/10.0.0.1:7447",
                                "quic/127.0.0.1:7447"])
def test_non_loopback_endpoints_refused(ep):
    with pytest.raises(TransportConfigError):
        zenoh_config(listen=[ep])
    with pytest.raises(TransportConfigError):
        zenoh_config(connect=[ep])


def test_multi_host_is_explicit_opt_in():
    with pytest.raises(TransportConfigError):
        zenoh_config(mode="client", connect=["tcp/ROUTER:7447"])
    with pytest.raises(TransportConfigError):
        zenoh_config(mode="client", connect=["tls/ROUTER:7447"])
    assert config_value(zenoh_config(mode="client", connect=["tls/ROUTER:7447"], allow_remote=True),
                        "connect/endpoints") == ["tls/ROUTER:7447"]
    cfg = zenoh_config(mode="client", connect=["tcp/ROUTER:7447"], allow_remote=True)
    assert config_value(cfg, "mode") == "client"
    assert config_value(cfg, "connect/endpoints") == ["tcp/ROUTER:7447"]
    assert config_value(cfg, "scouting/multicast/enabled") is False
    with pytest.raises(TransportConfigError):
        zenoh_config(mode="client")  # a client needs somewhere to connect
    with pytest.raises(TransportConfigError):
        zenoh_config(mode="bogus")
    with pytest.raises(TransportConfigError):
        zenoh_config(extra={"scouting/multicast/enabled": True})
    cfg = zenoh_config(connect=[loopback_endpoint(7447)], extra={"connect/timeout_ms": 500})
    assert config_value(cfg, "connect/timeout_ms") == 500


# A separate process: listens on the given loopback port, answers every StewartCommand on
# the command key with a StewartSensors of the same seq on the sensors key, and exits when
# its stdin closes.
CHILD = textwrap.dedent("""
    import json, sys, threading
    from controller_service.protocol import messages as wire, session as transport
    from controller_service.protocol.keys import keys
    from controller_service.protocol.measurement import StewartMeasurement, to_sensors
    port, run_id = int(sys.argv[1]), sys.argv[2]
    cfg = transport.zenoh_config(listen=[transport.loopback_endpoint(port)])
    k = keys(run_id)
    session = transport.open_session(config=cfg)
    pub = session.declare_publisher(k.sensors)
    def on_command(sample):
        cmd = wire.decode(wire.StewartCommand, sample.payload.to_bytes())
        z = [0.0] * 6
        pub.put(wire.encode(to_sensors(StewartMeasurement(cmd.seq, cmd.seq * 1e-3, list(cmd.valve_voltage),
                                                          z, z, z, z, z, z, z, z, z))))
    sub = session.declare_subscriber(k.command, on_command)
    print("READY", cfg.get_json("scouting/multicast/enabled"),
          cfg.get_json("scouting/gossip/enabled"), cfg.get_json("listen/endpoints"), flush=True)
    sys.stdin.read()
    sub.undeclare(); pub.undeclare(); session.close()
    print("BYE", flush=True)
""")


def _socket_inodes(pid):
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _net_table(name):
    rows = []
    with open(f"/proc/net/{name}") as f:
        next(f)
        for line in f:
            parts = line.split()
            rows.append((parts[1], parts[2], parts[9]))  # local, remote, inode
    return rows


def test_pubsub_between_two_processes_on_loopback():
    port = free_tcp_port()
    run_id = "test-transport"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(port), run_id], cwd=ROOT,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        line = child.stdout.readline().split()
        assert line[:3] == ["READY", "false", "false"], line
        assert json.loads(line[3]) == [loopback_endpoint(port)]

        k = keys(run_id)
        cfg = zenoh_config(connect=[loopback_endpoint(port)])
        assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
        got = []
        arrived = threading.Event()

        def on_sensors(sample):
            got.append(wire.decode_sensors(sample.payload.to_bytes(), "stewart"))
            arrived.set()

        with transport.open_session(config=cfg) as session:
            sub = session.declare_subscriber(k.sensors, on_sensors)
            pub = session.declare_publisher(k.command)
            deadline = time.monotonic() + 10.0
            seq = 0
            # the child's subscription reaches us asynchronously: publish until answered
            while not arrived.wait(0.02):
                assert time.monotonic() < deadline, "no answer over zenoh within 10 s"
                seq += 1
                pub.put(wire.encode(wire.command("stewart", seq, [0.5, -0.5, 1, 2, 3, 4])))
            msg = got[0]
            assert 1 <= msg.seq <= seq and list(msg.leg_length) == [0.5, -0.5, 1, 2, 3, 4]

            # nothing but loopback TCP in either process, and no UDP at all (no multicast)
            for pid in (os.getpid(), child.pid):
                inodes = _socket_inodes(pid)
                assert not any(i in inodes for _, _, i in _net_table("udp") + _net_table("udp6"))
                assert not any(i in inodes for _, _, i in _net_table("tcp6"))
                mine = [(l, r) for l, r, i in _net_table("tcp") if i in inodes]
                assert mine, "no zenoh TCP socket found"
                for local, remote in mine:
                    assert local.startswith("0100007F:"), local  # 127.0.0.1
                    assert remote.startswith(("0100007F:", "00000000:")), remote
            sub.undeclare()
            pub.undeclare()
        child.stdin.close()
        assert child.stdout.readline().strip() == "BYE"
        assert child.wait(timeout=10) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
