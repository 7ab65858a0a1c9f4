"""Benchmarks: per-stage pipeline timings, the daemon's frame-to-cue latency, a peer library.

``wearaid bench`` (see :mod:`wearaid.bench.cli`) is the command; speed is measured here and
never asserted by unit tests.
"""
