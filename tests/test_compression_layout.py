"""The compressed-data word layout: bits are counted from the real words, and words round-trip.

``count_words`` must equal ``len(pack_block(...))`` (the analysis counts bits from it), every word
fits the 26-bit LVDC data field, and unpacking the words gives back the exact tuples, so a
reconstruction from a buffer dump equals the reconstruction from the encoder's tuples.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc.compression import CODECS, encode, reconstruct
from lvdc.compression.layout import (
    DATA_FIELD_BITS,
    CODED,
    CODED_MIN_COUNTS,
    CHECK_WORDS,
    N_HEADER_WORDS,
    PREDICTORS,
    SYLLABLE_BITS,
    BlockHeader,
    TupleCoding,
    best_coding,
    count_words,
    pack_block,
    tuple_words,
    unpack_block,
    unpack_stream,
)
from lvdc.compression.modern import dpcm_encode, dpcm_reconstruct, pack_dpcm, unpack_dpcm
from lvdc.errors import CompressionError

WORD_MAX_LSB = 2**25 - 1


@st.composite
def word_signals(draw):
    n = draw(st.integers(1, 400))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["walk", "words", "sparse"]))
    if kind == "walk":
        x = np.cumsum(rng.integers(-draw(st.integers(0, 20000)), draw(st.integers(0, 20000)) + 1, n))
    elif kind == "words":
        x = rng.integers(-WORD_MAX_LSB - 1, WORD_MAX_LSB + 1, n)
    else:
        x = np.repeat(rng.integers(-50, 50, n // 100 + 1), 100)[:n]
    return np.clip(x, -WORD_MAX_LSB - 1, WORD_MAX_LSB).astype(np.int64)


@st.composite
def codings(draw):
    unit = draw(st.sampled_from([DATA_FIELD_BITS, SYLLABLE_BITS, CODED]))
    width = st.integers(0, 31) if unit == CODED else st.integers(1, unit - 1)
    return TupleCoding(unit_bits=unit, predictor=draw(st.sampled_from(PREDICTORS)), value_bits=draw(width))


@pytest.mark.parametrize("codec", CODECS)
@settings(max_examples=80, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30), coding=st.none() | codings())
def test_pack_unpack_round_trip(codec, x, k, coding):
    c = encode(x, k, codec, t_first_s=812.5, period_s=0.1)
    words = pack_block(c, 0o0044, coding)
    assert len(words) == count_words(c.index, c.value_lsb, coding)
    tw = tuple_words(c.index, c.value_lsb, coding).sum() + N_HEADER_WORDS + CHECK_WORDS
    if coding is not None and coding.unit_bits != CODED:
        assert np.ceil(tw) == len(words)
    assert tw <= len(words)
    assert int(words.max()) < 2**DATA_FIELD_BITS
    h, c2, used = unpack_block(words)
    assert used == len(words)
    assert h.id_code == 0o0044 and h.codec == codec and h.n_samples == x.size
    if coding is not None:
        assert TupleCoding.from_header(h.value_bits, h.flags) == coding
    assert np.array_equal(c2.index, c.index) and np.array_equal(c2.value_lsb, c.value_lsb)
    assert np.array_equal(reconstruct(c2), reconstruct(c))


def _all_codings():
    for pred in PREDICTORS:
        for unit in (DATA_FIELD_BITS, SYLLABLE_BITS):
            for w in range(1, unit):
                yield TupleCoding(unit_bits=unit, predictor=pred, value_bits=w)
        for t in CODED_MIN_COUNTS:
            yield TupleCoding(unit_bits=CODED, predictor=pred, value_bits=t)


@pytest.mark.parametrize(
    "x",
    [
        np.cumsum(np.full(1000, 300)) % 70000,  # a sawtooth: hold, wide field
        np.cumsum(np.cumsum(np.full(800, 3))),  # a parabola: the quadratic predictor
        np.repeat(np.arange(40) * 7, 25),  # a staircase: long gaps, small steps
    ],
)
def test_best_coding_is_the_cheapest(x):
    c = encode(x, 4, "fop")
    best = count_words(c.index, c.value_lsb)
    assert best == count_words(c.index, c.value_lsb, best_coding(c.index, c.value_lsb))
    assert best == min(count_words(c.index, c.value_lsb, cd) for cd in _all_codings())


def test_syllables_halve_a_ramp_with_jitter_and_the_code_table_goes_further():
    # A velocity-like ramp (2,000 LSB per tick) with +-100 LSB accelerometer jitter: nearly every
    # sample is sent at K = 4. One word per tuple in the version-1 layout; the line through the
    # last two tuples leaves ~+-200 LSB, so a syllable per tuple holds it (9 value bits, 4 dt); a
    # Huffman table of the 201 tick-to-tick changes (hold) needs ~7.7 bits a tuple.
    rng = np.random.default_rng(7)
    x = np.cumsum(2000 + rng.integers(-100, 101, 3000))
    c = encode(x, 4, "foi")
    assert c.n_sent > 2500
    v1 = count_words(c.index, c.value_lsb, TupleCoding(DATA_FIELD_BITS, "hold", 13))
    syl = min(count_words(c.index, c.value_lsb, TupleCoding(SYLLABLE_BITS, p, w))
              for p in PREDICTORS for w in range(1, SYLLABLE_BITS))
    assert syl <= 0.52 * v1
    best = best_coding(c.index, c.value_lsb)
    assert best.unit_bits == CODED and best.predictor == "hold"
    assert count_words(c.index, c.value_lsb) < 0.75 * syl
    assert best_coding(c.index, c.value_lsb, coded=False).unit_bits == SYLLABLE_BITS


def test_version_1_blocks_still_read():
    # flags = 0: word units, hold - the layout recordings of format version 1 carry; built by hand.
    idx, val = [0, 3, 4], [100, 90, 2**24]
    h = BlockHeader(id_code=0o0044, codec="zop", value_bits=10, t_first_s=0.0, period_s=1.0,
                    n_samples=5, n_data_words=4, reference_lsb=100).pack()
    half = 1 << 9
    data = [(0 << 16) | 1, ((-10 & 0x3FF) << 16) | 3, (half << 16) | 1, 2**24]
    _, c, used = unpack_block(np.concatenate([h, np.array(data, dtype=np.uint32)]))
    assert used == N_HEADER_WORDS + 4
    assert c.index.tolist() == idx and c.value_lsb.tolist() == val


def test_long_gaps_use_skip_units():
    # a constant over 5,000 ticks with value_bits=20 leaves a 6-bit time field (max 63 ticks)
    x = np.zeros(5000, dtype=np.int64)
    x[-1] = 5
    c = encode(x, 0, "zop")
    words = pack_block(c, 0o1024, TupleCoding(DATA_FIELD_BITS, "hold", 20))
    assert len(words) == N_HEADER_WORDS + 1 + (4999 - 1) // 63 + 1 + CHECK_WORDS
    _, c2, _ = unpack_block(words)
    assert c2.index.tolist() == [0, 4999]
    # the same in syllables (value_bits 7 -> 6-bit time field): half the words, rounded up
    words = pack_block(c, 0o1024, TupleCoding(SYLLABLE_BITS, "hold", 7))
    assert len(words) == N_HEADER_WORDS + (1 + (4999 - 1) // 63 + 1 + 1) // 2 + CHECK_WORDS
    _, c2, _ = unpack_block(words)
    assert c2.index.tolist() == [0, 4999] and c2.value_lsb.tolist() == [0, 5]


def test_stream_of_blocks_and_header_times():
    a = encode([1, 2, 3, 50], 1, "zop", t_first_s=600.0, period_s=0.04)
    b = encode([7, 7, 7], 0, "zoi", t_first_s=620.0, period_s=0.1)
    stream = np.concatenate([pack_block(a, 0o0021), pack_block(b, 0o0025)])
    (ha, ca), (hb, cb) = unpack_stream(stream)
    assert (ha.id_code, hb.id_code) == (0o0021, 0o0025)
    # B15 first time (2**-10 s) and 2**-20 s period: within half an LSB of each
    assert abs(ha.t_first_s - 600.0) <= 2**-11 and abs(ha.period_s - 0.04) <= 2**-21
    assert ca.value_lsb.tolist() == a.value_lsb.tolist() and cb.value_lsb.tolist() == [7]


def test_truncated_block_and_bad_fields_raise():
    c = encode(np.arange(100) * 1000, 0, "zop")
    words = pack_block(c, 0o0044)
    with pytest.raises(CompressionError, match="declares"):
        unpack_block(words[:-1])
    with pytest.raises(CompressionError, match="header needs"):
        BlockHeader.unpack(words[:3])
    with pytest.raises(CompressionError, match="id_code"):
        pack_block(c, 0o10000)
    with pytest.raises(CompressionError, match="26-bit"):
        pack_block(encode([2**25], 0, "zop"), 0o0044)


@settings(max_examples=40, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30))
def test_dpcm_block_round_trip(x, k):
    c = dpcm_encode(x, k, t_first_s=700.0, period_s=1.0)
    words = pack_dpcm(c, 0o0044)
    assert len(words) == c.n_words and int(words.max()) < 2**DATA_FIELD_BITS
    h, c2, used = unpack_dpcm(words)
    assert used == len(words) and h.codec == "dpcm"
    assert np.array_equal(dpcm_reconstruct(c2), dpcm_reconstruct(c))


@pytest.mark.parametrize("codec", CODECS)
@settings(max_examples=60, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30), coding=st.none() | codings(), data=st.data())
def test_damaged_blocks_raise_or_decode_inside_the_block(codec, x, k, coding, data):
    # A flipped bit anywhere (header or data) or a cut: either a CompressionError naming the
    # block, or tuples a receiver can use (every tick inside the block, a full-length reconstruction).
    words = pack_block(encode(x, k, codec), 0o0044, coding).astype(np.int64)
    how = data.draw(st.sampled_from(["flip", "flip2", "cut"]))
    if how == "cut":
        words = words[: data.draw(st.integers(0, len(words) - 1))]
    else:
        for _ in range(1 if how == "flip" else 2):
            pos = data.draw(st.integers(0, len(words) - 1))
            words[pos] ^= 1 << data.draw(st.integers(0, DATA_FIELD_BITS - 1))
    try:
        h, c2, used = unpack_block(words)
    except CompressionError as exc:
        assert str(exc)
        return
    assert used <= len(words)
    assert c2.index.size == 0 or (c2.index[0] >= 0 and c2.index[-1] < h.n_samples)
    r = reconstruct(c2)
    assert r.shape == (h.n_samples,) and np.all(np.isfinite(r))


def test_bad_flags_and_cut_escapes_raise():
    c = encode(np.random.default_rng(3).integers(-(2**24), 2**24, 100), 0, "zop")
    # unchecked (the layout before the check word), so the cut reaches the escape check itself
    words = pack_block(c, 0o0044, TupleCoding(SYLLABLE_BITS, "linear", 4), checked=False)  # every tuple escapes
    h = BlockHeader.unpack(words)
    bad = BlockHeader(id_code=h.id_code, codec=h.codec, value_bits=h.value_bits, t_first_s=h.t_first_s,
                      period_s=h.period_s, n_samples=h.n_samples, n_data_words=h.n_data_words,
                      reference_lsb=h.reference_lsb, flags=0b010000).pack()
    with pytest.raises(CompressionError, match="does not define"):
        unpack_block(np.concatenate([bad, words[N_HEADER_WORDS:]]))
    # the last tuple is an escape: its two value syllables cut off (the header says fewer words)
    cut = BlockHeader(id_code=h.id_code, codec=h.codec, value_bits=h.value_bits, t_first_s=h.t_first_s,
                      period_s=h.period_s, n_samples=h.n_samples, n_data_words=h.n_data_words - 1,
                      reference_lsb=h.reference_lsb, flags=h.flags).pack()
    with pytest.raises(CompressionError, match="escape at data unit"):
        unpack_block(np.concatenate([cut, words[N_HEADER_WORDS:-1]]))


@pytest.mark.parametrize("codec", CODECS)
@settings(max_examples=40, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30), coding=st.none() | codings())
def test_no_layout_goes_below_the_ideal_tuple_code(codec, x, k, coding):
    # baselines.ideal_tuple_bits is a lower bound for every coding of the same tuples: each tuple
    # is one fixed codeword of its (gap, residual) pair, so the data bits are >= M * H0(pairs).
    from lvdc.studies.baselines import ideal_tuple_bits

    c = encode(x, k, codec)
    data_bits = DATA_FIELD_BITS * (count_words(c.index, c.value_lsb, coding) - N_HEADER_WORDS - CHECK_WORDS)
    assert ideal_tuple_bits(c.index, c.value_lsb, c.n_samples) <= data_bits + 1e-6


@settings(max_examples=100, deadline=None)
@given(counts=st.lists(st.integers(1, 10**6), min_size=1, max_size=300))
def test_huffman_lengths_are_optimal_and_complete(counts):
    # The two-queue merge against the textbook heap construction: same total cost, complete code.
    import heapq

    from lvdc.compression.layout import _huffman

    c = np.array(counts, dtype=np.int64)
    lengths = _huffman(c)
    if c.size == 1:
        assert lengths.tolist() == [0]
        return
    assert np.sum(2.0 ** -lengths) == pytest.approx(1.0, abs=1e-12)
    heap = list(map(int, counts))
    heapq.heapify(heap)
    cost = 0
    while len(heap) > 1:
        a, b = heapq.heappop(heap), heapq.heappop(heap)
        cost += a + b
        heapq.heappush(heap, a + b)
    if lengths.max() < 24:  # not flattened
        assert int((lengths * c).sum()) == cost


def test_coded_block_reads_back_and_damage_in_its_table_is_caught():
    # An angle-like staircase: 520-LSB steps every few ticks; the coded table holds the few pairs.
    rng = np.random.default_rng(11)
    x = 520 * np.cumsum(rng.integers(-1, 2, 4000) * (rng.random(4000) < 0.3))
    c = encode(x, 4, "zop")
    words = pack_block(c, 0o0104, TupleCoding(CODED, "hold", 2), checked=False)  # the stream's own checks
    h, c2, _ = unpack_block(words)
    assert TupleCoding.from_header(h.value_bits, h.flags) == TupleCoding(CODED, "hold", 2)
    assert np.array_equal(c2.value_lsb, c.value_lsb) and np.array_equal(c2.index, c.index)
    assert len(words) < 0.3 * count_words(c.index, c.value_lsb, TupleCoding(SYLLABLE_BITS, "hold", 10))
    bad = words.copy()
    bad[N_HEADER_WORDS + 2] ^= 1 << 20  # inside the code table
    with pytest.raises(CompressionError, match="coded block"):
        unpack_block(bad)


def test_a_coded_table_key_of_a_long_gap_round_trips():
    """Hypothesis found it: two ZOI tuples 103 ticks apart give a table key whose Elias gamma code
    is 67 bits, more than one bit field holds; the stream came out corrupt ("code lengths do not
    form a complete prefix code"). The code is now written as its zeros, then its bits."""
    x = np.array([35] * 103 + [13] * 67)
    c = encode(x, 0, "zoi", t_first_s=812.5, period_s=0.1)
    words = pack_block(c, 0o0044, TupleCoding(unit_bits=CODED, predictor="hold", value_bits=1))
    _, c2, _ = unpack_block(words)
    assert np.array_equal(c2.index, c.index) and np.array_equal(c2.value_lsb, c.value_lsb)


def _first_cheapest(idx, val):
    """best_coding's rule by brute force: every coding counted by count_words, the first of the
    cheapest in its tie-break order (fixed units by predictor, unit, width; then the coded stream
    by predictor and threshold)."""
    fixed = [TupleCoding(unit_bits=u, predictor=p, value_bits=w)
             for p in PREDICTORS for u in (DATA_FIELD_BITS, SYLLABLE_BITS) for w in range(1, u)]
    coded = [TupleCoding(unit_bits=CODED, predictor=p, value_bits=t) for p in PREDICTORS for t in CODED_MIN_COUNTS]
    best, best_words = None, None
    for cd in fixed + coded:
        try:
            n = count_words(idx, val, cd)
        except CompressionError:  # a table too large for its size field
            continue
        if best_words is None or n < best_words:
            best, best_words = cd, n
    return best


@settings(max_examples=60, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30), codec=st.sampled_from(CODECS))
def test_best_coding_is_the_first_cheapest_of_every_coding(x, k, codec):
    # the search is vectorized and compiled (issue 17): it must choose what counting every
    # coding with count_words chooses, ties included
    c = encode(x, k, codec)
    assert best_coding(c.index, c.value_lsb) == _first_cheapest(c.index, c.value_lsb)


@settings(max_examples=80, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30))
def test_compiled_threshold_search_counts_the_coded_plans_bits(x, k):
    from lvdc.compression import _coding_search
    from lvdc.compression.layout import _COUNT_BITS, _STREAM_HEADER_BITS, _coded_plan, _pair_counts, _residuals, _tuples

    c = encode(x, k, "zop")
    idx, val, gaps = _tuples(c.index, c.value_lsb)
    for pred in PREDICTORS:
        resid = _residuals(idx, val, pred)
        zz, uniq, inv, cnt = _pair_counts(gaps, resid)
        bits = _coding_search.coded_bits_by_threshold(gaps, zz, uniq, inv.astype(np.int64), cnt.astype(np.int64),
                                                      np.array(CODED_MIN_COUNTS), _STREAM_HEADER_BITS,
                                                      1 << _COUNT_BITS)
        seen = -1
        for t, b in zip(CODED_MIN_COUNTS, bits):
            n_tab = int(np.count_nonzero(cnt >= t)) if t > 0 else 0
            plan = _coded_plan(gaps, resid, t)
            if n_tab == seen:  # the same table as the threshold before: not counted again
                assert b == -1
            else:
                assert b == (plan.n_bits if plan is not None else -1)
            seen = n_tab
