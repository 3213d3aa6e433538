"""lvdc: flight-data archive and telemetry decoding toolkit for the Saturn IB LVDC (SA-203).

The public API, by the data flow (DESIGN.md)::

    simulate, run_mission            fly SA-203; fly, downlink and record the station passes
    load_dictionary, default_dictionary, Dictionary, Measurement
    RecordingHeader, RecordingReader, write_recording     the station recording format
    plan_downlink, DownlinkConfig    the 200 words/min downlink and the compression buffer
    summarize_recording              what `lvdc info` reports
    decode, Decoded, Issue           recordings (paths or bytes) decoded in memory: samples, events, issues
    build_archive                    recordings to the Parquet archive (and MCAP)
    decode_deck, encode_deck         RTCC card decks
    LvdcError                        the base of every error lvdc raises

Names are imported on first use, so ``import lvdc`` stays light (the CLI starts fast).
"""

from importlib import import_module

from lvdc.errors import LvdcError

__version__ = "0.1.0"

_LAZY = {
    "simulate": "lvdc.simulator.run",
    "run_mission": "lvdc.simulator.pipeline",
    "load_dictionary": "lvdc.telemetry.dictionary",
    "default_dictionary": "lvdc.telemetry.dictionary",
    "Dictionary": "lvdc.telemetry.dictionary",
    "Measurement": "lvdc.telemetry.dictionary",
    "RecordingHeader": "lvdc.telemetry.recording",
    "RecordingReader": "lvdc.telemetry.recording",
    "write_recording": "lvdc.telemetry.recording",
    "plan_downlink": "lvdc.simulator.downlink",
    "DownlinkConfig": "lvdc.simulator.downlink",
    "summarize_recording": "lvdc.decoders.station",
    "decode": "lvdc.decoders.pipeline",
    "Decoded": "lvdc.decoders.pipeline",
    "Issue": "lvdc.telemetry.recording",
    "build_archive": "lvdc.archive.build",
    "decode_deck": "lvdc.rtcc",
    "encode_deck": "lvdc.rtcc",
}

__all__ = ["LvdcError", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'lvdc' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
