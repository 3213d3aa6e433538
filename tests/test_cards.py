"""RTCC card decks: reference values from the documents, the sample decks, and corruption tests.

Seed 003 is *RTCC Requirements for Apollo 8: Preflight Information* (MSC IN 68-FM-271); seed 000
is the SA-203 Mission Defining Document. Every corruption test asserts the exact issue rows and
that every other card still decodes to the same values.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from lvdc import rtcc as C
from lvdc.errors import CardDeckError

ROOT = Path(__file__).resolve().parent.parent
DECKS = ROOT / "samples" / "decks"

# Table II (p. 7), the example card 5, as the document prints it (field by field).
EXAMPLE_CARD_5 = "".join(f.rjust(17) for f in (
    "0.7253621E+02", "0.10300832E+01", "0.45056623E+02", "0.938E+02")) + "693411108P5 "


def issue_rows(result: C.DeckResult) -> list[tuple]:
    return [tuple(r) for r in result.issues[["card", "first_column", "last_column", "kind"]].itertuples(index=False)]


def values_by_card(result: C.DeckResult) -> dict[tuple[int, int], float]:
    t = result.table
    return {(int(n), int(f)): v for n, f, v in zip(t["card_number"], t["field"], t["value"])}


def lines_of(name: str) -> list[str]:
    return (DECKS / name).read_text(encoding="ascii").splitlines()


def deck_of(lines: list[str]) -> str:
    return "\n".join(lines) + "\n"


def put(line: str, first_column: int, text: str) -> str:
    return line[:first_column - 1] + text + line[first_column - 1 + len(text):]


# ---- the document's examples ----------------------------------------------------------------


def test_table_ii_example_card_decodes_to_its_four_parameters():
    # Table II (p. 7): card 5 carries delta-psi_tei, delta-V_tei, T_te and I_fr (docs/corrections.md).
    r = C.decode_deck(EXAMPLE_CARD_5, kind="tli_mcc", fragment=True)
    assert r.valid
    got = r.table[["card_number", "field", "symbol", "name", "value", "unit"]].to_records(index=False).tolist()
    assert got == [
        (5, 1, "Δψ_tei", "dpsi_tei_deg", 72.53621, "deg"),
        (5, 2, "ΔV_tei", "dv_tei_km_s", 1.0300832, "km/s"),
        (5, 3, "T_te", "t_te_hr", 45.056623, "hr"),
        (5, 4, "I_fr", "i_fr_deg", 93.8, "deg"),
    ]
    card = r.cards.iloc[0]
    assert (card.id_year, card.id_day_of_year, card.id_opportunity, card.id_launch_azimuth_deg,
            card.id_injection_window, card.id_card_number) == (69, 341, 1, 108, "P", 5)
    assert C.encode_deck(r) == EXAMPLE_CARD_5


def test_example_card_alone_without_fragment_reports_the_rest_of_its_data_set_missing():
    r = C.decode_deck(EXAMPLE_CARD_5 + "\n", kind="tli_mcc")
    assert issue_rows(r) == [(1, 1, 80, "missing"), (1, 1, 80, "missing")]
    assert "cards 1-4 missing" in r.issues.message[0] and "lacks card 6" in r.issues.message[1]


def test_table_ii_sample_deck_holds_the_examples():
    r = C.decode_deck(DECKS / "table_ii_example.deck")
    assert r.kind == "tli_mcc" and r.valid and len(r.cards) == 6
    v = r.values()
    assert v["launch_day_of_year[1]"] == 341 and v["opportunity[1]"] == 1
    assert v["launch_azimuth_deg[1]"] == 108.0  # "0.108E+03"
    assert v["gmt_pc_hr[1]"] == 108.3e3  # card 6, "108.3E + 03" as printed
    window = r.table[(r.table.card == 1) & (r.table.field == 4)]
    assert window.text.iloc[0].strip() == "P" and window.id_injection_window.iloc[0] == "P"


def test_table_x_sample_deck_values():
    # Table X (seed 003 p. 19 ff.), values as printed; exact because the deck keeps every digit.
    r = C.decode_deck(DECKS / "table_x_constants.deck")
    assert r.kind == "pfp_constants" and r.valid
    v = r.values()
    assert v["v_ex3_km_s"] == 4.1835690
    assert v["m_dot_3_kg_s"] == 217.6286
    assert v["th4_opp1_lbf"] == 201967.0 and v["th4_opp2_lbf"] == 201710.0
    assert v["mf4_opp1_lb_s"] == 477.92 and v["mfv_lb_s"] == 0.31
    assert v["dtgm_s"] == 584.0 and v["eps1_s"] == 1000.0 and v["r_phi_v"] == -0.4
    assert len(v) == 46


def test_sa203_preset_deck_reference_values_and_mapping():
    # SA-203 MDD (seed 000) section III.B: launch site, firing azimuth and IGM end conditions.
    p = C.presets_from_deck(DECKS / "sa203_preset.deck")
    assert p["igm.terminal_velocity_m_s"] == 7792.1414
    assert p["igm.terminal_radius_m"] == 6557572.9
    assert p["igm.inclination_deg"] == 31.952112
    assert p["igm.descending_node_deg"] == 120.43206
    assert p["mission.firing_azimuth_deg"] == 72.0
    assert p["mission.launch_latitude_deg"] == 28.531424
    assert p["igm.terminal_gravity_m_s2[1]"] == -9.2722517
    assert p["sib.engines"] == 8 and isinstance(p["sib.engines"], int)


def test_sa203_preset_keys_are_the_simulator_scenario_keys():
    toml_path = ROOT / "lvdc" / "simulator" / "data" / "sa203.toml"
    if not toml_path.exists():
        pytest.skip("the simulator's sa203.toml is not in this tree")
    toml = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    from_mdd = {f.key for f in C.field_defs("sa203_preset") if f.citation.startswith("SA-203 MDD")}
    for key, value in C.presets_from_deck(DECKS / "sa203_preset.deck").items():
        section, name = key.split(".", 1)
        index = None
        if name.endswith("]"):
            name, index = name[:-1].split("[")
        assert name in toml.get(section, {}), f"{key} is not a scenario key of sa203.toml"
        want = toml[section][name] if index is None else toml[section][name][int(index)]
        assert isinstance(value, int) == isinstance(want, int), key
        # The document's values must agree; the simulator's tuned values may move between
        # regenerations of the sample (samples/make_decks.py reads sa203.toml).
        if key in from_mdd:
            assert value == want, f"{key}: deck {value!r}, sa203.toml {want!r}"


@pytest.mark.parametrize("name", ["table_ii_example.deck", "table_x_constants.deck", "sa203_preset.deck"])
def test_sample_decks_are_valid_and_reencode_byte_for_byte(name):
    data = (DECKS / name).read_bytes()
    r = C.decode_deck(DECKS / name)
    assert r.valid, r.issues.to_string()
    assert C.encode_deck(r).encode("ascii") == data
    assert C.validate_deck(DECKS / name).empty


def test_public_names_are_exact():
    assert sorted(C.__all__) == sorted([
        "CARD_WIDTH_COLUMNS", "FIELD_COLUMNS", "ID_COLUMNS", "ISSUE_COLUMNS", "ISSUE_KINDS",
        "TABLE_COLUMNS", "DECK_FORMATS", "FieldDef", "IdPart", "BlockLayout", "DeckFormat",
        "DeckResult", "parse_fortran_number", "format_number", "field_defs", "decode_deck",
        "encode_deck", "validate_deck", "blank_table", "presets_from_deck"])
    assert all(hasattr(C, name) for name in C.__all__)


# ---- numbers -------------------------------------------------------------------------------


@pytest.mark.parametrize("text, value", [
    ("0.108E+03", 108.0), ("0.10300832E+01", 1.0300832), ("108.3E+03", 108300.0), ("0.938E+02", 93.8),
    ("584.0", 584.0), ("1000.", 1000.0), (".11", 0.11), ("-0.4", -0.4), ("16", 16.0),
    ("7.79214140+003", 7792.1414), ("-4.00000000-001", -0.4), ("1.0D-3", 0.001), ("2.5e2", 250.0),
    ("  0.7253621E+02", 72.53621),
])
def test_parse_fortran_number(text, value):
    assert C.parse_fortran_number(text) == value


@pytest.mark.parametrize("text", ["", "E+03", "1.2.3", "1 .5", "0.1E", "+", "1.0E+0 3", "O.5"])
def test_parse_fortran_number_rejects(text):
    with pytest.raises(ValueError):
        C.parse_fortran_number(text)


def test_format_number_styles_and_limits():
    assert C.format_number(7792.1414) == "7.79214140+003"
    assert C.format_number(-0.4) == "-4.00000000-001"
    assert C.format_number(4.183569) == "4.18356900"
    assert C.format_number(0.0) == "0.00000000"
    assert C.format_number(72.53621, "fortran_e") == "0.7253621E+02"
    assert C.format_number(1.0300832, "fortran_e") == "0.10300832E+01"
    with pytest.raises(CardDeckError, match="significant digits"):
        C.format_number(1 / 3)  # 16 significant digits do not fit 17 columns with a blank
    with pytest.raises(CardDeckError):
        C.format_number(math.inf)


# ---- layouts -------------------------------------------------------------------------------


def test_pfp_layout_is_table_a_ii():
    # Table A-II: 23 cards per launch day and opportunity (1-460), 4 (461-540), 8 per day (541-620).
    t = C.blank_table("pfp", year=68, launch_days=[356])
    cards = t.drop_duplicates("card")
    assert len(cards) == 620
    by = cards.set_index("card")
    assert by.loc[24, "opportunity_slot"] == 2 and by.loc[47, "group"] == 2 and by.loc[460, "group"] == 10
    assert by.loc[461, "block"] == "restart" and by.loc[465, "opportunity_slot"] == 2
    assert by.loc[541, "block"] == "azimuth" and by.loc[549, "group"] == 2 and by.loc[620, "group"] == 10
    f = t.set_index(["card", "field"])
    # card 1: day, opportunity, t_D, cos sigma; card 2: c3, e_n, RA, DEC; card 4: RA, DEC, t_D, cos sigma
    assert [f.loc[(1, k), "name"] for k in (1, 2, 3, 4)] == ["launch_day_of_year", "opportunity", "t_d_hr", "cos_sigma"]
    assert [f.loc[(2, k), "name"] for k in (1, 2, 3, 4)] == ["c3_er2_hr2", "e_n", "ra_rad", "dec_rad"]
    assert [f.loc[(4, k), "name"] for k in (1, 2, 3, 4)] == ["ra_rad", "dec_rad", "t_d_hr", "cos_sigma"]
    assert f.loc[(23, 4), "name"] == "dec_rad" and f.loc[(23, 4), "index"] == 15
    assert [f.loc[(462, k), "symbol"] for k in (1, 2, 3, 4)] == ["α_TS", "f", "R_N", "T'_3"]
    assert [f.loc[(548, k), "symbol"] for k in (1, 2, 3, 4)] == ["h_33", "h_34", "t_D3", "t_SD3"]
    assert f.loc[(541, 4), "unit"] == "rad/hr" and f.loc[(2, 1), "unit"] == "er^2/hr^2"


def test_preset_tape_positions_are_table_a_i():
    tape = C.field_defs("preset_tape")
    assert [f.position for f in tape] == list(range(1, 347))
    by = {f.position: f for f in tape}
    assert (by[8].symbol, by[8].unit, by[8].index) == ("A_z", "deg", 1)
    assert (by[113].name, by[113].index) == ("t_d_s", 53)
    assert (by[144].unit, by[285].unit, by[290].unit) == ("km^2/s^2", "ft", "m/s")
    assert (by[306].name, by[306].index, by[312].index) == ("f_i", 0, 6)
    assert by[6].type == by[346].type == "reserved"
    assert len(C.blank_table("preset_tape", year=68, day_of_year=356).drop_duplicates("card")) == 87


# ---- unreadable input ----------------------------------------------------------------------


@pytest.mark.parametrize("source, match", [
    ("", "no deck file"),
    ("\n\n   \n", "no cards"),
    (b"\x00\x01\x02binary", "NUL"),
    (b"\xff\xfe" + b"x" * 100, "not text"),
    ("just some prose, not a card deck at all, no identification anywhere to be seen\n", "no card carries"),
    (Path("/nonexistent/deck.txt"), "cannot read"),
])
def test_unreadable_decks_raise(source, match):
    with pytest.raises(CardDeckError, match=match):
        C.decode_deck(source)


def test_unknown_kind_raises():
    with pytest.raises(CardDeckError, match="unknown deck kind"):
        C.decode_deck(EXAMPLE_CARD_5, kind="punched_tape")


# ---- corruption ----------------------------------------------------------------------------

TABLE_X = "table_x_constants.deck"


def _assert_rest_decodes(clean: C.DeckResult, damaged: C.DeckResult, spoiled: set[tuple[int, int]]):
    a, b = values_by_card(clean), values_by_card(damaged)
    for key, value in b.items():
        if key in spoiled:
            continue
        assert key in a and (value == a[key] or (math.isnan(value) and math.isnan(a[key]))), key


@pytest.mark.parametrize("damage, expected, spoiled", [
    # a value punched too wide, running from field 1 into field 2
    (lambda L: L.__setitem__(8, put(L[8], 18, "12345.67890123456")), [(9, 4, 34, "width")], {(9, 1), (9, 2)}),
    # a card one column short
    (lambda L: L.__setitem__(8, L[8][:79]), [(9, 80, 80, "width")], set()),
    # a letter O for a zero
    (lambda L: L.__setitem__(2, put(L[2], 18, "3.0000O000".rjust(17))), [(3, 18, 34, "not_numeric")], {(3, 2)}),
    # an identification that disagrees with the deck (day of year)
    (lambda L: L.__setitem__(4, put(L[4], 71, "357")), [(5, 71, 73, "identification")], set()),
    # a missing card
    (lambda L: L.__delitem__(6), [(7, 1, 80, "missing")], {(7, 1), (7, 2), (7, 3), (7, 4)}),
    # two cards swapped
    (lambda L: L.__setitem__(slice(9, 11), [L[10], L[9]]), [(11, 75, 77, "order")], set()),
    # a card punched twice
    (lambda L: L.insert(5, L[4]), [(6, 75, 77, "duplicate")], set()),
    # a card the layout has no room for
    (lambda L: L.append(put(L[-1], 75, "013")), [(13, 75, 77, "extra")], {(13, 1), (13, 2), (13, 3), (13, 4)}),
    # a value outside its documented range (K_po, 400 deg)
    (lambda L: L.__setitem__(1, put(L[1], 1, "4.00000000+002".rjust(17))), [(2, 1, 17, "range")], {(2, 1)}),
    # a real without its decimal point (an F17.8 read would make 584 into 0.00000584)
    (lambda L: L.__setitem__(0, put(L[0], 35, "584".rjust(17))), [(1, 35, 51, "form")], set()),
    # a blank parameter field (MSC rule 3 wants zero fields)
    (lambda L: L.__setitem__(0, put(L[0], 1, " " * 17)), [(1, 1, 17, "blank")], {(1, 1)}),
    # a number not right-justified
    (lambda L: L.__setitem__(0, put(L[0], 1, "    0.00000000   ")), [(1, 1, 17, "justification")], set()),
], ids=["width-field", "width-card", "not-numeric", "identification", "missing", "order", "duplicate",
        "extra", "range", "form", "blank", "justification"])
def test_table_x_deck_corruption(damage, expected, spoiled):
    clean = C.decode_deck(DECKS / TABLE_X)
    lines = lines_of(TABLE_X)
    damage(lines)
    damaged = C.decode_deck(deck_of(lines))
    assert issue_rows(damaged) == expected, damaged.issues.to_string()
    _assert_rest_decodes(clean, damaged, spoiled)
    # whatever the damage, the deck's bytes survive a decode/encode cycle
    assert C.encode_deck(damaged) == deck_of([line.ljust(80)[:80] for line in lines])


@pytest.fixture(scope="module")
def pfp_deck() -> str:
    t = C.blank_table("pfp", year=68, launch_days=[356, 357])
    for (g, o), base in {(1, 1): 0.0, (1, 2): 0.1, (2, 1): 0.2, (2, 2): 0.3}.items():
        m = (t.block == "targeting") & (t.group == g) & (t.opportunity_slot == o)
        t.loc[m & (t.name == "t_d_hr"), "value"] = [base + 0.25 * i for i in range(15)]
        t.loc[m & (t.name == "cos_sigma"), "value"] = 0.5
        t.loc[m & (t.name == "ra_rad"), "value"] = 1.25
    return C.encode_deck(t)


def _pfp_damage(deck: str, card: int, first_column: int, text: str) -> str:
    lines = deck.splitlines()
    lines[card - 1] = put(lines[card - 1], first_column, text)
    return deck_of(lines)


def test_pfp_deck_is_valid(pfp_deck):
    r = C.decode_deck(pfp_deck)
    assert r.kind == "pfp" and r.valid and len(r.cards) == 620
    assert C.encode_deck(r) == pfp_deck


@pytest.mark.parametrize("card, column, text, expected", [
    # t_D[2] of day 1, opportunity 1 (card 3, field 1) below t_D[1] (card 1, field 3)
    (3, 1, "-1.00000000-001".rjust(17), [(3, 1, 17, "t_d_order")]),
    # the launch day on card 1 disagrees with the identification of cards 1-23
    (1, 1, "358".rjust(17), [(1, 1, 17, "consistency"), (1, 71, 73, "identification")]),
    # card 30 is opportunity 2 of day 1, but its identification says 1
    (30, 74, "1", [(30, 74, 74, "identification")]),
    # the opportunity field of card 24 says 1 where the position says 2
    (24, 18, "1".rjust(17), [(24, 18, 34, "consistency")]),
    # cos sigma outside [-1, 1]
    (2, 35, "", []),
    (1, 52, "1.50000000".rjust(17), [(1, 52, 68, "range")]),
], ids=["t_d", "day-vs-id", "id-vs-position", "opportunity-vs-position", "untouched", "range"])
def test_pfp_deck_corruption(pfp_deck, card, column, text, expected):
    clean = C.decode_deck(pfp_deck)
    damaged = C.decode_deck(_pfp_damage(pfp_deck, card, column, text))
    assert issue_rows(damaged) == expected, damaged.issues.to_string()
    _assert_rest_decodes(clean, damaged, {(card, k) for k in (1, 2, 3, 4)})


def test_pfp_deck_truncated_reports_one_missing_run(pfp_deck):
    lines = pfp_deck.splitlines()[:300]
    r = C.decode_deck(deck_of(lines))
    assert issue_rows(r) == [(301, 1, 80, "missing")]
    assert "cards 301-620 of 620 missing" in r.issues.message[0]


def test_tli_identification_disagrees_with_content():
    lines = lines_of("table_ii_example.deck")
    lines[0] = put(lines[0], 75, "109")  # identification azimuth 109, card says 0.108E+03
    r = C.decode_deck(deck_of(lines))
    # card 1's identification disagrees with its content and with the other five cards
    assert issue_rows(r) == [(1, 75, 77, "identification"), (1, 75, 77, "identification")]
    assert "other cards of data set 1" in r.issues.message[0] and "launch azimuth" in r.issues.message[1]
    assert r.values()["t_te_hr[1]"] == 45.056623


def test_tli_missing_and_out_of_order_cards():
    lines = lines_of("table_ii_example.deck")
    r = C.decode_deck(deck_of([lines[0], lines[1], lines[3], lines[2], lines[4]]))
    assert issue_rows(r) == [(3, 1, 80, "missing"), (4, 79, 80, "order"), (5, 1, 80, "missing")]
    assert r.values()["i_fr_deg[1]"] == 93.8


def test_tli_data_sets_out_of_order():
    one = lines_of("table_ii_example.deck")
    second = [put(line, 74, "2") for line in one]
    second[0] = put(second[0], 18, "2".rjust(17))
    ok = C.decode_deck(deck_of(second + one))  # day 341 azimuth 108: second opportunity first (p. 2)
    assert ok.valid, ok.issues.to_string()
    bad = C.decode_deck(deck_of(one + second))
    assert issue_rows(bad) == [(7, 1, 51, "order")]


def test_validate_deck_accepts_a_table():
    r = C.decode_deck(DECKS / TABLE_X)
    t = r.table.copy()
    t.loc[t.name == "v_ex3_km_s", "value"] = 42.0  # outside [0, 10] km/s
    issues = C.validate_deck(t)
    assert [tuple(x) for x in issues[["card", "first_column", "kind"]].itertuples(index=False)] == [(6, 18, "range")]


def test_encode_rewrites_a_changed_value_and_keeps_the_rest():
    r = C.decode_deck(DECKS / "table_ii_example.deck")
    t = r.table.copy()
    t.loc[t.name == "t_te_hr", "value"] = 57.5
    deck = C.encode_deck(t)
    assert deck.splitlines()[4][34:51] == "       0.575E+02"[-17:].rjust(17)
    assert deck.splitlines()[4][:34] == lines_of("table_ii_example.deck")[4][:34]


def test_presets_from_a_damaged_deck_raise():
    lines = lines_of("sa203_preset.deck")
    lines[2] = put(lines[2], 35, "7.79X14140+003".rjust(17))
    with pytest.raises(CardDeckError, match="card 3 columns 35-51"):
        C.presets_from_deck(deck_of(lines))
    loose = C.presets_from_deck(deck_of(lines), strict=False)
    assert "igm.terminal_velocity_m_s" not in loose and loose["igm.inclination_deg"] == 31.952112


def test_parquet_round_trip(tmp_path):
    r = C.decode_deck(DECKS / "table_x_constants.deck")
    r.table.to_parquet(tmp_path / "t.parquet", index=False)
    back = pd.read_parquet(tmp_path / "t.parquet")
    assert C.encode_deck(back) == (DECKS / "table_x_constants.deck").read_text()


def test_tli_one_card_with_a_wrong_identification_day():
    lines = lines_of("table_ii_example.deck")
    lines[2] = put(lines[2], 71, "342")
    r = C.decode_deck(deck_of(lines))
    assert issue_rows(r) == [(3, 71, 73, "identification")]
    assert "342" in r.issues.message[0] and "341" in r.issues.message[0]
    assert r.values()["t_te_hr[1]"] == 45.056623 and len(r.cards) == 6


@pytest.mark.parametrize("newline, final", [("\r\n", True), ("\n", False), ("\r\n", False)])
def test_line_ends_survive_a_round_trip(newline, final):
    lines = lines_of("table_x_constants.deck")
    deck = newline.join(lines) + (newline if final else "")
    r = C.decode_deck(deck)
    assert r.valid and len(r.cards) == 12
    assert C.encode_deck(r) == deck
