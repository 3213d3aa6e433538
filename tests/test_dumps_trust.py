"""Compression dumps under damage (issue 12, findings 1-3): bounded cost, block checks, resynchronisation.

A damaged block loses itself alone and is reported; it never changes another block; a repeated
block is kept once; a header's counts are checked against the words present before anything is
allocated. The mutation campaign at the end proves it over thousands of seeded mutants.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from lvdc.compression import encode
from lvdc.compression.layout import (
    CHECK_WORDS,
    CODED,
    DATA_FIELD_BITS,
    MAX_SAMPLES_PER_WORD,
    N_HEADER_WORDS,
    SYLLABLE_BITS,
    BlockHeader,
    TupleCoding,
    pack_block,
    unpack_block,
)
from lvdc.decoders.dumps import reassemble_dumps
from lvdc.errors import CompressionError
from lvdc.telemetry.dictionary import default_dictionary

D = default_dictionary()
WORD_PERIOD_S = 0.5  # one dump word every other 1-s slot, roughly what the downlink gives a dump
# the dump starts after the last sample of _blocks() (a block is dumped after its samples were taken)
T_DUMP_S = 10_000.0


def _signal(rng, n, kind):
    if kind == "walk":
        return np.cumsum(rng.integers(-40, 41, n))
    if kind == "steps":
        return 520 * np.cumsum(rng.integers(-1, 2, n) * (rng.random(n) < 0.3))
    t = np.arange(n)
    return np.round(3e-3 * t**2 + rng.normal(0, 2, n)).astype(np.int64)


def _blocks(seed=0, checked=True):
    """Ten blocks of different quantities, codecs and codings, as the downlink packs them."""
    rng = np.random.default_rng(seed)
    names = ["XS", "YS", "ZS", "THETX", "THETY", "ERRP", "APSY", "XDS", "CHIZ", "GX"]
    codings = [None, TupleCoding(DATA_FIELD_BITS, "hold", 13), TupleCoding(SYLLABLE_BITS, "linear", 7),
               TupleCoding(CODED, "hold", 2), None, TupleCoding(SYLLABLE_BITS, "quadratic", 9), None,
               TupleCoding(CODED, "linear", 0), None, TupleCoding(DATA_FIELD_BITS, "linear", 10)]
    codecs = ["zop", "zoi", "fop", "foi"]
    out = []
    for k, (name, coding) in enumerate(zip(names, codings)):
        x = _signal(rng, int(rng.integers(80, 400)), ("walk", "steps", "ramp")[k % 3])
        c = encode(x, int(rng.integers(0, 9)), codecs[k % 4], t_first_s=100.0 + 1000.0 * k, period_s=1.0)
        out.append(pack_block(c, D[name].id_code, coding, checked=checked))
    return out


def _stream(blocks):
    words = np.concatenate(blocks).astype(np.uint32)
    names = np.concatenate([np.where(np.arange(len(b)) < N_HEADER_WORDS, "CMPH", "CMPD") for b in blocks])
    origin = np.concatenate([np.full(len(b), k) for k, b in enumerate(blocks)])
    return names, words, origin


def _run(names, words, station="BDA"):
    t = T_DUMP_S + np.arange(words.size) * WORD_PERIOD_S
    return reassemble_dumps(t, np.asarray(names, dtype=object), np.asarray(words, dtype=np.uint32),
                            np.full(words.size, station, dtype=object), D)


def _by_block(r):
    """Emitted blocks as {(id_code, t_first_s): (ticks, raw, value)}; asserts no block twice."""
    out = {}
    for b in r.blocks:
        sel = r.block == b["block"]
        key = (int(r.id_code[sel][0]), b["t_first_s"]) if sel.any() else (b["id_octal"], b["t_first_s"])
        assert key not in out, f"block {key} emitted twice"
        out[key] = (r.t_grr_s[sel], r.raw[sel], r.value[sel])
    return out


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


# ---- finding 1: a header's counts are checked before anything is allocated --------------------


def _crafted_header(n_samples, n_data_words, flags=0, codec="zop"):
    return BlockHeader(id_code=D["XS"].id_code, codec=codec, value_bits=13, t_first_s=10.0, period_s=1.0,
                       n_samples=n_samples, n_data_words=n_data_words, reference_lsb=0, flags=flags).pack()


def test_a_header_claiming_2_25_samples_in_3_data_words_is_rejected_in_bounded_memory():
    # the 276 KB recording that grew to 10.6 GB: one header word claimed 67 M samples
    words = np.concatenate([_crafted_header(2**25, 3), np.array([1, 2, 3], np.uint32)])
    names = ["CMPH"] * N_HEADER_WORDS + ["CMPD"] * 3
    _run(names, words)  # compile and import outside the measurement
    tracemalloc.start()
    try:
        r = _run(names, words)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 << 20
    assert r.t_grr_s.size == 0 and not r.blocks
    assert [i["kind"] for i in r.issues] == ["dump_damaged"]
    assert "claims 33554432 samples in 9 words" in r.issues[0]["detail"]
    with pytest.raises(CompressionError, match=f"at most {MAX_SAMPLES_PER_WORD} samples per word"):
        unpack_block(words)


def test_counts_inside_a_coded_stream_are_checked_against_the_bits_present():
    # a coded block's stream header saying 65,535 table entries, in 3 data words
    stream = np.zeros(3, dtype=np.int64)
    from lvdc.compression import _bitcode

    stream = _bitcode.write_fields(np.array([5, 0, 0, 65535, 31]), np.array([26, 5, 5, 16, 5]), stream)
    hdr = _crafted_header(10, 3, flags=0b001000)
    with pytest.raises(CompressionError, match="65535 table entries"):
        unpack_block(np.concatenate([hdr, stream.astype(np.uint32)]))


# ---- finding 2: the block check, resynchronisation, repeated blocks ------------------------


def test_a_changed_data_word_that_still_decodes_is_caught_by_the_check():
    c = encode(np.arange(50) * 7, 0, "zop", t_first_s=5.0, period_s=1.0)
    coding = TupleCoding(DATA_FIELD_BITS, "hold", 13)
    old = pack_block(c, D["XS"].id_code, coding, checked=False)
    bad = old.copy()
    bad[N_HEADER_WORDS + 3] ^= 1 << 20  # one residual changes: still a valid unit
    _, c2, _ = unpack_block(bad)  # without the check it silently decodes to other values
    assert not np.array_equal(c2.value_lsb, c.value_lsb)
    new = pack_block(c, D["XS"].id_code, coding)
    assert len(new) == len(old) + CHECK_WORDS and BlockHeader.unpack(new).checked
    bad = new.copy()
    bad[N_HEADER_WORDS + 3] ^= 1 << 20
    with pytest.raises(CompressionError, match="check word"):
        unpack_block(bad)
    names = ["CMPH"] * N_HEADER_WORDS + ["CMPD"] * (len(new) - N_HEADER_WORDS)
    r = _run(names, bad)
    assert not r.blocks and [i["kind"] for i in r.issues] == ["dump_damaged"]


def test_blocks_written_before_the_check_still_read_flagged_unverified():
    names, words, _ = _stream(_blocks(checked=False))
    r = _run(names, words)
    assert len(r.blocks) == 10 and not r.issues
    assert all(b["verified"] is False for b in r.blocks)
    names, words, _ = _stream(_blocks())
    r2 = _run(names, words)
    assert all(b["verified"] for b in r2.blocks)
    assert {k: v for k, v in _by_block(r).items()}.keys() == _by_block(r2).keys()
    assert all(_same(a, _by_block(r2)[k]) for k, a in _by_block(r).items())


def test_an_unchecked_header_in_a_dump_of_checked_blocks_is_damage():
    blocks = _blocks()
    crafted = [_crafted_header(0, 0)]  # a valid-looking empty block of the older layout
    names, words, _ = _stream(blocks[:3] + crafted + blocks[3:])
    r = _run(names, words)
    assert len(r.blocks) == 10
    assert [i["kind"] for i in r.issues] == ["dump_unverified"]


def test_a_lost_or_extra_word_never_breaks_the_next_block():
    blocks = _blocks()
    names, words, origin = _stream(blocks)
    clean = _by_block(_run(names, words))
    starts = np.flatnonzero(np.diff(origin, prepend=-1))
    # lose block 4's second data word; add a stray header word right before block 6
    keep = np.ones(words.size, bool)
    keep[starts[4] + N_HEADER_WORDS + 1] = False
    n2 = np.insert(names[keep].astype(object), starts[6] - 1, "CMPH")
    w2 = np.insert(words[keep], starts[6] - 1, np.uint32(12345))
    r = _run(n2, w2)
    got = _by_block(r)
    assert len(got) == 9 and all(_same(v, clean[k]) for k, v in got.items())
    # block 4 short of a word; the stray word and block 6's header read as one header that fails,
    # then block 6 is read from the next word
    assert [i["kind"] for i in r.issues] == ["dump_incomplete", "dump_header"]
    assert "13 of 14 data words" in r.issues[0]["detail"]


def test_a_repeated_block_is_kept_once():
    blocks = _blocks()
    names, words, _ = _stream(blocks + [blocks[2], blocks[7]])
    r = _run(names, words)
    assert len(r.blocks) == 10 and not r.issues
    assert [b["copies"] for b in r.blocks] == [1, 1, 2, 1, 1, 1, 1, 2, 1, 1]


# ---- finding 3: receipt time beside sample time ---------------------------------------------


def test_every_sample_carries_the_receipt_time_of_its_blocks_last_word():
    blocks = _blocks()
    names, words, origin = _stream(blocks)
    r = _run(names, words)
    t = T_DUMP_S + np.arange(words.size) * WORD_PERIOD_S
    last = {k: t[np.flatnonzero(origin == k)[-1]] for k in range(len(blocks))}
    assert r.receipt_t_grr_s.dtype == np.float64 and r.receipt_t_grr_s.shape == r.t_grr_s.shape
    for b in r.blocks:
        sel = r.block == b["block"]
        assert np.all(r.receipt_t_grr_s[sel] == last[b["block"]]) and b["receipt_t_grr_s"] == last[b["block"]]
    # the tick (sample) time is the LVDC's, not the receipt: 1,000 s apart here by construction
    assert np.all(r.receipt_t_grr_s != r.t_grr_s)


# ---- the campaign -------------------------------------------------------------------------------


def _mutate(rng, names, words, origin, blocks):
    """1-3 mutations; returns the mutant and the original blocks it touched."""
    names, words, origin = list(names), [int(x) for x in words], [int(x) for x in origin]
    touched: set[int] = set()
    n_blocks = len(blocks)

    def inside(i):  # an insertion before position i lands inside the block on both sides
        if 0 < i < len(origin) and origin[i - 1] == origin[i] and 0 <= origin[i] < n_blocks:
            touched.add(origin[i])

    def boundary():
        return int(rng.choice([i for i in range(len(origin) + 1)
                               if i in (0, len(origin)) or origin[i - 1] != origin[i]]))

    for _ in range(int(rng.integers(1, 4))):
        op = rng.choice(["flip", "delete", "insert", "name", "dup_word", "dup_block", "craft"])
        i = int(rng.integers(0, len(words)))
        if op == "flip":
            for b in rng.choice(DATA_FIELD_BITS, int(rng.integers(1, 4)), replace=False):
                words[i] ^= 1 << int(b)
            touched.add(origin[i])
        elif op == "delete":
            touched.add(origin[i])
            del names[i], words[i], origin[i]
        elif op == "name":
            names[i] = "CMPD" if names[i] == "CMPH" else "CMPH"
            touched.add(origin[i])
        elif op == "insert":
            inside(i)
            names.insert(i, "CMPH" if rng.random() < 0.5 else "CMPD")
            words.insert(i, int(rng.integers(0, 1 << DATA_FIELD_BITS)))
            origin.insert(i, -1)
        elif op == "dup_word":
            inside(i + 1)
            names.insert(i + 1, names[i])
            words.insert(i + 1, words[i])
            origin.insert(i + 1, origin[i] + 1000 if origin[i] >= 0 else -1)
        elif op == "dup_block":
            k = int(rng.integers(0, n_blocks))
            j = boundary() if rng.random() < 0.8 else i
            inside(j)
            b = blocks[k]
            names[j:j] = ["CMPH"] * N_HEADER_WORDS + ["CMPD"] * (len(b) - N_HEADER_WORDS)
            words[j:j] = [int(x) for x in b]
            origin[j:j] = [1000 + k] * len(b)
        else:  # crafted header words: huge counts, the older layout, or a checked flag with no check
            n_s, n_d, flags = [(2**25, 3, 0), (2**26 - 1, 2**26 - 1, 0b100000), (40, 2, 0), (7, 0, 0b100000),
                               (2**20, 1, 0b001000)][int(rng.integers(0, 5))]
            j = i if rng.random() < 0.5 else boundary()
            inside(j)
            h = _crafted_header(n_s, n_d, flags)
            names[j:j] = ["CMPH"] * N_HEADER_WORDS
            words[j:j] = [int(x) for x in h]
            origin[j:j] = [-1] * N_HEADER_WORDS
    return np.array(names, dtype=object), np.array(words, dtype=np.uint32), np.array(origin), touched


def run_campaign(n_mutants: int, seed: int = 12) -> dict:
    """Seeded mutants of a ten-block dump through reassemble_dumps; asserts the trust rules, returns counts."""
    rng = np.random.default_rng(seed)
    blocks = _blocks()
    names, words, origin = _stream(blocks)
    clean = _by_block(_run(names, words))
    keys = list(clean)  # block k of the stream is keys[k]
    assert len(keys) == len(blocks)
    stats = {"mutants": n_mutants, "blocks_untouched_identical": 0, "blocks_touched_identical": 0,
             "blocks_touched_absent_reported": 0, "repeated_blocks_kept_once": 0, "issue_rows": 0,
             "blocks_changed": 0, "blocks_lost_silently": 0}
    for _ in range(n_mutants):
        n2, w2, o2, touched = _mutate(rng, names, words, origin, blocks)
        r = _run(n2, w2)
        got = _by_block(r)
        t = T_DUMP_S + np.arange(w2.size) * WORD_PERIOD_S
        stats["issue_rows"] += len(r.issues)
        for key, arrays in got.items():  # nothing emitted that is not an original block, unchanged
            if key not in clean or not _same(arrays, clean[key]):
                stats["blocks_changed"] += 1
        for k, key in enumerate(keys):
            present = key in got and _same(got[key], clean[key])
            if k not in touched:
                if not present:
                    stats["blocks_lost_silently"] += 1
                stats["blocks_untouched_identical"] += present
            elif present:
                stats["blocks_touched_identical"] += 1
            else:
                span = t[o2 == k]
                reported = span.size == 0 or any(i["t_grr_s"] <= span[-1] and i["t_last_s"] >= span[0]
                                                 for i in r.issues)
                if reported:
                    stats["blocks_touched_absent_reported"] += 1
                else:
                    stats["blocks_lost_silently"] += 1
        stats["repeated_blocks_kept_once"] += sum(b["copies"] > 1 for b in r.blocks)  # _by_block: once each
    return stats


def test_mutation_campaign_over_3000_dumps():
    s = run_campaign(3000)
    assert s["blocks_changed"] == 0  # a damaged block never changes another, nor passes as one
    assert s["blocks_lost_silently"] == 0  # an untouched block always reads; a lost one is reported
    assert s["blocks_untouched_identical"] > 20000 and s["blocks_touched_absent_reported"] > 1000
    assert s["repeated_blocks_kept_once"] > 300
