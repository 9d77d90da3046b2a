"""The used-by paths of docs/USER_GUIDE.md on bags the package itself wrote, over real processes.

One ``tsmc experiment --backend ros`` run (driver, controller and recorder in three processes)
writes ``<out>/bags/pd``; on that bag:

* ``tsmc replay BAG`` with no options, as the guide gives it: exit 0, /tf and /tf_static
  (tf2_msgs: no PyPI wheel) skipped with one line each, everything else sent (its count), and
  what a subscriber started before it gets of /joint_states and /armature_current_cmd is an
  unbroken, byte-identical tail of the bag's. Only a tail, often an empty one: DDS matches a
  participant that was running before the replay when it next announces itself (every 3 s),
  the bag holds 1 s of samples, and what goes out before the match is not delivered
  (volatile topics);
* ``tsmc replay BAG --wait-subscribers 1`` with a subscriber on every topic it publishes: every
  message of every one of them arrives, in order, byte for byte;
* ``tsmc metrics BAG --out DIR``: exit 0 and the table, equal to the experiment's own;

and the guide's run by hand: ``tsmc controller``, ``tsmc send-trajectory``, ``tsmc recorder`` and
``tsmc sim-driver`` as separate processes, the injected trajectory in the recorded reference, and
``tsmc metrics`` on that recording.
"""
from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import ROOT, _next_domain, tsmc_cmd
from test_no_loss import Proc
from tsmc_ros import topics
from tsmc_ros.io import tf
from tsmc_ros.io.bag import iter_raw, read_info, read_joint_states

CONTROLLER = 'pd'
DURATION = 1.0
SKIPPED = {tf.TF, tf.TF_STATIC}          # tf2_msgs/msg/TFMessage: not installed here


def _env() -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(_next_domain()), PYTHONUNBUFFERED='1')
    env.pop('ROS_STATIC_PEERS', None)
    return env


@pytest.fixture(scope='module')
def experiment_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('used_by')
    t0 = time.monotonic()
    res = subprocess.run(tsmc_cmd('experiment', '--backend', 'ros', '--controllers', CONTROLLER,
                                  '--duration', str(DURATION), '--out', str(out), '--no-figures'),
                         env=_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    print(f'FIGURE used_by_experiment_wall_s = {time.monotonic() - t0:.1f}')
    bag = out / 'bags' / CONTROLLER
    info = read_info(bag)
    assert SKIPPED <= set(info.topics) and info.topics[tf.TF] == tf.TF_MESSAGE, info.topics
    return bag


def _by_topic(bag: Path, names: Iterable[str]) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {t: [] for t in names}
    for m in iter_raw(bag, list(out)):
        out[m.topic].append(m.data)
    return out


def _collect(ctx: Any, proc: subprocess.Popen[str], types: dict[str, str],
             want: dict[str, int]) -> dict[str, list[bytes]]:
    """Raw bytes per topic, from subscriptions made before ``proc`` (a replay) starts
    publishing, until it has exited and all of ``want`` has come or nothing for 1 s."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from tsmc_ros.nodes.replay import message_class

    node = rclpy.create_node('used_by_listener', context=ctx)
    got: dict[str, list[bytes]] = {t: [] for t in types}
    qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
    for t, ty in types.items():
        node.create_subscription(message_class(ty), t, got[t].append, qos, raw=True)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)

    def complete() -> bool:
        return all(len(got[t]) >= n for t, n in want.items())

    end = time.monotonic() + 60
    quiet = None
    while time.monotonic() < end and not (proc.poll() is not None and complete()):
        n = sum(map(len, got.values()))
        ex.spin_once(timeout_sec=0.05)
        if proc.poll() is not None:
            if sum(map(len, got.values())) > n or quiet is None:
                quiet = time.monotonic() + 1.0
            elif time.monotonic() > quiet:
                break
    ex.shutdown()
    node.destroy_node()
    return got


def _as_sent(recorded: list[bytes]) -> list[bytes]:
    """What a subscriber takes of republished serialized messages: rmw_fastrtps pads a
    serialized payload with zeros to a multiple of 4 bytes (CDR readers ignore them; the
    recorder's /robot_description and some /diagnostics are 2 or 3 bytes short of that)."""
    return [b + bytes(-len(b) % 4) for b in recorded]


def _finish(p: subprocess.Popen[str]) -> tuple[str, str]:
    """The output of a replay that should have ended by now; killed (and failed) if not."""
    try:
        return p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f'replay still running after its bag:\n{out}{err}') from None


def _skip_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip()]


EXPECTED_SKIPS = sorted(f'tsmc replay: skipping {t} (tf2_msgs/msg/TFMessage): message package '
                        'tf2_msgs is not installed' for t in SKIPPED)


def test_replay_without_options(experiment_bag: Path, ros_context: Any,
                                ros_env: dict[str, str]) -> None:
    info = read_info(experiment_bag)
    published = {t: n for t, n in info.counts.items() if t not in SKIPPED}
    watched = (topics.JOINT_STATES, topics.CURRENT_CMD)
    recorded = _by_topic(experiment_bag, watched)
    assert all(len(recorded[t]) == info.counts[t] > 1000 for t in watched), info.counts
    p = subprocess.Popen(tsmc_cmd('replay', str(experiment_bag)), env=ros_env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got = _collect(ros_context, p, {t: info.topics[t] for t in watched},
                   {t: info.counts[t] for t in watched})
    out, err = _finish(p)
    assert p.returncode == 0, out + err
    assert 'Traceback' not in err and sorted(_skip_lines(err)) == EXPECTED_SKIPS, err
    total = sum(published.values())
    assert f'tsmc_replay: ready, {total} messages on {len(published)} topics' in out, out
    assert f'tsmc_replay: done, {total} messages' in out, out
    for t in watched:
        n = len(got[t])
        # an unbroken tail: nothing lost, reordered or altered once the subscriber matched
        assert got[t] == _as_sent(recorded[t])[len(recorded[t]) - n:], (t, n)
        print(f'FIGURE used_by_replay_no_options_{t.strip("/")}_received = {n} of '
              f'{len(recorded[t])}')


def test_replay_waiting_for_subscribers_delivers_every_message(
        experiment_bag: Path, ros_context: Any, ros_env: dict[str, str]) -> None:
    info = read_info(experiment_bag)
    types = {t: ty for t, ty in info.topics.items() if t not in SKIPPED}
    recorded = _by_topic(experiment_bag, types)
    assert {t: len(v) for t, v in recorded.items()} == {t: info.counts[t] for t in types}
    p = subprocess.Popen(tsmc_cmd('replay', str(experiment_bag), '--wait-subscribers', '1'),
                         env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got = _collect(ros_context, p, types, {t: len(v) for t, v in recorded.items()})
    out, err = _finish(p)
    assert p.returncode == 0, out + err
    assert sorted(_skip_lines(err)) == EXPECTED_SKIPS, err
    assert {t: len(v) for t, v in got.items()} == {t: len(v) for t, v in recorded.items()}
    for t in types:
        assert got[t] == _as_sent(recorded[t]), t       # in order, byte for byte


def _metrics(bag: Path, out: Path) -> tuple[str, dict[str, Any]]:
    r = subprocess.run(tsmc_cmd('metrics', str(bag), '--out', str(out), '--no-figures'),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout, json.loads((out / 'table.json').read_text())


def _rows(text: str, name: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.startswith(f'| {name.upper()} | ')]


def test_metrics_of_the_experiment_bag(experiment_bag: Path, tmp_path: Path) -> None:
    stdout, table = _metrics(experiment_bag, tmp_path / 'm')
    rows = _rows(stdout, CONTROLLER)
    assert len(rows) == 3, stdout
    # the experiment computed its table from the same bag: the same rows, the same floats
    own = experiment_bag.parent.parent
    assert rows == _rows((own / 'table.md').read_text(), CONTROLLER)
    assert table == json.loads((own / 'table.json').read_text())


def test_nodes_by_hand_with_an_injected_trajectory(tmp_path: Path) -> None:
    """The guide's three terminals plus ``tsmc send-trajectory``. The recorder records every
    package topic but the trajectory's: send-trajectory publishes once its first subscriber has
    matched, so with a recorder on that topic the controller could be the one to miss it
    (volatile)."""
    env = _env()
    bag = tmp_path / 'runs' / CONTROLLER
    t0 = time.monotonic()
    phases: dict[str, float] = {}

    def mark(what: str) -> None:
        phases[what] = round(time.monotonic() - t0, 1)

    procs: list[Proc] = []
    try:
        recorded = [t for t in topics.PACKAGE_TOPICS if t != topics.TRAJECTORY]
        rec = Proc(env, 'recorder', '--output', str(bag), '--ros-args', '-p',
                   f'controller_type:={CONTROLLER}', '-p', f'topics:=[{", ".join(recorded)}]')
        procs.append(rec)
        ctrl = Proc(env, 'controller', '--ros-args', '--params-file',
                    str(ROOT / 'config' / 'controller.yaml'), '--params-file',
                    str(ROOT / 'config' / f'{CONTROLLER}.yaml'), '-p', 'reference:=hold')
        procs.append(ctrl)
        ctrl.wait_for('active: answering', 60)
        mark('controller active')
        r = subprocess.run(tsmc_cmd('send-trajectory', '--point', '0.4:0.2,0.1,-0.1',
                                    '--point', '1.2:0.0,0.3,0.0'),
                           env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and 'sent 2 point(s)' in r.stdout, r.stdout + r.stderr
        ctrl.wait_for('trajectory accepted: 2 points', 10)
        mark('trajectory accepted')
        rec.wait_for('tsmc_recorder: ready', 60)
        mark('recorder ready')
        r = subprocess.run(tsmc_cmd('sim-driver', '--ros-args', '--params-file',
                                    str(ROOT / 'config' / 'sim_driver.yaml'), '-p',
                                    'duration:=1.5'),
                           env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        mark('driver done')
        assert ctrl.stop() == 0, ctrl.text()
        assert rec.stop() == 0, rec.text()
        rec.wait_for('tsmc_recorder: closed', 10)
        mark('recorder closed')
    finally:
        for p in procs:
            p.finish()
    print(f'FIGURE used_by_nodes_by_hand_wall_s = {phases}')
    assert set(read_info(bag).topics) == set(recorded) | SKIPPED | {tf.ROBOT_DESCRIPTION}
    s = read_joint_states(bag, [topics.REFERENCE, topics.CURRENT_CMD])
    ref, cmd = s[topics.REFERENCE], s[topics.CURRENT_CMD]
    assert len(cmd.stamp_ns) == 1501 and np.array_equal(ref.stamp_ns, cmd.stamp_ns)
    at = {round(float(t), 3): q for t, q in zip(ref.stamp_ns * 1e-9, ref.position)}
    # the injected points, reached at their times from the start of the run, then held
    np.testing.assert_allclose(at[0.0], [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(at[0.4], [0.2, 0.1, -0.1], atol=1e-9)
    for t in (1.2, 1.5):
        np.testing.assert_allclose(at[t], [0.0, 0.3, 0.0], atol=1e-9)
    stdout, table = _metrics(bag, tmp_path / 'm')
    assert len(_rows(stdout, CONTROLLER)) == 3, stdout
    assert set(table) == {CONTROLLER} and set(table[CONTROLLER]) == set(topics.JOINT_NAMES)
    assert all(np.isfinite(v) and v > 0 for j in table[CONTROLLER].values() for v in j.values())
