"""MCAP export of an archive's samples, plottable in Foxglove.

One channel per measurement group (``/lvdc/<group>``), JSON messages with a JSON schema, one
message per sample carrying the quantity's value under its mnemonic, plus ``timestamp``,
``t_grr_s``, ``station`` and ``quality``. Messages are written in global ``log_time`` order, zstd
chunks, with units and the dictionary's identity in channel metadata and a file Metadata record.

Time: ``log_time`` is the sample's time in ns since the Unix epoch. MCAP timestamps are unsigned,
so they cannot hold dates before 1970 (AS-203 flew in 1966): for such a mission ``log_time`` is
instead ns since guidance reference release, and the Metadata record ``lvdc`` says so
(``log_time_epoch = "grr"``, with ``grr_utc``); every message still carries the true UTC. Words the
clock correction places less than a second before GRR (estimation noise) are held at 0.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
from mcap.writer import CompressionType, Writer

from lvdc import __version__
from lvdc.errors import ArchiveError

__all__ = ["write_mcap"]


def _finite(v: float):
    return v if math.isfinite(v) else None


def write_mcap(archive_dir: str | Path, path: str | Path) -> dict:
    """Write ``path`` from ``archive_dir``'s samples; returns a summary for the manifest."""
    root = Path(archive_dir)
    manifest = json.loads((root / "manifest.json").read_text())
    dict_rows = json.loads((root / "_dictionary.json").read_text())
    group_of = {r["name"]: r["group"] for r in dict_rows}
    unit_of = {r["name"]: r["unit"] for r in dict_rows}
    samples_dir = root / "samples"
    if samples_dir.exists():
        table = ds.dataset(samples_dir, format="parquet", partitioning="hive").to_table(
            columns=["time", "t_grr_s", "name", "value", "quality", "station"])
        table = table.sort_by([("time", "ascending")])
    else:
        table = None
    grr_ns = int(manifest["grr_utc_ns"])
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    n = 0 if table is None else table.num_rows
    t_ns = np.empty(0, np.int64) if table is None else table.column("time").cast("int64").to_numpy()
    epoch = "unix" if (t_ns.size == 0 or t_ns.min() >= 0) else "grr"
    log_times = t_ns if epoch == "unix" else t_ns - grr_ns
    if log_times.size and log_times.min() < -1_000_000_000:
        raise ArchiveError(f"a sample precedes guidance reference release by {-log_times.min() / 1e9:.3f} s: "
                           "no MCAP timestamp of this archive can hold it")
    # the clock-offset estimate can put the first words a few microseconds before GRR: hold them at 0
    log_times = np.maximum(log_times, 0)
    groups = sorted({g for g in group_of.values()})
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD, chunk_size=1 << 20)
            w.start(profile="", library=f"lvdc/{__version__}")
            w.add_metadata("lvdc", {"mission": str(manifest["mission"]), "dictionary": manifest["dictionary"]["name"],
                                    "dictionary_sha256": manifest["dictionary"]["sha256"],
                                    "log_time_epoch": epoch, "grr_utc": str(manifest["grr_utc"])})
            channel = {}
            for g in groups:
                names = [r["name"] for r in dict_rows if r["group"] == g]
                props = {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                                        "nsec": {"type": "integer"}}},
                         "t_grr_s": {"type": "number"}, "station": {"type": "string"},
                         "quality": {"type": "integer"}}
                props.update({nm: {"type": ["number", "null"], "description": unit_of[nm]} for nm in names})
                schema = {"type": "object", "title": f"lvdc.{g}", "properties": props}
                sid = w.register_schema(name=f"lvdc.{g}", encoding="jsonschema", data=json.dumps(schema).encode())
                channel[g] = w.register_channel(
                    topic=f"/lvdc/{g}", message_encoding="json", schema_id=sid,
                    metadata={"units": json.dumps({nm: unit_of[nm] for nm in names}),
                              "dictionary_sha256": manifest["dictionary"]["sha256"], "log_time_epoch": epoch})
            seq = {g: 0 for g in groups}
            if n:
                names = table.column("name").to_pylist()
                values = table.column("value").to_numpy()
                tg = table.column("t_grr_s").to_numpy()
                qual = table.column("quality").to_numpy()
                stations = table.column("station").to_pylist()
                for k in range(n):
                    nm = names[k]
                    g = group_of.get(nm)
                    if g is None:
                        continue
                    t = int(t_ns[k])
                    msg = {"timestamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000},
                           "t_grr_s": float(tg[k]), "station": str(stations[k]), "quality": int(qual[k]),
                           nm: _finite(float(values[k]))}
                    lt = int(log_times[k])
                    w.add_message(channel[g], log_time=lt, publish_time=lt, sequence=seq[g],
                                  data=json.dumps(msg, allow_nan=False, separators=(",", ":")).encode())
                    seq[g] += 1
            w.finish()
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {"file": str(out), "messages": int(sum(seq.values())), "channels": len(groups),
            "messages_per_channel": {f"/lvdc/{g}": c for g, c in seq.items() if c}, "log_time_epoch": epoch}
