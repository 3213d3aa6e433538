"""Time bases, switch-selector schedule and the event list (one place for all event generation).

The flight program starts time bases (TB0 at GRR, TB1 at the liftoff discrete, TB2 at the S-IB
level-sensor discrete, TB3 at outboard engine cutoff, TB4 at S-IVB cutoff); each time base carries
a list of switch-selector commands at fixed times in that base (section III.I; Appendix B lists the
SA-201 sequence the SA-203 one is modelled on). Issue 4 will replace this with the full discrete /
interrupt sequencing; everything that makes an event goes through :class:`Sequencer`.
"""

from __future__ import annotations

import dataclasses

__all__ = ["Event", "Sequencer", "SWITCH_SELECTOR_CHANNELS"]

# Switch-selector functions the simulator acts on, with the (stage, channel) of Appendix B (SA-201)
SWITCH_SELECTOR_CHANNELS = {
    "IECO": ("S-IB", 98),             # command inboard engine cutoff, T2 + 2.0 (SA-201)
    "OECO_BACKUP": ("S-IB", 18),      # cutoff outboard engines (timed backup), T2 + 8.4
    "ULLAGE_IGNITION": ("S-IVB", 56),  # fire ullage ignition, T3 + 0.7
    "SEPARATION": ("S-IB", 23),       # S-IB/S-IVB separation, T3 + 0.8
    "J2_START": ("S-IVB", 9),         # S-IVB engine start ON, T3 + 2.4
    "ULLAGE_JETTISON": ("S-IVB", 57),  # fire ullage jettison (cases and thermolag)
    "MR_SHIFT": ("S-IVB", 5),         # PU mixture-ratio shift (SA-203 addition; channel reused)
    "SIVB_CUTOFF": ("S-IVB", 12),     # S-IVB engine cutoff ON, T4 + 0.0
}


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Event:
    """One flight event.

    Attributes
    ----------
    t_grr_s : time from GRR, s.
    name : ``"TBN"`` for a time-base start, a switch-selector function name, or a discrete name.
    value : time-base number, channel, or 1.0.
    kind : ``"time_base"``, ``"switch_selector"``, ``"discrete_in"``, ``"truth"``.
    phase : ``"prelaunch"``, ``"boost"``, ``"sivb"``, ``"coast"``.
    """

    t_grr_s: float
    name: str
    value: float
    kind: str
    phase: str


class Sequencer:
    """Holds the time bases and the pending switch-selector commands.

    Parameters
    ----------
    schedule : time base number -> list of (offset_s, function name).
    """

    def __init__(self, schedule: dict[int, list[tuple[float, str]]]):
        self._schedule = schedule
        self._pending: list[tuple[float, str]] = []
        self.events: list[Event] = []
        self.time_base = -1
        self.time_base_start_s = float("nan")
        self.time_base_starts: dict[int, float] = {}
        self.phase = "prelaunch"

    def start_time_base(self, number: int, t_grr_s: float) -> None:
        """Start time base ``number`` at ``t_grr_s`` and schedule its switch-selector commands."""
        self.time_base = number
        self.time_base_start_s = t_grr_s
        self.time_base_starts[number] = t_grr_s
        if number == 1:
            self.phase = "boost"
        elif number == 3:
            self.phase = "sivb"
        elif number == 4:
            self.phase = "coast"
        self.events.append(Event(t_grr_s=t_grr_s, name="TBN", value=float(number),
                                 kind="time_base", phase=self.phase))
        for offset, name in self._schedule.get(number, []):
            self.schedule(t_grr_s + offset, name)

    def schedule(self, t_grr_s: float, name: str) -> None:
        """Queue a switch-selector command at an absolute time."""
        self._pending.append((t_grr_s, name))
        self._pending.sort()

    def cancel(self, name: str) -> None:
        """Drop pending commands with this name (e.g. the OECO backup once OECO is seen)."""
        self._pending = [p for p in self._pending if p[1] != name]

    def next_time(self) -> float:
        """Time of the next pending command (inf if none)."""
        return self._pending[0][0] if self._pending else float("inf")

    def pop_due(self, t_grr_s: float) -> list[tuple[float, str]]:
        """Remove and return the commands due at or before ``t_grr_s`` (issuing their events)."""
        due = []
        while self._pending and self._pending[0][0] <= t_grr_s + 1e-9:
            t, name = self._pending.pop(0)
            due.append((t, name))
            channel = SWITCH_SELECTOR_CHANNELS.get(name, ("", 0))[1]
            self.events.append(Event(t_grr_s=t, name=name, value=float(channel),
                                     kind="switch_selector", phase=self.phase))
        return due

    def note(self, t_grr_s: float, name: str, kind: str, value: float = 1.0) -> None:
        """Record a discrete input or a truth event."""
        self.events.append(Event(t_grr_s=t_grr_s, name=name, value=value, kind=kind,
                                 phase=self.phase))
