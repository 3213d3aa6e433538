"""The SA-203 telemetry dictionary: coverage of MDD section III.J, AS-206RAM codes, extremes, loader."""

from __future__ import annotations

import csv
from importlib import resources

import numpy as np
import pytest

from lvdc.errors import DictionaryError
from lvdc.telemetry.dictionary import default_dictionary, load_dictionary
from lvdc.telemetry.words import FILL_ID

D = default_dictionary()

# MDD (000_a1b0d42b7847570a.txt) section III.J, items (1)-(7), and what makes a stream self-describing
# (issue 2): each required quantity and the dictionary entries that carry it.
III_J = {
    "(1) three fine gimbal angles, 25/s": ["FINEX", "FINEY", "FINEZ"],
    "(2) position": ["XS", "YS", "ZS"],
    "(2) velocity": ["XDS", "YDS", "ZDS", "V"],
    "(2) gravitational acceleration": ["GX", "GY", "GZ"],
    "(2) gravitational velocity": ["IGX", "IGY", "IGZ"],
    "(2) thrust velocity": ["XDM", "YDM", "ZDM"],
    "(2) thrust acceleration": ["XDDM", "YDDM", "ZDDM", "F/M"],
    "(2) smoothed M/F": ["(M/F)S"],
    "(3) chi-tilde and chi, pitch and yaw": ["CHITY", "CHITZ", "CHIX", "CHIZ", "CHIYP", "CHIZP"],
    "(3) times-to-go, tau": ["T1I", "T2I", "TT", "TAU1", "TAU2"],
    "(3) range angle psi_T": ["PSI(T)"],
    "(3) velocity to be gained": ["DXDV", "DYDV", "DZDV"],
    "(3) N1-N4": ["N1", "N2", "N3", "N4"],
    "(4) accelerometer readings and sample time": ["ACCX", "ACCY", "ACCZ", "ACCT"],
    "(5) total gimbal angles": ["THETX", "THETY", "THETZ"],
    "(5) ladder outputs": ["LAD1", "LAD2", "LAD3", "LAD4", "LAD5"],
    "(6) discrete inputs and outputs, interrupts": ["DINT", "DINW", "DOUTT", "DOUTW", "INTT", "INTW"],
    "(7) error monitor register": ["EMR"],
    "time from GRR": ["TASEC"],
    "time base and time in it": ["TBN", "TB", "TASTB", "T(I)"],
    "begin/end of telemetry cycle": ["BTC", "ETC"],
    "switch selector output": ["SST", "SSW"],
    "ground-command verification": ["GCVT", "GCVW"],
    "station gain/loss": ["TBA", "TBAW"],
    "compressed data words": ["CMPH", "CMPT", "CMPD"],
}

# MDD section III.M: the quantities data compression applies to
III_M = ["XDM", "YDM", "ZDM", "THETX", "THETY", "THETZ", "CHIX", "CHIY", "CHIZ", "XDS", "YDS", "ZDS",
         "XS", "YS", "ZS", "GX", "GY", "GZ", "ERRP", "ERRY", "ERRR", "APSP", "APSY", "APSR"]


@pytest.mark.parametrize("item", sorted(III_J))
def test_every_section_iii_j_quantity_is_in_the_dictionary(item):
    for name in III_J[item]:
        assert name in D, f"{item}: {name} missing"


def test_fine_gimbal_angles_are_telemetered_25_per_second():
    # MDD III.J (1): "Three fine gimbal angle readings (25 times per second)"
    assert {D[n].rate_hz for n in ("FINEX", "FINEY", "FINEZ")} == {25.0}


def test_section_iii_m_quantities_and_only_they_have_a_default_codec():
    compressible = {m.name for m in D if m.compressible}
    assert compressible == set(III_M)
    for name in III_M:
        assert D[name].codec in ("zop", "zoi", "fop", "foi") and D[name].aperture_lsb > 0


def test_codes_are_unique_and_avoid_the_fill_code():
    codes = [m.id_code for m in D]
    assert len(codes) == len(set(codes))
    assert FILL_ID not in codes
    assert all(0 <= c <= 0o7777 for c in codes)


def test_as206ram_words_keep_their_code_and_scale(data_dir):
    """tests/data/as206ram-telemetry-ids.csv (the AS-206RAM flight program's 75 telemetry words):
    code and binary scale reused (issue 2)."""
    renamed = {"TAU3": "TAU2", "T3I": "T2I"}  # AS-206RAM's phase-3 words are SA-203's phase 2
    with open(data_dir / "as206ram-telemetry-ids.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 75
    for r in rows:
        m = D[renamed.get(r["name"], r["name"])]
        assert m.id_octal == r["id_octal"], r["name"]
        assert m.binary_scale == int(r["binary_scale"]), r["name"]
        assert m.source == "AS-206RAM"


def test_known_as206ram_codes_spot_check():
    # lvdc-telemetry.md: "0044 = mode 0, channel 044 = XS"; position B23 -> 0.25 m per LSB
    assert D["XS"].id_octal == "0044" and D["XS"].lsb == 0.25
    # velocity B14 -> 1/2048 m/s; time B15 -> 2^-10 s
    assert D["XDS"].lsb == 1 / 2048 and D["TASEC"].lsb == 2**-10


@pytest.mark.parametrize("m", list(D), ids=lambda m: m.name)
def test_extremes_fit(m):
    """Every entry's stated extremes (MDD III.L: all Saturn IB missions) encode and decode back."""
    lo, hi = m.representable()
    assert lo <= m.range_min <= m.range_max <= hi
    bits, sat = m.encode(np.array([m.range_min, m.range_max]))
    assert not sat.any()
    back = m.decode(bits)
    assert np.all(np.abs(back - [m.range_min, m.range_max]) <= m.lsb / 2)


def test_new_entries_cover_saturn_ib_extremes():
    """Spot checks of the SA-203 additions' ranges against the mission's physics (III.L)."""
    assert D["TASTB"].range_max >= 6 * 3600  # four orbits (about 6 h) of time from GRR
    assert D["TT"].range_max >= 480  # an S-IVB burn with a full load (about 470 s)
    assert D["ALT"].range_max >= 1.0e6  # well above the 185 km SA-203 orbit
    assert D["FINEX"].range_min == -1.0  # a gimbal can be anywhere in [-180 deg, 180 deg)


def test_lookup_by_name_and_code_and_vector_decode():
    m = D["XDS"]
    assert D[m.id_code] is m
    bits, _ = m.encode([7792.1414, -387.9779])
    v = D.decode(np.array([m.id_code, m.id_code]), bits)
    assert np.allclose(v, [7792.1414, -387.9779], atol=m.lsb / 2)
    assert np.isnan(D.decode(np.array([0o7776]), np.array([5], dtype=np.uint32)))[0]
    with pytest.raises(KeyError, match="not in dictionary"):
        D["NOPE"]


def test_loading_from_a_users_path_gives_the_same_dictionary(tmp_path):
    text = resources.files("lvdc.telemetry").joinpath("data/sa203.csv").read_text(encoding="utf-8")
    p = tmp_path / "mine.csv"
    p.write_text(text.replace("\n", "\r\n"))  # line ends do not change the identity
    d2 = load_dictionary(p)
    assert d2.name == D.name and d2.sha256 == D.sha256 and len(d2) == len(D)


def test_loader_reports_every_problem_with_its_line(tmp_path):
    header = "id_octal,name,doc_symbol,description,unit,binary_scale,encoding,origin,group,rate_hz,codec,aperture_lsb,range_min,range_max,source"
    rows = [
        "# dictionary: broken",
        header,
        "0044,XS,X_s,position,m,23,scaled,accumulator,navigation,1,,,-8e6,8e6,test",  # line 3: fine
        "0044,XS2,X_s,dup code,m,23,scaled,accumulator,navigation,1,,,0,1,test",  # line 4: code reused
        "9999,BAD,b,bad octal,m,23,scaled,accumulator,navigation,1,,,0,1,test",  # line 5: not octal
        "0100,YY,y,too big,m,3,scaled,accumulator,navigation,1,,,0,100,test",  # line 6: range > B3
        "0200,MEM,m,says accumulator,1,25,bits,accumulator,status,1,,,0,1,test",  # line 7: A8=1
        "0104,ZZ,z,codec no aperture,m,23,scaled,accumulator,navigation,1,zop,,0,1,test",  # line 8
        "0110,WW,w,bad encoding,m,23,weird,accumulator,navigation,x,,,0,1,test",  # line 9: 2 problems
        "7777,FILL,f,fill code,1,25,bits,memory,status,1,,,0,1,test",  # line 10: reserved
        "0120,SHORT,s",  # line 11: field count
    ]
    p = tmp_path / "broken.csv"
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(DictionaryError) as ei:
        load_dictionary(p)
    lines = [line for line, _ in ei.value.problems]
    assert lines == [4, 5, 6, 7, 8, 9, 9, 10, 11]
    text = str(ei.value)
    assert "already used on line 3" in text
    assert "4 octal digits" in text
    assert "does not fit scaled B3" in text
    assert "PIO bit A8 = 1" in text
    assert "codec and aperture_lsb must be given together" in text
    assert "reserved for empty frame slots" in text
    assert "expected 15 fields, found 3" in text
    assert isinstance(ei.value, ValueError)


def test_loader_requires_the_columns_and_the_name(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("id_octal,name\n0001,A\n")
    with pytest.raises(DictionaryError) as ei:
        load_dictionary(p)
    msgs = " ".join(m for _, m in ei.value.problems)
    assert "missing '# dictionary: NAME'" in msgs and "header lacks column(s)" in msgs


def test_vectorized_decode_agrees_with_each_measurement():
    rng = np.random.default_rng(5)
    codes = np.repeat(D.codes, 50)
    bits = rng.integers(0, 2**26, codes.size).astype(np.uint32)
    bits[::7] = 2**26 - 1  # all ones: -1 LSB for signed words
    bits[::11] = 2**25  # the most negative word
    v = D.decode(codes, bits)
    for m in D:
        sel = codes == m.id_code
        assert np.array_equal(v[sel], m.decode(bits[sel])), m.name


def test_numpy_and_compiled_value_decoders_are_bit_identical():
    """Small batches decode with NumPy, large ones with the numba kernel (issue 17: no numba import
    for small files): the same float64 bits, NaN for unknown codes, whatever the data bits."""
    from lvdc.telemetry import dictionary as dm

    rng = np.random.default_rng(17)
    n = 200_000
    ids = rng.integers(0, 4096, n).astype(np.int64)  # mostly codes not in the dictionary
    ids[: n // 2] = rng.choice(D.codes, n // 2)
    bits = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)  # bits above 26 too
    bits[::7] = 2**26 - 1
    bits[::11] = 2**25
    t = D._tables
    a = dm._decode_values_numpy(ids, bits, t["smask"], t["mult"])
    b = dm._decode_values_kernel()(ids, bits, t["smask"], t["mult"])
    assert a.dtype == b.dtype == np.float64
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    unknown = ~D.known(ids)
    assert unknown.any() and np.isnan(a[unknown]).all() and not np.isnan(a[~unknown]).any()
    # Dictionary.decode takes either path by size and gives the same answer
    assert np.array_equal(D.decode(ids[:1000], bits[:1000]), b[:1000], equal_nan=True)


def test_small_recording_summary_imports_no_numba():
    """``lvdc info`` on a small file must not pay the numba import (issue 17: start-up < 0.5 s);
    the command imports lvdc.decoders.decode (expand_paths) and lvdc.decoders.station."""
    import subprocess
    import sys
    from pathlib import Path

    sample = Path(__file__).resolve().parent.parent / "samples" / "sa203-bda-clean.lvdc"
    code = (
        "import sys, lvdc.cli, lvdc.decoders.decode, lvdc.decoders.station as s\n"
        f"r = s.summarize_recording({str(sample)!r})\n"
        "assert r['frames']['good'] > 0, r\n"
        "assert 'numba' not in sys.modules, sorted(m for m in sys.modules if 'numba' in m)[:5]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parent.parent)
