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
the PIO); TASEC, its clock, is read as the word is sent. Clock words (TASEC and the other B15
times from GRR, ``Measurement.is_clock``) are sent modulo 32,768 s, the most a B15 word holds
(``lvdc.telemetry.words.CLOCK_EPOCH_S``; docs/FORMAT.md section 4.2).

Compression (MDD III.M): the buffer that samples the section III.M quantities out of view and
gives the scheduler its dump words is :mod:`lvdc.simulator.compression_buffer`.

Channel effects (``write_recordings``): each station's clock offset, bit errors, and fades and
dropouts near AOS and LOS, seeded. The settings and their defaults are :class:`DownlinkConfig`'s,
the one place the scenario's ``[downlink]`` defaults are written.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
from numba import njit

from lvdc._files import atomic_write_bytes, atomic_write_text
from lvdc.errors import ScenarioError
from lvdc.simulator.compression_buffer import CompressionBuffer, out_of_view_intervals
from lvdc.simulator.stations import Pass, PadFrame, find_passes, load_stations
from lvdc.telemetry.dictionary import Dictionary, default_dictionary
from lvdc.telemetry.recording import DEFAULT_WORD_PERIOD_NS, RecordingHeader, frames_for_words, pack_frames
from lvdc.telemetry.units import QMS_PER_S  # the real-time clock: 1 ms = 4.0635 qms
from lvdc.telemetry.words import WORDS_PER_MINUTE, pack_telemetry_words, wrap_clock_s

__all__ = ["DownlinkConfig", "DownlinkResult", "plan_downlink", "write_recordings", "max_words_in_window",
           "schedule_slots", "NotSent", "QMS_PER_S", "IN_VIEW_ONLY", "SCENARIO_KEYS", "scenario_defaults"]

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
    """The downlink's settings. Its defaults are the scenario's ``[downlink]`` defaults
    (:data:`SCENARIO_KEYS`; the packaged ``sa203.toml`` leaves that section to them)."""

    words_per_minute: int = WORDS_PER_MINUTE  # MDD III.J: "held to around 200 words per minute"; any 60 s window
    elevation_mask_deg: float = 5.0  # facts file section 5: a common MSFN acquisition assumption [E]
    buffer_words: int = 2048  # compression buffer in LVDC memory (docs/downlink.md) [E]
    slots_per_frame: int = 64  # station recording frame size (docs/FORMAT.md)
    word_period_ns: int = DEFAULT_WORD_PERIOD_NS  # the station recording's slot spacing
    launch_epoch_ns: int = -110_192_807_000_000_000  # AS-203 liftoff 1966-07-05 14:53:13 UTC
    grr_before_liftoff_s: float = 5.0  # GRR at launch commit - 5 s; liftoff at commit (MDD III.A)
    station_clock_sigma_ms: float = 2.0  # each station's clock error, seeded [E]
    bit_error_rate: float = 0.0  # channel effects, seeded per recording; off by default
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


#: The DownlinkConfig fields a scenario's ``[downlink]`` section sets (the launch epoch and GRR come
#: from ``[mission]``, the seed from the run).
SCENARIO_KEYS = ("words_per_minute", "elevation_mask_deg", "buffer_words", "slots_per_frame",
                 "station_clock_sigma_ms", "bit_error_rate", "fade_s", "edge_dropout")


def scenario_defaults() -> dict:
    """The scenario's ``[downlink]`` defaults: DownlinkConfig's, key by key (:data:`SCENARIO_KEYS`)."""
    defaults = DownlinkConfig()
    return {key: getattr(defaults, key) for key in SCENARIO_KEYS}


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


@dataclass
class _Slots:
    """What the slot scheduler sent: one entry per slot used, in slot order."""

    n_slots: int
    t_ns: list[int] = field(default_factory=list)  # slot time, ns from GRR
    t_request_s: list[float] = field(default_factory=list)
    name: list[str] = field(default_factory=list)
    value: list[float] = field(default_factory=list)
    source: list[str] = field(default_factory=list)
    block: list[int] = field(default_factory=list)

    def add(self, t_ns: int, t_request_s: float, name: str, value: float, source: str, block: int) -> None:
        self.t_ns.append(t_ns)
        self.t_request_s.append(t_request_s)
        self.name.append(name)
        self.value.append(value)
        self.source.append(source)
        self.block.append(block)


@njit(cache=True, nogil=True)
def _choose(pending: np.ndarray, coast_ok: np.ndarray, all_compete: bool, last_sent: np.ndarray,
            weight: np.ndarray, ts: float) -> int:
    """The periodic quantity a slot at ``ts`` carries: of the pending ones (only those with
    ``coast_ok`` unless ``all_compete``), the one of highest ``(ts - last_sent) * weight``, the
    last of equals (the greatest name); -1 if none competes.

    >>> import numpy as np
    >>> int(_choose(np.array([True, True, False]), np.array([True, False, True]), True,
    ...             np.array([0.0, 0.0, -5.0]), np.ones(3), 1.0))
    1
    """
    best = -np.inf
    j_best = -1
    for j in range(pending.size):
        if pending[j] and (all_compete or coast_ok[j]):
            score = (ts - last_sent[j]) * weight[j]
            if j_best < 0 or score >= best:
                best = score
                j_best = j
    return j_best


_SRC_PERIODIC, _SRC_EVENT, _SRC_CMPH, _SRC_CMPD = 0, 1, 2, 3  # what a slot of _run_slots carries


@njit(cache=True, nogil=True)
def _run_slots(k, n_slots, slot_ns, st, rt, rq, rv, is_event, view, pending, last_sent, latest_t, latest_v,
               inserted, coast_ok, weight, coast_start_s, next_interval_s, buffer_waiting, tasec_j,
               ev_q, o_tns, o_treq, o_src, o_ref, o_val, sup_t, sup_i):
    """Fill slots from ``k`` on (:func:`schedule_slots`' loop, compiled): take in the requests due,
    then carry the oldest event word or the chosen periodic quantity. Returns the first slot the
    compression buffer has a part in (its requests taken in, nothing sent): an out-of-view
    interval ended by it (``next_interval_s``), or it is in view with a dump waiting
    (``buffer_waiting``) and no event word waits; ``n_slots`` when all are filled. ``st`` holds
    the counters between calls (see the caller); the ``o_*`` arrays the slots sent, ``sup_*``
    the values superseded (time of the value, request that superseded it)."""
    i, ev_head, ev_tail, n_pending, n_ins, dump_turn, n_out, n_sup = st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7]
    n_req = rt.size
    while k < n_slots:
        ts_ns = k * slot_ns
        ts = ts_ns / 1e9
        while i < n_req and rt[i] <= ts:
            if is_event[i]:
                ev_q[ev_tail] = i
                ev_tail += 1
            else:
                j = rq[i]
                if pending[j]:
                    sup_t[n_sup] = latest_t[j]
                    sup_i[n_sup] = i
                    n_sup += 1
                else:
                    pending[j] = True
                    n_pending += 1
                    inserted[j] = n_ins
                    n_ins += 1
                latest_t[j] = rt[i]
                latest_v[j] = rv[i]
            i += 1
        if next_interval_s <= ts or (ev_head == ev_tail and view[k] and buffer_waiting
                                     and (dump_turn != 0 or n_pending == 0)):
            break
        if ev_head < ev_tail:
            e = ev_q[ev_head]
            ev_head += 1
            o_tns[n_out], o_treq[n_out], o_src[n_out], o_ref[n_out], o_val[n_out] = ts_ns, rt[e], 1, e, rv[e]
            n_out += 1
            k += 1
            continue
        dump_turn = 1
        if n_pending:
            j = _choose(pending, coast_ok, view[k] or ts < coast_start_s, last_sent, weight, ts)
            if j >= 0:
                pending[j] = False
                n_pending -= 1
                o_tns[n_out], o_treq[n_out], o_src[n_out], o_ref[n_out] = ts_ns, latest_t[j], 0, j
                o_val[n_out] = ts if j == tasec_j else latest_v[j]
                n_out += 1
                last_sent[j] = ts
        k += 1
    st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7] = i, ev_head, ev_tail, n_pending, n_ins, dump_turn, n_out, n_sup
    return k


class NotSent:
    """The values not sent, with their reason, gathered by columns: a four-orbit run has about
    280,000 (most superseded by a newer value before a slot was free), and a Python tuple for each,
    then a DataFrame from the tuples, cost 0.15 s of the demo (issue 17). Rows keep the order in
    which they were added; iterating gives ``(t_grr_s, name, reason)`` tuples."""

    def __init__(self) -> None:
        self._parts: list[tuple[np.ndarray, np.ndarray, str]] = []  # times, names (object), one reason

    def append(self, row: tuple[float, str, str]) -> None:
        t, name, reason = row
        self._parts.append((np.array([float(t)]), np.array([str(name)], dtype=object), reason))

    def extend_columns(self, t: np.ndarray, names: np.ndarray, reason: str) -> None:
        """Rows at times ``t`` (s) of quantities ``names`` (an object array), all for ``reason``."""
        if len(t):
            self._parts.append((np.asarray(t, dtype=float), np.asarray(names, dtype=object), reason))

    def __len__(self) -> int:
        return sum(len(p[0]) for p in self._parts)

    def __iter__(self):
        for t, names, reason in self._parts:
            for tt, nm in zip(t.tolist(), names.tolist()):
                yield (tt, nm, reason)

    def frame(self) -> pd.DataFrame:
        """``t_grr_s``, ``name``, ``reason`` in the order the rows were added."""
        if not self._parts:
            return pd.DataFrame([], columns=["t_grr_s", "name", "reason"])
        reasons = list(dict.fromkeys(p[2] for p in self._parts))
        code = np.concatenate([np.full(len(p[0]), reasons.index(p[2])) for p in self._parts])

        def text(values: np.ndarray) -> pd.Series:  # pandas' str column, by Arrow (pd.array: 10x slower)
            return pa.array(values, pa.large_string()).to_pandas()

        return pd.DataFrame({"t_grr_s": np.concatenate([p[0] for p in self._parts]),
                             "name": text(np.concatenate([p[1] for p in self._parts])),
                             "reason": text(np.array(reasons, dtype=object)[code])})


def schedule_slots(req: pd.DataFrame, d: Dictionary, views: list[tuple[float, float]], coast_start_s: float,
                   t_end_s: float, slot_ns: int, buffer: CompressionBuffer,
                   not_sent: NotSent) -> _Slots:
    """The slot scheduler: fill every slot up to ``t_end_s`` by the precedence of the module
    docstring (event words, every other slot a dump word in view, the longest-waiting periodic
    quantity). ``req`` holds the requests the dictionary knows, sorted by time; values not sent are
    appended to ``not_sent`` with their reason."""
    rt = req["t_grr_s"].to_numpy()
    rv = req["value"].to_numpy()
    # each request's name as a code into its distinct names: per-name work is done once per name,
    # not once per request (~350,000 at four orbits; issue 17)
    rn_code, rn_names = _factorize(req["name"])
    is_event = (req["kind"] == "event").to_numpy(bool) | np.array([n in _EVENT_NAMES for n in rn_names], bool)[rn_code]
    n_slots = int(t_end_s * 1e9 // slot_ns) + 1
    view_lo = np.array([a for a, _ in views]) if views else np.empty(0)
    view_hi = np.array([b for _, b in views]) if views else np.empty(0)

    # each slot's station view, for all slots at once: (in view, end of that view)
    slot_s = np.arange(n_slots, dtype=np.int64) * slot_ns / 1e9
    kv = np.searchsorted(view_lo, slot_s, "right") - 1
    slot_view = (kv >= 0) & (slot_s <= view_hi[np.maximum(kv, 0)]) if view_lo.size else np.zeros(n_slots, bool)
    slot_view_end = view_hi[np.maximum(kv, 0)] if view_lo.size else np.zeros(n_slots)

    out = _Slots(n_slots)
    # The periodic quantities' state as arrays over the dictionary's names in sorted order; ties
    # on the score go to the greatest name, as max() over (score, name) did (:func:`_choose`).
    q_names = sorted(m.name for m in d)
    qid = {n: j for j, n in enumerate(q_names)}
    n_q = len(q_names)
    weight = np.array([0.5 if d[n].rate_hz >= 25 else _WEIGHT.get(d[n].group, 1.0) for n in q_names])
    last_sent = np.full(n_q, -1e9)
    pending = np.zeros(n_q, dtype=bool)  # a value waits (the "latest" of the module docstring)
    latest_t = np.zeros(n_q)
    latest_v = np.zeros(n_q)
    inserted = np.zeros(n_q, dtype=np.int64)  # when each waiting value's name began waiting
    coast_ok = ~np.isin(np.array(q_names, dtype=object), list(IN_VIEW_ONLY))
    rq = np.array([qid[n] for n in rn_names], np.int64)[rn_code] if rt.size else np.zeros(0, np.int64)
    rn_names_o = np.array(rn_names, dtype=object)  # each request's name is rn_names_o[rn_code[i]]
    n_req = rt.size
    # The slots are filled by the compiled :func:`_run_slots` (issue 17: the Python loop was most
    # of the demo's downlink time); it hands a slot back here only when the compression buffer (a
    # Python object) has a part in it: an out-of-view interval ended, or a dump word may be due.
    # Event words wait in a FIFO queue: they are requested in time order, so the heap by (time,
    # arrival) that held them popped them in arrival order.
    st = np.zeros(8, np.int64)  # i, event head, event tail, n pending, n inserted, dump turn, n out, n superseded
    ev_q = np.zeros(n_req, np.int64)
    o_tns = np.zeros(n_slots, np.int64)
    o_treq = np.zeros(n_slots)
    o_src = np.zeros(n_slots, np.int64)  # _SRC_*
    o_ref = np.zeros(n_slots, np.int64)  # quantity (periodic), request (event) or block (dump)
    o_val = np.zeros(n_slots)
    sup_t = np.zeros(n_req)
    sup_i = np.zeros(n_req, np.int64)
    tasec_j = qid.get("TASEC", -1)
    view_l, view_end_l = slot_view.tolist(), slot_view_end.tolist()
    k = 0
    while k < n_slots:
        next_interval_s = buffer.next_interval_end_s
        k = _run_slots(k, n_slots, slot_ns, st, rt, rq, rv, is_event, slot_view, pending, last_sent, latest_t,
                       latest_v, inserted, coast_ok, weight, coast_start_s, next_interval_s, buffer.waiting, tasec_j,
                       ev_q, o_tns, o_treq, o_src, o_ref, o_val, sup_t, sup_i)
        if k >= n_slots:
            break
        # this slot, by the module docstring's precedence, with the buffer
        ts_ns = k * slot_ns
        ts = ts_ns / 1e9
        k += 1
        if next_interval_s <= ts:  # an out-of-view interval ended: its blocks enter the buffer
            buffer.take_intervals_until(ts)
        n = int(st[6])
        if st[1] < st[2]:
            e = int(ev_q[st[1]])
            st[1] += 1
            o_tns[n], o_treq[n], o_src[n], o_ref[n], o_val[n] = ts_ns, rt[e], _SRC_EVENT, e, rv[e]
            st[6] += 1
            continue
        view = view_l[k - 1]
        if view and buffer.waiting and (st[5] or not st[3]):
            word = buffer.next_word(ts, view_end_l[k - 1], slot_ns)
            if word is not None:
                bid, t_ready, name, value = word
                o_tns[n], o_treq[n], o_ref[n], o_val[n] = ts_ns, t_ready, bid, value
                o_src[n] = _SRC_CMPH if name == "CMPH" else _SRC_CMPD
                st[6] += 1
                st[5] = 0
                continue
        st[5] = 1
        if not st[3]:
            continue
        # in coast, the minor-loop diagnostics are telemetered only while a station is in view
        # (AS-206RAM's third orbital group); elsewhere every pending quantity competes
        j = _choose(pending, coast_ok, view or ts < coast_start_s, last_sent, weight, ts)
        if j < 0:
            continue
        pending[j] = False
        st[3] -= 1
        o_tns[n], o_treq[n], o_src[n], o_ref[n] = ts_ns, latest_t[j], _SRC_PERIODIC, j
        o_val[n] = ts if j == tasec_j else latest_v[j]
        st[6] += 1
        last_sent[j] = ts
    i, ev_head, ev_tail, n_out, n_sup = int(st[0]), int(st[1]), int(st[2]), int(st[6]), int(st[7])
    src, ref = o_src[:n_out], o_ref[:n_out]
    name = np.empty(n_out, dtype=object)
    for code, names, of_ref in ((_SRC_PERIODIC, np.array(q_names, dtype=object), None), (_SRC_EVENT, rn_names_o, rn_code)):
        sel = src == code
        name[sel] = (names[ref[sel] if of_ref is None else of_ref[ref[sel]]]) if names.size else []
    name[src == _SRC_CMPH] = "CMPH"
    name[src == _SRC_CMPD] = "CMPD"
    dump = src >= _SRC_CMPH
    out.t_ns = o_tns[:n_out].tolist()
    out.t_request_s = o_treq[:n_out].tolist()
    out.name = name.tolist()
    out.value = o_val[:n_out].tolist()
    out.source = np.where(dump, "compressed", "realtime").tolist()
    out.block = np.where(dump, ref, -1).tolist()
    not_sent.extend_columns(sup_t[:n_sup], rn_names_o[rn_code[sup_i[:n_sup]]],
                            "superseded by a newer value before a slot was free")
    for j in range(i, n_req):  # requested after the last slot
        not_sent.append((float(rt[j]), rn_names[rn_code[j]], "mission ended before a slot was free"))
    for e in ev_q[ev_head:ev_tail].tolist():  # event words still waiting, in their order
        not_sent.append((float(rt[e]), rn_names[rn_code[e]], "mission ended before a slot was free"))
    waiting = np.flatnonzero(pending)
    for j in waiting[np.argsort(inserted[waiting], kind="stable")]:
        not_sent.append((float(latest_t[j]), q_names[j], "mission ended before a slot was free"))
    return out


def _factorize(names: np.ndarray | pd.Series) -> tuple[np.ndarray, list[str]]:
    """``names`` as codes into its distinct names (in order of first appearance), as ``str``.

    >>> _factorize(np.array(["b", "a", "b"], dtype=object))
    (array([0, 1, 0]), ['b', 'a'])
    """
    # a Series is factorized as it is: an Arrow-backed text column by Arrow, without one Python
    # string per row (~350,000 requests at four orbits; issue 17)
    code, distinct = pd.factorize(names if isinstance(names, pd.Series) else np.asarray(names, dtype=object))
    return code.astype(np.int64), [str(n) for n in distinct]


def _encode_sent(slots: _Slots, d: Dictionary) -> tuple[pd.DataFrame, int]:
    """The words sent as a table (t_ns, t_request_s, name, value, source, block, id_code, bits) and
    how many values saturated their word."""
    sent = pd.DataFrame({"t_ns": np.array(slots.t_ns, np.int64), "t_request_s": np.array(slots.t_request_s, float),
                         "name": slots.name, "value": slots.value,
                         "source": slots.source, "block": np.array(slots.block, np.int64)})
    code, names = _factorize(sent["name"])
    ids = np.array([d[n].id_code for n in names], np.int64)[code] if len(sent) else np.empty(0, np.int64)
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
        elif m.is_clock:
            vals = wrap_clock_s(vals)  # B15 s tops out at 32,768 s: clock words go modulo it (FORMAT.md 4.2)
        b, sat = m.encode(vals, saturate=True)
        bits[sel] = b
        saturated += int(sat.sum())
    sent["id_code"] = ids
    sent["bits"] = bits
    return sent, saturated


def plan_downlink(requests: pd.DataFrame, truth: pd.DataFrame, dictionary: Dictionary | None = None,
                  config: DownlinkConfig | None = None, *, frame: PadFrame | None = None,
                  stations=None, passes: list[Pass] | tuple[Pass, ...] | None = None) -> DownlinkResult:
    """Schedule the LVDC's telemetry within the budget and cut it into station passes.

    The slot scheduler (:func:`schedule_slots`) fills the slots; the compression buffer
    (:class:`~lvdc.simulator.compression_buffer.CompressionBuffer`) gives it the dump words.
    ``passes`` are the station passes of the truth trajectory when the caller has them already
    (``SimulationResult.passes``, for this config's elevation mask); without them they are found
    here from ``truth``, ``frame`` and ``stations``.
    """
    cfg = config or DownlinkConfig()
    cfg.validate()
    d = dictionary or default_dictionary()
    frame = frame or PadFrame()
    t_truth = truth["t_grr_s"].to_numpy()
    if passes is None:
        st = stations if stations is not None else load_stations()
        r = truth[["truth_x_eci_m", "truth_y_eci_m", "truth_z_eci_m"]].to_numpy()
        passes = find_passes(frame, st, t_truth, r, cfg.elevation_mask_deg)
    passes = list(passes)
    views = _in_view_intervals(passes)
    t_end = float(t_truth[-1])
    coast_start = float(requests.loc[requests["phase"] == "coast", "t_grr_s"].min()) if (requests["phase"] == "coast").any() else t_end
    buffer = CompressionBuffer(truth, d, out_of_view_intervals(views, coast_start, t_end), cfg.buffer_words)

    req = requests.sort_values("t_grr_s", kind="stable")
    not_sent = NotSent()
    code, distinct = _factorize(req["name"])
    known = np.array([n in d for n in distinct], bool)[code]
    not_sent.extend_columns(req["t_grr_s"].to_numpy()[~known], np.array(distinct, dtype=object)[code[~known]],
                            "not in the telemetry dictionary")
    slots = schedule_slots(req[known], d, views, coast_start, t_end, cfg.slot_ns, buffer, not_sent)
    buffer.close()
    sent, saturated = _encode_sent(slots, d)
    reasons = not_sent.frame()
    st_stats = {
        "slots": slots.n_slots, "words_sent": int(len(sent)),
        "words_sent_realtime": int((sent["source"] == "realtime").sum()) if len(sent) else 0,
        "words_sent_compressed": int((sent["source"] == "compressed").sum()) if len(sent) else 0,
        "max_words_in_60s": max_words_in_window(sent["t_ns"].to_numpy()),
        "mean_words_per_min": float(len(sent) / max(t_end / 60.0, 1e-9)),
        "not_sent_by_reason": reasons["reason"].value_counts().to_dict(),
        "saturated_words": saturated,
        **buffer.stats(),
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
    return DownlinkResult(cfg, passes, sent, reasons, buffer.blocks_table(), buffer.fill_table(), st_stats)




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
        atomic_write_bytes(path, h.pack() + bytes(data))
        paths.append(path)
    passes = [{"station": p.station, "aos_t_grr_s": p.aos_s, "los_t_grr_s": p.los_s,
               "max_elevation_deg": p.max_elevation_deg} for p in result.passes]
    atomic_write_text(out / "passes.json", json.dumps(passes, indent=1) + "\n")
    return paths
