"""Time bases and the switch-selector schedule (sequencing.py)."""

from __future__ import annotations

import pytest

from lvdc.simulator.sequencing import Sequencer


def test_time_base_schedules_its_commands_and_events():
    # MDD Appendix B (SA-201): ullage ignition T3 + 0.7, separation T3 + 0.8, engine start T3 + 2.4
    seq = Sequencer({3: [(0.8, "SEPARATION"), (0.7, "ULLAGE_IGNITION"), (2.4, "J2_START")]})
    seq.start_time_base(3, 150.0)
    assert seq.phase == "sivb"
    assert seq.next_time() == pytest.approx(150.7)
    assert [n for _, n in seq.pop_due(150.75)] == ["ULLAGE_IGNITION"]
    assert [n for _, n in seq.pop_due(160.0)] == ["SEPARATION", "J2_START"]
    kinds = [(e.name, e.kind, e.value) for e in seq.events]
    assert kinds[0] == ("TBN", "time_base", 3.0)
    assert ("J2_START", "switch_selector", 9.0) in kinds  # S-IVB channel 9 (App. B)
    assert seq.next_time() == float("inf")


def test_cancel_drops_the_backup():
    seq = Sequencer({2: [(3.0, "IECO"), (8.4, "OECO_BACKUP")]})
    seq.start_time_base(2, 100.0)
    seq.cancel("OECO_BACKUP")
    assert [n for _, n in seq.pop_due(200.0)] == ["IECO"]
