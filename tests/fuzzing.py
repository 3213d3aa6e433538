"""A seeded mutation campaign over station recordings, through the library API (issue 12).

One small synthetic pass (TASEC every 0.5 s, navigation words, and a compression dump of three
checked blocks) is written once; each mutant applies one to three mutations to its bytes and is
decoded in memory with :func:`lvdc.decoders.pipeline.decode` (``lvdc.decode``). For every mutant the
campaign checks what issue 12 asks of the decoder:

- **no crash**: only a :class:`~lvdc.errors.RecordingError` is allowed, and only when the header
  itself was damaged;
- **bounded allocation**: the tracemalloc peak stays under a bound set by the file's size;
- **undamaged frames decoded identically**: every sample of an original frame that no mutation
  touched is found again, with the same code and bits at the same receipt time;
- **nothing invented**: every sample the mutant yields is a word of the original at its own time,
  except in frames a mutation rewrote with valid parity and CRC (crafted words), which are what the
  station recorded;
- **dumps**: every compressed block none of whose words was touched is reconstructed identically;
- **accounting**: bytes and words reconcile (docs/archive.md, "Manifest reconciliation").

``tests/test_fuzz_campaign.py`` runs 2,000 mutants in CI; ``bench/fuzz_campaign.py`` runs 20,000.
"""

from __future__ import annotations

import json
import struct
import tempfile
import time
import tracemalloc
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lvdc.compression import encode
from lvdc.compression.layout import pack_block
from lvdc.decoders.pipeline import decode
from lvdc.errors import RecordingError
from lvdc.telemetry.dictionary import default_dictionary
from lvdc.telemetry.recording import RecordingHeader, frame_size, write_recording
from lvdc.telemetry.words import bits_from_raw, encode_values, pack_telemetry_words

D = default_dictionary()
GRR_NS = -110_000_000 * 1_000_000_000 + 123_456_789  # mid-1966, negative ns as AS-203's epoch is
CLOCK_OFFSET_NS = 1_500_000  # the station clock runs 1.5 ms ahead
T0_GRR_S = 1000.0
DURATION_S = 30.0
KINDS = ("flip", "cut", "insert", "delete", "duplicate_frame", "swap_frames", "crafted_word", "crafted_dump_header",
         "crafted_header", "zero_run")
# allowed tracemalloc peak: the clean decode's own (its fixed tables and buffers) with a margin,
# plus a multiple of the mutant's size; the unbounded allocations issue 12 found were 10^4-10^5 times it
PEAK_MARGIN = 1.25
PEAK_PER_FILE_BYTE = 64


def _dump_words(rng) -> tuple[np.ndarray, np.ndarray]:
    """(id codes, data bits) of three checked compressed blocks, as the downlink sends them."""
    ids, bits = [], []
    for k, name in enumerate(("XS", "THETY", "ERRP")):
        x = np.cumsum(rng.integers(-30, 31, 150))
        c = encode(x, 2, ("zop", "fop", "foi")[k], t_first_s=400.0 + 100.0 * k, period_s=0.5)
        w = pack_block(c, D[name].id_code)
        ids.append(np.r_[np.full(6, D["CMPH"].id_code), np.full(w.size - 6, D["CMPD"].id_code)])
        bits.append(w)
    return np.concatenate(ids).astype(np.uint16), np.concatenate(bits).astype(np.uint32)


def base_recording(seed: int = 0) -> tuple[bytes, RecordingHeader]:
    """The campaign's clean pass: header bytes and frames, as one byte string."""
    rng = np.random.default_rng(seed)
    t_tasec = T0_GRR_S + np.arange(0, DURATION_S, 0.5)
    t_nav = T0_GRR_S + 0.1 + np.arange(0, DURATION_S, 1.0)
    parts = [(t_tasec, "TASEC", t_tasec)]
    for k, name in enumerate(("XS", "YS", "XDS")):
        parts.append((t_nav + 0.01 * k, name, 1e3 * (k + 1) + 50.0 * np.arange(t_nav.size)))
    t = np.concatenate([p[0] for p in parts])
    ids = np.concatenate([np.full(p[0].size, D[p[1]].id_code) for p in parts]).astype(np.uint16)
    bits = np.concatenate([bits_from_raw(encode_values(p[2], D[p[1]].binary_scale)[0]) for p in parts]).astype(np.uint32)
    dump_ids, dump_bits = _dump_words(rng)
    t_dump = T0_GRR_S + 3.0 + 0.05 * np.arange(dump_ids.size)
    t = np.r_[t, t_dump]
    ids, bits = np.r_[ids, dump_ids], np.r_[bits, dump_bits]
    t_ns = GRR_NS + CLOCK_OFFSET_NS + np.rint(t * 1e9).astype(np.int64)
    start = GRR_NS + CLOCK_OFFSET_NS + int(T0_GRR_S * 1e9) - 50_000_000
    h = RecordingHeader(station="BDA", acquisition_ns=start, dictionary_name=D.name, dictionary_sha256=D.sha256,
                        metadata={"mission": "SA-203", "grr_utc_ns": GRR_NS, "producer": "tests/fuzzing.py"})
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "base.lvdc"
        write_recording(p, h, t_ns, pack_telemetry_words(ids, bits), start_ns=start)
        return p.read_bytes(), h


def _frame_crc(frame: bytearray) -> None:
    frame[-4:] = struct.pack(">I", zlib.crc32(bytes(frame[4:-4])))


def _crafted_header(rng, h: RecordingHeader) -> bytes:
    """A header with a valid CRC and odd fields (deep nesting, not an object, huge numbers, odd names)."""
    choice = int(rng.integers(6))
    meta: object
    if choice == 0:
        meta = {"mission": "SA-203", "grr_utc_ns": int(rng.integers(-2**62, 2**62)) * 8}
    elif choice == 1:
        meta = {"grr_utc_ns": "soon", "mission": "../../etc"}
    elif choice == 2:
        depth = int(rng.integers(100, 3000))
        meta = None  # written as text below: deeper than json.dumps itself can go
        nested = ('{"x": ' * depth + '{"a": 1}' + "}" * depth).encode()
    elif choice == 3:
        meta = [1, 2, 3]
    elif choice == 4:
        meta = {"mission": "x" * 300, "pass": -1, "grr_utc_ns": 2**70}
    else:
        meta = {"grr_utc_ns": 1.5e300}
    # ordinary JSON spacing, as another producer would write it
    raw = nested if choice == 2 else json.dumps(meta).encode()
    st = [b"BDA ", b"../ ", b"a/b ", b"\x00\x01  ", b"CYI "][int(rng.integers(5))]
    name = h.dictionary_name.encode()
    fixed = struct.Struct(">8sHI4sqHI")
    length = fixed.size + 1 + len(name) + 32 + 4 + len(raw) + 4
    body = (fixed.pack(b"\x8aLVDC\r\n\x1a", 1, length, st, h.acquisition_ns, h.slots_per_frame, h.word_period_ns)
            + bytes([len(name)]) + name + bytes.fromhex(h.dictionary_sha256) + struct.pack(">I", len(raw)) + raw)
    return body + struct.pack(">I", zlib.crc32(body))


@dataclass
class Mutant:
    data: bytes
    kinds: list[str]
    header_touched: bool = False
    touched: set[int] = field(default_factory=set)  # original frame indices a mutation touched
    crafted: set[int] = field(default_factory=set)  # frames rewritten with valid words and CRC
    cut_from: int | None = None  # frames from this index on are gone


def mutate(base: bytes, h: RecordingHeader, rng) -> Mutant:
    """One to three mutations, each in a frame of its own (so two never meet in one word)."""
    hl = len(h.pack())
    fb = frame_size(h.slots_per_frame)
    n_frames = (len(base) - hl) // fb
    frames = [bytearray(base[hl + k * fb: hl + (k + 1) * fb]) for k in range(n_frames)]
    head = base[:hl]
    m = Mutant(b"", [])
    n_mut = int(rng.integers(1, 4))
    targets = rng.permutation(n_frames)[:n_mut].tolist()
    edits: list[tuple[str, int, object]] = []  # byte-level edits applied after the frame-level ones
    for target in targets:
        kind = KINDS[int(rng.integers(len(KINDS)))]
        m.kinds.append(kind)
        if kind == "flip":
            pos = int(rng.integers(fb))
            frames[target][pos] ^= 1 << int(rng.integers(8))
            m.touched.add(target)
        elif kind == "zero_run":
            a = int(rng.integers(fb))
            b = min(fb, a + int(rng.integers(1, 40)))
            frames[target][a:b] = bytes(b - a)
            m.touched.add(target)
        elif kind == "crafted_word":
            slot = int(rng.integers(h.slots_per_frame))
            code = D[("CMPH", "CMPD", "TASEC", "XS")[int(rng.integers(4))]].id_code
            w = int(pack_telemetry_words(np.array([code]), np.array([int(rng.integers(1 << 26))]))[0])
            frames[target][16 + 5 * slot: 21 + 5 * slot] = w.to_bytes(5, "big")
            _frame_crc(frames[target])
            m.touched.add(target)
            m.crafted.add(target)
        elif kind == "crafted_dump_header":
            # six CMPH words with random fields: a header claiming anything at all
            s0 = int(rng.integers(h.slots_per_frame - 6))
            words = pack_telemetry_words(np.full(6, D["CMPH"].id_code), rng.integers(1 << 26, size=6))
            for j, w in enumerate(words.tolist()):
                frames[target][16 + 5 * (s0 + j): 21 + 5 * (s0 + j)] = int(w).to_bytes(5, "big")
            _frame_crc(frames[target])
            m.touched.add(target)
            m.crafted.add(target)
        else:
            edits.append((kind, target, None))
    if any(k == "crafted_header" for k, _, _ in edits):
        head = _crafted_header(rng, h)
        m.header_touched = True
    order = list(range(n_frames))
    for kind, target, _ in edits:
        if kind == "swap_frames" and target + 1 < n_frames:
            i = order.index(target)
            j = order.index(target + 1)
            order[i], order[j] = order[j], order[i]
    chunks: list[bytes] = []
    for k in order:
        chunks.append(bytes(frames[k]))
        if any(kind == "duplicate_frame" and t == k for kind, t, _ in edits):
            chunks.append(bytes(frames[k]))
    offsets = np.cumsum([0] + [len(c) for c in chunks])
    frame_at = [k for k in order for _ in range(2 if any(kd == "duplicate_frame" and t == k for kd, t, _ in edits)
                                                else 1)]
    data = bytearray(head + b"".join(chunks))
    base_off = len(head)
    # byte edits that shift what follows: applied last, from the end backwards
    shift_edits = sorted(((t, kd) for kd, t, _ in edits if kd in ("insert", "delete", "cut")),
                         key=lambda e: -e[0])
    limit = len(data)  # where the edit applied before this one begins: below it, offsets are the original's
    for t, kd in shift_edits:
        j = frame_at.index(t)
        a = base_off + int(offsets[j])
        pos = min(a + int(rng.integers(fb)), limit)
        if kd == "insert":
            data[pos:pos] = rng.integers(256, size=int(rng.integers(1, 400)), dtype=np.uint8).tobytes()
            m.touched.add(t)
        elif kd == "delete":
            # never into the bytes an edit above has already moved: the touched frames stay exact
            n = min(int(rng.integers(1, 2 * fb)), limit - pos)
            data[pos:pos + n] = b""
            end = pos + n - base_off
            for jj, k in enumerate(frame_at):
                if offsets[jj] < end and offsets[jj + 1] > pos - base_off:
                    m.touched.add(k)
        else:  # cut: everything from pos on is gone
            del data[pos:]
            m.cut_from = t
            for jj, k in enumerate(frame_at):
                if offsets[jj + 1] > pos - base_off:
                    m.touched.add(k)
        limit = pos
    m.data = bytes(data)
    return m


@dataclass
class Reference:
    """What the clean decode of the base holds, keyed by raw receipt time (ns, station clock)."""

    words: dict[int, tuple[int, int]]  # receipt ns -> (id code, data bits)
    frame_of: dict[int, int]  # receipt ns -> original frame index
    start_ns: int  # time tag of frame 0
    frame_period_ns: int
    peak_bytes: int  # tracemalloc peak of the clean decode
    blocks: dict[tuple, tuple[int, ...]]  # (name, t_first_s, n_samples) -> (first frame, last frame)
    block_values: dict[tuple, np.ndarray]


def _keyed(r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = r.samples
    off = {p.pass_id: p.clock_offset_ns for p in r.passes}
    raw_t = s["receipt_ns"] + np.array([off[p] for p in s["pass_id"].tolist()], np.int64)
    return raw_t, s["id_code"], s["data_bits"]


def reference(base: bytes, h: RecordingHeader, tmp: Path) -> Reference:
    p = tmp / "clean.lvdc"
    p.write_bytes(base)
    decode([p], workers=1)  # once to load what a first decode loads (dictionary, kernels)
    tracemalloc.start()
    r = decode([p], workers=1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    raw_t, ids, bits = _keyed(r)
    frame_period = h.frame_period_ns
    start = int(np.frombuffer(base[len(h.pack()) + 8: len(h.pack()) + 16], ">i8")[0])
    frame_of = {int(t): int((int(t) - start) // frame_period) for t in raw_t.tolist()}
    words = {int(t): (int(i), int(b)) for t, i, b in zip(raw_t.tolist(), ids.tolist(), bits.tolist())}
    blocks, values = {}, {}
    dump_t = {}
    sel = np.isin(ids, [D["CMPH"].id_code, D["CMPD"].id_code])
    for t in raw_t[sel].tolist():
        dump_t[int(t)] = frame_of[int(t)]
    times = np.array(sorted(dump_t))
    k0 = 0
    for b in r.dumps.blocks:
        key = (b["name"], round(b["t_first_s"], 6), b["n_samples"])
        frames = [dump_t[int(t)] for t in times[k0:k0 + b["words"]].tolist()]
        blocks[key] = (min(frames), max(frames))
        values[key] = r.dumps.value[r.dumps.block == b["block"]]
        k0 += b["words"]
    assert len(blocks) == 3 and not r.issues, "the campaign's base must decode clean"
    return Reference(words, frame_of, start, frame_period, peak, blocks, values)


@dataclass
class CampaignResult:
    mutants: int = 0
    crashes: list[str] = field(default_factory=list)
    over_allocation: list[str] = field(default_factory=list)
    lost_frames: list[str] = field(default_factory=list)  # untouched frames not decoded identically
    invented: list[str] = field(default_factory=list)
    blocks_broken: list[str] = field(default_factory=list)  # untouched blocks changed or lost
    not_reconciled: list[str] = field(default_factory=list)
    unreadable_header: int = 0
    kinds: Counter = field(default_factory=Counter)
    untouched_frames_checked: int = 0
    untouched_blocks_checked: int = 0
    max_peak_ratio: float = 0.0
    seconds: float = 0.0

    @property
    def failures(self) -> int:
        return (len(self.crashes) + len(self.over_allocation) + len(self.lost_frames) + len(self.invented)
                + len(self.blocks_broken) + len(self.not_reconciled))

    def summary(self) -> dict:
        return {"mutants": self.mutants, "failures": self.failures, "crashes": len(self.crashes),
                "over_allocation": len(self.over_allocation), "lost_frames": len(self.lost_frames),
                "invented": len(self.invented), "blocks_broken": len(self.blocks_broken),
                "not_reconciled": len(self.not_reconciled), "unreadable_header": self.unreadable_header,
                "untouched_frames_checked": self.untouched_frames_checked,
                "untouched_blocks_checked": self.untouched_blocks_checked,
                "max_peak_over_bound": round(self.max_peak_ratio, 3), "seconds": round(self.seconds, 1),
                "mutations": dict(sorted(self.kinds.items())),
                "examples": (self.crashes + self.over_allocation + self.lost_frames + self.invented
                             + self.blocks_broken + self.not_reconciled)[:5]}


def _check(m: Mutant, r, ref: Reference, res: CampaignResult, tag: str, size: int) -> None:
    for p in r.passes:
        st = p.stats
        if st["header_bytes"] + st["bytes_in_frames"] + st["bytes_unframed"] != st["bytes_read"] or \
                st["bytes_read"] != size:
            res.not_reconciled.append(f"{tag}: bytes {st}")
        if p.words_read != p.words + p.quarantined + p.duplicates_dropped + p.words_in_duplicate_frames:
            res.not_reconciled.append(f"{tag}: words {p.words_read} != {p.words}+{p.quarantined}+"
                                      f"{p.duplicates_dropped}+{p.words_in_duplicate_frames}")
    raw_t, ids, bits = _keyed(r)
    got = {}
    for t, i, b in zip(raw_t.tolist(), ids.tolist(), bits.tolist()):
        if t in got and got[t] != (i, b):
            res.invented.append(f"{tag}: two different words at receipt {t}")
        got[t] = (i, b)
    for t, w in got.items():
        f = (t - ref.start_ns) // ref.frame_period_ns
        if f in m.crafted:
            continue
        if ref.words.get(t) != w:
            res.invented.append(f"{tag}: sample {w} at receipt {t} (original {ref.words.get(t)}, frame {f})")
            return
    lost = [t for t, w in ref.words.items() if ref.frame_of[t] not in m.touched and got.get(t) != w]
    n_untouched = len({ref.frame_of[t] for t in ref.words if ref.frame_of[t] not in m.touched})
    res.untouched_frames_checked += n_untouched
    if lost:
        res.lost_frames.append(f"{tag}: {len(lost)} words of untouched frames lost (e.g. frame "
                               f"{ref.frame_of[lost[0]]})")
    got_blocks = {(b["name"], round(b["t_first_s"], 6), b["n_samples"]): b["block"] for b in r.dumps.blocks}
    for key, (f0, f1) in ref.blocks.items():
        if any(f0 <= f <= f1 for f in m.touched):
            continue
        res.untouched_blocks_checked += 1
        k = got_blocks.get(key)
        if k is None or not np.array_equal(r.dumps.value[r.dumps.block == k], ref.block_values[key]):
            res.blocks_broken.append(f"{tag}: untouched block {key} {'lost' if k is None else 'changed'}")


def run_campaign(n_mutants: int, seed: int = 2026) -> CampaignResult:
    """Decode ``n_mutants`` seeded mutants of the base pass and check each (see the module docstring)."""
    res = CampaignResult()
    base, h = base_recording(seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        ref = reference(base, h, tmp)
        path = tmp / "mutant.lvdc"
        for k in range(n_mutants):
            m = mutate(base, h, rng)
            res.kinds.update(m.kinds)
            tag = f"mutant {k} ({'+'.join(m.kinds)})"
            path.write_bytes(m.data)
            bound = int(PEAK_MARGIN * ref.peak_bytes) + PEAK_PER_FILE_BYTE * len(m.data)
            tracemalloc.start()
            try:
                r = decode([path], workers=1)
            except RecordingError as exc:
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
                if m.header_touched:
                    res.unreadable_header += 1
                else:
                    res.crashes.append(f"{tag}: {type(exc).__name__}: {exc}")
                continue
            except Exception as exc:  # noqa: BLE001 - any other exception is what the campaign looks for
                tracemalloc.stop()
                res.crashes.append(f"{tag}: {type(exc).__name__}: {exc}")
                continue
            else:
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
            finally:
                res.mutants += 1
            res.max_peak_ratio = max(res.max_peak_ratio, peak / bound)
            if peak > bound:
                res.over_allocation.append(f"{tag}: peak {peak} bytes > bound {bound}")
            if m.header_touched:
                continue  # a crafted header may rename the station or change the epoch: counted, not compared
            _check(m, r, ref, res, tag, len(m.data))
    res.seconds = time.perf_counter() - t0
    return res
