"""`lvdc dictionary` and `lvdc info`: output, JSON, and exit status (0 clean, 3 anomalies, 1 unreadable, 2 usage)."""

from __future__ import annotations

import json
import subprocess
import sys

from click.testing import CliRunner

from lvdc.cli import EXIT_ANOMALIES, EXIT_ERROR, EXIT_OK, EXIT_USAGE, cli
from lvdc.telemetry.dictionary import default_dictionary


def run(*args: str):
    return CliRunner().invoke(cli, list(args))


def test_dictionary_json_lists_every_entry():
    r = run("dictionary", "--json")
    assert r.exit_code == EXIT_OK, r.output
    doc = json.loads(r.output)
    d = default_dictionary()
    assert doc["name"] == "SA-203" and doc["sha256"] == d.sha256
    assert [e["name"] for e in doc["entries"]] == [m.name for m in d]
    xs = next(e for e in doc["entries"] if e["name"] == "XS")
    assert xs["id_octal"] == "0044" and xs["binary_scale"] == 23 and xs["unit"] == "m"


def test_dictionary_table_and_group_filter():
    r = run("dictionary", "--group", "gimbal")
    assert r.exit_code == EXIT_OK
    assert "FINEX" in r.output and "XS " not in r.output


def test_dictionary_from_a_bad_file_exits_1_with_every_problem(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("# dictionary: x\nid_octal,name\n")
    r = run("dictionary", "--file", str(p))
    assert r.exit_code == EXIT_ERROR
    assert "header lacks column(s)" in r.output


def _sample_expectations(summary: dict, expected: dict) -> None:
    """Compare `lvdc info --json` against what samples/<case>.json says the sample holds."""
    assert summary["station"] == expected["station"]
    assert summary["dictionary"]["name"] == expected["dictionary"]
    assert summary["dictionary"]["sha256"] == expected["dictionary_sha256"]
    assert summary["acquisition_utc"] == expected["acquisition_utc"]
    assert summary["bytes"]["read"] == expected["bytes"]
    assert summary["bytes"]["unframed"] == expected["unframed_bytes"]
    for k, v in expected["frames"].items():
        assert summary["frames"][k] == v, k
    assert summary["words"]["in_good_frames"] == expected["words_in_good_frames"]
    assert summary["words"]["recovered_from_bad_frames"] == expected["recovered_from_bad_frames"]
    assert summary["words"]["parity_failures"] == expected["parity_failures"]
    assert summary["words"]["untimed_frame"] == expected.get("untimed_frame_words", 0)  # docs/dev/trust.md §1
    assert summary["words"]["crc_frame"] == expected.get("crc_frame_words", 0)
    assert {r["id_octal"]: r["count"] for r in summary["words_by_id"] if r["count"]} == expected["words_by_id"]
    assert summary["crc_failures"] == expected["crc_failures"]
    assert summary["sync_losses"] == expected["sync_losses"]
    assert summary["status"] == expected["status"]


def test_info_json_on_the_clean_sample_reports_what_its_json_says(samples_dir):
    r = run("info", "--json", str(samples_dir / "sa203-bda-clean.lvdc"))
    assert r.exit_code == EXIT_OK, r.output
    (summary,) = json.loads(r.output)
    _sample_expectations(summary, json.loads((samples_dir / "sa203-bda-clean.json").read_text()))
    assert summary["gaps"] == []


def test_info_json_on_the_damaged_sample_reports_what_its_json_says(samples_dir):
    r = run("info", "--json", str(samples_dir / "sa203-bda-damaged.lvdc"))
    assert r.exit_code == EXIT_ANOMALIES, r.output
    (summary,) = json.loads(r.output)
    _sample_expectations(summary, json.loads((samples_dir / "sa203-bda-damaged.json").read_text()))


def test_info_table_for_people(samples_dir):
    r = run("info", str(samples_dir / "sa203-bda-damaged.lvdc"))
    assert r.exit_code == EXIT_ANOMALIES
    for text in ("BDA", "words by identification code", "TASEC", "missing", "anomalies"):
        assert text in r.output


def test_info_on_unreadable_input_exits_1_and_still_reports_the_rest(tmp_path, samples_dir):
    junk = tmp_path / "junk.lvdc"
    junk.write_bytes(b"not a recording at all")
    r = run("info", "--json", str(samples_dir / "sa203-bda-clean.lvdc"), str(junk))
    assert r.exit_code == EXIT_ERROR
    doc = json.loads(r.stdout)
    assert doc[0]["status"] == "clean" and doc[1]["status"] == "unreadable"
    assert "expected magic" in doc[1]["error"]


def test_usage_errors_exit_2():
    assert run("info").exit_code == EXIT_USAGE
    assert run("no-such-command").exit_code == EXIT_USAGE


def test_console_script_exit_status(samples_dir):
    """The installed entry point keeps the exit codes (not only CliRunner)."""
    damaged = str(samples_dir / "sa203-bda-damaged.lvdc")
    p = subprocess.run([sys.executable, "-m", "lvdc.cli", "info", "--json", damaged], capture_output=True)
    assert p.returncode == EXIT_ANOMALIES
    p = subprocess.run([sys.executable, "-m", "lvdc.cli", "info", "/nonexistent.lvdc"], capture_output=True, text=True)
    assert p.returncode == EXIT_ERROR and "error:" in p.stderr
