"""The whole pipeline on its defaults: fly, downlink, record, and (for ``lvdc demo``) decode.

The simulator and the decoders never import each other (DESIGN.md); this module is where a run
is handed from one to the other, through the recordings on disk.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from pathlib import Path
from typing import Callable

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["run_mission", "run_demo", "downlink_config"]


def downlink_config(scenario, seed: int = 0):
    """The scenario's [downlink] section (and launch epoch) as a DownlinkConfig."""
    from lvdc.telemetry.downlink import DownlinkConfig

    m = scenario.mission
    epoch = dt.datetime.fromisoformat(m["launch_epoch_utc"].replace("Z", "+00:00"))
    epoch_ns = int(epoch.timestamp()) * 1_000_000_000 + epoch.microsecond * 1000
    dl = scenario.sections.get("downlink", {})
    return DownlinkConfig(
        words_per_minute=int(dl.get("words_per_minute", 200)),
        elevation_mask_deg=float(dl.get("elevation_mask_deg", 5.0)),
        buffer_words=int(dl.get("buffer_words", 2048)),
        slots_per_frame=int(dl.get("slots_per_frame", 64)),
        station_clock_sigma_ms=float(dl.get("station_clock_sigma_ms", 2.0)),
        bit_error_rate=float(dl.get("bit_error_rate", 0.0)),
        fade_s=float(dl.get("fade_s", 0.0)),
        edge_dropout=float(dl.get("edge_dropout", 0.0)),
        launch_epoch_ns=epoch_ns,
        grr_before_liftoff_s=float(m["t_grr_to_launch_commit_s"]) + float(m["t_launch_commit_to_liftoff_s"]),
        seed=seed,
    )


def _write_json(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=float) + "\n")
    os.replace(tmp, path)


#: The steps of :func:`run_mission`, as its ``progress`` names them, with the fraction each ends at.
MISSION_STEPS = (("simulating", 0.8), ("planning the downlink", 0.9), ("writing recordings", 0.95),
                 ("writing downlink tables", 1.0))


def run_mission(out_dir: str | Path, *, scenario=None, orbits: float = 4, seed: int = 0,
                progress: Callable[[float, str], None] | None = None) -> dict:
    """Simulate, then downlink: writes the run files, ``recordings/`` and the telemetry figures.

    ``progress(fraction, step)`` is called with the fraction of the whole job done (0..1) and the
    step running (:data:`MISSION_STEPS`); the fraction is measured while simulating and stands
    still within the other steps, which are not measurable.
    """
    from lvdc.simulator.run import simulate, write_run
    from lvdc.simulator.scenario import load_scenario
    from lvdc.telemetry.downlink import plan_downlink, write_recordings

    sc = scenario or load_scenario(None)
    out = Path(out_dir)
    def step(name: str, f: float | None = None) -> None:
        if progress:
            start = dict(MISSION_STEPS)
            before = [end for n, end in MISSION_STEPS if end < start[name]]
            lo = max(before) if before else 0.0
            progress(lo if f is None else lo + (start[name] - lo) * f, name)

    result = simulate(sc, orbits=orbits, seed=seed, progress=(lambda f: step("simulating", f)) if progress else None)
    write_run(result, out)
    step("planning the downlink")
    cfg = downlink_config(sc, seed)
    truth = result.table.select(["t_grr_s", "truth_x_eci_m", "truth_y_eci_m", "truth_z_eci_m"]
                                + [c for c in result.table.column_names if not c.startswith("truth_")
                                   and c != "t_grr_s"]).to_pandas()
    dl = plan_downlink(result.telemetry_requests.to_pandas(), truth, config=cfg)
    step("writing recordings")
    rec_dir = out / "recordings"
    if rec_dir.exists():
        for p in rec_dir.glob("*.lvdc"):
            p.unlink()
    paths = write_recordings(dl, rec_dir)
    step("writing downlink tables")
    for name, df in (("downlink_sent", dl.sent), ("downlink_not_sent", dl.not_sent),
                     ("compression_blocks", dl.compression), ("buffer_fill", dl.buffer_fill)):
        tmp = out / f".{name}.parquet.tmp"
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp, compression="zstd")
        os.replace(tmp, out / f"{name}.parquet")
    summary = dict(result.summary)
    summary["telemetry"] = dl.stats | {
        "recordings": [str(p.relative_to(out)) for p in paths],
        "passes": [{"station": p.station, "aos_t_grr_s": p.aos_s, "los_t_grr_s": p.los_s,
                    "max_elevation_deg": p.max_elevation_deg} for p in dl.passes],
        "grr_utc_ns": cfg.grr_ns,
    }
    _write_json(out / "summary.json", summary)
    if progress:
        progress(1.0, "writing downlink tables")
    return summary


def run_demo(out_dir: str | Path, *, orbits: float = 4, seed: int = 0,
             progress: Callable[[str, float], None] | None = None) -> dict:
    """simulate -> record -> decode -> archive, on the defaults; returns what a newcomer should see.

    ``progress(step, fraction)`` names the step running (those of :func:`run_mission`, then
    ``"decoding: STEP"`` with the decoder's own steps) and the fraction of the whole demo done, 0..1;
    the mission is the first 0.6 of it, the decode the rest.
    """
    from lvdc.archive.build import build_archive

    out = Path(out_dir)
    run = out / "run"

    def mission_step(f: float, step: str) -> None:
        progress(step, 0.6 * f)

    high = [0.6]

    def decode_step(done: int, total: int, step: str) -> None:
        # build_archive's progress(done, total, step); a total of 0 is a step it cannot measure.
        # The bar never runs backwards.
        if step == "decoding" and total > 0 and done >= total:
            # every recording is read; the archive (and MCAP) is being written, which
            # build_archive does not measure
            progress("decoding: writing the archive and MCAP", None)
            return
        if total > 0:
            high[0] = max(high[0], 0.6 + 0.4 * min(done / total, 1.0))
        progress(step if step.startswith("decoding") else f"decoding: {step}", high[0] if total > 0 else None)

    summary = run_mission(run, orbits=orbits, seed=seed, progress=mission_step if progress else None)
    # the demo owns its folder: rerunning it replaces the archive and MCAP it wrote before (and only
    # those: a folder there that is not an lvdc archive is still refused)
    manifest = build_archive([run / "recordings"], out / "archive", mcap_path=out / "sa203.mcap",
                             mission="SA-203", overwrite=True, progress=decode_step if progress else None)
    if progress:
        progress("done", 1.0)
    ins = summary["insertion"]
    tel = summary["telemetry"]
    return {
        "insertion": {k: ins[k] for k in ("t_liftoff_s", "velocity_m_s", "altitude_m", "flight_path_angle_deg",
                                          "inclination_deg", "descending_node_deg", "perigee_altitude_m",
                                          "apogee_altitude_m")},
        "stations": [{"station": p["station"], "aos_t_grr_s": p["aos_t_grr_s"], "los_t_grr_s": p["los_t_grr_s"]}
                     for p in tel["passes"]],
        "telemetry": {k: tel[k] for k in ("words_sent", "max_words_in_60s", "mean_words_per_min",
                                          "compressed_samples_taken", "compressed_samples_dumped",
                                          "compressed_samples_lost", "buffer_high_water_words")},
        "archive": {"samples": manifest["totals"]["samples"], "compressed_samples": manifest["compressed"]["samples"],
                    "quantities": len(manifest["samples_per_quantity"]),
                    "issues": manifest["issues"], "status": manifest["status"], "reconciles": manifest["reconciles"]},
        "files": {"run": str(run), "recordings": str(run / "recordings"), "archive": str(out / "archive"),
                  "mcap": str(out / "sa203.mcap")},
    }
