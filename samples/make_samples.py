"""Regenerate the sample station recordings in samples/ (deterministic, fixed seed).

    python samples/make_samples.py [OUT_DIR]

Until the simulator's downlink exists, the words are synthetic values passed through the SA-203
dictionary: a 185 km circular orbit (the SA-203 target, MDD section II) seen for 120 s by
Bermuda, telemetered as AS-206RAM-style cycles (BTC, the cycle's words, ETC) at 200 words per
minute (MDD section III.J). Each .lvdc file has a .json beside it saying exactly what it holds;
tests/test_samples.py checks `lvdc info --json` against it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from lvdc.simulator.downlink import DownlinkConfig  # noqa: E402
from lvdc.telemetry.dictionary import default_dictionary  # noqa: E402
from lvdc.telemetry.recording import RecordingHeader, frames_for_words, pack_frames  # noqa: E402
from lvdc.telemetry.words import FILL_WORD, pack_telemetry_words  # noqa: E402

MU_M3_S2 = 3.986032e14  # NASSP LVDC1B preset (sa203-flight-facts.md section 3)
R_ORBIT_M = 6_378_166.0 + 185_325.0  # Fischer equatorial radius + the 185.325 km orbit (MDD II)
# AS-203 lifted off 1966-07-05 14:53:13 UTC (sa203-flight-facts.md section 2); GRR is 5 s before T0
LIFTOFF_NS = -110_192_807_000_000_000
GRR_NS = LIFTOFF_NS - 5_000_000_000
CYCLE = ["BTC", "TASEC", "TBN", "TB", "XS", "YS", "ZS", "XDS", "YDS", "ZDS", "V", "GX", "GY", "GZ",
         "THETX", "THETY", "THETZ", "CHIX", "CHIY", "CHIZ", "ALT", "EMR", "ETC"]


def synthetic_values(t_grr_s: float) -> dict[str, float]:
    """A circular 185 km orbit in the space-fixed frame, and coast attitude (MDD III.E)."""
    n_rad_s = np.sqrt(MU_M3_S2 / R_ORBIT_M**3)
    th = n_rad_s * (t_grr_s - 600.0)
    r = R_ORBIT_M * np.array([np.sin(th), np.cos(th) * 0.85, np.cos(th) * 0.527])
    v = R_ORBIT_M * n_rad_s * np.array([np.cos(th), -np.sin(th) * 0.85, -np.sin(th) * 0.527])
    g = -MU_M3_S2 * r / R_ORBIT_M**3
    pitch_pirad = (-th / np.pi) % 2.0 - 1.0
    return {
        "BTC": 0, "ETC": 0, "TASEC": t_grr_s, "TBN": 4, "TB": t_grr_s - 445.0,
        "XS": r[0], "YS": r[1], "ZS": r[2], "XDS": v[0], "YDS": v[1], "ZDS": v[2],
        "V": float(np.linalg.norm(v)), "GX": g[0], "GY": g[1], "GZ": g[2],
        "THETX": 0.0012, "THETY": pitch_pirad, "THETZ": -0.0034, "CHIX": pitch_pirad, "CHIY": 0.0,
        "CHIZ": -0.0033, "ALT": 185_325.0, "EMR": 0,
    }


def make_words(t0_grr_s: float, duration_s: float):
    d = default_dictionary()
    per_word_s = 60.0 / DownlinkConfig().words_per_minute  # the downlink's budget (MDD III.J)
    ids, bits, times = [], [], []
    t = t0_grr_s
    while t < t0_grr_s + duration_s - per_word_s * len(CYCLE):
        vals = synthetic_values(t)
        for name in CYCLE:
            m = d[name]
            # the LVDC reads its clock as it builds the time word: TASEC is the word's own send time
            b, _ = m.encode([t if name == "TASEC" else vals[name]])
            ids.append(m.id_code)
            bits.append(int(b[0]))
            times.append(GRR_NS + int(round(t * 1e9)))
            t += per_word_s
    words = pack_telemetry_words(np.array(ids), np.array(bits, dtype=np.uint32))
    return np.array(times, dtype=np.int64), words, ids


def damaged_frames(rows: list[bytes]) -> tuple[list[bytes], dict]:
    """The damage the damaged sample carries, applied by original frame counter."""
    n = len(rows)
    order = [c for c in range(n) if c != 12]          # frame 12 dropped
    order.insert(order.index(20) + 1, 20)              # frame 20 received twice
    out = []
    for c in order:
        r = rows[c]
        if c == 5:
            r = r[:40] + bytes([r[40] ^ 0x04]) + r[41:]   # one bit flipped: CRC and parity fail
        if c == 31:
            r = r[:100] + b"\x00" * 37 + r[100:]          # 37 zero bytes inserted inside frame 31
        out.append(r)
    return out, {"bad_counters": [5, 31, n - 1], "dropped": [12], "duplicated": [20]}


def word_stats_of_frame(frame: bytes, slots: int) -> tuple[int, int]:
    """(non-fill words with odd parity, non-fill words with even parity): a plain per-word check."""
    good = bad = 0
    for k in range(slots):
        w = int.from_bytes(frame[16 + 5 * k: 21 + 5 * k], "big")
        if w == FILL_WORD:
            continue
        if bin(w).count("1") % 2 == 1:
            good += 1
        else:
            bad += 1
    return good, bad


def main(out_dir: Path = HERE) -> None:
    d = default_dictionary()
    t0 = 1200.0  # s from GRR: a coast pass
    times, words, ids = make_words(t0, 120.0)
    header = RecordingHeader(
        station="BDA", acquisition_ns=GRR_NS + int(t0 * 1e9), dictionary_name=d.name,
        dictionary_sha256=d.sha256, slots_per_frame=64,
        metadata={"mission": "SA-203", "made_by": "samples/make_samples.py", "synthetic": True},
    )
    counter, ftimes, grid = frames_for_words(header, times, words, start_ns=header.acquisition_ns,
                                             end_ns=header.acquisition_ns + 120 * 10**9)
    fb = header.frame_bytes
    frames = pack_frames(header, counter, ftimes, grid)
    n_frames = int(counter.size)
    rows = [frames[i * fb:(i + 1) * fb] for i in range(n_frames)]
    words_per_frame = (grid != FILL_WORD).sum(axis=1)

    def by_id_of(counters) -> dict[str, int]:
        codes = (grid[list(counters)] >> np.uint64(28)).astype(np.int64).ravel()
        codes = codes[grid[list(counters)].ravel() != FILL_WORD]
        u, c = np.unique(codes, return_counts=True)
        return {f"{int(k):04o}": int(v) for k, v in zip(u, c)}

    clean = out_dir / "sa203-bda-clean.lvdc"
    data = header.pack() + frames
    clean.write_bytes(data)
    desc = {
        "file": clean.name, "station": "BDA", "dictionary": d.name, "dictionary_sha256": d.sha256,
        "acquisition_utc": "1966-07-05T15:13:08.000000000Z", "bytes": len(data),
        "frames": {"total": n_frames, "good": n_frames, "bad": 0, "missing": 0, "duplicated": 0, "truncated": 0},
        "words_in_good_frames": int(words_per_frame.sum()), "words_by_id": by_id_of(range(n_frames)),
        "recovered_from_bad_frames": 0, "parity_failures": 0, "crc_failures": 0, "sync_losses": 0,
        "unframed_bytes": 0, "status": "clean",
        "note": "synthetic 185 km circular orbit values through the SA-203 dictionary, 200 words/min",
    }
    assert len(ids) == desc["words_in_good_frames"]
    (out_dir / "sa203-bda-clean.json").write_text(json.dumps(desc, indent=2) + "\n")

    drows, what = damaged_frames(rows)
    data = header.pack() + b"".join(drows)
    data = data[:-50]                                  # the last frame truncated by 50 bytes
    dam = out_dir / "sa203-bda-damaged.lvdc"
    dam.write_bytes(data)
    good_counters = [c for c in range(n_frames) if c not in what["bad_counters"] + what["dropped"]]
    # the bad frames the reader sees whole: frame 5, and the first frame-length of bytes of frame 31.
    # Neither yields a sample (docs/dev/trust.md section 1, rule 4): frame 5 is in step after a good
    # frame, so its words are quarantined crc_frame with their receipt times; frame 31 is not in
    # step (the next sync is 37 bytes late), so its words, misaligned after the insertion, are
    # quarantined untimed_frame. Neither is charged as parity failures.
    seen_5 = [r for r in drows if r[4:8] == (5).to_bytes(4, "big")][0]
    seen_31 = [r for r in drows if r[4:8] == (31).to_bytes(4, "big")][0][:fb]
    crc_frame = sum(word_stats_of_frame(seen_5, header.slots_per_frame))
    untimed = sum(word_stats_of_frame(seen_31, header.slots_per_frame))
    rec, par = 0, 0
    samples_by_id = by_id_of(good_counters)  # the good frames' words only
    desc_d = dict(desc, file=dam.name, bytes=len(data), status="anomalies",
                  note="the clean sample with: frame 5 one bit flipped (CRC + parity), frame 12 dropped, "
                       "frame 20 received twice, 37 zero bytes inserted inside frame 31 (frame bad, "
                       "37 garbage bytes skipped; its words quarantined untimed_frame), the last frame truncated by 50 bytes; "
                       "frame 5's words are quarantined crc_frame")
    desc_d.update({
        "frames": {"total": n_frames, "good": n_frames - 4, "bad": 3, "missing": 1, "duplicated": 1, "truncated": 1},
        "words_in_good_frames": int(words_per_frame[good_counters].sum()),
        "words_by_id": samples_by_id, "recovered_from_bad_frames": rec, "parity_failures": par,
        "untimed_frame_words": untimed, "crc_frame_words": crc_frame,
        "crc_failures": 2, "sync_losses": 1, "unframed_bytes": 37 + fb - 50,
    })
    (out_dir / "sa203-bda-damaged.json").write_text(json.dumps(desc_d, indent=2) + "\n")
    print(f"wrote {clean.name} ({n_frames} frames, {len(ids)} words) and {dam.name}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
