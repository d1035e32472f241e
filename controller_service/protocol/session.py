"""Zenoh sessions of the bridge <-> controller link, loopback only by default.

Defaults (every one of them loopback only)
------------------------------------------
:func:`zenoh_config` builds a :class:`zenoh.Config` that

- disables multicast scouting (no UDP multicast to 224.0.0.224:7446, no scouting listener),
- disables gossip scouting, so a session never learns about, nor auto-connects to, a peer
  it was not told about,
- listens and connects only on the endpoints given, each of which must be
  ``tcp/127.0.0.1:<port>`` (or ``tls/127.0.0.1:<port>``); with none given it listens on nothing (zenoh's own default
  would be ``tcp/[::]:0``, every interface),
- keeps the admin space off.

A single-host run: the bridge listens on a free loopback port and admits only its own
controller, authenticated with the run's fresh credentials, which reach the controller on
its stdin, and allowed by zenoh's access control to publish only command and hello
(``access.py``; ``io_bridge.run.controller`` does this)::

    credentials = RunCredentials.new()  # the controller's, the swap slot's, the operator's
    with dictionary_file(*credentials.all()) as users:  # zenoh reads it as the session opens
        bridge = open_session(config=zenoh_config(listen=[endpoint],
                                                  extra=bridge_settings(run_id, credentials, users)))
    ctrl = open_session(config=zenoh_config(connect=[endpoint], extra=controller_settings(credentials.controller)))

Multi-host configuration (documented, never a default)
------------------------------------------------------
To run a controller on another machine, put a zenoh router (``zenohd``) between the hosts,
make both ends clients of it, and give the router the same rules: the router authenticates
both ends and enforces :func:`access.access_control` for both roles.  ``hil run`` itself only
makes single-host runs; this is the recipe for a deployment across hosts, and
``tests/controller_service/test_access.py`` runs it on loopback, a router-mode session
standing in for ``zenohd``.

1. Per run, make a certificate authority and, signed by it, a certificate for the router
   (its address in subjectAltName), one with common name ``bridge`` and one with common
   name ``controller`` (``openssl req -x509 ...``, then ``openssl x509 -req ...``; the
   test's ``_run_certificates`` shows the commands).  Each host gets the CA certificate
   and its own key and certificate, readable by its owner only.
2. The router's configuration (``zenohd -c router.json5``): mode ``router``, scouting off,
   ``listen/endpoints: ["tls/ROUTER:7447"]``, ``transport/link/tls``: ``root_ca_certificate``,
   ``listen_private_key``, ``listen_certificate`` and ``enable_mtls: true``, and as
   ``access_control`` the output of::

       access_control(run_id, {"controller": "controller", "bridge": "bridge"},
                      subject="cert_common_names")

   (the controller may publish command and hello, subscribe to sensors and status and watch
   the bridge's token; the bridge may publish sensors and status, subscribe to command and
   hello and hold the token; anything else is denied, and a client without a certificate of
   the run's CA gets no link at all).
3. Each end, a client of the router::

       tls = {"transport/link/tls/root_ca_certificate": "ca.pem",
              "transport/link/tls/enable_mtls": True,
              "transport/link/tls/connect_private_key": "controller.key",
              "transport/link/tls/connect_certificate": "controller.pem"}
       cfg = zenoh_config(mode="client", connect=["tls/ROUTER:7447"], allow_remote=True, extra=tls)
       session = open_session(config=cfg)

Without TLS (a trusted network only: user/password alone does not encrypt the traffic), the
router takes ``transport/auth/usrpwd/dictionary_file`` with both users' credentials and
``access_control(run_id, {"controller": ..., "bridge": ...})``; each end passes its own
:func:`access.credentials_settings` and connects to ``tcp/ROUTER:7447``.
``allow_remote=True`` is the explicit opt-in that lets a non-loopback endpoint through;
nothing in the project passes it by default.  Latency then includes the network and the
router's hop, so realtime runs across hosts will see more late ticks than a loopback run.

All traffic of one run lives under ``hil/<run_id>/``: see ``keys.py``.
"""

from __future__ import annotations

import json
import re
import socket
from typing import Any, Iterable, Mapping

import zenoh

LOOPBACK = "127.0.0.1"
_ENDPOINT_RE = re.compile(r"^(tcp|tls)/(?P<host>[^:/\s]+|\[[0-9A-Fa-f:.]+\]):(?P<port>\d{1,5})$")
MODES = ("peer", "client", "router")


class TransportConfigError(ValueError):
    """An endpoint, mode or run id that the transport refuses."""


# --------------------------------------------------------------------------- endpoints

def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port that is free on ``host`` (loopback) right now.

    The port is found by binding to port 0 and closing again, so another process could in
    principle take it before zenoh binds; on a quiet test machine that does not happen.
    """
    if host != LOOPBACK:
        raise TransportConfigError(f"free_tcp_port only looks on {LOOPBACK}, not {host!r}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    if not (0 < int(port) < 65536):
        raise TransportConfigError(f"invalid TCP port {port!r}")
    return f"tcp/{LOOPBACK}:{int(port)}"


def check_endpoint(endpoint: str, *, allow_remote: bool = False, any_port: bool = False) -> str:
    """Validate a zenoh endpoint: ``tcp/127.0.0.1:<port>`` (or ``tls/...``, see the
    multi-host set-up) unless ``allow_remote``; port 0 ("a free port, chosen before
    listening") only with ``any_port``."""
    m = _ENDPOINT_RE.match(endpoint) if isinstance(endpoint, str) else None
    if not m:
        raise TransportConfigError(
            f"invalid zenoh endpoint {endpoint!r}: expected tcp/<host>:<port> or tls/<host>:<port>, "
            f"e.g. {loopback_endpoint(7447)}"
        )
    port = int(m.group("port"))
    if not ((0 if any_port else 1) <= port < 65536):
        raise TransportConfigError(f"invalid port in zenoh endpoint {endpoint!r}")
    if m.group("host") != LOOPBACK and not allow_remote:
        raise TransportConfigError(
            f"zenoh endpoint {endpoint!r} is not on {LOOPBACK}: only loopback endpoints are "
            "allowed by default (pass allow_remote=True for a documented multi-host setup)"
        )
    return endpoint


# --------------------------------------------------------------------------- config / session

def zenoh_config(
    listen: Iterable[str] | None = None,
    connect: Iterable[str] | None = None,
    mode: str = "peer",
    *,
    allow_remote: bool = False,
    extra: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh configuration with no scouting and only the given TCP endpoints.

    ``listen``/``connect``: lists of ``tcp/127.0.0.1:<port>`` endpoints (others raise
    :class:`TransportConfigError` unless ``allow_remote``).  ``mode``: "peer" (default),
    "client" (needs ``connect``) or "router".  ``extra``: further ``{json_path: value}``
    settings inserted last (values JSON-encoded), e.g. ``{"connect/timeout_ms": 2000}``;
    they cannot re-enable scouting.
    """
    if mode not in MODES:
        raise TransportConfigError(f"invalid zenoh mode {mode!r}: one of {', '.join(MODES)}")
    listen_eps = [check_endpoint(e, allow_remote=allow_remote) for e in (listen or [])]
    connect_eps = [check_endpoint(e, allow_remote=allow_remote) for e in (connect or [])]
    if mode == "client" and not connect_eps:
        raise TransportConfigError("zenoh client mode needs at least one connect endpoint")
    if mode == "client" and listen_eps:
        raise TransportConfigError("zenoh client mode does not listen: give connect only")

    cfg = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": mode,
        "listen/endpoints": listen_eps,
        "connect/endpoints": connect_eps,
        "scouting/multicast/enabled": False,
        "scouting/multicast/listen": False,
        "scouting/multicast/autoconnect": {"router": [], "peer": [], "client": []},
        "scouting/gossip/enabled": False,
        "scouting/gossip/multihop": False,
        "scouting/gossip/autoconnect": {"router": [], "peer": []},
        "adminspace/enabled": False,
    }
    for key, value in (extra or {}).items():
        if key.startswith("scouting"):
            raise TransportConfigError(f"refusing to override {key!r}: scouting stays off")
        if key.startswith(("listen/", "connect/")) and key.endswith("endpoints"):
            eps = value if isinstance(value, list) else [value]
            for e in eps:
                check_endpoint(e, allow_remote=allow_remote)
        settings[key] = value
    for key, value in settings.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def config_value(cfg: zenoh.Config, key: str) -> Any:
    """Read a setting back from a zenoh.Config, decoded from its JSON."""
    return json.loads(cfg.get_json(key))


def assert_loopback_only(cfg: zenoh.Config) -> None:
    """Raise :class:`TransportConfigError` unless ``cfg`` has scouting off and only
    loopback endpoints (checks the config as zenoh itself holds it)."""
    if config_value(cfg, "scouting/multicast/enabled") is not False:
        raise TransportConfigError("multicast scouting is not disabled")
    if config_value(cfg, "scouting/gossip/enabled") is not False:
        raise TransportConfigError("gossip scouting is not disabled")
    for section in ("listen", "connect"):
        eps = config_value(cfg, f"{section}/endpoints")
        if isinstance(eps, dict):  # zenoh's per-mode default: never what zenoh_config sets
            raise TransportConfigError(f"{section} endpoints are zenoh's defaults: {eps}")
        for e in eps:
            check_endpoint(e)


def open_session(
    listen: Iterable[str] | None = None,
    connect: Iterable[str] | None = None,
    mode: str = "peer",
    *,
    config: zenoh.Config | None = None,
) -> zenoh.Session:
    """Open a zenoh session: ``config`` if given, else :func:`zenoh_config` of the rest.

    A config built here is loopback only; a ``config`` passed in is used as is (that is how
    the multi-host setup gets through).
    """
    cfg = config if config is not None else zenoh_config(listen, connect, mode)
    return zenoh.open(cfg)


__all__ = [
    "TransportConfigError", "LOOPBACK", "free_tcp_port",
    "loopback_endpoint", "check_endpoint", "zenoh_config", "config_value",
    "assert_loopback_only", "open_session",
]
