"""Flight sequencing (issue 4): time bases and backups, the switch-selector routine, interrupts,
discretes, ground commands, the error monitor register, and the faults of the scenario file.

References: SA-203 MDD (seed 000) section III.H-III.J, tables 1-3 and appendix B (SA-201 sequence);
sa203-flight-facts.md section 2 (NASSP AS-203 flight sequence) and 6 (AS-206RAM interrupt patterns).
The adapted sequence and the bit layouts are in docs/sequencing.md.
"""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from lvdc.errors import ScenarioError
from lvdc.simulator.run import simulate, write_run
from lvdc.simulator.scenario import default_scenario
from lvdc.simulator.sequencing import (
    EVENTS_SCHEMA,
    STAGE_CODES,
    Sequencer,
    discrete_table,
    interrupt_table,
    switch_selector_table,
)

minor_loop_s = 0.04  # one powered minor-loop period (III.G: 25 per second)
major_loop_s = 1.0   # one computation cycle (scenario navigation.major_loop_s)
ORBITS = 0.05        # coast to about GRR + 710 s: past the last time-base-4 output (T4 + 130 s)


def _run(orbits=ORBITS, **overrides):
    return simulate(default_scenario().replace(**overrides), orbits=orbits)


def _tb(run, n):
    return run.summary["sequencing"]["time_bases"][f"TB{n}"]


def _ev(run, **eq):
    ev = run.events.to_pandas()
    for k, v in eq.items():
        ev = ev[ev[k] == v]
    return ev


@pytest.fixture(scope="module")
def nominal():
    return _run()


# ---- data files ---------------------------------------------------------------------------
def test_table_1_interrupts_and_their_patterns():
    ints = interrupt_table()
    assert sorted(ints) == list(range(1, 13))
    # MDD table 1 "Applicable to SA-203": 1 (spare, OCR garbled), 6 and 10 are not
    assert {n for n, i in ints.items() if not i.applicable} == {1, 6, 10}
    # AS-206RAM identification patterns (facts section 6), octal; S-IVB engine out loses bit 26
    assert ints[7].pattern == 0o101010100 and ints[2].pattern == 0o202020202
    assert ints[5].pattern == 0o303030303 and ints[9].pattern == 0o357740000
    assert ints[4].pattern == 0o404040404 & (2**26 - 1)
    pats = [i.pattern for i in ints.values()]
    assert len(set(pats)) == 12 and max(pats) < 2**26


def test_tables_2_and_3_discretes():
    d = discrete_table()
    ins = {n for (k, n) in d if k == "in"}
    outs = {n for (k, n) in d if k == "out"}
    assert ins == set(range(1, 25)) and outs == set(range(1, 14))
    # MDD table 2: the applicable inputs (plus spare 17, assigned to the ullaging stop request)
    assert {n for (k, n), x in d.items() if k == "in" and x.applicable} == \
        {1, 2, 12, 14, 15, 16, 17, 24}
    assert {n for (k, n), x in d.items() if k == "out" and x.applicable} == {1, 2, 4}  # table 3


def test_switch_selector_table_is_consistent():
    rows = switch_selector_table()
    by_channel, by_code = {}, {}
    for r in rows:
        assert r.stage in STAGE_CODES and 0 <= r.code < 256 and 0 < r.channel < 128
        # appendix B gives one code per channel number, the same on every stage
        assert by_channel.setdefault(r.channel, r.code) == r.code
        assert by_code.setdefault(r.code, r.channel) == r.channel
    for tb in (1, 2, 3, 4):
        offs = [r.offset_s for r in rows if r.time_base == tb]
        assert offs == sorted(offs) and offs
    f = {r.function: r for r in rows}
    # appendix B (SA-201) items kept for SA-203
    assert (f["OECO_BACKUP"].time_base, f["OECO_BACKUP"].offset_s) == (2, 8.4)
    assert (f["OECO_BACKUP"].stage, f["OECO_BACKUP"].channel, f["OECO_BACKUP"].code) == \
        ("S-IB", 18, 0b00110011)
    assert (f["J2_START"].offset_s, f["J2_START"].channel) == (2.4, 9)
    assert (f["SIVB_CUTOFF"].time_base, f["SIVB_CUTOFF"].offset_s, f["SIVB_CUTOFF"].code) == \
        (4, 0.0, 0b01001101)
    # SA-203 has no launch escape tower: no L.E.T. jettison
    assert not any("L.E.T." in r.description for r in rows)


# ---- the sequencer alone ------------------------------------------------------------------
def test_time_base_issues_its_outputs_and_records_them():
    seq = Sequencer()
    seq.start_time_base(3, 150.0)
    assert seq.phase == "sivb"
    assert seq.next_time() == pytest.approx(150.7)  # ullage ignition T3 + 0.7 (App. B)
    assert [n for _, n in seq.pop_due(150.75)] == ["ULLAGE_IGNITION"]
    assert [n for _, n in seq.pop_due(150.85)] == ["SEPARATION"]
    ss = [e for e in seq.events if e.kind == "switch_selector"]
    assert (ss[1].stage, ss[1].channel, ss[1].time_base) == ("S-IB", 23, 3)
    assert ss[1].time_in_base_s == pytest.approx(0.8)
    # SSW: bits 0-7 code, 8-14 channel, 15-16 stage, 17-18 readback, 19-21 time base
    w = ss[1].code
    assert (w & 0xFF, (w >> 8) & 0x7F, (w >> 15) & 3, (w >> 17) & 3, (w >> 19) & 7) == \
        (0b00100010, 23, 1, 0, 3)


def test_cancel_and_readback_faults():
    seq = Sequencer(readback={"QBALL_POWER_OFF": "fail", "IECO": "retry"})
    seq.start_time_base(2, 100.0)
    seq.cancel("OECO_BACKUP")
    done = [n for _, n in seq.pop_due(200.0)]
    assert "OECO_BACKUP" not in done and "IECO" in done and "QBALL_POWER_OFF" not in done
    st = {e.name: e.status for e in seq.events if e.kind == "switch_selector"}
    assert st["IECO"] == "verified after complement retry"
    assert st["QBALL_POWER_OFF"] == "readback failed"
    ieco = next(e for e in seq.events if e.name == "IECO")
    assert (ieco.code >> 17) & 3 == 1


def test_event_words_are_time_then_identity_pairs():
    seq = Sequencer()
    seq.start_time_base(1, 5.0)
    seq.interrupt(6.0, 6, False)
    req = seq.telemetry_requests()
    assert [r[1] for r in req] == ["T(I)", "TBN", "INTT", "INTW"]
    assert req[0][2] == req[0][0] == 5.0 and req[1][2] == 1.0
    assert req[3][2] == 0o250000006
    assert seq.events[-1].status == "ignored: not applicable to SA-203"


# ---- the default mission ------------------------------------------------------------------
def test_default_time_bases_are_primary(nominal):
    tbs = nominal.summary["sequencing"]["time_bases"]
    assert list(tbs) == ["TB0", "TB1", "TB2", "TB3", "TB4"]
    assert all(v["how"].startswith("primary") for v in tbs.values())
    assert tbs["TB1"]["t_grr_s"] == pytest.approx(5.0)  # liftoff at launch commit (III.A)
    ins = nominal.summary["insertion"]
    assert ins["cutoff_cause"] == "velocity (IGM)"
    # SA-203 timing (III.D): S-IVB ignition about 151 s after liftoff, cutoff about 440 s
    ev = nominal.summary["events"]
    assert abs(ev["J2_START"]["t_liftoff_s"] - 151.0) <= 2.0
    assert abs(ev["TB4"]["t_liftoff_s"] - 440.0) <= 5.0


def test_default_events_reproduce_the_adapted_appendix_b_sequence(nominal):
    ss = _ev(nominal, kind="switch_selector")
    missing = []
    for r in switch_selector_table():
        if r.time_base < 1 or r.function == "OECO_BACKUP":  # routine-issued; cancelled at OECO
            continue
        hit = ss[(ss.name == r.function) & (ss.time_base == r.time_base)
                 & (np.abs(ss.time_in_base_s - r.offset_s) <= minor_loop_s)
                 & (ss.stage == r.stage) & (ss.channel == r.channel)]
        if len(hit) != 1 or (hit.code.iloc[0] & 0xFF) != r.code or hit.status.iloc[0] != "verified":
            missing.append(r.function)
        else:
            t0 = _tb(nominal, r.time_base)["t_grr_s"]
            assert hit.t_grr_s.iloc[0] == pytest.approx(t0 + r.offset_s, abs=minor_loop_s)
    assert not missing
    # routine-issued outputs: the IGM mixture-ratio shift, the first TV start sequence
    assert len(ss[ss.name == "MR_SHIFT"]) == 1


def test_default_discretes_and_interrupts(nominal):
    intr = _ev(nominal, kind="interrupt")
    assert intr.name.tolist() == ["Guidance Reference Release", "S-IB Low Level Sense",
                                  "S-I Propellant Depletion"]
    assert (intr.status.str.startswith("acted")).all()
    din = _ev(nominal, kind="discrete_in")
    assert din.name.tolist() == ["Prepare for GRR", "Liftoff", "S-I Inboard Engine Out",
                                 "S-I Outboard Engine Out", "S-I Separation"]
    assert din.code.iloc[-1] == (1 << 15) | (1 << 23) | (1 << 14) | (1 << 13) | (1 << 11)
    emr = _ev(nominal, kind="error_monitor")
    assert emr.code.tolist() == [0]


def test_every_event_is_telemetered_as_a_pair(nominal):
    req = nominal.telemetry_requests.to_pandas()
    ev = req[req.kind == "event"].reset_index(drop=True)
    fp_events = nominal.events.to_pandas()
    fp_events = fp_events[fp_events.kind != "truth"]
    expect = len(fp_events) * 2 - (fp_events.kind == "error_monitor").sum()
    assert len(ev) == expect
    pairs = {"T(I)": "TBN", "INTT": "INTW", "DINT": "DINW", "DOUTT": "DOUTW", "SST": "SSW",
             "GCVT": "GCVW"}
    i = 0
    while i < len(ev):
        if ev.name[i] == "EMR":
            i += 1
            continue
        assert pairs[ev.name[i]] == ev.name[i + 1]
        assert ev.t_grr_s[i] == ev.t_grr_s[i + 1] == ev.value[i]
        i += 2
    # the switch-selector words carry the identity: IECO's SSW
    ssw = ev[(ev.name == "SSW")].value.astype(int)
    assert any((w & 0xFF) == 0b01000100 and ((w >> 8) & 0x7F) == 98 for w in ssw)


def test_write_run_writes_events_parquet(nominal, tmp_path):
    paths = write_run(nominal, tmp_path / "RUN")
    t = pq.read_table(paths["events"])
    assert t.schema.equals(EVENTS_SCHEMA, check_metadata=False)
    assert t.column_names == ["t_grr_s", "time_base", "time_in_base_s", "kind", "code", "name",
                              "stage", "channel", "status"]
    assert np.all(np.diff(t.column("t_grr_s").to_numpy()) >= 0)


# ---- faults: backups and responses --------------------------------------------------------
def test_missing_liftoff_discrete_uses_the_accelerometer_backup():
    run = _run(faults={"liftoff_discrete_failed": True})
    tb1 = _tb(run, 1)
    # liftoff at GRR + 5 s; the first computation cycle after it sees > 1.1 g: GRR + 6 s
    assert tb1["t_grr_s"] == pytest.approx(5.0 + major_loop_s)
    assert tb1["how"].startswith("backup: vertical acceleration")
    assert len(_ev(run, kind="discrete_in", name="Liftoff")) == 0


def test_missing_level_sensor_uses_the_thrust_acceleration_backup(nominal):
    run = _run(faults={"level_sensor_failed": True})
    tb2 = _tb(run, 2)
    assert tb2["how"].startswith("backup: F/M")
    # level sensors dry at GRR + 145.32 s; F/M reaches 55.5 m/s^2 by the cycle at GRR + 148 s
    assert tb2["t_grr_s"] == pytest.approx(148.0)
    assert 0.0 < tb2["t_grr_s"] - _tb(nominal, 2)["t_grr_s"] <= 3.0
    assert len(_ev(run, kind="interrupt", name="S-IB Low Level Sense")) == 0
    # IECO keeps its T2 + 3.0 s (reported in TB2 although the earlier depletion began TB3)
    ieco = _ev(run, kind="switch_selector", name="IECO")
    assert ieco.time_in_base_s.iloc[0] == pytest.approx(3.0) and ieco.time_base.iloc[0] == 2
    assert _tb(run, 3)["how"].startswith("primary")


def test_failed_outboard_cutoff_signal_uses_the_timed_backup(nominal):
    run = _run(faults={"oeco_signal_failed": True})
    tb3 = _tb(run, 3)
    assert tb3["how"] == "backup: timed, T2 + 8.4 s"
    assert tb3["t_grr_s"] == pytest.approx(_tb(run, 2)["t_grr_s"] + 8.4)  # App. B item 4
    oeco = _ev(run, kind="switch_selector", name="OECO_BACKUP")
    assert (oeco.stage.iloc[0], oeco.channel.iloc[0]) == ("S-IB", 18)
    assert len(_ev(nominal, kind="switch_selector", name="OECO_BACKUP")) == 0
    req = run.telemetry_requests.to_pandas()
    assert ((req.name == "SST") & np.isclose(req.value, tb3["t_grr_s"])).any()
    assert ((req.name == "T(I)") & np.isclose(req.value, tb3["t_grr_s"])).any()


def test_sivb_engine_out_interrupt_starts_tb4():
    run = _run(faults={"sivb_engine_out_t_grr_s": 440.0})
    tb4 = _tb(run, 4)
    assert tb4["t_grr_s"] == pytest.approx(440.0)
    assert tb4["how"] == "primary: S-IVB engine-out interrupt"
    assert run.summary["insertion"]["cutoff_cause"] == "S-IVB engine out"
    intw = _ev(run, kind="interrupt", name="S-IVB Engine Out")
    assert intw.code.tolist() == [0o004040404]
    cut = _ev(run, kind="switch_selector", name="SIVB_CUTOFF")
    assert cut.t_grr_s.iloc[0] == pytest.approx(440.0) and cut.time_base.iloc[0] == 4


def test_sivb_engine_out_without_its_interrupt_uses_the_accelerometer_backup():
    run = _run(faults={"sivb_engine_out_t_grr_s": 440.0, "sivb_engine_out_interrupt_failed": True})
    tb4 = _tb(run, 4)
    # two computation cycles with the measured F/M below 5 m/s^2: GRR + 441 and + 442 s
    assert tb4["t_grr_s"] == pytest.approx(440.0 + 2 * major_loop_s)
    assert tb4["how"].startswith("backup: measured F/M")


def test_spurious_interrupts_are_recorded_not_acted_on(nominal):
    spur = [{"t_grr_s": 60.0, "number": 2}, {"t_grr_s": 70.0, "number": 6},
            {"t_grr_s": 300.0, "number": 7}, {"t_grr_s": 310.0, "number": 3}]
    run = _run(faults={"spurious_interrupts": spur})
    intr = _ev(run, kind="interrupt")
    late = intr[intr.t_grr_s.isin([60.0, 70.0, 300.0, 310.0])]
    assert late.status.str.startswith("ignored").all() and len(late) == 4
    assert late.status.tolist()[1] == "ignored: not applicable to SA-203"
    for n in range(5):
        assert _tb(run, n)["t_grr_s"] == pytest.approx(_tb(nominal, n)["t_grr_s"])
    req = run.telemetry_requests.to_pandas()
    assert ((req.name == "INTT") & (req.value == 60.0)).any()


def test_memory_error_interrupt_reads_the_error_monitor_register():
    run = _run(faults={"memory_errors": [{"t_grr_s": 200.0, "module": 2}]})
    i9 = _ev(run, kind="interrupt", name="TLC-Simultaneous Memory Error")
    assert i9.code.tolist() == [0o357740000] and i9.t_grr_s.tolist() == [200.0]
    emr = _ev(run, kind="error_monitor")
    # EMR: bit 0 TLC, bits 1-3 module, bit 8 recovered from the duplex copy
    assert emr.code.tolist() == [0, 1 | (2 << 1) | (1 << 8)]
    req = run.telemetry_requests.to_pandas()
    assert req[(req.name == "EMR") & (req.t_grr_s == 200.0)].value.tolist() == [261.0]


def test_switch_selector_readback_faults_are_reported():
    run = _run(faults={"switch_selector_readback": [{"function": "SSB_GROUP_OFF", "result": "fail"}]})
    fails = run.summary["sequencing"]["switch_selector_failures"]
    assert [(f["function"], f["status"]) for f in fails] == [("SSB_GROUP_OFF", "readback failed")]
    w = int(_ev(run, name="SSB_GROUP_OFF").code.iloc[0])
    assert (w >> 17) & 3 == 2


def _tv(t, ref, dt):
    return {"t_grr_s": t, "command": "tv_update", "time_reference_s": ref, "station_interval_s": dt}


def test_tv_sequence_three_updates_in_orbit_then_refused():
    # MDD III.I: the TV start sequence can be altered three times from the ground in orbit (a new
    # time reference and a new time differential between stations), with verification. Here the
    # ground may uplink at any time (no station-visibility check; see the next test for it).
    cmds = [_tv(300.0, 900.0, 50.0),      # before S-IVB cutoff: not in orbit
            _tv(1500.0, 9999.0, 1.0),     # arrives corrupted (faults.corrupted_ground_commands)
            _tv(2000.0, 2100.0, 700.0),   # update 1
            _tv(2200.0, 3200.0, 900.0),   # update 2, while the 2100 s transmission is on
            _tv(3000.0, 3300.0, 100.0),   # update 3
            _tv(3500.0, 100.0, 10.0)]     # a fourth: refused
    run = _run(orbits=0.7, ground={"commands": cmds, "require_station_in_view": False},
               faults={"corrupted_ground_commands": [1]})
    gc = _ev(run, kind="ground_command")
    assert gc.t_grr_s.tolist() == [c["t_grr_s"] for c in cmds]
    assert gc.status.tolist() == ["refused: not in orbit", "refused: command word failed its check",
                                  "applied, verified", "applied, verified", "applied, verified",
                                  "refused: update limit reached"]
    # GCVW: bits 0-5 command (1 = TV update), 6-8 status, 9-10 updates applied, 11-22 checksum
    w = gc.code.astype(int).to_numpy()
    assert ((w & 63) == 1).all()
    assert ((w >> 6) & 7).tolist() == [3, 2, 0, 0, 0, 1]
    assert ((w >> 9) & 3).tolist() == [0, 0, 1, 2, 3, 3]
    last = [3300.0 + k * 100.0 for k in range(4)]  # tv_transmissions = 4
    assert (w[4] >> 11) & 0xFFF == int(round(sum(last))) & 0xFFF
    # each command came in through the command receiver interrupt (table 1, line 8)
    rcv = _ev(run, kind="interrupt", name="Command Receiver Interrupt A")
    assert rcv.t_grr_s.tolist() == gc.t_grr_s.tolist()
    starts = _ev(run, kind="switch_selector", name="TV_START").t_grr_s.tolist()
    stops = _ev(run, kind="switch_selector", name="TV_STOP").t_grr_s.tolist()
    # preset 1500 s, then update 1 (2100 s), then update 3 (3300 + 100 k); update 2's 3200 s start
    # was replaced before it came; the 2100 s transmission ran to its stop through update 2
    assert starts == [1500.0, 2100.0, 3300.0, 3400.0, 3500.0, 3600.0]
    assert stops == [1800.0, 2400.0, 3600.0, 3700.0, 3800.0, 3900.0]
    req = run.telemetry_requests.to_pandas()
    assert ((req.name == "GCVT") & (req.value == 3500.0)).sum() == 1
    assert ((req.name == "GCVW") & (req.t_grr_s == 3500.0)).sum() == 1


def test_ground_commands_go_up_only_while_a_station_sees_the_vehicle():
    # Stations of the 0.7-orbit run (the downlink's passes, 5 deg mask): CYI 988-1272 s, TAN
    # 2232-2381 s, CRO 3151-3307 s, then none before the run ends (~4150 s). A command due out of
    # view is held by the ground for the next AOS; one with no AOS left is never sent.
    cmds = [_tv(300.0, 900.0, 50.0),      # boost, MIL in view: refused, not in orbit
            _tv(1000.0, 9999.0, 1.0),     # CYI: arrives corrupted
            _tv(1100.0, 1150.0, 700.0),   # CYI: update 1
            _tv(1200.0, 2000.0, 900.0),   # CYI: update 2, while the 1150 s transmission is on
            _tv(1500.0, 3300.0, 100.0),   # out of view: held to TAN's AOS, update 3
            _tv(3200.0, 100.0, 10.0),     # CRO: a fourth, refused
            _tv(3400.0, 100.0, 10.0)]     # out of view to the end: never sent
    run = _run(orbits=0.7, ground={"commands": cmds}, faults={"corrupted_ground_commands": [1]})
    log = run.summary["sequencing"]["ground_commands_held_or_not_sent"]
    assert [(e["t_grr_s"], e["status"]) for e in log] == [
        (1500.0, "held for the next AOS"), (3400.0, "not sent: no station in view before the end of the run")]
    tan_aos = log[0]["sent_t_grr_s"]
    assert 2225.0 < tan_aos < 2240.0
    gc = _ev(run, kind="ground_command")
    assert gc.t_grr_s.tolist() == [300.0, 1000.0, 1100.0, 1200.0, tan_aos, 3200.0]
    assert gc.status.tolist() == ["refused: not in orbit", "refused: command word failed its check",
                                  "applied, verified", "applied, verified", "applied, verified",
                                  "refused: update limit reached"]
    rcv = _ev(run, kind="interrupt", name="Command Receiver Interrupt A")
    assert rcv.t_grr_s.tolist() == gc.t_grr_s.tolist()  # the LVDC never saw the unsent one
    starts = _ev(run, kind="switch_selector", name="TV_START").t_grr_s.tolist()
    stops = _ev(run, kind="switch_selector", name="TV_STOP").t_grr_s.tolist()
    # update 1 (1150 s), update 2 (2000 s), update 3 at TAN's AOS: 3300 + 100 k; the transmissions
    # already on (1150 s through update 2, 2000 s through update 3) run to their stops
    assert starts == [1150.0, 2000.0, 3300.0, 3400.0, 3500.0, 3600.0]
    assert stops == [1450.0, 2300.0, 3600.0, 3700.0, 3800.0, 3900.0]


@pytest.mark.parametrize("source", ["discrete", "ground"])
def test_lh2_ullaging_stop_by_discrete_or_ground_command(source):
    run = _run(orbits=0.3, sequence={"lh2_ullage_stop_source": source,
                                     "lh2_ullage_stop_t_grr_s": 1200.0})
    stop = _ev(run, kind="switch_selector", name="LH2_ULLAGE_STOP")
    assert stop.t_grr_s.tolist() == [1200.0] and stop.channel.tolist() == [80]
    if source == "discrete":
        din = _ev(run, kind="discrete_in", name="LH2 Ullaging Stop Request")
        assert din.t_grr_s.tolist() == [1200.0] and din.status.iloc[0].startswith("acted")
    else:
        gc = _ev(run, kind="ground_command", name="lh2_ullage_stop")
        assert gc.status.tolist() == ["applied"]


@pytest.mark.parametrize("faults", [
    {"spurious_interrupts": [{"t_grr_s": 1.0, "number": 13}]},
    {"memory_errors": [{"t_grr_s": 1.0}]},
    {"switch_selector_readback": [{"function": "NOPE", "result": "fail"}]},
    {"corrupted_ground_commands": [0]},
])
def test_bad_fault_settings_are_scenario_errors(faults):
    with pytest.raises(ScenarioError, match="faults"):
        _run(orbits=0, faults=faults)


def test_station_visibility_setting_must_be_a_boolean():
    with pytest.raises(ScenarioError, match="require_station_in_view"):
        _run(orbits=0, ground={"require_station_in_view": "yes"})


def test_nominal_run_is_not_disturbed_by_the_defaults(nominal):
    # the default [faults] are all off: no backup, no failure, nothing ignored
    ev = nominal.events.to_pandas()
    assert not ev.status.str.contains("backup|fail|ignored|refused").any()
    assert math.isfinite(nominal.summary["insertion"]["velocity_error_m_s"])


def test_fault_events_go_through_the_downlink_in_order():
    # the backup's event words are sent (never dropped, FIFO) within 200 words per minute
    from lvdc.simulator.downlink import max_words_in_window, plan_downlink

    run = _run(faults={"oeco_signal_failed": True, "memory_errors": [{"t_grr_s": 200.0, "module": 2}]})
    req = run.telemetry_requests.to_pandas()
    dl = plan_downlink(req, run.table.to_pandas())
    assert max_words_in_window(dl.sent.t_ns.to_numpy()) <= 200
    names = set(req[req.kind == "event"].name)
    sent = dl.sent[dl.sent.name.isin(names)]
    assert len(sent) == (req.kind == "event").sum()
    assert not dl.not_sent.name.isin(names).any()
    assert np.all(np.diff(sent.t_ns.to_numpy()) > 0)
    # the timed-backup SST/SSW pair for OECO_BACKUP, in order
    tb3 = _tb(run, 3)["t_grr_s"]
    k = np.flatnonzero((sent.name.to_numpy() == "SST") & np.isclose(sent.value.to_numpy(), tb3))
    assert len(k) == 1 and sent.name.iloc[k[0] + 1] == "SSW"
    w = int(sent.value.iloc[k[0] + 1])
    assert (w & 0xFF, (w >> 8) & 0x7F, (w >> 15) & 3, (w >> 19) & 7) == (0b00110011, 18, 1, 2)
    assert (sent.name == "EMR").sum() == 2


def test_sivb_propellant_depletion_is_an_engine_out():
    run = _run(orbits=0.02, sivb={"propellant_kg": 45000.0})
    dep = _ev(run, kind="truth", name="S-IVB PROPELLANT DEPLETION").t_grr_s.iloc[0]
    tb4 = _tb(run, 4)
    assert tb4["t_grr_s"] == pytest.approx(dep) and tb4["how"] == "primary: S-IVB engine-out interrupt"
    assert run.summary["insertion"]["cutoff_cause"] == "S-IVB propellant depletion"


def test_a_light_upper_stage_does_not_start_tb2_before_its_sensor():
    # F/M runs high with less S-IVB propellant; the TB1 + 141 s gate keeps the backup behind the sensor
    run = _run(orbits=0.02, sivb={"propellant_kg": 60000.0})
    assert _tb(run, 2)["how"] == "primary: low-level-sense interrupt"
    assert _tb(run, 3)["how"] == "primary: outboard-cutoff interrupt"


def test_scenario_times_and_the_table_agree_and_the_scenario_wins():
    from lvdc.simulator.sequencing import sequence_table as _sequence_table

    cfg = default_scenario().sequence
    def timed(table):
        return [(r.function, r.time_base, r.offset_s) for r in table if r.time_base >= 1]
    assert timed(_sequence_table(cfg)) == timed(switch_selector_table())  # defaults = table
    run = _run(orbits=0.02, sequence={"ieco_after_tb2_s": 2.0})  # SA-201's T2 + 2.0
    ieco = _ev(run, kind="switch_selector", name="IECO")
    assert ieco.time_in_base_s.iloc[0] == pytest.approx(2.0)
