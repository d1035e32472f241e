"""``hil bench view``: what watching a run live costs its loop.  The same realtime run
(``stewart_pi_traj1_ideal``, 5 s by default) without a viewer and with ``--view web`` (a web
viewer in its own process, watching from tick 0), the two taking turns in pairs whose order
alternates, so that the machine's load falls on both alike: late ticks of each, and the
difference in points; the frames the viewer received.  Without a viewer the bridge offers its
frames all the same (``io_bridge.live.frames``), so the first column is every run's; what the
frames cost the log's writer thread, offered to nobody and watched, against none at all, is
measured last (:func:`writer_cost`: a lockstep run's records written again, the variants
taking turns)."""

from __future__ import annotations

import re
import statistics
import tempfile
import time
from pathlib import Path

from hil_configs import bundled
from io_bridge.run.machine import machine
from io_bridge.log.writer import RunLogWriter
from io_bridge.run.launch import run

CONFIG = "stewart_pi_traj1_ideal"
LABELS = {None: "no viewer", "web": "--view web"}


def _run(name: str, tmp: Path, duration: float, view: str | None) -> dict:
    lines: list[str] = []
    result = run(bundled(name), ['run.mode="realtime"', f"run.duration={duration}", f'run.log_dir="{tmp}"'],
                 quiet=True, out=lines.append, view=view, view_linger=False)
    frames = next((int(m.group(1)) for line in lines if (m := re.search(r"; (\d+) frames received", line))), None)
    p = result.timing["latency"].percentiles()
    return {"late": result.counters["late_commands"] / max(result.ticks, 1) * 100, "ok": result.ok,
            "latency_p99_us": p["p99"] * 1e6, "work_p50_us": result.stages["work"].percentiles()["p50"] * 1e6,
            "frames": frames}


def bench_view(duration: float = 5.0, pairs: int = 3, name: str = CONFIG) -> list[dict]:
    """``pairs`` pairs of realtime runs of ``name`` (``duration`` s each), without and with the
    view, the order alternating; prints a table and the mean difference in points."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(pairs):
            order = (None, "web") if i % 2 == 0 else ("web", None)
            out.append({view: _run(name, Path(tmp), duration, view) for view in order})
    print(f"Live view benchmark, {name}, realtime, {duration:g} s runs, {pairs} pairs ({machine()})")
    print("| pair | order | late ticks, no viewer [%] | late ticks, --view web [%] | difference [points] "
          "| latency p99 no / web [us] | bridge work p50 no / web [us] | frames received |")
    print("|---|---|---|---|---|---|---|---|")
    for i, pair in enumerate(out):
        no, web = pair[None], pair["web"]
        order = " then ".join(LABELS[v] for v in pair)
        print(f"| {i + 1} | {order} | {no['late']:.2f} | {web['late']:.2f} | {web['late'] - no['late']:+.2f} "
              f"| {no['latency_p99_us']:.0f} / {web['latency_p99_us']:.0f} "
              f"| {no['work_p50_us']:.0f} / {web['work_p50_us']:.0f} | {web['frames']} |")
    diffs = [pair["web"]["late"] - pair[None]["late"] for pair in out]
    mean_no = statistics.fmean(pair[None]["late"] for pair in out)
    mean_web = statistics.fmean(pair["web"]["late"] for pair in out)
    print(f"\nmean late ticks: {mean_no:.2f} % without a viewer, {mean_web:.2f} % with --view web: "
          f"{statistics.fmean(diffs):+.2f} points; the pairs' median difference {statistics.median(diffs):+.2f} "
          f"points ({min(diffs):+.2f} .. {max(diffs):+.2f})")
    cost = writer_cost(duration)
    print(f"\nThe log writer's thread per tick, a {duration:g} s lockstep run's records written again, "
          f"{len(cost[TAPS[0]])} rounds (median, min .. max)")
    print("| the view's frames | us per tick |\n|---|---|")
    for label, values in cost.items():
        print(f"| {label} | {statistics.median(values):.1f} ({min(values):.1f} .. {max(values):.1f}) |")
    return out


TAPS = ("no tap", "frames, nobody watching", "frames, watched")


def writer_cost(duration: float = 5.0, rounds: int = 3) -> dict[str, list[float]]:
    """The log writer thread's wall time per tick [us] writing a ``duration`` s lockstep run's
    records again as the bridge hands them over (each tick's records built on the thread,
    events and status written alone), with no tap, with the view's frames offered and nobody
    watching, and watched by a subscriber on another session over loopback; the variants take
    turns, ``rounds`` times."""
    import zenoh

    from controller_service.protocol.keys import keys
    from controller_service.protocol.session import free_tcp_port, loopback_endpoint, open_session
    from io_bridge.run.inprocess import InProcessController
    from io_bridge.bench.log import ticks_of
    from io_bridge.live.frames import OCCASIONAL, FramePublisher

    out: dict[str, list[float]] = {label: [] for label in TAPS}
    endpoint = loopback_endpoint(free_tcp_port())
    bridge = open_session(listen=[endpoint])
    viewer = open_session(connect=[endpoint])
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = run(bundled(CONFIG), [f"run.duration={duration}", f'run.log_dir="{tmp}"'], quiet=True, out=None,
                         controller=InProcessController())
            ticks = ticks_of(result.log)
            for r in range(rounds):
                for i, label in enumerate(TAPS):
                    tap = None if i == 0 else FramePublisher(bridge, f"bench-{r}-{i}", 1e-3)
                    sub = (viewer.declare_subscriber(keys(f"bench-{r}-{i}").view, zenoh.handlers.RingChannel(1))
                           if i == 2 else None)
                    if sub is not None:
                        while not tap.watched:
                            time.sleep(0.01)
                    out[label].append(_replay(ticks, Path(tmp) / f"replay-{r}-{i}.mcap", tap, OCCASIONAL))
                    if sub is not None:
                        sub.undeclare()
                    if tap is not None:
                        tap.close()
    finally:
        viewer.close()
        bridge.close()
    return out


def _replay(ticks: list[list], path: Path, tap, occasional) -> float:
    """us of wall time per tick from the first hand-over to the closed file."""
    writer = RunLogWriter(path)
    writer.tap = tap
    began = time.perf_counter()
    for records in ticks:
        built = []
        with writer.batch():
            for record in records:
                if record[0] in occasional:
                    writer.write(*record)
                else:
                    built.append(record)
            writer.write_later(list, built)
    writer.close()
    return (time.perf_counter() - began) / len(ticks) * 1e6
