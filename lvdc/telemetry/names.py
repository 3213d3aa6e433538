"""Names read from input that may become path components (mission, station, pass id).

No value read from a recording, a log or an option becomes a path component unchecked
(DESIGN.md, invariant 7): a name is used only if it matches :data:`SAFE_NAME`, which admits no
separator, no ``..``, no NUL, nothing hidden and nothing over 64 bytes.

>>> safe_name("SA-203")
'SA-203'
>>> safe_name("../etc") is None
True
"""

from __future__ import annotations

import re

from lvdc.errors import UnsafeNameError

__all__ = ["SAFE_NAME", "safe_name", "check_name"]

# a letter or digit first (so never hidden, never "." or ".."), then letters, digits, "_", "-", ".",
# 64 characters at most; "..", anywhere, is refused as well
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}")


def safe_name(value: object) -> str | None:
    """``value`` if it is a string fit to be a path component, else None."""
    if not isinstance(value, str) or not SAFE_NAME.fullmatch(value) or ".." in value:
        return None
    return value


def check_name(value: object, field: str) -> str:
    """``value`` if it is a safe name, else :class:`UnsafeNameError` naming the field and the rule."""
    ok = safe_name(value)
    if ok is None:
        shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:77] + "..."
        raise UnsafeNameError(f"{field} {shown} cannot name a folder or file: expected 1-64 letters, digits, "
                         "'_', '-' or '.', starting with a letter or digit, without '..'")
    return ok
