"""Child processes of the tools (``tsmc experiment``, ``tsmc bench``): their environment, their
log file, and their resource usage.

Every child runs ``python -m tsmc_ros.cli <args>`` with this interpreter, its stdout and stderr
in one log file, and DDS on loopback (:func:`ros_env`). A child is reaped with ``wait4`` so that
its CPU time is known once it has exited.

Its peak resident memory is not wait4's ``ru_maxrss``: Linux carries the parent's peak into a child
across fork and exec (``signal->maxrss``), so that figure is at least the parent's RSS when it
started the child. :class:`Child` instead samples ``VmHWM`` of the child's own address space (it
starts afresh at exec) from ``/proc/<pid>/status``, in a thread of its own, see
:data:`HWM_SAMPLE_S`.

Stopping a child never kills one that is still working: after the signal the grace lasts as long
as it makes progress (:func:`wait_progressing`: new output, or CPU at work), and only a child
silent and idle for the whole grace is killed. A recorder closing a long run's bag is working;
killing it for taking longer than a fixed time would destroy everything it recorded.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

from tsmc_ros.io.config import use_package_dds_profile

# A child is working while it writes output or uses at least this share of a core.
PROGRESS_CPU_SHARE = 0.05

# Period (s) of a child's VmHWM sampler. VmHWM is itself a high-water mark, so a read sees every
# peak before it, however short; only growth after the last read before exit is missed.
HWM_SAMPLE_S = 0.1


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment for the children: loopback DDS and one domain id (``domain_id``, else the
    caller's ``ROS_DOMAIN_ID``, else one derived from this process id)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    elif 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('MPLBACKEND', 'Agg')
    use_package_dds_profile(env)
    return env


@dataclass
class Child:
    """A child process with its log file; reaped with ``wait4`` to get its rusage.

    ``maxrss_mb`` (set when reaped) is the child's own peak RSS: the largest ``VmHWM`` read from
    ``/proc/<pid>/status``, every :data:`HWM_SAMPLE_S` s by a daemon thread started here and once
    more in every :meth:`poll` right before ``wait4``. VmHWM is kept by the kernel per address
    space, so it covers only this pid (not its children, nor what it ran before an exec), and it
    is a high-water mark: each read includes every earlier peak. A dead child's status has no
    VmHWM (its memory is released before it becomes a zombie, so waiting with ``WNOWAIT`` would
    not help): growth after the last read while it was alive, at most one sampling period (less
    when the caller polls often), is missed; NaN if no read succeeded. ``ru_maxrss_mb`` is wait4's
    figure, kept for reference: it includes the RSS inherited from this process.
    """

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: TextIO
    t_start: float
    returncode: int | None = None
    maxrss_mb: float = float('nan')
    ru_maxrss_mb: float = float('nan')
    cpu_s: float = float('nan')
    wall_s: float = float('nan')
    killed: bool = False
    _hwm_kb: int = field(default=-1, init=False, repr=False, compare=False)
    # Held while reading /proc/<pid> and while reaping: no read after the reap, when the pid may
    # already belong to another process.
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False,
                                   compare=False)
    _sampler: threading.Thread | None = field(default=None, init=False, repr=False,
                                              compare=False)

    def __post_init__(self) -> None:
        # Popen returns only after the exec, so no read sees the forked copy of this process.
        if self.returncode is None and self._sample_hwm():
            self._sampler = threading.Thread(target=self._sample_loop, daemon=True,
                                             name=f'hwm-{self.name}')
            self._sampler.start()

    def _sample_hwm(self) -> bool:
        """Read VmHWM once and keep the largest; False once reaped or no VmHWM (exited)."""
        with self._lock:
            if self.returncode is not None:
                return False
            kb = vm_hwm_kb(self.popen.pid)
            if kb is None:
                return False
            self._hwm_kb = max(self._hwm_kb, kb)
            return True

    def _sample_loop(self) -> None:
        while self.returncode is None:
            time.sleep(HWM_SAMPLE_S)
            if not self._sample_hwm():
                return

    def poll(self) -> int | None:
        if self.returncode is None:
            self._sample_hwm()     # the last read before the reap, if it is still alive
            with self._lock:
                if self.returncode is None:
                    pid, status, ru = os.wait4(self.popen.pid, os.WNOHANG)
                    if pid:
                        self._reaped(status, ru)
        return self.returncode

    def _reaped(self, status: int, ru: Any) -> None:
        self.returncode = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.returncode   # Popen must not reap it again
        self.maxrss_mb = self._hwm_kb / 1024.0 if self._hwm_kb >= 0 else float('nan')
        self.ru_maxrss_mb = ru.ru_maxrss / 1024.0    # Linux: KiB; includes the inherited peak
        self.cpu_s = ru.ru_utime + ru.ru_stime
        self.wall_s = time.monotonic() - self.t_start
        self.log.close()

    def alive(self) -> bool:
        return self.poll() is None

    def wait(self, timeout: float) -> int:
        end = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > end:
                raise TimeoutError(f'{self.name} still running after {timeout:.0f} s')
            time.sleep(0.02)
        assert self.returncode is not None
        return self.returncode

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        """Send ``sig`` and wait while the child makes progress; kill it only after
        ``timeout`` s without any (no output, no CPU work); the exit code. ``killed`` says
        whether it had to be killed."""
        if self.poll() is None:
            self.popen.send_signal(sig)
            if wait_progressing(self.poll, self.popen.pid, timeout, self._log_size) is None:
                self.killed = True
                self.popen.kill()
                self.wait(10.0)
        assert self.returncode is not None
        return self.returncode

    def _log_size(self) -> int:
        try:
            return self.log_path.stat().st_size
        except OSError:
            return -1

    def cpu_now(self) -> float:
        """CPU seconds (user + system) used so far, from /proc (NaN once reaped)."""
        return cpu_seconds(self.popen.pid)

    def text(self) -> str:
        """Everything the child has written to its log so far."""
        if not self.log.closed:
            self.log.flush()
        try:
            return self.log_path.read_text(errors='replace')
        except OSError:
            return ''

    def tail(self, n: int = 20) -> str:
        return '\n'.join(self.text().splitlines()[-n:])


def cpu_seconds(pid: int) -> float:
    """CPU seconds (user + system) a live process has used, from /proc (NaN if gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def vm_hwm_kb(pid: int) -> int | None:
    """Peak RSS (kB) of a live process's address space, ``VmHWM`` in /proc (None if gone or
    a zombie, whose status has no Vm* lines)."""
    try:
        with open(f'/proc/{pid}/status', 'rb') as fh:
            for line in fh:
                if line.startswith(b'VmHWM:'):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def wait_progressing(poll: Callable[[], int | None], pid: int, idle: float,
                     output_size: Callable[[], int], check_s: float = 0.5) -> int | None:
    """Wait for a process to exit while it makes progress; its exit code, or None once it made
    none for ``idle`` s. Progress, per ``check_s`` window: ``output_size()`` changed (its log or
    its stdout grew), or it used at least :data:`PROGRESS_CPU_SHARE` of a core (a close that
    computes without printing). An idle process blocked on the network uses far less."""
    t_progress = t_check = time.monotonic()
    out, cpu = output_size(), cpu_seconds(pid)
    while (rc := poll()) is None:
        now = time.monotonic()
        if now - t_check >= check_s:
            out2, cpu2 = output_size(), cpu_seconds(pid)
            if out2 != out or cpu2 - cpu >= PROGRESS_CPU_SHARE * (now - t_check):
                t_progress = now
            out, cpu, t_check = out2, cpu2, now
        if now - t_progress > idle:
            return None
        time.sleep(0.02)
    return rc


def start(name: str, args: list[str], env: dict[str, str], log_path: Path) -> Child:
    """Start ``tsmc <args>`` as child ``name``, its output (and the command line) in
    ``log_path``. The interpreter is exec'd directly (no shell, no wrapper), so the child's pid
    is the process that does the work and its memory is what :class:`Child` measures."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    fh = log_path.open('w')
    cmd = [sys.executable, '-m', 'tsmc_ros.cli', *args]
    fh.write('$ ' + ' '.join(cmd) + '\n')
    fh.flush()
    popen = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL)
    return Child(name, popen, log_path, fh, time.monotonic())


def wait_for_text(child: Child, text: str, timeout: float) -> bool:
    """True as soon as ``text`` is in the child's log; False if the child exited first
    (``child.returncode`` is set) or ``timeout`` s passed (it is None)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in child.text():
            return True
        if not child.alive():
            return False
        time.sleep(0.05)
    return False
