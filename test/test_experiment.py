"""`tsmc experiment` end to end over real ROS processes, and its equality with the in-process
backend and with a replay of the recorded states."""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import _next_domain, start, tsmc_cmd
from tsmc_ros.tools import inprocess
from tsmc_ros import topics
from tsmc_ros.io.bag import read_info, read_joint_states

DURATION = 3.0
CONTROLLERS = ('tsmc', 'pd', 'lsmc')


@pytest.fixture(scope='module')
def experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    import os
    out = tmp_path_factory.mktemp('experiment')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(_next_domain()), PYTHONUNBUFFERED='1')
    res = subprocess.run(tsmc_cmd('experiment', '--out', str(out), '--duration', str(DURATION),
                                  '--controllers', ','.join(CONTROLLERS)),
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return out, res.stdout


def test_all_outputs_exist_and_table_is_complete(experiment: tuple[Path, str]) -> None:
    out, stdout = experiment
    for name in ('table.md', 'table.csv', 'table.json', 'summary.md'):
        assert (out / name).is_file(), name
    table = json.loads((out / 'table.json').read_text())
    assert set(table) == set(CONTROLLERS)
    for c in CONTROLLERS:
        assert set(table[c]) == set(topics.JOINT_NAMES)
        for j in topics.JOINT_NAMES:
            idx = table[c][j]
            assert set(idx) == {'L2e', 'eF', 'L2u', 'um'}
            assert all(np.isfinite(v) and v >= 0 for v in idx.values())
    pngs = sorted(p.name for p in (out / 'figures').glob('*.png'))
    for c in CONTROLLERS:
        assert any(p.startswith(c) for p in pngs), pngs
    assert any(p.startswith('overlay') for p in pngs)
    for c in CONTROLLERS:                             # the arm animation, from the bag
        assert (out / 'figures' / f'{c}_arm.gif').read_bytes()[:6] == b'GIF89a'
    # the table is printed at the end: one row per controller and joint
    for c in CONTROLLERS:
        for j in '123':
            assert f'| {c.upper()} | {j} | ' in stdout, stdout[-2000:]
    summary = (out / 'summary.md').read_text()
    assert 'real-time factor' in summary and 'lockstep' in summary
    # every fault count of the driver, per run, from its final diagnostics in the bag: a
    # lockstep run has none of the realtime faults, so each is a number, 0 (not '-')
    head = next(ln for ln in summary.splitlines() if ln.startswith('| controller |'))
    assert [h.strip() for h in head.strip('|').split('|')][3:] == [
        'deadline misses', 'late commands', 'overruns', 'skipped samples', 'watchdog trips',
        'lockstep timeouts', 'current clamps']
    for c in CONTROLLERS:
        row = next(ln for ln in summary.splitlines() if ln.startswith(f'| {c} |'))
        assert [v.strip() for v in row.strip('|').split('|')][3:8] == ['0'] * 5, row


def test_every_bag_reads_back_with_rosbags(experiment: tuple[Path, str]) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out, _ = experiment
    for c in CONTROLLERS:
        bag = out / 'bags' / c
        info = read_info(bag)
        assert info.custom.get('controller_type') == c
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            conns = [x for x in reader.connections if x.topic == topics.CURRENT_CMD]
            msgs = [reader.deserialize(raw, conn.msgtype)
                    for conn, _, raw in reader.messages(connections=conns)]
        expected = int(round(DURATION * 1000)) + 1
        assert len(msgs) >= expected                # every sample answered (maybe re-answered)
        assert msgs[0].header.stamp.sec == 0 and msgs[0].header.stamp.nanosec == 0
        assert list(msgs[0].name) == list(topics.JOINT_NAMES)


def test_tsmc_error_shrinks_over_the_run(experiment: tuple[Path, str]) -> None:
    out, _ = experiment
    tr = read_joint_states(out / 'bags' / 'tsmc', [topics.TRACKING])[topics.TRACKING]
    t, e = tr.t, tr.position
    early = np.abs(e[(t > 0.2) & (t < 1.0)]).max()
    late = np.abs(e[t > DURATION - 1.0]).max()
    assert late < 0.5 * early, (early, late)


@pytest.mark.parametrize('controller', CONTROLLERS)
def test_inprocess_backend_equals_lockstep_ros_step_for_step(experiment: tuple[Path, str],
                                                             controller: str) -> None:
    out, _ = experiment
    rec = read_joint_states(out / 'bags' / controller,
                            [topics.CURRENT_CMD, topics.JOINT_STATES, topics.GROUND_TRUTH])
    data = inprocess.run(controller, DURATION)
    cmd = rec[topics.CURRENT_CMD]
    assert np.array_equal(cmd.stamp_ns, data.stamp_ns)
    assert np.array_equal(cmd.effort, data.u)                       # bit for bit
    assert np.array_equal(rec[topics.JOINT_STATES].position, data.y)
    assert np.array_equal(rec[topics.GROUND_TRUTH].position, data.q)


def test_composed_backend_equals_separate_processes(experiment: tuple[Path, str],
                                                   tmp_path: Path, ros_env: dict[str, str]) -> None:
    out, _ = experiment
    res = subprocess.run(tsmc_cmd('experiment', '--out', str(tmp_path), '--duration', '1.0',
                                  '--controllers', 'tsmc', '--backend', 'composed',
                                  '--no-figures'),
                         env=ros_env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    a = read_joint_states(tmp_path / 'bags' / 'tsmc', [topics.CURRENT_CMD])[topics.CURRENT_CMD]
    b = read_joint_states(out / 'bags' / 'tsmc', [topics.CURRENT_CMD])[topics.CURRENT_CMD]
    assert len(a.stamp_ns) == 1001
    assert np.array_equal(a.effort, b.effort[:1001])
    assert not (tmp_path / 'figures').exists() or \
        not list((tmp_path / 'figures').glob('*.gif'))          # --no-figures: no animation


@pytest.mark.parametrize('controller', CONTROLLERS)
def test_replayed_states_reproduce_the_recorded_commands(experiment: tuple[Path, str],
                                                         ros_context: object,
                                                         ros_env: dict[str, str],
                                                         controller: str) -> None:
    """Replay /joint_states of a lockstep run into a fresh controller of the same type: the
    same commands, bit for bit (for the adaptive laws too: the network relearns the same
    weights from the same samples)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    out, _ = experiment
    bag = out / 'bags' / controller
    recorded = read_joint_states(bag, [topics.CURRENT_CMD])[topics.CURRENT_CMD]
    node = rclpy.create_node('replay_check', context=ros_context)
    got: dict[int, list[float]] = {}

    def on_cmd(msg: JointState) -> None:
        got[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = list(msg.effort)

    qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, topics.CURRENT_CMD, on_cmd, qos)
    ex = EventsExecutor(context=ros_context)
    ex.add_node(node)
    ctrl = start(tsmc_cmd('controller', '--ros-args', '-p', f'controller_type:={controller}',
                          '-p', 'state_timeout:=5.0'), ros_env)
    replay = None
    try:
        end = time.monotonic() + 60
        while node.count_publishers(topics.CURRENT_CMD) < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        replay = start(tsmc_cmd('replay', str(bag), '--topics', topics.JOINT_STATES,
                                '--wait-subscribers', '1'), ros_env)
        expected = len(recorded.stamp_ns)
        end = time.monotonic() + 60
        while len(got) < expected and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
            if replay.poll() is not None and len(got) < expected:
                # replay finished: the controller may still be answering a backlog (and
                # spin_once runs one callback): take answers until none has come for 2 s
                quiet = time.monotonic() + 2.0
                while len(got) < expected and time.monotonic() < min(quiet, end):
                    n = len(got)
                    ex.spin_once(timeout_sec=0.05)
                    if len(got) > n:
                        quiet = time.monotonic() + 2.0
                break
    finally:
        for p in (replay, ctrl):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(10)
        ex.shutdown()
        node.destroy_node()
    assert len(got) == len(recorded.stamp_ns), (len(got), len(recorded.stamp_ns))
    replayed = np.array([got[s] for s in recorded.stamp_ns.tolist()])
    assert np.array_equal(replayed, recorded.effort)
    assert np.abs(recorded.effort).max() > 0.1          # a run that drove the arm


def test_ctrl_c_leaves_closed_bags_and_no_tables_and_a_rerun_works(
        experiment: tuple[Path, str], tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) during the run of an
    experiment whose output holds an earlier complete one: exit 130 with one line, the
    interrupted run's bag closed and readable, no table or summary of the earlier experiment
    left beside it; the same command then runs to the end."""
    import os
    import shutil
    import signal
    out = tmp_path / 'out'
    shutil.copytree(experiment[0], out)               # an earlier, complete experiment
    shutil.rmtree(out / 'logs')                       # (its driver log has said 'sample 0')
    assert (out / 'table.md').exists() and (out / 'summary.md').exists()
    cmd = tsmc_cmd('experiment', '--out', str(out), '--duration', '1.0', '--controllers',
                   'pd', '--no-figures')
    p = subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        sim = out / 'logs' / 'pd' / 'sim_driver.log'
        end = time.monotonic() + 120
        while not (sim.exists() and 'sample 0' in sim.read_text(errors='replace')):
            assert time.monotonic() < end and p.poll() is None, p.communicate()[0]
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGINT)
        text = p.communicate(timeout=120)[0]
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, text
    assert 'tsmc experiment: interrupted' in text and 'Traceback' not in text, text
    assert not list(out.glob('table*')) and not (out / 'summary.md').exists()
    info = read_info(out / 'bags' / 'pd')                   # closed: footer, metadata.yaml
    assert not info.recovered and (out / 'bags' / 'pd' / 'metadata.yaml').exists()
    rerun = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert (out / 'table.md').exists() and (out / 'summary.md').exists()
