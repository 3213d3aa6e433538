"""yaLVDC inputs under damage (issue 12, finding 4): every number read is bounded before it is used.

A PIO log line claiming 10**10 cycles drove the archive to 5.4 GB (a recording spanning 9.5 days
of emulated time), 10**11 overflowed, and a TSV scale of ``inf`` crashed. Now such a line is an
issue row (log) or a DictionaryError naming line and column (TSV), and nothing is allocated in
proportion to a value read.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from lvdc.decoders.yalvdc import CYCLE_S, MAX_CYCLES, MAX_EMULATED_S, load_definitions, read_pio_log
from lvdc.errors import DictionaryError

TSV = "forAS206RAM\n0044\tXS\t23\t-1000\tMETERS\tX\n"


@pytest.fixture
def defs(tmp_path):
    p = tmp_path / "d.tsv"
    p.write_text(TSV)
    return load_definitions(p)


def _log(tmp_path, lines):
    p = tmp_path / "run.pio.log"
    p.write_text("".join(lines))
    return p


def test_the_cycle_bound_is_the_documented_emulated_duration():
    assert MAX_CYCLES == int(MAX_EMULATED_S / CYCLE_S)
    assert MAX_EMULATED_S == 12 * 3600.0


@pytest.mark.parametrize("cycles", [10**10, 10**11, 10**30, MAX_CYCLES + 1])
def test_a_line_with_implausible_cycles_is_an_issue_row(tmp_path, defs, cycles):
    good = f"100\t>\t044\t0\t{0o1234:09o}\n"
    p = _log(tmp_path, [good, f"{cycles}\t>\t044\t0\t{0o1234:09o}\n", good.replace("100", "200")])
    read_pio_log(p, defs)  # imports and first-call setup outside the measurement
    tracemalloc.start()
    try:
        log = read_pio_log(p, defs)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 << 20
    assert [i["line"] for i in log.issues] == [2] and log.issues[0]["kind"] == "format"
    assert "cycles" in log.issues[0]["detail"] and str(MAX_CYCLES) in log.issues[0]["detail"]
    assert np.array_equal(log.t_s, np.array([100, 200]) * CYCLE_S)


def test_the_largest_plausible_cycle_count_reads(tmp_path, defs):
    log = read_pio_log(_log(tmp_path, [f"{MAX_CYCLES}\t>\t044\t0\t000000001\n"]), defs)
    assert not log.issues and log.t_s[0] == MAX_CYCLES * CYCLE_S <= MAX_EMULATED_S


@pytest.mark.parametrize("scale", ["inf", "-inf", "nan", "1e300", "61", "-61", "2.5"])
def test_a_non_finite_or_out_of_range_scale_is_a_dictionary_error_naming_line_and_column(tmp_path, scale):
    p = tmp_path / "d.tsv"
    p.write_text(TSV + f"0050\tYS\t{scale}\t-1000\tMETERS\tY\n")
    with pytest.raises(DictionaryError) as ei:
        load_definitions(p)
    assert [line for line, _ in ei.value.problems] == [3]
    msg = ei.value.problems[0][1]
    assert "column 3" in msg and repr(scale) in msg


def test_the_sentinel_scale_still_reads(tmp_path):
    p = tmp_path / "d.tsv"
    p.write_text(TSV + "0050\tN\t-1000\t-1000\tDECIMAL\tcount\n")
    assert load_definitions(p)["N"].encoding == "count"
