"""Regenerate samples/yalvdc/: a Virtual AGC-format definitions TSV and a yaLVDC PIO log.

    python samples/make_yalvdc_sample.py [OUT_DIR]

The TSV's forAS206RAM section lists the AS-206RAM words of our dictionary in the Virtual AGC
layout (lvdc-telemetry.md). The log is what an emulated AS-206RAM boost loop would output: a mode
register load (PIO 006) before each mode's words, a cycle of telemetry words every 0.75 s (NASSP's
TB1 major loop, sa203-flight-facts.md section 3.2), ladder outputs and discretes in between, and
two damaged lines. sample.json says what the log holds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from lvdc.decoders.yalvdc import CYCLE_S  # noqa: E402
from lvdc.telemetry.dictionary import default_dictionary  # noqa: E402

UNITS = {"s": "SECONDS", "pirad": "PIRADS", "m": "METERS", "m/s": "M/SEC", "m/s^2": "M/SEC**2", "1/m": "1/METERS",
         "s^2/m": "SEC**2/M", "pirad/s": "PIRADS/SEC", "pulse_0.05m/s": ".05 M/SEC", "qms": "QMS",
         "rtc_pulse": "RTC PULSES", "1": "DECIMAL"}
WORDS = ["TASEC", "TB", "XS", "YS", "ZS", "XDS", "YDS", "ZDS", "CHIX", "CHIY", "CHIZ", "ZDM", "XDM", "F/M"]


def main(out: Path = HERE / "yalvdc") -> None:
    out.mkdir(parents=True, exist_ok=True)
    d = default_dictionary()
    rows = [m for m in d if m.source == "AS-206RAM"]
    tsv = ["forAS206RAM"] + [f"{m.id_octal}\t{m.name}\t{m.binary_scale}\t-1000\t{UNITS[m.unit]}\t{m.description}"
                             for m in rows]
    tsv += ["forAS512", "0000\tTAS\t15\t-1000\tSECONDS\tTIME FROM GRR (A SECTION WE DO NOT DECODE)"]
    (out / "definitions.tsv").write_text("\n".join(tsv) + "\n")
    lines = []
    words = 0
    cycles_per_s = 1 / CYCLE_S
    for k in range(40):
        t = 0.75 * k
        vals = {"TASEC": t, "TB": t - 0.1, "XS": -5662.0936 + 400 * t, "YS": 6373352.2 + 30 * t * t,
                "ZS": 17426.132 + 126 * t, "XDS": 387.9779 + 2.0 * t, "YDS": 60.0 * t, "ZDS": 125.97584,
                "CHIX": -0.001 * t, "CHIY": 0.0, "CHIZ": 0.0, "ZDM": 0.1 * t, "XDM": 1.5 * t, "F/M": 12.5}
        cyc = int(t * cycles_per_s)
        current_mode = None
        for name in WORDS:
            m = d[name]
            if m.mode != current_mode:
                lines.append(f"{cyc}\t>\t006\t0\t{m.mode << 20:09o}")  # load the mode register
                current_mode = m.mode
                cyc += 3
            bits, _ = m.encode([vals[name]])
            lines.append(f"{cyc}\t>\t{m.channel:03o}\t0\t{int(bits[0]):09o}")
            words += 1
            cyc += 7
        lines.append(f"{cyc}\t>\t146\t0\t{123:09o}")  # ladder 1: ordinary I/O, not telemetry
        lines.append(f"{cyc + 2}\t<\t057\t0\t{0o4000:09o}")  # a discrete input read
    lines.insert(50, "garbled line without tabs")
    lines.insert(120, "99\t>\t0x4\t0\t000000001")
    text = "\n".join(lines) + "\n"
    (out / "boost.pio.log").write_text(text)
    desc = {"log": "boost.pio.log", "definitions": "definitions.tsv", "program": "AS206RAM",
            "lines": len(lines), "telemetry_words": words, "mode_register_loads": sum(1 for x in lines if "\t006\t" in x),
            "inputs": 40, "other_io_by_channel": {"146": 40}, "unparsable_lines": [51, 121],
            "words_by_name": {n: 40 for n in WORDS}}
    (out / "sample.json").write_text(json.dumps(desc, indent=2) + "\n")
    print(f"wrote {out}/boost.pio.log ({len(lines)} lines, {words} telemetry words)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "yalvdc")
