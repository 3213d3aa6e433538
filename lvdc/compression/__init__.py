"""Redundancy-reduction codecs (ZOP, ZOI, FOP, FOI), dpcm, and the compressed-word layout: a leaf.

* :mod:`lvdc.compression.codecs` - the four classic codecs of the 1960s literature, exactly as in
  section 1.2 of the compression anchors, in integer LSB arithmetic, with a per-sample aperture.
* :mod:`lvdc.compression.layout` - the compressed-data word layout (26-bit LVDC data fields):
  headers, delta words, escapes; the bit accounting counts these words.
* :mod:`lvdc.compression.modern` - our error-bounded DPCM + adaptive range coder.

This package imports nothing of lvdc but :mod:`lvdc.errors` (and NumPy, numba): the simulator
encodes with it and the decoders decompress dumps with it. The ratio study, the baselines and the
section III.M quantity list are in :mod:`lvdc.studies`. Design notes and measured numbers:
``docs/compression.md``.
"""

from lvdc.compression.codecs import CODECS, CompressedSeries, decode, encode, reconstruct
from lvdc.compression.layout import (
    PREDICTORS,
    BlockHeader,
    TupleCoding,
    best_coding,
    count_words,
    pack_block,
    tuple_words,
    unpack_block,
    unpack_stream,
)
from lvdc.compression.modern import DpcmCompressed, dpcm_encode, dpcm_reconstruct, pack_dpcm, unpack_dpcm

__all__ = [
    "CODECS",
    "BlockHeader",
    "PREDICTORS",
    "TupleCoding",
    "CompressedSeries",
    "DpcmCompressed",
    "best_coding",
    "count_words",
    "decode",
    "dpcm_encode",
    "dpcm_reconstruct",
    "encode",
    "pack_block",
    "pack_dpcm",
    "reconstruct",
    "tuple_words",
    "unpack_block",
    "unpack_dpcm",
    "unpack_stream",
]
