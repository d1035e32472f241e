"""The readers tell the truth about what they read: ``hil metrics`` (text and JSON),
``hil compare``, ``hil review`` and ``hil report`` mark a log that is not whole (cut short, or
with a record that does not decode) and give the span it covers; a path that is not a log
is one line naming it."""

import json

import pytest
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from testkit import hil_run

from io_bridge import cli


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """A real 1 s PI run's log."""
    return hil_run("stewart_pi_traj1_ideal", tmp_path_factory.mktemp("whole"), duration=1.0)[2]


class Done:
    """What ``hil ARGS`` gave, run in this process (the readers start no process of their own)."""

    def __init__(self, capsys, *args: str):
        self.returncode = cli.main(list(args))
        self.stdout, self.stderr = capsys.readouterr()


def rewritten(source, target, spoil_truth_seq: int | None = None):
    """``source`` written again record by record with mcap's own writer, the /truth message of
    tick ``spoil_truth_seq`` replaced by bytes that are no TickTiming... nor any message."""
    with open(source, "rb") as f, open(target, "wb") as out:
        w = Writer(out)
        w.start()
        schemas, channels = {}, {}
        for record in StreamReader(f).records:
            if isinstance(record, Schema):
                schemas[record.id] = w.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, w.register_channel(record.topic, record.message_encoding,
                                                                         schemas[record.schema_id]))
            elif isinstance(record, Message):
                topic, channel = channels[record.channel_id]
                data = record.data
                if topic == "/truth" and spoil_truth_seq is not None and record.sequence == spoil_truth_seq:
                    data = b"\x0a\xff\xff\xff\xff\x0f not a message"
                w.add_message(channel, record.log_time, data, record.publish_time, record.sequence)
            elif isinstance(record, Metadata):
                w.add_metadata(record.name, dict(record.metadata))
        w.finish()
    return target


def test_hil_metrics_marks_a_log_cut_short(whole, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.7)])
    text = Done(capsys, "metrics", str(cut))
    data = json.loads(Done(capsys, "metrics", str(cut), "--json").stdout)
    assert text.returncode == 0 and "INCOMPLETE: the log covers" in text.stdout
    assert data["complete"] is False and 0.1 < data["logged_s"] < 1.0 and data["window_end_s"] == data["logged_s"]
    full = json.loads(Done(capsys, "metrics", str(whole), "--json").stdout)
    assert full["complete"] is True and full["logged_s"] == 1.0 and "INCOMPLETE" not in Done(capsys, "metrics", str(whole)).stdout
    print(text.stdout, data)


def test_a_record_that_does_not_decode_is_reported_not_a_traceback(whole, tmp_path, capsys):
    spoiled = rewritten(whole, tmp_path / "spoiled.mcap", spoil_truth_seq=300)
    same = rewritten(whole, tmp_path / "same.mcap")  # the rewrite alone changes nothing
    assert json.loads(Done(capsys, "metrics", str(same), "--json").stdout) == json.loads(Done(capsys, "metrics", str(whole), "--json").stdout)
    data = json.loads(Done(capsys, "metrics", str(spoiled), "--json").stdout)
    assert data["complete"] is False
    for command in (["metrics", str(spoiled)], ["compare", str(spoiled)],
                    ["review", str(spoiled), "--rrd", str(tmp_path / "r.rrd")],
                    ["report", str(spoiled), "--out", str(tmp_path / "report")]):
        done = Done(capsys, *command)
        assert done.returncode == 0 and "Traceback" not in done.stderr, (command, done.stderr)
        assert "INCOMPLETE" in done.stdout or command[0] == "report", (command, done.stdout)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "INCOMPLETE LOG" in report and "1 /truth message(s) do not decode" in report


def test_paths_that_are_not_a_log_are_one_line_naming_them(whole, tmp_path, capsys):
    not_a_log = tmp_path / "notes.mcap"
    not_a_log.write_text("just text")
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    cases = [(["compare", str(tmp_path)], f"{tmp_path}: a folder, not a run log"),
             (["metrics", str(tmp_path / "missing.mcap")], "No such file or directory"),
             (["report", str(not_a_log), str(whole), "--out", str(tmp_path / "r")], f"{not_a_log}: not an MCAP file"),
             (["review", str(whole), "--rrd", str(a_file / "run.rrd")], f"{a_file} is a file, not a folder")]
    for command, said in cases:
        done = Done(capsys, *command)
        assert done.returncode == 2 and said in done.stderr and done.stderr.count("\n") == 1, (command, done.stderr)
