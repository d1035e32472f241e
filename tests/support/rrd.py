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
