"""26-bit data word and 40-bit telemetry word codecs (lvdc-telemetry.md, "Words", "The telemetry word")."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc.errors import WordError
from lvdc.telemetry import words as W
from lvdc.telemetry.dictionary import default_dictionary

D = default_dictionary()
ENTRIES = list(D)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_decode_encode_within_half_lsb_over_the_whole_range_of_every_entry(data):
    for m in ENTRIES:
        lo, hi = m.representable()
        vals = data.draw(st.lists(st.floats(min_value=lo, max_value=hi), min_size=1, max_size=8), label=m.name)
        v = np.array(vals)
        if m.encoding != "scaled":
            v = np.rint(v)
        bits, sat = m.encode(v)
        assert not sat.any()
        assert bits.dtype == np.uint32 and int(bits.max()) < 2**26
        back = m.decode(bits)
        assert np.all(np.abs(back - v) <= m.lsb / 2), m.name


@pytest.mark.parametrize("m", ENTRIES, ids=lambda m: m.name)
def test_each_entry_round_trips_its_extreme_raw_words(m):
    lo, hi = m.representable()
    bits, _ = m.encode([lo, hi, 0.0])
    assert np.array_equal(m.decode(bits), [lo, hi, 0.0])


def test_scaling_examples_from_the_reference():
    # lvdc-telemetry.md: position B23 -> 0.25 m per LSB; velocity B14 -> 1/2048 m/s; time B15 -> 2^-10 s
    raw, _ = W.encode_values([0.25, 1 / 2048, 2**-10], 23)
    assert raw[0] == 1
    assert W.lsb(14) == 1 / 2048 and W.lsb(15) == 2**-10
    assert W.decode_raw([W.RAW_MAX], 0)[0] == 1 - 2**-25  # angles B0: full scale is one pirad


def test_out_of_range_is_an_error_or_an_explicit_saturation_never_a_wrap():
    with pytest.raises(WordError, match=r"do not fit binary scale B0.*index 1"):
        W.encode_values([0.5, 1.0], 0)
    raw, sat = W.encode_values([0.5, 1.0, -1.5, -1.0], 0, saturate=True)
    assert list(sat) == [False, True, True, False]
    assert raw[1] == W.RAW_MAX and raw[2] == W.RAW_MIN and raw[3] == W.RAW_MIN
    with pytest.raises(WordError, match="non-finite"):
        W.encode_values([np.nan], 0, saturate=True)
    with pytest.raises(WordError):
        D["XS"].encode([9.0e6])


def test_rounding_is_to_nearest():
    raw, _ = W.encode_values([0.49 * 0.25, 0.51 * 0.25, -0.51 * 0.25], 23)
    assert list(raw) == [0, 1, -1]


def test_twos_complement_and_the_virtual_agc_ones_complement_reading():
    bits = W.bits_from_raw(np.array([-1, -2, 5, W.RAW_MIN]))
    assert list(bits) == [0o377777777, 0o377777776, 5, 0o200000000]
    assert list(W.raw_from_bits(bits)) == [-1, -2, 5, W.RAW_MIN]
    # Virtual AGC negates by bitwise inversion: one LSB off for negative words, exact for positive
    assert list(W.raw_from_bits_ones_complement(bits)) == [0, -1, 5, -(2**25 - 1)]


@settings(max_examples=200, deadline=None)
@given(ids=st.lists(st.integers(0, 0o7777), min_size=1, max_size=50), data=st.data())
def test_telemetry_word_round_trip(ids, data):
    bits = np.array(data.draw(st.lists(st.integers(0, 2**26 - 1), min_size=len(ids), max_size=len(ids))),
                    dtype=np.uint32)
    valid = np.array(data.draw(st.lists(st.booleans(), min_size=len(ids), max_size=len(ids))))
    w = W.pack_telemetry_words(np.array(ids), bits, valid)
    f = W.unpack_telemetry_words(w)
    assert np.array_equal(f["id_code"], ids)
    assert np.array_equal(f["data_bits"], bits)
    assert np.array_equal(f["valid"], valid)
    assert f["parity_ok"].all()
    assert np.array_equal(f["mode"], np.array(ids) >> 9)
    assert int(w.max()) < 2**40


def test_every_single_bit_flip_of_a_40_bit_word_is_caught_by_parity():
    rng = np.random.default_rng(203)
    w = W.pack_telemetry_words(rng.integers(0, 4096, 5000), rng.integers(0, 2**26, 5000).astype(np.uint32),
                               rng.integers(0, 2, 5000).astype(bool))
    assert W.parity_ok(w).all()
    for bit in range(40):
        flipped = w ^ np.uint64(1 << bit)
        assert not W.parity_ok(flipped).any(), bit
    # and a word wider than 40 bits is never accepted
    assert not W.parity_ok(w | np.uint64(1 << 41)).any()


def test_telemetry_word_layout_bit_positions():
    # mode 0, channel 044 (XS), data 1, valid: bits 39..37 mode, 36..28 tag, 27..2 data, 1 valid, 0 parity
    w = int(W.pack_telemetry_words(np.array([0o0044]), np.array([1], dtype=np.uint32), True)[0])
    assert (w >> 28) == 0o0044 and (w >> 2) & (2**26 - 1) == 1 and (w >> 1) & 1 == 1
    assert bin(w).count("1") % 2 == 1


def test_fill_word_is_a_parity_correct_reserved_word():
    f = W.unpack_telemetry_words(np.array([W.FILL_WORD], dtype=np.uint64))
    assert f["id_code"][0] == W.FILL_ID and not f["valid"][0] and f["parity_ok"][0]
    assert W.FILL_WORD == 0xFFFAAAAAA8  # docs/FORMAT.md section 3


def test_pack_rejects_malformed_fields():
    with pytest.raises(WordError):
        W.pack_telemetry_words(np.array([0o10000]), np.array([0], dtype=np.uint32))
    with pytest.raises(WordError):
        W.pack_telemetry_words(np.array([1]), np.array([2**26], dtype=np.uint32))
