"""The downlink: what the LVDC sent within its budget, and what each ground station recorded.

Inputs are the simulator's telemetry requests (``RUN/telemetry_requests.parquet``: time, mnemonic,
value, kind, phase), its truth trajectory (for station visibility) and its flight-program values
at their source rates (for the section III.M compression). Outputs are the words sent, the words
that could not be sent (each with its reason), the station passes, and one recording per pass.

Scheduler (MDD III.J: "held to around 200 words per minute"). The LVDC telemeters in fixed slots
``60 / budget`` seconds apart (rounded up to a whole number of the station's 4.167 ms word periods),
counted in integer nanoseconds from GRR, so no 60 s window can hold more than ``budget`` words, at
the LVDC or in any recording. Each slot carries, in this order of precedence:

1. the oldest waiting **event** word (time bases, discretes, interrupts, switch selector, ground
   command verification): never dropped, they wait;
2. while a station is in view and a compression dump is waiting, every other slot carries the next
   **compressed-data** word (the rest of the slots stay real-time);
3. the **periodic** quantity whose latest value has waited longest, weighted by its class (time
   words 4, navigation, guidance and gimbals 2, the rest 1, the 25/s fine gimbal angles 0.5). A
   quantity holds only its latest value: an older unsent value is *superseded*, and counted. In
   coast, the minor-loop diagnostics (:data:`IN_VIEW_ONLY`) compete only while a station is in view.

The LVDC sends the current value of a variable when its slot comes (its telemetry reads memory at
the PIO); TASEC, its clock, is read as the word is sent.

Compression (MDD III.M). While no station is in view in coast, each section III.M quantity is
sampled at its source rate and reduced with its dictionary codec and aperture into a compression
buffer of ``buffer_words`` LVDC words (default 2,048: a sixteenth of the 32 k-word LVDC memory, see
docs/downlink.md). Tolerance control (Medlin): before the buffer would overflow, the apertures of
the interval are doubled until the interval's blocks fit what is free, and the aperture used is
recorded per block. Blocks are dumped, whole, over the next passes; a block is started only if the
pass has room for all of it (the LVDC knows its station table).
"""

from __future__ import annotations

import heapq
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from lvdc.compression.codecs import encode
from lvdc.compression.layout import MAX_BLOCK_SAMPLES, N_HEADER_WORDS, best_coding, pack_block
from lvdc.errors import ScenarioError
from lvdc.simulator.stations import Pass, PadFrame, find_passes, load_stations
from lvdc.telemetry.dictionary import Dictionary, default_dictionary
from lvdc.telemetry.recording import DEFAULT_WORD_PERIOD_NS, RecordingHeader, frames_for_words, pack_frames
from lvdc.telemetry.words import pack_telemetry_words

__all__ = ["DownlinkConfig", "DownlinkResult", "plan_downlink", "write_recordings", "max_words_in_window",
           "III_M_QUANTITIES", "QMS_PER_S", "IN_VIEW_ONLY"]

QMS_PER_S = 4063.5  # the real-time clock: 1 ms = 4.0635 qms (sa203-flight-facts.md section 6)
III_M_QUANTITIES = ("XDM", "YDM", "ZDM", "THETX", "THETY", "THETZ", "CHIX", "CHIY", "CHIZ", "XDS", "YDS", "ZDS",
                    "XS", "YS", "ZS", "GX", "GY", "GZ", "ERRP", "ERRY", "ERRR", "APSP", "APSY", "APSR")
_WEIGHT = {"time": 4.0, "navigation": 2.0, "guidance": 2.0, "gimbal": 2.0}
# AS-206RAM orbital telemetry, group (c): words sent only while a ground station is in view
# (sa203-flight-facts.md section 6: "the minor-loop error code, etc.")
IN_VIEW_ONLY = frozenset({"ERRP", "ERRY", "ERRR", "DCHIX", "DCHIY", "DCHIZ", "LAD1", "LAD2", "LAD3", "LAD4", "LAD5"})
# the producer each recording's header names: the module's name when recordings were first written
# (lvdc.telemetry.downlink, before issue 14 moved it here), kept so recordings stay byte-identical
PRODUCER = "lvdc.telemetry.downlink"
_EVENT_NAMES = {"TBN", "T(I)", "INTT", "INTW", "DINT", "DINW", "DOUTT", "DOUTW", "SST", "SSW", "GCVT", "GCVW",
                "TBA", "TBAW"}


@dataclass(frozen=True, slots=True, kw_only=True)
class DownlinkConfig:
    words_per_minute: int = 200  # MDD III.J; the budget holds for any 60 s window
    elevation_mask_deg: float = 5.0
    buffer_words: int = 2048
    slots_per_frame: int = 64
    word_period_ns: int = DEFAULT_WORD_PERIOD_NS  # the station recording's slot spacing
    launch_epoch_ns: int = -110_192_807_000_000_000  # AS-203 liftoff 1966-07-05 14:53:13 UTC
    grr_before_liftoff_s: float = 5.0  # GRR at launch commit - 5 s; liftoff at commit (MDD III.A)
    station_clock_sigma_ms: float = 2.0  # each station's clock error, seeded
    bit_error_rate: float = 0.0  # channel effects, seeded per recording
    fade_s: float = 0.0  # within this long after AOS and before LOS: bit errors x100 and dropouts
    edge_dropout: float = 0.0  # probability that a frame within fade_s of AOS/LOS is lost
    seed: int = 0

    @property
    def slot_ns(self) -> int:
        # a whole number of station word periods, rounded up: the budget's words span >= 60 s, and a
        # station's slot grid keeps their spacing exactly, so no recording sees more than the budget
        per = -(-60_000_000_000 // self.words_per_minute)
        return -(-per // self.word_period_ns) * self.word_period_ns

    @property
    def grr_ns(self) -> int:
        return self.launch_epoch_ns - int(round(self.grr_before_liftoff_s * 1e9))

    def validate(self) -> None:
        if not 1 <= self.words_per_minute <= 14_400:
            raise ScenarioError(f"downlink.words_per_minute must be 1..14400, found {self.words_per_minute}")
        if self.buffer_words < 16:
            raise ScenarioError(f"downlink.buffer_words must be >= 16, found {self.buffer_words}")
        if not 0 <= self.edge_dropout <= 1:
            raise ScenarioError(f"downlink.edge_dropout must be in [0, 1], found {self.edge_dropout}")
        if not 0 <= self.bit_error_rate < 0.5:
            raise ScenarioError(f"downlink.bit_error_rate must be in [0, 0.5), found {self.bit_error_rate}")


@dataclass
class DownlinkResult:
    config: DownlinkConfig
    passes: list[Pass]
    sent: pd.DataFrame  # t_ns (from GRR), name, id_code, bits, value, source, block
    not_sent: pd.DataFrame  # t_grr_s, name, reason
    compression: pd.DataFrame  # one row per compressed block
    buffer_fill: pd.DataFrame  # t_grr_s, words: the buffer after each change
    stats: dict = field(default_factory=dict)


def max_words_in_window(t_ns: np.ndarray, window_ns: int = 60_000_000_000) -> int:
    """Most words in any half-open window [t, t + window) (t sorted or not)."""
    t = np.sort(np.asarray(t_ns, np.int64))
    if not t.size:
        return 0
    j = np.searchsorted(t, t + window_ns, "left")
    return int((j - np.arange(t.size)).max())


def _in_view_intervals(passes: list[Pass]) -> list[tuple[float, float]]:
    iv = sorted((p.aos_s, p.los_s) for p in passes)
    merged: list[list[float]] = []
    for a, b in iv:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def _source_series(truth: pd.DataFrame, d: Dictionary, lo: float, hi: float):
    """The section III.M quantities in [lo, hi) at their source rates, as uniform blocks of raw LSB."""
    t = truth["t_grr_s"].to_numpy()
    per_q = []
    for name in III_M_QUANTITIES:
        if name not in truth.columns or name not in d:
            continue
        m = d[name]
        v = truth[name].to_numpy()
        sel = np.flatnonzero((t >= lo) & (t < hi) & np.isfinite(v))
        if sel.size < 2:
            continue
        raw_bits, _ = m.encode(v[sel], saturate=True)
        raw = raw_bits.astype(np.int64) - ((raw_bits.astype(np.int64) >> 25) << 26)
        ts = t[sel]
        dt = np.diff(ts)
        period = float(np.median(dt))
        cuts = np.flatnonzero(np.abs(dt - period) > 1e-6 * max(period, 1e-9)) + 1  # uniform blocks only
        for part in np.split(np.arange(sel.size), cuts):
            if part.size < 2:
                continue
            # readers refuse a block claiming more samples than its words may hold
            # (layout.MAX_SAMPLES_PER_WORD); blocks of at most MAX_BLOCK_SAMPLES always fit
            for piece in np.array_split(part, -(-part.size // MAX_BLOCK_SAMPLES)):
                per_q.append((name, m, raw[piece], float(ts[piece[0]]), float(ts[part[1]] - ts[part[0]])))
    return per_q


def _compress(per_q, free_words: int, t_ready_s: float):
    """Blocks of one out-of-view interval, the apertures widened until they fit the free buffer.

    Tolerance control (Medlin): all apertures of the interval scale by one factor, doubled until
    the blocks fit; if even the widest (2**16) do not fit, the interval's samples are lost
    (returned as the second value) rather than overwrite what the buffer holds.
    """
    factor = 1
    while True:
        out = []
        for name, m, raw, t0, per in per_q:
            k = int(m.aperture_lsb or 0) * factor
            c = encode(raw, k, m.codec, t_first_s=t0, period_s=per)
            coding = best_coding(c.index, c.value_lsb)
            out.append({"t_ready_s": t_ready_s, "name": name, "id_code": m.id_code,
                        "words": pack_block(c, m.id_code, coding), "n_samples": c.n_samples, "n_sent": c.n_sent,
                        "aperture_lsb": k, "factor": factor, "t_first_s": t0, "period_s": per, "codec": m.codec,
                        "coding": coding.label})
        total = sum(len(b["words"]) for b in out)
        if total <= free_words:
            return out, []
        if factor >= 2**16:
            return [], out
        factor *= 2


def plan_downlink(requests: pd.DataFrame, truth: pd.DataFrame, dictionary: Dictionary | None = None,
                  config: DownlinkConfig | None = None, *, frame: PadFrame | None = None,
                  stations=None) -> DownlinkResult:
    """Schedule the LVDC's telemetry within the budget and cut it into station passes."""
    cfg = config or DownlinkConfig()
    cfg.validate()
    d = dictionary or default_dictionary()
    frame = frame or PadFrame()
    st = stations if stations is not None else load_stations()
    t_truth = truth["t_grr_s"].to_numpy()
    r = truth[["truth_x_eci_m", "truth_y_eci_m", "truth_z_eci_m"]].to_numpy()
    passes = find_passes(frame, st, t_truth, r, cfg.elevation_mask_deg)
    views = _in_view_intervals(passes)
    t_end = float(t_truth[-1])
    coast_start = float(requests.loc[requests["phase"] == "coast", "t_grr_s"].min()) if (requests["phase"] == "coast").any() else t_end
    # out-of-view coast intervals: from coast start (or a LOS) to the next AOS (or the end)
    gaps: list[tuple[float, float]] = []
    cur = coast_start
    for a, b in views:
        if b <= cur:
            continue
        if a > cur:
            gaps.append((cur, a))
        cur = max(cur, b)
    if cur < t_end:
        gaps.append((cur, t_end))
    gap_list = list(gaps)

    req = requests.sort_values("t_grr_s", kind="stable")
    names = req["name"].to_numpy()
    not_sent: list[tuple[float, str, str]] = []
    known = np.array([n in d for n in names])
    for tt, nm in zip(req["t_grr_s"].to_numpy()[~known], names[~known]):
        not_sent.append((float(tt), str(nm), "not in the telemetry dictionary"))
    req = req[known]
    rt = req["t_grr_s"].to_numpy()
    rn = req["name"].to_numpy()
    rv = req["value"].to_numpy()
    is_event = (req["kind"].to_numpy() == "event") | np.isin(rn, list(_EVENT_NAMES))
    slot = cfg.slot_ns
    n_slots = int(t_end * 1e9 // slot) + 1
    view_lo = np.array([a for a, _ in views]) if views else np.empty(0)
    view_hi = np.array([b for _, b in views]) if views else np.empty(0)

    def in_view(ts: float) -> tuple[bool, float]:
        k = np.searchsorted(view_lo, ts, "right") - 1
        if k >= 0 and ts <= view_hi[k]:
            return True, float(view_hi[k])
        return False, 0.0

    sent_t, sent_name, sent_val, sent_src, sent_block, sent_req = [], [], [], [], [], []
    events: list[tuple[float, int, str, float]] = []
    latest: dict[str, tuple[float, float]] = {}  # name -> (t requested, value)
    last_sent: dict[str, float] = {}
    weight = {m.name: (0.5 if m.rate_hz >= 25 else _WEIGHT.get(m.group, 1.0)) for m in d}
    dump: list[tuple[int, int, int]] = []  # (block id, word index, n words): the block being dumped
    ready_blocks: list[int] = []
    blocks: list[dict] = []
    fill_t, fill_w = [0.0], [0]
    buffer_words = 0
    high_water = 0
    gap_iter = iter(gap_list)
    next_gap = next(gap_iter, None)
    overflow_blocks: list[dict] = []
    i = 0
    n_req = rt.size
    seq = 0
    dump_turn = False
    for k in range(n_slots):
        ts_ns = k * slot
        ts = ts_ns / 1e9
        while i < n_req and rt[i] <= ts:
            if is_event[i]:
                heapq.heappush(events, (float(rt[i]), seq, str(rn[i]), float(rv[i])))
                seq += 1
            else:
                prev = latest.get(rn[i])
                if prev is not None:
                    not_sent.append((prev[0], str(rn[i]), "superseded by a newer value before a slot was free"))
                latest[rn[i]] = (float(rt[i]), float(rv[i]))
            i += 1
        while next_gap is not None and next_gap[1] <= ts:  # an interval's blocks enter the buffer at its end
            made, lost = _compress(_source_series(truth, d, next_gap[0], next_gap[1]),
                                   cfg.buffer_words - buffer_words, next_gap[1])
            overflow_blocks += lost
            for b in made:
                b["id"] = len(blocks)
                blocks.append(b)
                ready_blocks.append(b["id"])
                buffer_words += len(b["words"])
            high_water = max(high_water, buffer_words)
            fill_t.append(next_gap[1])
            fill_w.append(buffer_words)
            next_gap = next(gap_iter, None)
        if events:
            et, _, en, ev = heapq.heappop(events)
            sent_req.append(et)
            sent_t.append(ts_ns)
            sent_name.append(en)
            sent_val.append(ev)
            sent_src.append("realtime")
            sent_block.append(-1)
            continue
        view, view_end = in_view(ts)
        if view and (dump or ready_blocks) and (dump_turn or not latest):
            if not dump:
                b = blocks[ready_blocks[0]]
                need_s = 2 * len(b["words"]) * slot / 1e9
                if ts + need_s <= view_end:  # the whole block fits in this pass
                    ready_blocks.pop(0)
                    dump.append((b["id"], 0, len(b["words"])))
            if dump:
                bid, wi, nw = dump[0]
                sent_req.append(blocks[bid]["t_ready_s"])
                sent_t.append(ts_ns)
                sent_name.append("CMPH" if wi < N_HEADER_WORDS else "CMPD")
                sent_val.append(float(blocks[bid]["words"][wi]))
                sent_src.append("compressed")
                sent_block.append(bid)
                buffer_words -= 1
                if wi + 1 == nw:
                    dump.pop(0)
                    fill_t.append(ts)
                    fill_w.append(buffer_words)
                else:
                    dump[0] = (bid, wi + 1, nw)
                dump_turn = False
                continue
        dump_turn = True
        # in coast, the minor-loop diagnostics are telemetered only while a station is in view
        # (AS-206RAM's third orbital group); elsewhere every pending quantity competes
        cands = latest if (view or ts < coast_start) else [n for n in latest if n not in IN_VIEW_ONLY]
        if cands:
            best = max(cands, key=lambda n: ((ts - last_sent.get(n, -1e9)) * weight.get(n, 1.0), n))
            t_req, val = latest.pop(best)
            sent_req.append(t_req)
            sent_t.append(ts_ns)
            sent_name.append(best)
            sent_val.append(ts if best == "TASEC" else val)
            sent_src.append("realtime")
            sent_block.append(-1)
            last_sent[best] = ts
    for j in range(i, n_req):  # requested after the last slot
        not_sent.append((float(rt[j]), str(rn[j]), "mission ended before a slot was free"))
    for en_t, _, en, _ in events:
        not_sent.append((en_t, en, "mission ended before a slot was free"))
    for n, (tq, _) in latest.items():
        not_sent.append((tq, n, "mission ended before a slot was free"))
    # every block taken: in the buffer and dumped, in the buffer and not (yet) dumped, or from an
    # interval whose end the mission never reached (still being sampled at the end)
    pending_ids = set(ready_blocks) | ({dump[0][0]} if dump else set())
    never_buffered = []
    for gap in ([next_gap] if next_gap else []) + list(gap_iter):
        lost_now, _ = _compress(_source_series(truth, d, gap[0], gap[1]), 1 << 30, gap[1])
        never_buffered += lost_now
    dumped_blocks = [b for b in blocks if b["id"] not in pending_ids]
    waiting = [b for b in blocks if b["id"] in pending_ids]
    lost_blocks = waiting + never_buffered + overflow_blocks
    lost_reasons = ([("mission ended before the buffer was dumped", waiting + never_buffered)] +
                    [("buffer full even at the widest aperture", overflow_blocks)])
    sent = pd.DataFrame({"t_ns": np.array(sent_t, np.int64), "t_request_s": np.array(sent_req, float),
                         "name": sent_name, "value": sent_val,
                         "source": sent_src, "block": np.array(sent_block, np.int64)})
    ids = np.array([d[n].id_code for n in sent["name"]], np.int64) if len(sent) else np.empty(0, np.int64)
    bits = np.zeros(len(sent), np.uint32)
    saturated = 0
    for code in np.unique(ids):
        sel = ids == code
        m = d[int(code)]
        vals = sent["value"].to_numpy()[sel]
        if m.name in ("CMPH", "CMPD"):
            bits[sel] = vals.astype(np.uint32)
            continue
        if m.name == "ACCT" or m.encoding == "counter":
            vals = vals * QMS_PER_S  # the simulator gives seconds; the word counts qms, modulo 2**26
        b, sat = m.encode(vals, saturate=True)
        bits[sel] = b
        saturated += int(sat.sum())
    sent["id_code"] = ids
    sent["bits"] = bits
    comp = pd.DataFrame([{k: v for k, v in b.items() if k != "words"} | {"n_words": len(b["words"]), "dumped": True,
                                                                         "lost_reason": ""} for b in dumped_blocks]
                        + [{k: v for k, v in b.items() if k != "words"} | {"n_words": len(b["words"]), "dumped": False,
                                                                           "lost_reason": r}
                           for r, bl in lost_reasons for b in bl])
    reasons = pd.DataFrame(not_sent, columns=["t_grr_s", "name", "reason"])
    st_stats = {
        "slots": n_slots, "words_sent": int(len(sent)),
        "words_sent_realtime": int((sent["source"] == "realtime").sum()) if len(sent) else 0,
        "words_sent_compressed": int((sent["source"] == "compressed").sum()) if len(sent) else 0,
        "max_words_in_60s": max_words_in_window(sent["t_ns"].to_numpy()),
        "mean_words_per_min": float(len(sent) / max(t_end / 60.0, 1e-9)),
        "not_sent_by_reason": reasons["reason"].value_counts().to_dict(),
        "saturated_words": saturated,
        "buffer_words": cfg.buffer_words, "buffer_high_water_words": int(high_water),
        "compressed_samples_taken": int(sum(b["n_samples"] for b in dumped_blocks + lost_blocks)),
        "compressed_samples_dumped": int(sum(b["n_samples"] for b in dumped_blocks)),
        "compressed_samples_lost": int(sum(b["n_samples"] for b in lost_blocks)),
        "compressed_lost_by_reason": {r: int(sum(b["n_samples"] for b in bl)) for r, bl in lost_reasons if bl},
        "compression_intervals": len(gap_list),
        "passes": len(passes),
    }
    # words sent and not sent per flight phase (phases as the requests mark them)
    phases = requests.groupby("phase")["t_grr_s"].agg(["min", "max"]).sort_values("min")
    bounds = phases["min"].to_numpy()
    labels = list(phases.index)
    ph_sent = np.searchsorted(bounds, sent["t_ns"].to_numpy() / 1e9, "right") - 1
    ph_not = np.searchsorted(bounds, reasons["t_grr_s"].to_numpy(), "right") - 1
    st_stats["words_sent_by_phase"] = {labels[k]: int((ph_sent == k).sum()) for k in range(len(labels))}
    # how long words waited for a slot (queued), per phase, and the event words' longest wait
    wait = sent["t_ns"].to_numpy() / 1e9 - sent["t_request_s"].to_numpy()
    st_stats["words_queued_by_phase"] = {
        labels[k]: {"waited": int(((ph_sent == k) & (wait > 1e-9)).sum()),
                    "mean_wait_s": float(wait[ph_sent == k].mean()) if (ph_sent == k).any() else 0.0}
        for k in range(len(labels))}
    ev_sent = sent["name"].isin(list(_EVENT_NAMES)).to_numpy()
    st_stats["event_words_max_wait_s"] = float(wait[ev_sent].max()) if ev_sent.any() else 0.0
    st_stats["values_not_sent_by_phase"] = {labels[k]: int((ph_not == k).sum()) for k in range(len(labels))}
    fill = pd.DataFrame({"t_grr_s": fill_t, "words": fill_w})
    return DownlinkResult(cfg, passes, sent, reasons, comp, fill, st_stats)


def write_recordings(result: DownlinkResult, out_dir: str | Path, dictionary: Dictionary | None = None) -> list[Path]:
    """One recording per station pass: the words sent while the station saw the vehicle."""
    d = dictionary or default_dictionary()
    cfg = result.config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    t = result.sent["t_ns"].to_numpy()
    words = pack_telemetry_words(result.sent["id_code"].to_numpy(), result.sent["bits"].to_numpy())
    paths = []
    counts: dict[str, int] = {}
    for p in result.passes:
        n = counts.get(p.station, 0)
        counts[p.station] = n + 1
        clock_ns = int(round(rng.normal(0.0, cfg.station_clock_sigma_ms) * 1e6))
        lo, hi = int(math.ceil(p.aos_s * 1e9)), int(math.floor(p.los_s * 1e9))
        sel = (t >= lo) & (t <= hi)
        acq = cfg.grr_ns + lo + clock_ns
        h = RecordingHeader(station=p.station, acquisition_ns=acq, dictionary_name=d.name, dictionary_sha256=d.sha256,
                            slots_per_frame=cfg.slots_per_frame, word_period_ns=cfg.word_period_ns,
                            metadata={"mission": "SA-203", "pass": n, "aos_t_grr_s": p.aos_s, "los_t_grr_s": p.los_s,
                                      "max_elevation_deg": p.max_elevation_deg, "grr_utc_ns": cfg.grr_ns,
                                      "station_clock_offset_ns": clock_ns, "bit_error_rate": cfg.bit_error_rate,
                                      "fade_s": cfg.fade_s, "edge_dropout": cfg.edge_dropout,
                                      "producer": PRODUCER})
        counter, times, grid = frames_for_words(h, cfg.grr_ns + t[sel] + clock_ns, words[sel], start_ns=acq,
                                                end_ns=cfg.grr_ns + hi + clock_ns)
        if cfg.edge_dropout > 0 and cfg.fade_s > 0:
            # dropouts near acquisition and loss of signal: whole frames never recorded
            edge_frames = int(cfg.fade_s * 1e9 // h.frame_period_ns)
            k = np.arange(counter.size)
            near = (k < edge_frames) | (k >= counter.size - edge_frames)
            keep = ~(near & (rng.random(counter.size) < cfg.edge_dropout))
            counter, times, grid = counter[keep], times[keep], grid[keep]
        data = bytearray(pack_frames(h, counter, times, grid))
        if cfg.bit_error_rate > 0:
            nbits = len(data) * 8
            flips = np.flatnonzero(rng.random(nbits) < cfg.bit_error_rate)
            if cfg.fade_s > 0:
                frame_s = h.frame_period_ns / 1e9
                fade_bytes = int(cfg.fade_s / frame_s) * h.frame_bytes
                edge = np.r_[np.arange(min(fade_bytes, len(data)) * 8), np.arange(max(0, len(data) - fade_bytes) * 8, nbits)]
                more = edge[rng.random(edge.size) < min(0.49, cfg.bit_error_rate * 100)]
                flips = np.union1d(flips, more)
            for bit in flips.tolist():
                data[bit // 8] ^= 1 << (7 - bit % 8)
        path = out / f"{p.station}-{n:02d}.lvdc"
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(h.pack() + bytes(data))
        tmp.replace(path)
        paths.append(path)
    (out / "passes.json").write_text(json.dumps([{"station": p.station, "aos_t_grr_s": p.aos_s, "los_t_grr_s": p.los_s,
                                                  "max_elevation_deg": p.max_elevation_deg} for p in result.passes],
                                                indent=1) + "\n")
    return paths
