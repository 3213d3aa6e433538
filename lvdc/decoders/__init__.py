"""Decoders: station recordings and Virtual AGC yaLVDC logs to time histories."""
