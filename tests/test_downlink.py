"""The downlink (issue 5): budget, station coverage, compression dumps, and what the ground received."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lvdc.decoders.station import iter_words
from lvdc.telemetry.dictionary import default_dictionary
from lvdc.simulator.downlink import DownlinkConfig, max_words_in_window, plan_downlink
from lvdc.telemetry.recording import RecordingReader
from lvdc.simulator.stations import load_stations

D = default_dictionary()
WINDOW_NS = 60_000_000_000


def test_no_60_s_window_of_any_recording_holds_more_than_200_words(mission_run):
    root, summary, _ = mission_run
    worst = []
    for p in sorted((root / "run" / "recordings").glob("*.lvdc")):
        with RecordingReader(p) as r:
            t = np.concatenate([b.t_ns for b in iter_words(r, D)] or [np.empty(0, np.int64)])
        worst.append(max_words_in_window(t, WINDOW_NS))
    assert worst and max(worst) <= 200  # MDD III.J: "held to around 200 words per minute"
    assert summary["telemetry"]["max_words_in_60s"] <= 200


def test_the_budget_is_a_setting(mission_run):
    root, _, _ = mission_run
    req = pd.read_parquet(root / "run" / "telemetry_requests.parquet")
    truth = pd.read_parquet(root / "run" / "truth.parquet")
    r = plan_downlink(req[req.t_grr_s < 1500], truth[truth.t_grr_s < 1500],
                      config=DownlinkConfig(words_per_minute=90))
    assert max_words_in_window(r.sent["t_ns"].to_numpy()) <= 90
    assert r.stats["max_words_in_60s"] <= 90


def _independent_elevation_deg(station, t_s, r_sf):
    """Elevation by another route: the vehicle into Earth-fixed axes, then a topocentric ENU frame."""
    lat0, lon0, az = math.radians(28.531424), math.radians(-80.5650772), math.radians(72.0)
    # space-fixed axes at GRR, in Earth-fixed coordinates (MDD III.B)
    up0 = np.array([math.cos(lat0) * math.cos(lon0), math.cos(lat0) * math.sin(lon0), math.sin(lat0)])
    n0 = np.array([-math.sin(lat0) * math.cos(lon0), -math.sin(lat0) * math.sin(lon0), math.cos(lat0)])
    e0 = np.array([-math.sin(lon0), math.cos(lon0), 0.0])
    x = math.cos(az) * n0 + math.sin(az) * e0
    axes = np.vstack([x, up0, np.cross(x, up0)])
    v_ecef_grr = r_sf @ axes  # back to Earth-fixed axes at GRR
    th = -0.72921141e-4 * t_s  # undo the Earth's turn since GRR
    vx = math.cos(th) * v_ecef_grr[0] - math.sin(th) * v_ecef_grr[1]
    vy = math.sin(th) * v_ecef_grr[0] + math.cos(th) * v_ecef_grr[1]
    veh = np.array([vx, vy, v_ecef_grr[2]])
    a, f = 6378166.0, 1 / 298.3
    e2 = f * (2 - f)
    lat, lon = math.radians(station.lat_deg), math.radians(station.lon_deg)
    nrad = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    h = station.height_m
    st = np.array([(nrad + h) * math.cos(lat) * math.cos(lon), (nrad + h) * math.cos(lat) * math.sin(lon),
                   (nrad * (1 - e2) + h) * math.sin(lat)])
    d = veh - st
    east = -math.sin(lon) * d[0] + math.cos(lon) * d[1]
    north = -math.sin(lat) * math.cos(lon) * d[0] - math.sin(lat) * math.sin(lon) * d[1] + math.cos(lat) * d[2]
    upc = math.cos(lat) * math.cos(lon) * d[0] + math.cos(lat) * math.sin(lon) * d[1] + math.sin(lat) * d[2]
    return math.degrees(math.atan2(upc, math.hypot(east, north)))


def test_acquisition_and_loss_agree_with_an_independent_geometric_check(mission_run):
    root, summary, _ = mission_run
    truth = pd.read_parquet(root / "run" / "truth.parquet", columns=["t_grr_s", "truth_x_eci_m", "truth_y_eci_m",
                                                                    "truth_z_eci_m"])
    t = truth.t_grr_s.to_numpy()
    r = truth[["truth_x_eci_m", "truth_y_eci_m", "truth_z_eci_m"]].to_numpy()
    stations = {s.code: s for s in load_stations()}
    passes = summary["telemetry"]["passes"]
    assert len(passes) >= 20 and {"BDA", "CYI", "CRO", "HAW"} <= {p["station"] for p in passes}
    checked = 0
    for p in passes:
        for key in ("aos_t_grr_s", "los_t_grr_s"):
            tc = p[key]
            if tc <= t[0] + 1 or tc >= t[-1] - 1:
                continue
            pos = np.array([np.interp(tc, t, r[:, k]) for k in range(3)])
            el = _independent_elevation_deg(stations[p["station"]], tc, pos)
            assert el == pytest.approx(5.0, abs=0.05), (p, key)
            checked += 1
    assert checked >= 40


def test_every_compressed_sample_is_dumped_once_or_lost_with_a_reason(mission_run):
    root, summary, manifest = mission_run
    tel = summary["telemetry"]
    blocks = pd.read_parquet(root / "run" / "compression_blocks.parquet")
    assert tel["compressed_samples_taken"] == tel["compressed_samples_dumped"] + tel["compressed_samples_lost"]
    assert tel["compressed_samples_taken"] == int(blocks.n_samples.sum())
    assert tel["compressed_samples_lost"] == sum(tel["compressed_lost_by_reason"].values())
    assert set(blocks.loc[~blocks.dumped, "lost_reason"]) <= {"mission ended before the buffer was dumped",
                                                               "buffer full even at the widest aperture"}
    assert tel["buffer_high_water_words"] <= tel["buffer_words"]
    # the archive reconstructs exactly the dumped samples
    assert manifest["compressed"]["samples"] == tel["compressed_samples_dumped"]
    # each block says how its tuples were laid out (docs/compression.md section 2); at the downlink's
    # apertures all three layouts win somewhere (coded on about a quarter of the blocks)
    kinds = blocks.coding.str.split("/").str[0]
    assert set(kinds) == {"word", "syllable", "coded"}


def test_reconstructions_stay_within_the_aperture_in_force(mission_run):
    root, _, _ = mission_run
    s = pd.read_parquet(root / "archive" / "samples")
    c = s[s.source == "compressed"]
    truth = pd.read_parquet(root / "run" / "truth.parquet")
    blocks = pd.read_parquet(root / "run" / "compression_blocks.parquet")
    blocks = blocks[blocks.dumped]
    assert set(c.name.astype(str)) == set(blocks.name)
    for name, g in c.groupby("name", observed=True):
        m = D[str(name)]
        col = truth[["t_grr_s", str(name)]].dropna()
        tt, vv = col.t_grr_s.to_numpy(), col[str(name)].to_numpy()
        tg = g.t_grr_s.to_numpy()
        j = np.clip(np.searchsorted(tt, tg), 1, len(tt) - 1)
        j = np.where(np.abs(tt[j - 1] - tg) < np.abs(tt[j] - tg), j - 1, j)
        assert np.abs(tt[j] - tg).max() < 2e-3  # tick times come back to the ms (B15 block start)
        aperture = np.full(tg.size, np.nan)
        for b in blocks[blocks.name == name].itertuples():
            sel = (tg >= b.t_first_s - 2e-3) & (tg <= b.t_first_s + b.period_s * (b.n_samples - 1) + 2e-3)
            aperture[sel] = b.aperture_lsb
        assert not np.isnan(aperture).any()
        err_lsb = np.abs(g.value.to_numpy() - vv[j]) / m.lsb
        assert np.all(err_lsb <= aperture + 0.5 + 1e-6), name


def test_event_words_are_never_dropped(mission_run):
    root, _, _ = mission_run
    ns = pd.read_parquet(root / "run" / "downlink_not_sent.parquet")
    ev = ns[ns.name.isin(["TBN", "INTT", "INTW", "DINT", "DINW", "SST", "SSW", "GCVT", "GCVW"])]
    assert set(ev.reason) <= {"mission ended before a slot was free"}
    sent = pd.read_parquet(root / "run" / "downlink_sent.parquet")
    assert (sent.name == "TBN").sum() >= 5  # time bases 0..4 (appendix B items 2-5)


def test_whatever_is_not_sent_has_a_reason_and_counts_reconcile(mission_run):
    root, summary, _ = mission_run
    req = pd.read_parquet(root / "run" / "telemetry_requests.parquet")
    sent = pd.read_parquet(root / "run" / "downlink_sent.parquet")
    ns = pd.read_parquet(root / "run" / "downlink_not_sent.parquet")
    tel = summary["telemetry"]
    assert (ns.reason != "").all()
    assert tel["words_sent"] == len(sent)
    assert tel["words_sent_realtime"] + tel["words_sent_compressed"] == len(sent)
    # each request was sent (as itself or as the latest value of its quantity) or not sent, with why
    realtime_sent = int((sent.source == "realtime").sum())
    assert realtime_sent + len(ns) == len(req)
    assert sum(tel["words_sent_by_phase"].values()) == len(sent)
    assert (sent.t_ns / 1e9 >= sent.t_request_s - 1e-9).all()  # nothing is sent before it is asked for
    assert set(tel["words_queued_by_phase"]) == set(tel["words_sent_by_phase"])
    assert 0 <= tel["event_words_max_wait_s"] < 60


def test_channel_effects_damage_frames_and_the_decode_reconciles(mission_run, tmp_path):
    from lvdc.archive.build import build_archive
    from lvdc.simulator.downlink import write_recordings

    root, _, _ = mission_run
    req = pd.read_parquet(root / "run" / "telemetry_requests.parquet")
    truth = pd.read_parquet(root / "run" / "truth.parquet")
    sel_r, sel_t = req.t_grr_s < 2000, truth.t_grr_s < 2000
    cfg = DownlinkConfig(bit_error_rate=1e-4, fade_s=5.0, edge_dropout=0.3, seed=3)
    r = plan_downlink(req[sel_r], truth[sel_t], config=cfg)
    paths = write_recordings(r, tmp_path / "rec")
    m = build_archive(paths, tmp_path / "arch")
    assert m["reconciles"] and m["status"] == "anomalies"
    # bit errors fail frame CRCs: those frames' words are quarantined (crc_frame, docs/dev/trust.md §1)
    assert m["totals"]["frames_bad"] > 0 and m["totals"]["words_quarantined"] > 0
    assert m["totals"]["frames_missing"] > 0  # dropouts near AOS and LOS
    again = write_recordings(plan_downlink(req[sel_r], truth[sel_t], config=cfg), tmp_path / "rec2")
    assert [p.read_bytes() for p in paths] == [q.read_bytes() for q in again]  # seeded


def test_in_view_only_words_are_sent_only_in_view_in_coast(mission_run):
    from lvdc.simulator.downlink import IN_VIEW_ONLY

    root, summary, _ = mission_run
    sent = pd.read_parquet(root / "run" / "downlink_sent.parquet")
    req = pd.read_parquet(root / "run" / "telemetry_requests.parquet")
    coast0 = req.loc[req.phase == "coast", "t_grr_s"].min()
    t = sent.t_ns / 1e9
    view = np.zeros(len(sent), bool)
    for p in summary["telemetry"]["passes"]:
        view |= ((t >= p["aos_t_grr_s"]) & (t <= p["los_t_grr_s"])).to_numpy()
    diag = sent.name.isin(IN_VIEW_ONLY).to_numpy() & (t >= coast0).to_numpy()
    assert diag.any() and view[diag].all()


def test_a_new_run_removes_only_the_recordings_lvdc_wrote(tmp_path):
    """DESIGN.md invariant 6: `lvdc simulate` into a run folder again replaces its own recordings and
    leaves any other file in recordings/ (here a user's .lvdc that is no lvdc recording) untouched."""
    from lvdc.simulator.pipeline import run_mission

    run_mission(tmp_path, orbits=0.0)
    rec = tmp_path / "recordings"
    own = sorted(p.name for p in rec.glob("*.lvdc"))
    (rec / "mine.lvdc").write_bytes(b"a user's notes, not a recording")
    s = run_mission(tmp_path, orbits=0.0)
    assert (rec / "mine.lvdc").read_bytes() == b"a user's notes, not a recording"
    assert sorted(p.name for p in rec.glob("*.lvdc")) == sorted(own + ["mine.lvdc"])
    assert sorted(s["telemetry"]["recordings"]) == sorted(f"recordings/{n}" for n in own)
