"""tools/procs.py: a stopping child is killed only after a grace without progress (no output,
no CPU work), never while it still works, however long that takes: what keeps a runner from
destroying a recorder that is closing a long bag."""
from __future__ import annotations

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
