"""Regenerate the sample RTCC card decks in ``samples/decks/`` (run from anywhere).

    .venv/bin/python samples/make_decks.py

Each deck ``<case>.deck`` gets a ``<case>.json`` saying what it holds. The decks are made with
the library's own encoder (``lvdc.rtcc``), so they are in the MSC card format of
MSC IN 68-FM-271 (seed 003) except where the document's own example text is kept verbatim.
"""

from __future__ import annotations

import json
import tomllib
from decimal import Decimal
from pathlib import Path

from lvdc.rtcc import blank_table, decode_deck, encode_deck, field_defs, presets_from_deck

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "samples" / "decks"

# Table X, "Preflight constants (data) - (powered flight processor - IGM)", seed 003 p. 19 ff.,
# in the table's order and as printed (K_alpha1, K_alpha2 and K_po, K_yo share a row each).
TABLE_X = {
    "k_alpha1": "0", "k_alpha2": "0", "dtgm_s": "584.0", "dtig_s": "577.8", "k_p0_deg": "90.0",
    "k_y0_deg": "0.0", "k_t3": "0.0", "t2_burn_s": "0.0", "t_b2_s": "1.0", "k_pc_s": "0.0",
    "eps1_s": "1000.", "eps2_s": "30.", "eps3_s": "30.", "eps4_s": "3.", "r_phi_t": "1.0",
    "r_phi_v": "-0.4", "chi_dot_yl_deg_s": "1.0", "chi_dot_zl_deg_s": "1.0", "chi_dot_xl_deg_s": "1.0",
    "c0_prime_s": "10.0", "dt_4m_s": "100.0", "v_ex3_km_s": "4.1835690", "m_dot_3_kg_s": "217.6286",
    "t0_tb6_s": "0.0", "t1_tb6_s": "570.0", "t2_tb6_s": "577.8", "t3_tb6_s": "581.4",
    "t4_tb6_s": "583.4", "dtt_s": "2.0", "dtv_s": "540.0", "th0_lbf": "47.0", "th1_lbf": "1085.0",
    "th2_lbf": "89 353.0", "th3_lbf": "180 519.0", "th4_opp1_lbf": "201 967.0",
    "th4_opp2_lbf": "201 710.0", "thto_lbf": "26 130.0", "thv_lbf": "12.0", "mf0_lb_s": ".11",
    "mf1_lb_s": "3.72", "mf2_lb_s": "181.67", "mf3_lb_s": "435.50", "mf4_opp1_lb_s": "477.92",
    "mf4_opp2_lb_s": "477.77", "mft0_lb_s": "16", "mfv_lb_s": ".31",
}

# Table II example values (seed 003 p. 7): card 1 "341 1 0.108E+03 P 693411108P1", card 5
# "0.7253621E+02 0.10300832E+01 0.45056623E+02 0.938E+02 693411108P5" and the G.m.t. of
# pericynthion "108.3E + 03" on card 6 (the OCR's blanks inside it dropped). Cards 2-4 have no
# example values in the document: they are punched as zeros.
TABLE_II_TEXT = {
    (1, 1): "341", (1, 2): "1", (1, 3): "0.108E+03", (1, 4): "P",
    (5, 1): "0.7253621E+02", (5, 2): "0.10300832E+01", (5, 3): "0.45056623E+02", (5, 4): "0.938E+02",
    (6, 1): "108.3E+03",
}


def _write(case: str, deck: str, about: dict) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    result = decode_deck(deck)
    assert result.valid, result.issues.to_string()
    assert encode_deck(result) == deck
    (OUT / f"{case}.deck").write_text(deck, encoding="ascii", newline="")
    about = {"deck": f"{case}.deck", "kind": result.kind, "cards": len(result.cards),
             "valid": True, **about}
    (OUT / f"{case}.json").write_text(json.dumps(about, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def table_x_deck() -> str:
    t = blank_table("pfp_constants", year=68, day_of_year=356)
    for name, text in TABLE_X.items():
        value = float(Decimal(text.replace(" ", "")))
        t.loc[t["name"] == name, "value"] = value
    return encode_deck(t)


def sa203_deck() -> str:
    toml = tomllib.loads((ROOT / "lvdc" / "simulator" / "data" / "sa203.toml").read_text(encoding="utf-8"))
    t = blank_table("sa203_preset", year=66, day_of_year=186)  # 1966-07-05, day 186
    for fd in field_defs("sa203_preset"):
        section, key = fd.key.split(".", 1)
        index = None
        if key.endswith("]"):
            key, index = key[:-1].split("[")
        value = toml[section][key] if index is None else toml[section][key][int(index)]
        t.loc[t["name"] == fd.name, "value"] = float(value)
    return encode_deck(t)


def table_ii_deck() -> str:
    t = blank_table("tli_mcc", year=69, datasets=[dict(launch_day_of_year=341, opportunity=1,
                                                       launch_azimuth_deg=108.0, injection_window="P")])
    real = t["type"] == "real"
    t.loc[real, "value"] = 0.0
    for (card, fld), text in TABLE_II_TEXT.items():
        row = (t["card"] == card) & (t["field"] == fld)
        t.loc[row, "text"] = text.rjust(17)
        if text.isalpha():
            continue
        t.loc[row, "value"] = float(text)
    return encode_deck(t)


# The damaged table X deck: each damage, and the issue row (card, first column, last column,
# kind) it must produce. For a "missing" row the card is the missing card's number.
DAMAGED_ISSUES = [
    [3, 18, 34, "not_numeric"],     # card 3 field 2 (K_pc) punched with a letter O for a zero
    [5, 71, 73, "identification"],  # card 5 identification says day 357, the deck's is 356
    [7, 1, 80, "missing"],          # card 7 dropped
    [10, 75, 77, "order"],          # cards 10 and 11 swapped (deck positions 9 and 10)
]


def table_x_damaged_deck() -> str:
    lines = table_x_deck().splitlines()
    lines[2] = lines[2][:17] + "3.0000O000".rjust(17) + lines[2][34:]
    lines[4] = lines[4][:70] + "357" + lines[4][73:]
    del lines[6]
    lines[8], lines[9] = lines[9], lines[8]
    return "\n".join(lines) + "\n"


def _write_damaged(case: str, deck: str, expected: list[list], about: dict) -> None:
    result = decode_deck(deck)
    got = [list(r) for r in result.issues[["card", "first_column", "last_column", "kind"]].itertuples(index=False)]
    assert got == expected, got
    assert encode_deck(result) == deck
    (OUT / f"{case}.deck").write_text(deck, encoding="ascii", newline="")
    about = {"deck": f"{case}.deck", "kind": result.kind, "cards": len(result.cards), "valid": False,
             **about, "issues": [dict(zip(("card", "first_column", "last_column", "kind", "message"),
                                          [*e, m])) for e, m in zip(expected, result.issues["message"])]}
    (OUT / f"{case}.json").write_text(json.dumps(about, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def main() -> None:
    _write("table_x_constants", table_x_deck(), {
        "source": "RTCC Requirements for Apollo 8: Preflight Information (MSC IN 68-FM-271), table X",
        "layout": "lvdc pfp_constants: table X parameters in the table's order, four to a card, MSC card "
                  "format; identification 68356KNNN (1968, day 356, deck letter K, card number)",
        "units": "as printed in table X (s, deg, deg/s, km/s, kg/s, lbf, lb/s)",
    })
    _write("sa203_preset", sa203_deck(), {
        "source": "lvdc/simulator/data/sa203.toml (the simulator's SA-203 presets); end conditions and "
                  "initial state from the SA-203 MDD section III.B (seed 000)",
        "layout": "lvdc sa203_preset, MSC card format; identification 66186SNNN (1966, day 186, deck "
                  "letter S, card number)",
        "presets": presets_from_deck(sa203_deck()),
    })
    _write("table_ii_example", table_ii_deck(), {
        "source": "table II (p. 7) example cards 1 and 5 and the card 6 G.m.t. of pericynthion; cards 2-4 "
                  "have no example values in the document and are zeros",
        "layout": "tli_mcc: one data set of six cards, identification 693411108PN",
    })
    _write_damaged("table_x_damaged", table_x_damaged_deck(), DAMAGED_ISSUES, {
        "source": "table_x_constants.deck with four kinds of damage (samples/make_decks.py, DAMAGED_ISSUES)",
    })


if __name__ == "__main__":
    main()
