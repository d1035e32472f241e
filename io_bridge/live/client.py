"""A live run, driven from another process: ``connect(run_id)`` gives a :class:`LiveRun` to
tune, swap, read the status of and watch, with the operator's credentials the run left for its
user (``registry.py``).  ``hil tune``, ``hil swap`` and ``hil status`` are this API::

    from io_bridge.live.client import connect

    with connect("stewart_pi_traj1_ideal-20261224T101500Z") as run:
        print(run.status()["tick"])
        for change in run.tune({"controller.parameters.kp": 600}):
            print(change)  # Change(key='controller.parameters.kp', old='500', new='600', tick=4210)
        run.swap("stewart-ct")
        with run.watch("web") as view:  # rerun's web viewer, at view.url
            view.wait()

Each call waits for the tick boundary that applies it and returns what it did, or raises
:class:`LiveError` with one line naming what could not be done (nothing changed then).
"""

from __future__ import annotations

import json
from typing import Any, Iterable, Mapping, NamedTuple

import zenoh

from controller_service.protocol import messages
from controller_service.protocol.access import controller_settings
from controller_service.protocol.keys import keys
from controller_service.protocol.session import open_session, zenoh_config
from io_bridge.config.toml import parse_value
from io_bridge.errors import HilError
from io_bridge.live.registry import RunAccess, lookup

#: s a request may wait for its answer: a tune's tick boundary comes within a tick, a swap's
#: takes its process start, shadow and blend
TUNE_TIMEOUT = 15.0
SWAP_TIMEOUT = 120.0


class LiveError(HilError):
    """A live request that could not be done; nothing changed."""


class Change(NamedTuple):
    """A change a live run made: ``key``, values before and after (TOML literals), and the tick
    it took effect at."""

    key: str
    old: str
    new: str
    tick: int


def settings_of(settings: Mapping[str, Any] | Iterable[str]) -> list[tuple[str, Any]]:
    """(key, value) pairs of a mapping, or of ``KEY=VALUE`` strings (values TOML literals, as
    ``hil run --set`` takes them)."""
    if isinstance(settings, Mapping):
        return list(settings.items())
    out = []
    for item in settings:
        key, sep, text = str(item).partition("=")
        if not sep or not key.strip() or not text.strip():
            raise LiveError(f"{item!r}: a setting looks like KEY=VALUE, e.g. controller.parameters.kp=600")
        out.append((key.strip(), parse_value(text)))
    return out


class LiveRun:
    """A live run reached through its access (``registry.lookup``); a context manager."""

    def __init__(self, access: RunAccess):
        self.access = access
        self.run_id = access.run_id
        self.keys = keys(access.run_id)
        try:  # an operator joins like a controller: with the run's credentials, failing at once if refused
            self.session = open_session(config=zenoh_config(connect=[access.endpoint],
                                                            extra=controller_settings(access.credentials)))
        except zenoh.ZError as exc:
            raise LiveError(f"run {access.run_id}: the bridge at {access.endpoint} refused the link or is "
                            f"not there ({exc})") from None

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> "LiveRun":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _ask(self, request, timeout: float):
        replies = self.session.get(self.keys.control, payload=request.SerializeToString(), timeout=timeout)
        for reply in replies:
            if reply.ok is None:
                continue
            answer = messages.decode(messages.ControlReply, reply.ok.payload.to_bytes())
            if not answer.ok:
                raise LiveError(answer.error)
            return answer
        raise LiveError(f"run {self.run_id}: no answer within {timeout:g} s (the run ended, or refused the request)")

    def tune(self, settings: Mapping[str, Any] | Iterable[str], timeout: float = TUNE_TIMEOUT) -> list[Change]:
        """Change ``settings`` ({key: value}, or ``KEY=VALUE`` strings) at the next tick boundary,
        all or none; the changes made."""
        pairs = settings_of(settings)
        request = messages.ControlRequest(set=[messages.Setting(key=k, value_json=json.dumps(v)) for k, v in pairs])
        answer = self._ask(request, timeout)
        return [Change(c.key, c.old, c.new, c.tick) for c in answer.changes]

    def swap(self, controller: str, parameters: Mapping[str, Any] | None = None, shadow_ticks: int = 0,
             blend_ticks: int = 0, timeout: float = SWAP_TIMEOUT) -> str:
        """Swap to ``controller`` (a registered name or module:Class) with ``parameters``, after
        ``shadow_ticks`` in shadow, blended in over ``blend_ticks`` (0: the defaults); returns
        once it is in control alone, with what happened."""
        request = messages.ControlRequest(swap=messages.Swap(
            controller=controller, parameters_json=json.dumps(dict(parameters or {})),
            shadow_ticks=shadow_ticks, blend_ticks=blend_ticks))
        answer = self._ask(request, timeout)
        return json.loads(answer.status_json)["swap"]

    def status(self, timeout: float = TUNE_TIMEOUT) -> dict:
        """The run's tick, time, counters (late, missing, ... commands), controller, a swap under
        way, and every tunable value (key -> value)."""
        return json.loads(self._ask(messages.ControlRequest(status=True), timeout).status_json)

    def watch(self, mode: str | None = None):
        """Watch the run in rerun, ``spawn`` or ``web`` (None: spawn with a display, else web):
        the :class:`io_bridge.live.view.Watch` of ``view.watch``, a context manager of its own."""
        from io_bridge.live.view import watch

        return watch(self.access, mode)


def connect(run_id: str) -> LiveRun:
    """The live run ``run_id`` of this user on this machine (LiveError when there is none)."""
    try:
        return LiveRun(lookup(run_id))
    except LiveError:
        raise
    except HilError as exc:
        raise LiveError(str(exc)) from None
