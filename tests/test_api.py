"""The public API: `__all__` is exact, and every error is an LvdcError with a builtin base."""

from __future__ import annotations

import lvdc
import lvdc.errors as errors


def test_package_all_is_exact():
    assert sorted(lvdc.__all__) == sorted([
        "LvdcError", "__version__", "simulate", "run_mission", "load_dictionary", "default_dictionary",
        "Dictionary", "Measurement", "RecordingHeader", "RecordingReader", "write_recording", "plan_downlink",
        "DownlinkConfig", "summarize_recording", "decode", "Decoded", "Issue", "build_archive", "decode_deck", "encode_deck",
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


def test_readme_python_example_runs(monkeypatch, capsys):
    # the README's "Using it from Python" example, as written, from the repository root
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    text = (root / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Using it from Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "lvdc." in code and not re.search(r"^\s*(from|import) lvdc\.", code, re.M)  # public names only
    monkeypatch.chdir(root)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert out.startswith("sa203-bda-clean ")
