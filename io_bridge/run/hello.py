"""A controller's hello the bridge waits for: the run's first controller before tick 0, a
swap's new one before its shadow.  The bridge judges each hello (``Bridge.hello_verdict``);
the first that names the run's layout is kept, one refused (another protocol) or a start that
fails otherwise ends the wait with why."""

from __future__ import annotations

import threading


class AwaitedHello:
    """``ready`` is set once ``hello`` (its ControllerHello) came or ``failure`` says why it will
    not; :meth:`take` is called on zenoh's thread, :meth:`fail` from any."""

    def __init__(self):
        self.ready = threading.Event()
        self.hello = None
        self.failure = ""

    def take(self, hello, verdict: str) -> None:
        """A hello and the bridge's verdict on it: "ok" keeps it, "layout" (it named no layout
        or another: the layout went out again) waits on, anything else is why it is refused."""
        if self.ready.is_set() or verdict == "layout":
            return
        if verdict == "ok":
            self.hello = hello
        else:
            self.failure = verdict
        self.ready.set()

    def fail(self, why: str) -> None:
        """No hello will come (the process ended, the time ran out)."""
        if not self.ready.is_set():
            self.failure = why
            self.ready.set()
