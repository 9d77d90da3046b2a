"""DDS stays on loopback (security).

While a real run talks (``tsmc experiment --backend ros``: recorder, controller and sim_driver
processes), raw AF_PACKET sockets capture every frame on every UP interface. RTPS (the DDS wire
protocol, every message starts with the magic ``b'RTPS'``) must appear on ``lo`` (this proves the
sniffer sees DDS at all) and never on any other interface. Every process the experiment starts
must carry ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the run's domain id, read from
``/proc/<pid>/environ`` while it runs.

No participant here ever uses a discovery range other than LOCALHOST, not even as a positive
control: the loopback capture is the positive control.
"""
from __future__ import annotations

import os
import select
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

from conftest import tsmc_cmd

ETH_P_ALL = 0x0003
IFF_UP = 0x1
IFF_LOOPBACK = 0x8

def up_interfaces() -> dict[str, int]:
    """Interface name -> kernel flags, for interfaces administratively UP."""
    out: dict[str, int] = {}
    for d in Path('/sys/class/net').iterdir():
        try:
            flags = int((d / 'flags').read_text(), 16)
        except (OSError, ValueError):
            continue
        if flags & IFF_UP:
            out[d.name] = flags
    return out


class Sniffer(threading.Thread):
    """Counts frames and RTPS frames on one interface (raw AF_PACKET socket, needs root)."""

    def __init__(self, iface: str) -> None:
        super().__init__(daemon=True)
        self.iface = iface
        self.sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((iface, 0))
        self.frames = 0
        self.rtps = 0
        self.first_rtps = b''
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            r, _, _ = select.select([self.sock], [], [], 0.05)
            if not r:
                continue
            data = self.sock.recv(65535)
            self.frames += 1
            if b'RTPS' in data:
                self.rtps += 1
                if not self.first_rtps:
                    self.first_rtps = data[:96]

    def stop(self) -> None:
        self._halt.set()
        self.join(2.0)
        self.sock.close()


def _descendants(root: int) -> set[int]:
    """Pids of every live descendant of ``root`` (from /proc/<pid>/stat parent links)."""
    parent: dict[int, int] = {}
    for p in Path('/proc').iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / 'stat').read_text()
        except OSError:
            continue
        parent[int(p.name)] = int(stat.rsplit(')', 1)[1].split()[1])
    out: set[int] = set()
    frontier = {root}
    while frontier:
        kids = {pid for pid, pp in parent.items() if pp in frontier} - out
        out |= kids
        frontier = kids
    return out


def _environ(pid: int) -> tuple[str, dict[str, str]] | None:
    try:
        cmd = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
        raw = Path(f'/proc/{pid}/environ').read_bytes()
    except OSError:
        return None
    env = dict(kv.split('=', 1) for kv in raw.decode(errors='replace').split('\0') if '=' in kv)
    return cmd, env


def test_dds_only_on_loopback_and_every_child_is_localhost(
        tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    assert os.geteuid() == 0, 'raw packet capture needs root'
    ifaces = up_interfaces()
    assert 'lo' in ifaces
    others = [i for i, f in ifaces.items() if not f & IFF_LOOPBACK]
    sniffers = {i: Sniffer(i) for i in ['lo', *others]}
    for s in sniffers.values():
        s.start()
    seen: dict[int, tuple[str, dict[str, str]]] = {}
    try:
        proc = subprocess.Popen(
            tsmc_cmd('experiment', '--out', str(tmp_path / 'run'), '--backend', 'ros',
                     '--controllers', 'pd', '--duration', '0.5', '--no-figures'),
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        end = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < end:
            for pid in _descendants(proc.pid) - set(seen):
                e = _environ(pid)
                # between fork and exec a child still shows the experiment's own command line:
                # take it only once it runs one of the nodes
                if e is not None and any(f'tsmc_ros.cli {r} ' in e[0] + ' '
                                         for r in ('recorder', 'controller', 'sim-driver')):
                    seen[pid] = e
            time.sleep(0.02)
        if proc.poll() is None:
            proc.kill()
        out = proc.communicate()[0]
        assert proc.returncode == 0, out
        time.sleep(0.5)
    finally:
        for s in sniffers.values():
            s.stop()
    # The experiment's children: recorder, controller and sim_driver, each on loopback and on
    # this test's domain.
    roles = {r for cmd, _ in seen.values() for r in ('recorder', 'controller', 'sim-driver')
             if f'tsmc_ros.cli {r} ' in cmd + ' '}
    assert roles == {'recorder', 'controller', 'sim-driver'}, seen
    for pid, (cmd, env) in seen.items():
        assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST', (pid, cmd)
        assert env.get('ROS_DOMAIN_ID') == str(domain_id), (pid, cmd)
        assert 'ROS_STATIC_PEERS' not in env, (pid, cmd)
    # The positive control: the same sniffer sees the run's DDS traffic on lo ...
    lo = sniffers['lo']
    assert lo.rtps > 0, f'no RTPS seen on lo in {lo.frames} frames: the sniffer is blind'
    # ... and nothing of it anywhere else.
    for i in others:
        s = sniffers[i]
        assert s.rtps == 0, (f'{s.rtps} RTPS frames on {i} (of {s.frames}); first: '
                             f'{s.first_rtps!r}')


def test_run_environment_forces_loopback_whatever_the_caller_has(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The environment ``tsmc experiment`` gives its children: LOCALHOST and the run's domain
    even when the caller's shell says otherwise, and no static peers."""
    from tsmc_ros.tools.experiment import ros_env
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.1')
    monkeypatch.setenv('ROS_DOMAIN_ID', '3')
    env = ros_env(57)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in env
    assert env['ROS_DOMAIN_ID'] == '57'
    monkeypatch.delenv('ROS_DOMAIN_ID')
    assert 1 <= int(ros_env()['ROS_DOMAIN_ID']) <= 100      # one of its own when none is set
