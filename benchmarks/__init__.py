"""Benchmarks that run against the installed :mod:`rbms` package."""
