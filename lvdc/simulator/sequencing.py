"""Flight sequencing: time bases, the switch-selector routine, interrupts, discretes, ground commands.

The SA-203 MDD (seed 000) section III.H-III.J asks for: time bases TB0 (GRR) to TB4 (S-IVB cutoff);
one basic routine that issues every switch-selector output at its time in its time base (the
sequence table, ``data/switch_selector.csv``, adapted from the SA-201 list of appendix B); routines
that recognize each interrupt of table 1 and each discrete input of table 2 (``data/interrupts.csv``,
``data/discretes.csv``) and act only on the applicable ones in their windows; ground commands
through the command receiver interrupt; and the times of all of it in the telemetry (III.J item 6).

:class:`Sequencer` keeps the time bases and the queue of pending outputs and actions, and records
every event; ``run.py`` decides when a signal reaches the LVDC and what an output does to the
vehicle. The event words and their bit layouts are in docs/sequencing.md.
"""

from __future__ import annotations

import csv
import dataclasses
import heapq
import io
from importlib import resources

import pyarrow as pa

__all__ = ["Event", "Sequencer", "SwitchSelectorOutput", "InterruptLine", "DiscreteLine",
           "switch_selector_table", "interrupt_table", "discrete_table", "SWITCH_SELECTOR_CHANNELS",
           "STAGE_CODES", "ssw_word", "gcvw_word", "emr_word", "EVENT_WORDS", "EVENTS_SCHEMA"]

STAGE_CODES = {"IU": 0, "S-IB": 1, "S-IVB": 3}  # NASSP's stage numbering (facts section 2) [N]
READBACK_CODES = {"verified": 0, "verified after complement retry": 1, "readback failed": 2}
GUIDANCE_TIME_BASE = -1  # table rows issued by a routine (IGM, TV sequence, ullaging stop)

# kind -> (time word, identity word) in the telemetry dictionary (group "event")
EVENT_WORDS = {
    "time_base": ("T(I)", "TBN"),
    "interrupt": ("INTT", "INTW"),
    "discrete_in": ("DINT", "DINW"),
    "discrete_out": ("DOUTT", "DOUTW"),
    "switch_selector": ("SST", "SSW"),
    "ground_command": ("GCVT", "GCVW"),
}

# Ground command codes carried in GCVW bits 0-5, and verification status codes (bits 6-8)
GC_CODES = {"tv_update": 1, "lh2_ullage_stop": 2, "unknown": 63}
GC_STATUS = {"applied, verified": 0, "refused: update limit reached": 1,
             "refused: command word failed its check": 2, "refused: not in orbit": 3,
             "applied": 4}


def _rows(name: str) -> list[dict]:
    text = resources.files("lvdc.simulator").joinpath("data", name).read_text()
    lines = [ln for ln in io.StringIO(text) if not ln.startswith("#")]
    return list(csv.DictReader(lines))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class SwitchSelectorOutput:
    """One row of the switch-selector sequence table (``data/switch_selector.csv``)."""

    time_base: int
    offset_s: float  # NaN for routine-issued rows (time_base -1)
    function: str
    description: str
    code: int  # the 8-bit code of appendix B
    stage: str
    channel: int
    source: str


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class InterruptLine:
    """One LVDA interrupt of table 1, with its telemetered identification pattern."""

    number: int
    name: str
    applicable: bool
    pattern: int


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class DiscreteLine:
    """One discrete input (table 2) or output (table 3)."""

    direction: str  # "in" | "out"
    number: int
    name: str
    applicable: bool


def switch_selector_table() -> tuple[SwitchSelectorOutput, ...]:
    """The SA-203 switch-selector sequence (appendix B adapted; docs/sequencing.md section 2)."""
    out = []
    for r in _rows("switch_selector.csv"):
        out.append(SwitchSelectorOutput(
            time_base=int(r["time_base"]),
            offset_s=float(r["offset_s"]) if r["offset_s"] else float("nan"),
            function=r["function"], description=r["description"], code=int(r["code"], 2),
            stage=r["stage"], channel=int(r["channel"]), source=r["source"]))
    return tuple(out)


def interrupt_table() -> dict[int, InterruptLine]:
    """Table 1: LVDA line number -> interrupt."""
    return {int(r["number"]): InterruptLine(number=int(r["number"]), name=r["name"],
                                            applicable=r["applicable"] == "Yes",
                                            pattern=int(r["pattern_octal"], 8))
            for r in _rows("interrupts.csv")}


def discrete_table() -> dict[tuple[str, int], DiscreteLine]:
    """Tables 2 and 3: (direction, number) -> discrete line."""
    return {(r["direction"], int(r["number"])): DiscreteLine(
        direction=r["direction"], number=int(r["number"]), name=r["name"],
        applicable=r["applicable"] == "Yes") for r in _rows("discretes.csv")}


# (stage, channel) of the functions the simulator acts on, from the table
SWITCH_SELECTOR_CHANNELS = {r.function: (r.stage, r.channel) for r in switch_selector_table()}


def ssw_word(row: SwitchSelectorOutput, readback: str, time_base: int) -> int:
    """SSW: bits 0-7 code, 8-14 channel, 15-16 stage, 17-18 readback, 19-21 time base (7 = routine)."""
    tb = 7 if row.time_base == GUIDANCE_TIME_BASE else time_base
    return (row.code | (row.channel << 8) | (STAGE_CODES[row.stage] << 15)
            | (READBACK_CODES[readback] << 17) | ((tb & 7) << 19))


def gcvw_word(command: str, status: str, count: int, checksum: int) -> int:
    """GCVW: bits 0-5 command, 6-8 status, 9-10 updates applied so far, 11-22 readback checksum."""
    return (GC_CODES[command] | (GC_STATUS[status] << 6) | ((count & 3) << 9)
            | ((checksum & 0xFFF) << 11))


def emr_word(simultaneous: bool, module: int, sector: int, recovered: bool) -> int:
    """EMR: bit 0 TLC simultaneous memory error, 1-3 memory module, 4-7 sector, 8 recovered."""
    return (int(simultaneous) | ((module & 7) << 1) | ((sector & 15) << 4) | (int(recovered) << 8))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Event:
    """One flight event, as the flight program saw it (or, kind ``truth``, as it really happened).

    Attributes
    ----------
    t_grr_s : time from GRR, s.
    name : ``"TBN"`` for a time-base start, a switch-selector function, an interrupt, discrete or
        command name, or a truth event.
    value : time-base number, channel, line number or 1.0.
    kind : ``time_base``, ``switch_selector``, ``interrupt``, ``discrete_in``, ``discrete_out``,
        ``ground_command``, ``error_monitor`` or ``truth``.
    phase : ``prelaunch``, ``boost``, ``sivb``, ``coast``.
    time_base : the time base current at the event (the new one for a time-base start).
    time_in_base_s : t_grr_s minus the start of that time base, s.
    code : the telemetered identity word (26-bit pattern); 0 for truth events.
    stage, channel : switch-selector stage and channel ("" and 0 otherwise).
    status : what the flight program did ("acted", "ignored: ...", "verified", "backup: ...").
    """

    t_grr_s: float
    name: str
    value: float
    kind: str
    phase: str
    time_base: int = -1
    time_in_base_s: float = float("nan")
    code: int = 0
    stage: str = ""
    channel: int = 0
    status: str = ""


EVENTS_SCHEMA = pa.schema([
    pa.field("t_grr_s", pa.float64(), metadata={b"unit": b"s"}),
    pa.field("time_base", pa.int8()),
    pa.field("time_in_base_s", pa.float64(), metadata={b"unit": b"s"}),
    pa.field("kind", pa.string()),
    pa.field("code", pa.int64()),
    pa.field("name", pa.string()),
    pa.field("stage", pa.string()),
    pa.field("channel", pa.int16()),
    pa.field("status", pa.string()),
])



def _status(applicable: bool, acted: bool, why: str) -> str:
    """How an interrupt or discrete input was handled: inapplicable lines are never acted on."""
    if not applicable:
        return "ignored: not applicable to SA-203"
    return ("acted" + (f": {why}" if why else "")) if acted else f"ignored: {why}"

class Sequencer:
    """Time bases, the switch-selector routine and the event record.

    Parameters
    ----------
    table : the switch-selector sequence (default: :func:`switch_selector_table`).
    readback : function -> ``"retry"`` | ``"fail"``: injected switch-selector readback faults.
    """

    def __init__(self, table: tuple[SwitchSelectorOutput, ...] | None = None,
                 readback: dict[str, str] | None = None):
        self.table = table if table is not None else switch_selector_table()
        self._by_base: dict[int, list[SwitchSelectorOutput]] = {}
        self._routine: dict[str, SwitchSelectorOutput] = {}
        for r in self.table:
            if r.time_base == GUIDANCE_TIME_BASE:
                self._routine[r.function] = r
            else:
                self._by_base.setdefault(r.time_base, []).append(r)
        self._readback = dict(readback or {})
        self._pending: list[tuple[float, int, str, object]] = []
        self._n = 0
        self.events: list[Event] = []
        self.time_base = -1
        self.time_base_start_s = float("nan")
        self.time_base_starts: dict[int, float] = {}
        self.phase = "prelaunch"
        self.interrupts = interrupt_table()
        self.discretes = discrete_table()
        self.din_register = 0
        self.do_register = 0

    # ---- time bases ----------------------------------------------------------------------
    def start_time_base(self, number: int, t_grr_s: float, status: str = "primary") -> None:
        """Start time base ``number`` at ``t_grr_s`` and queue its switch-selector outputs."""
        self.time_base = number
        self.time_base_start_s = t_grr_s
        self.time_base_starts[number] = t_grr_s
        self.phase = {0: "prelaunch", 1: "boost", 2: "boost", 3: "sivb", 4: "coast"}[number]
        self._record(t_grr_s, "TBN", float(number), "time_base", code=number, status=status)
        for r in self._by_base.get(number, []):
            self._push(t_grr_s + r.offset_s, "ss", r)

    # ---- the queue -----------------------------------------------------------------------
    def _push(self, t: float, kind: str, item) -> None:
        heapq.heappush(self._pending, (t, self._n, kind, item))
        self._n += 1

    def schedule(self, t_grr_s: float, function: str) -> None:
        """Queue a routine-issued switch-selector output (``MR_SHIFT``, ``TV_START``, ...)."""
        if function in self._routine:
            self._push(t_grr_s, "ss", self._routine[function])
        else:
            self._push(t_grr_s, "action", (function,))

    def schedule_action(self, t_grr_s: float, *action) -> None:
        """Queue a flight-program or environment action (``run.py`` interprets it)."""
        self._push(t_grr_s, "action", tuple(action))

    def cancel(self, function: str, after_s: float = -float("inf")) -> None:
        """Drop pending outputs or actions with this name after a time (e.g. the OECO backup)."""
        keep = [p for p in self._pending
                if not (p[0] > after_s and _name_of(p) == function)]
        if len(keep) != len(self._pending):
            self._pending = keep
            heapq.heapify(self._pending)

    def pending(self, function: str) -> list[float]:
        """Times of the pending outputs or actions with this name."""
        return sorted(p[0] for p in self._pending if _name_of(p) == function)

    def next_time(self) -> float:
        """Time of the next pending item (inf if none)."""
        return self._pending[0][0] if self._pending else float("inf")

    def pop_next(self, t_grr_s: float):
        """Remove the next item due at or before ``t_grr_s``: ``(t, kind, name, item)`` or None.

        A switch-selector output is issued here: its readback is checked and its event recorded;
        ``name`` is its function, or None if its readback failed (the output did not happen).
        """
        if not self._pending or self._pending[0][0] > t_grr_s + 1e-9:
            return None
        t, _, kind, item = heapq.heappop(self._pending)
        if kind == "ss":
            readback = {"retry": "verified after complement retry",
                        "fail": "readback failed"}.get(self._readback.get(item.function, ""),
                                                       "verified")
            # a row is reported in its own time base even when the next one has begun (App. B:
            # "T3 may be started prior to the completion of T2"); routine rows in the current one
            tb = item.time_base if item.time_base != GUIDANCE_TIME_BASE else self.time_base
            self._record(t, item.function, float(item.channel), "switch_selector",
                         code=ssw_word(item, readback, tb), stage=item.stage,
                         channel=item.channel, status=readback, time_base=tb)
            return t, kind, (None if readback == "readback failed" else item.function), item
        return t, kind, item[0], item

    def pop_due(self, t_grr_s: float) -> list[tuple[float, str]]:
        """Issue every item due at or before ``t_grr_s``; (t, name) of those that happened."""
        out = []
        while (p := self.pop_next(t_grr_s)) is not None:
            if p[2] is not None:
                out.append((p[0], p[2]))
        return out

    # ---- interrupts and discretes --------------------------------------------------------
    def interrupt(self, t_grr_s: float, number: int, acted: bool, why: str = "") -> None:
        """Record interrupt ``number`` (table 1) and whether the flight program acted on it."""
        line = self.interrupts[number]
        self._record(t_grr_s, line.name, float(number), "interrupt", code=line.pattern,
                     status=_status(line.applicable, acted, why))

    def discrete_in(self, t_grr_s: float, number: int, on: bool, acted: bool, why: str = "") -> None:
        """Record a change of discrete input ``number`` (table 2); DINW is the register after it."""
        line = self.discretes[("in", number)]
        bit = 1 << (number - 1)
        self.din_register = (self.din_register | bit) if on else (self.din_register & ~bit)
        self._record(t_grr_s, line.name, float(number), "discrete_in", code=self.din_register,
                     status=_status(line.applicable, acted, why))

    def discrete_out(self, t_grr_s: float, number: int, on: bool, why: str = "") -> None:
        """Issue discrete output ``number`` (table 3); DOUTW is the register after it."""
        line = self.discretes[("out", number)]
        bit = 1 << (number - 1)
        self.do_register = (self.do_register | bit) if on else (self.do_register & ~bit)
        self._record(t_grr_s, line.name, float(number), "discrete_out", code=self.do_register,
                     status=why or "issued")

    def ground_command(self, t_grr_s: float, command: str, status: str, count: int,
                       checksum: int = 0) -> None:
        """Record a ground command and its verification (GCVW)."""
        self._record(t_grr_s, command, float(GC_CODES[command]), "ground_command",
                     code=gcvw_word(command, status, count, checksum), status=status)

    def error_monitor(self, t_grr_s: float, emr: int, status: str) -> None:
        """Record the error monitor register contents (telemetered as EMR)."""
        self._record(t_grr_s, "EMR", float(emr), "error_monitor", code=emr, status=status)

    def note(self, t_grr_s: float, name: str, kind: str = "truth", value: float = 1.0) -> None:
        """Record a truth event (what really happened to the vehicle)."""
        self._record(t_grr_s, name, value, kind)

    def _record(self, t, name, value, kind, code=0, stage="", channel=0, status="",
                time_base=None):
        tb = self.time_base if time_base is None else time_base
        t0 = self.time_base_starts.get(tb, float("nan"))
        self.events.append(Event(t_grr_s=float(t), name=name, value=float(value), kind=kind,
                                 phase=self.phase, time_base=tb, time_in_base_s=float(t) - t0,
                                 code=int(code), stage=stage, channel=int(channel),
                                 status=status))

    # ---- outputs -------------------------------------------------------------------------
    def events_table(self) -> pa.Table:
        """RUN/events.parquet: every event, sorted by time (stable)."""
        ev = sorted(self.events, key=lambda e: e.t_grr_s)
        return pa.table({
            "t_grr_s": [e.t_grr_s for e in ev],
            "time_base": [e.time_base for e in ev],
            "time_in_base_s": [e.time_in_base_s for e in ev],
            "kind": [e.kind for e in ev],
            "code": [e.code for e in ev],
            "name": [e.name for e in ev],
            "stage": [e.stage for e in ev],
            "channel": [e.channel for e in ev],
            "status": [e.status for e in ev],
        }, schema=EVENTS_SCHEMA)

    def telemetry_requests(self) -> list[tuple[float, str, float, str]]:
        """The event-word requests: (t_grr_s, name, value, phase), time word before identity word.

        Every flight-program event becomes a pair with the event time: T(I)/TBN, INTT/INTW,
        DINT/DINW, DOUTT/DOUTW, SST/SSW, GCVT/GCVW; the error monitor register is one EMR word.
        The timed minor-loop interrupt is never telemetered (III.J item 6).
        """
        out = []
        for e in sorted(self.events, key=lambda e: e.t_grr_s):
            if e.kind == "error_monitor":
                out.append((e.t_grr_s, "EMR", float(e.code), e.phase))
                continue
            words = EVENT_WORDS.get(e.kind)
            if words is None or (e.kind == "interrupt" and int(e.value) == 12):
                continue
            out.append((e.t_grr_s, words[0], e.t_grr_s, e.phase))
            out.append((e.t_grr_s, words[1], float(e.code), e.phase))
        return out


def _name_of(p) -> str:
    return p[3].function if p[2] == "ss" else p[3][0]
