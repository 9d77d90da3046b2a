"""tools/procs.py: a stopping child is killed only after a grace without progress (no output,
no CPU work), never while it still works, however long that takes: what keeps a runner from
destroying a recorder that is closing a long bag. And a child's peak RSS is its own (sampled
VmHWM), not the parent's that Linux carries into wait4's ru_maxrss."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tsmc_ros.tools import procs

# After SIGINT, the child below goes on for WORK_S s in one of three ways, then exits 0.
WORK_S = 3.0
CHILD = r'''
import signal, sys, time
mode, work = sys.argv[1], float(sys.argv[2])
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
print('ready', flush=True)
while not stop:
    time.sleep(0.01)
end = time.monotonic() + work
while time.monotonic() < end:
    if mode == 'prints':
        print('closing: still writing', flush=True)
        time.sleep(0.3)
    elif mode == 'computes':
        sum(i * i for i in range(10000))          # silent CPU work
    else:
        time.sleep(0.05)                           # 'hangs': neither
print('closed', flush=True)
'''


def child(tmp_path: Path, mode: str) -> procs.Child:
    log = tmp_path / f'{mode}.log'
    fh = log.open('w')
    p = subprocess.Popen([sys.executable, '-c', CHILD, mode, str(WORK_S)], stdout=fh,
                         stderr=subprocess.STDOUT)
    c = procs.Child(mode, p, log, fh, time.monotonic())
    assert procs.wait_for_text(c, 'ready', 30.0), c.text()
    return c


def test_a_child_that_prints_or_computes_is_waited_for_beyond_the_grace(tmp_path: Path) -> None:
    for mode in ('prints', 'computes'):
        c = child(tmp_path, mode)
        t0 = time.monotonic()
        assert c.stop(signal.SIGINT, 1.0) == 0, (mode, c.text())
        assert not c.killed and 'closed' in c.text()
        assert time.monotonic() - t0 >= WORK_S          # it took longer than the grace


def test_a_child_without_progress_is_killed_after_the_grace(tmp_path: Path) -> None:
    c = child(tmp_path, 'hangs')
    t0 = time.monotonic()
    assert c.stop(signal.SIGINT, 1.0) == -signal.SIGKILL
    assert c.killed and 'closed' not in c.text()
    assert time.monotonic() - t0 < WORK_S              # killed before it would have ended


# Allocates and touches ALLOC_MB, frees it at once (a peak far shorter than HWM_SAMPLE_S), then
# lives on for LINGER_S s with a small RSS before it exits 0.
ALLOC_MB, LINGER_S = 50, 0.5
ALLOCATES = r"""
import sys, time
n = int(sys.argv[1]) * 2**20
b = bytearray(n)
b[::4096] = b'\x01' * len(range(0, n, 4096))      # touch every page
del b
time.sleep(float(sys.argv[2]))
"""


def rss_mb() -> float:
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    raise AssertionError('no VmRSS')


def test_peak_rss_is_the_childs_own_not_the_parents_it_inherits(tmp_path: Path) -> None:
    big = bytearray(300 * 2**20)
    big[::4096] = b'\x01' * len(range(0, len(big), 4096))
    parent_mb = rss_mb()
    assert parent_mb > 300
    log = tmp_path / 'alloc.log'
    fh = log.open('w')
    p = subprocess.Popen([sys.executable, '-c', ALLOCATES, str(ALLOC_MB), str(LINGER_S)],
                         stdout=fh, stderr=subprocess.STDOUT)
    c = procs.Child('alloc', p, log, fh, time.monotonic())
    time.sleep(LINGER_S + 1.0)       # no poll meanwhile: the sampler alone must see the peak
    assert c.wait(10.0) == 0, c.text()
    del big
    assert ALLOC_MB - 10 < c.maxrss_mb < 150, (c.maxrss_mb, parent_mb)
    assert c.maxrss_mb < parent_mb / 2
    assert c.ru_maxrss_mb >= 0.95 * parent_mb, (c.ru_maxrss_mb, parent_mb)   # the inherited one


def test_the_sampler_stops_once_reaped_and_a_zombie_has_no_vmhwm(tmp_path: Path) -> None:
    log = tmp_path / 'short.log'
    fh = log.open('w')
    p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(0.3)'], stdout=fh,
                         stderr=subprocess.STDOUT)
    c = procs.Child('short', p, log, fh, time.monotonic())
    assert procs.vm_hwm_kb(p.pid) is not None and c._sampler is not None
    os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOWAIT)     # exited, not reaped: a zombie
    assert 'zombie' in Path(f'/proc/{p.pid}/status').read_text()
    assert procs.vm_hwm_kb(p.pid) is None
    assert c.wait(5.0) == 0 and 3 < c.maxrss_mb < 100
    c._sampler.join(1.0)
    assert not c._sampler.is_alive()
