"""Event rows from the event words of the merged stream (MDD III.J item 6; issue 2).

:class:`EventPairer` pairs each identity word with its time word per pass and turns the time-base
words into an event at each change; :mod:`lvdc.decoders.pipeline` runs one per pass and merges them,
and the archive writes the rows (``lvdc.archive.parquet.events_table``).
"""

from __future__ import annotations

import numpy as np

from lvdc.telemetry.dictionary import Dictionary
from lvdc.telemetry.words import resolve_clock_s

__all__ = ["EVENT_PAIRS", "EventPairer"]

# (time word, identity word, event kind): MDD III.J item (6) and the self-describing words of issue 2
EVENT_PAIRS = (
    ("INTT", "INTW", "interrupt"),
    ("DINT", "DINW", "discrete_in"),
    ("DOUTT", "DOUTW", "discrete_out"),
    ("SST", "SSW", "switch_selector"),
    ("GCVT", "GCVW", "ground_command"),
    ("TBA", "TBAW", "station"),
)


class EventPairer:
    """Event rows from event words, vectorized per batch (MDD III.J item 6).

    Each identity word (INTW, DINW, DOUTW, SSW, GCVW, TBAW) is paired with the latest time word of
    its kind (INTT, …) received before it in the same pass and after the previous identity word of
    that kind; otherwise its event time is NaN. Time bases, telemetered every cycle (TBN and T(I)),
    become an event at each change of TBN in the merged stream.
    """

    def __init__(self, d: Dictionary):
        self.pairs = [(d[t].id_code, d[i].id_code, kind) for t, i, kind in EVENT_PAIRS if t in d and i in d]
        # clock words are sent modulo 32,768 s (docs/FORMAT.md section 4.2): their epoch comes back
        # from the receipt time (lvdc.telemetry.words.resolve_clock_s)
        self.clock = {m.id_code for m in d if m.is_clock}
        self.names = {m.id_code: m.name for m in d}
        self.tbn = d["TBN"].id_code if "TBN" in d else -1
        self.t_i = d["T(I)"].id_code if "T(I)" in d else -1
        self.codes = np.array(sorted({c for p in self.pairs for c in p[:2]} | {self.tbn, self.t_i}), np.int64)
        # a lookup by code (any uint16), not np.isin, which sorted the batch's codes every batch (issue 17)
        self._is_code = np.zeros(1 << 16, bool)
        self._is_code[self.codes[(self.codes >= 0) & (self.codes < 1 << 16)]] = True
        self.carry: dict[tuple[str, int], float] = {}  # (pass, time code) -> unpaired time value
        self.chunks: list[dict] = []
        self.tb: list[tuple] = []

    def add(self, s, pid: str, station: str) -> None:
        ids = s.id_code
        hit = self._is_code[ids] if ids.dtype == np.uint16 else np.isin(ids, self.codes)
        sel = np.flatnonzero(hit)
        if not sel.size:
            return
        sel = sel[np.argsort(s.time_ns[sel], kind="stable")]
        code = s.id_code[sel].astype(np.int64)
        for tc, ic, kind in self.pairs:
            tpos = np.flatnonzero(code == tc)
            ipos = np.flatnonzero(code == ic)
            carry = self.carry.pop((pid, tc), None)
            if ipos.size:
                j = np.searchsorted(tpos, ipos) - 1
                prev_i = np.concatenate(([-1], ipos[:-1]))
                ok = (j >= 0) & (tpos[np.maximum(j, 0)] > prev_i) if tpos.size else np.zeros(ipos.size, bool)
                tev = np.where(ok, s.value[sel][tpos[np.maximum(j, 0)]] if tpos.size else np.nan, np.nan)
                if carry is not None and (not tpos.size or tpos[0] > ipos[0]):
                    tev[0] = carry
                idx = sel[ipos]
                if tc in self.clock:
                    tev = resolve_clock_s(tev, s.t_grr_s[idx])
                self.chunks.append({
                    "time_ns": s.time_ns[idx], "t_grr_s": s.t_grr_s[idx], "t_event_grr_s": tev,
                    "kind": np.full(idx.size, kind), "name": np.full(idx.size, self.names[ic]),
                    "code": s.data_bits[idx].astype(np.int64), "station": np.full(idx.size, station),
                    "pass_id": np.full(idx.size, pid),
                })
            last_i = ipos[-1] if ipos.size else -1
            if tpos.size and tpos[-1] > last_i:
                self.carry[(pid, tc)] = float(s.value[sel][tpos[-1]])
            elif carry is not None and not ipos.size:
                self.carry[(pid, tc)] = carry
        tb = (code == self.tbn) | (code == self.t_i)
        if tb.any():
            idx = sel[tb]
            self.tb.append((s.t_grr_s[idx], s.time_ns[idx], code[tb], s.value[idx], station, pid))

    def merge(self, other: "EventPairer") -> None:
        """Take the rows of another pass's pairer (each pass pairs its own words, on its own thread)."""
        self.chunks += other.chunks
        self.tb += other.tb

    def finish(self) -> list[dict]:
        """Every event row as chunks of parallel arrays (``time_ns``, ``t_grr_s``, ``t_event_grr_s``,
        ``kind``, ``name``, ``code``, ``station``, ``pass_id``), the time-base changes last."""
        if self.tb:
            t = np.concatenate([c[0] for c in self.tb])
            t_ns = np.concatenate([c[1] for c in self.tb])
            code = np.concatenate([c[2] for c in self.tb])
            val = np.concatenate([c[3] for c in self.tb])
            # each row's (station, pass) as a small integer, not a string per row: the time-base
            # words of a 50 M-word archive are a million rows (issue 17: finish and the events
            # table's string columns were most of the serial work after the passes)
            keys = sorted({(c[4], c[5]) for c in self.tb})
            key_of = {k: n for n, k in enumerate(keys)}
            src = np.concatenate([np.full(c[0].size, key_of[(c[4], c[5])], np.int32) for c in self.tb])
            o = np.argsort(t, kind="stable")
            t, t_ns, code, val, src = t[o], t_ns[o], code[o], val[o], src[o]
            isb = code == self.tbn
            bpos = np.flatnonzero(isb)
            bval = val[bpos]
            change = np.concatenate(([True], bval[1:] != bval[:-1])) if bpos.size else np.zeros(0, bool)
            epos = bpos[change]
            ipos = np.flatnonzero(~isb)
            k = np.searchsorted(ipos, epos) - 1
            tev = np.where(k >= 0, val[ipos[np.maximum(k, 0)]] if ipos.size else np.nan, np.nan)
            if self.t_i in self.clock:
                tev = resolve_clock_s(tev, t[epos])
            st = np.array([k[0] for k in keys])[src[epos]]  # the names of the chosen rows only
            pid = np.array([k[1] for k in keys])[src[epos]]
            self.chunks.append({"time_ns": t_ns[epos], "t_grr_s": t[epos], "t_event_grr_s": tev,
                                "kind": np.full(epos.size, "time_base"), "name": np.full(epos.size, "TBN"),
                                "code": val[epos].astype(np.int64), "station": st, "pass_id": pid})
        return self.chunks
