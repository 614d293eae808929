"""Benchmarks, each measured beside the baseline it has to beat (run them with `rig bench`)."""
