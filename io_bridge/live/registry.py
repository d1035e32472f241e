"""Where a live run leaves its operator credentials for its own user: one file per run,
``RUNS_DIR/<run_id>.json`` (mode 0600 in a folder of mode 0700), written when the run's link
opens and removed when it closes.  ``RUNS_DIR`` is ``$HIL_RUNS_DIR``, else
``$XDG_RUNTIME_DIR/hil/runs``, else ``~/.cache/hil/runs``.  Another user of the host cannot
read it, so cannot watch or act on the run (the bridge admits only these credentials)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from controller_service.protocol.access import Credentials
from io_bridge.errors import HilError


def runs_dir() -> Path:
    base = os.environ.get("HIL_RUNS_DIR")
    if base:
        path = Path(base)
    elif os.environ.get("XDG_RUNTIME_DIR"):
        path = Path(os.environ["XDG_RUNTIME_DIR"]) / "hil" / "runs"
    else:
        path = Path.home() / ".cache" / "hil" / "runs"
    path.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(path, 0o700)
    return path


@dataclass(frozen=True)
class RunAccess:
    """How to reach a live run: its zenoh endpoint and the operator's credentials, and the
    MCAP log it writes (its metadata, written before tick 0, reads while the run runs)."""

    run_id: str
    endpoint: str
    credentials: Credentials
    pid: int  # the bridge's process
    log: Path

    @property
    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def publish(run_id: str, endpoint: str, credentials: Credentials, log: Path) -> Path:
    """Leave the run's access for its user (module docstring)."""
    path = runs_dir() / f"{run_id}.json"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump({"run_id": run_id, "endpoint": endpoint, "user": credentials.user,
                   "password": credentials.password, "pid": os.getpid(), "log": str(log)}, f)
    return path


def withdraw(run_id: str) -> None:
    (runs_dir() / f"{run_id}.json").unlink(missing_ok=True)


def lookup(run_id: str) -> RunAccess:
    """The access of live run ``run_id``; HilError naming it when there is none."""
    path = runs_dir() / f"{run_id}.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        live = live_runs()
        raise HilError(f"no live run {run_id!r} on this machine for this user"
                       + (f"; live: {', '.join(live)}" if live else "")) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise HilError(f"run {run_id}: its access file {path} does not read ({exc})") from None
    access = RunAccess(data["run_id"], data["endpoint"], Credentials(data["user"], data["password"]), data["pid"],
                       Path(data["log"]))
    if not access.alive:
        path.unlink(missing_ok=True)
        raise HilError(f"run {run_id!r} has ended")
    return access


def live_runs() -> list[str]:
    """The ids of this user's runs whose bridge is alive; the files of those that were killed
    before they could withdraw are removed."""
    out = []
    for path in sorted(runs_dir().glob("*.json")):
        try:
            lookup(path.stem)
        except HilError:
            continue
        out.append(path.stem)
    return out
