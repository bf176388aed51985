"""Benchmarks, run by hand (`python -m benchmarks NAME`), never by CI's test step."""
