"""``hil campaign``: the campaign file and its points, checked before anything starts; real
campaigns of short lockstep runs (real bridge and controller processes, zenoh on loopback)
on a local Ray and on a Ray head this test starts, their table read back, a run killed
mid-campaign, the determinism of two campaigns, the sockets they open (loopback only) and
the cores their processes get (runs at once never share one)."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
import pytest
from scipy import stats
from inprocess_runs import run_in_process
from testkit import (ENV, HIL, ROOT, STRACE, connected_addresses, hil, on_loopback, process_tree, sockets_of,
                     traced)

from controller_service.protocol.session import free_tcp_port
from hil_configs import ARM_IDENTIFICATION, CAMPAIGNS
from io_bridge.analysis.metrics import metrics_from_log
from io_bridge.campaign import results
from io_bridge.campaign.cores import claim, core_sets, cpulist
from io_bridge.campaign.execute import LOOPBACK_ENV
from io_bridge.campaign.report import interval95, summary_table, write_report
from io_bridge.campaign.spec import check_points, draw, load_campaign
from io_bridge.config.load import apply_overrides
from io_bridge.errors import ConfigError
from io_bridge.hiltest.run import check_log
from io_bridge.log.reader import read_run_log
from io_bridge.run.launch import check

SMALL = """
name = "small"
set = ["run.duration=0.6", "run.stall_timeout=60.0",  # a loaded test machine must not abort a run
       'check=[{name = "leg 1 within 1 mm", kind = "max_abs", signal = "error.leg_length_1", start = 0.3, bound = 0.001}, {name = "no end stop", kind = "never", event = "end_stop"}]']

[zip.case]
labels = ["pi", "ct", "killed"]
base = ["stewart_pi_traj1_ideal", "stewart_ct_traj1_ideal", "stewart_pi_traj1_ideal"]
"controller.name" = ["stewart-pi", "stewart-ct", "fault_controllers:KillsItsRun"]
"plant.parameters.payload_mass" = [0.0, 300.0, 0.0]
"""


def campaign_file(folder: Path, text: str, name: str = "campaign.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def ray_env(tmp_path):
    """Where a campaign keeps its files: the runs' scratch folders under tmp_path (TMPDIR),
    Ray's session in a short folder of its own (its socket paths must stay under 108 bytes),
    removed afterwards."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    ray_dir = tempfile.mkdtemp(prefix="hilray-")
    yield {"TMPDIR": str(scratch), "RAY_TMPDIR": ray_dir}
    shutil.rmtree(ray_dir, ignore_errors=True)


def by_case(rows: list[dict]) -> dict[str, dict]:
    return {r["case"]: r for r in rows}


def assert_loopback(sockets: set, trace: Path) -> None:
    """Every socket seen is bound to loopback (and connected to it), and every connect()
    in the strace log went to loopback."""
    assert {"raylet", "gcs_server"} <= {s[4] for s in sockets if s[1] == "LISTEN"}, sockets
    outside = [s for s in sockets if not on_loopback(s[2]) or (s[1] not in ("LISTEN", "UNCONN") and not on_loopback(s[3]))]
    assert not outside, f"sockets outside 127.0.0.0/8: {outside}"
    addresses = connected_addresses(trace)
    assert addresses, "no connect() traced"
    assert all(on_loopback(f"{a}:0") for a in addresses), f"connect() outside 127.0.0.0/8: {set(addresses)}"


needs_strace = pytest.mark.skipif(STRACE is None, reason="strace is not installed: it shows every connect()")


def allowed_cpus(path: Path) -> str | None:
    """The Cpus_allowed_list of a /proc/PID/status or /proc/PID/task/TID/status (None: gone)."""
    try:
        return next(line.split(":", 1)[1].strip() for line in path.read_text().splitlines()
                    if line.startswith("Cpus_allowed_list:"))
    except (OSError, StopIteration):
        return None


def cores_of_runs(pids: set[int]) -> dict[str, tuple[str | None, set[str | None]]]:
    """run id -> (the cores of its bridge's loop thread, those of each thread of its controller
    process) for every controller process among ``pids``, now; the bridge is the controller's
    parent, the Ray worker, whose main thread runs the task and the bridge's loop."""
    runs = {}
    for pid in pids:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
            if "controller_service" not in argv or "--run-id" not in argv:
                continue
            parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
            threads = {allowed_cpus(t / "status") for t in Path(f"/proc/{pid}/task").iterdir()}
        except (OSError, ValueError):
            continue
        runs[argv[argv.index("--run-id") + 1]] = (allowed_cpus(Path(f"/proc/{parent}/status")), threads - {None})
    return runs


def cpu_set(cpus: str | None) -> set[int]:
    """``0-2,5`` (a Cpus_allowed_list) as {0, 1, 2, 5}; None as {}."""
    out = set()
    for part in (cpus or "").split(","):
        if part:
            lo, _, hi = part.partition("-")
            out |= set(range(int(lo), int(hi or lo) + 1))
    return out


def run_id_of(row: dict) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", Path(row["log"]).stem)


# --------------------------------------------------------------------------- the file and its points

def test_points_cross_the_grid_the_zip_axes_and_the_repeats_in_order(tmp_path):
    path = campaign_file(tmp_path, textwrap.dedent("""
        name = "sweep"
        base = "stewart_pi_traj1_ideal"
        set = ["run.duration=0.5"]
        repeats = 2
        [grid]
        "plant.parameters.payload_mass" = [0.0, 150.5]
        [zip.gains]
        labels = ["soft", "stiff"]
        "controller.parameters.kp" = [300.0, 700.0]
        "controller.parameters.ki" = [1, 9]
        """))
    campaign = load_campaign(path)
    assert [(p.params["plant.parameters.payload_mass"], p.params["gains"], p.params["io.seed"]) for p in campaign.points] \
        == [(m, g, s) for m in (0.0, 150.5) for g in ("soft", "stiff") for s in (0, 1)]
    assert campaign.columns == ["plant.parameters.payload_mass", "gains", "controller.parameters.kp",
                                "controller.parameters.ki", "io.seed"]
    point = campaign.points[7]
    applied = apply_overrides({}, point.overrides)
    assert applied["run"]["duration"] == 0.5 and applied["io"]["seed"] == 1
    assert applied["plant"]["parameters"]["payload_mass"] == 150.5
    assert applied["controller"]["parameters"] == {"kp": 700.0, "ki": 9}
    check_points(campaign, check)  # every point is a good run
    assert len({p.key for p in campaign.points}) == 8
    assert [p.key for p in load_campaign(path).points] == [p.key for p in campaign.points]  # keys are stable


@pytest.mark.parametrize("method", ["monte-carlo", "latin-hypercube"])
def test_draws_are_reproducible_and_inside_their_ranges(method):
    ranges = {"controller.parameters.kp": [300.0, 700.0], "controller.parameters.ki": [0.0, 10.0]}
    points = draw(method, 16, 3, ranges)
    assert points == draw(method, 16, 3, ranges) != draw(method, 16, 4, ranges)
    for key, (lo, hi) in ranges.items():
        values = np.array([p[key] for p in points])
        assert np.all((values >= lo) & (values <= hi))
        if method == "latin-hypercube":  # one point in each sixteenth of every range
            assert sorted(np.floor((values - lo) / (hi - lo) * 16).astype(int)) == list(range(16))


def test_a_draw_axis_in_a_campaign(tmp_path):
    path = campaign_file(tmp_path, 'name = "d"\nbase = "stewart_pi_traj1_ideal"\n[draw]\nmethod = "latin-hypercube"\n'
                                   'samples = 5\nseed = 2\nranges = { "controller.parameters.kp" = [400.0, 600.0] }\n')
    assert [p.params for p in load_campaign(path).points] == \
        draw("latin-hypercube", 5, 2, {"controller.parameters.kp": [400.0, 600.0]})


@pytest.mark.parametrize("text, key, message", [
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[gird]\nx = [1]\n', "gird", "did you mean 'grid'?"),
    ('name = "c"\n[grid]\n"run.duration" = [1.0]\n', "base", "required"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[zip.z]\n"io.seed" = [1, 2]\n"run.duration" = [1.0]\n', "zip.z",
     "one length"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[grid]\n"run.mode" = ["realtime"]\n', "grid.run.mode",
     "set by the campaign"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[grid]\n"run.duration" = 1.0\n', "grid.run.duration",
     "non-empty list"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\nrepeats = 2\n[grid]\n"io.seed" = [1]\n', "repeats", "swept already"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[draw]\nmethod = "sobol"\nsamples = 4\n'
     'ranges = { "controller.parameters.kp" = [1.0, 2.0] }\n', "draw.method", "must be one of"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[draw]\nmethod = "monte-carlo"\nsamples = 4\n'
     'ranges = { "controller.parameters.kp" = [2.0, 1.0] }\n', "draw.ranges.controller.parameters.kp", "hi > lo"),
    ('name = "c"\nbase = "no_such_config"\n', "base", "no bundled config 'no_such_config'"),
    ('name = "c"\nbase = "stewart_pi_traj1_ideal"\n[grid]\n"io.seed" = [1, 2, 1]\n', "points", "0 and 2 are the same run"),
])
def test_a_bad_campaign_file_names_the_key(tmp_path, text, key, message):
    with pytest.raises(ConfigError) as err:
        load_campaign(campaign_file(tmp_path, text))
    assert any(k == key and message in m for k, m in err.value.errors), err.value.errors


@pytest.mark.parametrize("sweep, key, message", [
    ('"run.duration" = [0.5, -1.0]', "run.duration", "must be > 0, got -1.0 (point 1: run.duration=-1.0)"),
    ('"plant.parameters.payload_mas" = [10.0, 20.0]', "plant.parameters.payload_mas",
     "did you mean 'payload_mass'? (2 points: 0, 1; point 0: plant.parameters.payload_mas=10.0)"),
    ('"controller.name" = ["arm-pd"]', "controller.name",
     "arm-pd controls the arm (PlanarArm2DOF), not the Stewart platform"),
    ('"controller.parameters.kp" = ["stiff"]', "controller.parameters.kp",
     "must be a number, got 'stiff' (point 0: controller.parameters.kp='stiff')"),
])
def test_every_point_is_checked_as_its_run_will_be(tmp_path, sweep, key, message):
    campaign = load_campaign(campaign_file(tmp_path, f'name = "c"\nbase = "stewart_pi_traj1_ideal"\n[grid]\n{sweep}\n'))
    with pytest.raises(ConfigError) as err:
        check_points(campaign, check)
    assert any(k == key and message in m for k, m in err.value.errors), err.value.errors


def test_bad_input_is_one_line_naming_the_key_and_nothing_starts(tmp_path):
    path = campaign_file(tmp_path, 'name = "c"\nbase = "stewart_pi_traj1_ideal"\n[grid]\n"plant.parameters.payload_mass" = [-5.0]\n')
    out = tmp_path / "out"
    done = hil("campaign", str(path), "--out", str(out))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("hil campaign: plant.parameters: ") and "payload_mass" in done.stderr
    assert "point 0: plant.parameters.payload_mass=-5.0" in done.stderr
    assert not out.exists()
    nobody = f"127.0.0.1:{free_tcp_port()}"
    good = campaign_file(tmp_path, 'name = "c"\nbase = "stewart_pi_traj1_ideal"\n', "good.toml")
    done = hil("campaign", str(good), "--out", str(out), "--address", nobody)
    assert done.returncode == 2 and done.stderr.startswith(f"hil campaign: --address {nobody}: no Ray cluster answers")
    assert not out.exists()


def test_the_bundled_campaigns(tmp_path):
    payload = load_campaign(CAMPAIGNS / "stewart_payload.toml")
    assert [(p.base, p.params["plant.parameters.payload_mass"]) for p in payload.points] == \
        [(b, float(m)) for b in ("stewart_pi_traj1_ideal", "stewart_ct_traj1_ideal") for m in range(0, 301, 50)]
    noise = load_campaign(CAMPAIGNS / "stewart_noise.toml")
    assert [p.params["io.seed"] for p in noise.points] == list(range(20))
    assert {p.base for p in noise.points} == {"stewart_ct_traj1_microlabbox"}
    polytope = load_campaign(CAMPAIGNS / "arm_polytope.toml")
    assert len(polytope.points) == 36
    ident = json.loads(ARM_IDENTIFICATION.read_text())

    def at(name, sigmas=0.0, fraction=0.0):
        return ident[name]["value"] * (1 + sigmas * ident[name]["sigma_percent"] / 100 + fraction)

    corners = [(at("m1", 3 * s1), at("m2", 3 * s2), [at("c1", 3 * s3), at("c2", 3 * s3)])
               for s1 in (-1, 1) for s2 in (-1, 1) for s3 in (-1, 1)]
    outside = [(at("m1", fraction=f1), at("m2", fraction=f2), [at("c1"), at("c2")]) for f1 in (-0.1, 0.1) for f2 in (-0.1, 0.1)]
    for point, expected in zip(polytope.points[:12], corners + outside):
        got = (point.params["plant.parameters.m1"], point.params["plant.parameters.m2"],
               tomllib.loads(f"v = {point.params['plant.parameters.c_coulomb']}")["v"])
        assert np.allclose(np.hstack([got[0], got[1], got[2]]), np.hstack([expected[0], expected[1], expected[2]]),
                           rtol=0, atol=1e-6), point.params
    stuck = load_campaign(CAMPAIGNS / "stewart_stuck_sensor.toml")
    assert [(p.params["fault.stuck.channel"], p.params["fault.stuck.start"]) for p in stuck.points] == \
        [(f"leg_length_{leg}", onset) for leg in range(1, 7) for onset in (3.0, 5.0, 7.0)]
    for p in stuck.points:  # each point's checks follow its stuck leg and its onset
        assert p.params['check."the stuck leg tracks before the fault".signal'] == "error." + p.params["fault.stuck.channel"]
        assert p.params['check."no end stop before the fault".end'] == p.params["fault.stuck.start"]
    for campaign in (payload, noise, polytope, stuck):
        check_points(campaign, check)
    done = hil("campaign", "stewart_payload", "--dry-run")
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("| stewart_ct_traj1_ideal | 300.0 |") == 1 and "14 points" in done.stdout


def test_the_documented_campaign_example_is_a_good_campaign(tmp_path):
    blocks = re.findall(r"```toml campaign\n(.*?)```", (ROOT / "docs" / "tutorials" / "campaign.md").read_text(), re.S)
    assert len(blocks) == 1
    campaign = load_campaign(campaign_file(tmp_path, blocks[0]))
    assert len(campaign.points) == 2 * 3 * 4 * 2
    assert campaign.columns == ["plant.parameters.payload_mass", "gains", "controller.parameters.kp",
                                "controller.parameters.ki", "io.position_noise_std", "io.seed"]
    check_points(campaign, check)


# --------------------------------------------------------------------------- the report

def test_interval95_is_students_interval_of_the_mean():
    values = [1.0, 2.5, 2.0, 4.0, 3.1]
    mean, lo, hi = interval95(values)
    assert (lo, hi) == pytest.approx(stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values)))
    assert interval95([2.0]) == (2.0, 2.0, 2.0)


def test_the_report_of_repeats_shows_mean_and_interval(tmp_path):
    campaign = load_campaign(campaign_file(tmp_path, 'name = "r"\nbase = "stewart_ct_traj1_microlabbox"\nrepeats = 4\n'))
    values = [1.0e-3, 1.4e-3, 0.9e-3, 1.2e-3]
    rows = [{"index": p.index, "point": p.key, **p.params, "status": "completed", "reason": "", "joint_rmse_m": v}
            for p, v in zip(campaign.points, values)]
    rows[3]["status"], rows[3]["joint_rmse_m"] = "aborted", 5.0  # not in the statistics
    mean, lo, hi = interval95(values[:3])
    assert f"| 3/4 | {mean:.4g} [{lo:.4g}, {hi:.4g}] |" in summary_table(campaign, rows, ["joint_rmse_m"])
    report = write_report(tmp_path, campaign, rows).read_text()
    assert "| 3 | " in report and "aborted" in report
    assert (tmp_path / "plots" / "repeats.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- the runs' cores

def test_the_cores_are_split_among_the_runs_at_once():
    assert core_sets([0, 1], 1) == [[0, 1]]
    assert core_sets([1, 0], 2) == [[0], [1]]
    assert core_sets([0, 1], 3) == [[0], [1], [0]]  # more runs than cores: they must share
    assert core_sets([0, 1, 2, 3], 2) == [[0, 1], [2, 3]]
    assert core_sets([0, 1, 2, 4, 5, 6, 7], 3) == [[0, 1, 2], [4, 5], [6, 7]]
    assert cpulist([0, 1, 2, 5]) == "0-2,5" and cpulist([1]) == "1"


@pytest.mark.whole_machine
def test_a_run_claims_a_core_set_no_other_holds_and_a_dead_one_lets_go(tmp_path):
    """Each claim takes the lowest set no other holds (a lock per set); with every set held, a
    claim shares one instead of waiting; a process killed while it holds a set lets go of it."""
    sets = [[0], [1]]
    with claim(sets, tmp_path) as a, claim(sets, tmp_path) as b:
        assert (a, b) == ([0], [1])
        with claim(sets, tmp_path) as c:
            assert c in sets
    holder = subprocess.Popen([sys.executable, "-c", "import time; from pathlib import Path; "
                               "from io_bridge.campaign.cores import claim\n"
                               f"with claim({sets!r}, Path({str(tmp_path)!r})) as cpus:\n"
                               "    print(cpus, flush=True); time.sleep(600)"],
                              env=ENV, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "[0]"
        with claim(sets, tmp_path) as held:
            assert held == [1]
    finally:
        holder.kill()
        holder.wait()
    with claim(sets, tmp_path) as freed:
        assert freed == [0]


# --------------------------------------------------------------------------- campaigns on Ray

@pytest.mark.whole_machine
@needs_strace
def test_a_campaign_on_a_local_ray(tmp_path, ray_env):
    """Three runs on a local Ray with 2 workers: PI and CT at once, then a run whose process is
    killed; every socket and every connect() of the campaign's processes on loopback; PI and CT
    each on a core set of its own, read live from /proc (bridge and controller threads alike),
    as their rows say; the table read back; PI's and CT's metrics those of the same runs made
    alone, one after the other (no cross-talk)."""
    path = campaign_file(tmp_path, SMALL)
    first = tmp_path / "first"
    trace = tmp_path / "connects.strace"
    campaign = subprocess.Popen(traced([*HIL, "campaign", str(path), "--out", str(first), "--workers", "2"], trace),
                                cwd=ROOT, env={**ENV, **ray_env}, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    seen, cores = set(), []
    while campaign.poll() is None:
        tree = process_tree(campaign.pid)
        seen |= sockets_of(tree)
        cores.append(cores_of_runs(tree))
        time.sleep(0.2)
    stdout, stderr = campaign.communicate()
    print(stdout, stderr)
    assert campaign.returncode == 1, stderr  # a run did not complete
    assert "3 runs: 2 completed, 0 aborted, 1 failed" in stdout
    assert_loopback(seen, trace)

    rows = results.read(first)
    case = by_case(rows)
    assert [r["case"] for r in rows] == ["pi", "ct", "killed"]
    killed = case["killed"]
    assert killed["status"] == "failed" and "died" in killed["reason"] and "WorkerCrashedError" in killed["reason"]
    assert killed["log"] is None and killed["joint_rmse_m"] is None and killed["check.no end stop.passed"] is None
    for label in ("pi", "ct"):
        row = case[label]
        assert row["status"] == "completed" and row["node"] == socket.gethostname()
        assert row["plant.parameters.payload_mass"] == (300.0 if label == "ct" else 0.0)
        log = first / row["log"]
        assert {k: row[k] for k in metrics_from_log(log)} == metrics_from_log(log)
        verdicts = check_log(log)  # hil check's verdicts of the same log
        assert [v.check.name for v in verdicts] == ["leg 1 within 1 mm", "no end stop"]
        assert {k: row[k] for k in row if k.startswith("check.")} == {
            f"check.{v.check.name}.{part}": getattr(v, part) for v in verdicts for part in ("value", "bound", "passed")}
    as_json = json.loads(hil("metrics", str(first / case["ct"]["log"]), "--json").stdout)
    assert as_json == {k: case["ct"][k] for k in as_json}
    schema = pq.read_schema(first / results.PARQUET)
    assert pa_csv.read_csv(first / results.CSV, convert_options=pa_csv.ConvertOptions(column_types=schema, strings_can_be_null=True)).to_pylist() \
        == rows

    # PI and CT ran at once, each on its own port with its own run id, and did not cross-talk:
    # their metrics are those of the same runs one after the other (below)
    pi, ct = case["pi"], case["ct"]
    assert max(pi["started_at"], ct["started_at"]) < min(pi["started_at"] + pi["wall_time_s"],
                                                        ct["started_at"] + ct["wall_time_s"])
    links = [read_run_log(first / r["log"], topics=()).metadata["run"] for r in (pi, ct)]
    assert links[0]["run_id"] != links[1]["run_id"] and links[0]["endpoint"] != links[1]["endpoint"]

    # ... and each on its own cores: 2 workers split the machine's cores in two sets
    # ({0} and {1} on 2 cores), bridge and controller of a run in its set, for the run's length
    machine = sorted(os.sched_getaffinity(0))
    assert sorted([pi["cpus"], ct["cpus"]]) == sorted(cpulist(c) for c in core_sets(machine, 2))
    assert killed["cpus"] is None  # its worker died with its Outcome
    both = [c for c in cores if {run_id_of(pi), run_id_of(ct)} <= set(c)]
    assert both, f"no look at PI's and CT's processes both alive: {cores}"
    for look in both:
        held = {}
        for row in (pi, ct):
            bridge, controller = look[run_id_of(row)]
            held[row["case"]] = cpu_set(bridge) | set().union(*map(cpu_set, controller))
            assert held[row["case"]] <= cpu_set(row["cpus"]), (row["case"], row["cpus"], look)
        if len(machine) >= 2:  # (on one core both runs have it)
            assert not held["pi"] & held["ct"], look
    report = (first / "report.md").read_text()
    passes = {name: sum(case[c][f"check.{name}.passed"] for c in ("pi", "ct")) for name in ("leg 1 within 1 mm", "no end stop")}
    assert f"{sum(all(case[c][f'check.{n}.passed'] for n in passes) for c in ('pi', 'ct'))} of 3 runs passed every check " \
           "(1 without verdicts: no log)." in report
    for (name, n), bound in zip(passes.items(), ("0.001", "0")):
        assert f"| {name} | {bound} | {n} | {2 - n} | 0 |" in report
    assert "| pi | 1/1 |" in report and "| killed | 0/1 |" in report and "| 2 | " + killed["point"] in report
    assert (first / "plots" / "against_case.png").read_bytes()[:4] == b"\x89PNG"

    points = {p.params["case"]: p for p in load_campaign(path).points}
    for label in ("pi", "ct"):
        point = points[label]
        log = run_in_process(point.base, point.run_overrides(label), str(tmp_path / f"alone_{label}"))
        alone = metrics_from_log(log)
        assert alone == {k: case[label][k] for k in alone}, label


def test_a_campaign_on_one_ray_worker_runs_on_every_core_and_resumes_its_failed_point(tmp_path, ray_env):
    """The campaign above on 1 worker: every run on every core the campaign may use; run again
    into the same folder it is refused without --resume (nothing lost), and --resume runs only
    the failed point, the others' rows kept."""
    path = campaign_file(tmp_path, SMALL)
    out = tmp_path / "out"
    done = hil("campaign", str(path), "--out", str(out), "--workers", "1", env=ray_env)
    assert done.returncode == 1, done.stderr
    rows = results.read(out)
    assert [r["cpus"] for r in rows] == [cpulist(sorted(os.sched_getaffinity(0)))] * 2 + [None]
    case = by_case(rows)

    again = hil("campaign", str(path), "--out", str(out))
    assert again.returncode == 2 and "pass --resume" in again.stderr
    assert results.read(out) == rows  # nothing lost
    resumed = hil("campaign", str(path), "--out", str(out), "--resume", "--workers", "1", env=ray_env)
    assert "3 points, 2 already in" in resumed.stdout and "1 to run" in resumed.stdout, resumed.stdout + resumed.stderr
    after = by_case(results.read(out))
    assert after["pi"] == case["pi"] and after["ct"] == case["ct"]
    assert after["killed"]["status"] == "failed" and after["killed"]["started_at"] > case["killed"]["started_at"]


@needs_strace
def test_a_campaign_on_a_ray_head_started_by_the_test(tmp_path, ray_env):
    """`ray start --head --node-ip-address 127.0.0.1` with the dashboard and usage statistics
    off and the campaign's loopback environment, a campaign joining it with --address, its
    table read back; the head's sockets and connect()s all on loopback."""
    port = free_tcp_port()
    trace = tmp_path / "head.strace"
    command = [str(Path(sys.executable).parent / "ray"), "start", "--head", "--node-ip-address", "127.0.0.1",
               "--port", str(port), "--include-dashboard=false", "--disable-usage-stats", "--num-cpus", "2",
               "--temp-dir", ray_env["RAY_TMPDIR"], "--block"]
    tracer = subprocess.Popen(traced(command, trace), env={**ENV, **ray_env, **LOOPBACK_ENV}, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    tree: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert tracer.poll() is None and time.monotonic() < deadline, "the Ray head did not come up"
                time.sleep(0.5)
        path = campaign_file(tmp_path, 'name = "joined"\nset = ["run.duration=0.5", "run.stall_timeout=60.0"]\n'
                                       '[grid]\nbase = ["stewart_pi_traj1_ideal", "stewart_ct_traj1_ideal"]\n')
        out = tmp_path / "out"
        done = hil("campaign", str(path), "--address", f"127.0.0.1:{port}", "--out", str(out), env=ray_env)
        print(done.stdout, done.stderr)
        assert done.returncode == 0, done.stderr
        tree = process_tree(tracer.pid)
        sockets = sockets_of(tree)
        rows = results.read(out)
        assert [(r["base"], r["status"]) for r in rows] == [("stewart_pi_traj1_ideal", "completed"),
                                                           ("stewart_ct_traj1_ideal", "completed")]
        for row in rows:
            assert row["node"] == socket.gethostname()
            assert metrics_from_log(out / row["log"])["joint_rmse_m"] == row["joint_rmse_m"]
            assert math.isfinite(row["wall_time_s"]) and row["wall_time_s"] > 0
    finally:
        tree |= process_tree(tracer.pid)
        head = [pid for pid in tree if Path(f"/proc/{pid}/cmdline").exists()
                and b"--block" in Path(f"/proc/{pid}/cmdline").read_bytes() and pid != tracer.pid]
        for pid in head:  # `ray start --block` ends the head's Ray processes on SIGTERM
            subprocess.run(["kill", "-TERM", str(pid)], check=False)
        tracer.wait(timeout=60)
        for pid in tree:  # any left over: only processes of this head
            cmdline = Path(f"/proc/{pid}/cmdline")
            if cmdline.exists() and ray_env["RAY_TMPDIR"].encode() in cmdline.read_bytes():
                subprocess.run(["kill", "-9", str(pid)], check=False)
    assert_loopback(sockets, trace)
