"""`tsmc send-trajectory` against a real controller node: accepted and rejected trajectories."""
from __future__ import annotations

import subprocess
import time

import pytest

from conftest import start, tsmc_cmd


def _wait_for(proc: subprocess.Popen[str], text: str, timeout: float = 30.0) -> str:
    """Read the process's output until ``text`` appears (or fail)."""
    import os
    import selectors
    assert proc.stdout is not None
    os.set_blocking(proc.stdout.fileno(), False)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf = ''
    end = time.monotonic() + timeout
    while time.monotonic() < end and text not in buf:
        for _ in sel.select(0.1):
            buf += proc.stdout.read() or ''
    assert text in buf, buf
    return buf


def test_send_trajectory_accepted_and_rejected(ros_env: dict[str, str]) -> None:
    ctrl = start(tsmc_cmd('controller', '--ros-args', '-p', 'reference:=hold'), ros_env)
    try:
        _wait_for(ctrl, 'active')
        ok = subprocess.run(tsmc_cmd('send-trajectory', '--point', '1.0:0.2,0.1,-0.1',
                                     '--point', '2.0:0.0,0.3,0.0'),
                            env=ros_env, capture_output=True, text=True, timeout=60)
        assert ok.returncode == 0, ok.stdout + ok.stderr
        assert 'sent 2 point(s)' in ok.stdout
        _wait_for(ctrl, 'trajectory accepted: 2 points, spline interpolation')
        # an unknown joint name: rejected, and the controller stays alive
        bad = subprocess.run(tsmc_cmd('send-trajectory', '--joints', 'joint1,joint2,elbow',
                                      '--point', '1.0:0.2,0.1,-0.1'),
                             env=ros_env, capture_output=True, text=True, timeout=60)
        assert bad.returncode == 0, bad.stdout + bad.stderr
        _wait_for(ctrl, 'trajectory rejected')
        assert ctrl.poll() is None
    finally:
        ctrl.terminate()
        ctrl.wait(15)


@pytest.mark.parametrize('point', ['abc', '1.0', '1.0:0.1,x,0.3', '1:1,2,3:1,2,3:1,2,3:1,2,3'])
def test_send_trajectory_bad_point_syntax(point: str, ros_env: dict[str, str]) -> None:
    res = subprocess.run(tsmc_cmd('send-trajectory', '--point', point), env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and 'bad --point' in res.stderr
