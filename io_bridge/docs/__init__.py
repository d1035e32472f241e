"""The generated parts of the documentation site.  A page in ``docs/`` holds a marker
``<!-- hil-reference: NAME -->`` on a line of its own, and the site's MkDocs hook
(``docs/hooks/reference.py``) puts :data:`SECTIONS` ``[NAME]()`` in its place: the
configuration keys from the schema, the commands from the ``hil`` parser, the wire protocol
and the log's messages from their ``.proto`` files, the log's topics from
``io_bridge.log.topics``.  So a new key, flag, field or topic appears in the docs without
editing a page."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

from io_bridge.config.docs import (channel_keys_markdown, fault_and_check_keys_markdown, schedule_keys_markdown,
                                   schema_markdown)
from io_bridge.docs.commands import commands_markdown
from io_bridge.docs.protobuf import messages_markdown, read_proto
from io_bridge.docs.tables import (bundled_campaigns_markdown, bundled_configs_markdown, campaign_keys_markdown,
                                   fmu_parameters_markdown, metadata_markdown, topics_markdown)

WIRE_PROTO = Path(__file__).resolve().parents[2] / "controller_service" / "protocol" / "wire.proto"
LOG_PROTO = Path(__file__).resolve().parents[1] / "log" / "log.proto"
MARKER = re.compile(r"^<!-- hil-reference: ([\w-]+) -->$", re.M)


def wire_header_markdown() -> str:
    """The opening comment of wire.proto (the key space, the tick, versioning), as it reads there."""
    return "```text\n" + read_proto(WIRE_PROTO).header + "\n```\n"


def wire_messages_markdown() -> str:
    return messages_markdown(read_proto(WIRE_PROTO))


def log_messages_markdown() -> str:
    return messages_markdown(read_proto(LOG_PROTO))


SECTIONS: dict[str, Callable[[], str]] = {
    "config-keys": schema_markdown,
    "channel-keys": channel_keys_markdown,
    "fault-and-check-keys": fault_and_check_keys_markdown,
    "schedule-keys": schedule_keys_markdown,
    "fmu-parameters": fmu_parameters_markdown,
    "bundled-configs": bundled_configs_markdown,
    "bundled-campaigns": bundled_campaigns_markdown,
    "campaign-keys": campaign_keys_markdown,
    "commands": commands_markdown,
    "wire-header": wire_header_markdown,
    "wire-messages": wire_messages_markdown,
    "log-topics": topics_markdown,
    "log-metadata": metadata_markdown,
    "log-messages": log_messages_markdown,
}


def fill(markdown: str) -> str:
    """``markdown`` with every marker replaced by its generated section; an unknown name is
    a ValueError (the strict build fails on it)."""
    def section(match: re.Match) -> str:
        name = match.group(1)
        if name not in SECTIONS:
            raise ValueError(f"unknown reference section {name!r}; known: {', '.join(SECTIONS)}")
        return SECTIONS[name]().rstrip("\n")

    return MARKER.sub(section, markdown)
