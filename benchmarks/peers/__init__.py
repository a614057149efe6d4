"""Peer planners written for the benchmarks (not part of trenchbot)."""
