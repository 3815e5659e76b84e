"""Benchmarks (not tests): `imjax bench ch4`."""
