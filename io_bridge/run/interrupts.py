"""SIGINT and SIGTERM during a run, taken as a flag.

While a run is on, the handler only records the signal: it never raises, so a signal that
arrives inside the log writer (or anywhere else) cannot leave a half-written record.  The
bridge looks at the flag between ticks and while it waits, and ends the run as an abort
does: valves to 0 V, the plant logged holding, the log finalised.
"""

from __future__ import annotations

import signal

TAKEN = (signal.SIGINT, signal.SIGTERM)
REASONS = {signal.SIGINT: "interrupted (Ctrl-C, SIGINT)", signal.SIGTERM: "terminated (SIGTERM)"}


class Interrupts:
    """A context in which SIGINT and SIGTERM set :attr:`reason` instead of acting; the
    handlers in place before are restored on exit."""

    def __init__(self):
        self.reason: str | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "Interrupts":
        for s in TAKEN:
            self._previous[s] = signal.signal(s, self._take)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _take(self, signum, frame) -> None:
        if self.reason is None:
            self.reason = REASONS[signum]
