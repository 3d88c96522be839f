"""Helpers of ``scripts/bench.py`` (docs/benchmarks.md).

* :mod:`geopid.lab.bench.core`: rows, statistics, side-by-side timing, profiling, machine description.
* :mod:`geopid.lab.bench.names`: the rows every run produces.
* :mod:`geopid.lab.bench.plant`: figures 1-2 (plant step, batch plant).
* :mod:`geopid.lab.bench.controller`: figure 3 (controller step and its breakdown).
* :mod:`geopid.lab.bench.rotorpy_side`: the rotorpy 3.0 baselines.
* :mod:`geopid.lab.bench.sitl`: figures 4-7 (the two processes over UDP).
"""
