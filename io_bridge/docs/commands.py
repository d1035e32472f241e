"""Every ``hil`` command and its arguments, walked from ``io_bridge.cli.parser()``: the
reference page of the commands, so that a new flag appears there without editing a page."""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the checkout, or site-packages for an installed copy


def _subcommands(p: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, help, parser) of each sub-command of ``p``, in the order they were added."""
    out = []
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            out += [(name, helps.get(name, ""), sub) for name, sub in action.choices.items()]
    return out


def _arguments(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in p._actions if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]


def _shown(value) -> str:
    """A default as the reader types it: a path inside the package relative to it."""
    if isinstance(value, str) and Path(value).is_absolute():
        try:
            return Path(value).relative_to(ROOT).as_posix()
        except ValueError:
            return value
    return str(value)


def _signature(a: argparse.Action) -> str:
    if not a.option_strings:
        name = a.metavar or a.dest
        return f"{name} ..." if a.nargs in ("+", "*") else name
    if a.nargs == 0:
        return ", ".join(a.option_strings)
    if a.metavar:
        value = a.metavar
    elif a.choices is not None:
        value = "{" + ",".join(str(c) for c in a.choices) + "}"
    else:
        value = a.dest.upper()
    return ", ".join(f"{o} {value}" for o in a.option_strings)


def _help(a: argparse.Action) -> str:
    text = (a.help or "").replace("%%", "%")
    notes = []
    if a.required and a.option_strings:
        notes.append("required")
    if a.option_strings and a.nargs != 0 and a.default not in (None, argparse.SUPPRESS) and "default" not in text:
        notes.append(f"default `{_shown(a.default)}`")
    if a.option_strings and isinstance(a, argparse._AppendAction):
        notes.append("may be given more than once")
    if not a.option_strings and a.choices is not None and not a.metavar:
        notes.append("one of " + ", ".join(f"`{c}`" for c in a.choices))
    tail = "; ".join(notes)
    return (text + (f" ({tail})" if tail and text else tail)).replace("|", "\\|")


def _commands(p: argparse.ArgumentParser, prefix: str):
    """(full command, help, parser) of every leaf command below ``p``, depth first."""
    for name, help_, sub in _subcommands(p):
        full = f"{prefix} {name}"
        if _subcommands(sub):
            yield from _commands(sub, full)
        else:
            yield full, help_ or sub.description or "", sub


def command_list(p: argparse.ArgumentParser | None = None) -> list[tuple[str, str]]:
    """(``hil sub-command``, one-line help) of every command."""
    return [(full, help_) for full, help_, _ in _commands(p or _parser(), "hil")]


def _parser() -> argparse.ArgumentParser:
    from io_bridge.cli import parser

    return parser()


def commands_markdown(p: argparse.ArgumentParser | None = None) -> str:
    """A summary table of every ``hil`` command, then a section per command (heading
    ``hil NAME``) with a table of its arguments."""
    commands = list(_commands(p or _parser(), "hil"))
    out = ["| command | what it does |", "|---|---|"]
    out += [f"| [`{full}`](#{full.replace(' ', '-')}) | {help_} |" for full, help_, _ in commands]
    for full, help_, sub in commands:
        out += ["", f"## {full}", "", help_[:1].upper() + help_[1:] + ".", "",
                "| argument | meaning |", "|---|---|"]
        out += [f"| `{_signature(a)}` | {_help(a)} |" for a in _arguments(sub)]
    return "\n".join(out) + "\n"
