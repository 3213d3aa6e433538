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

# ---- compression commands (compress ...) ---------------------------------------------------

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
