"""Property tests for the card codec: decode(encode(table)) == table over random valid values,
encode(decode(deck)) == deck byte for byte over random valid texts in every FORTRAN notation,
and one spoiled field is caught at its card and columns and nowhere else."""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lvdc import rtcc as C

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
SEMANTIC = ["card", "card_number", "block", "group", "opportunity_slot", "field", "name", "index",
            "type", "value", "id_year", "id_day_of_year", "id_opportunity", "id_launch_azimuth_deg",
            "id_injection_window", "id_card_number"]


def _bounds(kind: str) -> dict[str, tuple[float, float, bool]]:
    out = {}
    for f in C.field_defs(kind):
        lo = -1e6 if math.isinf(f.minimum) else f.minimum
        hi = 1e6 if math.isinf(f.maximum) else f.maximum
        out[f.name] = (lo, hi, f.ascending)
    return out


def short_decimal(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A value in [lo, hi] with at most 9 significant digits, as a deck would carry it."""
    v = float(f"{rng.uniform(lo, hi):.{int(rng.integers(0, 9))}e}")
    return v if lo <= v <= hi else lo


def fill_values(rng: np.random.Generator, t: pd.DataFrame, rows: pd.Index) -> None:
    bounds = _bounds(t["deck"].iloc[0])
    values = t["value"].to_numpy(copy=True)
    for i in rows:
        typ, name = t.at[i, "type"], t.at[i, "name"]
        if name not in bounds:
            continue
        lo, hi, _ = bounds[name]
        if typ == "real":
            values[t.index.get_loc(i)] = short_decimal(rng, lo, hi)
        elif typ == "int":
            values[t.index.get_loc(i)] = float(rng.integers(int(lo), int(hi) + 1))
    t["value"] = values
    for name, (lo, hi, ascending) in bounds.items():  # t_D tables ascend (MSC rule 4, table A-I)
        m = t.index.isin(rows) & (t["name"] == name).to_numpy()
        if ascending and m.any():
            for key, g in t[m].groupby(["group", "opportunity_slot"]):
                vals = sorted({short_decimal(rng, lo, hi) for _ in range(4 * len(g))})
                while len(vals) < len(g):
                    vals = sorted(set(vals) | {short_decimal(rng, lo, hi)})
                picks = sorted(rng.choice(len(vals), size=len(g), replace=False))
                t.loc[g.index, "value"] = [vals[k] for k in picks]


@st.composite
def numbered_tables(draw, kind: str) -> pd.DataFrame:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = C.blank_table(kind, year=draw(st.integers(0, 99)), day_of_year=draw(st.integers(1, 366)))
    fill_values(rng, t, t.index)
    return t


@st.composite
def pfp_tables(draw) -> pd.DataFrame:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n_days = draw(st.integers(0, 10))
    days = sorted(rng.choice(366, size=n_days, replace=False) + 1)
    t = C.blank_table("pfp", year=draw(st.integers(0, 99)), launch_days=[int(d) for d in days])
    rows = t.index[(t["group"] <= n_days) & (t["type"] == "real")]
    fill_values(rng, t, rows)
    return t


@st.composite
def tli_tables(draw) -> pd.DataFrame:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    keys = draw(st.lists(st.tuples(st.integers(1, 366), st.integers(0, 360), st.sampled_from([2, 1])),
                         min_size=1, max_size=4, unique=True))
    keys.sort(key=lambda k: (k[0], k[1], -k[2]))  # day, azimuth, second opportunity first (p. 2)
    datasets = [dict(launch_day_of_year=d, opportunity=o, launch_azimuth_deg=float(a),
                     injection_window=draw(st.sampled_from("AP"))) for d, a, o in keys]
    t = C.blank_table("tli_mcc", year=draw(st.integers(0, 99)), datasets=datasets)
    fill_values(rng, t, t.index[(t["type"] == "real") & (t["name"] != "launch_azimuth_deg")])
    return t


def assert_round_trip(t: pd.DataFrame) -> str:
    deck = C.encode_deck(t)
    r = C.decode_deck(deck)
    assert r.valid, r.issues.to_string()
    pd.testing.assert_frame_equal(r.table[SEMANTIC].reset_index(drop=True), t[SEMANTIC].reset_index(drop=True),
                                  check_dtype=False)
    assert C.encode_deck(r) == deck
    return deck


@settings(max_examples=25, **SETTINGS)
@given(st.sampled_from(["pfp_constants", "sa203_preset", "preset_tape"]).flatmap(numbered_tables))
def test_numbered_decks_round_trip(t):
    assert_round_trip(t)


@settings(max_examples=8, **SETTINGS)
@given(pfp_tables())
def test_pfp_decks_round_trip(t):
    assert_round_trip(t)


@settings(max_examples=25, **SETTINGS)
@given(tli_tables())
def test_tli_decks_round_trip(t):
    assert_round_trip(t)


# ---- texts in every notation ----------------------------------------------------------------


@st.composite
def fortran_text(draw, value: float) -> str:
    """``value`` written in one of the notations a 1960s deck might use, every digit kept."""
    d = Decimal(repr(float(value)))
    shift = draw(st.integers(-3, 3))
    mantissa = d.scaleb(-shift)
    m = format(mantissa, "f")
    if "." not in m:
        m += "." if draw(st.booleans()) else ".0"
    if m.startswith("0.") and draw(st.booleans()):
        m = m[1:]
    elif m.startswith("-0.") and draw(st.booleans()):
        m = "-" + m[2:]
    if shift == 0 and draw(st.booleans()):
        return m
    letter = draw(st.sampled_from(["E", "D", "e", ""]))
    width = draw(st.sampled_from([1, 2, 3]))
    sign = "+" if shift >= 0 else "-"
    exp = f"{sign}{abs(shift):0{width}d}" if letter == "" else draw(st.sampled_from(
        [f"{sign}{abs(shift):0{width}d}", f"{shift}"]))
    text = f"{m}{letter}{exp}"
    return text if len(text) <= 16 else format(d, "f")


@settings(max_examples=25, **SETTINGS)
@given(st.data(), st.sampled_from(["pfp_constants", "sa203_preset", "tli_mcc"]))
def test_any_notation_reencodes_byte_for_byte(data, kind):
    t = data.draw(tli_tables() if kind == "tli_mcc" else numbered_tables(kind))
    for i in t.index[t["type"] == "real"]:
        text = data.draw(fortran_text(float(t.at[i, "value"])))
        assert C.parse_fortran_number(text) == t.at[i, "value"], text
        t.at[i, "text"] = text.rjust(17)
    deck = C.encode_deck(t)
    r = C.decode_deck(deck)
    assert r.valid, r.issues.to_string()
    assert C.encode_deck(r) == deck
    pd.testing.assert_series_equal(r.table["value"], t["value"].astype(float), check_names=False)


@settings(max_examples=300, **SETTINGS)
@given(st.integers(-(10**9 - 1), 10**9 - 1), st.integers(-40, 40))
def test_format_number_is_exact(mantissa, exponent):
    x = float(Decimal(mantissa).scaleb(exponent))
    for style in ("msc", "fortran_e"):
        assert C.parse_fortran_number(C.format_number(x, style)) == x


# ---- one spoiled field -----------------------------------------------------------------------


@settings(max_examples=30, **SETTINGS)
@given(st.data())
def test_one_spoiled_field_is_caught_there_and_nowhere_else(data):
    t = data.draw(numbered_tables("sa203_preset"))
    deck = C.encode_deck(t)
    lines = deck.splitlines()
    real = t[t["type"] == "real"]
    row = real.iloc[data.draw(st.integers(0, len(real) - 1))]
    first, last = int(row.first_column), int(row.last_column)
    field_text = lines[row.card - 1][first - 1:last]
    pos = data.draw(st.integers(0, 16).filter(lambda k: field_text[k] != " "))
    bad = field_text[:pos] + data.draw(st.sampled_from("O/#$,*")) + field_text[pos + 1:]
    lines[row.card - 1] = lines[row.card - 1][:first - 1] + bad + lines[row.card - 1][last:]
    r = C.decode_deck("\n".join(lines) + "\n")
    assert [tuple(x) for x in r.issues[["card", "first_column", "last_column", "kind"]].itertuples(index=False)] \
        == [(row.card, first, last, "not_numeric")]
    others = (r.table.card != row.card) | (r.table.field != row.field)
    pd.testing.assert_series_equal(r.table.value[others], t.value[others].astype(float), check_names=False)
