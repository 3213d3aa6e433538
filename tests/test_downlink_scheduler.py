"""The compiled slot scheduler (issue 17) sends what the per-slot Python scheduler it replaced sent.

``_reference`` is that scheduler (lvdc 04bae60, ``downlink.schedule_slots``'s loop: a heap of event
words, a NumPy where/argmax per slot), kept here as the oracle. The compression buffer's part is
covered by tests/test_golden.py (the demo's dumps); here the buffer never has a dump waiting, and
the property runs random requests, station views and coast starts through both.
"""

from __future__ import annotations

import heapq

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from lvdc.simulator.downlink import _EVENT_NAMES, _WEIGHT, IN_VIEW_ONLY, NotSent, _Slots, schedule_slots
from lvdc.telemetry.dictionary import default_dictionary

D = default_dictionary()
SLOT_NS = 300_000_000
# a few names of each kind: periodic of every weight class, TASEC (sent as its slot's time), the
# in-view-only diagnostics, and event words
NAMES = ["TASEC", "TB", "XS", "CHIX", "FINEX", "ALT", "ERRP", "LAD1", "TBN", "T(I)", "SST", "SSW"]


class _NoDumps:
    """A compression buffer with nothing to dump and no interval to take in."""

    waiting = False
    next_interval_end_s = float("inf")

    def take_intervals_until(self, t_s: float) -> None:
        pass


def _reference(req, d, views, coast_start_s, t_end_s, slot_ns, not_sent):
    rt = req["t_grr_s"].to_numpy()
    rn = req["name"].to_numpy()
    rv = req["value"].to_numpy()
    is_event = (req["kind"].to_numpy() == "event") | np.isin(rn, list(_EVENT_NAMES))
    n_slots = int(t_end_s * 1e9 // slot_ns) + 1
    view_lo = np.array([a for a, _ in views]) if views else np.empty(0)
    view_hi = np.array([b for _, b in views]) if views else np.empty(0)
    slot_s = np.arange(n_slots, dtype=np.int64) * slot_ns / 1e9
    kv = np.searchsorted(view_lo, slot_s, "right") - 1
    slot_view = (kv >= 0) & (slot_s <= view_hi[np.maximum(kv, 0)]) if view_lo.size else np.zeros(n_slots, bool)
    out = _Slots(n_slots)
    events = []
    q_names = sorted(m.name for m in d)
    qid = {n: j for j, n in enumerate(q_names)}
    n_q = len(q_names)
    weight = np.array([0.5 if d[n].rate_hz >= 25 else _WEIGHT.get(d[n].group, 1.0) for n in q_names])
    last_sent = np.full(n_q, -1e9)
    pending = np.zeros(n_q, dtype=bool)
    n_pending = 0
    latest_t = np.zeros(n_q)
    latest_v = np.zeros(n_q)
    inserted = np.zeros(n_q, dtype=np.int64)
    coast_ok = ~np.isin(np.array(q_names, dtype=object), list(IN_VIEW_ONLY))
    rq = np.array([qid[str(n)] for n in rn], dtype=np.int64)
    minus_inf = np.full(n_q, -np.inf)
    i = seq = n_ins = 0
    for k in range(n_slots):
        ts_ns = k * slot_ns
        ts = ts_ns / 1e9
        while i < rt.size and rt[i] <= ts:
            if is_event[i]:
                heapq.heappush(events, (float(rt[i]), seq, str(rn[i]), float(rv[i])))
                seq += 1
            else:
                j = rq[i]
                if pending[j]:
                    not_sent.append((float(latest_t[j]), str(rn[i]), "superseded by a newer value before a slot was free"))
                else:
                    pending[j] = True
                    n_pending += 1
                    inserted[j] = n_ins
                    n_ins += 1
                latest_t[j] = float(rt[i])
                latest_v[j] = float(rv[i])
            i += 1
        if events:
            et, _, en, ev = heapq.heappop(events)
            out.add(ts_ns, et, en, ev, "realtime", -1)
            continue
        view = bool(slot_view[k])
        if not n_pending:
            continue
        cand = pending if (view or ts < coast_start_s) else pending & coast_ok
        score = np.where(cand, (ts - last_sent) * weight, minus_inf)
        j = n_q - 1 - int(np.argmax(score[::-1]))
        if not cand[j]:
            continue
        best = q_names[j]
        pending[j] = False
        n_pending -= 1
        out.add(ts_ns, float(latest_t[j]), best, ts if best == "TASEC" else float(latest_v[j]), "realtime", -1)
        last_sent[j] = ts
    for j in range(i, rt.size):
        not_sent.append((float(rt[j]), str(rn[j]), "mission ended before a slot was free"))
    for en_t, _, en, _ in events:
        not_sent.append((en_t, en, "mission ended before a slot was free"))
    waiting = np.flatnonzero(pending)
    for j in waiting[np.argsort(inserted[waiting], kind="stable")]:
        not_sent.append((float(latest_t[j]), q_names[j], "mission ended before a slot was free"))
    return out


@st.composite
def _cases(draw):
    t_end_s = draw(st.floats(1.0, 60.0))
    n = draw(st.integers(0, 120))
    # times on a coarse grid, so that several requests share a slot and values are superseded
    t = sorted(draw(st.lists(st.integers(0, int(t_end_s * 20) + 20), min_size=n, max_size=n)))
    names = draw(st.lists(st.sampled_from(NAMES), min_size=n, max_size=n))
    values = draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n))
    req = pd.DataFrame({"t_grr_s": np.array(t, float) / 20.0, "name": names, "value": np.array(values, float),
                        "kind": ["event" if nm in _EVENT_NAMES else "periodic" for nm in names]})
    cuts = sorted(draw(st.lists(st.floats(0.0, t_end_s), max_size=4)))
    views = [(cuts[k], cuts[k + 1]) for k in range(0, len(cuts) - 1, 2)]
    return req, views, draw(st.floats(0.0, t_end_s)), t_end_s


@settings(max_examples=150, deadline=None)
@given(_cases())
def test_compiled_scheduler_sends_what_the_python_one_sent(case):
    req, views, coast_start_s, t_end_s = case
    ref_not_sent: list = []
    ref = _reference(req, D, views, coast_start_s, t_end_s, SLOT_NS, ref_not_sent)
    not_sent = NotSent()
    got = schedule_slots(req, D, views, coast_start_s, t_end_s, SLOT_NS, _NoDumps(), not_sent)
    for field in ("n_slots", "t_ns", "t_request_s", "name", "value", "source", "block"):
        assert getattr(got, field) == getattr(ref, field), field

    # event words still waiting at the end: the heap listed them in its internal order, the
    # compiled scheduler in their time order (the same set)
    def split(rows):
        events = [r for r in rows if r[1] in _EVENT_NAMES and r[2].startswith("mission ended")]
        return [r for r in rows if r not in events], sorted(events)

    assert split(list(not_sent)) == split(ref_not_sent)
    frame = not_sent.frame()  # the table plan_downlink writes: the same rows, in order
    assert list(frame.itertuples(index=False, name=None)) == list(not_sent)


def test_event_words_keep_precedence_and_order_over_periodic_ones():
    # two event words and a periodic value due at once: the events go first, oldest first
    req = pd.DataFrame({"t_grr_s": [0.0, 0.0, 0.0], "name": ["TBN", "XS", "T(I)"], "value": [4.0, 1.0, 2.0],
                        "kind": ["event", "periodic", "event"]})
    not_sent = NotSent()
    got = schedule_slots(req, D, [], 0.0, 1.0, SLOT_NS, _NoDumps(), not_sent)
    assert got.name == ["TBN", "T(I)", "XS"]
    assert got.t_ns == [0, SLOT_NS, 2 * SLOT_NS]
    assert list(not_sent) == [] and len(not_sent) == 0
