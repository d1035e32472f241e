"""``hil campaign``: read and check the campaign, skip what ``--resume`` finds done, run the
rest on Ray, write each run's log and row as it ends, then the report.

OUT (default ``logs/NAME-UTCTIME``) holds ``results.parquet``, ``results.csv``, ``logs/``
(every run's MCAP log, sent back from the node that ran it), ``report.md`` and ``plots/``.
"""

from __future__ import annotations

import datetime as dt
import secrets
import time
from pathlib import Path

from hil_configs import bundled_campaign
from io_bridge.campaign import results
from io_bridge.campaign.execute import execute
from io_bridge.campaign.progress import show_progress
from io_bridge.campaign.report import write_report
from io_bridge.campaign.spec import Campaign, check_points, load_campaign
from io_bridge.config.load import file_or_bundled
from io_bridge.errors import HilError
from io_bridge.run.launch import check


class CampaignError(HilError):
    """A campaign that cannot start: its output folder or options."""


def campaign_path(name: str | Path) -> Path:
    """A campaign file: a path, or the name of a bundled campaign (``stewart_payload``)."""
    return file_or_bundled(name, bundled_campaign)


def points_table(campaign: Campaign) -> str:
    """The points as a markdown table (``--dry-run``)."""
    columns = campaign.columns
    lines = ["| index | point | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    lines += [f"| {p.index} | {p.key} | " + " | ".join(str(p.params.get(c, "")) for c in columns) + " |"
              for p in campaign.points]
    return "\n".join(lines)


def run_campaign(path, out=None, workers: int | None = None, address: str | None = None, resume: bool = False,
                 dry_run: bool = False, echo=print) -> int:
    """The whole campaign; 0 when every run completed, 1 when one did not (its row says why)."""
    campaign = load_campaign(campaign_path(path))
    check_points(campaign, check)
    if dry_run:
        echo(points_table(campaign))
        echo(f"{len(campaign.points)} points, each checked as its run will be")
        return 0
    if workers is not None and workers < 1:
        raise CampaignError(f"--workers must be >= 1, got {workers}")
    if resume and out is None:
        raise CampaignError("--resume needs the --out DIR of the campaign to go on with")
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    folder = Path(out) if out is not None else Path("logs") / f"{campaign.name}-{stamp}"
    rows = results.read(folder)
    if rows and not resume:
        raise CampaignError(f"{folder} holds a campaign's results: pass --resume to go on with it, or another --out")
    done = {r["point"] for r in rows if r["status"] != "failed"}
    todo = [p for p in campaign.points if p.key not in done]
    echo(f"campaign {campaign.name}: {len(campaign.points)} points, {len(campaign.points) - len(todo)} already "
         f"in {folder / results.PARQUET}, {len(todo)} to run")
    nonce = secrets.token_hex(3)  # two campaigns on one cluster never share a run name
    names = [f"{campaign.name}-{p.index:03d}-{nonce}" for p in todo]
    jobs = [(name, p.base_text, p.run_overrides(name)) for name, p in zip(names, todo)]
    started, failed = time.time(), 0
    try:
        for finished, (i, outcome, _, _) in enumerate(execute(jobs, address, workers) if todo else (), 1):
            log = None
            (folder / "logs").mkdir(parents=True, exist_ok=True)
            if outcome.log_bytes is not None:
                log = Path("logs") / outcome.log_name
                (folder / log).write_bytes(outcome.log_bytes)
            rows = [r for r in rows if r["point"] != todo[i].key] + [results.make_row(todo[i], outcome, log and str(log))]
            results.write(folder, rows, campaign.columns)
            failed += outcome.status != "completed"
            show_progress(finished, failed, len(todo), time.time() - started)
    except KeyboardInterrupt:
        raise CampaignError(f"interrupted: {len(rows)} of {len(campaign.points)} runs are in {folder / results.PARQUET}; "
                            f"go on with --resume --out {folder}") from None
    report = write_report(folder, campaign, rows)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("completed", "aborted", "failed")}
    echo(f"{len(rows)} runs: {counts['completed']} completed, {counts['aborted']} aborted, {counts['failed']} failed")
    echo(f"results: {folder / results.PARQUET} and {results.CSV}")
    echo(f"report: {report}")
    return 0 if counts["completed"] == len(rows) else 1
