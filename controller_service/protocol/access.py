"""Who may join a run's link, and what each side may publish on it: zenoh's own
authentication and access control, configured per run.

Authentication: zenoh's user/password (``transport/auth/usrpwd``).  Every run has its own
:class:`Credentials` (a random password, :func:`new_credentials`).  The bridge's session
admits only a peer that proves it knows them (an HMAC of a nonce the bridge draws; the
password never crosses the link); any other connection is refused during the handshake, so
it can neither read nor publish anything.  The bridge hands the credentials to its
controller on the controller's stdin, as one JSON line (:func:`dump_credentials`,
:func:`load_credentials`), never on the command line, which every user of the host can
read with ``ps``; the run id and port on that command line say nothing about them.

Access control: zenoh's ``access_control`` (:func:`access_control`) lets each role do its
part of ``wire.proto`` and nothing else (:data:`ROLES`): the controller publishes command and
hello, subscribes to sensors, layout and status and watches the bridge's liveliness token; the bridge
publishes sensors, layout and status, subscribes to command and hello and holds the token.  Every
other message is denied, and a subject is an authenticated username.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping

from .keys import keys
from .session import TransportConfigError

CONTROLLER_USER = "controller"
SWAP_USER = "swap"  # a controller started beside the running one, to take over (a swap)
OPERATOR_USER = "operator"  # hil tune, hil swap, hil status, the live view: a holder of the run's credentials
BRIDGE_USER = "bridge"  # only a router set-up authenticates the bridge too (see session.py)


@dataclass(frozen=True)
class Role:
    """What one side of the link does with the run's keys (names of :class:`keys.Keys` fields)."""

    publishes: tuple[str, ...]
    subscribes: tuple[str, ...]
    tokens: tuple[str, ...] = ()   # liveliness tokens it declares
    watches: tuple[str, ...] = ()  # liveliness tokens it subscribes to
    queries: tuple[str, ...] = ()  # keys it sends queries to (and is sent their replies on)


#: wire.proto's "who publishes what", as zenoh's access control enforces it
ROLES: dict[str, Role] = {
    "controller": Role(publishes=("command", "hello"), subscribes=("sensors", "layout", "status"), watches=("bridge",)),
    "swap": Role(publishes=("command_swap", "hello_swap"), subscribes=("sensors", "layout", "status"),
                 watches=("bridge",)),
    "operator": Role(publishes=(), subscribes=("view", "status", "layout"), watches=("bridge",), queries=("control",)),
    "bridge": Role(publishes=("sensors", "layout", "status", "view"),
                   subscribes=("command", "hello", "command_swap", "hello_swap"), tokens=("bridge",)),
}


@dataclass(frozen=True)
class Credentials:
    """A user and password of zenoh's user/password authentication."""

    user: str
    password: str

    def __repr__(self) -> str:  # never print the password
        return f"Credentials(user={self.user!r}, password=<hidden>)"


def new_credentials(user: str = CONTROLLER_USER) -> Credentials:
    """Fresh credentials for one run: ``user`` and a random 256-bit password."""
    return Credentials(user, secrets.token_urlsafe(32))


def dump_credentials(credentials: Credentials) -> str:
    """The credentials as the one JSON line a controller reads: ``{"user": ..., "password": ...}``."""
    return json.dumps({"user": credentials.user, "password": credentials.password}) + "\n"


def parse_credentials(text: str, source: str = "stdin") -> Credentials:
    """Credentials from their JSON (see :func:`dump_credentials`); a clear error otherwise."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TransportConfigError(f"credentials from {source}: not JSON ({exc})") from None
    if (not isinstance(data, dict) or set(data) != {"user", "password"}
            or not all(isinstance(v, str) and v and ":" not in v and v.strip() == v for v in data.values())):
        raise TransportConfigError(f'credentials from {source}: expected {{"user": "...", "password": "..."}} '
                                   "with non-empty strings, no ':' and no surrounding blanks")
    return Credentials(data["user"], data["password"])


def load_credentials(source: str) -> Credentials:
    """The controller's credentials from ``source``: "-" reads them from stdin (how ``hil run``
    hands them over); otherwise a file that only its owner may read (mode 0600 or stricter)."""
    if source == "-":
        if sys.stdin is None or sys.stdin.isatty():
            raise TransportConfigError("credentials are read from stdin (as hil run passes them), or give "
                                       "--credentials FILE")
        return parse_credentials(sys.stdin.read())
    try:
        mode = os.stat(source).st_mode
        if stat.S_IMODE(mode) & 0o077:
            raise TransportConfigError(f"credentials file {source} is readable by others "
                                       f"(mode {stat.S_IMODE(mode):o}): chmod 600 it")
        return parse_credentials(Path(source).read_text(), source)
    except OSError as exc:
        raise TransportConfigError(f"credentials file {source}: {exc.strerror}") from None


def credentials_settings(credentials: Credentials) -> dict[str, str]:
    """zenoh settings (for ``zenoh_config(extra=...)``) of a session that authenticates with them."""
    return {"transport/auth/usrpwd/user": credentials.user,
            "transport/auth/usrpwd/password": credentials.password}


@contextmanager
def dictionary_file(*credentials: Credentials) -> Iterator[Path]:
    """A user/password dictionary file (``user:password`` lines, mode 0600, in a private
    directory) for as long as the block runs: zenoh reads it once, when the session opens."""
    with tempfile.TemporaryDirectory(prefix="hil-link-") as private:  # mode 0700
        path = Path(private) / "users"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write("".join(f"{c.user}:{c.password}\n" for c in credentials))
        yield path


def access_control(run_id: str, users: Mapping[str, str], subject: str = "usernames") -> dict:
    """zenoh's ``access_control`` for run ``run_id``: each role of ``users`` (role -> the
    name it authenticates as) may do what :data:`ROLES` says, on the run's keys only;
    everything else is denied.  ``subject``: what the names are, "usernames" (user/password)
    or "cert_common_names" (TLS client certificates).

    On the bridge's own session (one host) only the controller is a remote subject:
    ``{"controller": user}``.  A router between hosts holds both: ``{"controller": ...,
    "bridge": ...}``.  Ingress rules cover what a subject sends, egress rules what it is sent.
    """
    k = keys(run_id)
    rules, policies, subjects = [], [], []
    for role, user in users.items():
        r = ROLES[role]
        mine = [
            ("put", "ingress", r.publishes), ("declare_subscriber", "ingress", r.subscribes),
            ("liveliness_token", "ingress", r.tokens),
            ("declare_liveliness_subscriber", "ingress", r.watches),
            ("put", "egress", r.subscribes), ("declare_subscriber", "egress", r.publishes),
            ("liveliness_token", "egress", r.watches),
            ("query", "ingress", r.queries), ("reply", "egress", r.queries),
            ("declare_queryable", "egress", r.queries),
        ]
        ids = []
        for message, flow, names in mine:
            if names:
                ids.append(f"{role}-{flow}-{message}")
                rules.append({"id": ids[-1], "messages": [message], "flows": [flow], "permission": "allow",
                              "key_exprs": [getattr(k, name) for name in names]})
        subjects.append({"id": role, subject: [user]})
        policies.append({"id": role, "rules": ids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


@dataclass(frozen=True)
class RunCredentials:
    """Every credential of one run: its controller's, the swap slot's and the operator's."""

    controller: Credentials
    swap: Credentials
    operator: Credentials

    @classmethod
    def new(cls) -> "RunCredentials":
        return cls(new_credentials(CONTROLLER_USER), new_credentials(SWAP_USER), new_credentials(OPERATOR_USER))

    def all(self) -> tuple[Credentials, ...]:
        return self.controller, self.swap, self.operator


def bridge_settings(run_id: str, credentials: RunCredentials, dictionary: Path) -> dict:
    """zenoh settings of the bridge's listening session: only a peer with one of the run's
    ``credentials`` (listed in ``dictionary``, see :func:`dictionary_file`) gets in, and it may
    act only as that role: the run's controller, the swap slot's, or the operator."""
    users = {"controller": credentials.controller.user, "swap": credentials.swap.user,
             "operator": credentials.operator.user}
    return {"transport/auth/usrpwd/dictionary_file": str(dictionary), "access_control": access_control(run_id, users)}


def controller_settings(credentials: Credentials) -> dict:
    """zenoh settings of a controller's session: authenticate with ``credentials``, and fail
    at once when the bridge refuses them (a peer would otherwise retry, in the background or,
    told to fail, forever)."""
    return {**credentials_settings(credentials), "connect/exit_on_failure": True, "connect/timeout_ms": 0}


__all__ = [
    "CONTROLLER_USER", "SWAP_USER", "OPERATOR_USER", "BRIDGE_USER", "ROLES", "Role", "Credentials", "RunCredentials",
    "new_credentials", "dump_credentials",
    "parse_credentials", "load_credentials", "credentials_settings", "dictionary_file", "access_control",
    "bridge_settings", "controller_settings",
]
