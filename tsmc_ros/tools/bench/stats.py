"""Statistics of the benchmark: loop rates and jitter from per-sample timestamps, the rows of
the report (median, min, max over the repetitions, target and verdict), and the machine's
state (CPU, load, steal) around a run. Pure: no processes, no ROS."""
from __future__ import annotations

import math
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tsmc_ros.tools.bench.common import PERIOD_NS

#: Appended to a verdict whose repetitions fall on both sides of the target.
CROSSES = ' (by the median; the range crosses the target)'


def loop_rate(k: list[int], t: list[int]) -> float:
    """Samples per second over the published samples (first to last publish)."""
    if len(t) < 2 or t[-1] <= t[0]:
        return float('nan')
    return (k[-1] - k[0]) / ((t[-1] - t[0]) * 1e-9)


def lockstep_split_us(t: list[int], tc: list[int]) -> dict[str, float]:
    """Medians (us) of the two halves of a lockstep step, from the driver's clock: sample k
    starts going out (t) -> its command is in (tc), and command in -> sample k+1 starts going
    out (the plant step and the loop)."""
    m = min(len(t) - 1, len(tc))
    if m < 2:
        return {'out_to_cmd': math.nan, 'cmd_to_next': math.nan}
    ta, ca = np.asarray(t[:m + 1], dtype=np.int64), np.asarray(tc[:m], dtype=np.int64)
    return {'out_to_cmd': float(np.median(ca - ta[:m])) * 1e-3,
            'cmd_to_next': float(np.median(ta[1:] - ca)) * 1e-3}


def jitter_us(k: list[int], t: list[int]) -> dict[str, float]:
    """|t_{k+1} - t_k - T| over consecutive published samples (us): p50, p99, max; and the
    achieved rate of published samples (Hz)."""
    ka, ta = np.asarray(k, dtype=np.int64), np.asarray(t, dtype=np.int64)
    if len(ta) < 3:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'rate': math.nan}
    consecutive = np.diff(ka) == 1
    dev = np.abs(np.diff(ta)[consecutive] - PERIOD_NS) * 1e-3
    rate = (len(ta) - 1) / ((ta[-1] - ta[0]) * 1e-9)
    return {'p50': float(np.median(dev)), 'p99': float(np.percentile(dev, 99)),
            'max': float(dev.max()), 'rate': rate}


@dataclass
class Row:
    """One line of the table: values of every repetition and the target."""

    item: str
    name: str
    unit: str
    values: list[float] = field(default_factory=list)
    target: str = ''
    check: Callable[[float], bool] | None = None
    fmt: str = '.3g'

    @property
    def median(self) -> float:
        v = [x for x in self.values if not math.isnan(x)]
        return float(np.median(v)) if v else math.nan

    def cell(self, x: float) -> str:
        if math.isnan(x):
            return '-'
        return format(x, self.fmt)

    def verdict(self) -> str:
        if self.check is None:
            return ''
        if math.isnan(self.median):
            return 'not measured'
        # the median decides; where the repetitions fall on both sides of the target, the
        # range is wider than the median's distance to it and the verdict says so
        each = [self.check(v) for v in self.values if not math.isnan(v)]
        mixed = any(each) and not all(each)
        if self.check(self.median):
            return f'met{CROSSES if mixed else ""}'
        return f'**not met**{CROSSES if mixed else ""}'


Rep = dict[str, Any]     # the results of one repetition, by item key


def column(reps: list[Rep], f: Callable[[Rep], float]) -> list[float]:
    """``f`` of every repetition; NaN where a repetition lacks what ``f`` reads."""
    out = []
    for rep in reps:
        try:
            out.append(float(f(rep)))
        except (KeyError, TypeError, ValueError, ZeroDivisionError):
            out.append(math.nan)
    return out


def machine() -> dict[str, Any]:
    """Host, CPU model, cores, OS, Python and load average, for the report's header."""
    model = ''
    try:
        for ln in Path('/proc/cpuinfo').read_text().splitlines():
            if ln.startswith('model name'):
                model = ln.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {'host': platform.node(), 'cpu': model, 'cores': os.cpu_count(),
            'os': f'{platform.system()} {platform.release()}',
            'python': platform.python_version(), 'load': os.getloadavg(), 'idle': cpu_idle()}


def cpu_idle() -> str:
    """What an idle CPU does here: the cpuidle driver and, for a guest's ``haltpoll``, how long
    it polls before it halts (a halted vCPU wakes slower, into colder caches)."""
    def read(path: str) -> str:
        try:
            return Path(path).read_text().strip()
        except OSError:
            return ''
    drv = read('/sys/devices/system/cpu/cpuidle/current_driver')
    if not drv:
        return ''
    poll = read('/sys/module/haltpoll/parameters/guest_halt_poll_ns')
    return f'cpuidle driver {drv}' + (f', guest_halt_poll_ns {poll}' if poll else '')


def cpu_times() -> list[int]:
    """Aggregate /proc/stat jiffies: user nice system idle iowait irq softirq steal."""
    try:
        return [int(x) for x in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:9]]
    except OSError:
        return [0] * 8


def steal_share(a: list[int], b: list[int]) -> tuple[float, float]:
    """(steal, busy) as fractions of all CPU time between two /proc/stat readings."""
    d = [y - x for x, y in zip(a, b)]
    total = sum(d)
    if total <= 0:
        return math.nan, math.nan
    return d[7] / total, (total - d[3] - d[4]) / total
