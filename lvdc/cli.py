"""The ``lvdc`` command line: click + rich, thin (parse -> one library call -> render).

Exit status: 0 clean, 3 decoded with anomalies, 1 unreadable input / LvdcError, 2 usage.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich import box
from rich.console import Console
from rich.table import Table

from lvdc import __version__
from lvdc.errors import LvdcError

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_ANOMALIES = 3

console = Console(emoji=False, highlight=False)
err_console = Console(stderr=True, emoji=False, highlight=False)


class LvdcGroup(click.Group):
    """A click group that turns an LvdcError into a red one-line message and exit status 1.

    Anything else is a bug and keeps its traceback (STYLE.md, "Errors teach").
    """

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except LvdcError as exc:
            err_console.print(f"[red]error:[/red] {exc}", highlight=False, soft_wrap=True)
            ctx.exit(EXIT_ERROR)


@click.group(cls=LvdcGroup)
@click.version_option(__version__, prog_name="lvdc")
def cli() -> None:
    """lvdc: Saturn IB LVDC (SA-203) telemetry simulator, decoder and archive."""


# ---- telemetry core commands (dictionary, info) --------------------------------------------


def _print_json(obj) -> None:
    click.echo(json.dumps(obj, indent=2, sort_keys=False, default=str))


@cli.command("dictionary")
@click.option("--file", "path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A dictionary CSV to load instead of the packaged SA-203 one.")
@click.option("--group", default=None, help="Only entries of this measurement group.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts.")
@click.pass_context
def dictionary_cmd(ctx: click.Context, path: str | None, group: str | None, as_json: bool) -> None:
    """List the telemetry dictionary (codes, scales, units, rates, compression)."""
    from lvdc.telemetry.dictionary import load_dictionary

    d = load_dictionary(path)
    rows = [r for r in d.to_rows() if group is None or r["group"] == group]
    if as_json:
        _print_json({"name": d.name, "sha256": d.sha256, "source": d.source, "entries": rows})
        ctx.exit(EXIT_OK)
    table = Table(title=f"dictionary {d.name} ({len(rows)} of {len(d)} entries)  sha256 {d.sha256[:16]}…",
                  box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("id", "name", "unit", "scale", "group", "Hz", "codec"):
        table.add_column(col, no_wrap=True)
    table.add_column("description", overflow="fold", ratio=1, min_width=20)
    for r in rows:
        scale = f"B{r['binary_scale']}" if r["encoding"] == "scaled" else r["encoding"]
        codec = f"{r['codec']}/{r['aperture_lsb']}" if r["codec"] else ""
        table.add_row(r["id_octal"], r["name"], r["unit"], scale, r["group"], f"{r['rate_hz']:g}", codec,
                      r["description"].capitalize())
    console.print(table)
    ctx.exit(EXIT_OK)


def _render_info(s: dict) -> None:
    fr, w = s["frames"], s["words"]
    dmatch = "[green]matches[/green]" if s["dictionary"]["match"] else "[red]differs from the one used to decode[/red]"
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column()
    head.add_row("file", s["file"])
    head.add_row("station", s["station"])
    head.add_row("acquired", s["acquisition_utc"] or "")
    head.add_row("time span", f"{s['time_span']['first_utc']} → {s['time_span']['end_utc']}"
                 f" ({s['time_span']['duration_s'] or 0:.1f} s)")
    head.add_row("dictionary", f"{s['dictionary']['name']} {s['dictionary']['sha256'][:16]}… {dmatch}")
    head.add_row("frames", f"{fr['total']} = {fr['good']} good + {fr['bad']} bad + {fr['missing']} missing"
                 f"  (+{fr['duplicated']} duplicated, {fr['truncated']} truncated)")
    head.add_row("words", f"{w['in_good_frames']} in good frames, {w['recovered_from_bad_frames']} recovered "
                 f"from bad frames, {w['parity_failures']} parity failures, {w['unknown_id']} unknown IDs")
    head.add_row("CRC failures", str(s["crc_failures"]))
    head.add_row("sync losses", str(s["sync_losses"]))
    head.add_row("gaps", str(len(s["gaps"])))
    b = s["bytes"]
    head.add_row("bytes", f"{b['read']} read = {b['header']} header + {b['in_frames']} in frames + {b['unframed']} unframed")
    status = "[green]clean[/green]" if s["status"] == "clean" else "[yellow]anomalies[/yellow]"
    head.add_row("status", status)
    console.print(head)
    t = Table(title="words by identification code")
    for col in ("id", "name", "count", "parity failures"):
        t.add_column(col, justify="right" if col in ("count", "parity failures") else "left")
    for r in s["words_by_id"]:
        t.add_row(r["id_octal"], r["name"] or "[red]unknown[/red]", str(r["count"]), str(r["parity_failures"]))
    console.print(t)
    kinds = {k: v for k, v in s["issues"].items() if v}
    if kinds:
        console.print("issues: " + ", ".join(f"{k} {v}" for k, v in kinds.items()))
    for g in s["gaps"][:20]:
        console.print(f"gap after frame {g['after_frame']}: {g['start_utc']} → {g['end_utc']} ({g['duration_s']:.3f} s)")


@cli.command("decode")
@click.argument("inputs", nargs=-1, required=False, type=click.Path(exists=True))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Archive directory to write (replaced atomically if it exists).")
@click.option("--mcap", "mcap_path", type=click.Path(dir_okay=False), default=None,
              help="Also write an MCAP file for Foxglove.")
@click.option("--dictionary", "dict_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Decode with this dictionary CSV, even if the recordings name another.")
@click.option("--mission", default=None, help="Mission partition name (default: from the recordings' metadata).")
@click.option("--yalvdc", "pio_log", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Decode a Virtual AGC yaLVDC PIO log (--log-pio=1) instead of station recordings.")
@click.option("--definitions", "tsv", type=click.Path(exists=True, dir_okay=False), default=None,
              help="The Virtual AGC telemetry definitions TSV for --yalvdc.")
@click.option("--program", type=click.Choice(["AS206RAM", "AS512", "AS513"]), default="AS206RAM", show_default=True,
              help="Which definitions section the emulated program uses.")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON.")
@click.pass_context
def decode_cmd(ctx: click.Context, inputs, out_dir, mcap_path, dict_path, mission, pio_log, tsv, program,
               as_json) -> None:
    """Decode station recordings (files or directories) into a Parquet archive (and MCAP).

    With --yalvdc LOG --definitions TSV, build the same archive from an emulated LVDC's PIO log.
    Exit status: 0 clean, 3 decoded with anomalies, 1 an input could not be read at all, 2 usage.
    """
    if pio_log:
        if inputs or not tsv:
            raise click.UsageError("--yalvdc takes no RECORDING arguments and needs --definitions TSV")
        from lvdc.archive.build import build_archive_from_pio

        manifest = build_archive_from_pio(pio_log, tsv, out_dir, program=program, mcap_path=mcap_path, mission=mission)
        _print_json(manifest) if as_json else _render_manifest(manifest, out_dir)
        ctx.exit(EXIT_ANOMALIES if manifest["status"] == "anomalies" else EXIT_OK)
    if not inputs:
        raise click.UsageError("give RECORDING files or directories, or --yalvdc LOG --definitions TSV")
    from rich.progress import BarColumn, DownloadColumn, Progress, TimeRemainingColumn

    from lvdc.archive.build import build_archive
    from lvdc.telemetry.dictionary import load_dictionary

    d = load_dictionary(dict_path) if dict_path else None
    with Progress("[progress.description]{task.description}", BarColumn(), DownloadColumn(), TimeRemainingColumn(),
                  console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("decoding", total=None)
        manifest = build_archive(inputs, out_dir, dictionary=d, mcap_path=mcap_path, mission=mission,
                                 progress=lambda done, total: bar.update(task, completed=done, total=total))
    if as_json:
        _print_json(manifest)
    else:
        _render_manifest(manifest, out_dir)
    status = manifest["status"]
    ctx.exit(EXIT_ERROR if status == "unreadable" else EXIT_ANOMALIES if status == "anomalies" else EXIT_OK)


def _render_manifest(m: dict, out_dir: str) -> None:
    t = Table(title=f"archive {out_dir}: mission {m['mission']}, GRR {m['grr_utc']}", box=box.SIMPLE_HEAD)
    for col in ("pass", "file", "frames good/bad/missing/dup", "words", "samples", "parity", "dup rx",
                "clock offset ms"):
        t.add_column(col, justify="left" if col in ("pass", "file") else "right")
    for p in m["passes"]:
        t.add_row(p["pass_id"], Path(p["file"]).name,
                  f"{p['frames_good']}/{p['frames_bad']}/{p['frames_missing']}/{p['frames_duplicated']}",
                  str(p["words_read"]), str(p["samples"]), str(p["words_quarantined_parity"]),
                  str(p["words_dropped_duplicate_received"]), f"{p['clock_offset_ns'] / 1e6:.3f}")
    console.print(t)
    tot = m["totals"]
    console.print(f"{tot['samples']} samples of {len(m['samples_per_quantity'])} quantities; "
                  f"{tot['words_quarantined_parity']} words quarantined; "
                  f"{tot['words_dropped_duplicate_received']} received twice (kept once); "
                  f"{len(m['gaps'])} coverage gaps; counts reconcile: {'yes' if m['reconciles'] else 'NO'}")
    if m["issues"]:
        console.print("issues: " + ", ".join(f"{k} {v}" for k, v in sorted(m["issues"].items())))
    for u in m["unreadable"]:
        err_console.print(f"[red]unreadable:[/red] {u['error']}", soft_wrap=True)
    if m.get("mcap"):
        console.print(f"MCAP: {m['mcap']['file']} ({m['mcap']['messages']} messages)")


@cli.command("info")
@click.argument("recordings", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--dictionary", "dict_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Decode with this dictionary CSV instead of the packaged one.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts (a list, one object per file).")
@click.pass_context
def info_cmd(ctx: click.Context, recordings: tuple[str, ...], dict_path: str | None, as_json: bool) -> None:
    """Summarize station recordings: station, time span, frames, words by ID, CRC/parity, gaps.

    Exit status: 0 all clean, 3 decoded with anomalies, 1 an input could not be read at all.
    """
    from lvdc.decoders.station import summarize_recording
    from lvdc.telemetry.dictionary import load_dictionary

    d = load_dictionary(dict_path) if dict_path else None
    summaries, failed = [], []
    for path in recordings:
        try:
            summaries.append(summarize_recording(path, d))
        except LvdcError as exc:
            failed.append({"file": path, "error": str(exc)})
    if as_json:
        _print_json(summaries + [{"file": f["file"], "error": f["error"], "status": "unreadable"} for f in failed])
    else:
        for s in summaries:
            _render_info(s)
        for f in failed:
            err_console.print(f"[red]error:[/red] {f['error']}", highlight=False, soft_wrap=True)
    if failed:
        ctx.exit(EXIT_ERROR)
    ctx.exit(EXIT_ANOMALIES if any(s["status"] != "clean" for s in summaries) else EXIT_OK)

# ---- simulator commands (simulate) ---------------------------------------------------------


@cli.command("simulate")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Run directory for truth.parquet, telemetry_requests.parquet, summary.json.")
@click.option("--orbits", default=4.0, show_default=True, type=click.FloatRange(min=0.0),
              help="Orbits of coast after S-IVB cutoff.")
@click.option("--seed", default=0, show_default=True, type=int, help="Sensor-noise seed.")
@click.option("--scenario", "scenario_path", type=click.Path(dir_okay=False), default=None,
              help="Scenario TOML overriding the packaged SA-203 defaults.")
@click.option("--preset", "preset_deck", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Take the IGM and vehicle presets from an RTCC-style card deck (samples/decks/sa203_preset.deck).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.pass_context
def simulate_cmd(ctx: click.Context, out_dir: str, orbits: float, seed: int,
                 scenario_path: str | None, preset_deck: str | None, as_json: bool) -> None:
    """Fly SA-203 (GRR, S-IB, S-IVB IGM burn, N orbits), downlink it, and record the station passes.

    Writes RUN/truth.parquet, events.parquet, telemetry_requests.parquet, summary.json, the downlink
    tables and RUN/recordings/*.lvdc (one per station pass).
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from lvdc.mission import run_mission
    from lvdc.simulator.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    if preset_deck:
        from lvdc.decoders.cards import presets_from_deck
        from lvdc.mission import scenario_with_presets

        scenario = scenario_with_presets(scenario, presets_from_deck(preset_deck))
    with Progress(TextColumn("simulating and recording"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=err_console, transient=as_json) as bar:
        task = bar.add_task("simulate", total=1.0)
        s = run_mission(out_dir, scenario=scenario, orbits=orbits, seed=seed,
                        progress=lambda f: bar.update(task, completed=f))
    if as_json:
        _print_json(s)
        ctx.exit(EXIT_OK)
    ins = s["insertion"]
    t = Table(title=f"{s['mission']} insertion (S-IVB velocity cutoff)", box=box.SIMPLE_HEAD)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row("cutoff, s from liftoff", f"{ins['t_liftoff_s']:.2f}")
    t.add_row("velocity, m/s", f"{ins['velocity_m_s']:.3f} ({ins['velocity_error_m_s']:+.3f})")
    t.add_row("radius, m", f"{ins['radius_m']:.1f} ({ins['radius_error_m']:+.1f})")
    t.add_row("altitude, m", f"{ins['altitude_m']:.0f}")
    t.add_row("flight-path angle, deg", f"{ins['flight_path_angle_deg']:+.4f}")
    t.add_row("inclination, deg", f"{ins['inclination_deg']:.5f} ({ins['inclination_error_deg']:+.5f})")
    t.add_row("descending node, deg", f"{ins['descending_node_deg']:.5f} "
              f"({ins['descending_node_error_deg']:+.5f})")
    t.add_row("eccentricity", f"{ins['eccentricity']:.5f}")
    t.add_row("perigee / apogee altitude, km",
              f"{ins['perigee_altitude_m'] / 1e3:.1f} / {ins['apogee_altitude_m'] / 1e3:.1f}")
    for key, nav in s["navigation_error"].items():
        t.add_row(f"navigation error {key.replace('_', ' ')}",
                  f"{nav['position_m']:.1f} m, {nav['velocity_m_s']:.3f} m/s")
    console.print(t)
    ev = Table(title="events", box=box.SIMPLE_HEAD)
    for col in ("event", "s from GRR", "s from liftoff"):
        ev.add_column(col, justify="left" if col == "event" else "right")
    for name, e in s["events"].items():
        lo = "" if e["t_liftoff_s"] is None else f"{e['t_liftoff_s']:.2f}"
        ev.add_row(name, f"{e['t_grr_s']:.2f}", lo)
    console.print(ev)
    tel = s["telemetry"]
    console.print(f"telemetry: {tel['words_sent']} words sent (at most {tel['max_words_in_60s']} in any 60 s), "
                  f"{len(tel['passes'])} station passes recorded; compressed samples: "
                  f"{tel['compressed_samples_taken']} taken, {tel['compressed_samples_dumped']} dumped, "
                  f"{tel['compressed_samples_lost']} lost (buffer high water {tel['buffer_high_water_words']} of "
                  f"{tel['buffer_words']} words)")
    console.print(f"wrote {out_dir}/truth.parquet, events.parquet, telemetry_requests.parquet, summary.json and "
                  f"{len(tel['recordings'])} recordings in {out_dir}/recordings")
    ctx.exit(EXIT_OK)


@cli.command("demo")
@click.option("--out", "out_dir", default="lvdc-demo", show_default=True, type=click.Path(file_okay=False),
              help="Directory for the run, the recordings, the archive and the MCAP file.")
@click.option("--orbits", default=4.0, show_default=True, type=click.FloatRange(min=0.0))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.pass_context
def demo_cmd(ctx: click.Context, out_dir: str, orbits: float, as_json: bool) -> None:
    """The whole pipeline on its defaults: simulate SA-203, record the station passes, decode, archive."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from lvdc.mission import run_demo

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("simulating", total=1.0)
        s = run_demo(out_dir, orbits=orbits, progress=lambda what, f: bar.update(task, description=what,
                                                                                  completed=f))
    if as_json:
        _print_json(s)
        ctx.exit(EXIT_OK if s["archive"]["status"] == "clean" else EXIT_ANOMALIES)
    ins, tel, arc, files = s["insertion"], s["telemetry"], s["archive"], s["files"]
    console.print(f"[bold]SA-203 flown[/bold]: S-IVB cutoff at T+{ins['t_liftoff_s']:.1f} s, "
                  f"{ins['velocity_m_s']:.2f} m/s at {ins['altitude_m'] / 1e3:.1f} km, inclination "
                  f"{ins['inclination_deg']:.4f} deg, orbit {ins['perigee_altitude_m'] / 1e3:.0f} x "
                  f"{ins['apogee_altitude_m'] / 1e3:.0f} km")
    stations = sorted({p["station"] for p in s["stations"]})
    console.print(f"[bold]stations[/bold]: {len(s['stations'])} passes by {len(stations)} stations "
                  f"({', '.join(stations)})")
    console.print(f"[bold]downlink[/bold]: {tel['words_sent']} LVDC words sent, never more than "
                  f"{tel['max_words_in_60s']} in 60 s (mean {tel['mean_words_per_min']:.0f}/min)")
    console.print(f"[bold]compression[/bold]: {tel['compressed_samples_taken']} samples taken out of view, "
                  f"{tel['compressed_samples_dumped']} dumped, {tel['compressed_samples_lost']} lost "
                  f"(buffer high water {tel['buffer_high_water_words']} words)")
    console.print(f"[bold]archive[/bold]: {arc['samples']} real-time samples of {arc['quantities']} quantities and "
                  f"{arc['compressed_samples']} reconstructed from the dumps, status "
                  f"{arc['status']}, counts reconcile: {'yes' if arc['reconciles'] else 'NO'}")
    console.print(f"[bold]files[/bold]: run {files['run']}, recordings {files['recordings']}, "
                  f"archive {files['archive']}, MCAP {files['mcap']}")
    console.print("next: [cyan]lvdc info " + files["recordings"] + "/*.lvdc[/cyan], or read "
                  + files["archive"] + "/samples with pandas, polars or DuckDB")
    ctx.exit(EXIT_OK if arc["status"] == "clean" else EXIT_ANOMALIES)


# ---- compression commands (compress ...) ---------------------------------------------------


@cli.group("compress")
def compress_group() -> None:
    """Redundancy-reduction codecs (ZOP, ZOI, FOP, FOI) and compression-ratio analysis."""


@compress_group.command("analyze")
@click.argument("run", type=click.Path(exists=True, file_okay=False))
@click.option("--quantity", "-q", "quantities", multiple=True, metavar="MNEMONIC",
              help="Quantity to analyze (repeatable; default: every section III.M quantity in the run).")
@click.option("--aperture", "-k", "apertures", multiple=True, type=click.IntRange(min=0), metavar="LSB",
              help="Aperture half-width K in LSB (repeatable; default 1 2 4 8 16).")
@click.option("--coverage", type=click.FloatRange(0.0, 1.0), default=None,
              help="Fraction of the run in station view (budget = 200 words/min x time out of view); "
                   "default: from the run's station passes.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the JSON report to this file (atomically).")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False), default=None,
              help="Write PNG plots into this directory (needs the 'plot' extra).")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON report instead of tables.")
@click.pass_context
def compress_analyze(ctx, run, quantities, apertures, coverage, out_path, plots_dir, as_json) -> None:
    """Bits per sample, ratio and error of every codec on the quantities of simulator run RUN."""
    import json

    from rich.progress import Progress
    from rich.table import Table

    from lvdc.compression.analysis import analyze_run, plot_report, write_report

    aps = tuple(apertures) or (1, 2, 4, 8, 16)
    with Progress(console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("compressing", total=None)

        def progress(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=f"compressing {label}")

        report = analyze_run(run, quantities or None, aps, coverage=coverage, progress=progress)
    if out_path:
        write_report(report, out_path)
    if plots_dir:
        plot_report(report, plots_dir, aperture_lsb=4 if 4 in aps else aps[0])
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=1))
    else:
        for k in aps:
            table = Table(title=f"K = {k} LSB: bits per sample (26-bit words = 26)",
                          caption="classic: the best of zop/zoi/fop/foi in LVDC words; ideal: the best "
                                  "classic codec's tuples under an ideal zero-order code; ×floor: bits over "
                                  "the floor (- where the floor estimate is 0)")
            for col in ("qty", "classic", "bits", "ideal", "dpcm", "sz3", "floor", "×floor", "ideal×fl"):
                table.add_column(col, justify="left" if col in ("qty", "classic") else "right")

            def ratio(v: float) -> str:
                return f"{v:.2f}" if v != float("inf") else "-"

            for row in report.summary(k):
                table.add_row(
                    row["quantity"], row["best_classic"], f"{row['best_classic_bits']:.3f}",
                    f"{row['classic_ideal_bits']:.3f}", f"{row['dpcm_bits']:.3f}", f"{row['sz3_bits']:.3f}",
                    f"{row['floor_bits']:.3f}", ratio(row["classic_over_floor"]),
                    ratio(row["classic_ideal_over_floor"]),
                )
            console.print(table)
        totals = Table(title=f"all quantities: budget {report.budget_words:.0f} words")
        for col in ("method", "K", "words", "words/min", "fits", "within bound"):
            totals.add_column(col, justify="right")
        for t in report.totals:
            totals.add_row(t["method"], str(t["aperture_lsb"]), str(t["n_words"]), f"{t['words_per_min']:.0f}",
                           "yes" if t["fits_budget"] else "no", "yes" if t["all_within_bound"] else "NO")
        console.print(totals)
        if report.missing:
            err_console.print(f"not in the run: {', '.join(report.missing)}", highlight=False)
    ok = all(r.within_bound for r in report.results)
    ctx.exit(EXIT_OK if ok else EXIT_ANOMALIES)


# ---- RTCC card commands (cards ...) --------------------------------------------------------


def _cards_issue_table(issues):
    from rich.table import Table

    table = Table(title=f"{len(issues)} issue(s)", title_justify="left")
    for col in ("card", "columns", "kind", "message"):
        table.add_column(col, overflow="fold")
    for row in issues.itertuples(index=False):
        table.add_row(str(row.card), f"{row.first_column}-{row.last_column}", row.kind, row.message)
    return table


def _cards_json(result) -> str:
    import json
    import math

    def clean(v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return None
        return v.item() if hasattr(v, "item") else v

    cols = ("card", "card_number", "block", "group", "opportunity_slot", "field", "first_column",
            "last_column", "symbol", "name", "unit", "index", "value", "text")
    fields = [{c: clean(v) for c, v in zip(cols, row)}
              for row in result.table[list(cols)].astype(object).itertuples(index=False)]
    cards = [{c: clean(v) for c, v in row.items()} for row in
             result.cards.drop(columns=["deck", "line"]).astype(object).to_dict("records")]
    issues = [{c: clean(v) for c, v in row.items()} for row in result.issues.astype(object).to_dict("records")]
    return json.dumps({"kind": result.kind, "source": result.source, "valid": result.valid,
                       "cards": cards, "fields": fields, "issues": issues}, ensure_ascii=False, indent=1)


def _cards_write_atomic(path, write) -> None:
    import os
    from pathlib import Path

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@cli.group("cards", cls=LvdcGroup)
def cards_group() -> None:
    """RTCC preflight card decks: table II (TLI/MCC), table A-II (PFP), PRESET tape, table X."""


@cards_group.command("decode")
@click.argument("deck")
@click.option("--kind", type=click.Choice(["tli_mcc", "pfp", "preset_tape", "pfp_constants", "sa203_preset"]),
              help="Deck kind (detected from the identification columns when omitted).")
@click.option("--out", "out", type=click.Path(dir_okay=False), help="Write the decoded table as Parquet.")
@click.option("--json", "as_json", is_flag=True, help="Print the decoded cards, fields and issues as JSON.")
@click.pass_context
def cards_decode(ctx: click.Context, deck: str, kind: str | None, out: str | None, as_json: bool) -> None:
    """Decode DECK into a table of parameters with units (exit 3 if it has problems)."""
    from pathlib import Path

    from rich.table import Table

    from lvdc.decoders.cards import decode_deck

    result = decode_deck(Path(deck), kind=kind)
    if out:
        _cards_write_atomic(out, lambda p: result.table.to_parquet(p, index=False))
    if as_json:
        click.echo(_cards_json(result))
    elif not out:
        table = Table(title=f"{result.source}: {result.kind}, {len(result.cards)} cards", title_justify="left")
        for col in ("card", "no.", "field", "symbol", "name", "value", "unit"):
            table.add_column(col, justify="right" if col in ("card", "no.", "field", "value") else "left")
        for row in result.table.itertuples(index=False):
            if row.type in ("unused", "reserved") and not row.text.strip():
                continue
            value = (row.text.strip() if row.type == "text" else
                     f"{int(row.value)}" if row.type == "int" and row.value == row.value else f"{row.value!r}")
            name = row.name + (f"[{row.index}]" if row.index else "")
            table.add_row(str(row.card), str(row.card_number), str(row.field), row.symbol, name, value, row.unit)
        console.print(table)
    if out and not as_json:
        console.print(f"wrote {out}: {len(result.table)} fields of {len(result.cards)} cards",
                      soft_wrap=True, highlight=False)
    if not result.valid and not as_json:
        err_console.print(_cards_issue_table(result.issues))
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


@cards_group.command("encode")
@click.argument("table_path", metavar="TABLE")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="The deck file to write.")
@click.pass_context
def cards_encode(ctx: click.Context, table_path: str, out: str) -> None:
    """Punch the Parquet TABLE (from `cards decode --out`) as a card deck (exit 3 if it has problems)."""
    import pandas as pd

    from lvdc.decoders.cards import decode_deck, encode_deck
    from lvdc.errors import CardDeckError

    try:
        table = pd.read_parquet(table_path)
    except (OSError, ValueError) as exc:
        raise CardDeckError(f"cannot read table {table_path}: {exc}") from exc
    deck = encode_deck(table)
    _cards_write_atomic(out, lambda p: p.write_text(deck, encoding="utf-8", newline=""))
    result = decode_deck(deck, kind=str(table["deck"].iloc[0]))
    console.print(f"wrote {out}: {len(result.cards)} cards ({result.kind})", soft_wrap=True, highlight=False)
    if not result.valid:
        err_console.print(_cards_issue_table(result.issues))
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


@cards_group.command("validate")
@click.argument("deck")
@click.option("--kind", type=click.Choice(["tli_mcc", "pfp", "preset_tape", "pfp_constants", "sa203_preset"]),
              help="Deck kind (detected from the identification columns when omitted).")
@click.option("--json", "as_json", is_flag=True, help="Print the issue rows as JSON.")
@click.pass_context
def cards_validate(ctx: click.Context, deck: str, kind: str | None, as_json: bool) -> None:
    """Check DECK: exit 0 valid, 3 decoded with problems, 1 unreadable."""
    from pathlib import Path

    from lvdc.decoders.cards import decode_deck

    result = decode_deck(Path(deck), kind=kind)
    if as_json:
        import json

        click.echo(json.dumps({"kind": result.kind, "source": result.source, "valid": result.valid,
                               "issues": json.loads(_cards_json(result))["issues"]}, indent=1))
    elif result.valid:
        console.print(f"{result.source}: valid {result.kind} deck, {len(result.cards)} cards",
                      soft_wrap=True, highlight=False)
    else:
        console.print(_cards_issue_table(result.issues))
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


def main() -> None:
    """Console-script entry point. Subcommands end with ``ctx.exit(code)`` for their status."""
    cli(prog_name="lvdc")


if __name__ == "__main__":
    main()
