"""The compression-ratio analysis on a fixture run, its JSON report, plots and the CLI command.

Uses ``tests/compression_fixtures.py`` (a stand-in for the simulator with the same truth.parquet
contract). What it proves: every codec's reconstruction of every III.M quantity is within its
aperture against the words and within aperture + 1/2 LSB against the unquantized truth (DESIGN.md
invariant 2); bits are counted from the word layout; the budget follows the documented assumption;
optional extras (SZ3, matplotlib) are skipped cleanly when absent.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import lvdc.compression as compression
import lvdc.studies as studies
from compression_fixtures import write_run
from lvdc.cli import cli
from lvdc.errors import CompressionError
from lvdc.studies import baselines, quantities
from lvdc.studies import compression_ratios as analysis
from lvdc.studies.compression_ratios import analyze_run, encode_series, uniform_blocks, write_report
from lvdc.studies.quantities import COMPRESSIBLE

APERTURES_LSB = (0, 4, 16)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("run"), duration_s=240.0, seed=7)


@pytest.fixture(scope="module")
def report(run_dir):
    return analyze_run(run_dir, apertures_lsb=APERTURES_LSB)


def test_public_api_is_exact():
    assert sorted(compression.__all__ + studies.__all__) == sorted(
        [
            "BUDGET_WORDS_PER_MIN", "CODECS", "COMPRESSIBLE", "METHODS", "BlockHeader", "CodecResult", "PREDICTORS", "TupleCoding", "best_coding",
            "CompressedSeries", "CompressibleQuantity", "DpcmCompressed", "EncodedSeries", "Report",
            "analyze_run", "count_words", "decode", "dpcm_encode", "dpcm_reconstruct", "encode",
            "encode_series", "pack_block", "pack_dpcm", "plot_report", "reconstruct", "tuple_words",
            "unpack_block",
            "unpack_dpcm", "unpack_stream", "write_report",
        ]
    )
    for module in (compression, studies):
        for name in module.__all__:
            assert hasattr(module, name)


def test_every_quantity_every_codec_within_bound(report):
    assert report.quantities == tuple(q.mnemonic for q in COMPRESSIBLE)
    assert report.missing == ()
    classic_and_ours = [r for r in report.results if r.method != "sz3"]
    assert len(classic_and_ours) == len(COMPRESSIBLE) * len(APERTURES_LSB) * 5
    for r in classic_and_ours:
        assert r.max_error_lsb <= r.aperture_lsb, r
        assert r.max_error_truth_lsb <= r.aperture_lsb + 0.5 + 1e-6, r
        assert r.within_bound
        assert r.bits_per_sample == pytest.approx(26 * r.n_words / r.n_samples)
        assert r.link_bits_per_sample == pytest.approx(40 * r.n_words / r.n_samples)
    for r in report.results:
        if r.aperture_lsb == 0 and r.method != "sz3":
            assert r.max_error_lsb == 0.0


def test_words_are_the_layouts_words(run_dir):
    df = analysis.load_truth(run_dir)
    q = quantities.BY_MNEMONIC["THETY"]
    t, x, _ = analysis._series(df, q)
    enc = encode_series(t, x, 4, "zop")
    packed = sum(len(compression.pack_block(b.compressed, q.id_code)) for b in enc.blocks)
    assert packed == enc.n_words
    assert np.array_equal(enc.reconstruct(), np.concatenate(
        [compression.reconstruct(compression.unpack_block(compression.pack_block(b.compressed, q.id_code))[1])
         for b in enc.blocks]))


def test_boost_and_orbit_rates_are_separate_blocks(run_dir):
    df = analysis.load_truth(run_dir)
    blocks = uniform_blocks(df["t_grr_s"].to_numpy())
    assert [round(p, 6) for _, _, p in blocks] == [0.04, 0.1]


def test_budget_assumption_and_coverage(run_dir, report):
    assert report.budget_words == pytest.approx(200 / 60 * report.duration_s)
    half = analyze_run(run_dir, ["XDM"], (4,), coverage=0.5, methods=("zop",))
    assert half.budget_words == pytest.approx(report.budget_words / 2)
    total = half.totals[0]
    assert total["n_words"] == half.results[0].n_words
    assert total["fits_budget"] == (total["n_words"] <= half.budget_words)


@pytest.mark.parametrize("k", [1, 4])
def test_dpcm_approaches_the_floor_at_high_rate(k):
    """On a Gaussian random walk (the innovation is the first difference, sigma = 30 LSB >> K) the
    closed-loop quantizer + adaptive coder comes within 5 % of H0(dx) - log2(2K+1) (anchors 4.1)."""
    x = np.cumsum(np.round(np.random.default_rng(3).normal(0, 30, 20000))).astype(np.int64)
    fl = baselines.floor_bits(x, k)
    assert fl.floor == pytest.approx(fl.floor_d1)
    bits = compression.dpcm_encode(x, k).n_words * 26 / x.size
    assert fl.floor < bits < 1.05 * fl.floor


def test_floor_counts_lattice_residuals():
    # a staircase of 520-LSB steps: the counting bound must not call it free at K = 4
    x = 520 * np.cumsum(np.random.default_rng(1).integers(-1, 2, 5000))
    fl = baselines.floor_bits(x, 4)
    assert fl.floor_d1 == 0.0 and fl.floor == pytest.approx(baselines.entropy_bits(np.diff(x)), rel=1e-9)


def test_report_json_round_trip(tmp_path, report):
    path = write_report(report, tmp_path / "sub" / "report.json")
    d = json.loads(path.read_text())
    assert d["apertures_lsb"] == list(APERTURES_LSB)
    assert {r["method"] for r in d["results"]} >= {"zop", "zoi", "fop", "foi", "dpcm"}
    assert len(d["summary"]["4"]) == len(COMPRESSIBLE)
    assert not list(tmp_path.joinpath("sub").glob(".*tmp"))


def test_bad_inputs_raise(tmp_path, run_dir):
    with pytest.raises(CompressionError, match="III.M"):
        analyze_run(run_dir, ["NOPE"])
    with pytest.raises(CompressionError, match="truth.parquet"):
        analyze_run(tmp_path)
    with pytest.raises(CompressionError, match="coverage"):
        analyze_run(run_dir, coverage=1.5)
    with pytest.raises(CompressionError, match="method"):
        analyze_run(run_dir, methods=("lzw",))


def test_saturated_words_are_counted_not_hidden(tmp_path):
    import pandas as pd

    t = np.arange(100.0)
    xs_m = np.where(t < 50, 1000.0, 2.0**23 + 5.0)  # B23: full scale is 2**23 m
    pd.DataFrame({"t_grr_s": t, "XS": xs_m}).to_parquet(tmp_path / "truth.parquet")
    rep = analyze_run(tmp_path, ["XS"], (4,), methods=("zop",))
    assert rep.lossless[0].n_saturated == 50
    r = rep.results[0]
    assert r.within_bound and r.max_error_truth_lsb > 4.5  # the word saturated; the truth shows it


def test_sz3_is_optional(monkeypatch, run_dir):
    monkeypatch.setitem(sys.modules, "pysz", None)  # import pysz now raises ImportError
    assert not baselines.sz3_available()
    assert baselines.sz3_bits([1, 2, 3], 1) is None
    rep = analyze_run(run_dir, ["CHIX"], (4,))
    assert not rep.sz3_available and all(r.method != "sz3" for r in rep.results)


def test_sz3_meets_its_bound_when_installed(report):
    if not report.sz3_available:
        pytest.skip("pysz (the 'baselines' extra) is not installed")
    for r in report.results:
        if r.method == "sz3":
            assert r.max_error_lsb <= r.aperture_lsb
            assert r.max_error_truth_lsb <= r.aperture_lsb + 0.5 + 1e-9


def test_every_method_reports_rms_errors_against_words_and_truth(report):
    for r in report.results:
        assert 0.0 <= r.rms_error_lsb <= r.max_error_lsb + 1e-12
        assert 0.0 <= r.rms_error_truth_lsb <= r.max_error_truth_lsb + 1e-12
        assert r.max_error_truth_lsb <= r.aperture_lsb + 0.5 + 1e-6


def test_plots(tmp_path, report):
    pytest.importorskip("matplotlib")
    files = analysis.plot_report(report, tmp_path, aperture_lsb=4)
    assert sorted(f.name for f in files) == ["error_histogram.png", "ratio_vs_aperture.png", "reconstruction.png"]
    assert all(f.stat().st_size > 1000 for f in files)


def test_cli_json_and_table(run_dir, tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["compress", "analyze", str(run_dir), "-q", "XS", "-q", "APSP", "-k", "4",
                              "--json", "--out", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["quantities"] == ["XS", "APSP"] and (tmp_path / "r.json").is_file()
    res = runner.invoke(cli, ["compress", "analyze", str(run_dir), "-q", "CHIY", "-k", "4"])
    assert res.exit_code == 0, res.output
    assert "K = 4 LSB" in res.output and "CHIY" in res.output


def test_cli_error_is_one_red_line(run_dir):
    res = CliRunner().invoke(cli, ["compress", "analyze", str(run_dir), "-q", "NOPE"])
    assert res.exit_code == 1
    assert "error:" in res.output and "NOPE" in res.output


def test_coverage_comes_from_the_runs_station_passes(mission_run):
    from lvdc.studies.compression_ratios import run_coverage

    root, summary, _ = mission_run
    cov = run_coverage(root / "run")
    passes = summary["telemetry"]["passes"]
    assert 0.1 < cov < 0.6  # 35 passes of a few minutes each over six hours
    assert cov <= sum(p["los_t_grr_s"] - p["aos_t_grr_s"] for p in passes) / 21548.0 + 1e-9


def test_floor_tries_the_parabola():
    # An orbit-like smooth curve (cubic) with 1 LSB noise: the second difference still ramps over
    # 60 LSB, the third is noise only, so the floor comes from the third difference.
    t = np.arange(5000.0)
    x = np.round(0.002 * t**3 + np.random.default_rng(5).normal(0, 1, t.size)).astype(np.int64)
    fl = baselines.floor_bits(x, 4)
    assert fl.h0_d3 < fl.h0_d2 - 1.0
    assert fl.floor == pytest.approx(fl.h0_d3 - np.log2(9), abs=0.02)


def test_ideal_tuple_code_is_below_every_classic_measurement(report):
    for r in report.results:
        if r.method in compression.CODECS:
            assert 0.0 <= r.ideal_bits_per_sample <= r.bits_per_sample
        else:
            assert np.isnan(r.ideal_bits_per_sample)
    for row in report.summary(4):
        assert row["classic_ideal_bits"] <= row["best_classic_bits"]
