"""Item 8: peak resident memory of every child process of the run (``ru_maxrss`` from
``wait4``, recorded by :class:`tsmc_ros.tools.bench.common.Runner` as each child is reaped)."""
from __future__ import annotations

from tsmc_ros.tools.bench.stats import Row


def rows(mem: dict[str, list[float]]) -> list[Row]:
    """One row per process label, in the order the labels were first recorded."""
    return [Row('8', f'peak RSS: {label}', 'MB', vals, fmt='.0f') for label, vals in mem.items()]
