"""Run a flight: GRR through S-IVB cutoff at the powered minor-loop rate, then N orbits of coast.

``simulate(scenario) -> SimulationResult``; ``write_run(result, out_dir)`` writes
``truth.parquet``, ``telemetry_requests.parquet``, ``events.parquet`` and ``summary.json``
atomically.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lvdc._files import atomic_path, atomic_write_text
from lvdc.errors import ArchiveError, SimulationError
from lvdc.simulator import earth, truth
from lvdc.simulator.columns import COL, COLUMNS, FP_UNITS, TRUTH_STORED, TRUTH_UNITS
from lvdc.simulator.flight_program import FlightProgram, PoweredCycle, coast_cycle
from lvdc.simulator.scenario import Scenario, check_faults, default_scenario
from lvdc.simulator.sequencing import FlightEvents, Sequencer, sequence_table
from lvdc.simulator.stations import Pass, PadFrame, find_passes, load_stations
from lvdc.simulator.summary import flight_summary, flown_orbit, orbit_elements
from lvdc.simulator.vehicle import Vehicle

__all__ = ["SimulationResult", "simulate", "write_run", "write_parquet", "MAX_MISSION_S", "MAX_ORBITS"]

#: The longest mission flown: 3 days from GRR to the end of coast. Beyond it nothing is validated
#: (stations, buffer, the dump time tags' rollover, docs/FORMAT.md section 4.1).
MAX_MISSION_S = 3 * 86_400.0
#: Orbits accepted before flying: the SA-203 orbit (cutoff at GRR + 445 s, nodal period 5,264 s)
#: ends 48 orbits at GRR + 253,099 s, inside MAX_MISSION_S with 1.6 h to spare for another
#: scenario's orbit; the mission's exact end (cutoff + orbits x nodal period) is checked again at
#: cutoff.
MAX_ORBITS = 48.0
#: powered-flight table rows set to NaN at a time (simulate)
_NAN_BLOCK_ROWS = 1024

@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class SimulationResult:
    """What one simulation produced.

    Attributes
    ----------
    table : ``pyarrow.Table``, one row per minor loop (truth and flight-program columns).
    telemetry_requests : ``pyarrow.Table`` (t_grr_s, name, value, kind, phase).
    summary : dict (insertion, events, navigation errors), JSON-serializable.
    scenario : the scenario that was flown.
    events : ``pyarrow.Table`` of every flight event (``RUN/events.parquet``; docs/sequencing.md).
    passes : the MSFN station passes of the flown trajectory above the ``[downlink]`` elevation
        mask, sorted by AOS (:func:`lvdc.simulator.stations.find_passes`): computed once, for the
        ground commands' station visibility, and handed on to the downlink.
    """

    table: pa.Table
    telemetry_requests: pa.Table
    summary: dict
    scenario: Scenario
    events: pa.Table | None = None
    passes: tuple[Pass, ...] | None = None


def simulate(scenario: Scenario | None = None, orbits: float = 4, seed: int = 0,
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Fly SA-203: GRR, S-IB boost, S-IVB IGM burn to velocity cutoff, then ``orbits`` orbits.

    Parameters
    ----------
    scenario : mission constants (default: the packaged SA-203 scenario).
    orbits : number of nodal revolutions of the orbit flown (measured on the propagated truth;
        two-body periods if it completes none) to coast after cutoff (0 stops after orbit navigation
        starts).
    seed : seed of the accelerometer noise generator.
    progress : optional callable(fraction_done in [0, 1]).

    Raises
    ------
    SimulationError
        ``orbits`` is outside [0, :data:`MAX_ORBITS`] (before flying), the mission would end after
        :data:`MAX_MISSION_S` (3 days, checked at cutoff), the vehicle crashes, the guidance
        diverges, or cutoff never comes.
    """
    sc = scenario if scenario is not None else default_scenario()
    if not 0 <= orbits <= MAX_ORBITS:
        raise SimulationError(f"orbits must be in [0, {MAX_ORBITS:g}] (a mission of at most 3 days), got {orbits}")
    rng = np.random.default_rng(seed)
    m, e, seq_cfg = sc.mission, sc.earth, sc.sequence
    k_north = earth.north_axis(m.launch_latitude_deg, m.firing_azimuth_deg)
    veh = Vehicle(sc)
    faults = check_faults(sc)
    seq = Sequencer(sequence_table(seq_cfg),
                    readback={r["function"]: r["result"] for r in sc.faults.switch_selector_readback})
    fp = FlightProgram(sc, k_north)
    dt = 1.0 / sc.minor_loop.rate_powered_hz
    tr = truth.PoweredTruth(sc, veh, k_north, dt)

    max_steps = int(1200.0 / dt)
    # room for 1,200 s of powered flight, set to NaN a block of rows at a time as the flight reaches
    # it: a flight ends powered flight after ~460 s, and the untouched rest is never paged in (each
    # fresh page costs system time, most on a virtual machine; issue 17)
    rows = np.empty((max_steps, len(COLUMNS)))
    truth_idx = [COL[c] for c in TRUTH_STORED]
    fl = FlightEvents(sc, seq, veh, fp, tr.s, faults)
    cycle = PoweredCycle(sc, fp, seq, fl, rng)
    fl.grr(0.0)
    coast_start_t = None
    i = 0
    while True:
        t = i * dt
        if i >= max_steps:
            raise SimulationError(f"no S-IVB cutoff by t_grr = {t:.1f} s (guidance failed)")
        # ---- signals seen by the LVDC at this minor loop (interrupts and polled discretes)
        if tr.release(t):  # the hold-down arms release (truth)
            seq.note(t, "LIFTOFF (TRUTH)")
            if not faults["liftoff_discrete_failed"]:
                fl.liftoff_discrete(t)
        if not fl.level_sensed and veh.sib_prop_kg <= veh.level_sensor_kg:
            fl.level_sensed = True
            seq.note(t, "S-IB LEVEL SENSORS DRY (TRUTH)")
            if not faults["level_sensor_failed"]:
                fl.on_interrupt(t, 2)
        if tr.oeco_t is not None and not fl.oeco_signalled:
            fl.oeco_signalled = True
            if not faults["oeco_signal_failed"]:
                fl.on_interrupt(t, 5)
        if i % _NAN_BLOCK_ROWS == 0:
            rows[i:i + _NAN_BLOCK_ROWS] = np.nan
        # ---- the flight program's minor loop (a major loop when one is due) writes its columns
        ep, ey, er = cycle.step(i, t, tr.sensed, tr.att, rows[i])
        rows[i, 0] = t
        rows[i, truth_idx] = tr.stored()
        # ---- end of powered flight?
        if fp.cutoff_t is not None and t >= fp.cutoff_t + seq_cfg.orbit_nav_after_tb4_s - 1e-9:
            coast_start_t = t
            n_powered = i + 1
            break
        # ---- truth: control response, then propagate to the next minor loop
        thrust_rec = tr.step(t, ep, ey, er, seq, fl)
        rows[i, COL["truth_thrust_vac_n"]] = thrust_rec
        s = tr.s
        if math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2) < earth.FISCHER_A_M - 30000.0:
            raise SimulationError(f"vehicle below the surface at t_grr = {t:.2f} s")
        if progress is not None and i % 2500 == 0:
            progress(min(0.5, t / 1000.0))
        i += 1

    powered = rows[:n_powered]
    insertion_state = fl.insertion_state
    # ---------------- coast: truth propagation, orbital navigation, coast minor loop ------
    ins = orbit_elements(insertion_state[0][:3], insertion_state[0][3:6], e.mu_m3_s2, k_north,
                         equatorial_radius_m=e.equatorial_radius_m)
    # the orbit flown (J2-J4, drag), measured on the truth propagated from the end of boost
    # navigation: an orbit is a nodal revolution of it (the two-body period where none is flown)
    t_probe, probe = truth.probe_orbit(sc, tr, ins["period_s"])
    flown = flown_orbit(coast_start_t + t_probe, probe[:, :3], probe[:, 3:6], e.mu_m3_s2, k_north,
                        e.equatorial_radius_m, e.flattening)
    period_s = flown["nodal_period_s"] if flown is not None else ins["period_s"]
    coast_rate = sc.minor_loop.rate_coast_hz
    dtc = 1.0 / coast_rate
    t_end = fp.cutoff_t + orbits * period_s
    if t_end > MAX_MISSION_S:
        raise SimulationError(
            f"{orbits:g} orbits of {period_s:.0f} s after cutoff at GRR + {fp.cutoff_t:.0f} s end at "
            f"GRR + {t_end:.0f} s, beyond the {MAX_MISSION_S:.0f} s (3-day) mission limit; "
            f"at most {math.floor((MAX_MISSION_S - fp.cutoff_t) / period_s * 100) / 100:g} orbits fit"
        )
    n_coast = max(0, int(math.floor((t_end - coast_start_t) / dtc)))
    # the whole table in one array, the powered rows copied in once: the coast rows are a view of
    # its tail, so no np.vstack copies the table after the coast is flown (issue 17)
    # column-major: the coast is written and the table read column by column, and each column is
    # then one contiguous buffer that _to_table hands to Arrow without a copy (the strided copies
    # into 28 MB of new Arrow memory were 0.1-0.3 s of the demo; issue 17)
    all_rows = np.empty((n_powered + n_coast, len(COLUMNS)), order="F")
    all_rows[:n_powered] = powered
    coast_rows = all_rows[n_powered:]
    coast_rows.fill(np.nan)
    coast = {"rows": coast_rows, "nav": None}
    t_last = coast_start_t
    reentry = None
    if n_coast > 0:
        traj = truth.coast_trajectory(sc, tr, dtc, n_coast)
        # a decaying orbit ends the mission at the entry interface: nothing below it is flown or sent
        h_m = earth.altitudes(np.ascontiguousarray(traj[:, :3]), k_north[0], k_north[1], k_north[2],
                              e.equatorial_radius_m, e.flattening)
        below = np.flatnonzero(~(h_m >= sc.run.reentry_altitude_m))
        if below.size:
            k = int(below[0])
            reentry = {"t_grr_s": float(coast_start_t + dtc * (k + 1)), "altitude_m": float(h_m[k]),
                       "interface_altitude_m": float(sc.run.reentry_altitude_m),
                       "orbits_flown": float((coast_start_t + dtc * (k + 1) - fp.cutoff_t) / period_s)}
            n_coast = k
            traj = traj[:k]
            all_rows = all_rows[:n_powered + k]
            coast_rows = all_rows[n_powered:]
            coast = {"rows": coast_rows, "nav": None}
    if n_coast > 0:
        t_ml = coast_start_t + dtc * np.arange(1, n_coast + 1)
        # the accelerometers' accumulated velocity along the platform axes, with the counters' phase
        cycle.platform.read(coast_start_t, tr.sensed)
        cum = cycle.platform.read_many(t_ml, traj[:, 7:10]) + cycle.phase
        coast_rows[:, 0] = t_ml
        att, nav = coast_cycle(sc, fp, seq, cycle, coast_start_t, t_ml, tr.att, cum, coast_rows)
        truth.write_coast(coast_rows, traj, tr.sensed + np.cumsum(traj[:, 7:10], axis=0), att)
        coast = {"rows": coast_rows, "nav": nav}
        t_last = t_ml[-1]
    # the flight program's orbital events (time-base 4 outputs, TV sequence, ground commands, ...)
    table_rows = all_rows if n_coast > 0 else powered
    passes = _station_passes(sc, table_rows)
    if sc.ground.require_station_in_view:
        fl.contact = _station_contact(passes)
    fl.issue_due(float(t_last))
    if progress is not None:
        progress(0.9)
    truth.derive_columns(table_rows, k_north, e.equatorial_radius_m, e.flattening)
    summary = flight_summary(sc, fp, seq, ins, insertion_state, table_rows, powered, coast, k_north,
                             orbits, seed, flown)
    summary["sequencing"]["ground_commands_held_or_not_sent"] = fl.ground_log
    summary["end"] = ({"reason": "reentry", **reentry} if reentry is not None else
                      {"reason": "orbits", "t_grr_s": float(t_end), "orbits_flown": float(orbits)})
    table = _to_table(table_rows)
    requests = _telemetry_requests(table_rows, seq, n_powered)
    if progress is not None:
        progress(1.0)
    return SimulationResult(table=table, telemetry_requests=requests, summary=summary, scenario=sc,
                            events=seq.events_table(), passes=passes)


def _station_passes(sc, rows: np.ndarray) -> tuple[Pass, ...]:
    """The MSFN station passes of the trajectory: the same stations, pad frame and elevation mask
    as the downlink (lvdc.simulator.stations, [downlink] section)."""
    r = rows[:, [COL["truth_x_eci_m"], COL["truth_y_eci_m"], COL["truth_z_eci_m"]]]
    mask_deg = float(sc.downlink.elevation_mask_deg)
    return tuple(find_passes(PadFrame(), load_stations(), rows[:, 0], r, mask_deg))


def _station_contact(passes: tuple[Pass, ...]) -> Callable[[float], tuple[str | None, float | None]]:
    """Which MSFN station sees the vehicle at a time, and the next AOS."""

    def contact(t: float) -> tuple[str | None, float | None]:
        for p in passes:  # sorted by AOS
            if p.aos_s <= t <= p.los_s:
                return p.station, None
        later = [p.aos_s for p in passes if p.aos_s > t]
        return None, (min(later) if later else None)

    return contact


def _to_table(rows: np.ndarray) -> pa.Table:
    """The table's columns; a column-major ``rows`` is shared, not copied (Arrow wraps a contiguous
    column's buffer), so nothing may write into ``rows`` after this."""
    fields = []
    arrays = []
    for j, name in enumerate(COLUMNS):
        unit = "s" if name == "t_grr_s" else TRUTH_UNITS.get(name) or FP_UNITS[name]
        fields.append(pa.field(name, pa.float64(), metadata={b"unit": unit.encode()}))
        arrays.append(pa.array(rows[:, j]))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


# Telemetry request groups (AS-206RAM lists, facts section 6)
BOOST_LIST = ["TASEC", "CHIZ", "CHIX", "CHIY", "ACCZ", "ACCX", "ACCY", "THETZ", "THETX", "THETY",
              "TB", "ZS", "XS", "YS", "1/R", "GZ", "GX", "GY", "ZDS", "XDS", "YDS", "V", "ACCT",
              "XDM", "YDM", "ZDM", "F/M", "(M/F)I", "(M/F)S", "IGX", "IGY", "IGZ",
              "LAD1", "LAD2", "LAD3", "LAD4", "LAD5", "T1I", "T2I", "TT", "TAU1", "TAU2",
              "PSI(T)", "X4", "Y4", "Z4", "XV", "YV", "XDV", "YDV", "ZDV", "DXDV", "DYDV", "DZDV",
              "CHITY", "CHITZ", "CHIYP", "CHIZP", "N1", "N2", "N3", "N4", "SMCY", "SMCZ", "ALT"]
COAST_1S = ["TASEC", "TB", "CHIX", "CHIY", "CHIZ", "THETX", "THETY", "THETZ", "MLCHIX",
            "MLCHIY", "MLCHIZ"]
COAST_NAV = ["ACCX", "ACCY", "ACCZ", "ACCT", "XDM", "YDM", "ZDM", "XS", "YS", "ZS", "1/R", "GX",
             "GY", "GZ", "XDS", "YDS", "ZDS", "V", "DRAGX", "DRAGY", "DRAGZ", "ALT"]


def _telemetry_requests(rows: np.ndarray, seq: Sequencer, n_powered: int) -> pa.Table:
    """What the flight program asked to telemeter, and when (built from its variables).

    Words of one group are spaced 0.1 ms apart after their cycle time so the order within a
    computation cycle is kept (BTC first, ETC last); the issue-4 scheduler assigns real slots.
    """
    c = COL
    t = rows[:, 0]
    tb = rows[:, c["TBN"]]
    # the string columns as codes into their distinct values, turned into strings once at the end
    # (pyarrow's take): object arrays of ~350,000 strings cost most of this function (issue 17)
    labels: dict[str, int] = {}

    def code(label: str) -> int:
        return labels.setdefault(label, len(labels))

    prelaunch, boost, sivb, coast_ = code("prelaunch"), code("boost"), code("sivb"), code("coast")
    phase_of = np.where(tb <= 0, prelaunch, np.where(tb <= 2, boost, np.where(tb == 3, sivb, coast_)))
    periodic, event = code("periodic"), code("event")
    parts: list[tuple] = []

    def add_words(idx, names, start_s, step_s):
        for q, nm in enumerate(names):
            vals = rows[idx, c[nm]]
            ok = ~np.isnan(vals)
            n = int(ok.sum())
            parts.append((t[idx][ok] + start_s + q * step_s, np.full(n, code(nm)),
                          vals[ok], np.full(n, periodic), phase_of[idx][ok]))

    def add_marker(idx, name, offset_s):
        parts.append((t[idx] + offset_s, np.full(len(idx), code(name)),
                      np.zeros(len(idx)), np.full(len(idx), periodic), phase_of[idx]))

    slot = 1e-4
    powered = np.zeros(len(t), bool)
    powered[:n_powered] = True
    # boost computation cycles: BTC, the boost list, ETC
    major = np.where(powered & ~np.isnan(rows[:, c["XS"]]))[0]
    add_marker(major, "BTC", 0.0)
    add_words(major, BOOST_LIST, slot, slot)
    add_marker(major, "ETC", (len(BOOST_LIST) + 1) * slot)
    # fine gimbal angles, every powered minor loop (25/s)
    add_words(np.where(powered)[0], ["FINEX", "FINEY", "FINEZ"], 0.0, 0.0)
    # coast: the once-per-second group and the orbital-navigation group
    coast = ~powered
    if n_powered < len(t):
        tc = t - t[n_powered]
        once = np.where(coast & (np.abs(tc - np.round(tc)) < 1e-6))[0]
        add_words(once, COAST_1S, 0.0, slot)
        navrows = np.where(coast & ~np.isnan(rows[:, c["XS"]]))[0]
        add_words(navrows, COAST_NAV, (len(COAST_1S) + 1) * slot, slot)
    # event words (III.J item 6): each event is a pair, time word then identity word, at its time
    ev_req = seq.telemetry_requests()
    if ev_req:
        parts.append((np.array([r[0] for r in ev_req], float),
                      np.array([code(str(r[1])) for r in ev_req], np.int64),
                      np.array([r[2] for r in ev_req], float),
                      np.full(len(ev_req), event),
                      np.array([code(str(r[3])) for r in ev_req], np.int64)))
    tt = np.concatenate([p_[0] for p_ in parts])
    order = np.argsort(tt, kind="stable")
    strings = pa.array(list(labels), pa.string())

    def col(i):
        return np.concatenate([p_[i] for p_ in parts])[order]

    return pa.table({
        "t_grr_s": pa.array(tt[order], pa.float64()),
        "name": strings.take(pa.array(col(1), pa.int64())),
        "value": pa.array(col(2).astype(float), pa.float64()),
        "kind": strings.take(pa.array(col(3), pa.int64())),
        "phase": strings.take(pa.array(col(4), pa.int64())),
    })


def write_parquet(table: pa.Table, path: Path) -> None:
    """``table`` to ``path`` atomically (lvdc._files), zstd, dictionary-encoding only the columns
    that are not floating point: a float column of a run rarely repeats, so its dictionary is built
    and then given up (Parquet's fallback to plain). Measured on the four-orbit run: the seven
    tables write in half the CPU time (truth.parquet 0.10 -> 0.06 s) and are a quarter smaller
    (9.6 -> 7.6 MB); the values read back are the same (issue 17)."""
    dictionary = [f.name for f in table.schema if not pa.types.is_floating(f.type)]
    with atomic_path(path, errors=(pa.ArrowException,)) as tmp:
        pq.write_table(table, tmp, compression="zstd", use_dictionary=dictionary)


def write_run(result: SimulationResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``truth.parquet``, ``telemetry_requests.parquet``, ``events.parquet`` and
    ``summary.json`` atomically.

    Raises
    ------
    ArchiveError
        The directory cannot be created or written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = {"truth": out / "truth.parquet",
                 "telemetry_requests": out / "telemetry_requests.parquet",
                 "summary": out / "summary.json"}
        write_parquet(result.table, paths["truth"])
        write_parquet(result.telemetry_requests, paths["telemetry_requests"])
        if result.events is not None:
            paths["events"] = out / "events.parquet"
            write_parquet(result.events, paths["events"])

        atomic_write_text(paths["summary"], json.dumps(result.summary, indent=2, default=float) + "\n")
    except ArchiveError:
        raise
    except OSError as exc:
        raise ArchiveError(f"cannot write run to {out}: {exc}") from exc
    return paths
