"""Compression dumps: CMPH/CMPD words back into the time histories of the section III.M quantities.

The downlink sends each compressed block whole and in order: its six header words as CMPH, then
its data words as CMPD (``lvdc.compression.layout`` defines the 26-bit layout). The decoder takes
the dump words of the merged, de-duplicated stream in mission-time order, cuts them into blocks
(a block starts at six consecutive CMPH words; its header says how many CMPD words follow), and
reconstructs every original sample of the block at its tick time. A block that is cut short or
damaged is an issue row; the blocks around it are still read.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lvdc.errors import CompressionError
from lvdc.telemetry.dictionary import Dictionary

__all__ = ["DumpResult", "reassemble_dumps"]


@dataclass
class DumpResult:
    t_grr_s: np.ndarray  # float64 tick times of the reconstructed samples
    id_code: np.ndarray  # uint16
    value: np.ndarray  # float64 engineering value
    raw: np.ndarray  # uint32: the reconstruction rounded to the nearest LSB, as a 26-bit word
    station: np.ndarray  # object: the station that received the block's first header word
    block: np.ndarray  # int64 block number in the dump stream
    blocks: list[dict] = field(default_factory=list)  # per block: quantity, codec, coding (TupleCoding.label), samples, tuples, station
    issues: list[dict] = field(default_factory=list)


def reassemble_dumps(t_grr_s: np.ndarray, names: np.ndarray, bits: np.ndarray, stations: np.ndarray,
                     d: Dictionary) -> DumpResult:
    """Blocks from dump words (any order; sorted here by mission time) and their reconstructions."""
    from lvdc.compression.codecs import reconstruct
    from lvdc.compression.layout import N_HEADER_WORDS, BlockHeader, TupleCoding, unpack_block

    order = np.argsort(t_grr_s, kind="stable")
    t, nm, w, st = t_grr_s[order], names[order], bits[order].astype(np.int64), stations[order]
    is_h = nm == "CMPH"
    out_t, out_id, out_v, out_raw, out_st, out_b = [], [], [], [], [], []
    blocks, issues = [], []
    i, n = 0, t.size
    while i < n:
        if not is_h[i]:  # a data word with no header before it: its block's header was lost
            j = i
            while j < n and not is_h[j]:
                j += 1
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_orphan",
                           "detail": f"{j - i} compressed data words without their block header (header lost)"})
            i = j
            continue
        h_end = i
        while h_end < n and is_h[h_end] and h_end - i < N_HEADER_WORDS:
            h_end += 1
        if h_end - i < N_HEADER_WORDS:
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_header",
                           "detail": f"block header of {h_end - i} words, expected {N_HEADER_WORDS}"})
            i = h_end
            continue
        try:
            hdr = BlockHeader.unpack(w[i:h_end])
        except CompressionError as exc:
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_header", "detail": str(exc)})
            i = h_end
            continue
        j = h_end
        while j < n and not is_h[j] and j - h_end < hdr.n_data_words:
            j += 1
        got = j - h_end
        if got < hdr.n_data_words:
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_incomplete",
                           "detail": f"block of {hdr.id_code:04o} ({hdr.n_samples} samples) has {got} of "
                                     f"{hdr.n_data_words} data words: not reconstructed"})
            i = j
            continue
        try:
            _, series, _ = unpack_block(w[i:j])
            lsb_values = reconstruct(series)
        except CompressionError as exc:
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_damaged", "detail": str(exc)})
            i = j
            continue
        m = d.get(hdr.id_code)
        ticks = series.t_first_s + np.arange(series.n_samples) * series.period_s
        if m is None:
            issues.append({"t_grr_s": float(t[i]), "kind": "dump_unknown_id",
                           "detail": f"block of unknown quantity {hdr.id_code:04o}"})
            i = j
            continue
        k = len(blocks)
        blocks.append({"block": k, "name": m.name, "id_octal": m.id_octal, "codec": hdr.codec,
                       "coding": TupleCoding.from_header(hdr.value_bits, hdr.flags).label,
                       "n_samples": series.n_samples, "n_tuples": series.n_sent, "t_first_s": series.t_first_s,
                       "period_s": series.period_s, "station": str(st[i]), "words": int(j - i)})
        rounded = np.rint(lsb_values).astype(np.int64)
        out_t.append(ticks)
        out_id.append(np.full(ticks.size, hdr.id_code, np.uint16))
        out_v.append(lsb_values * m.lsb)
        out_raw.append((rounded & ((1 << 26) - 1)).astype(np.uint32))
        out_st.append(np.full(ticks.size, str(st[i]), dtype=object))
        out_b.append(np.full(ticks.size, k, np.int64))
        i = j

    def cat(parts, dtype):
        return np.concatenate(parts) if parts else np.empty(0, dtype)

    return DumpResult(cat(out_t, np.float64), cat(out_id, np.uint16), cat(out_v, np.float64),
                      cat(out_raw, np.uint32), cat(out_st, object), cat(out_b, np.int64), blocks, issues)
