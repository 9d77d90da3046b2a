"""Item 8: peak resident memory of every child process of the run: the child's own ``VmHWM``,
sampled by :class:`tsmc_ros.tools.procs.Child` while it runs (not wait4's ``ru_maxrss``, which
includes the parent's RSS carried across fork and exec), recorded by
:class:`tsmc_ros.tools.bench.common.Runner` as each child is reaped."""
from __future__ import annotations

from tsmc_ros.tools.bench.stats import Row


def rows(mem: dict[str, list[float]]) -> list[Row]:
    """One row per process label, in the order the labels were first recorded."""
    return [Row('8', f'peak RSS: {label}', 'MB', vals, fmt='.0f') for label, vals in mem.items()]
