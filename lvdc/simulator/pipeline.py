"""The sending pipeline: fly SA-203, downlink its telemetry and write the station recordings.

``run_mission(out_dir)`` is ``lvdc simulate``: :func:`lvdc.simulator.run.simulate` and
:func:`~lvdc.simulator.run.write_run`, then :func:`~lvdc.simulator.downlink.plan_downlink` on the
station passes the flight computed (once, for its ground-command visibility) and
:func:`~lvdc.simulator.downlink.write_recordings`: ``RUN/recordings/``, the downlink tables and the
``telemetry`` section of ``RUN/summary.json``. ``downlink_config`` turns a scenario's
``[downlink]`` section (defaults: :class:`~lvdc.simulator.downlink.DownlinkConfig`) and launch
epoch into the downlink's settings.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Callable

import pyarrow as pa

from lvdc._files import atomic_write_text
from lvdc.errors import RecordingError
from lvdc.simulator.compression_buffer import III_M_QUANTITIES
from lvdc.simulator.downlink import PRODUCER, SCENARIO_KEYS, DownlinkConfig, plan_downlink, write_recordings
from lvdc.simulator.run import simulate, write_parquet, write_run
from lvdc.simulator.scenario import load_scenario
from lvdc.telemetry.recording import RecordingReader

__all__ = ["run_mission", "downlink_config", "MISSION_STEPS"]


def downlink_config(scenario, seed: int = 0) -> DownlinkConfig:
    """The scenario's [downlink] section (and launch epoch) as a DownlinkConfig."""
    m = scenario.mission
    epoch = dt.datetime.fromisoformat(m["launch_epoch_utc"].replace("Z", "+00:00"))
    epoch_ns = int(epoch.timestamp()) * 1_000_000_000 + epoch.microsecond * 1000
    dl = scenario.downlink
    defaults = DownlinkConfig()
    # each key as the type of its DownlinkConfig default (a scenario number may be written 200.0)
    return DownlinkConfig(
        **{key: type(getattr(defaults, key))(dl[key]) for key in SCENARIO_KEYS},
        launch_epoch_ns=epoch_ns,
        grr_before_liftoff_s=float(m["t_grr_to_launch_commit_s"]) + float(m["t_launch_commit_to_liftoff_s"]),
        seed=seed,
    )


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
    # only the columns the downlink reads (time, position, the section III.M quantities the
    # compression buffer samples): the whole table as pandas cost 0.3 s more (issue 17)
    truth = result.table.select(["t_grr_s", "truth_x_eci_m", "truth_y_eci_m", "truth_z_eci_m"]
                                + [c for c in III_M_QUANTITIES if c in result.table.column_names]).to_pandas()
    dl = plan_downlink(result.telemetry_requests.to_pandas(), truth, config=cfg, passes=result.passes)
    step("writing recordings")
    rec_dir = out / "recordings"
    _remove_own_recordings(rec_dir)
    paths = write_recordings(dl, rec_dir)
    step("writing downlink tables")
    for name, df in (("downlink_sent", dl.sent), ("downlink_not_sent", dl.not_sent),
                     ("compression_blocks", dl.compression), ("buffer_fill", dl.buffer_fill)):
        write_parquet(pa.Table.from_pandas(df, preserve_index=False), out / f"{name}.parquet")
    summary = dict(result.summary)
    summary["telemetry"] = dl.stats | {
        "recordings": [str(p.relative_to(out)) for p in paths],
        "passes": [{"station": p.station, "aos_t_grr_s": p.aos_s, "los_t_grr_s": p.los_s,
                    "max_elevation_deg": p.max_elevation_deg} for p in dl.passes],
        "grr_utc_ns": cfg.grr_ns,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    if progress:
        progress(1.0, "writing downlink tables")
    return summary


def _remove_own_recordings(rec_dir: Path) -> None:
    """Remove the recordings an earlier run wrote into ``rec_dir`` (their header names this
    pipeline's producer), so a new run's passes are not mixed with old ones; lvdc deletes only what
    it wrote (DESIGN.md, invariant 6): any other file there is left as it is."""
    if not rec_dir.is_dir():
        return
    for p in sorted(rec_dir.glob("*.lvdc")):
        try:
            with RecordingReader(p) as r:
                ours = r.header.metadata.get("producer") == PRODUCER
        except RecordingError:
            ours = False
        if ours:
            p.unlink()
