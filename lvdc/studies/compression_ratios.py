"""Compression-ratio study of a simulator run: every codec, every aperture, baselines and floor.

``analyze_run(RUN)`` reads ``RUN/truth.parquet`` (one row per minor-loop step, ``t_grr_s`` first,
flight-program variables by mnemonic in dictionary units, NaN where not computed), takes each
section III.M quantity (:mod:`lvdc.studies.quantities`) at its source rate (NaN dropped), quantizes
it to its LSB (the 26-bit word the flight program holds) and, for each codec of
:mod:`lvdc.compression` and each aperture, encodes it, lays it out in words
(``lvdc/compression/layout.py``), reconstructs it from the tuples alone, and measures the error
against the truth; :mod:`lvdc.studies.baselines` gives the lossless coders, SZ3 and the floor.

**Budget.** The LVDC telemeters about 200 words per minute (mission document III.J). The downlink
scheduler (``docs/downlink.md``) collects compressed data while no station is in view and dumps it
when one is (flight facts §6, inference), so this study books
``budget_words = 200 / 60 * duration_s * (1 - coverage)`` for the run, ``coverage`` being the
fraction of time in station view: by default the union of the station passes ``lvdc simulate``
recorded in the run's ``summary.json`` (0 when it has none, so the whole run counts as out of view).
``fits_budget`` compares one quantity's words with the whole budget; :attr:`Report.totals` compares
the sum over the analyzed quantities, which is the figure that matters for the link.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from lvdc._files import atomic_file, atomic_write_bytes
from lvdc.compression.codecs import CODECS, CompressedSeries, decode, encode, reconstruct
from lvdc.compression.layout import DATA_FIELD_BITS, LINK_WORD_BITS, count_words
from lvdc.compression.modern import DpcmCompressed, dpcm_encode, dpcm_reconstruct
from lvdc.errors import CompressionError
from lvdc.studies import baselines
from lvdc.studies.quantities import BY_MNEMONIC, COMPRESSIBLE, CompressibleQuantity
from lvdc.telemetry.words import WORDS_PER_MINUTE

__all__ = [
    "BUDGET_WORDS_PER_MIN",
    "METHODS",
    "Block",
    "EncodedSeries",
    "CodecResult",
    "QuantityBaselines",
    "FloorResult",
    "Report",
    "analyze_run",
    "encode_series",
    "load_truth",
    "plot_report",
    "uniform_blocks",
    "write_report",
]

#: III.J: "telemetry from the LVDC must be held to around 200 words per minute" (the downlink's budget,
#: :data:`lvdc.telemetry.words.WORDS_PER_MINUTE`, as a float).
BUDGET_WORDS_PER_MIN = float(WORDS_PER_MINUTE)
#: Error-bounded methods compared per aperture: the four classic codecs, ours, and SZ3.
METHODS: tuple[str, ...] = (*CODECS, "dpcm", "sz3")
_DEFAULT_APERTURES_LSB = (1, 2, 4, 8, 16)


# ---- series -> uniform blocks -> words ------------------------------------------------------


def uniform_blocks(t_s: np.ndarray, *, rel_tol: float = 1e-3) -> list[tuple[int, int, float]]:
    """Split sample times into runs of constant period: ``(start, stop, period_s)`` per block.

    A change of sample rate (25/s boost to 10/s orbit) starts a new block, because the block
    header carries one period. When the sampling is so irregular that blocks would average under
    50 samples, the whole series is one block at the median period and the decoded *times* are
    approximate (the values and their error are still exact per sample).
    """
    t = np.asarray(t_s, dtype=np.float64)
    n = t.shape[0]
    if n <= 1:
        return [(0, n, 1.0)]
    dt = np.diff(t)
    if np.any(dt <= 0):
        bad = int(np.flatnonzero(dt <= 0)[0])
        raise CompressionError(
            f"sample times must be strictly increasing; t[{bad + 1}] = {t[bad + 1]} s follows {t[bad]} s"
        )
    blocks: list[tuple[int, int, float]] = []
    s = 0
    while s < n:
        if s == n - 1:
            blocks.append((s, n, blocks[-1][2] if blocks else 1.0))
            break
        p = dt[s]
        bad = np.flatnonzero(np.abs(dt[s:] - p) > rel_tol * p)
        e = s + int(bad[0]) if bad.size else n - 1
        blocks.append((s, e + 1, float(np.mean(dt[s:e])) if e > s else float(p)))
        s = e + 1
        if len(blocks) > max(1, n // 50):
            return [(0, n, float(np.median(dt)))]
    return blocks


@dataclass(frozen=True, slots=True, kw_only=True)
class Block:
    """One encoded uniform block of a series."""

    start: int
    stop: int
    compressed: CompressedSeries | DpcmCompressed
    n_words: int


@dataclass(frozen=True, slots=True, kw_only=True)
class EncodedSeries:
    """A whole series encoded block by block (see :func:`encode_series`)."""

    codec: str
    n_samples: int
    blocks: tuple[Block, ...]

    @property
    def n_words(self) -> int:
        """26-bit words over all blocks, headers included."""
        return sum(b.n_words for b in self.blocks)

    @property
    def n_sent(self) -> int:
        """Transmitted tuples (classic codecs) or coded samples (dpcm)."""
        return sum(
            b.compressed.n_sent if isinstance(b.compressed, CompressedSeries) else b.compressed.n_samples
            for b in self.blocks
        )

    def reconstruct(self) -> np.ndarray:
        """Reconstruction at every original sample (float64, LSB)."""
        parts = [
            reconstruct(b.compressed) if isinstance(b.compressed, CompressedSeries)
            else dpcm_reconstruct(b.compressed)
            for b in self.blocks
        ]
        return np.concatenate(parts) if parts else np.empty(0)

    def decode(self, t_s) -> np.ndarray:
        """Reconstruction at arbitrary times (classic codecs; NaN outside every block)."""
        t = np.asarray(t_s, dtype=np.float64)
        out = np.full(t.shape, np.nan)
        for b in self.blocks:
            if not isinstance(b.compressed, CompressedSeries):
                raise CompressionError("decode at arbitrary times is defined for the classic codecs")
            v = decode(b.compressed, t)
            out = np.where(np.isnan(out), v, out)
        return out


def encode_series(t_s, x_lsb, aperture_lsb, codec: str = "zop") -> EncodedSeries:
    """Encode a (possibly multi-rate) series: split into uniform blocks, encode, count words.

    Parameters
    ----------
    t_s : array_like of float
        Sample times, s from GRR, strictly increasing.
    x_lsb : array_like of int
        Samples in LSB.
    aperture_lsb : int or array_like of int
        Aperture (half-width, LSB), scalar or per sample.
    codec : {"zop", "zoi", "fop", "foi", "dpcm"}
    """
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(x_lsb)
    if t.shape != x.shape:
        raise CompressionError(f"times {t.shape} and samples {x.shape} differ in shape")
    k = np.broadcast_to(np.asarray(aperture_lsb), x.shape)
    blocks = []
    for start, stop, period in uniform_blocks(t):
        if codec == "dpcm":
            c = dpcm_encode(x[start:stop], k[start:stop], t_first_s=float(t[start]), period_s=period)
            words = c.n_words
        else:
            c = encode(x[start:stop], k[start:stop], codec, t_first_s=float(t[start]), period_s=period)
            words = count_words(c.index, c.value_lsb)
        blocks.append(Block(start=start, stop=stop, compressed=c, n_words=words))
    return EncodedSeries(codec=codec, n_samples=int(x.shape[0]), blocks=tuple(blocks))


# ---- report records -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class CodecResult:
    """One (quantity, method, aperture) measurement.

    Bits are per original sample; ``bits_per_sample`` counts 26-bit data fields, ``link_bits_per_sample``
    the 40-bit telemetry words; ``bit_ratio`` is against one 26-bit raw word per sample (the same
    ratio holds on the link). Errors are in LSB: ``max_error_lsb`` and ``rms_error_lsb`` against
    the quantized words (bound: the aperture), ``max_error_truth_lsb`` and ``rms_error_truth_lsb``
    against the unquantized truth (bound: aperture + 1/2 LSB, DESIGN.md invariant 2).
    """

    quantity: str
    method: str
    aperture_lsb: int
    n_samples: int
    n_sent: int
    n_words: int
    bits_per_sample: float
    link_bits_per_sample: float
    bit_ratio: float
    sample_ratio: float
    max_error_lsb: float
    rms_error_lsb: float
    max_error_truth_lsb: float
    rms_error_truth_lsb: float
    max_error_unit: float
    within_bound: bool
    words_per_min: float
    fits_budget: bool
    #: Classic codecs: the same tuples under an ideal zero-order code (``baselines.ideal_tuple_bits``,
    #: headers excluded), bits per original sample; NaN for dpcm and SZ3.
    ideal_bits_per_sample: float = math.nan


@dataclass(frozen=True, slots=True, kw_only=True)
class FloorResult:
    """Information floor of one quantity at one aperture (see ``baselines.floor_bits``)."""

    quantity: str
    aperture_lsb: int
    floor_bits: float
    floor_d1_bits: float
    h0_d1_bits: float
    h0_d2_bits: float
    h0_d3_bits: float


@dataclass(frozen=True, slots=True, kw_only=True)
class QuantityBaselines:
    """Lossless baselines of one quantity (bits/sample, all headers and footers included)."""

    quantity: str
    unit: str
    lsb_unit: float
    n_samples: int
    n_blocks: int
    n_saturated: int
    zstd_raw_bits: float
    zstd_delta_bits: float
    parquet_delta_binary_packed_bits: float
    parquet_byte_stream_split_bits: float


@dataclass(frozen=True, slots=True, kw_only=True)
class Report:
    """Everything :func:`analyze_run` measured, JSON-ready via :meth:`to_dict`."""

    run_dir: str
    duration_s: float
    coverage: float
    budget_words: float
    apertures_lsb: tuple[int, ...]
    quantities: tuple[str, ...]
    missing: tuple[str, ...]
    sz3_available: bool
    results: tuple[CodecResult, ...]
    floors: tuple[FloorResult, ...]
    lossless: tuple[QuantityBaselines, ...]
    totals: tuple[dict, ...] = field(default=())

    def result(self, quantity: str, method: str, aperture_lsb: int) -> CodecResult | None:
        """The measurement for one (quantity, method, aperture), or None."""
        for r in self.results:
            if r.quantity == quantity and r.method == method and r.aperture_lsb == aperture_lsb:
                return r
        return None

    def floor(self, quantity: str, aperture_lsb: int) -> FloorResult | None:
        """The floor for one (quantity, aperture), or None."""
        for f in self.floors:
            if f.quantity == quantity and f.aperture_lsb == aperture_lsb:
                return f
        return None

    def summary(self, aperture_lsb: int) -> list[dict]:
        """Per quantity at one aperture: best classic codec, dpcm, SZ3 and the floors, bits/sample.

        Ratios to a floor are infinite where that floor estimate is 0 (it tends to 0 when the
        aperture exceeds the residual's spread; the real cost there is side information).
        ``floor_d1`` is the anchors' definition, ``floor`` the lattice-aware estimate (``baselines``).
        """
        rows = []
        for q in self.quantities:
            classic = [self.result(q, m, aperture_lsb) for m in CODECS]
            classic = [r for r in classic if r is not None]
            if not classic:
                continue
            best = min(classic, key=lambda r: r.bits_per_sample)
            ideal = min(classic, key=lambda r: r.ideal_bits_per_sample)
            dp = self.result(q, "dpcm", aperture_lsb)
            sz = self.result(q, "sz3", aperture_lsb)
            fl = self.floor(q, aperture_lsb)
            floor = fl.floor_bits if fl else math.nan
            rows.append(
                {
                    "quantity": q,
                    "best_classic": best.method,
                    "best_classic_bits": best.bits_per_sample,
                    "classic_ideal": ideal.method,
                    "classic_ideal_bits": ideal.ideal_bits_per_sample,
                    "dpcm_bits": dp.bits_per_sample if dp else math.nan,
                    "sz3_bits": sz.bits_per_sample if sz else math.nan,
                    "floor_bits": floor,
                    "floor_d1_bits": fl.floor_d1_bits if fl else math.nan,
                    "classic_over_floor": _ratio(best.bits_per_sample, floor),
                    "classic_ideal_over_floor": _ratio(ideal.ideal_bits_per_sample, floor),
                    "dpcm_over_floor": _ratio(dp.bits_per_sample, floor) if dp else math.nan,
                    "classic_over_floor_d1": _ratio(best.bits_per_sample, fl.floor_d1_bits)
                    if fl else math.nan,
                    "classic_ideal_over_floor_d1": _ratio(ideal.ideal_bits_per_sample, fl.floor_d1_bits)
                    if fl else math.nan,
                    "dpcm_over_floor_d1": _ratio(dp.bits_per_sample, fl.floor_d1_bits)
                    if dp and fl else math.nan,
                    "dpcm_over_sz3": _ratio(dp.bits_per_sample, sz.bits_per_sample)
                    if dp and sz else math.nan,
                }
            )
        return rows

    def to_dict(self) -> dict:
        """A JSON-serializable dictionary (NaN and infinity become null)."""

        def clean(o):
            if isinstance(o, float) and not math.isfinite(o):
                return None
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, (list, tuple)):
                return [clean(v) for v in o]
            return o

        d = {
            "run_dir": self.run_dir,
            "duration_s": self.duration_s,
            "coverage": self.coverage,
            "budget_words": self.budget_words,
            "budget_assumption": "200 words/min x duration x (1 - coverage); see lvdc.studies.compression_ratios",
            "apertures_lsb": list(self.apertures_lsb),
            "quantities": list(self.quantities),
            "missing": list(self.missing),
            "sz3_available": self.sz3_available,
            "results": [asdict(r) for r in self.results],
            "floors": [asdict(f) for f in self.floors],
            "lossless": [asdict(b) for b in self.lossless],
            "totals": list(self.totals),
            "summary": {str(k): self.summary(k) for k in self.apertures_lsb},
        }
        return clean(d)


# ---- the analysis ---------------------------------------------------------------------------


def _ratio(a: float, b: float) -> float:
    """a / b, infinity when b is 0 (a floor estimate of 0 makes a ratio meaningless)."""
    if not math.isfinite(b):
        return math.nan
    return a / b if b > 0 else math.inf


def run_coverage(run_dir: str | Path, duration_s: float | None = None) -> float:
    """Fraction of the run with a station in view, from the passes ``lvdc simulate`` recorded.

    0 when the run has no ``summary.json``, or one without a ``telemetry`` section (a run from
    ``simulate()`` alone planned no downlink). A ``summary.json`` that is there but damaged is an
    error, never a silent 0: the budget depends on it.

    Raises
    ------
    CompressionError
        Naming the file and the field when ``summary.json`` cannot be read or its passes are not
        ``{"aos_t_grr_s": s, "los_t_grr_s": s}`` with ``aos <= los``.
    """
    path = Path(run_dir) / "summary.json"
    if not path.exists():
        return 0.0
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CompressionError(f"{path}: cannot read summary.json ({getattr(exc, 'strerror', None) or exc})") from None
    except ValueError as exc:
        raise CompressionError(f"{path}: summary.json is not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise CompressionError(f"{path}: summary.json holds a {type(doc).__name__}, expected an object")
    if "telemetry" not in doc:
        return 0.0
    passes_doc = doc["telemetry"].get("passes") if isinstance(doc["telemetry"], dict) else None
    if not isinstance(passes_doc, list):
        raise CompressionError(f"{path}: telemetry.passes is {passes_doc!r}, expected a list of station passes")
    passes = []
    for i, p in enumerate(passes_doc):
        span = []
        for key in ("aos_t_grr_s", "los_t_grr_s"):
            v = p.get(key) if isinstance(p, dict) else None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CompressionError(f"{path}: telemetry.passes[{i}].{key} is {v!r}, expected seconds from GRR")
            span.append(float(v))
        if span[1] < span[0]:
            raise CompressionError(f"{path}: telemetry.passes[{i}].los_t_grr_s {span[1]} s is before its "
                                   f"aos_t_grr_s {span[0]} s")
        passes.append(tuple(span))
    passes.sort()
    if duration_s is None:
        t = load_truth(run_dir)["t_grr_s"].to_numpy()
        duration_s = float(t[-1] - t[0]) if t.size > 1 else 0.0
    duration = duration_s
    if not passes or duration <= 0:
        return 0.0
    covered, lo0, hi0 = 0.0, passes[0][0], passes[0][1]
    for lo, hi in passes[1:]:  # union of the (possibly overlapping) passes
        if lo <= hi0:
            hi0 = max(hi0, hi)
        else:
            covered += hi0 - lo0
            lo0, hi0 = lo, hi
    covered += hi0 - lo0
    return min(1.0, covered / duration)


def load_truth(run_dir: str | Path):
    """Read ``run_dir/truth.parquet`` as a pandas DataFrame.

    Raises
    ------
    CompressionError
        If the run folder or the file is missing or cannot be read as Parquet, or ``t_grr_s`` is
        missing, not numeric, or not strictly increasing, or the table has no rows.
    """
    run = Path(run_dir)
    if not run.exists():
        raise CompressionError(f"run folder {run_dir} does not exist")
    if not run.is_dir():
        raise CompressionError(f"{run_dir} is not a folder (expected a simulator run folder holding truth.parquet)")
    path = run / "truth.parquet"
    if not path.exists():
        raise CompressionError(f"no truth.parquet in run directory {run_dir}")
    try:
        df = pd.read_parquet(path)
    except (OSError, ValueError, pa.ArrowException) as exc:
        reason = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
        raise CompressionError(f"{path}: cannot read truth.parquet as Parquet ({reason})") from None
    if "t_grr_s" not in df.columns:
        raise CompressionError(f"{path} has no t_grr_s column; found {list(df.columns)[:5]}...")
    if not pd.api.types.is_numeric_dtype(df["t_grr_s"]) or pd.api.types.is_bool_dtype(df["t_grr_s"]):
        raise CompressionError(f"{path}: column t_grr_s holds {df['t_grr_s'].dtype}, expected seconds from GRR")
    if len(df) == 0:
        raise CompressionError(f"{path} has no rows")
    t = df["t_grr_s"].to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(t[1:]) | ~(np.diff(t) > 0)) if t.size > 1 else np.flatnonzero(~np.isfinite(t))
    if bad.size or not np.isfinite(t[0]):
        row = int(bad[0]) + 1 if bad.size else 0
        raise CompressionError(f"{path}: column t_grr_s must be finite and strictly increasing; row {row} holds "
                               f"{t[row]} s after {t[row - 1] if row else float('nan')} s")
    return df


def _series(df, q: CompressibleQuantity) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    col = df[q.mnemonic].to_numpy(dtype=np.float64)
    ok = np.isfinite(col)
    t = df["t_grr_s"].to_numpy(dtype=np.float64)[ok]
    truth_lsb = col[ok] / q.lsb
    # A 26-bit word holds -2**25 .. 2**25 - 1; a value outside saturates (counted in the report as
    # ``n_saturated``, and its error against the truth shows in ``max_error_truth_lsb``).
    x = np.clip(np.round(truth_lsb), -(2**25), 2**25 - 1).astype(np.int64)
    return t, x, truth_lsb


def _errors(recon: np.ndarray, x: np.ndarray, truth_lsb: np.ndarray) -> tuple[float, float, float, float]:
    """Max and RMS error against the words, then against the unquantized truth (LSB)."""
    if x.size == 0:
        return 0.0, 0.0, 0.0, 0.0
    e = recon - x
    et = recon - truth_lsb
    return (float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(et))),
            float(np.sqrt(np.mean(et * et))))


def analyze_run(
    run_dir: str | Path,
    quantities: Sequence[str] | None = None,
    apertures_lsb: Iterable[int] = _DEFAULT_APERTURES_LSB,
    *,
    coverage: float | None = None,
    methods: Sequence[str] = METHODS,
    progress: Callable[[int, int, str], None] | None = None,
) -> Report:
    """Measure every codec at every aperture on every compressible quantity of a run.

    Parameters
    ----------
    run_dir : str or Path
        Simulator run directory holding ``truth.parquet``.
    quantities : sequence of str, optional
        Mnemonics to analyze (default: every section III.M quantity present in the run).
    apertures_lsb : iterable of int
        Aperture half-widths K to try, LSB.
    coverage : float, optional
        Fraction of the run in station view, 0..1 (budget assumption in the module docstring). By
        default it is read from the station passes in ``RUN/summary.json`` (written by ``lvdc
        simulate``); 0 when the run has none.
    methods : sequence of str
        Subset of :data:`METHODS`.
    progress : callable, optional
        Called as ``progress(0, 0, "reading RUN/truth.parquet")`` first, then as
        ``progress(done, total, "MNEMONIC K=k")`` after each (quantity, aperture) (the CLI draws a bar).

    Returns
    -------
    Report

    Raises
    ------
    CompressionError
        On an unknown quantity or method, a quantity asked for by name that the run does not hold,
        a bad aperture or coverage, or a damaged run (``truth.parquet`` or ``summary.json``, named
        with the field at fault).
    """
    aps = tuple(int(a) for a in apertures_lsb)
    if not aps or min(aps) < 0:
        raise CompressionError(f"apertures must be non-negative integers, found {aps}")
    if coverage is not None and not 0.0 <= coverage <= 1.0:
        raise CompressionError(f"coverage is a fraction of time in view, 0..1; found {coverage}")
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise CompressionError(f"unknown method(s) {bad}; expected some of {', '.join(METHODS)}")
    if quantities is not None:
        unknown = [m for m in quantities if m not in BY_MNEMONIC]
        if unknown:
            raise CompressionError(
                f"not a section III.M compressible quantity: {unknown}; "
                f"expected some of {', '.join(BY_MNEMONIC)}"
            )
    if progress is not None:
        progress(0, 0, f"reading {Path(run_dir) / 'truth.parquet'}")
    df = load_truth(run_dir)
    t_all = df["t_grr_s"].to_numpy(dtype=np.float64)
    duration_s = float(t_all[-1] - t_all[0]) if t_all.size > 1 else 0.0
    if coverage is None:
        coverage = run_coverage(run_dir, duration_s)
    budget_words = BUDGET_WORDS_PER_MIN / 60.0 * duration_s * (1.0 - coverage)
    minutes = max(duration_s / 60.0, 1e-12)
    wanted = [q.mnemonic for q in COMPRESSIBLE] if quantities is None else list(quantities)
    present = [m for m in wanted if m in df.columns and df[m].notna().any()]
    missing = tuple(m for m in wanted if m not in present)
    if quantities is not None and missing:  # asked for by name: an error, not a silent omission
        raise CompressionError(f"{Path(run_dir) / 'truth.parquet'} holds no {', '.join(missing)} "
                               "(no such column, or every row NaN)")
    for name in present:
        if not pd.api.types.is_numeric_dtype(df[name]) or pd.api.types.is_bool_dtype(df[name]):
            raise CompressionError(f"{Path(run_dir) / 'truth.parquet'}: column {name} holds {df[name].dtype}, "
                                   f"expected {BY_MNEMONIC[name].unit}")
    have_sz3 = baselines.sz3_available()

    results: list[CodecResult] = []
    floors: list[FloorResult] = []
    lossless: list[QuantityBaselines] = []
    steps_total = len(present) * len(aps)
    step = 0
    for name in present:
        q = BY_MNEMONIC[name]
        t, x, truth_lsb = _series(df, q)
        n = int(x.size)
        try:
            n_blocks = len(uniform_blocks(t))
        except CompressionError as exc:
            raise CompressionError(f"{name}: {exc}") from exc
        lossless.append(
            QuantityBaselines(
                quantity=name,
                unit=q.unit,
                lsb_unit=q.lsb,
                n_samples=n,
                n_blocks=n_blocks,
                n_saturated=int(np.count_nonzero((np.round(truth_lsb) < -(2**25)) | (np.round(truth_lsb) > 2**25 - 1))),
                zstd_raw_bits=baselines.zstd_bits(x),
                zstd_delta_bits=baselines.zstd_bits(x, delta=True),
                parquet_delta_binary_packed_bits=baselines.parquet_bits(x, "DELTA_BINARY_PACKED"),
                parquet_byte_stream_split_bits=baselines.parquet_bits(x, "BYTE_STREAM_SPLIT"),
            )
        )
        for k in aps:
            fl = baselines.floor_bits(x, k)
            step += 1
            floors.append(
                FloorResult(
                    quantity=name, aperture_lsb=k, floor_bits=fl.floor, floor_d1_bits=fl.floor_d1,
                    h0_d1_bits=fl.h0_d1, h0_d2_bits=fl.h0_d2, h0_d3_bits=fl.h0_d3,
                )
            )
            for m in methods:
                if m == "sz3":
                    if not have_sz3:
                        continue
                    sz = baselines.sz3_roundtrip(x, k)
                    assert sz is not None
                    bits, y = sz
                    max_err, rms_e, max_t, rms_t = _errors(y.astype(np.float64), x, truth_lsb)
                    # SZ3 is not laid out in LVDC words; its bits are its own stream's.
                    words = math.ceil(bits * n / DATA_FIELD_BITS)
                    results.append(
                        CodecResult(
                            quantity=name, method=m, aperture_lsb=k, n_samples=n, n_sent=n,
                            n_words=words, bits_per_sample=bits,
                            link_bits_per_sample=bits * LINK_WORD_BITS / DATA_FIELD_BITS,
                            bit_ratio=DATA_FIELD_BITS / bits if bits > 0 else math.inf,
                            sample_ratio=1.0, max_error_lsb=max_err, rms_error_lsb=rms_e,
                            max_error_truth_lsb=max_t, rms_error_truth_lsb=rms_t, max_error_unit=max_err * q.lsb,
                            within_bound=max_err <= k, words_per_min=words / minutes,
                            fits_budget=words <= budget_words,
                        )
                    )
                    continue
                enc = encode_series(t, x, k, m)
                recon = enc.reconstruct()
                max_e, rms_e, max_t, rms_t = _errors(recon, x, truth_lsb)
                words = enc.n_words
                bits = DATA_FIELD_BITS * words / max(n, 1)
                ideal = (
                    sum(
                        baselines.ideal_tuple_bits(b.compressed.index, b.compressed.value_lsb, b.stop - b.start)
                        for b in enc.blocks
                    ) / max(n, 1)
                    if m in CODECS else math.nan
                )
                results.append(
                    CodecResult(
                        quantity=name, method=m, aperture_lsb=k, n_samples=n, n_sent=enc.n_sent,
                        n_words=words, bits_per_sample=bits,
                        link_bits_per_sample=LINK_WORD_BITS * words / max(n, 1),
                        bit_ratio=DATA_FIELD_BITS / bits if bits > 0 else math.inf,
                        sample_ratio=n / max(enc.n_sent, 1), max_error_lsb=max_e,
                        rms_error_lsb=rms_e, max_error_truth_lsb=max_t, rms_error_truth_lsb=rms_t,
                        max_error_unit=max_e * q.lsb,
                        within_bound=max_e <= k + 1e-9, words_per_min=words / minutes,
                        fits_budget=words <= budget_words, ideal_bits_per_sample=ideal,
                    )
                )
            if progress is not None:
                progress(step, steps_total, f"{name} K={k}")

    totals = []
    for m in methods:
        for k in aps:
            rs = [r for r in results if r.method == m and r.aperture_lsb == k]
            if not rs:
                continue
            words = sum(r.n_words for r in rs)
            totals.append(
                {
                    "method": m, "aperture_lsb": k, "n_quantities": len(rs), "n_words": words,
                    "words_per_min": words / minutes, "budget_words": budget_words,
                    "fits_budget": words <= budget_words,
                    "all_within_bound": all(r.within_bound for r in rs),
                }
            )
    return Report(
        run_dir=str(run_dir), duration_s=duration_s, coverage=float(coverage), budget_words=budget_words,
        apertures_lsb=aps, quantities=tuple(present), missing=missing, sz3_available=have_sz3,
        results=tuple(results), floors=tuple(floors), lossless=tuple(lossless), totals=tuple(totals),
    )


def write_report(report: Report, path: str | Path) -> Path:
    """Write the report as JSON, atomically (DESIGN.md invariant 4). Returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(p, (json.dumps(report.to_dict(), indent=1) + "\n").encode())
    return p


def plot_report(report: Report, out_dir: str | Path, *, aperture_lsb: int = 4, window_s: float = 120.0) -> list[Path]:
    """PNG plots: ratio against aperture, reconstruction over truth, error histograms.

    Needs matplotlib (the ``plot`` extra, imported lazily). Returns the files written.

    Raises
    ------
    CompressionError
        If matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise CompressionError("plots need matplotlib: pip install 'lvdc[plot]'") from exc
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    qs = list(report.quantities)
    if not qs:
        return []
    ncol = 3
    nrow = math.ceil(len(qs) / ncol)
    written = []

    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    for ax, q in zip(axes.flat, qs):
        for m in METHODS:
            pts = [(r.aperture_lsb, r.bit_ratio) for r in report.results if r.quantity == q and r.method == m]
            if pts:
                a, b = zip(*sorted(pts))
                ax.plot(a, b, marker="o", ms=3, label=m)
        fl = [(f.aperture_lsb, DATA_FIELD_BITS / f.floor_bits) for f in report.floors if f.quantity == q and f.floor_bits > 0]
        if fl:
            a, b = zip(*sorted(fl))
            ax.plot(a, b, "k--", lw=1, label="floor")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_title(q, fontsize=9)
        ax.set_xlabel("aperture K (LSB)", fontsize=8)
        ax.set_ylabel("bit CR vs 26-bit words", fontsize=8)
    for ax in list(axes.flat)[len(qs):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    written.append(_save_png(plt, fig, out / "ratio_vs_aperture.png"))

    df = load_truth(report.run_dir)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    fig2, axes2 = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), squeeze=False)
    for ax, ax2, q in zip(axes.flat, axes2.flat, qs):
        cands = [
            r for r in report.results
            if r.quantity == q and r.aperture_lsb == aperture_lsb and r.method in CODECS
        ]
        if not cands:
            continue
        best = min(cands, key=lambda r: r.bits_per_sample)
        t, x, truth_lsb = _series(df, BY_MNEMONIC[q])
        recon = encode_series(t, x, aperture_lsb, best.method).reconstruct()
        sel = t <= t[0] + window_s
        ax.plot(t[sel], truth_lsb[sel] - truth_lsb[0], "k-", lw=0.8, label="truth")
        style = "steps-post" if best.method in ("zop", "zoi") else "default"
        ax.plot(t[sel], recon[sel] - truth_lsb[0], "r-", lw=0.8, drawstyle=style, label=best.method)
        ax.set_title(f"{q} ({best.method}, K={aperture_lsb})", fontsize=9)
        ax.set_xlabel("t_grr (s)", fontsize=8)
        ax.set_ylabel("LSB from first sample", fontsize=8)
        ax.legend(fontsize=6)
        ax2.hist(recon - x, bins=2 * aperture_lsb + 1, range=(-aperture_lsb - 0.5, aperture_lsb + 0.5))
        ax2.set_title(f"{q} error ({best.method}, K={aperture_lsb})", fontsize=9)
        ax2.set_xlabel("reconstruction - word (LSB)", fontsize=8)
    for a in (axes, axes2):
        for ax in list(a.flat)[len(qs):]:
            ax.axis("off")
    for f, name in ((fig, "reconstruction.png"), (fig2, "error_histogram.png")):
        written.append(_save_png(plt, f, out / name))
    fill_path = Path(report.run_dir) / "buffer_fill.parquet"
    if fill_path.exists():  # written by the downlink (lvdc simulate): the compression buffer over the orbits
        try:
            fill = pd.read_parquet(fill_path, columns=["t_grr_s", "words"])
        except (OSError, ValueError, pa.ArrowException) as exc:
            reason = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
            raise CompressionError(f"{fill_path}: cannot read buffer_fill.parquet (t_grr_s, words): {reason}") from None
        fig, ax = plt.subplots(figsize=(10, 3))
        ax.step(fill["t_grr_s"] / 60.0, fill["words"], where="post")
        ax.set_xlabel("mission time from GRR (min)")
        ax.set_ylabel("compression buffer (LVDC words)")
        ax.set_title("compression buffer fill: fills out of view, empties as passes dump it")
        written.append(_save_png(plt, fig, out / "buffer_fill.png"))
    return written


def _save_png(plt, fig, path: Path) -> Path:
    """Lay out, write atomically (lvdc._files) and close one figure; returns its path."""
    fig.tight_layout()
    with atomic_file(path) as fh:
        fig.savefig(fh, dpi=90, format="png")
    plt.close(fig)
    return path
