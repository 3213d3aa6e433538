"""Issue 7's round trip: a default simulated mission, recorded by its stations and decoded."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from click.testing import CliRunner

from lvdc.cli import EXIT_OK, cli
from lvdc.telemetry.dictionary import default_dictionary

D = default_dictionary()


def test_every_received_realtime_word_is_in_the_archive_exactly_once_with_its_value(mission_run):
    root, summary, manifest = mission_run
    assert manifest["status"] == "clean" and manifest["reconciles"]
    sent = pd.read_parquet(root / "run" / "downlink_sent.parquet")
    rt = sent.copy()  # real-time words and the dump's CMPH/CMPD words, as the LVDC sent them
    rt["t"] = rt.t_ns / 1e9
    passes = summary["telemetry"]["passes"]
    seen = np.zeros(len(rt), bool)
    for p in passes:
        seen |= ((rt.t >= p["aos_t_grr_s"]) & (rt.t <= p["los_t_grr_s"])).to_numpy()
    expected = rt[seen]
    s = pd.read_parquet(root / "archive" / "samples")
    got = s[s.source == "realtime"].sort_values("t_grr_s")
    assert len(got) == len(expected)  # exactly once: overlapping passes kept once
    exp_ids = expected.id_code.to_numpy()
    got_ids = got.id_octal.astype(str).map(lambda o: int(o, 8)).to_numpy()
    np.testing.assert_array_equal(got_ids, exp_ids)
    np.testing.assert_array_equal(got.raw.to_numpy(), expected.bits.to_numpy())
    # mission time within a few ms (station slot grid and clock offsets), value within half an LSB
    assert np.abs(got.t_grr_s.to_numpy() - expected.t.to_numpy()).max() < 0.01
    lsb = np.array([D[int(c)].lsb for c in exp_ids])
    v_exp = expected.value.to_numpy()
    numeric = np.array([D[int(c)].encoding in ("scaled", "count") and D[int(c)].name != "ACCT" for c in exp_ids])
    assert np.all(np.abs(got.value.to_numpy()[numeric] - v_exp[numeric]) <= lsb[numeric] / 2 + 1e-9)
    # overlapping passes did happen, and the duplicates were recognised
    assert manifest["totals"]["words_dropped_duplicate_received"] > 0


def test_clock_offsets_found_per_station(mission_run):
    from lvdc.telemetry.recording import RecordingReader

    root, _, manifest = mission_run
    for p in manifest["passes"]:
        with RecordingReader(p["file"]) as r:
            meta_off = r.header.metadata["station_clock_offset_ns"]
        assert abs(p["clock_offset_ns"] - meta_off) < 5_000_000, p["pass_id"]  # within 5 ms


def test_demo_command_summarizes_for_a_newcomer(tmp_path):
    r = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path / "demo"), "--orbits", "0.5", "--json"])
    assert r.exit_code == EXIT_OK, r.output
    s = json.loads(r.output)
    assert abs(s["insertion"]["velocity_m_s"] - 7792.1414) < 0.5
    assert s["telemetry"]["max_words_in_60s"] <= 200
    assert s["archive"]["reconciles"] and s["archive"]["samples"] > 0
    assert (tmp_path / "demo" / "sa203.mcap").exists()
    r = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path / "demo2"), "--orbits", "0.2"])
    assert r.exit_code == EXIT_OK
    for text in ("SA-203 flown", "stations", "downlink", "compression", "archive", "files"):
        assert text in r.output
