"""``hil bench runtime``: lockstep speed across processes and in-process, realtime timing,
the machine's floor beside it, peak RSS and MCAP size of a PI run (Stewart Trajectory 1)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hil_configs import bundled
from io_bridge.bench.inprocess import InProcessController
from io_bridge.bench.machine import machine, machine_floor, rss_mb
from io_bridge.run.launch import run


def bench_runtime(duration: float = 60.0) -> dict:
    """Lockstep speed across processes and in-process, realtime timing over ``duration``
    seconds, peak RSS and MCAP size; prints a table."""
    import resource

    config = bundled("stewart_pi_traj1_ideal")
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lock = run(config, ["run.duration=10.0", f'run.log_dir="{tmp}"'], quiet=True, out=None)
        figures["lockstep_processes_x_realtime"] = lock.ticks * 1e-3 / lock.wall_time
        mcap = lock.log
        figures["mcap_kB_per_sim_s"] = mcap.stat().st_size / 1e3 / (lock.ticks * 1e-3)
        base = run(config, ["run.duration=10.0", f'run.log_dir="{tmp}"'], quiet=True, out=None,
                   controller=InProcessController())
        figures["lockstep_in_process_x_realtime"] = base.ticks * 1e-3 / base.wall_time
        rt = run(config, ["run.mode=\"realtime\"", f"run.duration={duration}", f'run.log_dir="{tmp}"'], quiet=True,
                 out=None)
    figures["machine_floor"] = floor = machine_floor(min(duration, 5.0))
    figures["realtime_jitter_us"] = {k: v * 1e6 for k, v in rt.timing["jitter"].percentiles().items()}
    figures["realtime_latency_us"] = {k: v * 1e6 for k, v in rt.timing["latency"].percentiles().items()}
    figures["realtime_late_fraction"] = rt.counters["late_commands"] / max(rt.ticks, 1)
    figures["controller_compute_us"] = {k: v * 1e6 for k, v in lock.timing["compute"].percentiles().items()}
    figures["peak_rss_bridge_mb"] = rss_mb(resource.RUSAGE_SELF)
    figures["peak_rss_controller_mb"] = rss_mb(resource.RUSAGE_CHILDREN)
    j, lat = figures["realtime_jitter_us"], figures["realtime_latency_us"]
    c = figures["controller_compute_us"]
    print(f"Runtime benchmark, PI controller, Stewart Trajectory 1 ideal ({machine()})")
    print("| figure | value |\n|---|---|")
    print(f"| lockstep, controller in its own process over zenoh | {figures['lockstep_processes_x_realtime']:.2f}x real time |")
    print(f"| lockstep, controller called in-process (baseline) | {figures['lockstep_in_process_x_realtime']:.2f}x real time |")
    print(f"| realtime {duration:g} s: tick jitter p50 / p99 / max | {j['p50']:.0f} / {j['p99']:.0f} / {j['max']:.0f} us |")
    print(f"| realtime: sensor-to-command latency p50 / p99 / max | {lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} us |")
    print(f"| realtime: late ticks | {figures['realtime_late_fraction']:.2%} |")
    fj = floor["sleep_jitter_us"]
    print(f"| machine floor: bare 1 ms sleep loop, jitter p50 / p99 / max | {fj['p50']:.0f} / {fj['p99']:.0f} / {fj['max']:.0f} us |")
    print(f"| machine floor: busy loop, gaps over 2 ms (CPU taken away) | {floor['busy_gaps_over_2ms']} gaps, longest "
          f"{floor['busy_gap_max_ms']:.1f} ms, {floor['busy_lost_fraction']:.1%} of the time lost |")
    print(f"| controller compute p50 / p99 (in its process) | {c['p50']:.0f} / {c['p99']:.0f} us |")
    print(f"| peak RSS bridge / controller | {figures['peak_rss_bridge_mb']:.0f} / {figures['peak_rss_controller_mb']:.0f} MB |")
    print(f"| MCAP size | {figures['mcap_kB_per_sim_s']:.0f} kB per simulated second |")
    return figures
