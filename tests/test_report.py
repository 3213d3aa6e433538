"""Issue 16, item 1: the quicklook report (``lvdc report``, lvdc/views/report.py).

The acceptance test opens the report of the default four-orbit archive in a real browser (Debian's
Chromium, driven by Playwright with the network cut off): no request leaves the file, no console
error, every plot has drawn its data, a screenshot is saved; generation under 15 s and the file
under 15 MB (the issue's figures). The data preparation (passes, track, quality tables,
decimation, reconstruction) is tested on its own, and a damaged or missing archive file is one
clear error.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc.cli import EXIT_ANOMALIES, EXIT_ERROR, EXIT_OK, EXIT_USAGE, cli
from lvdc.errors import ArchiveError, ReportError
from lvdc.telemetry.geo import PadFrame, geodetic_to_ecef
from lvdc.views import report as rep
from lvdc.views import report_data as data

from conftest import SAMPLES

CLEAN = SAMPLES / "sa203-bda-clean.lvdc"
DAMAGED = SAMPLES / "sa203-bda-damaged.lvdc"
CHROMIUM = Path("/usr/bin/chromium")
#: the issue's limits for the default four-orbit archive
MAX_SECONDS = 15.0
MAX_BYTES = 15_000_000


@pytest.fixture(scope="module")
def small_archive(tmp_path_factory) -> Path:
    """The two BDA sample recordings (one clean, one damaged: issue rows and quarantined words)."""
    from lvdc.archive.build import build_archive

    out = tmp_path_factory.mktemp("report") / "arc"
    build_archive([CLEAN, DAMAGED], out, mission="SA-203")
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ---- the browser ------------------------------------------------------------------------------


def _need_browser():
    """The browser test runs wherever the browser is; in CI (CI set) a missing browser is a failure."""
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing: CI must install Debian's chromium package (.ci/run)")
        pytest.skip(f"{CHROMIUM} is not installed (apt-get install chromium); CI installs it")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if os.environ.get("CI"):
            raise
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    return sync_playwright


@contextmanager
def _page(sync_playwright):
    """A headless Chromium page (the system's browser, a new profile), 1280 x 800."""
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, viewport={"width": 1280, "height": 800},
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"])
        try:
            yield ctx
        finally:
            ctx.close()


#: per plot, per trace plotly shows: ``n``, its points with a value (plotly's calcdata), and
#: ``marks``, what it drew of them in the SVG (a line's path with a non-empty outline, a marker, a
#: bar, a text label); scatter traces are found by their uid, bars in order in the bar layer
_DRAWN_JS = """() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(gd => {
  const bars = Array.from(gd.querySelectorAll('.barlayer g.trace'));
  let bi = 0;
  return {id: gd.id, traces: gd._fullData.filter(t => t.visible === true).map(t => {
    const n = gd.calcdata[t.index].filter(c => Number.isFinite(c.y) || Number.isFinite(c.s)).length;
    const g = t.type === 'bar' ? bars[bi++] : gd.querySelector('g.trace' + t.uid);
    if (!g) return {name: t.name, n: n, marks: 0};
    const lines = Array.from(g.querySelectorAll('path.js-line')).filter(p => (p.getAttribute('d') || '').length > 2);
    return {name: t.name, n: n, marks: lines.length + g.querySelectorAll('.point, .textpoint').length};
  })};
})"""


def _open(ctx, html: Path, shot: Path | None = None):
    """Load ``html`` with every request but the file itself aborted; return the requests tried,
    the console errors, and what each plot drew."""
    url = html.resolve().as_uri()
    tried, errors = [], []
    page = ctx.new_page()
    page.route("**/*", lambda route: route.continue_() if route.request.url == url else
               (tried.append(route.request.url), route.abort()))
    ctx.on("request", lambda r: None if r.url == url else tried.append(r.url))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url, wait_until="load")
    page.wait_for_function("() => document.querySelectorAll('.js-plotly-plot').length"
                           " === document.querySelectorAll('.plotly-graph-div').length", timeout=60_000)
    page.wait_for_timeout(500)
    drawn = page.evaluate(_DRAWN_JS)
    if shot is not None:
        page.screenshot(path=str(shot))
    return page, tried, errors, drawn


def test_the_report_opens_offline_in_a_real_browser(mission_run, tmp_path):
    """The acceptance test of issue 16, item 1, on the default four-orbit archive and its run."""
    sync_playwright = _need_browser()
    root, summary, _ = mission_run
    out = tmp_path / "report.html"
    r = rep.build_report(root / "archive", out, run_dir=root / "run")
    # the figures (docs/report.md gives them measured)
    assert r["seconds"] < MAX_SECONDS, r
    assert out.stat().st_size == r["bytes"] < MAX_BYTES
    text = out.read_text(encoding="utf-8")
    assert "<script src" not in text and "<link" not in text  # nothing to fetch: everything is inline
    assert r["sections"] == ["track", "passes", "histories", "events", "quality", "run"]
    assert r["passes"] == len(summary["telemetry"]["passes"])
    with _page(sync_playwright) as ctx:
        page, tried, errors, drawn = _open(ctx, out, tmp_path / "report.png")
        assert tried == []  # the network is off, and nothing even tried it
        assert errors == []
        assert sorted(d["id"] for d in drawn) == sorted(r["plots"])
        for d in drawn:  # every plot shows data, and every trace shown with data drew it
            assert sum(t["n"] for t in d["traces"]) > 0, d
            assert all(t["marks"] > 0 for t in d["traces"] if t["n"] > 0), d
        by_id = {d["id"]: d for d in drawn}
        # the map: coastlines, 14 stations' circles, the track from both sources, the passes, the stations
        names = [t["name"] for t in by_id["plot-track"]["traces"]]
        assert names[0] == "coastlines" and names[-1] == "MSFN stations (1966)"
        assert {"track from dump samples", "track from real-time samples"} <= set(names)
        assert by_id["plot-track"]["traces"][-1]["n"] == 14
        assert by_id["plot-passes"]["traces"][0]["n"] == r["passes"]
        # the navigation picker: choosing XS shows XS's real-time and reconstructed samples
        picked = page.evaluate("""() => {
            const gd = document.getElementById('plot-hist-navigation');
            const b = gd.layout.updatemenus[0].buttons.find(b => b.label === 'XS');
            return Plotly.update(gd, b.args[0], b.args[1]).then(() => ({
                title: gd.layout.yaxis.title.text,
                names: gd._fullData.filter(t => t.visible === true).map(t => t.name),
                marks: Array.from(gd.querySelectorAll('.scatterlayer g.trace')).map(g =>
                    g.querySelectorAll('.points path').length + g.querySelectorAll('path.js-line').length)}));
        }""")
        assert picked["title"] == "XS [m]"
        assert [n.split(":")[0] for n in picked["names"]] == ["real-time samples", "reconstructed from dumps"]
        assert all(m > 0 for m in picked["marks"])
        assert errors == [] and tried == []
    assert (tmp_path / "report.png").stat().st_size > 10_000


def test_a_damaged_archive_report_draws_its_quality_plots(small_archive, tmp_path):
    sync_playwright = _need_browser()
    out = tmp_path / "r.html"
    r = rep.build_report(small_archive, out)
    assert r["status"] == "anomalies" and "plot-issue-kinds" in r["plots"]
    with _page(sync_playwright) as ctx:
        _, tried, errors, drawn = _open(ctx, out, tmp_path / "r.png")
    assert tried == [] and errors == []
    kinds = next(d for d in drawn if d["id"] == "plot-issue-kinds")
    # issue kinds crc, missing, duplicate, garbage, truncated, and the two quarantine reasons
    assert [(t["n"], t["marks"]) for t in kinds["traces"]] == [(5, 5), (2, 2)]
    for d in drawn:
        assert all(t["marks"] > 0 for t in d["traces"] if t["n"] > 0), d


# ---- data preparation -------------------------------------------------------------------------


def _archive(samples: dict[str, list[tuple[float, float, str]]], passes=(), dictionary=None) -> data.Archive:
    """An Archive in memory: ``samples`` maps a name to (t_grr_s, value, source) rows."""
    rows = [(t, n, v, src, "P-00" if src == "realtime" else "P-dump") for n, xs in samples.items() for t, v, src in xs]
    df = pd.DataFrame(rows, columns=["t_grr_s", "name", "value", "source", "pass_id"])
    df["station"] = "BDA"
    d = dictionary or {n: {"name": n, "unit": "m", "group": "navigation", "description": n} for n in samples}
    empty = pd.DataFrame({"t_grr_s": [], "pass_id": [], "kind": [], "name": [], "reason": []})
    return data.Archive(Path("mem"), {"passes": list(passes), "totals": {}}, d, df, empty[["t_grr_s", "pass_id"]],
                       empty[["t_grr_s", "kind", "name"]], empty[["kind"]], empty[["pass_id", "reason"]])


@settings(max_examples=60, deadline=None)
@given(lat=st.floats(-60, 60), lon=st.floats(-179.9, 179.9), h=st.floats(100e3, 2000e3), t=st.floats(0, 86400))
def test_the_track_puts_a_position_back_where_it_was(lat, lon, h, t):
    """A space-fixed position made from a geodetic point at time t comes back as that point."""
    f = PadFrame()
    r = f.to_space_fixed(np.array([t]), geodetic_to_ecef(lat, lon, h)[0])[0]
    a = _archive({q: [(t, float(v), "realtime")] for q, v in zip(("XS", "YS", "ZS"), r)})
    tr = data.ground_track(a)
    assert tr["t_grr_s"].tolist() == [t]
    assert abs(tr["lat_deg"][0] - lat) < 1e-6 and abs(((tr["lon_deg"][0] - lon + 180) % 360) - 180) < 1e-6
    assert abs(tr["altitude_m"][0] - h) < 1e-3


def test_the_track_interpolates_near_samples_and_drops_the_rest():
    f = PadFrame()
    ts = np.array([100.0, 110.0, 200.0])
    rs = np.stack([f.to_space_fixed(np.array([t]), geodetic_to_ecef(10.0, 20.0 + t / 100, 180e3)[0])[0] for t in ts])
    a = _archive({"XS": [(105.0, (rs[0, 0] + rs[1, 0]) / 2, "realtime"), (200.0, rs[2, 0], "compressed"),
                         (150.0, 1.0, "realtime")],
                  "YS": [(100.0, rs[0, 1], "realtime"), (110.0, rs[1, 1], "realtime"), (200.0, rs[2, 1], "compressed")],
                  "ZS": [(100.0, rs[0, 2], "realtime"), (110.0, rs[1, 2], "realtime"),
                         (200.0, rs[2, 2], "compressed")]})
    tr = data.ground_track(a)
    # 105 s: YS and ZS interpolated from 100 and 110 s; 150 s: YS's samples are 90 s apart (no position);
    # 200 s: exact
    assert tr["t_grr_s"].tolist() == [105.0, 200.0]
    assert tr["source"].tolist() == ["realtime", "compressed"]
    assert abs(tr["lat_deg"][0] - 10.0) < 0.05 and abs(tr["lat_deg"][1] - 10.0) < 1e-6


def test_a_position_under_the_surface_is_not_a_track_point():
    a = _archive({"XS": [(0.0, 1000.0, "realtime")], "YS": [(0.0, 2000.0, "realtime")], "ZS": [(0.0, 0.0, "realtime")]})
    assert data.ground_track(a)["t_grr_s"].size == 0
    assert data.ground_track(_archive({"XS": [(0.0, 7e6, "realtime")]}))["t_grr_s"].size == 0


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 3000), m=st.integers(4, 600), seed=st.integers(0, 2**31))
def test_decimation_keeps_the_extremes_and_the_order(n, m, seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 1000, n))
    v = rng.normal(size=n).cumsum()
    td, vd, w = data.decimate(t, v, m)
    if n <= m:
        assert td is t and vd is v and w == 0.0
        return
    assert td.size <= m and np.all(np.diff(td) >= 0)
    assert vd.max() == v.max() and vd.min() == v.min()
    assert set(zip(td.tolist(), vd.tolist())) <= set(zip(t.tolist(), v.tolist()))


def test_histories_are_in_conventional_units_with_gaps_open():
    d = {"CHIX": {"name": "CHIX", "unit": "pirad", "group": "guidance", "description": "X CHI"},
         "TB": {"name": "TB", "unit": "qms", "group": "time", "description": "clock"},
         "E": {"name": "E", "unit": "1", "group": "event", "description": "an event word"}}
    t = [0.0, 1.0, 2.0, 3.0, 50.0, 51.0]
    a = _archive({"CHIX": [(x, 0.5, "realtime") for x in t] + [(10.0, -0.25, "compressed")],
                  "TB": [(0.0, 4063.5, "realtime")], "E": [(0.0, 1.0, "realtime")]}, dictionary=d)
    h = {g["group"]: g["quantities"] for g in data.history_series(a)}
    assert set(h) == {"guidance", "time"}  # event words are the events section
    chix = h["guidance"][0]
    assert chix["unit"] == "deg" and chix["lvdc_unit"] == "pirad"
    rt = chix["realtime"]
    assert rt["samples"] == 6 and not rt["decimated"]
    v = rt["value"]
    # 90 deg everywhere, and one NaN where 47 s pass between samples 1 s apart (the gap)
    assert np.isnan(v).sum() == 1 and np.all(v[np.isfinite(v)] == 90.0)
    assert int(np.flatnonzero(np.isnan(v))[0]) == 4
    assert chix["compressed"]["value"].tolist() == [-45.0]
    assert h["time"][0]["realtime"]["value"].tolist() == [1.0] and h["time"][0]["unit"] == "s"


def test_each_history_is_drawn_over_its_own_time_span():
    """An ascent-only quantity is not squeezed into the first 500 s of a six-hour axis by the passes'
    shading (found checking the screenshots by eye in session 4): the axis is its samples' span."""
    d = {"T1I": {"name": "T1I", "unit": "s", "group": "igm", "description": "time to go"},
         "TAUD": {"name": "TAUD", "unit": "s", "group": "igm", "description": "time to go"}}
    a = _archive({"T1I": [(t, 100.0 - t, "realtime") for t in (150.0, 200.0, 300.0)],
                  "TAUD": [(t, 1.0, "realtime") for t in (150.0, 20_000.0)]}, dictionary=d)
    (g,) = data.history_series(a)
    fig = rep._history_figure(g, [(0.0, 900.0), (19_000.0, 21_000.0)], [])
    lo, hi = fig["layout"]["xaxis"]["range"]
    first = g["quantities"][0]["name"]
    want = (150.0, 300.0) if first == "T1I" else (150.0, 20_000.0)
    assert lo < want[0] and hi > want[1] and hi - lo < 1.1 * (want[1] - want[0]) + 2.0
    spans = {b["label"]: b["args"][1]["xaxis.range"] for b in fig["layout"]["updatemenus"][0]["buttons"]}
    assert spans["T1I"][1] < 310.0 and spans["TAUD"][1] > 20_000.0


def test_passes_from_the_manifest_with_their_gaps(small_archive):
    a = data.read_archive(small_archive)
    passes = data.pass_table(a)
    m = json.loads((small_archive / "manifest.json").read_text())
    assert [p["pass_id"] for p in passes] == sorted(p["pass_id"] for p in m["passes"])
    for p in passes:
        mp = next(x for x in m["passes"] if x["pass_id"] == p["pass_id"])
        assert p["words_received"] == mp["received_words"] and p["samples"] == mp["samples"]
        assert p["clock_offset_ms"] == pytest.approx(mp["clock_offset_ns"] / 1e6)
        # the pass's words: its samples and its copies of words the other pass kept (duplicates/)
        t = pd.concat([a.samples.loc[(a.samples["pass_id"] == p["pass_id"]) & (a.samples["source"] == "realtime"),
                                     "t_grr_s"], a.duplicates.loc[a.duplicates["pass_id"] == p["pass_id"], "t_grr_s"]])
        assert len(t) == p["words_received"]
        # the recording's span holds its samples (to the clock correction's ms)
        assert p["aos_t_grr_s"] <= t.min() + 0.01 and p["los_t_grr_s"] >= t.max() - 0.01
        for lo, hi in p["gaps"]:
            assert hi - lo > data.PASS_GAP_S
            assert not ((t > lo) & (t < hi)).any()
    # sa203-bda-damaged.json: one missing and three bad frames, less than a gap (1.5 s) each; the
    # synthetic test below finds a real one
    assert [p["gaps"] for p in passes] == [[], []]
    assert [p["frames_bad"] for p in passes] == [0, 3] and [p["frames_missing"] for p in passes] == [0, 1]


def test_a_gap_in_reception_is_found_where_it_is():
    t = np.r_[np.arange(0, 30, 0.3), np.arange(40, 60, 0.3)]
    a = _archive({"XS": [(x, 7e6, "realtime") for x in t]},
                 passes=[{"pass_id": "P-00", "station": "BDA", "received_words": t.size, "samples": t.size}])
    (p,) = data.pass_table(a)
    assert len(p["gaps"]) == 1 and p["gaps"][0] == pytest.approx((t[99], 40.0))
    assert (p["aos_t_grr_s"], p["los_t_grr_s"]) == (0.0, pytest.approx(t[-1]))  # no span in the manifest


def test_quality_tables_count_what_the_archive_holds(small_archive):
    a = data.read_archive(small_archive)
    q = data.quality_tables(a)
    m = json.loads((small_archive / "manifest.json").read_text())
    assert q["issues_by_kind"] == m["issues"]  # crc 2, missing 1, duplicate 1, garbage 1, truncated 1
    assert sum(q["quarantine_by_reason"].values()) == m["totals"]["words_quarantined"] == 50
    assert q["quarantine_by_reason"] == {"untimed_frame": 48, "crc_frame": 2}
    assert q["reconciles"] is True and q["not_reconciled"] == [] and q["status"] == "anomalies"
    per = {p["pass_id"]: p for p in q["per_pass"]}
    assert per["sa203-bda-damaged"]["crc_frame_words"] == 50 and per["sa203-bda-damaged"]["issues"] == 6
    assert per["sa203-bda-clean"] == {**per["sa203-bda-clean"], "issues": 0, "frames_bad": 0, "crc_frame_words": 0}


def test_the_reconstruction_stays_within_its_bound(mission_run):
    """DESIGN.md invariant 2, seen from the archive: every sample reconstructed from a dump of the
    four-orbit run is within its aperture plus half an LSB of the run's truth."""
    root, _, manifest = mission_run
    rec = data.reconstruction(data.read_archive(root / "archive"), data.read_run(root / "run"))
    assert {r["name"] for r in rec} == set(manifest["compressed"]["samples_per_quantity"])
    for r in rec:
        assert r["compared"] == r["samples"], r["name"]
        assert r["within_bound"], (r["name"], r["max_abs_error"], r["bound"])


def test_the_reconstruction_reads_only_the_truth_it_compares(mission_run):
    """The report reads the truth columns of the quantities reconstructed from dumps only (issue
    17): the comparison is the one made with the whole truth table, every unit is still known."""
    root, _, _ = mission_run
    a = data.read_archive(root / "archive")
    names = a.samples.loc[a.samples["source"] == "compressed", "name"].unique()
    full = data.read_run(root / "run")
    part = data.read_run(root / "run", columns=[*names, "NOT-A-COLUMN"])
    assert set(part.truth.columns) == {"t_grr_s", *(n for n in names if n in full.truth.columns)}
    assert part.truth_units == full.truth_units
    assert len(part.truth.columns) < len(full.truth.columns)
    by_name = {r["name"]: r for r in data.reconstruction(a, full)}
    for r in data.reconstruction(a, part):
        assert r.keys() == by_name[r["name"]].keys()
        assert r.get("max_abs_error") == by_name[r["name"]].get("max_abs_error"), r["name"]


def test_text_from_the_archive_is_escaped(small_archive, tmp_path):
    """An issue row or a station is input: in the report it is text, never markup or script."""
    arc = _copy(small_archive, tmp_path / "arc")
    (path,) = list((arc / "issues").rglob("*.parquet"))
    t = pq.read_table(path)
    hostile = "</script><script>alert(1)</script>"
    t = t.set_column(t.schema.get_field_index("kind"), "kind", pa.array([hostile] * t.num_rows))
    pq.write_table(t, path)
    rep.build_report(arc, tmp_path / "r.html")
    text = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert hostile not in text and "alert(1)" in text  # shown, escaped


# ---- damaged input, refused output ---------------------------------------------------------------


def _cli(*args):
    return CliRunner().invoke(cli, list(args))


def _one_error(r, code=EXIT_ERROR) -> str:
    assert r.exit_code == code, (r.exit_code, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.output, r.stderr
    return lines[0]


@pytest.mark.parametrize("damage", ["no manifest", "manifest garbage", "manifest list", "samples truncated",
                                    "samples missing", "dictionary field", "events garbage", "samples no value"])
def test_a_damaged_archive_is_one_clear_error(damage, small_archive, tmp_path):
    arc = _copy(small_archive, tmp_path / "arc")
    sample = sorted((arc / "samples").rglob("*.parquet"))[0]
    if damage == "no manifest":
        (arc / "manifest.json").unlink()
        named = "manifest.json"
    elif damage == "manifest garbage":
        (arc / "manifest.json").write_bytes(b"{\x00garbage")
        named = "manifest.json"
    elif damage == "manifest list":
        (arc / "manifest.json").write_text("[1, 2]")
        named = "manifest.json"
    elif damage == "samples truncated":
        sample.write_bytes(sample.read_bytes()[:100])
        named = sample.name
    elif damage == "samples missing":
        sample.unlink()
        named = sample.name
    elif damage == "dictionary field":
        rows = json.loads((arc / "_dictionary.json").read_text())
        del rows[3]["unit"]
        (arc / "_dictionary.json").write_text(json.dumps(rows))
        named = "_dictionary.json: entry 3: no field 'unit'"
    elif damage == "events garbage":
        (events,) = list((arc / "events").rglob("*.parquet"))
        events.write_bytes(b"PAR1" + bytes(200) + b"PAR1")
        named = events.name
    else:
        t = pq.read_table(sample).drop(["value"])
        pq.write_table(t, sample)
        named = f"{sample.name}: no column value"
    with pytest.raises(ArchiveError, match=named.replace("(", r"\(")):
        rep.build_report(arc, tmp_path / "r.html")
    line = _one_error(_cli("report", str(arc), "--out", str(tmp_path / "r.html")))
    assert named in line
    assert not (tmp_path / "r.html").exists()


def test_a_damaged_run_is_one_clear_error(mission_run, small_archive, tmp_path):
    root = mission_run[0]
    run = tmp_path / "run"
    run.mkdir()
    for f in ("summary.json", "buffer_fill.parquet"):
        shutil.copy(root / "run" / f, run / f)
    line = _one_error(_cli("report", str(small_archive), "--run", str(run), "--out", str(tmp_path / "r.html")))
    assert "truth.parquet: missing" in line
    (run / "truth.parquet").write_bytes(b"not parquet")
    with pytest.raises(ReportError, match="truth.parquet: cannot read as Parquet"):
        rep.build_report(small_archive, tmp_path / "r.html", run_dir=run)
    shutil.copy(root / "run" / "truth.parquet", run / "truth.parquet")
    (run / "summary.json").write_text("{")
    with pytest.raises(ReportError, match="summary.json: cannot read as JSON"):
        rep.build_report(small_archive, tmp_path / "r.html", run_dir=run)


def test_the_report_replaces_only_a_report_lvdc_wrote(small_archive, tmp_path):
    out = tmp_path / "r.html"
    out.write_text("<html>mine</html>")
    line = _one_error(_cli("report", str(small_archive), "--out", str(out)))
    assert "not a report lvdc wrote" in line and out.read_text() == "<html>mine</html>"
    out.unlink()
    assert _cli("report", str(small_archive), "--out", str(out)).exit_code == EXIT_ANOMALIES
    first = out.stat().st_mtime_ns
    r = _cli("report", str(small_archive), "--out", str(out), "--json")  # its own report: replaced
    assert r.exit_code == EXIT_ANOMALIES and json.loads(r.stdout)["report"] == str(out)
    assert out.stat().st_mtime_ns >= first
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    _one_error(_cli("report", str(small_archive), "--out", str(blocker / "r.html")))
    _one_error(_cli("report", str(small_archive), "--out", str(blocker / "deeper" / "r.html")))
    with pytest.raises(ReportError, match="is a folder"):
        rep.build_report(small_archive, tmp_path)
    assert _cli("report", str(small_archive), "--out", str(tmp_path)).exit_code == EXIT_USAGE  # click says so


def test_without_plotly_the_error_says_what_to_install(small_archive, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.io", None)
    line = _one_error(_cli("report", str(small_archive), "--out", str(tmp_path / "r.html")))
    assert "pip install 'lvdc[report]'" in line


def test_usage(small_archive):
    assert _cli("report", str(small_archive)).exit_code == EXIT_USAGE  # --out is required
    r = _cli("report", "--help")
    assert r.exit_code == EXIT_OK and "Example:" in r.stdout and "$ lvdc report" in r.stdout


def test_a_clean_archive_exits_0_and_the_figures_are_plain_numbers(tmp_path):
    from lvdc.archive.build import build_archive

    build_archive([CLEAN], tmp_path / "arc", mission="SA-203")
    r = _cli("report", str(tmp_path / "arc"), "--out", str(tmp_path / "r.html"), "--json")
    assert r.exit_code == EXIT_OK, r.stderr
    s = json.loads(r.stdout)
    assert s["bytes"] == (tmp_path / "r.html").stat().st_size and s["status"] == "clean"
    assert s["track_points"] > 0 and math.isfinite(s["seconds"])
