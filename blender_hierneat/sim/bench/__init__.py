"""Benchmarks behind the CLI's bench and bench-raw commands."""
