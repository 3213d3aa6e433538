"""Compressed-data word layout: how a block of transmitted tuples is laid out in 26-bit LVDC words.

Bits are counted from this layout (``count_words`` equals ``len(pack_block(...))``), never from an
idealized formula. The layout is declared once, as data (:data:`HEADER_WORDS`, :data:`DATA_WORD`),
and the same declaration packs and unpacks (STYLE.md, "one definition serves both ways").

Why this shape. The AS-206RAM compression utilities reduce a word's precision to a 12-13 bit field
and merge it with other bits into a "compressed data word" (``sa203-flight-facts.md`` section 6,
UGCOMP/UACOMP/CMDATA); the buffer layout itself is not public, so this one is ours. Each word's
26-bit data field (``lvdc-telemetry.md``: the 40-bit telemetry word carries 26 data bits plus
3 mode, 9 tag, validity and parity bits) holds either a header field or a *delta word*: the change in
value since the previous tuple (``value_bits`` wide, signed) and the time-tag delta in ticks
(``26 - value_bits`` wide, unsigned) - a run-length time code (anchors section 1.3). ``value_bits``
is chosen per block to minimize the word count and declared in the header, so slow channels get
long time fields and fast ones wide value fields.

Block = 6 header words, then data words::

    H1  id_code:12 | codec:3 | value_bits:5 | flags:6     identification code (4 octal digits);
                                                          flags 0 for the classic codecs
    H2  t_first:26                 mission time of tick 0, B15 seconds (LSB 2**-10 s, like TASEC)
    H3  period:26                  tick period, LSB 2**-20 s (max 64 s)
    H4  n_samples:26               original samples (ticks) covered by the block
    H5  n_data_words:26            data words that follow (so a reader can skip the block)
    H6  reference:26 (signed)      value the first delta is taken from (the first tuple's value)

    D   dv:value_bits (signed) | dt:26-value_bits          delta word: tuple at prev+dt, value prev+dv
        dv = -2**(value_bits-1)    value escape: the next word is the full 26-bit value (signed)
        dt = 0                     time skip: advance 2**(26-value_bits)-1 ticks, no tuple (dv = 0)

The previous tuple starts at tick -1 with the reference value, so the first tuple is an ordinary
delta word. Each word costs 40 bits on the link; ``bits_per_sample`` below counts the 26-bit data
field, so the bit compression ratio is against one 26-bit raw word per original sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvdc.compression.codecs import CODECS, CompressedSeries
from lvdc.errors import CompressionError

__all__ = [
    "DATA_FIELD_BITS",
    "LINK_WORD_BITS",
    "HEADER_WORDS",
    "N_HEADER_WORDS",
    "CODEC_CODES",
    "T_FIRST_LSB_S",
    "PERIOD_LSB_S",
    "Field",
    "BlockHeader",
    "best_value_bits",
    "count_words",
    "tuple_words",
    "pack_block",
    "unpack_block",
    "unpack_stream",
]

#: Data bits of one LVDC telemetry word (lvdc-telemetry.md, "The telemetry word").
DATA_FIELD_BITS = 26
#: Bits of one telemetry word on the link: 3 mode + 9 tag + 26 data + validity + parity.
LINK_WORD_BITS = 40
#: Time LSB of the header's first-sample time: B15 seconds, the scale of TASEC (AS-206RAM list).
T_FIRST_LSB_S = 2.0**-10
#: Time LSB of the header's tick period.
PERIOD_LSB_S = 2.0**-20
#: 3-bit codec code in H1. ``dpcm`` is the modern codec (payload layout in ``modern.py``).
CODEC_CODES: dict[str, int] = {name: code for code, name in enumerate((*CODECS, "dpcm"))}


@dataclass(frozen=True, slots=True)
class Field:
    """One bit field of a 26-bit data word, most significant field first."""

    name: str
    bits: int
    signed: bool = False


#: The header words, each a tuple of fields filling 26 bits.
HEADER_WORDS: tuple[tuple[Field, ...], ...] = (
    (Field("id_code", 12), Field("codec", 3), Field("value_bits", 5), Field("flags", 6)),
    (Field("t_first", 26),),
    (Field("period", 26),),
    (Field("n_samples", 26),),
    (Field("n_data_words", 26),),
    (Field("reference", 26, signed=True),),
)
N_HEADER_WORDS = len(HEADER_WORDS)
assert all(sum(f.bits for f in w) == DATA_FIELD_BITS for w in HEADER_WORDS)

_MASK26 = (1 << DATA_FIELD_BITS) - 1
_VMIN = -(1 << (DATA_FIELD_BITS - 1))
_VMAX = (1 << (DATA_FIELD_BITS - 1)) - 1


def _pack_fields(fields: tuple[Field, ...], values: dict[str, int]) -> int:
    word = 0
    for f in fields:
        v = int(values.get(f.name, 0))
        lo, hi = (-(1 << (f.bits - 1)), (1 << (f.bits - 1)) - 1) if f.signed else (0, (1 << f.bits) - 1)
        if not lo <= v <= hi:
            raise CompressionError(f"header field {f.name}={v} does not fit {f.bits} bits [{lo}, {hi}]")
        word = (word << f.bits) | (v & ((1 << f.bits) - 1))
    return word


def _unpack_fields(fields: tuple[Field, ...], word: int) -> dict[str, int]:
    out = {}
    shift = DATA_FIELD_BITS
    for f in fields:
        shift -= f.bits
        v = (word >> shift) & ((1 << f.bits) - 1)
        if f.signed and v >= 1 << (f.bits - 1):
            v -= 1 << f.bits
        out[f.name] = v
    return out


@dataclass(frozen=True, slots=True, kw_only=True)
class BlockHeader:
    """The six header words of a compressed block (see the module docstring)."""

    id_code: int
    codec: str
    value_bits: int
    t_first_s: float
    period_s: float
    n_samples: int
    n_data_words: int
    reference_lsb: int
    flags: int = 0

    def pack(self) -> np.ndarray:
        """The header as ``N_HEADER_WORDS`` uint32 words (26 data bits each)."""
        values = {
            "id_code": self.id_code,
            "codec": CODEC_CODES[self.codec],
            "value_bits": self.value_bits,
            "t_first": int(round(self.t_first_s / T_FIRST_LSB_S)),
            "period": int(round(self.period_s / PERIOD_LSB_S)),
            "n_samples": self.n_samples,
            "n_data_words": self.n_data_words,
            "reference": self.reference_lsb,
            "flags": self.flags,
        }
        return np.array([_pack_fields(w, values) for w in HEADER_WORDS], dtype=np.uint32)

    @classmethod
    def unpack(cls, words) -> "BlockHeader":
        """Read a header from its first ``N_HEADER_WORDS`` words."""
        if len(words) < N_HEADER_WORDS:
            raise CompressionError(f"a block header needs {N_HEADER_WORDS} words, found {len(words)}")
        v: dict[str, int] = {}
        for fields, word in zip(HEADER_WORDS, words[:N_HEADER_WORDS]):
            v.update(_unpack_fields(fields, int(word)))
        names = {code: name for name, code in CODEC_CODES.items()}
        if v["codec"] not in names:
            raise CompressionError(f"unknown codec code {v['codec']} in block header")
        return cls(
            id_code=v["id_code"],
            codec=names[v["codec"]],
            value_bits=v["value_bits"],
            t_first_s=v["t_first"] * T_FIRST_LSB_S,
            period_s=v["period"] * PERIOD_LSB_S,
            n_samples=v["n_samples"],
            n_data_words=v["n_data_words"],
            reference_lsb=v["reference"],
            flags=v["flags"],
        )


def _deltas(index: np.ndarray, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    idx = np.asarray(index, dtype=np.int64)
    val = np.asarray(value, dtype=np.int64)
    if idx.size == 0:
        return idx, val
    gaps = np.diff(idx, prepend=-1)
    dv = np.diff(val, prepend=val[0])
    return gaps, dv


def _words_for(gaps: np.ndarray, dv: np.ndarray, value_bits: int) -> int:
    max_dt = (1 << (DATA_FIELD_BITS - value_bits)) - 1
    half = 1 << (value_bits - 1)
    skips = int(np.sum((gaps - 1) // max_dt))
    escapes = int(np.count_nonzero((dv <= -half) | (dv >= half)))
    return int(gaps.shape[0]) + skips + escapes


def best_value_bits(index, value) -> int:
    """The ``value_bits`` (1..25) that gives the fewest data words for these tuples (ties: narrowest)."""
    gaps, dv = _deltas(index, value)
    if gaps.size == 0:
        return 1
    costs = [_words_for(gaps, dv, w) for w in range(1, DATA_FIELD_BITS)]
    return 1 + int(np.argmin(costs))


def tuple_words(index, value, value_bits: int | None = None) -> np.ndarray:
    """Data words each tuple occupies (skip words before it, its delta word, an escape's extension).

    With ``CompressedSeries.emit_index`` this gives when words enter a buffer; the block's
    ``N_HEADER_WORDS`` come on top. ``tuple_words(...).sum() + N_HEADER_WORDS == count_words(...)``.
    """
    gaps, dv = _deltas(index, value)
    if gaps.size == 0:
        return np.zeros(0, dtype=np.int64)
    w = best_value_bits(index, value) if value_bits is None else value_bits
    max_dt = (1 << (DATA_FIELD_BITS - w)) - 1
    half = 1 << (w - 1)
    return ((gaps - 1) // max_dt + 1 + ((dv <= -half) | (dv >= half))).astype(np.int64)


def count_words(index, value, value_bits: int | None = None) -> int:
    """Words (header included) that :func:`pack_block` emits for these tuples.

    Parameters
    ----------
    index, value : array_like of int
        Tick index and value (LSB) of each transmitted tuple.
    value_bits : int, optional
        Width of the delta-word value field; the cheapest one when omitted.
    """
    gaps, dv = _deltas(index, value)
    if gaps.size == 0:
        return N_HEADER_WORDS
    w = best_value_bits(index, value) if value_bits is None else value_bits
    return N_HEADER_WORDS + _words_for(gaps, dv, w)


def pack_block(compressed: CompressedSeries, id_code: int, value_bits: int | None = None) -> np.ndarray:
    """Lay out one compressed block as 26-bit data words (uint32 array, header first).

    Parameters
    ----------
    compressed : CompressedSeries
        The tuples from :func:`lvdc.compression.codecs.encode`.
    id_code : int
        12-bit identification code of the quantity (mode and channel, e.g. ``0o0044`` for XS).
    value_bits : int, optional
        Width of the value field of a delta word (1..25); the cheapest when omitted.

    Raises
    ------
    CompressionError
        If a value does not fit a 26-bit word or a header field overflows.
    """
    c = compressed
    idx = np.asarray(c.index, dtype=np.int64)
    val = np.asarray(c.value_lsb, dtype=np.int64)
    if val.size and (val.min() < _VMIN or val.max() > _VMAX):
        raise CompressionError(f"tuple values must fit a signed 26-bit word [{_VMIN}, {_VMAX}]")
    w = best_value_bits(idx, val) if value_bits is None else int(value_bits)
    if not 1 <= w <= DATA_FIELD_BITS - 1:
        raise CompressionError(f"value_bits must be in [1, {DATA_FIELD_BITS - 1}], found {w}")
    gaps, dv = _deltas(idx, val)
    tb = DATA_FIELD_BITS - w
    max_dt = (1 << tb) - 1
    half = 1 << (w - 1)
    esc = (dv <= -half) | (dv >= half)
    skips = (gaps - 1) // max_dt
    dt_last = gaps - skips * max_dt
    # Word count per tuple: skips, the delta word, and an escape extension.
    per = skips + 1 + esc
    n_data = int(per.sum())
    data = np.zeros(n_data, dtype=np.uint32)
    start = np.cumsum(per) - per  # first word of each tuple
    # Skip words are all zero (dv = 0, dt = 0): the zero fill already holds them.
    delta_pos = start + skips
    dv_field = np.where(esc, -half, dv) & ((1 << w) - 1)
    data[delta_pos] = ((dv_field << tb) | dt_last).astype(np.uint32)
    data[delta_pos[esc] + 1] = (val[esc] & _MASK26).astype(np.uint32)
    header = BlockHeader(
        id_code=id_code,
        codec=c.codec,
        value_bits=w,
        t_first_s=c.t_first_s,
        period_s=c.period_s,
        n_samples=c.n_samples,
        n_data_words=n_data,
        reference_lsb=int(val[0]) if val.size else 0,
    ).pack()
    return np.concatenate([header, data])


def unpack_block(words) -> tuple[BlockHeader, CompressedSeries, int]:
    """Read one block from the start of ``words``.

    Returns
    -------
    header : BlockHeader
    compressed : CompressedSeries
        The tuples, ready for :func:`lvdc.compression.codecs.reconstruct`.
    n_words : int
        Words consumed (header + data), so that the next block starts there.

    Raises
    ------
    CompressionError
        If the block is cut short or a word is malformed.
    """
    w_arr = np.asarray(words, dtype=np.int64)
    h = BlockHeader.unpack(w_arr)
    end = N_HEADER_WORDS + h.n_data_words
    if end > w_arr.shape[0]:
        raise CompressionError(
            f"block of quantity {h.id_code:04o} declares {h.n_data_words} data words, "
            f"only {w_arr.shape[0] - N_HEADER_WORDS} follow"
        )
    if h.codec == "dpcm":
        raise CompressionError("a dpcm block is unpacked by lvdc.compression.modern.unpack_dpcm")
    data = w_arr[N_HEADER_WORDS:end]
    wb = h.value_bits
    tb = DATA_FIELD_BITS - wb
    max_dt = (1 << tb) - 1
    half = 1 << (wb - 1)
    dt = data & max_dt
    dv = (data >> tb) & ((1 << wb) - 1)
    dv = np.where(dv >= half, dv - (1 << wb), dv)
    # Classify words sequentially-free: an escape's extension word follows its delta word; an
    # extension word can look like anything, so mark them by position.
    is_ext = np.zeros(data.shape[0], dtype=bool)
    esc_word = (dv == -half) & (dt != 0)
    # An extension follows an escape word that is not itself an extension. Extensions are rare and
    # never chain, so resolve with a short forward scan over escape candidates only.
    for pos in np.flatnonzero(esc_word):
        if not is_ext[pos]:
            if pos + 1 >= data.shape[0]:
                raise CompressionError(f"escape word at data word {pos} has no extension word")
            is_ext[pos + 1] = True
    real = ~is_ext
    esc_real = esc_word & real
    is_skip = real & (dt == 0)
    is_tuple = real & ~is_skip
    advance = np.where(is_skip, max_dt, np.where(is_tuple, dt, 0))
    tick = np.cumsum(advance) - 1
    index = tick[is_tuple]
    ext_val = data[np.flatnonzero(esc_real) + 1]
    ext_val = np.where(ext_val >= 1 << 25, ext_val - (1 << 26), ext_val)
    # Values: cumulative deltas from the reference, reset to the absolute value at each escape.
    tup_dv = dv[is_tuple]
    tup_esc = esc_real[is_tuple]
    value = np.empty(tup_dv.shape[0], dtype=np.int64)
    if value.size:
        absval = np.zeros(value.shape[0], dtype=np.int64)
        absval[tup_esc] = ext_val
        seg = np.cumsum(tup_esc)  # which escape segment each tuple belongs to
        base = np.concatenate([[h.reference_lsb], absval[tup_esc]])[seg]
        d = np.where(tup_esc, 0, tup_dv)
        # cumulative sum within each segment
        cs = np.cumsum(d)
        seg_start_cs = np.concatenate([[0], cs[tup_esc]])[seg]
        value[:] = base + cs - seg_start_cs
    comp = CompressedSeries(
        codec=h.codec,
        n_samples=h.n_samples,
        index=index.astype(np.int64),
        value_lsb=value,
        t_first_s=h.t_first_s,
        period_s=h.period_s,
    )
    return h, comp, end


def unpack_stream(words) -> list[tuple[BlockHeader, CompressedSeries]]:
    """Read consecutive classic-codec blocks from a word stream (a buffer dump)."""
    w_arr = np.asarray(words, dtype=np.int64)
    out = []
    pos = 0
    while pos < w_arr.shape[0]:
        h, c, used = unpack_block(w_arr[pos:])
        out.append((h, c))
        pos += used
    return out
