"""``hil bench link`` and ``hil bench transport`` as a user runs them (fewer round trips):
every link and variant of the table answers, and its figures are ordered."""

from __future__ import annotations

import re

import pytest
from testkit import hil

from io_bridge.bench.pingpong import SECURITY
from io_bridge.bench.transport import VARIANTS


@pytest.mark.parametrize("what,rows", [("link", SECURITY), ("transport", tuple(VARIANTS))])
def test_the_bench_times_every_link(what, rows):
    done = hil("bench", what, "--round-trips", "40")
    print(done.stdout)
    assert done.returncode == 0, done.stderr
    for name in rows:
        (line,) = [l for l in done.stdout.splitlines() if l.startswith(f"| {name} |")]
        p50, p99, most = map(float, re.search(r"\| ([\d.]+) / ([\d.]+) / ([\d.]+) us \|", line).groups())
        assert 20 <= p50 <= p99 <= most < 30e6  # a loopback round trip: tens of us at least, under the timeout
