"""A rerun recording (.rrd) read back through rerun's Python API, for the tests of ``hil review``."""

from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr


class Rrd:
    """An .rrd read back through rerun's Python API (rerun 0.41: rerun.chunk.RrdReader; the
    old rerun.dataframe module is gone): per entity, its temporal rows sorted by sim_time."""

    def __init__(self, path: Path):
        reader = rr.chunk.RrdReader(path)
        self.recordings, self.blueprints = reader.recordings(), reader.blueprints()
        self.static: dict[str, dict] = defaultdict(dict)
        rows: dict[str, list] = defaultdict(list)
        for chunk in reader.stream():
            batch = chunk.to_record_batch()
            columns = {name: (col.cast(pa.int64()) if pa.types.is_duration(col.type) else col).to_pylist()
                       for name, col in zip(batch.schema.names, batch.columns)}  # durations in ns
            if chunk.is_static:
                self.static[chunk.entity_path].update({k: v[-1] for k, v in columns.items() if ":" in k})
                continue
            for i in range(chunk.num_rows):
                rows[chunk.entity_path].append({k: v[i] for k, v in columns.items()})
        self.rows = {e: sorted(r, key=lambda x: x.get("sim_time", 0)) for e, r in rows.items()}

    def entities(self) -> set[str]:
        return set(self.rows) | set(self.static)

    def times(self, entity: str) -> np.ndarray:
        return np.array([r["sim_time"] for r in self.rows[entity]]) * 1e-9

    def column(self, entity: str, component: str) -> list:
        return [r[component] for r in self.rows[entity]]

    def text(self, entity: str) -> str:
        return self.static[entity]["TextDocument:text"][0]


def download(url: str, folder: Path, settle: float = 1.5, timeout: float = 120) -> Path:
    """The recording a rerun gRPC server (a relay, as the web viewer reads it) serves at
    ``url``, saved by rerun's own client (``rerun download``) into ``folder``: once the file
    has stopped growing for ``settle`` s (a live relay's stream never ends), the client is
    stopped and the file's path returned."""
    import os
    import signal
    import subprocess
    import sys
    import time

    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "output.rrd"
    client = subprocess.Popen([str(Path(sys.executable).with_name("rerun")), "download", url, "-o", str(folder)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        size, since, deadline = -1, time.monotonic(), time.monotonic() + timeout
        while time.monotonic() < deadline:
            now = out.stat().st_size if out.exists() else 0
            if now != size:
                size, since = now, time.monotonic()
            elif size > 0 and time.monotonic() - since >= settle:
                return out
            time.sleep(0.1)
        raise TimeoutError(f"rerun download {url}: {size} bytes after {timeout} s")
    finally:  # the rerun command and the binary it runs: the client's process group
        os.killpg(client.pid, signal.SIGTERM)
        client.wait(timeout=30)
