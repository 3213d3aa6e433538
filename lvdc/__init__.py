"""lvdc: flight-data archive and telemetry decoding toolkit for the Saturn IB LVDC (SA-203)."""

from lvdc.errors import LvdcError

__version__ = "0.1.0"

__all__ = ["LvdcError", "__version__"]
