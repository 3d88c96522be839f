"""Helpers of ``scripts/bench.py`` (docs/benchmarks.md).

* :mod:`bench_lib.core`: rows, statistics, side-by-side timing, profiling, machine description.
* :mod:`bench_lib.names`: the rows every run produces.
* :mod:`bench_lib.plant`: figures 1-2 (plant step, batch plant).
* :mod:`bench_lib.controller`: figure 3 (controller step and its breakdown).
* :mod:`bench_lib.rotorpy_side`: the rotorpy 3.0 baselines.
* :mod:`bench_lib.sitl`: figures 4-7 (the two processes over UDP).
"""
