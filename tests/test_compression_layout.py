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
    N_HEADER_WORDS,
    BlockHeader,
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


@pytest.mark.parametrize("codec", CODECS)
@settings(max_examples=80, deadline=None)
@given(x=word_signals(), k=st.integers(0, 30), value_bits=st.none() | st.integers(1, 25))
def test_pack_unpack_round_trip(codec, x, k, value_bits):
    c = encode(x, k, codec, t_first_s=812.5, period_s=0.1)
    words = pack_block(c, 0o0044, value_bits)
    assert len(words) == count_words(c.index, c.value_lsb, value_bits)
    assert tuple_words(c.index, c.value_lsb, value_bits).sum() + N_HEADER_WORDS == len(words)
    assert int(words.max()) < 2**DATA_FIELD_BITS
    h, c2, used = unpack_block(words)
    assert used == len(words)
    assert h.id_code == 0o0044 and h.codec == codec and h.n_samples == x.size
    assert np.array_equal(c2.index, c.index) and np.array_equal(c2.value_lsb, c.value_lsb)
    assert np.array_equal(reconstruct(c2), reconstruct(c))


def test_best_value_bits_is_the_cheapest():
    c = encode(np.cumsum(np.full(1000, 300)) % 70000, 4, "zop")
    best = count_words(c.index, c.value_lsb)
    assert best == min(count_words(c.index, c.value_lsb, w) for w in range(1, 26))


def test_long_gaps_use_skip_words():
    # a constant over 2**20 ticks with value_bits=20 leaves a 6-bit time field (max 63 ticks)
    x = np.zeros(5000, dtype=np.int64)
    x[-1] = 5
    c = encode(x, 0, "zop")
    words = pack_block(c, 0o1024, value_bits=20)
    assert len(words) == N_HEADER_WORDS + 1 + (4999 - 1) // 63 + 1
    _, c2, _ = unpack_block(words)
    assert c2.index.tolist() == [0, 4999]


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
