"""``interrupt_run.py FUNCTION CALL SIGNAL HIL_ARGS...``: run ``hil HIL_ARGS`` in this process and
send this process SIGNAL (INT, TERM or KILL) at the CALL-th call of FUNCTION, a dotted name
(``module.Class.method``, e.g. ``mcap.data_stream.RecordBuilder.finish_record``) or ``os.fsync``.

The function is wrapped in this process so that the signal is sent at its entry: where it
lands depends on the call count only, never on timing, so each case is repeatable."""

import functools
import importlib
import os
import signal
import sys

from io_bridge.cli import main


def resolve(dotted: str):
    """(owner, attribute name) of the function named ``dotted``: the longest importable module,
    then attributes (a class's ``__private`` method by its mangled name)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            owner = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        names = parts[i:]
        for name in names[:-1]:
            owner = getattr(owner, name)
        last = names[-1]
        return owner, f"_{owner.__name__}{last}" if last.startswith("__") and isinstance(owner, type) else last
    raise ImportError(dotted)


def arm(owner, name: str, call: int, signum: int) -> None:
    """Wrap ``owner.name`` so that its ``call``-th call first sends ``signum`` to this process."""
    original = getattr(owner, name)
    seen = 0

    @functools.wraps(original)
    def counted(*args, **kwargs):
        nonlocal seen
        seen += 1
        if seen == call:
            os.kill(os.getpid(), signum)
        return original(*args, **kwargs)

    setattr(owner, name, counted)


if __name__ == "__main__":
    target, call, name = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    arm(*resolve(target), call, getattr(signal, f"SIG{name}"))
    sys.exit(main(sys.argv[4:]))
