"""Telemetry definitions and formats: the dictionary, the LVDC word codecs, the station recording."""
