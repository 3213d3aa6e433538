"""Redundancy-reduction codecs (ZOP, ZOI, FOP, FOI), baselines and compression-ratio analysis."""
