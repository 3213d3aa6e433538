"""Property tests for ZOP, ZOI, FOP and FOI (fan) and the modern DPCM codec.

What they prove (compression anchors section 1.2 and DESIGN.md invariant 2): on any integer signal -
constants, steps, ramps, noise, single samples, 26-bit and codec-limit extremes - every sample
reconstructed from the transmitted tuples alone lies within its aperture, also when the aperture
changes from sample to sample; a zero aperture is lossless; encoding is deterministic.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lvdc.compression import CODECS, decode, dpcm_encode, dpcm_reconstruct, encode, reconstruct
from lvdc.compression.codecs import MAX_ABS_SAMPLE_LSB, MAX_APERTURE_LSB
from lvdc.errors import CompressionError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
WORD_MAX_LSB = 2**25 - 1  # largest positive 26-bit two's-complement word


@st.composite
def signals(draw, max_abs: int = WORD_MAX_LSB):
    """Integer signals of the shapes telemetry has: constant, steps, ramp, noise, mixtures."""
    n = draw(st.integers(1, 300))
    kind = draw(st.sampled_from(["constant", "steps", "ramp", "noise", "walk", "extreme", "mixed"]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if kind == "constant":
        x = np.full(n, draw(st.integers(-max_abs, max_abs)))
    elif kind == "steps":
        levels = rng.integers(-max_abs, max_abs, size=max(1, n // 10) + 1)
        x = np.repeat(levels, 10)[:n]
    elif kind == "ramp":
        slope = draw(st.integers(-1000, 1000))
        x = np.clip(draw(st.integers(-1000, 1000)) + slope * np.arange(n), -max_abs, max_abs)
    elif kind == "noise":
        x = rng.integers(-draw(st.integers(0, 50)), draw(st.integers(0, 50)) + 1, size=n)
    elif kind == "walk":
        x = np.clip(np.cumsum(rng.integers(-20, 21, size=n)), -max_abs, max_abs)
    elif kind == "extreme":
        x = rng.choice(np.array([-max_abs, max_abs, 0, -1, 1]), size=n)
    else:
        x = np.round(300 * np.sin(np.arange(n) / 7.0) + rng.normal(0, 3, n) + 2 * np.arange(n))
        x = x + np.repeat(rng.integers(-500, 500, size=n // 40 + 1), 40)[:n]
    return np.asarray(x, dtype=np.int64)


@st.composite
def apertures(draw, n: int):
    """A scalar aperture or a per-sample (time-varying) one, like a buffer controller's."""
    if draw(st.booleans()):
        return draw(st.integers(0, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # piecewise-constant steps of the aperture plus occasional single-sample changes
    k = np.repeat(rng.integers(0, 40, size=n // 17 + 1), 17)[:n]
    flip = rng.random(n) < 0.05
    k[flip] = rng.integers(0, 40, size=int(flip.sum()))
    return k


def _k_array(k, n):
    return np.broadcast_to(np.asarray(k, dtype=np.int64), (n,))


def _fan_exact_within(c, x, k) -> bool:
    """Check the fan bound in exact rational arithmetic (no float rounding)."""
    idx, val = c.index.tolist(), c.value_lsb.tolist()
    if len(idx) == 1:
        return all(abs(int(v) - val[0]) <= int(kk) for v, kk in zip(x, k))
    seg = 0
    for i, (xi, ki) in enumerate(zip(x.tolist(), k.tolist())):
        while seg < len(idx) - 2 and i > idx[seg + 1]:
            seg += 1
        i0, i1, v0, v1 = idx[seg], idx[seg + 1], val[seg], val[seg + 1]
        xhat = Fraction(v0) + Fraction((v1 - v0) * (i - i0), i1 - i0)
        if abs(xhat - xi) > ki:
            return False
    return True


@pytest.mark.parametrize("codec", CODECS)
@SETTINGS
@given(data=st.data())
def test_every_sample_within_aperture(codec, data):
    x = data.draw(signals())
    k = data.draw(apertures(x.size))
    c = encode(x, k, codec)
    xhat = reconstruct(c)
    kk = _k_array(k, x.size)
    assert xhat.shape == x.shape
    if codec == "foi":
        assert _fan_exact_within(c, x, kk)
    else:
        assert np.all(np.abs(xhat - x) <= kk)
    assert 1 <= c.n_sent <= x.size
    assert np.all(np.diff(c.index) > 0)


@pytest.mark.parametrize("codec", CODECS)
@SETTINGS
@given(x=signals())
def test_zero_aperture_is_lossless(codec, x):
    assert np.array_equal(reconstruct(encode(x, 0, codec)), x.astype(np.float64))


@pytest.mark.parametrize("codec", CODECS)
@settings(max_examples=50, deadline=None)
@given(x=signals(), k=st.integers(0, 40))
def test_encoding_is_deterministic(codec, x, k):
    a, b = encode(x, k, codec), encode(x.copy(), k, codec)
    assert np.array_equal(a.index, b.index) and np.array_equal(a.value_lsb, b.value_lsb)


@pytest.mark.parametrize("codec", CODECS)
def test_codec_limit_extremes(codec):
    """Values at the codec's own range limit and the largest aperture do not overflow."""
    x = np.array([MAX_ABS_SAMPLE_LSB, -MAX_ABS_SAMPLE_LSB] * 50 + [0] * 10, dtype=np.int64)
    for k in (0, 1, MAX_APERTURE_LSB):
        xhat = reconstruct(encode(x, k, codec))
        assert np.all(np.abs(xhat - x) <= k)


@pytest.mark.parametrize("codec", CODECS)
def test_single_sample_and_empty(codec):
    c = encode([123], 5, codec)
    assert c.n_sent == 1 and reconstruct(c).tolist() == [123.0]
    assert reconstruct(encode([], 5, codec)).size == 0


def test_zop_sends_only_outside_floating_aperture():
    # anchors 1.2: redundant when |x_i - r| <= K; the aperture re-centres on every sent sample
    c = encode([0, 4, 5, 9, 9, 0], 4, "zop")
    assert c.index.tolist() == [0, 2, 5] and c.value_lsb.tolist() == [0, 5, 0]


def test_zoi_sends_midrange_of_each_run():
    c = encode([0, 8, 8, 20, 21], 4, "zoi")
    # run [0, 8, 8]: max - min = 8 <= 2K -> midrange 4; run [20, 21] -> floor(41/2) = 20
    assert c.index.tolist() == [2, 4] and c.value_lsb.tolist() == [4, 20]


def test_fop_continues_ramp_closed_loop():
    c = encode(np.arange(0, 100, 3), 0, "fop")
    assert c.index.tolist() == [0, 1]  # a perfect ramp needs only its first two samples


def test_fan_joins_segments_through_samples():
    x = np.concatenate([np.arange(0, 50, 2), 48 - np.arange(0, 50, 2)])
    c = encode(x, 0, "foi")
    assert c.index.tolist() == [0, 24, 25, 49]


@pytest.mark.parametrize("codec", CODECS)
def test_decode_at_times(codec):
    x = np.array([0, 10, 20, 30, 30, 30, 60])
    c = encode(x, 0, codec, t_first_s=100.0, period_s=0.1)
    t = 100.0 + 0.1 * np.arange(7)
    assert np.allclose(decode(c, t), x)
    assert np.isnan(decode(c, [99.0, 101.0])).all()
    mid = decode(c, [100.05])[0]
    assert mid == pytest.approx(0.0 if codec in ("zop", "zoi") else 5.0, abs=1e-9)


def test_emit_index_reflects_interpolator_delay():
    x = [0, 0, 0, 9, 9, 9, 30]
    for codec, expected in (("zop", [0, 3, 6]), ("zoi", [3, 6, 6]), ("foi", [0, 3, 4, 6, 6])):
        c = encode(x, 1, codec)
        assert c.emit_index.tolist() == expected, codec
        assert np.all(c.emit_index >= c.index)


@pytest.mark.parametrize(
    ("x", "k", "codec", "message"),
    [
        ([1.5], 1, "zop", "integers"),
        ([np.nan], 1, "zop", "finite"),
        ([[1, 2]], 1, "zop", "1-D"),
        ([1, 2], -1, "zop", "aperture"),
        ([1, 2], [1, 2, 3], "zop", "one value per sample"),
        ([1, 2], 1, "zip", "unknown codec"),
        ([2**31], 1, "foi", "<="),
    ],
)
def test_bad_parameters_raise_compression_error(x, k, codec, message):
    with pytest.raises(CompressionError, match=message):
        encode(x, k, codec)


# ---- modern codec -------------------------------------------------------------------------


@SETTINGS
@given(data=st.data())
def test_dpcm_within_bound_and_deterministic(data):
    x = data.draw(signals())
    k = data.draw(apertures(x.size))
    c = dpcm_encode(x, k)
    assert np.all(np.abs(dpcm_reconstruct(c) - x) <= _k_array(k, x.size))
    assert dpcm_encode(x, k).payload == c.payload


@settings(max_examples=60, deadline=None)
@given(x=signals())
def test_dpcm_zero_aperture_is_lossless(x):
    assert np.array_equal(dpcm_reconstruct(dpcm_encode(x, 0)), x.astype(np.float64))


def test_dpcm_extremes():
    x = np.array([MAX_ABS_SAMPLE_LSB, -MAX_ABS_SAMPLE_LSB] * 30, dtype=np.int64)
    for k in (0, 3, MAX_APERTURE_LSB):
        assert np.all(np.abs(dpcm_reconstruct(dpcm_encode(x, k)) - x) <= k)


def test_dpcm_rejects_bad_predictor():
    with pytest.raises(CompressionError, match="predictors"):
        dpcm_encode([1, 2, 3], 1, predictors=(99,))
