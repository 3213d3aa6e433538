"""Decoders: station recordings, RTCC card decks and Virtual AGC yaLVDC logs to time histories."""
