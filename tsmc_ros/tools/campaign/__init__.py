"""Campaigns: many in-process runs (sweeps, Monte Carlo, seeds) on Dask, with statistics.

Pure modules (no rclpy; dask only in :mod:`~tsmc_ros.tools.campaign.engine`): ``spec`` (YAML and
validation), ``resolve`` (overrides -> parameters, run_id), ``runner`` (one run -> indices),
``store`` (sqlite), ``engine`` (serial / Dask), ``report`` (statistics, figures), ``cli``.
"""
