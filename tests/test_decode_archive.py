"""`lvdc decode`: station recordings to the Parquet archive and MCAP (issue 7)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from decode_fixtures import D, GRR_NS, lvdc_stream, write_pass
from lvdc.archive.build import build_archive
from lvdc.cli import EXIT_ANOMALIES, EXIT_ERROR, EXIT_OK, cli
from lvdc.decoders.decode import Q_ALSO_RECEIVED, Q_CRC_FRAME
from lvdc.errors import DictionaryMismatchError, RecordingError

ms_ns = 1_000_000


@pytest.fixture(scope="module")
def passes(tmp_path_factory):
    """Three passes over 0-900 s: BDA 0-400 s, CYI 300-700 s (overlap 300-400 s, clock +7 ms), and
    CRO 780-900 s (clock -3 ms), leaving a gap from 700 to 780 s."""
    root = tmp_path_factory.mktemp("passes")
    sent = lvdc_stream(0.0, 900.0)
    write_pass(root / "bda.lvdc", sent, "BDA", 0.0, 400.0)
    write_pass(root / "cyi.lvdc", sent, "CYI", 300.0, 700.0, clock_offset_ns=7 * ms_ns)
    write_pass(root / "cro.lvdc", sent, "CRO", 780.0, 900.0, clock_offset_ns=-3 * ms_ns)
    return root, sent


def _samples(archive):
    return pd.read_parquet(archive / "samples").sort_values("t_grr_s").reset_index(drop=True)


def _received(sent):
    sel = (sent.t_grr_s < 700.0) | ((sent.t_grr_s >= 780.0) & (sent.t_grr_s < 900.0))
    return sel


def test_every_received_word_exactly_once_with_its_value(passes, tmp_path):
    root, sent = passes
    m = build_archive([root], tmp_path / "arch")
    assert m["status"] == "clean" and m["reconciles"]
    s = _samples(tmp_path / "arch")
    rx = _received(sent)
    assert len(s) == int(rx.sum())
    # same order: the sent words inside coverage, in mission time
    np.testing.assert_array_equal(s["raw"].to_numpy(), sent.bits[rx])
    ids = s["id_octal"].astype(str).map(lambda o: int(o, 8)).to_numpy()
    np.testing.assert_array_equal(ids, sent.id_code[rx])
    lsb = np.array([D[int(c)].lsb for c in sent.id_code[rx]])
    assert np.all(np.abs(s["value"].to_numpy() - sent.value[rx]) <= lsb / 2)
    # mission time rebuilt from the station tags and TASEC: within two word periods of sending
    assert np.all(np.abs(s["t_grr_s"].to_numpy() - sent.t_grr_s[rx]) < 2 * 4.167e-3)


def test_overlap_is_kept_once_and_clock_offsets_are_found(passes, tmp_path):
    root, sent = passes
    m = build_archive([root], tmp_path / "arch")
    by = {p["station"]: p for p in m["passes"]}
    n_overlap = int(((sent.t_grr_s >= 300) & (sent.t_grr_s < 400)).sum())
    assert by["CYI"]["words_dropped_duplicate_received"] == n_overlap
    assert by["BDA"]["words_kept_also_received"] == n_overlap
    assert abs(by["BDA"]["clock_offset_ns"]) < 3 * ms_ns
    assert abs(by["CYI"]["clock_offset_ns"] - 7 * ms_ns) < 3 * ms_ns
    assert abs(by["CRO"]["clock_offset_ns"] + 3 * ms_ns) < 3 * ms_ns
    s = _samples(tmp_path / "arch")
    both = s[(s.t_grr_s > 301) & (s.t_grr_s < 399)]
    assert (both.station == "BDA").all() and ((both.quality & Q_ALSO_RECEIVED) != 0).all()
    assert len(m["gaps"]) == 1 and 699 < m["gaps"][0]["from_t_grr_s"] < 701 and 779 < m["gaps"][0]["to_t_grr_s"] < 781


def test_parquet_types_metadata_and_readers(passes, tmp_path):
    root, _ = passes
    build_archive([root], tmp_path / "arch")
    s = pd.read_parquet(tmp_path / "arch" / "samples")
    assert str(s["time"].dtype) == "datetime64[ns, UTC]"
    assert s["time"].min() > pd.Timestamp("1966-07-05T14:53:00Z")
    f = next((tmp_path / "arch" / "samples").rglob("*.parquet"))
    md = pq.read_metadata(f)
    kv = md.metadata
    assert json.loads(kv[b"lvdc.dictionary"])["sha256"] == D.sha256
    schema = pq.read_schema(f)
    assert schema.field("t_grr_s").metadata[b"unit"] == b"s"
    # zstd, but for a file too small to gain from it (issue 17: lvdc.archive.parquet.SMALL_FILE_ROWS)
    from lvdc.archive.parquet import SMALL_FILE_ROWS

    small = md.row_group(0).num_rows < SMALL_FILE_ROWS
    assert md.row_group(0).column(0).compression == ("UNCOMPRESSED" if small else "ZSTD")
    assert md.row_group(0).sorting_columns[0].column_index == 0  # declared sorted by time
    t = pq.read_table(f).column("time").to_numpy()
    assert np.all(np.diff(t.astype("int64")) >= 0)  # sorted by time
    wide = pd.read_parquet(tmp_path / "arch" / "groups" / "navigation")
    assert {"XS", "XDS", "cycle", "row_t_grr_s", "XS_time", "XS_t_grr_s"} <= set(wide.columns)  # each value at its time
    nav_schema = pq.read_schema(next((tmp_path / "arch" / "groups" / "navigation").rglob("*.parquet")))
    assert nav_schema.field("XS").metadata[b"unit"] == b"m"
    ev = pd.read_parquet(tmp_path / "arch" / "events")
    assert set(ev.kind) == {"interrupt", "switch_selector", "time_base"}
    tb = ev[ev.kind == "time_base"]
    assert list(tb.code) == [4]  # the stream is in time base 4 throughout: one event, when first seen
    intr = ev[ev.kind == "interrupt"]
    assert (intr.code == 0o101010100).all()
    assert np.all(np.abs(intr.t_grr_s - intr.t_event_grr_s - 0.35) < 0.01)


def test_duckdb_and_polars_read_the_dataset(passes, tmp_path):
    import duckdb
    import polars as pl

    root, _ = passes
    m = build_archive([root], tmp_path / "arch")
    glob = f"{tmp_path / 'arch'}/samples/**/*.parquet"
    con = duckdb.connect()
    n, stations, ttype = con.execute(
        f"select count(*), count(distinct station), any_value(typeof(time)) from read_parquet('{glob}', "
        "hive_partitioning=true)").fetchall()[0]
    assert n == m["totals"]["samples"] and stations == 3
    assert ttype in ("TIMESTAMPTZ_NS", "TIMESTAMP WITH TIME ZONE")  # UTC-adjusted; DuckDB 2 keeps the ns
    kv = con.execute(f"select decode(value) from parquet_kv_metadata('{glob}') "
                     "where decode(key) = 'lvdc.columns' limit 1").fetchall()[0][0]
    assert json.loads(kv)["t_grr_s"]["unit"] == "s"
    df = pl.scan_parquet(glob, hive_partitioning=True).collect()
    assert df.height == n and df.schema["time"] == pl.Datetime("ns", "UTC")
    assert set(df["station"].unique()) == {"BDA", "CYI", "CRO"}


def test_mcap_reads_back_message_for_message(passes, tmp_path):
    from mcap.reader import make_reader

    from lvdc.archive.mcap_export import EXTRA_TOPICS

    root, _ = passes
    m = build_archive([root], tmp_path / "arch", mcap_path=tmp_path / "out.mcap")
    s = _samples(tmp_path / "arch")
    with open(tmp_path / "out.mcap", "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        msgs = list(r.iter_messages(log_time_order=False))
    assert summary.statistics.message_count == len(msgs) == m["mcap"]["messages"]
    log_times = [msg.log_time for _, _, msg in msgs]
    assert log_times == sorted(log_times)  # written in global time order
    msgs = [x for x in msgs if x[1].topic not in EXTRA_TOPICS]  # the samples (beside: events, ground track)
    assert len(msgs) == m["mcap"]["sample_messages"] == len(s)
    topics = {ch.topic for ch in summary.channels.values()}
    assert "/lvdc/navigation" in topics
    nav = next(ch for ch in summary.channels.values() if ch.topic == "/lvdc/navigation")
    assert json.loads(nav.metadata["units"])["XS"] == "m"
    from mcap_protobuf.decoder import DecoderFactory  # the samples are protobuf (issue 17)

    sch = summary.schemas[msgs[0][1].schema_id]
    assert sch.encoding == "protobuf" and msgs[0][1].message_encoding == "protobuf"
    first = DecoderFactory().decoder_for("protobuf", sch)(msgs[0][2].data)
    assert first.t_grr_s == pytest.approx(s["t_grr_s"].iloc[0])
    # 1966 is before the Unix epoch: log_time counts from GRR, and the metadata says so
    assert m["mcap"]["log_time_epoch"] == "grr"
    assert msgs[0][2].log_time == pytest.approx(max(0.0, s["t_grr_s"].iloc[0] * 1e9), abs=2e4)


def test_damage_decode_survives_and_undamaged_frames_match_the_clean_decode(passes, tmp_path):
    root, sent = passes
    clean = build_archive([root], tmp_path / "clean")
    dmg = tmp_path / "damaged"
    dmg.mkdir()
    rng = np.random.default_rng(7)
    for name in ("bda.lvdc", "cyi.lvdc", "cro.lvdc"):
        data = bytearray((root / name).read_bytes())
        hb = 200  # keep the header intact
        flips = rng.random(len(data) * 8) < 1e-4  # bit error rate 1e-4
        idx = np.flatnonzero(flips)
        idx = idx[idx >= hb * 8]
        for bit in idx.tolist():
            data[bit // 8] ^= 1 << (bit % 8)
        pos = int(rng.integers(hb, len(data)))
        data[pos:pos] = rng.integers(0, 256, 333, dtype=np.uint8).tobytes()  # garbage
        if name == "cro.lvdc":
            data = data[: len(data) - 1000]  # truncated
        (dmg / name).write_bytes(bytes(data))
    shutil.copy(root / "bda.lvdc", dmg / "bda-copy.lvdc")  # one pass duplicated under another name
    r = CliRunner().invoke(cli, ["decode", str(dmg), "--out", str(tmp_path / "arch"), "--json"])
    assert r.exit_code == EXIT_ANOMALIES, r.output
    m = json.loads(r.output)
    assert m["reconciles"]
    s = _samples(tmp_path / "arch")
    c = _samples(tmp_path / "clean")
    trusted = s[(s.quality & Q_CRC_FRAME) == 0]
    # every trusted sample of the damaged decode is a sample of the clean decode (same word, same time)
    ck = set(zip(c["raw"], c["id_octal"].astype(str), np.round(c["t_grr_s"], 2)))
    tk = list(zip(trusted["raw"], trusted["id_octal"].astype(str), np.round(trusted["t_grr_s"], 2)))
    assert sum(k in ck for k in tk) == len(tk)
    # and the copy of BDA's pass added nothing: all its words were recognised as received twice
    copy = next(p for p in m["passes"] if p["file"].endswith("bda-copy.lvdc"))
    assert copy["samples"] <= copy["words_read"] - copy["words_dropped_duplicate_received"]
    assert len(c) == clean["totals"]["samples"]


def test_dictionary_mismatch_is_refused_unless_given(tmp_path):
    other = tmp_path / "other.csv"
    from importlib import resources

    csv_text = resources.files("lvdc.telemetry").joinpath("data/sa203.csv").read_text()
    other.write_text(csv_text.replace("# dictionary: SA-203", "# dictionary: SA-203-test")
                     .replace("3534,ALT,h,ALTITUDE ABOVE THE FISCHER ELLIPSOID,m,23", "3534,ALT,h,ALTITUDE ABOVE THE FISCHER ELLIPSOID,m,24"))
    bad = tmp_path / "rec"
    bad.mkdir()
    sent = lvdc_stream(0.0, 30.0)
    from lvdc.telemetry.dictionary import load_dictionary

    d2 = load_dictionary(other)
    import lvdc.telemetry.recording as rec
    from lvdc.telemetry.words import pack_telemetry_words

    h = rec.RecordingHeader(station="BDA", acquisition_ns=GRR_NS, dictionary_name=d2.name,
                            dictionary_sha256=d2.sha256, slots_per_frame=8)
    words = pack_telemetry_words(sent.id_code, sent.bits)
    rec.write_recording(bad / "x.lvdc", h, GRR_NS + np.rint(sent.t_grr_s * 1e9).astype(np.int64), words)
    with pytest.raises(DictionaryMismatchError, match="pass the matching dictionary"):
        build_archive([bad], tmp_path / "a1")
    r = CliRunner().invoke(cli, ["decode", str(bad), "--out", str(tmp_path / "a2")])
    assert r.exit_code == EXIT_ERROR and "dictionary" in r.output
    r = CliRunner().invoke(cli, ["decode", str(bad), "--out", str(tmp_path / "a3"), "--dictionary", str(other)])
    assert r.exit_code == EXIT_OK, r.output


def test_unreadable_inputs(tmp_path, passes):
    root, _ = passes
    junk = tmp_path / "junk.lvdc"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(RecordingError, match="no readable recording"):
        build_archive([junk], tmp_path / "a")
    r = CliRunner().invoke(cli, ["decode", str(junk), str(root / "bda.lvdc"), "--out", str(tmp_path / "b")])
    assert r.exit_code == EXIT_ERROR
    m = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert m["unreadable"] and m["passes"][0]["station"] == "BDA"


def test_archive_is_replaced_atomically(passes, tmp_path):
    root, _ = passes
    out = tmp_path / "arch"
    build_archive([root / "bda.lvdc"], out)
    first = json.loads((out / "manifest.json").read_text())
    build_archive([root], out, overwrite=True)  # an existing archive is replaced only when asked (issue 12)
    second = json.loads((out / "manifest.json").read_text())
    assert len(first["passes"]) == 1 and len(second["passes"]) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["arch"]  # no temporary folder or lock left beside it


def test_samples_file_is_sorted_even_when_batches_arrive_out_of_order(tmp_path):
    from types import SimpleNamespace

    from lvdc.archive.parquet import SamplesWriter
    from lvdc.decoders.decode import SampleBatch

    info = SimpleNamespace(station="BDA", index=0, pass_id="BDA-00")
    w = SamplesWriter(tmp_path, "SA-203", info, D)

    def batch(t0):
        t = GRR_NS + np.arange(t0, t0 + 5, dtype=np.int64) * 10**9
        n = t.size
        return SampleBatch(info=info, time_ns=t, t_grr_s=(t - GRR_NS) / 1e9, id_code=np.full(n, 0o44, np.uint16),
                           data_bits=np.arange(n, dtype=np.uint32), value=np.zeros(n), quality=np.zeros(n, np.uint8),
                           frame=np.arange(n), byte_offset=np.arange(n))

    w.write(batch(100))
    w.write(batch(0))  # an earlier batch after a later one (frames out of order across buffers)
    p = w.close()
    t = pq.read_table(p).column("t_grr_s").to_numpy()
    assert np.all(np.diff(t) >= 0) and t.size == 10


def test_events_table_orders_by_time_then_pass_id_text_and_formats_octal_codes():
    # Ties in time across passes sort by the pass id as text ("pass-10" before "pass-9"), chunks
    # may hold one value or several per string column, and codes keep nine octal digits.
    from lvdc.archive.parquet import events_table as _events_table

    chunks = [
        {"time_ns": np.array([30, 10]), "t_grr_s": np.array([3.0, 1.0]), "t_event_grr_s": np.array([np.nan, 0.5]),
         "kind": np.full(2, "interrupt"), "name": np.full(2, "INTW"), "code": np.array([0o7, 0o777777777]),
         "station": np.full(2, "BDA"), "pass_id": np.full(2, "pass-9")},
        {"time_ns": np.array([10, 20]), "t_grr_s": np.array([1.0, 2.0]), "t_event_grr_s": np.array([1.0, 2.0]),
         "kind": np.array(["time_base", "switch_selector"]), "name": np.array(["TBN", "SSW"]),
         "code": np.array([4, 0o1234]), "station": np.array(["CYI", "BDA"]), "pass_id": np.array(["pass-10", "pass-10"])},
    ]
    t = _events_table(chunks).to_pydict()
    assert t["t_grr_s"] == [1.0, 1.0, 2.0, 3.0]
    assert t["pass_id"] == ["pass-10", "pass-9", "pass-10", "pass-9"]
    assert t["name"] == ["TBN", "INTW", "SSW", "INTW"] and t["station"] == ["CYI", "BDA", "BDA", "BDA"]
    assert t["code_octal"] == ["000000004", "777777777", "000001234", "000000007"]
    assert _events_table([]).num_rows == 0
