"""The key space of a run: every message of run ``<run_id>`` travels under ``hil/<run_id>/``
(see ``wire.proto`` for who publishes what on each key)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from .session import TransportConfigError

_RUN_ID_RE = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run (see wire.proto for who publishes what)."""

    run_id: str
    sensors: str   # bridge -> controller, the layout's sensors message
    command: str   # controller -> bridge, the layout's command message
    hello: str     # controller -> bridge, ControllerHello
    layout: str    # bridge -> controller, ChannelLayout
    command_swap: str  # the swap slot's controller -> bridge: a controller started beside the running one
    hello_swap: str    # the swap slot's ControllerHello
    control: str   # operator -> bridge, a query: ControlRequest, answered with a ControlReply
    view: str      # bridge -> operator, ViewFrame: a run's records, a few times a second
    status: str    # bridge -> controller, BridgeStatus
    bridge: str    # the bridge's liveliness token: there while the bridge's session lives


def validate_run_id(run_id: str) -> str:
    """Return ``run_id`` if it is letters, digits, '-' and '_' only, else raise."""
    if not isinstance(run_id, str) or not _RUN_ID_RE.match(run_id):
        raise TransportConfigError(
            f"invalid run id {run_id!r}: use letters, digits, '-' and '_' only (non-empty)"
        )
    return run_id


def keys(run_id: str) -> Keys:
    """Key expressions ``hil/<run_id>/{sensors,command,hello,layout,status,bridge,control,view}`` and
    the swap slot's ``hil/<run_id>/swap/{command,hello}``."""
    validate_run_id(run_id)
    base = f"hil/{run_id}"
    return Keys(run_id=run_id, sensors=f"{base}/sensors", command=f"{base}/command",
                hello=f"{base}/hello", layout=f"{base}/layout", status=f"{base}/status",
                bridge=f"{base}/bridge", command_swap=f"{base}/swap/command", hello_swap=f"{base}/swap/hello",
                control=f"{base}/control", view=f"{base}/view")
