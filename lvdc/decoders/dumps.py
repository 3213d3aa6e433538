"""Compression dumps: CMPH/CMPD words back into the time histories of the section III.M quantities.

The downlink sends each compressed block whole and in order: its six header words as CMPH, then
its data words as CMPD, the last of them the block's check word (``lvdc.compression.layout``
defines the 26-bit layout). The decoder takes the dump words of the merged, de-duplicated stream
in mission-time order, cuts them into blocks and reconstructs every original sample of a block at
its tick time.

Trust (issue 12, docs/dev/trust.md):

* **Cost bounded by the input.** Every count a header gives (data words, samples, and inside the
  block the table, tuples and Rice parameters) is checked against the words present before
  anything is allocated (``layout.unpack_block``, ``layout.MAX_SAMPLES_PER_WORD``).
* **A damaged block loses itself alone.** A block may start at any six consecutive CMPH words;
  its data words are the CMPD words right after them, never a header word. When a candidate fails
  (short, damaged, failed check), the next candidate is tried from the word after its first one, so
  a lost, extra or changed word never breaks the next block: segmentation is back in step at the
  next intact header.
* **Verified blocks.** A block whose check word checks is ``verified``. When a dump holds any
  verified block, every block is expected to carry one: a header without the check bit there is
  damage (a crafted or corrupted header cannot pass as an older block). A dump with no checked
  block at all is read in the older layout, its blocks reported ``verified = False``.
* **Repeated blocks** (the same block received twice: two stations, a repeated dump) are kept
  once, the first received; ``blocks[k]["copies"]`` counts them.
* **Time tags roll over.** H2 holds tick 0 modulo 65,536 s (``layout.T_FIRST_EPOCH_S``); the
  epoch is the latest one that puts tick 0 at or before the receipt of the block's first word
  (``layout.resolve_t_first``; writers dump a block within ``layout.MAX_DUMP_DELAY_S`` of its first
  sample). A block received before its first sample in every epoch is damage: an issue row
  (``dump_time``), the block not used.
* Every word that ends up in no block is covered by an issue row (``t_grr_s`` .. ``t_last_s``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lvdc.compression.codecs import reconstruct
from lvdc.compression.layout import N_HEADER_WORDS, BlockHeader, TupleCoding, resolve_t_first, unpack_block
from lvdc.errors import CompressionError
from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.recording import Issue

__all__ = ["DumpResult", "reassemble_dumps"]


@dataclass
class DumpResult:
    t_grr_s: np.ndarray  # float64 sample (tick) times of the reconstructed samples
    id_code: np.ndarray  # uint16
    value: np.ndarray  # float64 engineering value
    raw: np.ndarray  # uint32: the reconstruction rounded to the nearest LSB, as a 26-bit word
    station: np.ndarray  # object: the station that received the block's first header word
    block: np.ndarray  # int64 block number in the dump stream
    #: float64 mission time at which the block's last word was received: the sample's value could
    #: be known only then (docs/dev/trust.md section 3: sample time and receipt time kept apart)
    receipt_t_grr_s: np.ndarray = field(default_factory=lambda: np.empty(0, np.float64))
    #: per block: quantity, codec, coding (TupleCoding.label), samples, tuples, station, verified, copies
    blocks: list[dict] = field(default_factory=list)
    #: per trouble: t_grr_s and t_last_s (the words it covers), kind, detail (:meth:`issue_rows` as rows)
    issues: list[dict] = field(default_factory=list)

    def issue_rows(self) -> list[Issue]:
        """The troubles as issue rows: at no byte of any file (``offset`` -1), the mission time
        of the first word concerned leading the detail."""
        return [Issue(-1, -1, i["kind"], f"t_grr {i['t_grr_s']:.3f} s: {i['detail']}") for i in self.issues]


def _run_ahead(mask: np.ndarray) -> np.ndarray:
    """For each position, how many consecutive True values start there (vectorized)."""
    n = mask.size
    idx = np.arange(n)
    nxt = np.where(~mask, idx, n)  # the next False at or after each position
    nxt = np.minimum.accumulate(nxt[::-1])[::-1] if n else nxt
    return nxt - idx


def _segment(t, w, is_h, require_check: bool):
    """Walk the header candidates in order; returns (accepted, failed) lists."""
    n = t.size
    h_run = _run_ahead(is_h)
    d_run = _run_ahead(~is_h)
    cand = np.flatnonzero(is_h & (h_run >= N_HEADER_WORDS))
    accepted: list[tuple] = []  # (start, end, header, series, lsb values, t_first_s resolved)
    failed: list[dict] = []
    pos = 0
    for p in cand.tolist():
        if p < pos:
            continue  # inside a block already read
        d0 = p + N_HEADER_WORDS
        avail = int(d_run[d0]) if d0 < n else 0

        def fail(kind: str, detail: str, last: int) -> None:
            prev = failed[-1] if failed else None
            if prev is not None and p < prev["start"] + N_HEADER_WORDS:
                # a later start inside the header run of a candidate that failed: the same trouble
                # (extra or lost header words), one row for the words it covers
                if last + 1 > prev["stop"]:
                    prev["stop"], prev["t_last_s"] = last + 1, float(t[last])
                return
            failed.append({"t_grr_s": float(t[p]), "t_last_s": float(t[last]), "kind": kind, "detail": detail,
                           "start": p, "stop": last + 1})

        try:
            hdr = BlockHeader.unpack(w[p:d0])
        except CompressionError as exc:
            fail("dump_header", str(exc), d0 - 1)
            continue
        where = f"block of {hdr.id_code:04o} ({hdr.n_samples} samples)"
        if require_check and not hdr.checked:
            fail("dump_unverified", f"{where} has no check word in a dump of checked blocks: not used", d0 - 1)
            continue
        if hdr.n_data_words > avail:
            fail("dump_incomplete", f"{where} has {avail} of {hdr.n_data_words} data words: not reconstructed",
                 d0 + avail - 1)
            continue
        end = d0 + hdr.n_data_words
        try:
            _, series, _ = unpack_block(w[p:end])  # checks counts, then the check word, before allocating
            lsb_values = reconstruct(series)
        except CompressionError as exc:
            fail("dump_damaged", str(exc), end - 1)
            continue
        try:
            t_first_s = resolve_t_first(series.t_first_s, float(t[p]))
        except CompressionError as exc:
            fail("dump_time", f"{where}: {exc}", end - 1)
            continue
        accepted.append((p, end, hdr, series, lsb_values, t_first_s))
        pos = end
    return accepted, failed


def reassemble_dumps(t_grr_s: np.ndarray, names: np.ndarray, bits: np.ndarray, stations: np.ndarray,
                     d: Dictionary) -> DumpResult:
    """Blocks from dump words (any order; sorted here by mission time) and their reconstructions.

    Parameters
    ----------
    t_grr_s : ndarray of float64
        Mission time (s from GRR) at which each dump word was received.
    names : ndarray of str
        ``"CMPH"`` for a header word, anything else for a data word.
    bits : ndarray of uint32
        The 26-bit data field of each word.
    stations : ndarray of object
        The receiving station of each word.
    d : Dictionary
        Quantities by identification code.
    """
    order = np.argsort(t_grr_s, kind="stable")
    t, nm, w, st = t_grr_s[order], names[order], bits[order].astype(np.int64), stations[order]
    is_h = nm == "CMPH"
    accepted, failed = _segment(t, w, is_h, require_check=True)
    if not any(a[2].checked for a in accepted):
        # no verified block anywhere: a dump in the layout before the check word (read unverified)
        accepted, failed = _segment(t, w, is_h, require_check=False)
    n = t.size
    used = np.zeros(n, dtype=bool)
    for a in accepted:
        used[a[0]:a[1]] = True
    reported = np.zeros(n, dtype=bool)
    for f in failed:
        reported[f["start"]:f["stop"]] = True
    issues = [{k: f[k] for k in ("t_grr_s", "t_last_s", "kind", "detail")} for f in failed]
    # words in no block and under no failed candidate: orphans (a header lost, or extra words)
    loose = ~used & ~reported
    if loose.any():
        edges = np.flatnonzero(np.diff(np.concatenate([[0], loose.view(np.int8), [0]])))
        for a, b in zip(edges[0::2].tolist(), edges[1::2].tolist()):
            nh = int(is_h[a:b].sum())
            issues.append({"t_grr_s": float(t[a]), "t_last_s": float(t[b - 1]), "kind": "dump_orphan",
                           "detail": f"{b - a} dump words ({nh} CMPH, {b - a - nh} CMPD) outside any block "
                                     "(a header lost, or words added)"})
    issues.sort(key=lambda r: r["t_grr_s"])

    out_t, out_id, out_v, out_raw, out_st, out_b, out_rt = [], [], [], [], [], [], []
    blocks: list[dict] = []
    seen: dict[bytes, int] = {}
    for p, end, hdr, series, lsb_values, t_first_s in accepted:
        key = w[p:end].tobytes()
        if key in seen:  # the same block received again: kept once, the first received
            blocks[seen[key]]["copies"] += 1
            continue
        m = d.get(hdr.id_code)
        if m is None:
            issues.append({"t_grr_s": float(t[p]), "t_last_s": float(t[end - 1]), "kind": "dump_unknown_id",
                           "detail": f"block of unknown quantity {hdr.id_code:04o}"})
            continue
        k = len(blocks)
        seen[key] = k
        ticks = t_first_s + np.arange(series.n_samples) * series.period_s
        blocks.append({"block": k, "name": m.name, "id_octal": m.id_octal, "codec": hdr.codec,
                       "coding": TupleCoding.from_header(hdr.value_bits, hdr.flags).label,
                       "n_samples": series.n_samples, "n_tuples": series.n_sent, "t_first_s": t_first_s,
                       "period_s": series.period_s, "station": str(st[p]), "words": int(end - p),
                       "verified": hdr.checked, "copies": 1, "receipt_t_grr_s": float(t[end - 1])})
        rounded = np.rint(lsb_values).astype(np.int64)
        out_t.append(ticks)
        out_id.append(np.full(ticks.size, hdr.id_code, np.uint16))
        out_v.append(lsb_values * m.lsb)
        out_raw.append((rounded & ((1 << 26) - 1)).astype(np.uint32))
        out_st.append(np.full(ticks.size, str(st[p]), dtype=object))
        out_b.append(np.full(ticks.size, k, np.int64))
        out_rt.append(np.full(ticks.size, t[end - 1], np.float64))

    def cat(parts, dtype):
        return np.concatenate(parts) if parts else np.empty(0, dtype)

    return DumpResult(cat(out_t, np.float64), cat(out_id, np.uint16), cat(out_v, np.float64),
                      cat(out_raw, np.uint32), cat(out_st, object), cat(out_b, np.int64),
                      cat(out_rt, np.float64), blocks, issues)
