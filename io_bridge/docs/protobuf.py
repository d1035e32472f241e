"""The messages of a ``.proto`` file with their comments, read from its text: what the
reference pages of the wire protocol and of the log show (``descriptor_pb2`` keeps no
comments, so the text is parsed here; the tests hold the result to the compiled modules).

Understood: the file's opening comment, ``message`` blocks (with the comment above each),
fields ``[repeated|optional] type name = N;`` with a trailing ``// comment`` (continued on
the lines below it at the same column), comment lines of their own inside a message (a
note), and ``enum`` blocks with their values.  That is all ``wire.proto`` and
``log.proto`` use.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

_FIELD = re.compile(r"^\s*(?:(repeated|optional)\s+)?([\w.]+)\s+(\w+)\s*=\s*(\d+)\s*;")
_VALUE = re.compile(r"^\s*(\w+)\s*=\s*(-?\d+)\s*;")
_OPEN = re.compile(r"^\s*(message|enum)\s+(\w+)\s*\{")


@dataclass
class ProtoField:
    name: str
    number: int
    type: str
    label: str = ""  # "repeated", "optional" or ""
    comment: str = ""


@dataclass
class ProtoEnum:
    name: str
    comment: str = ""
    values: list[ProtoField] = field(default_factory=list)  # type is unused


@dataclass
class ProtoMessage:
    name: str
    comment: str = ""
    fields: list[ProtoField] = field(default_factory=list)
    enums: list[ProtoEnum] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class ProtoFile:
    package: str
    header: str
    messages: list[ProtoMessage]


def _split(line: str) -> tuple[str, str, int]:
    """(code, comment, the comment's column) of one line."""
    at = line.find("//")
    if at < 0:
        return line, "", -1
    return line[:at], line[at + 2:].strip(), at


def parse_proto(text: str) -> ProtoFile:
    """The package, opening comment and messages of ``.proto`` source ``text``."""
    header: list[str] = []
    package, messages = "", []
    pending: list[str] = []  # comment lines of their own, waiting for what comes below them
    stack: list[ProtoMessage | ProtoEnum] = []
    last: ProtoField | None = None  # the field or value of the line above, if it had a comment
    last_column = -1

    def note() -> None:
        if pending and stack and isinstance(stack[-1], ProtoMessage):
            stack[-1].notes.append(" ".join(pending))
        pending.clear()

    for line in text.splitlines():
        code, comment, column = _split(line)
        if not code.strip():
            if not comment:
                note() if stack else None
                last = None
            elif last is not None and column == last_column:
                last.comment += " " + comment
            elif not package and not stack:
                header.append(comment)
            else:
                pending.append(comment)
                last = None
            continue
        last = None
        if m := re.match(r"^\s*package\s+([\w.]+)\s*;", code):
            package = m.group(1)
            pending.clear()
        elif re.match(r"^\s*syntax\s*=", code):
            pending.clear()
        elif m := _OPEN.match(code):
            kind, name = m.groups()
            block = ProtoMessage(name) if kind == "message" else ProtoEnum(name)
            block.comment = " ".join(pending)
            pending.clear()
            if isinstance(block, ProtoEnum) and stack and isinstance(stack[-1], ProtoMessage):
                stack[-1].enums.append(block)
            elif isinstance(block, ProtoMessage) and not stack:
                messages.append(block)
            else:
                raise ValueError(f"nested {kind} {name} is not understood here")
            stack.append(block)
        elif code.strip() == "}" and stack:
            note()
            stack.pop()
        elif stack and isinstance(stack[-1], ProtoMessage) and (m := _FIELD.match(code)):
            note()
            label, type_, name, number = m.groups()
            last, last_column = ProtoField(name, int(number), type_, label or "", comment), column
            stack[-1].fields.append(last)
        elif stack and isinstance(stack[-1], ProtoEnum) and (m := _VALUE.match(code)):
            last, last_column = ProtoField(m.group(1), int(m.group(2)), "", "", comment), column
            stack[-1].values.append(last)
        else:
            raise ValueError(f"cannot read this line of the .proto: {line.strip()!r}")
        if not comment:
            last = None
    return ProtoFile(package, "\n".join(header), messages)


def read_proto(path: str | Path) -> ProtoFile:
    return parse_proto(Path(path).read_text(encoding="utf-8"))


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _type(f: ProtoField, known: set[str], links: dict[str, str]) -> str:
    shown = f"{f.label} {f.type}".strip()
    if f.type in known:
        return f"{f.label} [{f.type}](#{f.type.lower()})".strip()
    if f.type in links:
        return f"{f.label} [{f.type}]({links[f.type]})".strip()
    return f"`{shown}`"


def messages_markdown(proto: ProtoFile, level: int = 3, links: dict[str, str] | None = None) -> str:
    """Each message as a heading (its anchor is its name in lower case), its comment, and a
    table of its fields; a field of a message type links to it (``links``: types of other
    pages, name -> URL)."""
    known = {m.name for m in proto.messages}
    out: list[str] = []
    for message in proto.messages:
        out += [f"{'#' * level} {message.name}", ""]
        if message.comment:
            out += [message.comment, ""]
        out += ["| field | number | type | meaning |", "|---|---|---|---|"]
        out += [f"| `{f.name}` | {f.number} | {_type(f, known, links or {})} | {_cell(f.comment)} |"
                for f in message.fields]
        out.append("")
        for note in message.notes:
            out += [f"Note: {note}", ""]
        for enum in message.enums:
            out += [f"`{message.name}.{enum.name}`" + (f": {enum.comment}" if enum.comment else "") + ":", "",
                    "| value | number | meaning |", "|---|---|---|"]
            out += [f"| `{v.name}` | {v.number} | {_cell(v.comment)} |" for v in enum.values]
            out.append("")
    return "\n".join(out)
