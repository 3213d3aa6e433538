"""The public API: `__all__` is exact, and every error is an LvdcError with a builtin base."""

from __future__ import annotations

import lvdc
import lvdc.errors as errors


def test_package_all_is_exact():
    assert sorted(lvdc.__all__) == sorted([
        "LvdcError", "__version__", "simulate", "run_mission", "load_dictionary", "default_dictionary",
        "Dictionary", "Measurement", "RecordingHeader", "RecordingReader", "write_recording", "plan_downlink",
        "DownlinkConfig", "summarize_recording", "build_archive", "decode_deck", "encode_deck",
    ])
    for name in lvdc.__all__:
        assert getattr(lvdc, name) is not None
    assert lvdc.default_dictionary().name == "SA-203"


def test_unknown_attribute_is_an_attribute_error():
    import pytest

    with pytest.raises(AttributeError, match="no attribute"):
        lvdc.not_a_thing  # noqa: B018


def test_error_tree():
    assert set(errors.__all__) == {n for n in dir(errors) if n.endswith("Error")}
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, errors.LvdcError)
    assert issubclass(errors.RecordingError, ValueError)
    assert issubclass(errors.TruncatedRecordingError, errors.RecordingError)
    assert issubclass(errors.SimulationError, RuntimeError)
    assert issubclass(errors.ArchiveError, OSError)
