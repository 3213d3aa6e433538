"""Tests of the modern codec's entropy-coder switches (context modes, adaptation rates).

Every one of the 32 coder settings the block's flags can name must decode exactly (lossless at
K = 0, within K otherwise) and survive the 26-bit packing; the encoder's choice among them must pay
on the channels it was added for (limit cycles, wrapped ramps: sparse or switching residuals).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lvdc.compression.modern import (
    LONG_BLOCK_SAMPLES,
    PREDICTORS,
    RATES,
    DpcmCompressed,
    _aperture_changes,
    _effective_apertures,
    _Trials,
    dpcm_encode,
    dpcm_reconstruct,
    pack_dpcm,
    unpack_dpcm,
)
from lvdc.errors import CompressionError

N_CODERS = 32
LEGACY_CODER = 3 << 3  # context mode 0 at the fixed rates (4, 7): the coder before the switches


@st.composite
def lattice_signals(draw):
    """Signals with few distinct residuals: resolver staircases, limit cycles, wrapped ramps, noise."""
    n = draw(st.integers(2, 400))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["cycle", "wrapped", "stairs", "noise", "big"]))
    i = np.arange(n)
    if kind == "cycle":
        x = 520 * np.isin(i % 5, (1,)).astype(np.int64)
    elif kind == "wrapped":
        x = -32000 + (293 * i + int(rng.integers(0, 520))) % 520 + rng.integers(-2, 3, n)
    elif kind == "stairs":
        x = 520 * np.cumsum(rng.integers(-1, 2, n))
    elif kind == "noise":
        x = rng.integers(-5000, 5000, n)
    else:
        x = rng.choice([-(2**25) + 1, 2**25 - 1, 0], n)
    return np.asarray(x, dtype=np.int64)


def _code(x, k, predictor, coder):
    """Encode with one predictor and one coder setting (the encoder's search bypassed)."""
    kk = np.full(x.size, k, dtype=np.int64)
    enc = _Trials(x.size)
    order, look = PREDICTORS[predictor]
    nb = enc.code(x, kk, order, look, coder)
    return DpcmCompressed(
        n_samples=x.size,
        first_lsb=int(x[0]),
        predictor=predictor,
        coder=coder,
        aperture_changes=_aperture_changes(kk),
        payload=enc.out[:nb].tobytes(),
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=lattice_signals(), k=st.sampled_from([0, 1, 4, 30]),
       predictor=st.integers(0, len(PREDICTORS) - 1))
def test_every_coder_setting_decodes_within_bound(x, k, predictor):
    for coder in range(N_CODERS):
        c = _code(x, k, predictor, coder)
        rec = dpcm_reconstruct(c)
        if k == 0:
            assert np.array_equal(rec, x.astype(np.float64)), coder
        else:
            assert np.all(np.abs(rec - x) <= k), coder


def test_every_coder_setting_packs_and_unpacks():
    i = np.arange(300)
    x = (-32000 + (293 * i) % 520).astype(np.int64)
    for coder in range(N_CODERS):
        c = _code(x, 4, 3, coder)
        h, c2, _ = unpack_dpcm(pack_dpcm(c, 0o3064))
        assert h.flags == coder and c2.coder == coder and c2.repeat_flags == bool(coder & 1)
        assert c2.payload == c.payload
        assert np.array_equal(dpcm_reconstruct(c2), dpcm_reconstruct(c))


def test_unpack_rejects_unknown_coder():
    c = dpcm_encode(np.arange(50) * 7, 2)
    words = pack_dpcm(c, 0o0044)
    words[0] |= 0b100000  # flags bit 5: no such coder
    with pytest.raises(CompressionError, match="coder"):
        unpack_dpcm(words)


def test_rates_are_valid():
    assert len(RATES) == 4
    for fast, slow, counting in RATES:
        assert 1 <= fast <= slow <= 8 and counting in (0, 1)


@pytest.mark.parametrize("kind", ["cycle", "wrapped"])
def test_history_contexts_pay_on_switching_channels(kind):
    """A limit cycle (+520, -520, 0, 0, 0: simulator THETX in boost) and a ramp wrapped modulo a
    resolver count (simulator APSP) cost far less than with the fixed-context, fixed-rate coder."""
    i = np.arange(6000)
    if kind == "cycle":
        x = np.where(i < 3000, 520 * (i % 5 == 1), 0).astype(np.int64)
    else:
        x = (-32000 + (2934 * i // 10) % 520).astype(np.int64)
    c = dpcm_encode(x, 4)
    assert np.all(np.abs(dpcm_reconstruct(c) - x) <= 4)
    assert ((c.coder >> 1) & 3) != 0  # a history context mode was chosen
    legacy = min(
        len(_code(x, 4, p, LEGACY_CODER | rep).payload) for p in range(len(PREDICTORS)) for rep in (0, 1)
    )
    assert len(c.payload) <= 0.8 * legacy


# ---- long blocks: the choice is made on probes (issue 17) ------------------------------------


def _long_signal(n: int, seed: int) -> np.ndarray:
    # the gimbal-like signal of bench/bench_compression.py: slow sinusoid, random walk, noise (LSB)
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    return np.round(30000 * np.sin(t / 15000.0) + np.cumsum(rng.normal(0, 0.3, n)) + rng.normal(0, 2, n)).astype(np.int64)


@pytest.mark.parametrize("k", [0, 4, np.r_[np.full(40_000, 3), np.full(40_000, 9)]])
def test_a_long_block_chosen_on_probes_decodes_within_bound(k):
    x = _long_signal(80_000, seed=17)
    assert x.size > LONG_BLOCK_SAMPLES
    c = dpcm_encode(x, k)
    kk = np.broadcast_to(np.asarray(k), x.shape)
    assert np.all(np.abs(dpcm_reconstruct(c) - x) <= kk)
    _, back, used = unpack_dpcm(pack_dpcm(c, 0o0044))
    assert used == c.n_words
    assert np.array_equal(dpcm_reconstruct(back), dpcm_reconstruct(c))


def test_the_probe_search_costs_under_one_percent_of_the_whole_block_search():
    # issue 17's bound on what the faster search may cost in bits (bench/bench_dpcm.py: more inputs)
    x = _long_signal(LONG_BLOCK_SAMPLES + 10_000, seed=1966)
    fast = dpcm_encode(x, 4)
    whole = dpcm_encode(x, 4, search="whole")
    assert len(fast.payload) <= 1.01 * len(whole.payload)


# ---- the search by estimate (issue 17) --------------------------------------------------------


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=lattice_signals(), k=st.sampled_from([0, 1, 4, 30]))
def test_the_default_search_decodes_within_bound(x, k):
    c = dpcm_encode(x, k)
    rec = dpcm_reconstruct(c)
    assert np.all(np.abs(rec - x) <= k)
    _, back, _ = unpack_dpcm(pack_dpcm(c, 0o0044))
    assert np.array_equal(dpcm_reconstruct(back), rec)


def _count_whole_codings(monkeypatch, x, k):
    seen = []
    code = _Trials.code

    def counting(self, xx, *args):
        if xx.shape[0] == x.shape[0]:
            seen.append(args)
        return code(self, xx, *args)

    monkeypatch.setattr(_Trials, "code", counting)
    return dpcm_encode(x, k), len(seen)


@pytest.mark.parametrize("n", [2_000, 20_300])
def test_a_short_block_is_coded_whole_a_few_times_at_the_whole_search_bits(monkeypatch, n):
    # the whole search coded a 20,300-sample block about 245 times (issue 17); the estimate ranks
    # the candidates and only the best few are coded, for at most 1 % more bits
    x = _long_signal(n, seed=5)
    fast, n_coded = _count_whole_codings(monkeypatch, x, 4)
    assert n_coded <= 12
    monkeypatch.undo()
    whole = dpcm_encode(x, 4, search="whole")
    assert len(fast.payload) <= 1.01 * len(whole.payload)
    assert np.all(np.abs(dpcm_reconstruct(fast) - x) <= 4)


def test_a_long_block_is_coded_whole_at_most_three_times(monkeypatch):
    x = _long_signal(LONG_BLOCK_SAMPLES + 10_000, seed=1966)
    _, n_coded = _count_whole_codings(monkeypatch, x, 4)
    assert 1 <= n_coded <= 3


def test_an_unknown_search_is_refused():
    with pytest.raises(CompressionError, match="search must be 'auto' or 'whole', found 'fast'"):
        dpcm_encode(np.arange(10), 1, search="fast")


# ---- every fixture block at the whole search's bytes (issue 17) -------------------------------


def _fixture_blocks(duration_s: float) -> dict[str, np.ndarray]:
    """The section III.M quantities of the compression tests' synthetic run, one block each, as
    bench/bench_dpcm.py codes them (the signed 26-bit words)."""
    from compression_fixtures import make_truth

    from lvdc.simulator.compression_buffer import III_M_QUANTITIES
    from lvdc.telemetry.dictionary import default_dictionary

    truth = make_truth(duration_s)
    d = default_dictionary()
    out = {}
    for name in III_M_QUANTITIES:
        if name in truth.columns and name in d:
            v = truth[name].to_numpy()
            raw = d[name].encode(v[np.isfinite(v)], saturate=True)[0].astype(np.int64)
            out[name] = raw - ((raw >> 25) << 26)
    return out


_FIXTURE_2000 = _fixture_blocks(2000.0)
_FIXTURE_8000 = _fixture_blocks(8000.0)
# the 8,000 s blocks the estimate-ranked search missed by more than 1 % before the shaped
# estimate: ZDS 488 -> 543 bytes, CHIZ 69 -> 88 (a long block), XDM 57 -> 56 (better), plus a
# dense one
_CASES = [(f"{q}@2000", x) for q, x in _FIXTURE_2000.items()] + [
    (f"{q}@8000", _FIXTURE_8000[q]) for q in ("ZDS", "CHIZ", "XDM", "GX")
]


@pytest.mark.parametrize("name,x", _CASES, ids=[c[0] for c in _CASES])
def test_every_fixture_block_is_within_one_percent_of_the_whole_search(name, x):
    # issue 17: the default search must cost at most 1 % more payload than search="whole" on
    # every block, not only in total (XDM@2000 was 21 bytes against 20, ZDS@8000 543 against 488)
    fast = dpcm_encode(x, 4)
    whole = dpcm_encode(x, 4, search="whole")
    assert len(fast.payload) <= 1.01 * len(whole.payload), (len(fast.payload), len(whole.payload))
    assert np.all(np.abs(dpcm_reconstruct(fast) - x) <= 4)


# ---- random blocks of other families at the whole search's bytes too (issue 17) --------------

# (seed, index) of scan_blocks (bench_dpcm.py --scan) that the search of branch dpcm3 coded more
# than 1 % over the whole search: wrapped ramps (the reduced apertures tried only with the given
# aperture's best predictors: 849 bytes against 359), navigation words, gimbal-like and phases
# blocks of 20,300-30,000 samples (ranked on probes whose closed loop ran across the stretches'
# ends), seed 5's 2,000-sample wrapped ramp (the screen's first projection); seed 23's wrapped ramp
# whose aperture modes 2/3 reorder (75), navigation word the screen dropped at 1.0x (177), and
# seed 17's wrapped ramp where mode 3 won with mode 2 losing whole (96), seed 23's wrapped ramp
# whose best pair was 3rd at its aperture on the probe (166).
_SCAN_CASES = [(17, 5), (17, 33), (5, 5), (17, 12), (17, 19), (17, 30), (17, 49), (17, 50), (17, 93),
               (23, 75), (23, 177), (17, 96), (23, 166)]


def _scan_block(seed: int, index: int):
    from compression_fixtures import scan_blocks

    for i, kind, _, k, x in scan_blocks(seed, index + 1):
        if i == index:
            return kind, k, x
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed,index", _SCAN_CASES, ids=[f"{s}-{i}" for s, i in _SCAN_CASES])
def test_random_blocks_of_other_families_are_within_one_percent_of_the_whole_search(seed, index):
    kind, k, x = _scan_block(seed, index)
    fast = dpcm_encode(x, k)
    whole = dpcm_encode(x, k, search="whole")
    assert len(fast.payload) <= 1.01 * len(whole.payload), (kind, x.size, k, len(fast.payload), len(whole.payload))
    assert np.all(np.abs(dpcm_reconstruct(fast) - x) <= k)


# ---- trials stop once they cannot win; the workspaces are reused (issue 17) -------------------


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=lattice_signals(), k=st.sampled_from([0, 4]), predictor=st.integers(0, len(PREDICTORS) - 1),
       coder=st.integers(0, N_CODERS - 1), cut=st.floats(0.0, 1.5))
def test_a_trial_with_a_limit_is_exact_below_it_and_stops_at_it(x, k, predictor, coder, cut):
    kk = np.full(x.size, k, dtype=np.int64)
    order, look = PREDICTORS[predictor]
    enc = _Trials(x.size)
    full = enc.code(x, kk, order, look, coder)
    payload = enc.out[:full].tobytes()
    limit = int(cut * full)
    got = enc.code(x, kk, order, look, coder, limit)
    if full < limit:
        assert got == full and enc.out[:got].tobytes() == payload
    else:
        assert got >= limit


def test_reused_workspaces_give_the_same_bytes_in_any_order_and_thread():
    from concurrent.futures import ThreadPoolExecutor

    blocks = [_FIXTURE_2000[q] for q in ("THETX", "ERRP", "XDS", "CHIY", "APSY")]
    alone = [dpcm_encode(x, 4).payload for x in blocks]
    again = [dpcm_encode(x, 4).payload for x in reversed(blocks)][::-1]
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = list(pool.map(lambda x: dpcm_encode(x, 4).payload, blocks * 2))
    assert again == alone
    assert threaded == alone * 2


# ---- the estimates (issue 17) -------------------------------------------------------------------


def _entropy_bits(counts: np.ndarray) -> float:
    counts = counts[counts > 0]
    return float(np.sum(counts * np.log2(counts.sum() / counts))) if counts.size else 0.0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 600), spread=st.sampled_from([1, 3, 40]))
def test_the_estimates_follow_their_definition_on_a_lossless_hold(seed, n, spread):
    # order 0 at K = 0: q is exactly the first difference, so both estimates can be counted
    # independently here (modern._estimate_into's docstring defines them)
    from lvdc.compression.modern import _estimate_all, new_estimate_workspace, x_log2_x

    x = np.cumsum(np.random.default_rng(seed).integers(-spread, spread + 1, n)).astype(np.int64)
    q = np.diff(x)
    ws = new_estimate_workspace()
    out = np.empty((1, 3))
    _estimate_all(x, np.zeros((1, n), dtype=np.int64), np.zeros(1, dtype=np.int64),
                  np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), ws, out, 0, 0, 0, np.zeros((0, 2)),
                  x_log2_x(n + 1), 0, 0.0)
    assert not ws.any()  # left zeroed for the next call
    assert out[0, 2] == 0  # nothing dropped without bounds
    learn = 0.5 * np.log2(n)
    sign = np.sign(q)
    prev = np.concatenate([[0], sign[:-1]])  # context: the sign of the previous q
    first = 0.0
    for c in (-1, 0, 1):
        vals, counts = np.unique(q[prev == c], return_counts=True)
        first += _entropy_bits(counts) + learn * vals.size
    hist = np.zeros(q.size, dtype=np.int64)  # signs of the last four q, base 3
    for i in range(1, q.size):
        hist[i] = (hist[i - 1] * 3 + {0: 0, 1: 1, -1: 2}[int(sign[i - 1])]) % 81
    shaped = 0.0
    for h in range(81):
        for bits in ((q[hist == h] != 0), (q[(hist == h) & (q != 0)] < 0)):
            c1 = int(bits.sum())
            c0 = bits.size - c1
            if c0 and c1:
                shaped += _entropy_bits(np.array([c0, c1])) + 0.5 * np.log2(c0 + c1)
    mag = np.abs(q)
    a1 = np.minimum(np.concatenate([[0], mag[:-1]]), 2)
    for c in range(3):
        vals, counts = np.unique(mag[(a1 == c) & (mag > 0)], return_counts=True)
        eg = 2.0 * np.floor(np.log2(np.maximum(vals, 1))) + 1.0
        shaped += _entropy_bits(counts) + float(np.sum(np.minimum(learn, eg)))
    assert out[0, 0] == pytest.approx(first, rel=1e-9, abs=1e-9)
    assert out[0, 1] == pytest.approx(shaped, rel=1e-9, abs=1e-9)


# ---- issue 17 (branch dpcm3): exact shortcuts of the search ------------------------------------


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=lattice_signals(), k=st.sampled_from([0, 1, 4, 30]), coder=st.integers(0, N_CODERS - 1))
def test_the_one_tick_ramp_codes_as_the_one_tick_slope(x, k, coder):
    # the search estimates and codes (3, 1) once, as (1, 1) (modern._RAMP_1): the same bytes for
    # every coder, so it can never win where (1, 1) is a candidate
    kk = np.full(x.size, k, dtype=np.int64)
    enc = _Trials(x.size)
    nb = enc.code(x, kk, 1, 1, coder)
    slope = enc.out[:nb].copy()
    nb_ramp = enc.code(x, kk, 3, 1, coder)
    assert nb_ramp == nb and np.array_equal(enc.out[:nb_ramp], slope)


@settings(max_examples=60, deadline=None)
@given(x=st.lists(st.integers(-(2**20), 2**20), max_size=300), scale=st.sampled_from([1, 7, 520, 100_003]))
def test_common_steps_are_the_most_common_steps(x, scale):
    from lvdc.compression.modern import _common_steps

    a = np.asarray(x, dtype=np.int64) // 1000 * scale  # repeated steps, small and large (both counting paths)
    d = np.abs(np.diff(a))
    d = d[d > 0]
    vals, counts = np.unique(d, return_counts=True)
    expected = vals[np.argsort(-counts, kind="stable")[:3]]  # the most common first, ties the smaller
    assert np.array_equal(_common_steps(a, 3), expected)


def _fixture_and_random_probe_signals():
    rng = np.random.default_rng(17)
    t = np.arange(3000)
    return [
        _FIXTURE_2000["XDS"], _FIXTURE_2000["CHIY"][:6000], _FIXTURE_2000["THETX"][:6000], _FIXTURE_8000["ZDS"],
        np.round(0.4 * t**2 / 2 + rng.normal(0, 1, t.size)).astype(np.int64),
        np.cumsum(rng.choice([-520, 0, 0, 520], 4000)).astype(np.int64),
    ]


@pytest.mark.parametrize("reads", [(1, 1, 0), (3, 4, 0), (4, 4, 2), (8, 4, 0)])
@pytest.mark.parametrize("index", range(6))
def test_dropped_candidates_are_never_among_those_the_search_reads(reads, index):
    # issue 17: a candidate is dropped part-way once lower bounds of its estimates pass the best
    # few's; the rest must be exactly the full estimates, and every dropped one outside the best
    # m_first distinct first estimates (and its variant's best m_variant) and the best m_shaped
    # distinct shaped ones, so that the search chooses the same
    x = _fixture_and_random_probe_signals()[index]
    variants = _effective_apertures(x, np.full(x.size, 4, dtype=np.int64))
    kk = np.stack(variants)
    cands = [(ai, pi) for ai in range(len(variants)) for pi in range(len(PREDICTORS))]
    enc = _Trials(x.size)
    full = {(a, p): (f, s) for f, s, a, p in enc.estimates(x, kk, cands)}
    kept = {(a, p): (f, s) for f, s, a, p in enc.estimates(x, kk, cands, reads)}
    assert not enc._ws.est.any()  # the counts are left zeroed, dropped or not
    assert all(full[c] == v for c, v in kept.items())
    m_first, m_shaped, m_variant = reads
    firsts = sorted({f for f, _ in full.values()})
    shapeds = sorted({s for _, s in full.values()})
    for c in set(full) - set(kept):
        f, s = full[c]
        assert f > firsts[m_first - 1] and s > shapeds[m_shaped - 1]
        if m_variant:
            own = sorted({full[o][0] for o in full if o[0] == c[0]})
            assert f > own[m_variant - 1]
    if index < 4:
        assert len(kept) < len(full)  # and it drops some: a far loser's bounds pass early


def test_dropping_with_a_prior_counts_the_earlier_candidates():
    # the reduced apertures' call passes the given aperture's estimates as a prior: the bounds
    # then come from the union, and a candidate outside its best few is dropped from the start
    x = _FIXTURE_2000["XDS"]
    k = np.full((1, x.size), 4, dtype=np.int64)
    enc = _Trials(x.size)
    given = enc.estimates(x, k, [(0, pi) for pi in range(len(PREDICTORS))])
    best = sorted(given)[:4]
    worst = max(given)  # (first, shaped, 0, predictor) of the worst predictor
    again = enc.estimates(x, k, [(0, worst[3])], (1, 1, 0), best)
    assert again == []
    assert enc.estimates(x, k, [(0, best[0][3])], (1, 1, 0), best[1:]) == [best[0]]
