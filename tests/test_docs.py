"""The documentation site: MkDocs builds it with --strict (a broken link or anchor fails the
build, which this file also shows), its generated reference pages hold every config key,
command, flag, wire field and log topic the code knows, and its tutorials' examples run."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from html import unescape
from pathlib import Path

import pytest
from testkit import ENV, ROOT, hil, log_path

from controller_service.microlabbox import settings as io_settings
from controller_service.protocol import wire_pb2
from io_bridge.config.docs import iter_fields
from io_bridge.docs import LOG_PROTO, SECTIONS, WIRE_PROTO, fill
from io_bridge.docs.commands import _arguments, _commands
from io_bridge.docs.protobuf import parse_proto, read_proto
from io_bridge.log import log_pb2
from io_bridge.log.topics import METADATA, OCCASIONAL, topics_of

EXAMPLES = ROOT / "docs" / "examples"


def mkdocs_build(config_dir: Path, site: Path) -> subprocess.CompletedProcess:
    """``mkdocs build --strict`` of the site whose mkdocs.yml is in ``config_dir``, into ``site``."""
    env = {**ENV, "NO_MKDOCS_2_WARNING": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=config_dir, capture_output=True, text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site as the strict build makes it from the checkout."""
    site = tmp_path_factory.mktemp("site")
    done = mkdocs_build(ROOT, site)
    assert done.returncode == 0, done.stderr
    return site


def page_text(site: Path, page: str) -> str:
    """A built page's text, tags removed."""
    return unescape(re.sub(r"<[^>]+>", "", (site / page / "index.html").read_text(encoding="utf-8")))


def copy_of_the_site(tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(ROOT / "docs", copy / "docs", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "mkdocs.yml", copy)
    return copy


def test_the_site_builds_strict(site):
    assert (site / "index.html").is_file()
    assert not (site / "hooks").exists()  # the hook is not a page
    for page in ("reference/configuration", "reference/commands", "reference/wire-protocol", "reference/log"):
        assert "hil-reference:" not in (site / page / "index.html").read_text(), page  # every marker filled


@pytest.mark.parametrize("broken", ["[a page that is not there](no-such-page.md)",
                                    "[an anchor that is not there](models/arm.md#no-such-anchor)"])
def test_a_broken_link_fails_the_strict_build(tmp_path, broken):
    copy = copy_of_the_site(tmp_path)
    index = copy / "docs" / "index.md"
    index.write_text(index.read_text() + f"\n{broken}\n")
    done = mkdocs_build(copy, tmp_path / "site")
    assert done.returncode != 0
    target = re.search(r"\((.+)\)", broken).group(1)
    warnings = [line for line in done.stderr.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 1 and target.split("#")[-1] in warnings[0], done.stderr  # the link, and only it


def test_an_unknown_reference_marker_is_an_error():
    with pytest.raises(ValueError, match="no-such-section"):
        fill("<!-- hil-reference: no-such-section -->")


def test_every_schema_key_is_in_the_configuration_reference(site):
    text = page_text(site, "reference/configuration")
    keys = [k for k, _ in iter_fields()]
    keys += [f"io.{k}" for kind in io_settings.SETTINGS for k in io_settings.SETTINGS[kind]]
    assert len(keys) > 60
    missing = [k for k in keys if k not in text]
    assert not missing, missing


def test_every_fmu_parameter_and_bundled_config_is_in_the_configuration_reference(site):
    from hil_configs import DIRECTORY
    from plant_fmu import PLANTS
    from plant_fmu.variables import load

    text = page_text(site, "reference/configuration")
    for plant in PLANTS.values():
        names = {v.base for v in load(plant.folder).variables if v.section == "parameter"}
        assert names and not [n for n in names if n not in text], plant.model
    assert not [p.stem for p in DIRECTORY.glob("*.toml") if p.stem not in text]


def test_every_command_and_flag_is_in_the_commands_reference(site):
    from io_bridge.cli import parser

    text = page_text(site, "reference/commands")
    commands = list(_commands(parser(), "hil"))
    assert len(commands) >= 12
    for full, _, sub in commands:
        assert full in text, full
        for action in _arguments(sub):
            for name in action.option_strings or [action.metavar or action.dest]:
                assert name in text, (full, name)


@pytest.mark.parametrize("path,module", [(WIRE_PROTO, wire_pb2), (LOG_PROTO, log_pb2)])
def test_the_proto_reader_finds_what_protoc_compiled(path, module):
    """Messages, field names, numbers and labels read from the .proto text equal the compiled
    module's descriptors."""
    proto = read_proto(path)
    compiled = module.DESCRIPTOR.message_types_by_name
    assert [m.name for m in proto.messages] == list(compiled)
    for message in proto.messages:
        descriptor = compiled[message.name]
        assert [(f.name, f.number) for f in message.fields] == [(f.name, f.number) for f in descriptor.fields]
        assert [f.label == "repeated" for f in message.fields] == [f.is_repeated for f in descriptor.fields]
        assert [e.name for e in message.enums] == [e.name for e in descriptor.enum_types]


def test_the_proto_reader_keeps_comments_and_notes():
    proto = parse_proto('// head\nsyntax = "proto3";\npackage p;\n\n// a message\nmessage M {\n'
                        '  repeated double x = 1;   // metres,\n' + ' ' * 27 + '// six of them\n'
                        '  // 2 stays free\n  uint32 y = 3;\n  enum E {\n    A = 0;  // first\n  }\n}\n')
    (m,) = proto.messages
    assert proto.header == "head" and m.comment == "a message"
    assert m.fields[0].comment == "metres, six of them" and m.fields[1].comment == ""
    assert m.notes == ["2 stays free"] and m.enums[0].values[0].comment == "first"


def test_the_wire_reference_shows_every_field_with_its_comment(site):
    text = page_text(site, "reference/wire-protocol")
    for descriptor in wire_pb2.DESCRIPTOR.message_types_by_name.values():
        assert descriptor.name in text
        for f in descriptor.fields:
            assert f.name in text, (descriptor.name, f.name)
    assert "six valve voltages, V (-10..+10, 0 = closed centre)" in text  # a trailing comment of wire.proto
    assert "hil/<run_id>/sensors" in text  # its opening comment


def test_the_log_reference_shows_every_topic_and_message(site):
    text = page_text(site, "reference/log")
    for kind in ("stewart", "arm"):
        for topic, schema in topics_of(kind).items():
            assert topic in text and schema in text
    assert all(name in text for name in METADATA)
    assert all(d.name in text for d in log_pb2.DESCRIPTOR.message_types_by_name.values())


@pytest.mark.parametrize("config,kind", [("stewart_pi_traj1_ideal", "stewart"), ("arm_pd_step", "arm")])
def test_the_topic_table_is_what_a_run_writes(tmp_path, config, kind):
    """Topics, their message types and the metadata records of a real run's log against
    io_bridge.log.topics (the topics written only when something happens may be absent)."""
    from mcap.reader import make_reader

    done = hil("run", config, "--duration", "0.3", "--log-dir", str(tmp_path), "--quiet")
    assert done.returncode == 0, done.stderr
    with open(log_path(done.stdout), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        written = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        metadata = [m.name for m in reader.iter_metadata()]
    table = topics_of(kind)
    assert {t: s for t, s in table.items() if t not in OCCASIONAL} == {t: s for t, s in written.items()
                                                                       if t not in OCCASIONAL}
    assert set(written) <= set(table)
    assert metadata == list(METADATA)


def test_every_generated_section_is_on_a_page():
    pages = "".join(p.read_text() for p in (ROOT / "docs").rglob("*.md"))
    assert not [name for name in SECTIONS if f"<!-- hil-reference: {name} -->" not in pages]


def test_the_python_tutorial_controller_runs(tmp_path):
    done = hil("run", str(EXAMPLES / "leg_p.toml"), "--duration", "1", "--log-dir", str(tmp_path), "--quiet",
               env={"PYTHONPATH": os.pathsep.join([str(EXAMPLES), ENV["PYTHONPATH"]]),
                    "PYTHONDONTWRITEBYTECODE": "1"})  # no __pycache__ in the checkout's docs/
    assert done.returncode == 0, done.stderr
    assert "run completed: 1000 ticks" in done.stdout and "rejected 0" in done.stdout


def test_the_wire_tutorial_controller_runs(tmp_path):
    done = subprocess.run([sys.executable, str(EXAMPLES / "run_wire_peer.py"), "1", str(tmp_path)],
                          capture_output=True, text=True, timeout=300, env=ENV, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "run completed: 1000 ticks" in done.stdout
    assert "late 0, missing 0, rejected 0, clamped 0, ahead 0" in done.stdout


def test_the_readme_lists_every_command_and_links_into_the_site():
    from io_bridge.docs.commands import command_list

    readme = (ROOT / "README.md").read_text()
    assert not [full for full, _ in command_list() if f"| `{full}" not in readme]
    links = re.findall(r"\]\((docs/[^)#]+)", readme)
    assert links and not [link for link in links if not (ROOT / link).exists()]
