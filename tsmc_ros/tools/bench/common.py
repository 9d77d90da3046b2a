"""What every item of ``tsmc bench`` shares: constants, the configuration, and the runner that
starts the benchmark's child processes and remembers their peak memory (item 8)."""
from __future__ import annotations

import json
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tsmc_ros.tools import procs
from tsmc_ros.tools.procs import Child

PERIOD_NS = 1_000_000                 # 1 kHz
DEADLINE = 0.8                        # fraction of T (driver default)
SPIN_OVERHEAD_S = 100e-6              # same early wake-up as the driver
CONTROLLERS = ('tsmc', 'lsmc', 'pd')


@dataclass(frozen=True)
class BenchConfig:
    """Durations (s of sim or wall time) and counts of one benchmark run."""

    repeat: int = 3
    lockstep_duration: float = 10.0      # sim s, items 1-3
    realtime_duration: float = 60.0      # sim s = wall s, items 4, 5, 7
    bare_duration: float = 60.0          # wall s of the bare deadline loop
    pingpong_count: int = 10000          # round trips
    compute_samples: int = 3000          # samples timed per controller, item 6
    fifo_priority: int = 20              # item 4 again with sched_priority (SCHED_FIFO)
    busy_wait: float = 0.0005            # item 1 again with the driver's lockstep_busy_wait
    closecost_long: bool = False         # item 9 also records and reads a 2500 s bag
    quick: bool = False

    @classmethod
    def quick_config(cls) -> 'BenchConfig':
        return cls(repeat=1, lockstep_duration=0.5, realtime_duration=2.0, bare_duration=2.0,
                   pingpong_count=1000, compute_samples=300, quick=True)


class BenchError(RuntimeError):
    """A benchmark child failed; the message carries its log tail."""


class Runner:
    """Starts the children of one benchmark run and remembers them (peak memory table)."""

    def __init__(self, cfg: BenchConfig, workdir: Path, env: dict[str, str]) -> None:
        self.cfg, self.workdir, self.env = cfg, workdir, env
        self.children: list[Child] = []
        self.mem: dict[str, list[float]] = {}      # label -> peak RSS (MB) per repetition
        self._n = 0

    def start(self, name: str, args: list[str]) -> Child:
        """``tsmc <args>``, its log numbered in start order under ``workdir/logs``."""
        self._n += 1
        c = procs.start(name, args, self.env, self.workdir / 'logs' / f'{self._n:03d}_{name}.log')
        self.children.append(c)
        return c

    def role(self, name: str, role: str, result: Path, *extra: str) -> Child:
        """A child running ``tsmc bench --role <role>``; ``extra`` goes to the role verbatim."""
        extra_l = list(extra)
        if extra_l[:1] != ['--']:
            extra_l.insert(0, '--')
        return self.start(name, ['bench', '--role', role, '--result', str(result), *extra_l])

    def one_child(self, role: str, stem: str, r: int, label: str, timeout: float,
                  *args: str, mem_label: str | None = None) -> dict[str, Any]:
        """Run one child ``role`` to completion; its JSON result (peak RSS recorded)."""
        res = self.workdir / f'{stem}{r}.json'
        c = self.role(role, role, res, '--', *args)
        c.wait(timeout)
        check(c, label)
        self.record_mem(c, mem_label or label)
        return load(res)

    def record_mem(self, c: Child, label: str) -> None:
        self.mem.setdefault(label, []).append(c.maxrss_mb)

    def stop_all(self) -> None:
        for c in reversed(self.children):
            if c.returncode is None:
                c.stop(signal.SIGINT, 10.0)


def check(c: Child, what: str) -> None:
    """BenchError unless ``c`` exited with 0 or by SIGINT."""
    if c.returncode not in (0, -signal.SIGINT):
        raise BenchError(f'{c.name} ({what}) exited with {c.returncode}; log {c.log_path}:\n'
                         f'{c.tail()}')


def wait_line(c: Child, text: str, timeout: float) -> None:
    """Wait until ``c`` printed ``text``; BenchError if it exits first or ``timeout`` passes."""
    if procs.wait_for_text(c, text, timeout):
        return
    if c.returncode is not None:
        raise BenchError(f'{c.name} exited ({c.returncode}) before "{text}"; log:\n{c.tail()}')
    raise BenchError(f'{c.name}: no "{text}" after {timeout:.0f} s; log:\n{c.tail()}')


def load(path: Path) -> dict[str, Any]:
    """The JSON result a role wrote to ``path``."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BenchError(f'no result in {path}: {exc}') from exc
