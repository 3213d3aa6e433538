"""Redundancy-reduction codecs (ZOP, ZOI, FOP, FOI), baselines and compression-ratio analysis.

* :mod:`lvdc.compression.codecs` - the four classic codecs of the 1960s literature, exactly as in
  section 1.2 of the compression anchors, in integer LSB arithmetic, with a per-sample aperture.
* :mod:`lvdc.compression.layout` - the compressed-data word layout (26-bit LVDC data fields):
  headers, delta words, escapes; the bit accounting counts these words.
* :mod:`lvdc.compression.modern` - our error-bounded DPCM + adaptive range coder.
* :mod:`lvdc.compression.baselines` - zstd, Parquet, SZ3 (optional) and the information floor.
* :mod:`lvdc.compression.analysis` - ``analyze_run(RUN)``: every codec x aperture x quantity of a
  simulator run, JSON report and PNG plots.

Design notes and measured numbers: ``docs/compression.md``.
"""

from lvdc.compression.analysis import (
    BUDGET_WORDS_PER_MIN,
    METHODS,
    CodecResult,
    EncodedSeries,
    Report,
    analyze_run,
    encode_series,
    plot_report,
    write_report,
)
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
from lvdc.compression.quantities import COMPRESSIBLE, CompressibleQuantity

__all__ = [
    "BUDGET_WORDS_PER_MIN",
    "CODECS",
    "COMPRESSIBLE",
    "METHODS",
    "BlockHeader",
    "PREDICTORS",
    "TupleCoding",
    "CodecResult",
    "CompressedSeries",
    "CompressibleQuantity",
    "DpcmCompressed",
    "EncodedSeries",
    "Report",
    "analyze_run",
    "best_coding",
    "count_words",
    "decode",
    "dpcm_encode",
    "dpcm_reconstruct",
    "encode",
    "encode_series",
    "pack_block",
    "pack_dpcm",
    "plot_report",
    "reconstruct",
    "tuple_words",
    "unpack_block",
    "unpack_dpcm",
    "unpack_stream",
    "write_report",
]
