"""``interrupt_run.py [--group] [--controller] FUNCTION CALL SIGNAL HIL_ARGS...``: run ``hil
HIL_ARGS`` in this process, as the ``hil`` command does, and send SIGNAL (INT, TERM or KILL)
at the CALL-th call of FUNCTION: a dotted name (``module.Class.method``, e.g.
``mcap.data_stream.RecordBuilder.finish_record``, or ``os.fsync``), or ``import:MODULE``, at the
moment MODULE starts to be imported (its CALL-th lookup; 1 for a module imported once).

The signal goes to this process, or with ``--group`` to its whole process group, as a
terminal's Ctrl-C does (the caller starts this in a process group of its own).  With
``--controller`` the hook is set in the run's controller process instead: the run starts its
controller as ``interrupt_run.py --serve-controller ...``, which sets the hook and then runs
``python -m controller_service`` in that process.

The function is wrapped so that the signal is sent at its entry: where it lands depends on the
call count only, never on timing, so each case is repeatable."""

import functools
import importlib
import importlib.abc
import os
import runpy
import signal
import sys


def resolve(dotted: str):
    """(owner, attribute name) of the function named ``dotted``: the longest importable module,
    then attributes (a class's ``__private`` method by its mangled name, ``__init__`` as it is)."""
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
        private = last.startswith("__") and not last.endswith("__") and isinstance(owner, type)
        return owner, f"_{owner.__name__}{last}" if private else last
    raise ImportError(dotted)


def sender(signum: int, group: bool):
    """A function that sends ``signum`` to this process, or to its process group."""
    return (lambda: os.killpg(0, signum)) if group else (lambda: os.kill(os.getpid(), signum))


def arm(owner, name: str, call: int, send) -> None:
    """Wrap ``owner.name`` so that its ``call``-th call first calls ``send()``."""
    original = getattr(owner, name)
    seen = 0

    @functools.wraps(original)
    def counted(*args, **kwargs):
        nonlocal seen
        seen += 1
        if seen == call:
            send()
        return original(*args, **kwargs)

    setattr(owner, name, counted)


class AtImport(importlib.abc.MetaPathFinder):
    """First on sys.meta_path: calls ``send()`` when ``module`` is looked up for the
    ``call``-th time, before it is loaded; then leaves the import to the other finders."""

    def __init__(self, module: str, call: int, send):
        self.module, self.call, self.send, self.seen = module, call, send, 0

    def find_spec(self, name, path=None, target=None):
        if name == self.module:
            self.seen += 1
            if self.seen == self.call:
                self.send()
        return None


def set_hook(target: str, call: int, send) -> None:
    if target.startswith("import:"):
        sys.meta_path.insert(0, AtImport(target.removeprefix("import:"), call, send))
    else:
        arm(*resolve(target), call, send)


def hook_the_controller(hook: list[str]) -> None:
    """The run's controller process starts as ``interrupt_run.py --serve-controller HOOK
    -m controller_service ARGS...``, with the same interpreter and arguments as without."""
    import io_bridge.run.launch as launch
    from io_bridge.run.controller import ControllerProcess, controller_command

    def command(*args):
        python, *rest = controller_command(*args)
        return [python, __file__, "--serve-controller", *hook, *rest]

    class HookedController(ControllerProcess):
        def __init__(self):
            super().__init__(command)

    launch.ControllerProcess = HookedController


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[0] == "--serve-controller":  # in the controller process: hook, then the controller
        group = args[1] == "--group"
        target, call, name, dash_m, module, *rest = args[1 + group:]
        assert (dash_m, module) == ("-m", "controller_service"), args
        set_hook(target, int(call), sender(getattr(signal, f"SIG{name}"), group))
        sys.argv = [module, *rest]
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        sys.exit(0)
    # SIGINT as a terminal's foreground job has it, whatever this process inherited (a runner
    # started in the background of a shell has it ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    flags = []
    while args[0] in ("--group", "--controller"):
        flags.append(args.pop(0))
    target, call, name, *hil_args = args
    if "--controller" in flags:
        hook_the_controller(["--group"] * ("--group" in flags) + [target, call, name])
    else:
        set_hook(target, int(call), sender(getattr(signal, f"SIG{name}"), "--group" in flags))
    from io_bridge.cli import command

    sys.argv = ["hil", *hil_args]
    command()
