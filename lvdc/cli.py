"""The ``lvdc`` command line: click + rich, thin (parse -> one library call -> render).

Exit status, the same for every command (``lvdc --help`` and README.md show this table):
0 clean, 3 decoded with anomalies, 1 unreadable input or any other lvdc error, 2 usage.

Everything read from input (file names, messages, descriptions) is printed verbatim: as
``rich.text.Text``, never as markup. Identifiers are never cut: a table that does not fit the
terminal, and any table when stdout is not a terminal, is printed as plain padded text that the
reader's terminal wraps.
"""

from __future__ import annotations

import datetime as dt
import json
import sys
from pathlib import Path

import click
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from lvdc import __version__
from lvdc._files import atomic_path, atomic_write_text
from lvdc.errors import DictionaryError, LvdcError

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_ANOMALIES = 3

EXIT_STATUS_HELP = """\b
Exit status (every command):
  0  clean
  3  decoded with anomalies (issue rows in the output)
  1  unreadable input (a missing, empty or damaged file, a folder with no
     recordings, a group or quantity the input does not hold) or any other
     lvdc error, shown as one red line on stderr
  2  usage: unknown command or option, a value not among the choices an
     option lists, a number out of range (click's message on stderr)
"""

console = Console(emoji=False, highlight=False)
err_console = Console(stderr=True, emoji=False, highlight=False)


def _error_text(exc: BaseException | str) -> Text:
    """One line: ``error: MESSAGE``, the message verbatim; a list of problems joined by "; "."""
    if isinstance(exc, DictionaryError):
        where = [f"{exc.source}{f':{line}' if line else ''}: {msg}" for line, msg in exc.problems]
        message = (f"dictionary {where[0]}" if len(where) == 1 else
                   f"{len(where)} problems in dictionary {exc.source}: " + "; ".join(where))
    else:
        first, *rest = str(exc).splitlines() or [""]
        message = first + (" " if first.endswith(":") else "; " if rest else "") + "; ".join(ln.strip() for ln in rest)
    return Text.assemble(("error:", "red"), " ", message)


def _print_error(exc: BaseException | str) -> None:
    err_console.print(_error_text(exc), soft_wrap=True)


def _fail(ctx: click.Context, message: str) -> None:
    """An input the command cannot use (exit 1), said as an LvdcError would be."""
    _print_error(message)
    ctx.exit(EXIT_ERROR)


class LvdcGroup(click.Group):
    """A click group that turns an LvdcError into a red one-line message and exit status 1.

    Anything else is a bug and keeps its traceback (STYLE.md, "Errors teach").
    """

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except LvdcError as exc:
            _print_error(exc)
            ctx.exit(EXIT_ERROR)


@click.group(cls=LvdcGroup, help="lvdc: Saturn IB LVDC (SA-203) telemetry simulator, decoder and archive.\n\n"
             + EXIT_STATUS_HELP)
@click.version_option(__version__, prog_name="lvdc")
def cli() -> None:
    pass


# ---- rendering: verbatim text, whole identifiers --------------------------------------------


def _say(*parts, c: Console | None = None) -> None:
    """A line of prose; ``parts`` are strings (verbatim) or ``(text, style)`` pairs.

    On a terminal rich wraps it at word boundaries; piped, it is one line the reader wraps.
    """
    c = c or console
    c.print(Text.assemble(*parts), soft_wrap=not c.is_terminal)


def _cell(v) -> Text:
    return v if isinstance(v, Text) else Text("" if v is None else str(v))


def _table(title: str, columns: list[tuple[str, str, bool]], rows: list[list], *, caption: str | None = None,
           c: Console | None = None) -> None:
    """A table whose identifiers are never cut.

    ``columns`` are ``(name, justify, prose)``; only prose columns (descriptions, messages) may
    wrap. On a terminal: a rich table when the identifier columns fit beside 20 columns of prose;
    else each row's identifiers on one padded line with its prose indented below; else each row as
    ``column: value`` pairs packed into lines, a pair never split. When stdout is not a terminal:
    plain padded text, one line per row, that the reader wraps.
    """
    c = c or console
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [max([len(name)] + [r[i].cell_len for r in cells]) for i, (name, _, _) in enumerate(columns)]
    ids = [i for i, (_, _, prose) in enumerate(columns) if not prose]
    prose_cols = [i for i in range(len(columns)) if i not in ids]

    def padded(row: list[Text], which: list[int]) -> Text:
        line = Text()
        for n, i in enumerate(which):
            last = n == len(which) - 1
            pad = Text(" " * (widths[i] - row[i].cell_len)) if not last or columns[i][1] == "right" else Text()
            line.append_text(pad + row[i] if columns[i][1] == "right" else row[i] + pad)
            if not last:
                line.append("  ")
        return line

    head = [Text(name) for name, _, _ in columns]
    if not c.is_terminal:
        c.print(Text(title, style="bold"), soft_wrap=True)
        for row in [head] + cells:
            c.print(padded(row, list(range(len(columns)))), soft_wrap=True)
        if caption:
            c.print(Text(caption), soft_wrap=True)
        return
    id_width = sum(widths[i] for i in ids) + 2 * (len(ids) - 1)
    if id_width + sum(min(widths[i], 20) + 2 for i in prose_cols) <= c.width:
        t = Table(title=Text(title), caption=Text(caption) if caption else None, box=box.SIMPLE_HEAD,
                  show_edge=False, pad_edge=False, padding=(0, 1), collapse_padding=True)
        for (name, justify, prose), w in zip(columns, widths):
            if prose:
                t.add_column(name, justify=justify, overflow="fold", min_width=min(w, 20))
            else:
                t.add_column(name, justify=justify, no_wrap=True, min_width=w)
        for r in cells:
            t.add_row(*r)
        c.print(t)
        return
    c.print(Text(title, style="bold"))
    if id_width <= c.width:
        c.print(padded(head, ids), style="bold")
        for row in cells:
            c.print(padded(row, ids))
            for i in prose_cols:
                c.print(Text("    ") + row[i])
    else:
        for row in cells:
            lines, line = [], Text()
            for i in ids:
                pair = Text(f"{columns[i][0]}: ") + row[i]
                if line.cell_len and line.cell_len + 2 + pair.cell_len > c.width:
                    lines.append(line)
                    line = Text("    ")
                line.append_text((Text("  ") if line.plain.strip() else Text()) + pair)
            lines.append(line)
            for line in lines:
                c.print(line, no_wrap=True, overflow="ignore", crop=False)
            for i in prose_cols:
                c.print(Text("    ") + row[i])
    if caption:
        c.print(Text(caption))


def _fields(rows: list[tuple[str, object]], c: Console | None = None) -> None:
    """Label / value lines (values verbatim, never cut)."""
    c = c or console
    width = max(len(k) for k, _ in rows)
    if c.is_terminal:
        head = Table.grid(padding=(0, 2))
        head.add_column(style="bold", no_wrap=True, min_width=width)
        head.add_column(overflow="fold")
        for k, v in rows:
            head.add_row(Text(k), _cell(v))
        c.print(head)
        return
    for k, v in rows:
        c.print(Text(k.ljust(width) + "  ", style="bold") + _cell(v), soft_wrap=True)


def _progress(disable: bool):
    """A progress bar on stderr: spinner, the step running (verbatim), bar, percentage, elapsed time.

    Off with ``--json`` and when stderr is not a terminal (a pipe or a log file gets no bar, and no
    blank line where a transient bar was cleared).
    """
    from rich.progress import BarColumn, Progress, SpinnerColumn, TaskProgressColumn, TextColumn, TimeElapsedColumn

    disable = disable or not err_console.is_terminal
    return Progress(SpinnerColumn(), TextColumn("{task.description}", markup=False), BarColumn(),
                    TaskProgressColumn(), TimeElapsedColumn(), console=err_console, transient=True,
                    disable=disable)


class _StepProgress:
    """``progress(done, total, step)`` for build_archive: the bar shows the step running.

    A total of 0 is a step that cannot be measured (the bar pulses). When every recording is read
    and the library still works (writing the archive and MCAP), the bar says so instead of
    sitting at 100 %.
    """

    def __init__(self, bar, task, *, writing: str = "writing the archive"):
        self.bar, self.task, self.writing = bar, task, writing

    def __call__(self, done: int, total: int, step: str) -> None:
        if total and total > 0:
            if step == "decoding" and done >= total:
                self.bar.update(self.task, description=self.writing, completed=done, total=None)
            else:
                self.bar.update(self.task, description=step, completed=done, total=total)
        else:
            self.bar.update(self.task, description=step, total=None)


# ---- telemetry core commands (dictionary, info) --------------------------------------------


def _print_json(obj) -> None:
    click.echo(json.dumps(obj, indent=2, sort_keys=False, default=str))


@cli.command("dictionary")
@click.option("--file", "path", type=click.Path(), default=None,
              help="A dictionary CSV to load instead of the packaged SA-203 one.")
@click.option("--group", default=None, help="Only entries of this measurement group (exit 1 naming the "
              "dictionary's groups if it has none such).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts.")
@click.pass_context
def dictionary_cmd(ctx: click.Context, path: str | None, group: str | None, as_json: bool) -> None:
    """List the telemetry dictionary (codes, scales, units, rates, compression).

    Example:

    \b
      $ lvdc dictionary --group gimbal
    """
    from lvdc.telemetry.dictionary import load_dictionary

    d = load_dictionary(path)
    all_rows = d.to_rows()
    groups = sorted({r["group"] for r in all_rows})
    if group is not None and group not in groups:
        _fail(ctx, f"dictionary {d.name} has no group {group!r}; its groups: {', '.join(groups)}")
    rows = [r for r in all_rows if group is None or r["group"] == group]
    if as_json:
        _print_json({"name": d.name, "sha256": d.sha256, "source": d.source, "entries": rows})
        ctx.exit(EXIT_OK)
    table_rows = []
    for r in rows:
        scale = f"B{r['binary_scale']}" if r["encoding"] == "scaled" else r["encoding"]
        codec = f"{r['codec']}/{r['aperture_lsb']}" if r["codec"] else ""
        table_rows.append([r["id_octal"], r["name"], r["unit"], scale, r["group"], f"{r['rate_hz']:g}", codec,
                           r["description"]])
    cols = [(c, "right" if c == "Hz" else "left", False) for c in ("id", "name", "unit", "scale", "group", "Hz",
                                                                   "codec")]
    _table(f"dictionary {d.name} ({len(rows)} of {len(d)} entries), sha256 {d.sha256}",
           cols + [("description", "left", True)], table_rows)
    ctx.exit(EXIT_OK)


def _render_info(s: dict) -> None:
    fr, w = s["frames"], s["words"]
    dmatch = (Text("matches", style="green") if s["dictionary"]["match"]
              else Text("differs from the one used to decode", style="red"))
    b = s["bytes"]
    span = s["time_span"]
    _fields([
        ("file", s["file"]),
        ("station", s["station"]),
        ("acquired", s["acquisition_utc"] or "unknown"),
        ("time span", f"{span['first_utc']} → {span['end_utc']} ({span['duration_s'] or 0:.1f} s)"),
        ("dictionary", Text(f"{s['dictionary']['name']} {s['dictionary']['sha256']} ") + dmatch),
        ("frames", f"{fr['total']} = {fr['good']} good + {fr['bad']} bad + {fr['missing']} missing"
                   f"  (+{fr['duplicated']} duplicated, {fr['truncated']} truncated)"),
        ("words", f"{w['in_good_frames']} in good frames, {w['recovered_from_bad_frames']} recovered "
                  f"from bad frames, {w['parity_failures']} parity failures, {w['unknown_id']} unknown IDs"),
        ("CRC failures", str(s["crc_failures"])),
        ("sync losses", str(s["sync_losses"])),
        ("gaps", str(len(s["gaps"]))),
        ("bytes", f"{b['read']} read = {b['header']} header + {b['in_frames']} in frames + {b['unframed']} unframed"),
        ("status", Text("clean", style="green") if s["status"] == "clean" else Text("anomalies", style="yellow")),
    ])
    _table("words by identification code",
           [("id", "left", False), ("name", "left", False), ("count", "right", False),
            ("parity failures", "right", False)],
           [[r["id_octal"], r["name"] or Text("unknown", style="red"), str(r["count"]), str(r["parity_failures"])]
            for r in s["words_by_id"]])
    kinds = {k: v for k, v in s["issues"].items() if v}
    if kinds:
        _say("issues: " + ", ".join(f"{k} {v}" for k, v in kinds.items()))
    for g in s["gaps"][:20]:
        _say(f"gap after frame {g['after_frame']}: {g['start_utc']} → {g['end_utc']} ({g['duration_s']:.3f} s)")


class _UtcTime(click.ParamType):
    """An ISO 8601 UTC time (``1966-07-05T14:53:17Z``) as integer ns since 1970 (UTC)."""

    name = "UTC"

    def convert(self, value, param, ctx):
        if isinstance(value, int):
            return value
        try:
            t = dt.datetime.fromisoformat(str(value).replace("Z", "+00:00"))
        except ValueError:
            self.fail(f"{value!r} is not an ISO 8601 UTC time such as 1966-07-05T14:53:17Z", param, ctx)
        if t.tzinfo is None:
            t = t.replace(tzinfo=dt.timezone.utc)
        d = t - dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
        return (d.days * 86_400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000


@cli.command("decode")
@click.argument("inputs", nargs=-1, required=False, type=click.Path())
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Archive directory to write (a non-empty one is refused unless --overwrite).")
@click.option("--overwrite", is_flag=True, help="Replace an existing lvdc archive at --out (atomically).")
@click.option("--mcap", "mcap_path", type=click.Path(dir_okay=False), default=None,
              help="Also write an MCAP file for Foxglove.")
@click.option("--dictionary", "dict_path", type=click.Path(), default=None,
              help="Decode with this dictionary CSV, even if the recordings name another.")
@click.option("--mission", default=None, help="Mission partition name (default: from the recordings' metadata).")
@click.option("--yalvdc", "pio_log", type=click.Path(), default=None,
              help="Decode a Virtual AGC yaLVDC PIO log (--log-pio=1) instead of station recordings.")
@click.option("--definitions", "tsv", type=click.Path(), default=None,
              help="The Virtual AGC telemetry definitions TSV for --yalvdc.")
@click.option("--program", type=click.Choice(["AS206RAM", "AS512", "AS513"]), default="AS206RAM", show_default=True,
              help="Which definitions section the emulated program uses.")
@click.option("--epoch", "epoch_ns", type=_UtcTime(), default=None,
              help="With --yalvdc: the UTC time of the log's first cycle (default: unknown, so the GRR is "
                   "unknown).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run the per-recording work on the Dask cluster at ADDRESS (tcp://host:8786; needs the dask "
                   "extra, and workers that see the recordings and --out at the same paths).")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON.")
@click.pass_context
def decode_cmd(ctx: click.Context, inputs, out_dir, overwrite, mcap_path, dict_path, mission, pio_log, tsv, program,
               epoch_ns, scheduler, as_json) -> None:
    """Decode station recordings (files or directories) into a Parquet archive (and MCAP).

    With --yalvdc LOG --definitions TSV, build the same archive from an emulated LVDC's PIO log.

    Example:

    \b
      $ lvdc decode samples/ --out archive --mcap sa203.mcap
      $ lvdc decode campaign/ --out archive --scheduler tcp://head:8786
    """
    # overwrite is passed only when asked for: build_archive(..., overwrite=False) is the agreed default
    replace = {"overwrite": True} if overwrite else {}
    if pio_log:
        if inputs or not tsv:
            raise click.UsageError("--yalvdc takes no RECORDING arguments and needs --definitions TSV")
        if scheduler is not None:
            raise click.UsageError("--scheduler is for station recordings (a yaLVDC log is one pass)")
        from lvdc.archive.build import build_archive_from_pio

        epoch = {} if epoch_ns is None else {"epoch_ns": epoch_ns}
        with _progress(as_json) as bar:
            bar.add_task("decoding the yaLVDC log", total=None)
            manifest = build_archive_from_pio(pio_log, tsv, out_dir, program=program, mcap_path=mcap_path,
                                              mission=mission, **epoch, **replace)
        src = manifest.get("source", {})
        if src.get("telemetry_words") == 0:
            _fail(ctx, f"{pio_log}: no telemetry word in its {src.get('lines', 0)} line(s) "
                       f"({src.get('unparsable_lines', 0)} unparsable): not a yaLVDC PIO log (--log-pio=1)?")
        _print_json(manifest) if as_json else _render_manifest(manifest, out_dir)
        ctx.exit(EXIT_ANOMALIES if manifest["status"] == "anomalies" else EXIT_OK)
    if epoch_ns is not None:
        raise click.UsageError("--epoch is for --yalvdc logs (station recordings carry their own time)")
    engine = {"scheduler": scheduler} if scheduler is not None else {}  # a Dask cluster (issue 15)
    if not inputs:
        raise click.UsageError("give RECORDING files or directories, or --yalvdc LOG --definitions TSV")
    from lvdc.archive.build import build_archive
    from lvdc.decoders.decode import expand_paths
    from lvdc.telemetry.dictionary import load_dictionary

    if not expand_paths(inputs):  # only folders, none holding a recording: say which
        _fail(ctx, f"no .lvdc recordings in {', '.join(inputs)}")
    d = load_dictionary(dict_path) if dict_path else None
    with _progress(as_json) as bar:
        task = bar.add_task("surveying", total=None)
        manifest = build_archive(inputs, out_dir, dictionary=d, mcap_path=mcap_path, mission=mission,
                                 progress=_StepProgress(bar, task, writing="writing the archive"
                                                        + (" and MCAP" if mcap_path else "")), **replace, **engine)
    if as_json:
        _print_json(manifest)
    else:
        _render_manifest(manifest, out_dir)
    status = manifest["status"]
    ctx.exit(EXIT_ERROR if status == "unreadable" else EXIT_ANOMALIES if status == "anomalies" else EXIT_OK)


def _render_manifest(m: dict, out_dir: str) -> None:
    rows = [[p["pass_id"], Path(p["file"]).name,
             f"{p['frames_good']}/{p['frames_bad']}/{p['frames_missing']}/{p['frames_duplicated']}",
             str(p["words_read"]), str(p["samples"]), str(p["words_quarantined_parity"]),
             str(p["words_dropped_duplicate_received"]), f"{p['clock_offset_ns'] / 1e6:.3f}"]
            for p in m["passes"]]
    cols = [(c, "left" if c in ("pass", "file") else "right", False)
            for c in ("pass", "file", "frames good/bad/missing/dup", "words", "samples", "parity", "dup rx",
                      "clock offset ms")]
    _table(f"archive {out_dir}: mission {m['mission']}, GRR {m.get('grr_utc') or 'unknown'}", cols, rows)
    tot = m["totals"]
    _say(f"{tot['samples']} samples of {len(m['samples_per_quantity'])} quantities; "
         f"{tot['words_quarantined_parity']} words quarantined; "
         f"{tot['words_dropped_duplicate_received']} received twice (kept once); "
         f"{len(m['gaps'])} coverage gaps; counts reconcile: {'yes' if m['reconciles'] else 'NO'}")
    if m["issues"]:
        _say("issues: " + ", ".join(f"{k} {v}" for k, v in sorted(m["issues"].items())))
    for u in m["unreadable"]:
        _say(("unreadable:", "red"), " ", u["error"], c=err_console)
    if m.get("mcap"):
        _say(f"MCAP: {m['mcap']['file']} ({m['mcap']['messages']} messages)"
             + (f", Foxglove layout {m['mcap']['layout']}" if m["mcap"].get("layout") else ""))


@cli.command("info")
@click.argument("recordings", nargs=-1, required=True, type=click.Path())
@click.option("--dictionary", "dict_path", type=click.Path(), default=None,
              help="Decode with this dictionary CSV instead of the packaged one.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON for scripts (a list, one object per file, "
              "in argument order).")
@click.pass_context
def info_cmd(ctx: click.Context, recordings: tuple[str, ...], dict_path: str | None, as_json: bool) -> None:
    """Summarize station recordings (files, or the .lvdc files in folders): station, time span,
    frames, words by ID, CRC/parity, gaps.

    Example:

    \b
      $ lvdc info samples/sa203-bda-damaged.lvdc
    """
    from lvdc.decoders.decode import expand_paths
    from lvdc.decoders.station import summarize_recording
    from lvdc.telemetry.dictionary import load_dictionary

    d = load_dictionary(dict_path) if dict_path else None
    items: list[tuple[str, str | None]] = []  # (file, error) in argument order
    for arg in recordings:
        found = expand_paths([arg])
        if not found:
            items.append((arg, f"{arg}: a folder with no .lvdc recordings"))
        items += [(str(p), None) for p in found]
    results = []
    with _progress(as_json or len(items) < 2) as bar:
        task = bar.add_task("reading", total=len(items))
        for path, error in items:
            bar.update(task, description=path)
            if error is None:
                try:
                    results.append(summarize_recording(path, d))
                except LvdcError as exc:
                    error = str(exc)
            if error is not None:
                results.append({"file": path, "error": error, "status": "unreadable"})
            bar.advance(task)
    if as_json:
        _print_json(results)
    else:
        for s in results:
            if s["status"] == "unreadable":
                _print_error(s["error"])
            else:
                _render_info(s)
    if any(s["status"] == "unreadable" for s in results):
        ctx.exit(EXIT_ERROR)
    ctx.exit(EXIT_ANOMALIES if any(s["status"] != "clean" for s in results) else EXIT_OK)


# ---- simulator commands (simulate) ---------------------------------------------------------

#: lvdc.simulator.run.MAX_ORBITS, not imported (that loads the whole simulator for every command);
#: tests/test_time_tag.py asserts they agree.
MAX_ORBITS = 48.0
ORBITS_HELP = ("Orbits of coast after S-IVB cutoff, each a nodal revolution of the orbit flown, at most "
               f"{MAX_ORBITS:g}: the mission stays within 3 days (more is refused before anything runs, "
               "exit 2; a scenario whose orbit is so long that the orbits end past 3 days is refused at "
               "cutoff, exit 1).")


@cli.command("simulate")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Run directory for truth.parquet, telemetry_requests.parquet, summary.json.")
@click.option("--orbits", default=4.0, show_default=True, type=click.FloatRange(min=0.0, max=MAX_ORBITS),
              help=ORBITS_HELP)
@click.option("--seed", default=0, show_default=True, type=int, help="Sensor-noise seed.")
@click.option("--scenario", "scenario_path", type=click.Path(), default=None,
              help="Scenario TOML overriding the packaged SA-203 defaults, or a packaged scenario by "
                   "name: 'circular' (section II's 185.325 km circular orbit).")
@click.option("--preset", "preset_deck", type=click.Path(), default=None,
              help="Take the IGM and vehicle presets from an RTCC-style card deck (samples/decks/sa203_preset.deck).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.pass_context
def simulate_cmd(ctx: click.Context, out_dir: str, orbits: float, seed: int,
                 scenario_path: str | None, preset_deck: str | None, as_json: bool) -> None:
    """Fly SA-203 (GRR, S-IB, S-IVB IGM burn, N orbits), downlink it, and record the station passes.

    An orbit is one nodal revolution of the orbit flown (J2, drag). Writes RUN/truth.parquet,
    events.parquet, telemetry_requests.parquet, summary.json, the downlink tables and
    RUN/recordings/*.lvdc (one per station pass).

    Example:

    \b
      $ lvdc simulate --out run --orbits 1
      $ lvdc simulate --out run --scenario circular
    """
    from lvdc.simulator.pipeline import run_mission
    from lvdc.simulator.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    if preset_deck:
        from lvdc.rtcc import presets_from_deck
        from lvdc.simulator.scenario import scenario_with_presets

        scenario = scenario_with_presets(scenario, presets_from_deck(preset_deck))
    with _progress(as_json) as bar:
        task = bar.add_task("simulating", total=1.0)
        s = run_mission(out_dir, scenario=scenario, orbits=orbits, seed=seed,
                        progress=lambda f, step: bar.update(task, completed=f, description=step))
    if as_json:
        _print_json(s)
        ctx.exit(EXIT_OK)
    ins = s["insertion"]
    rows = [
        ["cutoff, s from liftoff", f"{ins['t_liftoff_s']:.2f}"],
        ["velocity, m/s", f"{ins['velocity_m_s']:.3f} ({ins['velocity_error_m_s']:+.3f})"],
        ["radius, m", f"{ins['radius_m']:.1f} ({ins['radius_error_m']:+.1f})"],
        ["altitude, m", f"{ins['altitude_m']:.0f}"],
        ["flight-path angle, deg", f"{ins['flight_path_angle_deg']:+.4f}"],
        ["inclination, deg", f"{ins['inclination_deg']:.5f} ({ins['inclination_error_deg']:+.5f})"],
        ["descending node, deg", f"{ins['descending_node_deg']:.5f} ({ins['descending_node_error_deg']:+.5f})"],
        ["eccentricity (osculating)", f"{ins['eccentricity']:.5f}"],
        ["perigee / apogee altitude, km (osculating at thrust end)",
         f"{ins['perigee_altitude_m'] / 1e3:.1f} / {ins['apogee_altitude_m'] / 1e3:.1f}"],
        ["two-body period, min (osculating)", f"{ins['period_s'] / 60:.2f}"],
    ]
    rows += _flown_orbit_rows(s["orbit"])
    for key, nav in s["navigation_error"].items():
        rows.append([f"navigation error {key.replace('_', ' ')}", f"{nav['position_m']:.1f} m, "
                     f"{nav['velocity_m_s']:.3f} m/s"])
    _table(f"{s['mission']} insertion (S-IVB velocity cutoff)", [("quantity", "left", False),
                                                                 ("value", "right", False)], rows)
    _table("events", [("event", "left", False), ("s from GRR", "right", False), ("s from liftoff", "right", False)],
           [[name, f"{e['t_grr_s']:.2f}", "" if e["t_liftoff_s"] is None else f"{e['t_liftoff_s']:.2f}"]
            for name, e in s["events"].items()])
    tel = s["telemetry"]
    _say(f"telemetry: {tel['words_sent']} words sent (at most {tel['max_words_in_60s']} in any 60 s), "
         f"{len(tel['passes'])} station passes recorded; compressed samples: "
         f"{tel['compressed_samples_taken']} taken, {tel['compressed_samples_dumped']} dumped, "
         f"{tel['compressed_samples_lost']} lost (buffer high water {tel['buffer_high_water_words']} of "
         f"{tel['buffer_words']} words)")
    end = s.get("end", {})
    if end.get("reason") == "reentry":
        _say((f"the orbit decayed: the entry interface ({end['interface_altitude_m'] / 1e3:.1f} km) is "
              f"reached at GRR + {end['t_grr_s']:.0f} s, after {end['orbits_flown']:.2f} of the "
              f"{orbits:g} orbits asked for; the mission ends there", "yellow"), c=err_console)
    _say(f"wrote {out_dir}/truth.parquet, events.parquet, telemetry_requests.parquet, summary.json and "
         f"{len(tel['recordings'])} recordings in {out_dir}/recordings")
    ctx.exit(EXIT_OK)


def _flown_orbit_rows(orbit: dict) -> list[list[str]]:
    """The orbit flown (summary.json "orbit"): mean elements and the nodal period."""
    mean = orbit["mean"]
    if mean is None:
        return [["orbit flown", "no full revolution (orbits count two-body periods)"]]
    return [
        ["perigee / apogee altitude, km (mean, first revolution)",
         f"{mean['perigee_altitude_m'] / 1e3:.1f} / {mean['apogee_altitude_m'] / 1e3:.1f}"],
        ["eccentricity, inclination deg (mean)", f"{mean['eccentricity']:.5f}, {mean['inclination_deg']:.4f}"],
        ["lowest / highest point, km above the equatorial radius (flown)",
         f"{orbit['min_radius_altitude_m'] / 1e3:.1f} / {orbit['max_radius_altitude_m'] / 1e3:.1f}"],
        ["nodal period, min (flown; one --orbits)", f"{orbit['nodal_period_s'] / 60:.2f}"],
    ]


@cli.command("demo")
@click.option("--out", "out_dir", default="lvdc-demo", show_default=True, type=click.Path(file_okay=False),
              help="Directory for the run, the recordings, the archive, the MCAP file and report.html.")
@click.option("--orbits", default=4.0, show_default=True, type=click.FloatRange(min=0.0, max=MAX_ORBITS),
              help=ORBITS_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.pass_context
def demo_cmd(ctx: click.Context, out_dir: str, orbits: float, as_json: bool) -> None:
    """The whole pipeline on its defaults: simulate SA-203, record the station passes, decode, archive, report.

    Example:

    \b
      $ lvdc demo --out lvdc-demo
    """
    import gc

    from lvdc._heap import keep_freed_memory
    from lvdc.mission import run_demo

    # what is imported lives to the end: the collector need not walk it again at every full
    # collection of the run (about 0.1 s of the demo, issue 17)
    gc.freeze()
    with _progress(as_json) as bar:
        task = bar.add_task("simulating", total=1.0)

        def progress(step: str, f: float | None) -> None:
            if f is None:  # a step that cannot be measured: keep the bar where it is, say what runs
                bar.update(task, description=step)
            else:
                bar.update(task, description=step, completed=f)

        # one long pipeline in this process: freed arrays reused, no huge pages zeroed for NumPy's
        # (lvdc._heap; most of the demo's system time was the kernel zeroing fresh pages, issue 17)
        with keep_freed_memory():
            s = run_demo(out_dir, orbits=orbits, progress=progress)
    if as_json:
        _print_json(s)
        ctx.exit(EXIT_OK if s["archive"]["status"] == "clean" else EXIT_ANOMALIES)
    ins, tel, arc, files = s["insertion"], s["telemetry"], s["archive"], s["files"]
    _say(("SA-203 flown", "bold"), f": S-IVB cutoff at T+{ins['t_liftoff_s']:.1f} s, "
         f"{ins['velocity_m_s']:.2f} m/s at {ins['altitude_m'] / 1e3:.1f} km, inclination "
         f"{ins['inclination_deg']:.4f} deg, orbit {ins['perigee_altitude_m'] / 1e3:.0f} x "
         f"{ins['apogee_altitude_m'] / 1e3:.0f} km osculating at insertion")
    orbit = s["orbit"]
    if orbit["mean"] is not None:
        _say(("orbit flown", "bold"), f": mean {orbit['mean']['perigee_altitude_m'] / 1e3:.0f} x "
             f"{orbit['mean']['apogee_altitude_m'] / 1e3:.0f} km, lowest point "
             f"{orbit['min_radius_altitude_m'] / 1e3:.0f} km, nodal period "
             f"{orbit['nodal_period_s'] / 60:.2f} min (the two-body period at insertion: "
             f"{orbit['osculating']['period_s'] / 60:.2f} min)")
    stations = sorted({p["station"] for p in s["stations"]})
    _say(("stations", "bold"), f": {len(s['stations'])} passes by {len(stations)} stations ({', '.join(stations)})")
    _say(("downlink", "bold"), f": {tel['words_sent']} LVDC words sent, never more than "
         f"{tel['max_words_in_60s']} in 60 s (mean {tel['mean_words_per_min']:.0f}/min)")
    _say(("compression", "bold"), f": {tel['compressed_samples_taken']} samples taken out of view, "
         f"{tel['compressed_samples_dumped']} dumped, {tel['compressed_samples_lost']} lost "
         f"(buffer high water {tel['buffer_high_water_words']} words)")
    _say(("archive", "bold"), f": {arc['samples']} real-time samples of {arc['quantities']} quantities and "
         f"{arc['compressed_samples']} reconstructed from the dumps; status {arc['status']}; "
         f"counts reconcile: {'yes' if arc['reconciles'] else 'NO'}")
    _say(("files", "bold"), ":")
    for label, key in (("run", "run"), ("recordings", "recordings"), ("archive", "archive"), ("MCAP", "mcap")):
        _say(f"  {label:<11}", files[key])
    _say(f"  {'report':<11}", files["report"] or "not written: it needs plotly (pip install 'lvdc[report]')")
    _say(("next", "bold"), ": ", ("lvdc info " + files["recordings"] + "/*.lvdc", "cyan"))
    _say(("  or read ", ""), files["archive"] + "/samples", " with pandas, polars or DuckDB, or query it: ",
         ("lvdc sql " + files["archive"], "cyan"))
    _say(("  or open ", ""), files["mcap"], " in Foxglove (its layout beside it)")
    if files["report"]:
        _say(("  or open ", ""), files["report"], " in a browser (it works offline)")
    ctx.exit(EXIT_OK if arc["status"] == "clean" else EXIT_ANOMALIES)


@cli.command("report")
@click.argument("archive", type=click.Path())
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="The HTML file to write (one self-contained file; an existing file is replaced only if "
                   "it is a report lvdc wrote).")
@click.option("--run", "run_dir", type=click.Path(), default=None,
              help="A simulator run folder (truth.parquet, summary.json): adds the reconstruction against "
                   "truth and the compression buffer's fill.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.pass_context
def report_cmd(ctx: click.Context, archive: str, out_path: str, run_dir: str | None, as_json: bool) -> None:
    """A quicklook report of ARCHIVE in one HTML file that opens offline in any browser.

    Ground track with the MSFN stations and passes, a pass timeline, time histories per group,
    events and data quality; with --run, the reconstruction against truth (docs/report.md).
    Needs the 'report' extra (plotly). Exit 0 for a clean archive, 3 for one with anomalies.

    Example:

    \b
      $ lvdc report lvdc-demo/archive --run lvdc-demo/run --out lvdc-demo/report.html
    """
    from lvdc.views.report import build_report

    with _progress(as_json) as bar:
        task = bar.add_task("reading the archive", total=None)
        r = build_report(archive, out_path, run_dir=run_dir,
                         progress=lambda step: bar.update(task, description=step))
    if as_json:
        _print_json(r)
    else:
        _say(("report", "bold"), f": {r['report']}")
        _say(f"  {len(r['plots'])} plots ({r['traces']} traces, {r['points']} points drawn), "
             f"{r['passes']} passes, {r['bytes'] / 1e6:.1f} MB in {r['seconds']:.1f} s; archive status {r['status']}")
    ctx.exit(EXIT_OK if r["status"] == "clean" else EXIT_ANOMALIES)


# ---- Monte Carlo study (montecarlo) ----------------------------------------------------------

#: lvdc.studies.montecarlo.MAX_RUNS, not imported (that loads the simulator for every command).
MAX_MC_RUNS = 1_000_000


def _g(v, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


@cli.command("montecarlo")
@click.option("--runs", type=click.IntRange(min=1, max=MAX_MC_RUNS), default=None,
              help="Number of flights (required unless --replay). Flights already in DIR are skipped: "
                   "an interrupted study resumes, and a larger N extends it.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Study folder: study.json, flights/ (Parquet, one row per flight), summary.json, plots/.")
@click.option("--dispersions", "dispersions_path", type=click.Path(), default=None,
              help="Dispersion TOML (default: the packaged lvdc/studies/data/dispersions.toml).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Study seed S: flight i's inputs and sensor seed derive from (S, i) alone.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on an existing Dask cluster (tcp://host:8786) instead of an embedded one.")
@click.option("--workers", type=click.IntRange(min=0), default=None,
              help="Worker processes of the embedded cluster (default: one per core); 0 flies serially "
                   "in this process. The results are the same either way.")
@click.option("--replay", "replay_run", type=click.IntRange(min=0), default=None, metavar="I",
              help="Do not fly: write flight I of the study in --out as a scenario file and print the "
                   "`lvdc simulate` command that flies it alone.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.pass_context
def montecarlo_cmd(ctx: click.Context, runs, out_dir, dispersions_path, seed, scheduler, workers, replay_run,
                   as_json) -> None:
    """Dispersion study: N flights of SA-203 with perturbed vehicle and sensors, on Dask.

    Each flight flies powered flight to insertion with inputs drawn from the dispersion file;
    the summary gives mean, sigma, 3-sigma and worst of every insertion error with 95 %
    confidence intervals. A flight that fails is a row with its status. Exit 0 when every flight
    reached velocity cutoff, 3 when some did not (see summary.json "not_ok").

    Example:

    \b
      $ lvdc montecarlo --runs 100 --out mc --seed 1
    """
    from lvdc.studies.montecarlo import replay, run_study

    if replay_run is not None:
        r = replay(out_dir, replay_run)
        if as_json:
            _print_json({"scenario": str(r["scenario"]), "seed": r["seed"], "command": r["command"]})
        else:
            _say(f"wrote {r['scenario']}; fly flight {replay_run} alone with:")
            _say(("  " + r["command"], "cyan"))
        ctx.exit(EXIT_OK)
    if runs is None:
        raise click.UsageError("--runs is required (or --replay I to re-fly one flight)", ctx=ctx)
    with _progress(as_json) as bar:
        task = bar.add_task("starting the engine", total=runs)
        bad = [0]

        def progress(done: int, total: int, status: str) -> None:
            bad[0] += status not in ("ok", "starting", "resumed")
            what = "flying" if not bad[0] else f"flying ({bad[0]} not ok)"
            bar.update(task, completed=done, total=total,
                       description=f"resumed at {done}" if status == "resumed" else what)

        result = run_study(out_dir, runs, dispersions=dispersions_path, seed=seed, scheduler=scheduler,
                           workers=workers, progress=progress)
    s = result.summary
    code = EXIT_OK if s["by_status"].get("ok", 0) == s["flights"] else EXIT_ANOMALIES
    if as_json:
        _print_json(s)
        ctx.exit(code)
    rows = []
    for key, st in s["statistics"].items():
        if st["n"] == 0:
            continue
        ci = st.get("three_sigma_ci95")
        rows.append([st["label"], _g(st["mean"]), _g(st.get("sigma")), _g(st.get("three_sigma")),
                     f"{_g(ci[0], 3)} - {_g(ci[1], 3)}" if ci else "-", _g(st["worst"]), _g(st["p99_73_abs"])])
    _table(f"{s['flights']} flights (statistics of the {s['by_status'].get('ok', 0)} that reached velocity cutoff)",
           [(c, "left" if c == "quantity" else "right", False)
            for c in ("quantity", "mean", "sigma", "3-sigma", "3-sigma 95% CI", "worst", "p99.73 |x|")], rows,
           caption="CI: 95 % chi-square interval of sigma (normal errors assumed); p99.73 |x|: the empirical "
                   "counterpart of 3-sigma")
    w = s["within_issue3_bounds"]
    lo, hi = w["fraction_ci95"]
    _say(f"within the issue-3 insertion bounds: {w['flights']} of {s['flights']} "
         f"({100 * w['fraction']:.1f} %, 95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)")
    _say("by status: " + ", ".join(f"{k} {v}" for k, v in s["by_status"].items())
         + (f"; {result.skipped} resumed from {out_dir}" if result.skipped else ""))
    if "plots" in s:
        _say(s["plots"], c=err_console)
    _say(f"wrote {out_dir}/flights (Parquet, one row per flight), summary.json"
         + (", plots/" if "plots" in result.paths else ""))
    ctx.exit(code)


# ---- compression commands (compress ...) ---------------------------------------------------


@cli.group("compress", cls=LvdcGroup)
def compress_group() -> None:
    """Redundancy-reduction codecs (ZOP, ZOI, FOP, FOI) and compression-ratio analysis."""


@compress_group.command("analyze")
@click.argument("run", type=click.Path())
@click.option("--quantity", "-q", "quantities", multiple=True, metavar="MNEMONIC",
              help="Quantity to analyze (repeatable; default: every section III.M quantity in the run). "
                   "One the run does not hold, or not a III.M quantity, is an error (exit 1).")
@click.option("--aperture", "-k", "apertures", multiple=True, type=click.IntRange(min=0), metavar="LSB",
              help="Aperture half-width K in LSB (repeatable; default 1 2 4 8 16).")
@click.option("--coverage", type=click.FloatRange(0.0, 1.0), default=None,
              help="Fraction of the run in station view (budget = 200 words/min x time out of view); "
                   "default: from the run's station passes (summary.json).")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write the JSON report to this file (atomically).")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False), default=None,
              help="Write PNG plots into this directory (needs the 'plot' extra).")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON report instead of tables.")
@click.pass_context
def compress_analyze(ctx, run, quantities, apertures, coverage, out_path, plots_dir, as_json) -> None:
    """Bits per sample, ratio and error of every codec on the quantities of simulator run RUN.

    Example:

    \b
      $ lvdc compress analyze lvdc-demo/run -q XS -k 4
    """
    from lvdc.studies.compression_ratios import analyze_run, plot_report, write_report

    aps = tuple(apertures) or (1, 2, 4, 8, 16)
    with _progress(as_json) as bar:
        task = bar.add_task("reading the run", total=None)
        steps = _StepProgress(bar, task)

        def progress(done: int, total: int, label: str) -> None:
            steps(done, total, label if not total else f"compressing {label}")

        report = analyze_run(run, quantities or None, aps, coverage=coverage, progress=progress)
        if out_path:
            bar.update(task, description=f"writing {out_path}", total=None)
            write_report(report, out_path)
        if plots_dir:
            bar.update(task, description=f"plotting into {plots_dir}", total=None)
            plot_report(report, plots_dir, aperture_lsb=4 if 4 in aps else aps[0])
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=1))
    else:
        def ratio(v: float) -> str:
            return f"{v:.2f}" if v != float("inf") else "-"

        cols = [(c, "left" if c in ("qty", "classic") else "right", False)
                for c in ("qty", "classic", "bits", "ideal", "dpcm", "sz3", "floor", "×floor", "ideal×fl")]
        for k in aps:
            rows = [[row["quantity"], row["best_classic"], f"{row['best_classic_bits']:.3f}",
                     f"{row['classic_ideal_bits']:.3f}", f"{row['dpcm_bits']:.3f}", f"{row['sz3_bits']:.3f}",
                     f"{row['floor_bits']:.3f}", ratio(row["classic_over_floor"]),
                     ratio(row["classic_ideal_over_floor"])] for row in report.summary(k)]
            _table(f"K = {k} LSB: bits per sample (26-bit words = 26)", cols, rows,
                   caption="classic: the best of zop/zoi/fop/foi in LVDC words; ideal: the best classic codec's "
                           "tuples under an ideal zero-order code; ×floor: bits over the floor (- where the "
                           "floor estimate is 0)")
        _table(f"all quantities: budget {report.budget_words:.0f} words",
               [(c, "right", False) for c in ("method", "K", "words", "words/min", "fits", "within bound")],
               [[t["method"], str(t["aperture_lsb"]), str(t["n_words"]), f"{t['words_per_min']:.0f}",
                 "yes" if t["fits_budget"] else "no", "yes" if t["all_within_bound"] else "NO"]
                for t in report.totals])
        if report.missing:
            _say(f"not in the run: {', '.join(report.missing)}", c=err_console)
    ok = all(r.within_bound for r in report.results)
    ctx.exit(EXIT_OK if ok else EXIT_ANOMALIES)


# ---- views: SQL over an archive (sql) -----------------------------------------------------

#: Rows a table shows on the terminal; --csv, --json and --parquet give every row.
SQL_TABLE_ROWS = 1000


def _render_result(table, fmt: str) -> None:
    """One query's result as a table (verbatim cells, never cut), CSV or JSON on stdout."""
    from lvdc.views.sql import csv_text, json_rows, text_rows

    if fmt == "csv":
        click.echo(csv_text(table), nl=False)
        return
    if fmt == "json":
        click.echo(json.dumps(json_rows(table), indent=1, ensure_ascii=False))
        return
    import pyarrow as pa

    n = table.num_rows
    shown = table.slice(0, SQL_TABLE_ROWS)
    numeric = [pa.types.is_integer(f.type) or pa.types.is_floating(f.type) or pa.types.is_decimal(f.type)
               for f in table.schema]
    caption = (f"first {SQL_TABLE_ROWS} of {n} rows: --csv, --json or --parquet FILE give them all"
               if n > SQL_TABLE_ROWS else None)
    _table(f"{n} row{'s' if n != 1 else ''}", [(name, "right" if num else "left", False)
                                               for name, num in zip(table.column_names, numeric)],
           text_rows(shown), caption=caption)


def _sql_prompt(db, fmt: str) -> bool:
    """Read statements from stdin until ``.quit``, ``.exit`` or the end; each runs when a line ends
    it with ``;`` (an unfinished last one runs at the end). Returns whether every statement ran."""
    from lvdc.errors import QueryError
    from lvdc.views.sql import statement_complete

    stdin = sys.stdin  # CliRunner(input=...) replaces it too
    interactive = stdin.isatty()
    if interactive:
        _say(f"lvdc sql on {db.archive}: end a statement with ';'; .tables lists the views, .quit leaves",
             c=err_console)
    ok, buf = True, []

    def run(text: str) -> bool:
        try:
            _render_result(db.query(text), fmt)
            return True
        except QueryError as exc:
            _print_error(exc)
            return False

    while True:
        if interactive:
            click.echo("  ...> " if buf else "lvdc> ", nl=False, err=True)
        line = stdin.readline()
        if not line:
            break
        word = line.strip()
        if not buf and word.startswith("."):
            if word in (".quit", ".exit"):
                break
            if word == ".tables":
                _table("views", [("view", "left", False), ("holds", "left", True)], list(db.views.items()))
            else:
                _print_error(f"unknown command {word!r}: .tables lists the views, .quit leaves")
                ok = False
            continue
        if not word and not buf:
            continue
        buf.append(line)
        if statement_complete("".join(buf)):
            ok = run("".join(buf)) and ok
            buf = []
    if "".join(buf).strip():
        ok = run("".join(buf)) and ok
    return ok


@cli.command("sql")
@click.argument("archive", type=click.Path())
@click.argument("query", required=False)
@click.option("--csv", "as_csv", is_flag=True, help="Print the result as CSV.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON (a list of row objects).")
@click.option("--parquet", "parquet_path", type=click.Path(dir_okay=False), default=None,
              help="Write the result to this Parquet file (atomically; an existing file is refused unless "
                   "--overwrite).")
@click.option("--overwrite", is_flag=True, help="Replace an existing Parquet file at --parquet.")
@click.pass_context
def sql_cmd(ctx: click.Context, archive: str, query: str | None, as_csv: bool, as_json: bool,
            parquet_path: str | None, overwrite: bool) -> None:
    """Query ARCHIVE (from lvdc decode) in SQL with DuckDB; with no QUERY, a prompt.

    Views: samples (value in the LVDC's unit, value_conv in unit_conv: deg, m, m/s, m/s^2, s),
    duplicates, quarantine, one per group (navigation, gimbal, ...), events (with time_base),
    issues, passes, coverage, gaps, manifest, dictionary, units. UTC times are TIMESTAMP columns.
    Only reads are run; the archive is never modified. docs/archive.md has example queries.

    Example:

    \b
      $ lvdc sql lvdc-demo/archive "select name, count(*) from samples group by name"
    """
    from lvdc.views.sql import connect, write_parquet

    if as_csv and as_json:
        raise click.UsageError("--csv and --json: choose one")
    fmt = "csv" if as_csv else "json" if as_json else None
    if parquet_path and (fmt or query is None):
        raise click.UsageError("--parquet takes one QUERY and no --csv or --json" if query is not None else
                               "--parquet needs a QUERY")
    if overwrite and not parquet_path:
        raise click.UsageError("--overwrite goes with --parquet FILE")
    with connect(archive) as db:
        if query is None:
            ctx.exit(EXIT_OK if _sql_prompt(db, fmt or "table") else EXIT_ERROR)
        table = db.query(query)
        if parquet_path:
            write_parquet(table, parquet_path, overwrite=overwrite, archive=archive, sql=query)
            _say(f"wrote {parquet_path}: {table.num_rows} rows, {table.num_columns} columns", c=err_console)
        else:
            _render_result(table, fmt or "table")
    ctx.exit(EXIT_OK)


# ---- RTCC card commands (cards ...) --------------------------------------------------------


def _cards_issue_table(issues, c: Console | None = None) -> None:
    _table(f"{len(issues)} issue(s)",
           [("card", "right", False), ("columns", "left", False), ("kind", "left", False), ("message", "left", True)],
           [[str(row.card), f"{row.first_column}-{row.last_column}", row.kind, row.message]
            for row in issues.itertuples(index=False)], c=c)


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
    """Decode DECK into a table of parameters with units (exit 3 if it has problems).

    Example:

    \b
      $ lvdc cards decode samples/decks/table_ii_example.deck
    """
    from lvdc.rtcc import decode_deck

    result = decode_deck(Path(deck), kind=kind)
    if out:
        with atomic_path(out) as tmp:
            result.table.to_parquet(tmp, index=False)
    if as_json:
        click.echo(json.dumps(result.to_dict(), ensure_ascii=False, indent=1))
    elif not out:
        rows = []
        for row in result.table.itertuples(index=False):
            if row.type in ("unused", "reserved") and not row.text.strip():
                continue
            value = (row.text.strip() if row.type == "text" else
                     f"{int(row.value)}" if row.type == "int" and row.value == row.value else f"{row.value!r}")
            name = row.name + (f"[{row.index}]" if row.index else "")
            rows.append([str(row.card), str(row.card_number), str(row.field), row.symbol, name, value, row.unit])
        _table(f"{result.source}: {result.kind}, {len(result.cards)} cards",
               [(c, "right" if c in ("card", "no.", "field", "value") else "left", False)
                for c in ("card", "no.", "field", "symbol", "name", "value", "unit")], rows)
    if out and not as_json:
        _say(f"wrote {out}: {len(result.table)} fields of {len(result.cards)} cards")
    if not result.valid and not as_json:
        _cards_issue_table(result.issues, c=err_console)
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


@cards_group.command("encode")
@click.argument("table_path", metavar="TABLE")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="The deck file to write.")
@click.pass_context
def cards_encode(ctx: click.Context, table_path: str, out: str) -> None:
    """Punch the Parquet TABLE (from `cards decode --out`) as a card deck (exit 3 if it has problems).

    Example:

    \b
      $ lvdc cards encode table.parquet --out again.deck
    """
    import pandas as pd

    from lvdc.errors import CardDeckError
    from lvdc.rtcc import decode_deck, encode_deck

    if Path(table_path).is_dir():
        raise CardDeckError(f"cannot read table {table_path}: it is a folder, expected a Parquet file")
    try:
        table = pd.read_parquet(table_path)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise CardDeckError(f"cannot read table {table_path}: {reason}") from exc
    deck = encode_deck(table)
    atomic_write_text(out, deck, newline="")
    result = decode_deck(deck, kind=str(table["deck"].iloc[0]))
    _say(f"wrote {out}: {len(result.cards)} cards ({result.kind})")
    if not result.valid:
        _cards_issue_table(result.issues, c=err_console)
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


@cards_group.command("validate")
@click.argument("deck")
@click.option("--kind", type=click.Choice(["tli_mcc", "pfp", "preset_tape", "pfp_constants", "sa203_preset"]),
              help="Deck kind (detected from the identification columns when omitted).")
@click.option("--json", "as_json", is_flag=True, help="Print the issue rows as JSON.")
@click.pass_context
def cards_validate(ctx: click.Context, deck: str, kind: str | None, as_json: bool) -> None:
    """Check DECK: exit 0 valid, 3 decoded with problems, 1 unreadable.

    Example:

    \b
      $ lvdc cards validate samples/decks/table_x_constants.deck
    """
    from lvdc.rtcc import decode_deck

    result = decode_deck(Path(deck), kind=kind)
    if as_json:
        click.echo(json.dumps(result.to_dict(content=False), indent=1))
    elif result.valid:
        _say(f"{result.source}: valid {result.kind} deck, {len(result.cards)} cards")
    else:
        _cards_issue_table(result.issues)
    ctx.exit(EXIT_OK if result.valid else EXIT_ANOMALIES)


def main() -> None:
    """Console-script entry point. Subcommands end with ``ctx.exit(code)`` for their status."""
    cli(prog_name="lvdc")


if __name__ == "__main__":
    main()
