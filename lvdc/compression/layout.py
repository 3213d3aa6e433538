"""Compressed-data word layout: how a block of transmitted tuples is laid out in 26-bit LVDC words.

Bits are counted from this layout (``count_words`` equals ``len(pack_block(...))``), never from an
idealized formula. The layout is declared once, as data (:data:`HEADER_WORDS`, :class:`TupleCoding`),
and the same declaration packs and unpacks (STYLE.md, "one definition serves both ways").

Why this shape. The AS-206RAM compression utilities reduce a word's precision to a 12-13 bit field
and merge it with other bits into a "compressed data word" (``sa203-flight-facts.md`` section 6,
UGCOMP/UACOMP/CMDATA); the buffer layout itself is not public, so this one is ours. Each word's
26-bit data field (``lvdc-telemetry.md``: the 40-bit telemetry word carries 26 data bits plus
3 mode, 9 tag, validity and parity bits) holds either a header field or delta *units*: a whole word,
or a 13-bit syllable (half a word, the size of an LVDC instruction), two per word. A delta unit
holds the tuple's value residual (``value_bits`` wide, signed: the value minus the receiver's
prediction from the tuples before it) and its time-tag delta in ticks (the rest, unsigned) - a
run-length time code (anchors section 1.3). The unit, the predictor and ``value_bits`` are chosen
per block to minimize the words and declared in H1, so slow channels get long time fields, fast
ones wide value fields, and a ramp whose every sample is sent (navigation words at K = 4 LSB)
fits a syllable per tuple.

Block = 6 header words, then data words (the last of them the check word)::

    H1  id_code:12 | codec:3 | value_bits:5 | flags:6     identification code (4 octal digits);
                                                          flags: bit 0 syllable units, bits 1-2
                                                          predictor (hold, linear, quadratic),
                                                          bit 3 coded, bit 5 checked
    H2  t_first:26                 mission time of tick 0 modulo 65,536 s, B15 seconds (LSB 2**-10
                                   s, like TASEC); the reader adds the epoch (resolve_t_first)
    H3  period:26                  tick period, LSB 2**-20 s (max 64 s)
    H4  n_samples:26               original samples (ticks) covered by the block
    H5  n_data_words:26            data words that follow, check word included (to skip the block)
    H6  reference:26 (signed)      value the first prediction is made from (the first tuple's value)

    D   dv:value_bits (signed) | dt:unit-value_bits   delta unit: tuple at prev+dt, value
                                                      prediction+dv
        dv = -2**(value_bits-1)    value escape: the next 26 bits (one word, or two syllables,
                                   high first) are the full signed value
        dt = 0                     time skip: advance 2**(unit-value_bits)-1 ticks, no tuple (dv = 0)

    C   reserved:2 (0) | crc:24    check word, the last data word when flags bit 5 is set (below)

Predictions come from the previous tuples, starting from a virtual tuple (-1, reference): hold
(the last value), linear (the line through the last two, rounded half up in exact integers) or
quadratic (the parabola through the last three, float64; encoder and receiver run the same
compiled function on the same integers, ``_kernels.tuple_residuals`` / ``tuple_values``). A
block of syllables with an odd count ends in one zero syllable, which reads as a time skip with no
tuple after it. ``flags == 0`` (word units, hold) is exactly the layout of format version 1, so
older recordings read unchanged.

Flags bit 5 (``checked``, set by every block :func:`pack_block` writes) says the block's last data
word is its **check word**, ``reserved:2 (zero) | crc:24``: the CRC-24 of RFC 4880 (section 6.1)
over the 26 data bits of every word before it, header included (``_bitcode.crc24_words``). Without
it a changed data word that still decodes would silently change values. A block without the bit
(written before the check existed) still reads; a reader reports it *unverified*. ``n_data_words``
counts the check word, so a reader can still skip any block by H5 alone.

Bounded cost: a block may cover at most :data:`MAX_SAMPLES_PER_WORD` original samples per word it
occupies (header, data and check). Every reader checks the counts of a header against the words
present before it allocates anything, so one corrupt header word cannot make a reader's memory
or time grow beyond a fixed multiple of its input; writers split longer series
(:data:`MAX_BLOCK_SAMPLES`).

Flags bit 3 selects the *coded* layout instead of fixed units: the data words are one bit stream
holding a canonical Huffman table of the block's frequent (gap, residual) pairs and, for the rest,
an escape codeword followed by two Golomb-Rice codes (stream format above ``_coded_plan``; compiled
bit I/O in ``_bitcode.py``). It is chosen, like the units, when it gives the fewest words. Each word costs 40 bits on the link; ``bits_per_sample`` counts
the 26-bit data field, so the bit compression ratio is against one 26-bit raw word per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvdc.compression import _bitcode, _coding_search, _kernels
from lvdc.compression.codecs import CODECS, CompressedSeries
from lvdc.errors import CompressionError

__all__ = [
    "DATA_FIELD_BITS",
    "LINK_WORD_BITS",
    "HEADER_WORDS",
    "N_HEADER_WORDS",
    "CHECK_WORDS",
    "MAX_SAMPLES_PER_WORD",
    "MAX_BLOCK_SAMPLES",
    "CODEC_CODES",
    "T_FIRST_LSB_S",
    "T_FIRST_EPOCH_S",
    "MAX_DUMP_DELAY_S",
    "resolve_t_first",
    "PERIOD_LSB_S",
    "Field",
    "BlockHeader",
    "SYLLABLE_BITS",
    "CODED",
    "CODED_MIN_COUNTS",
    "PREDICTORS",
    "TupleCoding",
    "best_coding",
    "tuple_residuals",
    "count_words",
    "tuple_words",
    "block_check",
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
#: Span of the header's first-sample time: the 26-bit H2 field at B15 (2**26 LSB of 2**-10 s, 65,536 s,
#: 18 h 12 min) rolls over after it. H2 carries the mission time of tick 0 *modulo* this epoch; a
#: reader puts the epoch back from the time the block was received (:func:`resolve_t_first`). A
#: mission shorter than one epoch (the default four-orbit run ends near 21,500 s) writes and reads
#: exactly the absolute time, as before the rollover existed.
T_FIRST_EPOCH_S = 2.0**26 * T_FIRST_LSB_S
#: The longest a writer may let pass between a block's first sample and the dump of its first
#: word (the compression buffer refuses an older block, ``lvdc.simulator.compression_buffer``).
#: Any delay under one epoch resolves; the 2.2 h margin (7,936 s) to the epoch covers a receipt
#: time that a station's clock puts late.
MAX_DUMP_DELAY_S = 57_600.0  # 16 h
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
#: Words of the block check that ends a checked block (flags bit 5): ``reserved:2 | crc:24``.
CHECK_WORDS = 1
#: Original samples a block may cover per word it occupies (header, data and check words). A
#: reader refuses a header claiming more, before allocating: the cost of reading a dump is then at
#: most this multiple of its words, whatever a damaged word says. The default four-orbit run's
#: sparsest block holds 331 samples per word (2,316 samples of a constant in 7 words), so this
#: leaves a factor of 3; a writer with longer constant stretches splits them (MAX_BLOCK_SAMPLES).
MAX_SAMPLES_PER_WORD = 1024
#: Samples a writer may put in one block whatever its coding: the smallest checked block (header,
#: one data word, check word) may hold this many, so a series cut into blocks of at most this many
#: samples always reads back.
MAX_BLOCK_SAMPLES = MAX_SAMPLES_PER_WORD * (len(HEADER_WORDS) + 1 + CHECK_WORDS)
_VMIN = -(1 << (DATA_FIELD_BITS - 1))
_VMAX = (1 << (DATA_FIELD_BITS - 1)) - 1
_T_FIRST_TICKS = 1 << DATA_FIELD_BITS  # H2 counts modulo this many LSB


def resolve_t_first(t_mod_s: float, receipt_s: float) -> float:
    """The absolute mission time of a block's tick 0 from its header's H2 and its receipt time.

    H2 holds the time modulo :data:`T_FIRST_EPOCH_S` (65,536 s). A block is dumped after its
    samples were taken, less than one epoch after (:data:`MAX_DUMP_DELAY_S`), so its tick 0 is the
    latest time ``t_mod_s + k * T_FIRST_EPOCH_S`` (k = 0, 1, ...) at or before the receipt.

    Parameters
    ----------
    t_mod_s : float
        H2 as read (:attr:`BlockHeader.t_first_s`), s, in [0, 65,536).
    receipt_s : float
        Mission time (s from GRR) at which the block's first word was received.

    Returns
    -------
    float
        Mission time of tick 0, s from GRR.

    Raises
    ------
    CompressionError
        If the receipt comes before the block's first sample in every epoch (receipt earlier than
        ``t_mod_s`` itself): the header or the receipt time is damaged.

    >>> resolve_t_first(100.0, 300.0)
    100.0
    >>> resolve_t_first(100.0, 65_536.0 + 300.0)   # received in the second epoch: 65,636 s
    65636.0
    >>> resolve_t_first(65_000.0, 65_536.0 + 300.0)  # taken late in the first epoch, dumped after it
    65000.0
    """
    k = np.floor((float(receipt_s) - float(t_mod_s)) / T_FIRST_EPOCH_S)
    if k < 0:
        raise CompressionError(
            f"block's first sample at {t_mod_s:.3f} s (modulo {T_FIRST_EPOCH_S:.0f} s) comes after its receipt "
            f"at {receipt_s:.3f} s: a block is dumped after its samples were taken (damage)"
        )
    return float(t_mod_s) + float(k) * T_FIRST_EPOCH_S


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

    @property
    def checked(self) -> bool:
        """True when the block ends in a check word (flags bit 5)."""
        return bool(self.flags & _FLAG_CHECKED)

    def pack(self) -> np.ndarray:
        """The header as ``N_HEADER_WORDS`` uint32 words (26 data bits each).

        ``t_first_s`` is written modulo :data:`T_FIRST_EPOCH_S` (H2); a negative time is refused.
        """
        t_first = int(round(self.t_first_s / T_FIRST_LSB_S))
        if t_first < 0:
            raise CompressionError(f"header field t_first={self.t_first_s} s is before GRR; mission times are >= 0")
        values = {
            "id_code": self.id_code,
            "codec": CODEC_CODES[self.codec],
            "value_bits": self.value_bits,
            "t_first": t_first % _T_FIRST_TICKS,
            "period": int(round(self.period_s / PERIOD_LSB_S)),
            "n_samples": self.n_samples,
            "n_data_words": self.n_data_words,
            "reference": self.reference_lsb,
            "flags": self.flags,
        }
        return np.array([_pack_fields(w, values) for w in HEADER_WORDS], dtype=np.uint32)

    @classmethod
    def unpack(cls, words) -> "BlockHeader":
        """Read a header from its first ``N_HEADER_WORDS`` words.

        ``t_first_s`` is H2 as stored, modulo :data:`T_FIRST_EPOCH_S`; :func:`resolve_t_first`
        gives the mission time from the block's receipt time.
        """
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


# ---- tuple coding: unit, predictor, value field ---------------------------------------------

#: Bits of a syllable, half an LVDC word (the computer's instructions are 13-bit syllables, and the
#: AS-206RAM compression utilities cut a value to a 12-13-bit field before merging it).
SYLLABLE_BITS = 13
#: ``unit_bits`` of the entropy-coded layout: no fixed unit, one bit stream (``_bitcode.py``).
CODED = 0
#: Tuple-value predictors, by their code in bits 1-2 of H1 ``flags`` (see :class:`TupleCoding`).
PREDICTORS: tuple[str, ...] = ("hold", "linear", "quadratic")
_FLAG_SYLLABLE = 0b000001
_FLAG_PREDICTOR_SHIFT = 1
_FLAG_CODED = 0b001000
#: The block ends in a check word (module docstring); not part of the tuple coding.
_FLAG_CHECKED = 0b100000
_FLAG_KNOWN = 0b101111
#: Table thresholds the encoder tries for the coded layout: a (gap, residual) pair seen at least
#: this often gets its own Huffman codeword; rarer pairs escape to Rice codes. 0: no table.
CODED_MIN_COUNTS: tuple[int, ...] = (0, 2, 3, 4, 6, 8, 12, 16, 24, 31)
_CODED_MIN_COUNTS = np.array(CODED_MIN_COUNTS, dtype=np.int64)
_COUNT_BITS = 16  # table size field: at most 65,535 pair codewords
_NO_ESCAPE = 31  # escape-length field value when the table has no escape symbol


@dataclass(frozen=True, slots=True)
class TupleCoding:
    """How a classic block codes its tuples, declared in H1 (``value_bits`` and ``flags``).

    ``unit_bits`` is 26 (one delta word per tuple), 13 (a syllable per tuple, two per word, the
    first in the high half) or :data:`CODED` (0: a Huffman table of (gap, residual) pairs and Rice
    codes for the rest, one bit stream; ``value_bits`` then holds the table threshold, see
    :data:`CODED_MIN_COUNTS`). ``predictor`` says what the receiver predicts each value from (the
    last tuple, or the line or parabola through the last two or three); the residual is the value
    minus that prediction. ``flags == 0`` (word units, hold) is the layout of format version 1.
    """

    unit_bits: int = DATA_FIELD_BITS
    predictor: str = "hold"
    value_bits: int = 13

    def __post_init__(self):
        if self.unit_bits not in (DATA_FIELD_BITS, SYLLABLE_BITS, CODED):
            raise CompressionError(
                f"unit_bits must be {DATA_FIELD_BITS}, {SYLLABLE_BITS} or {CODED} (coded), found {self.unit_bits}"
            )
        if self.predictor not in PREDICTORS:
            raise CompressionError(f"predictor must be one of {', '.join(PREDICTORS)}, found {self.predictor!r}")
        if self.unit_bits == CODED:
            if not 0 <= self.value_bits <= 31:
                raise CompressionError(f"a coded block's table threshold must be 0..31, found {self.value_bits}")
        elif not 1 <= self.value_bits <= self.unit_bits - 1:
            raise CompressionError(
                f"value_bits must be in [1, {self.unit_bits - 1}] for {self.unit_bits}-bit units, "
                f"found {self.value_bits}"
            )

    @property
    def coded(self) -> bool:
        """True for the entropy-coded bit stream."""
        return self.unit_bits == CODED

    @property
    def label(self) -> str:
        """Short name, e.g. ``word/hold/13``, ``syllable/linear/9``, ``coded/hold/T2``."""
        if self.coded:
            return f"coded/{self.predictor}/T{self.value_bits}"
        unit = "word" if self.unit_bits == DATA_FIELD_BITS else "syllable"
        return f"{unit}/{self.predictor}/{self.value_bits}"

    @property
    def flags(self) -> int:
        """The H1 ``flags`` field: bit 0 syllable units, bits 1-2 the predictor, bit 3 coded."""
        kind = {DATA_FIELD_BITS: 0, SYLLABLE_BITS: _FLAG_SYLLABLE, CODED: _FLAG_CODED}[self.unit_bits]
        return kind | (PREDICTORS.index(self.predictor) << _FLAG_PREDICTOR_SHIFT)

    @property
    def ext_units(self) -> int:
        """Units after an escape that hold the full signed 26-bit value (fixed units only)."""
        return DATA_FIELD_BITS // self.unit_bits

    @property
    def max_dt(self) -> int:
        """Largest tick step of one delta unit (and the advance of a time-skip unit)."""
        return (1 << (self.unit_bits - self.value_bits)) - 1

    @classmethod
    def from_header(cls, value_bits: int, flags: int) -> "TupleCoding":
        """The coding an H1 declares; a flag this layout does not define is an error."""
        if flags & ~_FLAG_KNOWN:
            raise CompressionError(f"classic block flags {flags:06b} set bits this layout does not define")
        flags &= ~_FLAG_CHECKED  # the check word frames the block; the coding is the rest
        code = (flags >> _FLAG_PREDICTOR_SHIFT) & 0b11
        if code >= len(PREDICTORS):
            raise CompressionError(f"classic block flags {flags:06b} name no predictor (code {code})")
        if flags & _FLAG_CODED and flags & _FLAG_SYLLABLE:
            raise CompressionError(f"classic block flags {flags:06b} set both syllable units and coded")
        unit = CODED if flags & _FLAG_CODED else SYLLABLE_BITS if flags & _FLAG_SYLLABLE else DATA_FIELD_BITS
        return cls(unit_bits=unit, predictor=PREDICTORS[code], value_bits=value_bits)


def _tuples(index, value) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    idx = np.ascontiguousarray(index, dtype=np.int64)
    val = np.ascontiguousarray(value, dtype=np.int64)
    if idx.shape != val.shape:
        raise CompressionError(f"tuple index {idx.shape} and value {val.shape} differ in shape")
    if idx.size and (idx[0] < 0 or np.any(np.diff(idx) <= 0)):
        raise CompressionError("tuple ticks must be non-negative and strictly increasing")
    gaps = np.diff(idx, prepend=-1)
    return idx, val, gaps


def _residuals(idx: np.ndarray, val: np.ndarray, predictor: str) -> np.ndarray:
    ref = int(val[0]) if val.size else 0
    return _kernels.tuple_residuals(idx, val, ref, PREDICTORS.index(predictor))


def tuple_residuals(index, value, predictor: str = "hold") -> tuple[np.ndarray, np.ndarray]:
    """Tick gaps and value residuals of tuples as the layout codes them (before field widths).

    ``gaps[i]`` is the tick step from the previous tuple (the first from tick -1) and ``resid[i]``
    the value minus the receiver's prediction from the previous tuples (:data:`PREDICTORS`).
    """
    if predictor not in PREDICTORS:
        raise CompressionError(f"predictor must be one of {', '.join(PREDICTORS)}, found {predictor!r}")
    idx, val, gaps = _tuples(index, value)
    return gaps, _residuals(idx, val, predictor)


def _escapes(resid: np.ndarray, value_bits: int) -> np.ndarray:
    half = 1 << (value_bits - 1)
    return (resid <= -half) | (resid >= half)


def _units_per_tuple(gaps: np.ndarray, resid: np.ndarray, coding: TupleCoding) -> np.ndarray:
    """Units each tuple occupies: its skip units, its delta unit and an escape's extension."""
    skips = (gaps - 1) // coding.max_dt
    return skips + 1 + coding.ext_units * _escapes(resid, coding.value_bits)


def _words(n_units: int, unit_bits: int) -> int:
    return n_units if unit_bits == DATA_FIELD_BITS else (n_units + 1) // 2


# ---- the coded layout (flags bit 3): Huffman table of pairs + Rice escapes, one bit stream ----
#
# Stream, MSB first across the data words:  n_tuples:26  kg:5  kr:5  n_table:16  esc_len:5
#   table   n_table x (gamma(key - previous key)  length:5), keys ascending from -1
#   tuples  n_tuples x (codeword; for the escape: Rice(gap - 1, kg)  Rice(zigzag(residual), kr))
# A pair's key is (gap - 1) << 27 | zigzag(residual). Codewords are canonical Huffman, by (length,
# table order) with the escape last (_bitcode.canonical_order). The last word is zero-padded.

_STREAM_HEADER_BITS = DATA_FIELD_BITS + 5 + 5 + _COUNT_BITS + 5
_MIN_TABLE_ENTRY_BITS = 1 + 5  # a gamma code of at least one bit, then the 5-bit length


def _zigzag(r: np.ndarray) -> np.ndarray:
    return np.where(r >= 0, 2 * r, -2 * r - 1)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    return np.where(z & 1, -(z >> 1) - 1, z >> 1)


def _bit_length(v: np.ndarray) -> np.ndarray:
    """Bits of non-negative integers below 2**53 (0 for 0)."""
    return np.frexp(v.astype(np.float64))[1].astype(np.int64)


def _rice_fields(v: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rice code of each value as (prefix value, prefix width, suffix value, suffix width)."""
    q = v >> k
    capped = q >= _bitcode.RICE_CAP
    qc = np.minimum(q, _bitcode.RICE_CAP)
    pre_w = np.where(capped, _bitcode.RICE_CAP, qc + 1)
    pre_v = np.where(capped, (1 << _bitcode.RICE_CAP) - 1, ((1 << qc) - 1) << 1)
    suf_w = np.where(capped, _bitcode.RICE_RAW_BITS, k)
    suf_v = np.where(capped, v, v & ((1 << k) - 1))
    return pre_v, pre_w, suf_v, suf_w


def _best_rice(v: np.ndarray) -> tuple[int, int]:
    """The Rice parameter with the fewest bits for these values, and those bits (compiled:
    ``_bitcode.best_rice``, every k from 0 to the largest value's bit length, ties to the smaller)."""
    if v.size == 0:
        return 0, 0
    k, bits = _bitcode.best_rice(np.ascontiguousarray(v, dtype=np.int64))
    return int(k), int(bits)


def _huffman(counts: np.ndarray) -> np.ndarray:
    """Code lengths (<= MAX_CODE_BITS) for symbol counts in table order."""
    order = np.argsort(counts, kind="stable")
    c = np.ascontiguousarray(counts[order], dtype=np.int64)
    lengths = _bitcode.huffman_lengths(c)
    while lengths.size and lengths.max() > _bitcode.MAX_CODE_BITS:
        c = (c + 1) // 2  # flatten the tree; order is kept
        lengths = _bitcode.huffman_lengths(c)
    out = np.empty_like(lengths)
    out[order] = lengths
    return out


@dataclass(frozen=True, slots=True)
class _CodedPlan:
    n_bits: int
    kg: int
    kr: int
    table_keys: np.ndarray  # ascending pair keys with their own codeword
    lengths: np.ndarray  # codeword length per symbol: the table's, then the escape's (if any)
    has_escape: bool
    symbol: np.ndarray  # symbol of each tuple
    zz: np.ndarray  # zigzag residual of each tuple
    gaps: np.ndarray

    @property
    def n_words(self) -> int:
        """Data words of the stream (the last one zero-padded)."""
        return -(-self.n_bits // DATA_FIELD_BITS)


def _pair_counts(gaps: np.ndarray, resid: np.ndarray) -> tuple[np.ndarray, ...]:
    """Zigzag residuals and the distinct pair keys with their inverse and counts."""
    zz = _zigzag(resid)
    keys = ((gaps - 1) << _bitcode.RICE_RAW_BITS) | zz
    return (zz, *np.unique(keys, return_inverse=True, return_counts=True))


def _coded_plan(gaps: np.ndarray, resid: np.ndarray, min_count: int,
                pairs: tuple[np.ndarray, ...] | None = None) -> _CodedPlan | None:
    """The coded stream for these pairs, or None if its table would not fit the size field.
    ``pairs`` is ``_pair_counts(gaps, resid)`` when the caller has it already."""
    zz, uniq, inv, cnt = _pair_counts(gaps, resid) if pairs is None else pairs
    in_tab = cnt >= min_count if min_count > 0 else np.zeros(uniq.size, dtype=bool)
    n_tab = int(in_tab.sum())
    if n_tab >= 1 << _COUNT_BITS:
        return None
    esc = ~in_tab[inv]
    n_esc = int(esc.sum())
    counts = cnt[in_tab]
    if n_esc:
        counts = np.append(counts, n_esc)
    symbol = np.where(esc, n_tab, (np.cumsum(in_tab) - 1)[inv])
    lengths = _huffman(counts)
    table_keys = uniq[in_tab]
    gamma_bits = 2 * _bit_length(np.diff(table_keys, prepend=-1)) - 1
    kg, g_bits = _best_rice(gaps[esc] - 1)
    kr, r_bits = _best_rice(zz[esc])
    n_bits = (_STREAM_HEADER_BITS + int(gamma_bits.sum()) + 5 * n_tab + int(lengths[symbol].sum())
              + g_bits + r_bits)
    return _CodedPlan(n_bits=n_bits, kg=kg, kr=kr, table_keys=table_keys, lengths=lengths,
                      has_escape=bool(n_esc), symbol=symbol, zz=zz, gaps=gaps)


def _coded_stream(plan: _CodedPlan) -> np.ndarray:
    """The plan's bit stream as 26-bit words (int64)."""
    m = plan.symbol.size
    n_tab = plan.table_keys.size
    esc_len = int(plan.lengths[n_tab]) if plan.has_escape else _NO_ESCAPE
    head_v = np.array([m, plan.kg, plan.kr, n_tab, esc_len], dtype=np.int64)
    head_w = np.array([DATA_FIELD_BITS, 5, 5, _COUNT_BITS, 5], dtype=np.int64)
    deltas = np.diff(plan.table_keys, prepend=-1)
    # each delta's Elias gamma code as two fields, its zeros then its bits: a key of a long gap
    # (gap - 1 above 2^5, shifted past the 27 residual bits) has a gamma code over the 62 bits one
    # field can hold (hypothesis found a 67-bit one: the stream came out corrupt)
    bl = _bit_length(deltas)
    tab_v = np.stack([np.zeros(n_tab, np.int64), deltas, plan.lengths[:n_tab]], axis=1).ravel()
    tab_w = np.stack([bl - 1, bl, np.full(n_tab, 5)], axis=1).ravel()
    lengths = np.ascontiguousarray(plan.lengths, dtype=np.int64)
    codes = _bitcode.canonical_codes(lengths, _bitcode.canonical_order(lengths))
    esc = plan.symbol == n_tab
    gp, gpw, gs, gsw = _rice_fields(plan.gaps - 1, plan.kg)
    zp, zpw, zs, zsw = _rice_fields(plan.zz, plan.kr)
    tup_v = np.stack([codes[plan.symbol], gp, gs, zp, zs], axis=1)
    tup_w = np.stack([lengths[plan.symbol], gpw, gsw, zpw, zsw], axis=1)
    tup_w[~esc, 1:] = 0
    values = np.concatenate([head_v, tab_v, tup_v.ravel()]).astype(np.int64)
    widths = np.concatenate([head_w, tab_w, tup_w.ravel()]).astype(np.int64)
    assert int(widths.sum()) == plan.n_bits  # the count and the stream come from the same plan
    return _bitcode.write_fields(values, widths, np.zeros(plan.n_words, dtype=np.int64))


def _read_coded(data: np.ndarray, h: "BlockHeader") -> tuple[np.ndarray, np.ndarray]:
    """Tuple ticks and residuals from a coded block's data words; CompressionError on damage."""
    where = f"coded block of quantity {h.id_code:04o}"
    words = np.ascontiguousarray(data, dtype=np.int64)
    pos = 0
    head = []
    for width in (DATA_FIELD_BITS, 5, 5, _COUNT_BITS, 5):
        v, pos = _bitcode.read_bits(words, pos, width)
        if pos < 0:
            raise CompressionError(f"{where}: stream header cut off ({words.size} data words)")
        head.append(int(v))
    m, kg, kr, n_tab, esc_len = head
    if m > h.n_samples or kg > DATA_FIELD_BITS or kr > _bitcode.RICE_RAW_BITS:
        raise CompressionError(
            f"{where}: stream header says {m} tuples (block of {h.n_samples} samples), Rice "
            f"parameters {kg} and {kr} (at most {DATA_FIELD_BITS} and {_bitcode.RICE_RAW_BITS})"
        )
    left = words.size * DATA_FIELD_BITS - pos
    if n_tab * _MIN_TABLE_ENTRY_BITS > left:  # before the table's arrays are allocated
        raise CompressionError(
            f"{where}: stream header says {n_tab} table entries (at least {_MIN_TABLE_ENTRY_BITS} bits "
            f"each), only {left} bits follow"
        )
    keys, lens, pos = _bitcode.read_table(words, pos, n_tab)
    if pos < 0:
        raise CompressionError(f"{where}: code table of {n_tab} entries cut off or damaged")
    if esc_len != _NO_ESCAPE:
        keys = np.append(keys, -1)
        lens = np.append(lens, esc_len)
    if keys.size == 0 and m:
        raise CompressionError(f"{where}: {m} tuples but no codeword")
    if keys.size:
        kraft_ok = lens[0] == 0 if keys.size == 1 else (
            lens.min() >= 1 and lens.max() <= _bitcode.MAX_CODE_BITS
            and int(np.sum(1 << (_bitcode.MAX_CODE_BITS - lens))) == 1 << _bitcode.MAX_CODE_BITS
        )
        if not kraft_ok:
            raise CompressionError(f"{where}: code lengths do not form a complete prefix code (damage)")
    left = words.size * DATA_FIELD_BITS - pos
    if keys.size > 1 and m > left:  # every codeword is at least one bit: checked before allocating m tuples
        raise CompressionError(f"{where}: stream header says {m} tuples, only {left} bits follow")
    lens = np.ascontiguousarray(lens, dtype=np.int64)
    gaps, zz, status, pos = _bitcode.decode_tuples(
        words, pos, m, kg, kr, np.ascontiguousarray(keys, dtype=np.int64), lens, _bitcode.canonical_order(lens)
    )
    if status:
        raise CompressionError(
            f"{where}: " + ("stream ended before its last tuple" if status == 1 else "a bit pattern that is no codeword")
        )
    rest = words.size * DATA_FIELD_BITS - pos
    if rest >= DATA_FIELD_BITS or (rest and _bitcode.read_bits(words, pos, rest)[0] != 0):
        raise CompressionError(f"{where}: {rest} bits after the last tuple, expected < 26 zero pad bits")
    return np.cumsum(gaps) - 1, _unzigzag(zz)


#: The fixed-unit candidates of :func:`best_coding` in its tie-break order (word units before
#: syllables, the narrower value field first): their unit, value width and skip-field width.
_FIXED_UNITS = np.array([u for u in (DATA_FIELD_BITS, SYLLABLE_BITS) for _ in range(1, u)], dtype=np.int64)
_FIXED_WIDTHS = np.array([w for u in (DATA_FIELD_BITS, SYLLABLE_BITS) for w in range(1, u)], dtype=np.int64)
_FIXED_SKIP_BITS = _FIXED_UNITS - _FIXED_WIDTHS  # 1 .. DATA_FIELD_BITS - 1
_FIXED_PER_ESCAPE = DATA_FIELD_BITS // _FIXED_UNITS  # units an escape's extension adds
_SKIP_DIVISORS = (1 << np.arange(1, DATA_FIELD_BITS, dtype=np.int64)) - 1  # longest skip of b bits, b = 1..25


def best_coding(index, value, *, coded: bool = True) -> TupleCoding:
    """The coding with the fewest data words for these tuples.

    Every predictor, both fixed units and every value width are counted (vectorized: the escapes of
    all widths come from one histogram of residual bit lengths, the skips of all widths from one
    pass per skip-field width), then the coded stream at every table threshold of
    :data:`CODED_MIN_COUNTS` (unless ``coded=False``). Ties go to the earlier of hold, linear,
    quadratic; word units before syllables before the coded stream; the narrower value field.
    """
    idx, val, gaps = _tuples(index, value)
    if idx.size == 0:
        return TupleCoding()
    long_gaps = gaps[gaps > 1] - 1
    # skip units depend on the skip field's width (unit - value width) only, not on the predictor
    if long_gaps.size:
        skip_by_bits = np.array([int(np.sum(long_gaps // d)) for d in _SKIP_DIVISORS], dtype=np.int64)
        skips = skip_by_bits[_FIXED_SKIP_BITS - 1]
    else:
        skips = np.zeros(_FIXED_UNITS.size, dtype=np.int64)
    resid = {pred: _residuals(idx, val, pred) for pred in PREDICTORS}
    # escape at width w <=> |r| >= 2**(w-1) <=> bit_length(|r|) >= w; at_least[p, w] = tuples of
    # predictor p with bit length >= w
    hists = [np.bincount(_bit_length(np.abs(resid[p])), minlength=DATA_FIELD_BITS + 2) for p in PREDICTORS]
    hist = np.zeros((len(PREDICTORS), max(h.size for h in hists)), dtype=np.int64)
    for i, h in enumerate(hists):
        hist[i, :h.size] = h
    at_least = np.cumsum(hist[:, ::-1], axis=1)[:, ::-1]
    n_units = idx.size + skips + _FIXED_PER_ESCAPE * at_least[:, _FIXED_WIDTHS]  # (predictor, candidate)
    words = np.where(_FIXED_UNITS == DATA_FIELD_BITS, n_units, (n_units + 1) // 2)
    k = int(np.argmin(words))  # the first of equals, in the order (predictor, unit, width)
    best = (int(words.flat[k]), int(_FIXED_UNITS[k % _FIXED_UNITS.size]), PREDICTORS[k // _FIXED_UNITS.size],
            int(_FIXED_WIDTHS[k % _FIXED_UNITS.size]))
    if coded:
        for pred in PREDICTORS:
            # the coded stream's bits (_coded_plan's n_bits) at every threshold, compiled; a threshold that puts the same pairs in the
            # table as the one before it gives the same stream: it would lose the tie, so it is
            # not counted again (-1), nor is a table too large for its size field
            zz, uniq, inv, cnt = _pair_counts(gaps, resid[pred])
            bits = _coding_search.coded_bits_by_threshold(
                gaps, zz, uniq, inv.astype(np.int64, copy=False), cnt.astype(np.int64, copy=False),
                _CODED_MIN_COUNTS, _STREAM_HEADER_BITS, 1 << _COUNT_BITS)
            for t, n_bits in zip(CODED_MIN_COUNTS, bits.tolist()):
                if n_bits >= 0 and -(-n_bits // DATA_FIELD_BITS) < best[0]:
                    best = (-(-n_bits // DATA_FIELD_BITS), CODED, pred, t)
    _, unit, pred, w = best
    return TupleCoding(unit_bits=unit, predictor=pred, value_bits=w)


def _coding(index, value, coding: TupleCoding | None) -> TupleCoding:
    return best_coding(index, value) if coding is None else coding


def tuple_words(index, value, coding: TupleCoding | None = None) -> np.ndarray:
    """Data words each tuple occupies (float64; syllables and coded bits are fractions of a word).

    Fixed units: the tuple's skip units, delta unit and an escape's extension. Coded stream: its
    codeword and Rice codes. With ``CompressedSeries.emit_index`` this gives when words enter a
    buffer. The block adds ``N_HEADER_WORDS``, its check word (``CHECK_WORDS``), the padding of its
    last word and, when coded, its stream header and table:
    ``tuple_words(...).sum() + N_HEADER_WORDS + CHECK_WORDS <= count_words(...)``, with equality up
    to the padding for fixed units.
    """
    idx, val, gaps = _tuples(index, value)
    if idx.size == 0:
        return np.zeros(0, dtype=np.float64)
    c = _coding(idx, val, coding)
    resid = _residuals(idx, val, c.predictor)
    if c.coded:
        plan = _require_plan(gaps, resid, c)
        n_tab = plan.table_keys.size
        _, gpw, _, gsw = _rice_fields(plan.gaps - 1, plan.kg)
        _, zpw, _, zsw = _rice_fields(plan.zz, plan.kr)
        esc = plan.symbol == n_tab
        bits = plan.lengths[plan.symbol] + np.where(esc, gpw + gsw + zpw + zsw, 0)
        return bits / DATA_FIELD_BITS
    units = _units_per_tuple(gaps, resid, c)
    return units * (c.unit_bits / DATA_FIELD_BITS)


def _require_plan(gaps: np.ndarray, resid: np.ndarray, coding: TupleCoding) -> _CodedPlan:
    plan = _coded_plan(gaps, resid, coding.value_bits)
    if plan is None:
        raise CompressionError(
            f"a coded table at threshold {coding.value_bits} would exceed {(1 << _COUNT_BITS) - 1} entries"
        )
    return plan


def count_words(index, value, coding: TupleCoding | None = None, *, checked: bool = True) -> int:
    """Words (header and check word included) that :func:`pack_block` emits for these tuples.

    Parameters
    ----------
    index, value : array_like of int
        Tick index and value (LSB) of each transmitted tuple.
    coding : TupleCoding, optional
        Unit, predictor and value width; the cheapest (:func:`best_coding`) when omitted.
    checked : bool
        Count the block's check word (as :func:`pack_block` does by default).
    """
    idx, val, gaps = _tuples(index, value)
    frame = N_HEADER_WORDS + (CHECK_WORDS if checked else 0)
    if idx.size == 0:
        return frame
    c = _coding(idx, val, coding)
    resid = _residuals(idx, val, c.predictor)
    if c.coded:
        return frame + _require_plan(gaps, resid, c).n_words
    units = int(_units_per_tuple(gaps, resid, c).sum())
    return frame + _words(units, c.unit_bits)


def block_check(words) -> int:
    """The check word of a block: CRC-24 (RFC 4880 section 6.1) of the 26 data bits of its header
    and data words, the check word itself excluded (``words`` is everything before it)."""
    w = np.ascontiguousarray(np.asarray(words, dtype=np.int64) & _MASK26)
    return int(_bitcode.crc24_words(w))


def pack_block(compressed: CompressedSeries, id_code: int, coding: TupleCoding | None = None, *,
               checked: bool = True) -> np.ndarray:
    """Lay out one compressed block as 26-bit data words (uint32 array, header first, check word last).

    Parameters
    ----------
    compressed : CompressedSeries
        The tuples from :func:`lvdc.compression.codecs.encode`.
    id_code : int
        12-bit identification code of the quantity (mode and channel, e.g. ``0o0044`` for XS).
    coding : TupleCoding, optional
        Unit, predictor and value-field width; the cheapest when omitted.
    checked : bool
        End the block in its check word (flags bit 5). ``False`` writes the layout before the check,
        which readers accept as unverified.

    Raises
    ------
    CompressionError
        If a value does not fit a 26-bit word or a header field overflows.
    """
    c = compressed
    idx, val, gaps = _tuples(c.index, c.value_lsb)
    if val.size and (val.min() < _VMIN or val.max() > _VMAX):
        raise CompressionError(f"tuple values must fit a signed 26-bit word [{_VMIN}, {_VMAX}]")
    cod = _coding(idx, val, coding)
    resid = _residuals(idx, val, cod.predictor) if idx.size else np.zeros(0, np.int64)
    if cod.coded:
        data = _coded_stream(_require_plan(gaps, resid, cod)).astype(np.uint32)
    else:
        data = _fixed_units(gaps, val, resid, cod)
    header = BlockHeader(
        id_code=id_code,
        codec=c.codec,
        value_bits=cod.value_bits,
        t_first_s=c.t_first_s,
        period_s=c.period_s,
        n_samples=c.n_samples,
        n_data_words=int(data.shape[0]) + (CHECK_WORDS if checked else 0),
        reference_lsb=int(val[0]) if val.size else 0,
        flags=cod.flags | (_FLAG_CHECKED if checked else 0),
    ).pack()
    block = np.concatenate([header, data.astype(np.uint32)])
    if checked:
        block = np.append(block, np.uint32(block_check(block)))
    return block


def _fixed_units(gaps: np.ndarray, val: np.ndarray, resid: np.ndarray, cod: TupleCoding) -> np.ndarray:
    """Data words of the word and syllable layouts."""
    ub, w = cod.unit_bits, cod.value_bits
    tb = ub - w
    half = 1 << (w - 1)
    esc = _escapes(resid, w)
    skips = (gaps - 1) // cod.max_dt
    dt_last = gaps - skips * cod.max_dt
    per = skips + 1 + cod.ext_units * esc
    n_units = int(per.sum())
    units = np.zeros(n_units + (n_units & 1 if ub == SYLLABLE_BITS else 0), dtype=np.int64)
    start = np.cumsum(per) - per
    # Skip units are all zero (dv = 0, dt = 0): the zero fill already holds them (and the pad).
    pos = start + skips
    dv_field = np.where(esc, -half, resid) & ((1 << w) - 1)
    units[pos] = (dv_field << tb) | dt_last
    ev = val[esc] & _MASK26
    if cod.ext_units == 1:
        units[pos[esc] + 1] = ev
    else:
        units[pos[esc] + 1] = ev >> SYLLABLE_BITS
        units[pos[esc] + 2] = ev & ((1 << SYLLABLE_BITS) - 1)
    if ub == SYLLABLE_BITS:
        units = (units[0::2] << SYLLABLE_BITS) | units[1::2]
    return units.astype(np.uint32)


def _check_ticks(h: BlockHeader, index: np.ndarray) -> None:
    """The tuples a receiver needs: inside the block, from tick 0 (ZOP, FOP, fan) and to its last
    tick (ZOI, fan), as every encoder emits them; anything else is damage."""
    where = f"block of quantity {h.id_code:04o} ({h.codec}, {h.n_samples} samples)"
    if h.n_samples == 0:
        if index.size:
            raise CompressionError(f"{where} holds {index.size} tuples")
        return
    if index.size == 0:
        raise CompressionError(f"{where} holds no tuple")
    if index[-1] >= h.n_samples:
        raise CompressionError(f"{where} has a tuple at tick {int(index[-1])}, beyond its last sample")
    if h.codec in ("zop", "fop", "foi") and index[0] != 0:
        raise CompressionError(f"{where} starts at tick {int(index[0])}; its first tuple must be tick 0")
    if h.codec in ("zoi", "foi") and index[-1] != h.n_samples - 1:
        raise CompressionError(
            f"{where} ends at tick {int(index[-1])}; its last tuple must be tick {h.n_samples - 1}"
        )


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
        If the block is cut short, claims more samples than its words may hold
        (:data:`MAX_SAMPLES_PER_WORD`), fails its check word, a flag or word is malformed, or a
        tuple falls outside the block. Every count is checked before anything is allocated.
        ``header.checked`` says whether the block was verified by its check word.
    """
    w_arr = np.asarray(words, dtype=np.int64)
    h = BlockHeader.unpack(w_arr)
    end = N_HEADER_WORDS + h.n_data_words
    where = f"block of quantity {h.id_code:04o}"
    if end > w_arr.shape[0]:
        raise CompressionError(
            f"{where} declares {h.n_data_words} data words, only {w_arr.shape[0] - N_HEADER_WORDS} follow"
        )
    if h.n_samples > MAX_SAMPLES_PER_WORD * end:
        raise CompressionError(
            f"{where} claims {h.n_samples} samples in {end} words; a block holds at most "
            f"{MAX_SAMPLES_PER_WORD} samples per word ({MAX_SAMPLES_PER_WORD * end} here)"
        )
    if h.codec == "dpcm":
        raise CompressionError("a dpcm block is unpacked by lvdc.compression.modern.unpack_dpcm")
    cod = TupleCoding.from_header(h.value_bits, h.flags)
    if h.checked:
        if h.n_data_words < CHECK_WORDS:
            raise CompressionError(f"{where} is flagged checked but has no check word (0 data words)")
        end_data = end - CHECK_WORDS
        stored, want = int(w_arr[end_data]) & _MASK26, block_check(w_arr[:end_data])
        if stored != want:
            raise CompressionError(
                f"{where}: check word {stored:09o}, the block's words give {want:09o} (a word was changed)"
            )
    else:
        end_data = end
    data = w_arr[N_HEADER_WORDS:end_data] & _MASK26
    if cod.coded:
        index, resid = _read_coded(data, h)
        _check_ticks(h, index)
        value = _kernels.tuple_values(
            index, resid, np.zeros(index.size, dtype=np.bool_), np.zeros(index.size, dtype=np.int64),
            h.reference_lsb, PREDICTORS.index(cod.predictor),
        )
        return h, _checked_series(h, index, value), end
    if cod.unit_bits == SYLLABLE_BITS:
        units = np.empty(2 * data.shape[0], dtype=np.int64)
        units[0::2] = data >> SYLLABLE_BITS
        units[1::2] = data & ((1 << SYLLABLE_BITS) - 1)
    else:
        units = data
    m, tick, resid, is_esc, esc_val, status, bad = _kernels.parse_units(
        np.ascontiguousarray(units), cod.unit_bits, cod.value_bits, cod.ext_units
    )
    if status:
        raise CompressionError(
            f"block of quantity {h.id_code:04o}: escape at data unit {bad} has no room for its "
            f"{cod.ext_units}-unit value"
        )
    index = tick[:m]
    _check_ticks(h, index)
    value = _kernels.tuple_values(
        index, resid[:m], is_esc[:m], esc_val[:m], h.reference_lsb, PREDICTORS.index(cod.predictor)
    )
    return h, _checked_series(h, index, value), end


def _checked_series(h: BlockHeader, index: np.ndarray, value: np.ndarray) -> CompressedSeries:
    if value.size and (value.min() < _VMIN or value.max() > _VMAX):
        raise CompressionError(f"block of quantity {h.id_code:04o} decodes to a value outside the 26-bit word")
    return CompressedSeries(
        codec=h.codec,
        n_samples=h.n_samples,
        index=index.astype(np.int64),
        value_lsb=value,
        t_first_s=h.t_first_s,
        period_s=h.period_s,
    )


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
