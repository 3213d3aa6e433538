"""The public API: `__all__` is exact, and every error is an LvdcError with a builtin base."""

from __future__ import annotations

import lvdc
import lvdc.errors as errors


def test_package_all_is_exact():
    assert sorted(lvdc.__all__) == sorted(["LvdcError", "__version__"])
    for name in lvdc.__all__:
        assert hasattr(lvdc, name)


def test_error_tree():
    assert set(errors.__all__) == {n for n in dir(errors) if n.endswith("Error")}
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, errors.LvdcError)
    assert issubclass(errors.RecordingError, ValueError)
    assert issubclass(errors.TruncatedRecordingError, errors.RecordingError)
    assert issubclass(errors.SimulationError, RuntimeError)
    assert issubclass(errors.ArchiveError, OSError)
