#!/usr/bin/env python3
"""Summarise a Rerun recording with the official Python SDK (rerun-sdk), as JSON.

For every entity of the first recording store: rows logged, the timelines it is on, the
range of `robot_time` (s) and, for points and line strips, the range of their coordinates
(`xyz_min`, `xyz_max`, m), for scalars their range (`scalar_min`, `scalar_max`), and the
distinct texts and labels logged (`texts`, at most 50). Also the number of blueprint stores. The Rust tests compare this
with what the agent says it logged, so the file is checked by a reader no one here wrote.
"""
import json
import sys
from collections import defaultdict

import pyarrow.compute as pc
import rerun.experimental as rx

POSITION_COLUMNS = ("Points3D:positions", "LineStrips3D:strips")
TEXT_COLUMNS = ("TextLog:text", "Points3D:labels", "Boxes3D:labels", "LineStrips3D:labels")
MAX_TEXTS = 50


def xyz_range(column):
    """Min and max of x, y, z over a column of (lists of) fixed-size-3 float lists."""
    values = column
    while not hasattr(values.type, "list_size"):
        values = pc.list_flatten(values)
    flat = values.flatten().to_numpy(zero_copy_only=False)
    if flat.size == 0:
        return None
    xyz = flat.reshape(-1, 3)
    return xyz.min(axis=0).tolist(), xyz.max(axis=0).tolist()


def main(path: str) -> None:
    reader = rx.RrdReader(path)
    entities = defaultdict(lambda: {"rows": 0, "timelines": set(), "t_min": None, "t_max": None, "xyz_min": None, "xyz_max": None,
                                      "scalar_min": None, "scalar_max": None, "texts": []})
    for chunk in reader.stream():
        e = entities[chunk.entity_path]
        e["rows"] += chunk.num_rows
        e["timelines"] |= set(chunk.timeline_names)
        batch = chunk.to_record_batch()
        for name in POSITION_COLUMNS:
            if name in batch.schema.names:
                r = xyz_range(batch.column(batch.schema.get_field_index(name)))
                if r is not None:
                    lo, hi = r
                    e["xyz_min"] = lo if e["xyz_min"] is None else [min(a, b) for a, b in zip(e["xyz_min"], lo)]
                    e["xyz_max"] = hi if e["xyz_max"] is None else [max(a, b) for a, b in zip(e["xyz_max"], hi)]
        for name in TEXT_COLUMNS:
            if name in batch.schema.names:
                for t in pc.list_flatten(batch.column(batch.schema.get_field_index(name))).to_pylist():
                    if t is not None and t not in e["texts"] and len(e["texts"]) < MAX_TEXTS:
                        e["texts"].append(t)
        if "Scalars:scalars" in batch.schema.names:
            vals = pc.list_flatten(batch.column(batch.schema.get_field_index("Scalars:scalars")))
            if len(vals):
                lo, hi = pc.min(vals).as_py(), pc.max(vals).as_py()
                e["scalar_min"] = lo if e["scalar_min"] is None else min(e["scalar_min"], lo)
                e["scalar_max"] = hi if e["scalar_max"] is None else max(e["scalar_max"], hi)
        if "robot_time" in chunk.timeline_names:
            col = batch.column(batch.schema.get_field_index("robot_time"))
            # A duration timeline is stored as nanoseconds.
            secs = [v.as_py() / 1e9 for v in col.cast("int64") if v.is_valid]
            if secs:
                lo, hi = min(secs), max(secs)
                e["t_min"] = lo if e["t_min"] is None else min(e["t_min"], lo)
                e["t_max"] = hi if e["t_max"] is None else max(e["t_max"], hi)
    out = {
        "recordings": len(reader.recordings()),
        "blueprints": len(reader.blueprints()),
        "entities": {k: {**v, "timelines": sorted(v["timelines"])} for k, v in entities.items()},
    }
    json.dump(out, sys.stdout, indent=1)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: rrd_summary.py FILE.rrd")
    main(sys.argv[1])
