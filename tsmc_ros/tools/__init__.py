"""Runs and offline analysis (no DDS on their path unless they start nodes).

:mod:`experiment` (the paper experiment end to end), :mod:`inprocess` (plant and controller in a
plain loop), :mod:`metrics_cli` and :mod:`figures` (indices and figures from bags),
:mod:`animation` (GIFs), :mod:`campaign` (many runs on Dask), :mod:`tuning` (equal-budget tuning
and verdicts), :mod:`bench` (benchmarks).
"""
