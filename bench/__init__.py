"""Benchmarks of the project, each `python -m bench.NAME`; results go to bench/out/."""
