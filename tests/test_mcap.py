"""MCAP export (issue 12 finding 9, issue 17): bad times are issue rows, every message is valid for
Foxglove, says where it came from, and the export streams in time order."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decode_fixtures import D, GRR_NS, lvdc_stream
from lvdc.archive.mcap_export import EXTRA_TOPICS, field_names, write_mcap
from lvdc.archive.parquet import SAMPLE_SCHEMA
from lvdc.errors import ArchiveError
from lvdc.decoders.decode import QUALITY_FLAGS, Q_ALSO_RECEIVED, Q_CRC_FRAME
from lvdc.telemetry.recording import RecordingHeader, frames_for_words, pack_frames
from lvdc.telemetry.words import pack_telemetry_words

s_ns = 1_000_000_000
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
NAMES = ["XS", "XDS", "1/R", "F/M", "T(I)", "PSI(T)", "(M/F)I", "(M/F)S", "CHIX", "TASEC", "EMR"]


def _pass(station, pass_id, t_ns, names, values=None, quality=None, source="realtime", receipt_ns=None):
    n = len(t_ns)
    return {"station": station, "pass_id": pass_id, "t_ns": np.asarray(t_ns, np.int64), "names": list(names),
            "values": np.arange(n, dtype=float) * 0.5 + 0.1 if values is None else np.asarray(values, float),
            "quality": np.zeros(n, np.uint8) if quality is None else np.asarray(quality, np.uint8),
            "source": source, "receipt_ns": receipt_ns}


def _archive(root: Path, passes, grr_ns=GRR_NS, mission="SA-203", row_group_size=None) -> Path:
    """A samples archive as build_archive lays it out (time-sorted files, hive partitions)."""
    for k, p in enumerate(passes):
        d = root / "samples" / f"mission={mission}" / f"station={p['station']}"
        d.mkdir(parents=True, exist_ok=True)
        n = p["t_ns"].size
        order = np.argsort(p["t_ns"], kind="stable")
        t = p["t_ns"][order]
        names = [p["names"][i] for i in order]
        cols = {
            "time": pa.array(t, pa.timestamp("ns", tz="UTC")),
            "t_grr_s": pa.array((t - grr_ns) / 1e9),
            "id_octal": pa.array([D[nm].id_octal if nm in D else "????" for nm in names]).dictionary_encode(),
            "name": pa.array(names).dictionary_encode(),
            "value": pa.array(p["values"][order]),
            "raw": pa.array(np.zeros(n, np.uint32)),
            "source": pa.array([p["source"]] * n).dictionary_encode(),
            "pass_id": pa.array([p["pass_id"]] * n).dictionary_encode(),
            "quality": pa.array(p["quality"][order]),
            "frame": pa.array(np.arange(n, dtype=np.int64) // 4),
            "byte_offset": pa.array(200 + np.arange(n, dtype=np.int64) * 5),
        }
        fields = [SAMPLE_SCHEMA.field(c) for c in cols]
        if p["receipt_ns"] is not None:
            cols["receipt_time"] = pa.array(np.asarray(p["receipt_ns"], np.int64)[order], pa.timestamp("ns", tz="UTC"))
            fields.append(pa.field("receipt_time", pa.timestamp("ns", tz="UTC")))
        stem = "compressed" if p["source"] == "compressed" else f"pass-{k:02d}"
        pq.write_table(pa.Table.from_arrays(list(cols.values()), schema=pa.schema(fields)), d / f"{stem}.parquet",
                       sorting_columns=[pq.SortingColumn(0)],  # declared sorted, as SamplesWriter does
                       row_group_size=row_group_size)
    manifest = {"mission": mission, "dictionary": {"name": D.name, "sha256": D.sha256}, "grr_utc_ns": grr_ns,
                "grr_utc": str(np.datetime64(grr_ns, "ns")) + "Z",
                "passes": [{"file": f"/rec/{p['pass_id']}.lvdc", "pass_id": p["pass_id"], "station": p["station"]}
                           for p in passes]}
    root.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").write_text(json.dumps(manifest))
    (root / "_dictionary.json").write_text(json.dumps(D.to_rows()))
    return root


def _read(path):
    """(summary, metadata, [(channel, message, payload)]): every message decoded by its schema, the
    samples' protobuf by mcap-protobuf-support (the protobuf package) into the dict the JSON
    messages were (``_as_dict``), each checked to re-serialize to its exact bytes."""
    from mcap.decoder import DecoderFactory as JsonFactory
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    class Json(JsonFactory):
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory(), Json()])
        summary = r.get_summary()
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        msgs = []
        for sch, ch, msg, dec in r.iter_decoded_messages(log_time_order=False):
            if ch.message_encoding == "protobuf":
                assert sch.encoding == "protobuf" and dec.DESCRIPTOR.full_name == sch.name
                assert dec.SerializeToString(deterministic=True) == msg.data  # canonical: fields in order, no extras
                msgs.append((ch, msg, _as_dict(dec)))
            else:
                assert ch.message_encoding == "json" and sch.encoding == "jsonschema"
                msgs.append((ch, msg, dec))
    return summary, meta, msgs


def _as_dict(m) -> dict:
    """A sample message as the JSON message held it: timestamp as {sec, nsec}, source by its enum
    name, receipt_unix_ns None when absent (if the schema has it), only the quantity set."""
    d = m.DESCRIPTOR
    out = {"timestamp": {"sec": m.timestamp.seconds, "nsec": m.timestamp.nanos}, "time_unix_ns": m.time_unix_ns}
    if "receipt_unix_ns" in d.fields_by_name:
        out["receipt_unix_ns"] = m.receipt_unix_ns if m.HasField("receipt_unix_ns") else None
    out.update({"t_grr_s": m.t_grr_s, "station": m.station,
                "source": d.enum_types_by_name["Source"].values_by_number[m.source].name,
                "quality": m.quality, "quality_flags": list(m.quality_flags)})
    (set_,) = [f for f, _ in m.ListFields() if f.containing_oneof is not None and f.containing_oneof.name == "quantity"]
    out[set_.name] = getattr(m, set_.name)
    return out


def _fields(schema) -> set[str]:
    """The field names of a channel's schema (a JSON schema's properties, a protobuf message's fields)."""
    if schema.encoding == "jsonschema":
        return set(json.loads(schema.data)["properties"])
    return set(_message_descriptor(schema).fields_by_name)


def _message_descriptor(schema):
    from google.protobuf import descriptor_pb2, descriptor_pool

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:  # dependencies first, as the set lists them
        pool.Add(fd)
    return pool.FindMessageTypeByName(schema.name)


def _bits(v: float) -> bytes:
    """A double's 8 bytes: equal values compare equal, a NaN included (the value keeps NaN and
    infinities, which the JSON messages held as null)."""
    return struct.pack("<d", v)


def _comments(schema) -> dict[str, str]:
    """Field name -> the comment the FileDescriptorSet keeps on it (SourceCodeInfo)."""
    from google.protobuf import descriptor_pb2

    (fd,) = [f for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file if f.package == "lvdc"]
    out = {}
    for loc in fd.source_code_info.location:
        if len(loc.path) == 4 and tuple(loc.path[:3]) == (4, 0, 2):
            out[fd.message_type[0].field[loc.path[3]].name] = loc.leading_comments.strip()
    return out


def _value_field(payload, schema_fields):
    (k,) = [k for k in payload if k in schema_fields]
    return k


# --- finding: one bad time loses the whole MCAP ---------------------------------------------------

def test_a_sample_before_grr_is_an_issue_row_and_the_mcap_is_still_written(tmp_path):
    t = GRR_NS + np.array([-5 * s_ns, -2_000, 1 * s_ns, 2 * s_ns, 3 * s_ns])
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, ["XS"] * 5)])
    summary = write_mcap(arch, tmp_path / "o.mcap")
    assert summary["messages"] == 4 and summary["samples_bad_time"] == 1
    (iss,) = summary["issues"]
    assert iss["kind"] == "mcap_time" and iss["station"] == "BDA" and iss["pass_id"] == "bda"
    assert iss["file"] == "/rec/bda.lvdc" and iss["frame"] == 0 and iss["offset"] == 200
    assert "5.000 s before" in iss["detail"] and set(iss) == {"file", "station", "pass_id", "offset", "frame",
                                                               "kind", "detail", "length", "raw"}
    assert isinstance(iss["raw"], bytes)
    _, _, msgs = _read(tmp_path / "o.mcap")
    assert len(msgs) == 4
    # a word the clock estimate puts microseconds before GRR is held at log_time 0, not lost
    assert msgs[0][1].log_time == 0 and msgs[0][2]["t_grr_s"] == pytest.approx(-2e-6)


def test_times_no_foxglove_timestamp_can_hold_are_issue_rows(tmp_path):
    # 2^32 s after GRR is past the end of Foxglove's (uint32) seconds
    t = GRR_NS + np.array([1 * s_ns, 2 * s_ns, (2**32 + 5) * s_ns])
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, ["XS", "XS", "XS"])])
    summary = write_mcap(arch, tmp_path / "o.mcap")
    assert summary["messages"] == 2 and summary["samples_bad_time"] == 1
    assert [i["kind"] for i in summary["issues"]] == ["mcap_time"]


def test_bad_frame_time_tag_no_longer_loses_the_mcap(tmp_path):
    """End to end: a recording whose first frame's time tag is 5 s before GRR (a good CRC)."""
    from lvdc.archive.build import build_archive

    rec = tmp_path / "rec"
    rec.mkdir()
    sent = lvdc_stream(0.0, 60.0)
    t_station = GRR_NS + np.rint(sent.t_grr_s * 1e9).astype(np.int64)
    h = RecordingHeader(station="BDA", acquisition_ns=GRR_NS, dictionary_name=D.name, dictionary_sha256=D.sha256,
                        slots_per_frame=16, metadata={"mission": "SA-203", "grr_utc_ns": GRR_NS})
    counter, times, grid = frames_for_words(h, t_station, pack_telemetry_words(sent.id_code, sent.bits),
                                            start_ns=GRR_NS)
    times = times.copy()
    times[0] = GRR_NS - 5 * s_ns
    (rec / "bda.lvdc").write_bytes(h.pack() + pack_frames(h, counter, times, grid))
    m = build_archive([rec], tmp_path / "arch")  # the MCAP step alone (the archive records its issues)
    out = tmp_path / "o.mcap"
    summary = write_mcap(tmp_path / "arch", out)  # raised ArchiveError before: no file
    bad = summary["samples_bad_time"]
    assert bad > 0 and summary["sample_messages"] == m["totals"]["samples"] - bad
    assert {i["kind"] for i in summary["issues"]} == {"mcap_time"}
    assert {i["file"] for i in summary["issues"]} == {str(rec / "bda.lvdc")}
    _, _, msgs = _read(out)
    assert len(msgs) == summary["messages"]


def test_issue_rows_and_counts_do_not_depend_on_batches_or_the_read_ahead(tmp_path):
    """Batches are read and prepared on the reader thread, ahead of the merge; their issue rows and
    counts are applied in stream order, so a frame of bad times cut by batch boundaries is one row,
    and the rows, counts and messages are those of one batch a stream (issue 17)."""
    from mcap.reader import make_reader

    def bad_then_good(n_bad, n_good):
        return GRR_NS + np.concatenate([-(np.arange(n_bad, 0, -1) + 5) * s_ns, np.arange(1, n_good + 1) * s_ns])

    names = ["XS", "NOT_A_QUANTITY", "YS", "ZS"] * 6
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", bad_then_good(10, 14), names),
                                     _pass("CYI", "cyi", bad_then_good(7, 17), names)])
    runs = {}
    for rows in (1 << 16, 3, 2, 1):
        out = tmp_path / f"o{rows}.mcap"
        s = write_mcap(arch, out, _batch_rows=rows)
        with out.open("rb") as f:
            msgs = [(ch.topic, m.log_time, m.sequence, m.data) for _, ch, m in make_reader(f).iter_messages()]
        runs[rows] = (s["issues"], s["samples_bad_time"], s["samples_unknown_name"], s["messages"], msgs)
    one = runs[1 << 16]
    # four rows a frame: BDA's ten bad rows are frames 0, 1 and half of 2, CYI's seven 0 and most of 1
    assert [(i["pass_id"], i["frame"]) for i in one[0]] == [("bda", 0), ("bda", 1), ("bda", 2),
                                                            ("cyi", 0), ("cyi", 1)]
    assert one[1] == 7 + 5 and one[2] == 12  # bad times of known quantities; unknown names (all times)
    for rows, got in runs.items():
        assert got == one, rows


# --- finding: no samples crashes the export -------------------------------------------------------

@pytest.mark.parametrize("layout", ["no_samples_dir", "empty_samples_dir", "empty_file"])
def test_no_samples_gives_a_valid_empty_mcap(tmp_path, layout):
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", [GRR_NS], ["XS"])] if layout == "empty_file" else [])
    if layout == "empty_samples_dir":
        (arch / "samples" / "mission=SA-203").mkdir(parents=True)
    if layout == "empty_file":  # a pass file with the schema and no rows
        f = next((arch / "samples").rglob("*.parquet"))
        pq.write_table(pq.read_table(f).slice(0, 0), f)
    summary = write_mcap(arch, tmp_path / "o.mcap")
    assert summary["messages"] == 0 and summary["issues"] == []
    s, meta, msgs = _read(tmp_path / "o.mcap")
    assert msgs == [] and s.statistics.message_count == 0
    groups = len({m.group for m in D})
    assert len(s.channels) == summary["channels"] == groups + 3  # and the events, issues and ground track
    assert len(s.schemas) == groups + 2  # and foxglove.Log, foxglove.LocationFix
    assert meta["lvdc"]["log_time_epoch"] == "grr"


# --- finding: reconstructed samples carry no field saying so; quality flags -----------------------

def test_every_message_says_its_source_and_quality_flags(tmp_path):
    t = GRR_NS + np.arange(1, 7) * s_ns
    q = [0, Q_CRC_FRAME, Q_ALSO_RECEIVED | Q_CRC_FRAME, 0, 0, 0]
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t[:3], ["XS"] * 3, quality=q[:3]),
                                     _pass("BDA", "BDA-dump", t[3:], ["CHIX"] * 3, source="compressed")])
    write_mcap(arch, tmp_path / "o.mcap")
    s, _, msgs = _read(tmp_path / "o.mcap")
    got = [(p["source"], p["quality"], p["quality_flags"]) for _, _, p in msgs]
    assert got == [("realtime", 0, []), ("realtime", 1, ["crc_frame"]), ("realtime", 9, ["crc_frame", "also_received"]),
                   ("compressed", 0, []), ("compressed", 0, []), ("compressed", 0, [])]
    for ch in s.channels.values():  # the sample schemas: source an enum of the names, flags strings
        if ch.topic in EXTRA_TOPICS:
            continue
        d = _message_descriptor(s.schemas[ch.schema_id])
        assert [v.name for v in d.enum_types_by_name["Source"].values] == ["realtime", "compressed", "other"]
        assert d.fields_by_name["source"].enum_type is d.enum_types_by_name["Source"]
        flags = d.fields_by_name["quality_flags"]
        assert flags.is_repeated and flags.type == flags.TYPE_STRING
        assert f"{Q_CRC_FRAME}=crc_frame" in _comments(s.schemas[ch.schema_id])["quality"]
    assert list(QUALITY_FLAGS)[:4] == ["crc_frame", "invalid", "unknown_id", "also_received"]


# --- finding: timestamp.sec negative, refused by foxglove-sdk -------------------------------------

@pytest.mark.parametrize("grr_ns", [GRR_NS, 1_700_000_000 * s_ns], ids=["1966_grr_epoch", "2023_unix_epoch"])
def test_every_timestamp_is_a_valid_foxglove_timestamp_on_the_log_time_epoch(tmp_path, grr_ns):
    from foxglove.messages import Timestamp

    rng = np.random.default_rng(1)
    t = grr_ns + np.sort(rng.integers(-900_000_000, 4_000 * s_ns, 300))
    arch = _archive(tmp_path / "a", [_pass("CYI", "cyi", t, rng.choice(NAMES, t.size))], grr_ns=grr_ns)
    summary = write_mcap(arch, tmp_path / "o.mcap")
    _, meta, msgs = _read(tmp_path / "o.mcap")
    epoch = "grr" if grr_ns < 0 else "unix"
    assert summary["log_time_epoch"] == meta["lvdc"]["log_time_epoch"] == epoch
    assert len(msgs) == t.size
    for (_, msg, p), true_ns in zip(msgs, t):
        ts = p["timestamp"]
        assert 0 <= ts["sec"] < 2**32 and 0 <= ts["nsec"] < s_ns
        fts = Timestamp(sec=ts["sec"], nsec=ts["nsec"])  # raises OverflowError for a negative sec
        assert (fts.sec, fts.nsec) == (ts["sec"], ts["nsec"])
        assert ts["sec"] * s_ns + ts["nsec"] == msg.log_time == msg.publish_time  # the same epoch as log_time
        assert p["time_unix_ns"] == true_ns  # the true UTC, beside
        expect = max(true_ns - grr_ns, 0) if epoch == "grr" else true_ns
        assert msg.log_time == expect
        assert p["t_grr_s"] == (true_ns - grr_ns) / 1e9


def test_publish_time_is_the_receipt_time_when_the_archive_has_it(tmp_path):
    t = GRR_NS + np.arange(1, 4) * s_ns
    arch = _archive(tmp_path / "a", [_pass("BDA", "BDA-dump", t, ["CHIX"] * 3, source="compressed",
                                           receipt_ns=t + 7 * s_ns)])
    write_mcap(arch, tmp_path / "o.mcap")
    _, _, msgs = _read(tmp_path / "o.mcap")
    assert [m.publish_time - m.log_time for _, m, _ in msgs] == [7 * s_ns] * 3
    assert [p["receipt_unix_ns"] for _, _, p in msgs] == list(t + 7 * s_ns)


# --- finding: six field names are not addressable in Foxglove's message paths ---------------------

def test_field_names_are_message_path_identifiers_with_the_mnemonic_kept(tmp_path):
    fn = field_names([m.name for m in D])
    assert {k: fn[k] for k in ("1/R", "F/M", "T(I)", "PSI(T)", "(M/F)I", "(M/F)S", "XS")} == {
        "1/R": "R_INV", "F/M": "F_OVER_M", "T(I)": "T_I", "PSI(T)": "PSI_T", "(M/F)I": "M_OVER_F_I",
        "(M/F)S": "M_OVER_F_S", "XS": "XS"}
    assert all(IDENT.match(v) for v in fn.values()) and len(set(fn.values())) == len(fn)
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", GRR_NS + np.arange(1, len(NAMES) + 1) * s_ns, NAMES)])
    write_mcap(arch, tmp_path / "o.mcap")
    s, _, msgs = _read(tmp_path / "o.mcap")
    for ch in s.channels.values():
        props = _fields(s.schemas[ch.schema_id])
        assert all(IDENT.match(k) for k in props)
        if ch.topic in EXTRA_TOPICS:  # foxglove.* messages: their own fields
            continue
        doc = _comments(s.schemas[ch.schema_id])
        mn = json.loads(ch.metadata["mnemonics"])
        units = json.loads(ch.metadata["units"])
        for field, mnemonic in mn.items():
            assert field in props and doc[field].startswith(f"{mnemonic} [{D[mnemonic].unit}]")
            assert units[field] == D[mnemonic].unit
    nav = next(ch for ch in s.channels.values() if ch.topic == "/lvdc/navigation")
    assert json.loads(nav.metadata["mnemonics"])["R_INV"] == "1/R"
    assert json.loads(nav.metadata["id_octal"])["R_INV"] == D["1/R"].id_octal
    for ch, _, p in msgs:
        assert all(IDENT.match(k) for k in p)


def test_field_name_collisions_are_resolved_deterministically():
    fn = field_names(["A/B", "A_OVER_B", "X(1)", "X_1", "quality", "9X", "", "é"])
    assert len(set(fn.values())) == len(fn) and all(IDENT.match(v) for v in fn.values())
    assert fn["A_OVER_B"] == "A_OVER_B" and fn["X_1"] == "X_1"  # an identifier keeps its name
    assert fn["A/B"] != "A_OVER_B" and fn["quality"] != "quality"  # never a reserved field
    assert fn == field_names(["A/B", "A_OVER_B", "X(1)", "X_1", "quality", "9X", "", "é"])
    # the other names of a sample message's protobuf scope: the oneof, the enum and its values
    scope = ["quantity", "Source", "realtime", "compressed", "other", "_receipt_unix_ns"]
    fn = field_names(scope + ["XS"])
    assert all(fn[k] != k for k in scope) and fn["XS"] == "XS" and len(set(fn.values())) == len(fn)


# --- issue 17: the samples as protobuf -------------------------------------------------------------

def _rows_renamed(arch: Path, rename: dict) -> list[dict]:
    """Rewrite the archive's dictionary with some mnemonics or groups renamed (hostile names)."""
    rows = json.loads((arch / "_dictionary.json").read_text())
    for r in rows:
        r["name"] = rename.get(r["name"], r["name"])
        r["group"] = rename.get("group:" + r["group"], r["group"])
    (arch / "_dictionary.json").write_text(json.dumps(rows))
    return rows


def test_the_schema_is_a_file_descriptor_set_protobuf_builds_as_documented(tmp_path):
    """The hand-encoded FileDescriptorSet: the protobuf package builds it (DescriptorPool), with the
    documented numbers, types, oneof and enum, the comments holding the mnemonic and unit, and a
    group or mnemonic that is no identifier or a reserved name still gives a valid message."""
    from google.protobuf.descriptor import FieldDescriptor as F

    t = GRR_NS + np.arange(1, 5) * s_ns
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, ["XS", "quantity", "realtime", "CHIX"],
                                           receipt_ns=t + 1)])
    _rows_renamed(arch, {"YS": "quantity", "ZS": "realtime", "group:guidance": "guid-ance 2"})
    write_mcap(arch, tmp_path / "o.mcap")
    s, _, msgs = _read(tmp_path / "o.mcap")
    by_topic = {ch.topic: s.schemas[ch.schema_id] for ch in s.channels.values()}
    nav = _message_descriptor(by_topic["/lvdc/navigation"])
    assert nav.full_name == "lvdc.navigation" and nav.file.name == "lvdc/navigation.proto"
    assert nav.file.dependencies[0].name == "google/protobuf/timestamp.proto"
    fixed = [(f.name, f.number, f.type) for f in nav.fields if f.number < 16]
    assert fixed == [("timestamp", 1, F.TYPE_MESSAGE), ("time_unix_ns", 2, F.TYPE_SINT64),
                     ("receipt_unix_ns", 3, F.TYPE_SINT64), ("t_grr_s", 4, F.TYPE_DOUBLE),
                     ("station", 5, F.TYPE_STRING), ("source", 6, F.TYPE_ENUM), ("quality", 7, F.TYPE_UINT32),
                     ("quality_flags", 8, F.TYPE_STRING)]
    assert nav.fields_by_name["timestamp"].message_type.full_name == "google.protobuf.Timestamp"
    assert nav.fields_by_name["receipt_unix_ns"].has_presence  # proto3 optional: absent is not 0
    values = [f for f in nav.fields if f.number >= 16]
    nav_rows = [m for m in D if m.group == "navigation"]
    assert [f.number for f in values] == list(range(16, 16 + len(nav_rows)))
    assert all(f.type == F.TYPE_DOUBLE and f.containing_oneof.name == "quantity" for f in values)
    assert [f.json_name for f in nav.fields] == [f.name for f in nav.fields]
    fn = field_names([r["name"] for r in json.loads((arch / "_dictionary.json").read_text())])
    renamed = {"YS": "quantity", "ZS": "realtime"}
    assert [f.name for f in values] == [fn[renamed.get(m.name, m.name)] for m in nav_rows]
    assert "quantity" not in [f.name for f in values] and "realtime" not in [f.name for f in values]
    assert _comments(by_topic["/lvdc/navigation"])["XS"].startswith("XS [m]: ")
    # a group that is no identifier: its topic kept, its message an identifier
    assert by_topic["/lvdc/guid-ance 2"].name == "lvdc.guid_ance_2"
    assert _message_descriptor(by_topic["/lvdc/guid-ance 2"]).full_name == "lvdc.guid_ance_2"
    got = {(ch.topic, k) for ch, _, p in msgs for k in p if k in json.loads(ch.metadata["mnemonics"])}
    assert got == {("/lvdc/navigation", "XS"), ("/lvdc/navigation", fn["quantity"]),
                   ("/lvdc/navigation", fn["realtime"]), ("/lvdc/guid-ance 2", "CHIX")}


_EPOCHS = st.sampled_from([GRR_NS, 1_700_000_000 * s_ns])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(-2**62, 2**62), st.integers(-2**62, 2**62), st.booleans(),
                          st.integers(0, 2**64 - 1), st.integers(0, 255),
                          st.sampled_from(["realtime", "compressed", "x"]), st.sampled_from(NAMES)),
                min_size=1, max_size=40), _EPOCHS)
def test_property_the_kernel_encodes_what_the_protobuf_library_decodes(rows, grr_ns):
    """Varints, ZigZag sint64 and doubles (any bits: NaN payloads, infinities, -0) from the compiled
    builder, against the protobuf package's own decoding, record header included; the bytes are
    the protobuf package's canonical serialization."""
    from google.protobuf import descriptor_pool, message_factory
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    from lvdc.archive.mcap_export import MAX_LOG_NS, _build, _descriptor_set, _Export

    rows = sorted(rows)  # a batch is in time order
    manifest = {"grr_utc_ns": grr_ns, "files": [], "passes": []}
    dict_rows = D.to_rows()
    ex = _Export(manifest, dict_rows, 64)
    n = len(rows)
    t = np.array([r[0] for r in rows], np.int64)
    x = {"t": t, "r": np.array([r[1] for r in rows], np.int64), "r_null": np.array([not r[2] for r in rows]),
         "v": np.array([r[3] for r in rows], np.uint64).view(np.float64), "q": np.array([r[4] for r in rows], np.uint8),
         "ctx": np.array([ex.ctx("CYI", r[5]) for r in rows], np.int64),
         "code": np.array([ex.name_code[r[6]] for r in rows], np.int64)}
    job = ex.job(x, np.zeros(len(ex.groups) + 4, np.int64), True)
    out = np.zeros(n * 200, np.uint8)
    rec_off, log, chan = np.zeros(n + 1, np.uint64), np.zeros(n, np.int64), np.zeros(n, np.int64)
    seq0 = job["seq"].copy()
    used = _build(job["t"], job["r"], job["has_r"], job["chan"], job["tail"], job["v"], job["et"], job["echan"],
                  job["epos"], job["xpay"], job["xoff"], job["seq"], job["base_ns"], job["grr_ns"], MAX_LOG_NS,
                  job["tgrr_exact"], job["frag"], job["foff"], out, rec_off, log, chan)
    buf = out[:used].tobytes()
    classes = {}
    for g in ex.groups:
        pool = descriptor_pool.DescriptorPool()
        for fd in FileDescriptorSet.FromString(_descriptor_set(g, [r for r in dict_rows if r["group"] == g],
                                                                ex.fields, True)).file:
            pool.Add(fd)
        classes[g] = message_factory.GetMessageClass(pool.FindMessageTypeByName(f"lvdc.{g}"))
    base = grr_ns if grr_ns < 0 else 0
    for i, (ti, ri, has_r, vbits, q, source, name) in enumerate(rows):
        rec = buf[int(rec_off[i]):int(rec_off[i + 1])]
        op, length, ch, seq, log_t, pub_t = struct.unpack_from("<BQHIQQ", rec)
        lg = min(max(ti - base, 0), MAX_LOG_NS)
        assert (op, length, log_t) == (5, len(rec) - 9, lg)
        assert pub_t == (ri - base if has_r and base <= ri <= base + MAX_LOG_NS else lg)
        group = D[name].group
        assert ch == ex.groups.index(group) + 1 and seq == seq0[ch]
        seq0[ch] += 1
        m = classes[group].FromString(rec[31:])
        assert rec[31:] == m.SerializeToString(deterministic=True)
        assert (m.timestamp.seconds, m.timestamp.nanos) == divmod(lg, s_ns)
        assert m.time_unix_ns == ti and m.HasField("receipt_unix_ns") == has_r
        assert m.receipt_unix_ns == (ri if has_r else 0)
        assert _bits(m.t_grr_s) == _bits((ti - grr_ns) / s_ns)  # Python's correctly rounded division
        assert m.station == "CYI" and m.source == {"realtime": 0, "compressed": 1, "x": 2}[source]
        assert m.quality == q and list(m.quality_flags) == [k for k, bit in QUALITY_FLAGS.items() if q & bit]
        assert m.WhichOneof("quantity") == ex.fields[name]
        assert struct.unpack("<Q", _bits(getattr(m, ex.fields[name])))[0] == vbits


def test_a_flipped_bit_in_a_chunk_is_caught_by_its_crc(tmp_path):
    """Corruption: one bit flipped in each chunk's records in turn (in the compressed bytes a
    decompression or CRC error; the reader never hands out a damaged protobuf message)."""
    import zstandard
    from mcap.exceptions import McapError
    from mcap.records import Chunk
    from mcap.stream_reader import CRCValidationError, StreamReader

    t = GRR_NS + np.arange(1, 3001) * s_ns // 10
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, (NAMES * 300)[:3000])])
    write_mcap(arch, tmp_path / "o.mcap")
    data = (tmp_path / "o.mcap").read_bytes()
    with open(tmp_path / "o.mcap", "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) >= 1 and all(c.compression == "zstd" for c in chunks)
    rng = np.random.default_rng(17)
    for c in chunks:
        at = data.find(c.data)
        pos = at + int(rng.integers(0, len(c.data)))
        bad = bytearray(data)
        bad[pos] ^= 1 << int(rng.integers(0, 8))
        (tmp_path / "bad.mcap").write_bytes(bytes(bad))
        caught = (CRCValidationError, McapError, zstandard.ZstdError)
        with open(tmp_path / "bad.mcap", "rb") as f, pytest.raises(caught):
            list(StreamReader(f, validate_crcs=True).records)


# --- the file reads back, streamed in global time order --------------------------------------------

def test_reads_back_message_for_message_in_time_order_across_overlapping_passes(tmp_path):
    rng = np.random.default_rng(3)
    passes = []
    for k, st in enumerate(("BDA", "CYI", "CRO")):
        t = GRR_NS + np.sort(rng.integers(k * 100 * s_ns, (k * 100 + 250) * s_ns, 1500))
        names = list(rng.choice(NAMES + ["UNKNOWNQ"], t.size))
        vals = rng.normal(0, 1e5, t.size)
        vals[::97] = np.nan
        passes.append(_pass(st, st.lower(), t, names, values=vals, quality=rng.integers(0, 32, t.size)))
    passes.append(_pass("BDA", "BDA-dump", GRR_NS + np.sort(rng.integers(0, 400 * s_ns, 700)), ["CHIX"] * 700,
                        source="compressed"))
    arch = _archive(tmp_path / "a", passes)
    summary = write_mcap(arch, tmp_path / "o.mcap", _batch_rows=256)  # many batches: the merge crosses them
    s, _, msgs = _read(tmp_path / "o.mcap")
    known = sum(int(np.isin(p["names"], NAMES).sum()) for p in passes[:3]) + 700
    unknown = sum(p["names"].count("UNKNOWNQ") for p in passes)
    assert len(msgs) == summary["messages"] == s.statistics.message_count == known
    assert summary["samples_unknown_name"] == unknown
    log_times = [m.log_time for _, m, _ in msgs]
    assert log_times == sorted(log_times)
    # a linear read checks every record and CRC, and sees the same messages as the indexed read
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    with open(tmp_path / "o.mcap", "rb") as f:
        linear = [r for r in StreamReader(f, validate_crcs=True).records if isinstance(r, Message)]
    assert [(r.channel_id, r.sequence, r.log_time, r.data) for r in linear] == [
        (m.channel_id, m.sequence, m.log_time, m.data) for _, m, _ in msgs]
    assert len(s.chunk_indexes) > 1
    # every sample once, its value exact, in its group's channel with a running sequence
    truth = sorted((int(t), p["station"], nm, v) for p in passes for t, nm, v in zip(p["t_ns"], p["names"], p["values"])
                   if nm in D)
    got = []
    seq = {}
    for ch, m, p in msgs:
        fields = _fields(s.schemas[ch.schema_id])
        k = _value_field(p, fields - {"timestamp", "time_unix_ns", "t_grr_s", "station", "source", "quality",
                                      "quality_flags", "receipt_unix_ns"})
        mn = json.loads(ch.metadata["mnemonics"])[k]
        assert ch.topic == f"/lvdc/{D[mn].group}"
        assert m.sequence == seq.get(ch.id, 0)
        seq[ch.id] = m.sequence + 1
        got.append((p["time_unix_ns"], p["station"], mn, _bits(p[k])))
    # the value bit for bit (NaN kept: the JSON messages had null)
    assert sorted(got) == sorted((t, st, nm, _bits(v)) for t, st, nm, v in truth)
    assert summary["messages_per_channel"] == {ch.topic: c for ch in s.channels.values()
                                               if (c := s.statistics.channel_message_counts.get(ch.id, 0))}


def test_unsorted_pass_file_is_still_written_in_time_order(tmp_path):
    t = GRR_NS + np.array([5, 1, 4, 2, 3]) * s_ns
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, ["XS"] * 5)])
    f = next((arch / "samples").rglob("*.parquet"))
    tab = pq.read_table(f)
    pq.write_table(tab.take(pa.array([4, 0, 3, 1, 2])), f)  # no longer sorted
    summary = write_mcap(arch, tmp_path / "o.mcap", _batch_rows=2)
    _, _, msgs = _read(tmp_path / "o.mcap")
    assert summary["messages"] == 5
    assert [p["time_unix_ns"] for _, _, p in msgs] == sorted(t.tolist())


# --- issue 16 item 4: Foxglove's own messages, a layout; issue 17: streaming, damaged tables -------

def _events(arch: Path, rows, mission="SA-203"):
    """An events table as the archive writes it: rows of (t_grr_s, kind, name, code, station, pass_id)."""
    from lvdc.archive.parquet import events_table, write_table

    t = np.array([r[0] for r in rows], float)
    chunk = {"time_ns": GRR_NS + np.rint(t * 1e9).astype(np.int64), "t_grr_s": t, "t_event_grr_s": t,
             "code": np.array([r[3] for r in rows], np.int64)}
    for k, c in enumerate(("kind", "name"), start=1):
        chunk[c] = np.array([r[k] for r in rows])
    chunk["station"] = np.array([r[4] for r in rows])
    chunk["pass_id"] = np.array([r[5] for r in rows])
    return write_table(events_table([chunk]), arch / "events" / f"mission={mission}" / "events.parquet")


def _issues(arch: Path, rows, mission="SA-203"):
    from lvdc.archive.parquet import issues_table, write_table
    from lvdc.telemetry.recording import Issue

    return write_table(issues_table([Issue(off, frame, kind, detail, 0, b"", file=f, station=st, pass_id=pid)
                                     for f, st, pid, off, frame, kind, detail in rows]),
                       arch / "issues" / f"mission={mission}" / "issues.parquet")


def _validator(schema_json: bytes):
    import jsonschema

    schema = json.loads(schema_json)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _sdk_message(schema_name: str, p: dict):
    """The foxglove-sdk message built from a payload: an unknown field, a wrong type or an enum value
    the SDK does not have raises."""
    from foxglove import messages as fm

    def enum(cls, v):
        (member,) = [m for k in dir(cls) if not k.startswith("_") and hasattr(m := getattr(cls, k), "value")
                     and m.value == v]
        return member

    ts = fm.Timestamp(sec=p["timestamp"]["sec"], nsec=p["timestamp"]["nsec"])
    if schema_name == "foxglove.Log":
        return fm.Log(**{**p, "timestamp": ts, "level": enum(fm.LogLevel, p["level"])})
    return fm.LocationFix(**{**p, "timestamp": ts, "position_covariance_type":
                             enum(fm.LocationFixPositionCovarianceType, p["position_covariance_type"])})


def _pad_archive(tmp_path):
    """Samples at 1-4 s, a position held fixed in space 200 km over the pad, two events, one issue;
    receipt times 2 s after the sample's (none for the first)."""
    from lvdc.telemetry.geo import PadFrame, geodetic_to_ecef

    frame = PadFrame()
    r = frame.to_space_fixed(0.0, geodetic_to_ecef(frame.lat_deg, frame.lon_deg, 200_000.0)[0])
    t, names, vals = [], [], []
    for k in range(16):  # XS, YS, ZS a quarter second apart, then CHIX
        name = ("XS", "YS", "ZS", "CHIX")[k % 4]
        t.append(GRR_NS + 1 * s_ns + k * s_ns // 4)
        names.append(name)
        # CHIX: a value, NaN, infinity and 0 (a oneof member, kept though it is the default)
        vals.append(r["XYZ".index(name[0])] if name != "CHIX" else (0.25, np.nan, np.inf, 0.0)[k // 4])
    # received 2 s after it was taken, except the first word (no receipt time)
    receipt = np.array(t, np.int64) + 2 * s_ns
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, names, values=vals, receipt_ns=receipt)])
    f = next((arch / "samples").rglob("*.parquet"))
    tab = pq.read_table(f)
    rt = tab.column("receipt_time").combine_chunks()
    tab = tab.set_column(tab.schema.get_field_index("receipt_time"), tab.schema.field("receipt_time"),
                         pa.array([None] + rt.to_pylist()[1:], rt.type))
    pq.write_table(tab, f, sorting_columns=[pq.SortingColumn(0)])
    _events(arch, [(1.6, "time_base", "TB1", 1, "BDA", "bda"), (2.6, "switch_selector", 'SS "7"\n', 0o17, "BDA", "bda")])
    _issues(arch, [("/rec/bda.lvdc", "BDA", "bda", 1234, 5, "crc_frame", "frame CRC 0x1234 != 0x4321")])
    return arch, frame, r


def test_events_and_issues_are_foxglove_logs_and_the_track_is_location_fixes(tmp_path):
    arch, frame, r = _pad_archive(tmp_path)
    summary = write_mcap(arch, tmp_path / "o.mcap")
    s, _, msgs = _read(tmp_path / "o.mcap")
    topics = {ch.topic: s.schemas[ch.schema_id].name for ch in s.channels.values()}
    assert {t: topics[t] for t in EXTRA_TOPICS} == EXTRA_TOPICS
    for name in ("foxglove.Log", "foxglove.LocationFix"):
        (sch,) = [x for x in s.schemas.values() if x.name == name]
        assert sch.encoding == "jsonschema"
    by_topic = {}
    for ch, m, p in msgs:
        by_topic.setdefault(ch.topic, []).append((m, p))
        sch = s.schemas[ch.schema_id]
        if sch.encoding == "jsonschema":  # (the samples' protobuf: decoded strictly by _read)
            _validator(sch.data).validate(p)
        assert p["timestamp"]["sec"] * s_ns + p["timestamp"]["nsec"] == m.log_time
        if sch.name.startswith("foxglove."):
            _sdk_message(sch.name, p)
    ev = [p for _, p in by_topic["/lvdc/log/events"]]
    assert [(p["level"], p["name"]) for p in ev] == [(2, "events/time_base"), (2, "events/switch_selector")]
    assert ev[0]["message"].startswith("TB1 (time_base, code ") and "GRR+1.6 s" in ev[0]["message"]
    assert 'SS "7"\n' in ev[1]["message"] and ev[0]["file"] == "/rec/bda.lvdc"  # text escaped, not broken
    assert [m.log_time for m, _ in by_topic["/lvdc/log/events"]] == [int(1.6e9), int(2.6e9)]
    (iss,) = [p for _, p in by_topic["/lvdc/log/issues"]]
    assert iss["level"] == 3 and iss["name"] == "issues/crc_frame" and iss["file"] == "/rec/bda.lvdc"
    assert "frame CRC 0x1234 != 0x4321" in iss["message"] and "frame 5, byte 1234" in iss["message"]
    # the track: the first complete position in each second (XS, YS, ZS at 1.0, 1.25, 1.5 s: the fix at 1.5)
    fixes = by_topic["/lvdc/ground_track"]
    assert [m.log_time for m, _ in fixes] == [int(1.5e9), int(2.0e9), int(3.0e9), int(4.0e9)]
    assert summary["location_fixes"] == 4 and summary["log_messages"] == 3
    for m, p in fixes:
        lat, lon, h = frame.to_geodetic(m.log_time / 1e9, r)
        assert (p["latitude"], p["longitude"], p["altitude"]) == (float(lat[0]), float(lon[0]), float(h[0]))
    # at GRR the point is over the pad (geo.py's round trip: well under a millimetre), west after
    first = fixes[0][1]
    assert abs(first["latitude"] - frame.lat_deg) < 0.01 and abs(first["altitude"] - 200_000.0) < 1.0
    assert first["longitude"] < frame.lon_deg  # the Earth turns east under a point fixed in space
    # one file order for everything: log_time never goes back, whatever the topic
    log_times = [m.log_time for _, m, _ in msgs]
    assert log_times == sorted(log_times) and summary["messages"] == len(msgs) == s.statistics.message_count


def test_the_layout_beside_the_mcap_is_foxglove_sdk_layout_and_names_fields_that_exist(tmp_path):
    import foxglove.layouts as fl

    from lvdc.archive.mcap_export import LAYOUT_PLOTS, layout_path

    arch, _, _ = _pad_archive(tmp_path)
    summary = write_mcap(arch, tmp_path / "flight.mcap")
    lp = tmp_path / "flight.layout.json"
    assert summary["layout"] == str(lp) == str(layout_path(tmp_path / "flight.mcap"))
    got = json.loads(lp.read_text())
    s, _, _ = _read(tmp_path / "flight.mcap")
    fields = {ch.topic: _fields(s.schemas[ch.schema_id]) for ch in s.channels.values()}
    plots = []
    for title, names in LAYOUT_PLOTS:
        units = sorted({D[n].unit for n in names})
        plots.append(fl.SplitItem(content=fl.PlotPanel(title=f"{title} [{', '.join(units)}]", config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"/lvdc/{D[n].group}.{field_names([n])[n]}", label=f"{n} [{D[n].unit}]")
                   for n in names]))))
    want = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=plots)),
        fl.SplitItem(content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=fl.MapPanel(title="Ground track", config=fl.MapConfig(follow_topic="/lvdc/ground_track"))),
            fl.SplitItem(content=fl.LogPanel(title="Events", config=fl.LogConfig(topic_to_render="/lvdc/log/events"))),
            fl.SplitItem(content=fl.LogPanel(title="Issues", config=fl.LogConfig(topic_to_render="/lvdc/log/issues")))]))]))
    assert got == json.loads(want.to_json())
    for _, names in LAYOUT_PLOTS:  # every plotted path is a topic of the file and a field of its schema
        for n in names:
            assert field_names([m.name for m in D])[n] in fields[f"/lvdc/{D[n].group}"]
    # a file there that lvdc did not write is never replaced: refused before anything is written
    other = tmp_path / "other.layout.json"
    other.write_text('{"mine": true}')
    with pytest.raises(ArchiveError, match="not a layout lvdc wrote"):
        write_mcap(arch, tmp_path / "other.mcap")
    assert other.read_text() == '{"mine": true}' and not (tmp_path / "other.mcap").exists()
    write_mcap(arch, tmp_path / "flight.mcap")  # its own layout is replaced
    assert json.loads(lp.read_text()) == got


def _leftovers(d: Path):
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".lvdc-tmp") or p.suffix in (".mcap", ".json"))


@pytest.mark.parametrize("damage", ["samples_truncated", "samples_garbage", "events_listed_missing",
                                    "issues_garbage", "events_wrong_columns"])
def test_a_damaged_or_missing_table_is_a_clear_error_and_leaves_no_mcap(tmp_path, damage):
    arch, _, _ = _pad_archive(tmp_path)
    sample = next((arch / "samples").rglob("*.parquet"))
    events = next((arch / "events").rglob("*.parquet"))
    manifest = json.loads((arch / "manifest.json").read_text())
    manifest["files"] = [str(p.relative_to(arch)) for p in (sample, events, next((arch / "issues").rglob("*.parquet")))]
    (arch / "manifest.json").write_text(json.dumps(manifest))
    if damage == "samples_truncated":
        sample.write_bytes(sample.read_bytes()[:-40])
    elif damage == "samples_garbage":
        sample.write_bytes(b"PAR1" + bytes(range(256)) * 4 + b"PAR1")
    elif damage == "events_listed_missing":
        events.unlink()
    elif damage == "issues_garbage":
        next((arch / "issues").rglob("*.parquet")).write_bytes(b"not parquet at all")
    else:
        pq.write_table(pa.table({"when": [1, 2]}), events)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    with pytest.raises(ArchiveError) as err:
        write_mcap(arch, out_dir / "o.mcap")
    msg = str(err.value)
    assert "MCAP was not written" in msg
    assert {"samples_truncated": "samples", "samples_garbage": "samples", "events_listed_missing": "events",
            "issues_garbage": "issues", "events_wrong_columns": "events"}[damage] in msg
    assert _leftovers(out_dir) == []  # no MCAP, no temporary file, no layout


@pytest.mark.slow
def test_export_memory_is_flat_in_the_input_size(tmp_path):
    """Peak resident memory of a child writing the MCAP of 0.4 M and of 1.6 M samples: the same
    within 100 MB (the MCAP's records alone grow by about 300 MB). Parquet is read a row group at a
    time (the archive writes 1 M rows a group), so the files here have groups of 100,000."""
    import subprocess
    import sys

    rng = np.random.default_rng(5)
    peaks = {}
    for n in (400_000, 1_600_000):
        t = GRR_NS + np.sort(rng.integers(0, 5_000 * s_ns, n))
        names = list(rng.choice(NAMES, n))
        arch = _archive(tmp_path / f"a{n}", [_pass("BDA", "bda", t, names, values=rng.normal(0, 1e5, n))],
                        row_group_size=100_000)
        # VmHWM, the child's own high water: ru_maxrss would carry this (larger) process's over from the fork
        code = ("import re, sys; sys.path.insert(0, sys.argv[3]); from lvdc.archive.mcap_export import write_mcap; "
                "s = write_mcap(sys.argv[1], sys.argv[2]); "
                "print(s['messages'], re.search(r'VmHWM:\\s*(\\d+)', open('/proc/self/status').read()).group(1))")
        out = subprocess.run([sys.executable, "-c", code, str(arch), str(tmp_path / f"o{n}.mcap"),
                              str(Path(__file__).resolve().parent.parent)], capture_output=True, text=True, check=True)
        messages, peak_kb = map(int, out.stdout.split())
        assert messages == n
        peaks[n] = peak_kb / 1024
    assert peaks[1_600_000] - peaks[400_000] < 100, peaks


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(-900_000_000, 10**13), st.sampled_from(NAMES),
                          st.floats(allow_nan=True, allow_infinity=True, width=64),
                          st.integers(0, 255), st.integers(0, 2)), min_size=1, max_size=60),
       st.sampled_from([GRR_NS, 1_700_000_000 * s_ns]))
def test_property_every_sample_reads_back_exactly_in_order(rows, grr_ns):
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        passes = []
        for k in range(3):
            mine = [r for r in rows if r[4] == k]
            if mine:
                passes.append(_pass(("BDA", "CYI", "CRO")[k], f"p{k}", [grr_ns + r[0] for r in mine],
                                    [r[1] for r in mine], values=[r[2] for r in mine], quality=[r[3] for r in mine]))
        arch = _archive(tmp / "a", passes, grr_ns=grr_ns)
        summary = write_mcap(arch, tmp / "o.mcap", _batch_rows=7)
        s, _, msgs = _read(tmp / "o.mcap")
    assert summary["sample_messages"] == len(rows)
    assert [m.log_time for _, m, _ in msgs] == sorted(m.log_time for _, m, _ in msgs)
    got = sorted((p["time_unix_ns"], p["station"], json.loads(ch.metadata["mnemonics"])[k], _bits(p[k]), p["quality"],
                  p["t_grr_s"]) for ch, _, p in msgs if ch.topic not in EXTRA_TOPICS
                 for k in [next(f for f in p if f in json.loads(ch.metadata["mnemonics"]))])
    want = sorted((grr_ns + r[0], ("BDA", "CYI", "CRO")[r[4]], r[1], _bits(r[2]), r[3],
                   r[0] / 1e9) for r in rows)
    assert got == want


def test_reads_in_the_typescript_reader_as_in_python(tmp_path):
    """@mcap/core (the reader Foxglove is built on), indexed and streamed with CRCs checked, and
    protobufjs decoding the samples as Foxglove does: the same topics, schemas (the protobuf ones as
    the message types protobufjs builds) and messages, field for field, in the same order as the
    Python reader (mcap-protobuf-support)."""
    import shutil
    import subprocess

    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("needs Node.js and npm (the README's test setup)")
    here = Path(__file__).resolve().parent / "node"
    if not (here / "node_modules" / "@mcap" / "core").is_dir():
        subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--ignore-scripts"], cwd=here, check=True,
                       capture_output=True, timeout=600)
    arch, _, _ = _pad_archive(tmp_path)
    write_mcap(arch, tmp_path / "o.mcap", _batch_rows=5)
    out = subprocess.run([node, str(here / "read_mcap.mjs"), str(tmp_path / "o.mcap")], capture_output=True,
                         text=True, check=True, timeout=120)
    ts = json.loads(out.stdout)
    s, _, msgs = _read(tmp_path / "o.mcap")
    want = {}
    for ch in s.channels.values():
        sch = s.schemas[ch.schema_id]
        c = {"topic": ch.topic, "encoding": ch.message_encoding, "schema": sch.name, "schemaEncoding": sch.encoding}
        if sch.encoding == "protobuf":  # the message type protobufjs built from the FileDescriptorSet
            d = _message_descriptor(sch)
            c["fields"] = [[f.name, f.number, _PBJS_TYPE.get(f.type) or "." + (f.message_type or f.enum_type).full_name,
                            f.is_repeated, f.containing_oneof.name if f.containing_oneof else None] for f in d.fields]
            c["enums"] = {e.name: {v.name: v.number for v in e.values} for e in d.enum_types}
        else:
            c["schemaJson"] = json.loads(sch.data)
        want[ch.id] = c
    assert {int(k): c for k, c in ts["channels"].items()} == want
    assert {c["schemaEncoding"] for c in want.values()} == {"protobuf", "jsonschema"}
    assert ts["streamDone"] and ts["orderedByLogTime"] and ts["indexed"] == ts["messageCount"] == len(msgs)
    assert [(m["channel"], m["sequence"], int(m["logTime"]), m["data"]) for m in ts["messages"]] == [
        (m.channel_id, m.sequence, m.log_time, _as_protobufjs(s.schemas[ch.schema_id], p) if ch.message_encoding ==
         "protobuf" else p) for ch, m, p in msgs]


_PBJS_TYPE = {1: "double", 9: "string", 13: "uint32", 18: "sint64"}  # FieldDescriptor.TYPE_* -> protobufjs


def _as_protobufjs(schema, p: dict) -> dict:
    """A sample message as protobufjs's toObject gives it with Foxglove's options (defaults: every
    field, a oneof's only when set: one quantity, receipt_unix_ns only if present), 64-bit integers
    as text, the enum as its number, and a double that is not finite as its name."""
    source = _message_descriptor(schema).enum_types_by_name["Source"].values_by_name[p["source"]].number
    out = {"timestamp": {"seconds": str(p["timestamp"]["sec"]), "nanos": p["timestamp"]["nsec"]},
           "time_unix_ns": str(p["time_unix_ns"]), "source": source, "quality_flags": p["quality_flags"]}
    for k, v in p.items():
        if k in out or (k == "receipt_unix_ns" and v is None):
            continue
        out[k] = str(v) if k == "receipt_unix_ns" else v
        if isinstance(v, float) and not np.isfinite(v):
            out[k] = "NaN" if np.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return out


@settings(max_examples=50, deadline=None)
@given(st.lists(st.one_of(st.none(), st.text(), st.sampled_from(["TB1", 'SS "7"\n', "a\\b", "é", "\x7f"])),
                max_size=30))
def test_property_log_text_literals_are_what_json_dumps_writes(texts):
    """The Log messages' string literals, escaped in Arrow where plain: the text json.dumps writes."""
    from lvdc.archive.mcap_export import _lit

    assert _lit(pa.array(texts, pa.string())).to_pylist() == [json.dumps(t if t is not None else "") for t in texts]


def test_a_position_under_the_surface_is_not_a_location_fix(tmp_path):
    """Damaged navigation (XS, YS, ZS 1 to 3 km from the Earth's centre) is no place on the map: the
    MCAP's ground track keeps the same positions as the report's (lvdc.telemetry.geo.plausible_position:
    finite and at least 6,000 km out); the good position a second later is a fix."""
    from lvdc.telemetry.geo import PadFrame, geodetic_to_ecef

    r = PadFrame().to_space_fixed(0.0, geodetic_to_ecef(28.5, -80.6, 200_000.0)[0])
    t = [GRR_NS + s_ns + k * s_ns // 4 for k in range(3)] + [GRR_NS + 3 * s_ns + k * s_ns // 4 for k in range(3)]
    names = ["XS", "YS", "ZS"] * 2
    vals = [1000.0, 2000.0, 3000.0, *r]  # 3.7 km from the centre at 1-1.5 s, then 6,570 km at 3-3.5 s
    arch = _archive(tmp_path / "a", [_pass("BDA", "bda", t, names, values=vals)])
    summary = write_mcap(arch, tmp_path / "o.mcap")
    _, _, msgs = _read(tmp_path / "o.mcap")
    fixes = [m.log_time for ch, m, _ in msgs if ch.topic == "/lvdc/ground_track"]
    # none in the damaged second (main had one at 1.5 s); one in the good one, once the latest three
    # components make a position (the components are carried forward one by one, as they arrive)
    assert len(fixes) == summary["location_fixes"] == 1 and 3 * s_ns <= fixes[0] <= 3.5 * s_ns
