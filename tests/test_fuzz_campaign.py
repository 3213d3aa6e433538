"""The seeded mutation campaign of issue 12 ("Fuzzing in CI"), through the library API.

2,000 mutants of a small synthetic pass (flips, cuts, inserts, deletions, zeroed byte runs,
duplicated and swapped frames, crafted headers with valid CRCs, crafted telemetry and dump-header
words with valid parity and CRC): 0 crashes, 0 allocations beyond the bound, every untouched frame
decoded identically, nothing invented, every untouched compressed block reconstructed identically,
bytes and words reconciled. ``python bench/fuzz_campaign.py`` runs 20,000 (tests/fuzzing.py says how).
"""

from __future__ import annotations

import fuzzing


def test_two_thousand_mutated_recordings_decode_without_crash_loss_or_invention():
    res = fuzzing.run_campaign(2000, seed=2026)
    s = res.summary()
    assert res.mutants == 2000
    assert s["failures"] == 0, s["examples"]
    # the campaign really exercised what it claims: every mutation kind, thousands of frames and blocks
    assert set(s["mutations"]) == set(fuzzing.KINDS)
    assert min(s["mutations"].values()) >= 300
    assert s["untouched_frames_checked"] > 100_000 and s["untouched_blocks_checked"] > 3_000
    assert 0 < s["unreadable_header"] < 400  # crafted headers that are refused, each one clear error
    assert s["max_peak_over_bound"] < 1.0
