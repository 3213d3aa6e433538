"""`lvdc cards ...`: exit statuses (0 valid, 3 decoded with problems, 1 unreadable) and output,
against the committed sample decks and their descriptions (samples/decks/*.json)."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from lvdc.cli import cli

DECKS = Path(__file__).resolve().parent.parent / "samples" / "decks"


def run(*args: str):
    return CliRunner().invoke(cli, ["cards", *args], catch_exceptions=False)


def test_validate_valid_deck_exits_0():
    r = run("validate", str(DECKS / "table_x_constants.deck"))
    assert r.exit_code == 0, r.output
    assert "valid pfp_constants deck, 12 cards" in r.output


def test_validate_damaged_deck_matches_its_description():
    expected = json.loads((DECKS / "table_x_damaged.json").read_text(encoding="utf-8"))
    r = run("validate", str(DECKS / "table_x_damaged.deck"), "--json")
    assert r.exit_code == 3
    got = json.loads(r.output)
    assert got["valid"] is False and got["kind"] == "pfp_constants"
    keys = ("card", "first_column", "last_column", "kind", "message")
    assert [{k: i[k] for k in keys} for i in got["issues"]] == expected["issues"]


def test_validate_damaged_deck_renders_a_table():
    r = run("validate", str(DECKS / "table_x_damaged.deck"))
    assert r.exit_code == 3
    assert "4 issue(s)" in r.output and "not_numeric" in r.output and "71-73" in r.output


def test_unreadable_deck_exits_1(tmp_path):
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01\x02\x03")
    r = CliRunner().invoke(cli, ["cards", "validate", str(junk)])
    assert r.exit_code == 1
    assert "error:" in r.stderr and "NUL" in r.stderr
    r = CliRunner().invoke(cli, ["cards", "decode", str(tmp_path / "absent.deck")])
    assert r.exit_code == 1 and "cannot read deck" in r.stderr


def test_decode_json_has_the_example_card():
    r = run("decode", str(DECKS / "table_ii_example.deck"), "--json")
    assert r.exit_code == 0
    got = json.loads(r.output)
    card5 = [f for f in got["fields"] if f["card_number"] == 5]
    assert [(f["name"], f["value"], f["unit"]) for f in card5] == [
        ("dpsi_tei_deg", 72.53621, "deg"), ("dv_tei_km_s", 1.0300832, "km/s"),
        ("t_te_hr", 45.056623, "hr"), ("i_fr_deg", 93.8, "deg")]
    assert got["cards"][4]["id_text"] == "693411108P5 "


def test_decode_renders_a_table():
    r = run("decode", str(DECKS / "table_ii_example.deck"))
    assert r.exit_code == 0
    assert "dv_tei_km_s" in r.output and "km/s" in r.output


def test_decode_out_then_encode_gives_the_same_bytes(tmp_path):
    src = DECKS / "sa203_preset.deck"
    r = run("decode", str(src), "--out", str(tmp_path / "t.parquet"))
    assert r.exit_code == 0 and "wrote" in r.output
    r = run("encode", str(tmp_path / "t.parquet"), "--out", str(tmp_path / "again.deck"))
    assert r.exit_code == 0, r.output
    assert (tmp_path / "again.deck").read_bytes() == src.read_bytes()
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, no temporary left


def test_decode_damaged_exits_3():
    r = run("decode", str(DECKS / "table_x_damaged.deck"))
    assert r.exit_code == 3


def test_encode_unreadable_table_exits_1(tmp_path):
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    r = CliRunner().invoke(cli, ["cards", "encode", str(bad), "--out", str(tmp_path / "x.deck")])
    assert r.exit_code == 1 and "cannot read table" in r.stderr
    assert not (tmp_path / "x.deck").exists()


def test_a_simulation_from_the_preset_deck_matches_the_toml_defaults(tmp_path):
    """Issue 8: `lvdc simulate --preset DECK` gives the same summary as the TOML defaults."""
    from lvdc.rtcc import presets_from_deck
    from lvdc.simulator.scenario import scenario_with_presets
    from lvdc.simulator.run import simulate
    from lvdc.simulator.scenario import default_scenario

    deck = DECKS / "sa203_preset.deck"
    base = default_scenario()
    from_deck = scenario_with_presets(base, presets_from_deck(deck))
    a = simulate(base, orbits=0).summary
    b = simulate(from_deck, orbits=0).summary
    assert a["insertion"] == b["insertion"] and a["events"] == b["events"]
    r = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path / "R"), "--orbits", "0.02", "--preset", str(deck),
                                 "--json"])
    assert r.exit_code == 0, r.output
