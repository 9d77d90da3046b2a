"""``tsmc bench``: speed and latency of the loop, measured beside this machine's own limits.

Prints one table and writes it to ``BENCHMARKS.md`` (issue 7). Items, each repeated ``--repeat``
times (median, min, max), every measured item next to its ceiling in the same repetition:

1. lockstep closed loop over ROS, sim_driver and controller in separate processes: steps/s and
   real-time factor; ceiling: bare rclpy ping-pong of sensor_msgs/JointState between two
   processes (same QoS, same EventsExecutor + ``spin_once`` wait as the driver, same CDR-bytes
   transport as the nodes; also with rclpy message objects, for reference); ratio.
2. the same with driver and controller composed in one process (``tsmc composed``).
3. the in-process backend (:mod:`tsmc_ros.tools.inprocess`): steps/s, real-time factor.
4. realtime mode at 1 kHz with the recorder on: achieved rate, period jitter p50/p99/max,
   deadline-miss rate; ceiling: a bare absolute-deadline loop (same wait primitive, same
   deadline rule, no work) run just before it. Both again with ``sched_priority`` (SCHED_FIFO)
   for the driver, the controller and the bare loop.
5. recorder (same run as 4, every topic of the package): drops and CPU share of a core.
6. per-sample compute of the tsmc, lsmc and pd loops (filter + law + weight update) and of the
   plant step (PyBullet + exact actuator solve), inside a closed in-process loop.
7. metrics (:func:`tsmc_ros.tools.metrics_cli.compute_and_write`, tables only) on the bag of 4.
8. peak resident memory of every process (``wait4`` rusage of each child).

Every measurement runs in a child process of this command (``--role ...``, hidden options), with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and one ``ROS_DOMAIN_ID`` (``--domain-id``). Driver
runs use the real :class:`tsmc_ros.nodes.sim_driver.SimDriver` and the real ``main`` functions; the
only instrumentation is a wrapper around ``SimDriver._publish_sample`` recording
(k, perf_counter_ns) per published sample and one around ``SimDriver._choose_command`` recording
perf_counter_ns when the wait for a command returned (about 0.3 us each per sample).
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from tsmc_ros import __version__

PERIOD_NS = 1_000_000                 # 1 kHz
DEADLINE = 0.8                        # fraction of T (driver default)
SPIN_OVERHEAD_S = 100e-6              # same early wake-up as the driver
PING = '/tsmc_bench/ping'
PONG = '/tsmc_bench/pong'
CONTROLLERS = ('tsmc', 'lsmc', 'pd')
# Benchmark items with a module of their own (own arguments, own section of BENCHMARKS.md).
ITEM_MODULES = {'fastrun': 'tsmc_ros.tools.bench.fastrun', 'campaign': 'tsmc_ros.tools.bench.campaign'}
ITEM_SECTIONS = ('## Index-only runs', '## Campaigns')     # their headings in BENCHMARKS.md


def _section_span(text: str, heading: str) -> tuple[int, int] | None:
    """[start, end) of the section ``heading`` in ``text``: up to the next ``## `` heading."""
    start = 0 if text.startswith(heading + '\n') else text.find('\n' + heading + '\n') + 1
    if start <= 0 and not text.startswith(heading + '\n'):
        return None
    nxt = text.find('\n## ', start + len(heading))
    return start, len(text) if nxt < 0 else nxt + 1


def write_section(path: Path, heading: str, section: str) -> None:
    """Replace the section ``heading`` of ``path`` with ``section`` (or append it), atomically;
    the rest of the file is kept as it is."""
    text = path.read_text() if path.exists() else ''
    section = section.rstrip('\n') + '\n'
    span = _section_span(text, heading)
    if span is None:
        new = (text.rstrip('\n') + '\n\n' if text.strip() else '') + section
    else:
        rest = text[span[1]:]
        new = text[:span[0]] + section + ('\n' + rest if rest else '')
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(new)
    tmp.replace(path)


def keep_sections(text: str, path: Path, headings: tuple[str, ...] = ITEM_SECTIONS) -> str:
    """``text`` (a new BENCHMARKS.md) with the sections ``headings`` of ``path`` appended where
    ``text`` lacks them: ``tsmc bench`` rewrites the file, the items measure their own sections."""
    try:
        old = path.read_text()
    except OSError:
        return text
    for heading in headings:
        span = _section_span(old, heading)
        if span is not None and _section_span(text, heading) is None:
            text = text.rstrip('\n') + '\n\n' + old[span[0]:span[1]].rstrip('\n') + '\n'
    return text


# ============================================================================================
# configuration


@dataclass(frozen=True)
class BenchConfig:
    """Durations (s of sim or wall time) and counts of one benchmark run."""

    repeat: int = 3
    lockstep_duration: float = 10.0      # sim s, items 1-3
    realtime_duration: float = 60.0      # sim s = wall s, items 4, 5, 7 (issue: 60 s)
    bare_duration: float = 60.0          # wall s of the bare deadline loop
    pingpong_count: int = 10000          # round trips
    compute_samples: int = 3000          # samples timed per controller, item 6
    fifo_priority: int = 20              # item 4 again with sched_priority (SCHED_FIFO)
    quick: bool = False

    @classmethod
    def quick_config(cls) -> 'BenchConfig':
        return cls(repeat=1, lockstep_duration=0.5, realtime_duration=2.0, bare_duration=2.0,
                   pingpong_count=1000, compute_samples=300, quick=True)


# ============================================================================================
# child processes with rusage


@dataclass
class Child:
    """A child process of the benchmark; reaped with ``wait4`` to get its rusage."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: TextIO
    t_start: float
    returncode: int | None = None
    maxrss_mb: float = float('nan')
    cpu_s: float = float('nan')
    wall_s: float = float('nan')

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status, ru = os.wait4(self.popen.pid, os.WNOHANG)
            if pid:
                self._reaped(status, ru)
        return self.returncode

    def _reaped(self, status: int, ru: Any) -> None:
        self.returncode = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.returncode   # Popen must not reap it again
        self.maxrss_mb = ru.ru_maxrss / 1024.0    # Linux: KiB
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
        if self.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.wait(timeout)
            except TimeoutError:
                self.popen.kill()
                self.wait(10.0)
        assert self.returncode is not None
        return self.returncode

    def cpu_now(self) -> float:
        """CPU seconds (user + system) used so far, from /proc (NaN once reaped)."""
        try:
            fields = Path(f'/proc/{self.popen.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            return float('nan')
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        try:
            return self.log_path.read_text(errors='replace')
        except OSError:
            return ''

    def tail(self, n: int = 20) -> str:
        return '\n'.join(self.text().splitlines()[-n:])


class BenchError(RuntimeError):
    """A benchmark child failed; the message carries its log tail."""


class Runner:
    """Starts the children of one benchmark run and remembers them (peak memory table)."""

    def __init__(self, workdir: Path, env: dict[str, str]) -> None:
        self.workdir, self.env = workdir, env
        self.children: list[Child] = []
        self._n = 0

    def start(self, name: str, args: list[str]) -> Child:
        self._n += 1
        log = self.workdir / 'logs' / f'{self._n:03d}_{name}.log'
        log.parent.mkdir(parents=True, exist_ok=True)
        fh = log.open('w')
        cmd = [sys.executable, '-m', 'tsmc_ros.cli', *args]
        fh.write('$ ' + ' '.join(cmd) + '\n')
        fh.flush()
        p = subprocess.Popen(cmd, env=self.env, stdout=fh, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL)
        c = Child(name, p, log, fh, time.monotonic())
        self.children.append(c)
        return c

    def role(self, name: str, role: str, result: Path, *extra: str) -> Child:
        extra_l = list(extra)
        if extra_l[:1] != ['--']:
            extra_l.insert(0, '--')
        return self.start(name, ['bench', '--role', role, '--result', str(result), *extra_l])

    def stop_all(self) -> None:
        for c in reversed(self.children):
            if c.returncode is None:
                c.stop(signal.SIGINT, 10.0)


def _check(c: Child, what: str) -> None:
    if c.returncode not in (0, -signal.SIGINT):
        raise BenchError(f'{c.name} ({what}) exited with {c.returncode}; log {c.log_path}:\n'
                         f'{c.tail()}')


def _wait_line(c: Child, text: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in c.text():
            return
        if not c.alive():
            raise BenchError(f'{c.name} exited ({c.returncode}) before "{text}"; log:\n{c.tail()}')
        time.sleep(0.05)
    raise BenchError(f'{c.name}: no "{text}" after {timeout:.0f} s; log:\n{c.tail()}')


def _load(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise BenchError(f'no result in {path}: {exc}') from exc


# ============================================================================================
# roles (run inside the child processes)


def _ros_qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from tsmc_ros import topics
    return QoSProfile(depth=topics.DEPTH_1KHZ, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def _joint_state() -> Any:
    from sensor_msgs.msg import JointState

    from tsmc_ros import topics
    m = JointState()
    m.name = list(topics.JOINT_NAMES)
    m.position = [0.1, -0.2, 0.3]
    m.effort = [1.0, 2.0, 3.0]
    return m


def role_pong(result: Path, argv: list[str]) -> int:
    """Answer every ping (JointState) with a pong (JointState) carrying its stamp.

    argv[0] = transport: ``msg`` (rclpy message objects) or ``cdr`` (bytes: a ``raw=True``
    subscription decoded and a reply encoded with :mod:`tsmc_ros.io.cdr`, as the nodes do).
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from tsmc_ros.io import cdr

    from tsmc_ros import topics

    rclpy.init(args=['tsmc bench pong'], signal_handler_options=SignalHandlerOptions.NO)
    stop = [False]
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.__setitem__(0, True))
    node = rclpy.create_node('tsmc_bench_pong')
    qos = _ros_qos()
    pub = node.create_publisher(JointState, PONG, qos)
    reply = _joint_state()
    answered = [0]

    def on_ping(msg: JointState) -> None:
        reply.header.stamp = msg.header.stamp
        reply.effort = list(msg.position)
        pub.publish(reply)
        answered[0] += 1

    dec, enc = cdr.JointStateDecoder(), cdr.JointStateEncoder(topics.JOINT_NAMES, (0, 0, 3))

    def on_ping_cdr(raw: bytes) -> None:
        m = dec.decode(raw)
        pub.publish(enc.encode(m.stamp_ns, (), (), m.position))
        answered[0] += 1

    if argv and argv[0] == 'cdr':
        node.create_subscription(JointState, PING, on_ping_cdr, qos, raw=True)
    else:
        node.create_subscription(JointState, PING, on_ping, qos)
    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    print('tsmc_bench pong: ready', flush=True)
    while not stop[0]:
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    result.write_text(json.dumps({'answered': answered[0]}))
    return 0


def role_ping(result: Path, argv: list[str]) -> int:
    """``count`` round trips JointState -> JointState, each waited for as the driver waits.

    argv: count, transport (``msg`` or ``cdr``, as :func:`role_pong`).
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from tsmc_ros.io import cdr

    from tsmc_ros import topics

    count = int(argv[0])
    use_cdr = len(argv) > 1 and argv[1] == 'cdr'
    rclpy.init(args=['tsmc bench ping'], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('tsmc_bench_ping')
    qos = _ros_qos()
    pub = node.create_publisher(JointState, PING, qos)
    got = [-1]

    def on_pong(msg: JointState) -> None:
        got[0] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    dec, enc = cdr.JointStateDecoder(), cdr.JointStateEncoder(topics.JOINT_NAMES, (3, 0, 3))

    def on_pong_cdr(raw: bytes) -> None:
        got[0] = dec.decode(raw).stamp_ns

    if use_cdr:
        node.create_subscription(JointState, PONG, on_pong_cdr, qos, raw=True)
    else:
        node.create_subscription(JointState, PONG, on_pong, qos)
    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    end = time.monotonic() + 30.0
    while (node.count_subscribers(PING) < 1 or node.count_publishers(PONG) < 1) and \
            time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    msg = _joint_state()
    warmup = max(count // 20, 50)
    rtt = np.zeros(count, dtype=np.int64)
    timeouts = 0
    t_first = 0
    for i in range(-warmup, count):
        stamp = (i + warmup) * PERIOD_NS
        t0 = time.perf_counter_ns()
        if i == 0:
            t_first = t0
        if use_cdr:
            pub.publish(enc.encode(stamp, msg.position, (), msg.effort))
        else:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            pub.publish(msg)
        deadline = t0 + 1_000_000_000
        while got[0] != stamp:
            rem = (deadline - time.perf_counter_ns()) * 1e-9
            if rem <= 0:
                timeouts += 1
                break
            ex.spin_once(timeout_sec=rem)
        if i >= 0:
            rtt[i] = time.perf_counter_ns() - t0
    wall = (time.perf_counter_ns() - t_first) * 1e-9
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    result.write_text(json.dumps({
        'count': count, 'wall': wall, 'rate': count / wall, 'timeouts': timeouts,
        'rtt_p50_us': float(np.median(rtt)) * 1e-3,
        'rtt_p99_us': float(np.percentile(rtt, 99)) * 1e-3}))
    return 0


def role_driver(result: Path, argv: list[str], composed: bool = False) -> int:
    """The real sim_driver (or composed) main with per-sample publish times recorded."""
    from array import array

    from tsmc_ros.nodes import sim_driver as driver_node

    ks, ts, tc = array('q'), array('q'), array('q')
    final: dict[str, Any] = {}
    orig_pub = driver_node.SimDriver._publish_sample
    orig_choose = driver_node.SimDriver._choose_command
    orig_run = driver_node.SimDriver.run
    clock = time.perf_counter_ns

    def publish_sample(self: Any) -> None:
        ks.append(self.plant.k)
        ts.append(clock())
        orig_pub(self)

    def choose_command(self: Any) -> None:
        # right after the wait for sample k's command returned (lockstep: the command is in)
        tc.append(clock())
        orig_choose(self)

    def run(self: Any, ex: Any) -> int:
        rc = orig_run(self, ex)
        final.update(self.counts)
        final['clamps'] = self.plant.saturation_count
        return rc

    driver_node.SimDriver._publish_sample = publish_sample  # type: ignore[method-assign]
    driver_node.SimDriver._choose_command = choose_command  # type: ignore[method-assign]
    driver_node.SimDriver.run = run                         # type: ignore[method-assign]
    if composed:
        from tsmc_ros.nodes import composed as comp
        rc = comp.main(argv)
    else:
        rc = driver_node.main(argv)
    result.write_text(json.dumps({'rc': rc, 'counts': final, 'k': ks.tolist(),
                                  't': ts.tolist(), 'tc': tc.tolist()}))
    return rc


def role_bare(result: Path, argv: list[str]) -> int:
    """Bare absolute-deadline loop: the driver's realtime wait (EventsExecutor.spin_once up to
    the deadline t0 + k T, aiming SPIN_OVERHEAD_S early) with no work; a wake later than
    t0 + (k + DEADLINE) T is a miss and the sample is skipped, as in the driver. argv: duration
    (s), SCHED_FIFO priority (0: normal scheduling; as the nodes' ``sched_priority``)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from tsmc_ros.nodes.node_cli import set_realtime_priority

    duration = float(argv[0])
    priority = int(argv[1]) if len(argv) > 1 else 0
    rclpy.init(args=['tsmc bench bare'], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('tsmc_bench_bare')
    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    scheduling = set_realtime_priority(priority)
    print(f'tsmc_bench bare: {scheduling}', flush=True)
    P, dl = PERIOD_NS, int(DEADLINE * PERIOD_NS)
    last_k = int(round(duration * 1e9 / P))
    ks = np.zeros(last_k + 1, dtype=np.int64)
    ts = np.zeros(last_k + 1, dtype=np.int64)
    n = misses = 0
    now_ns = time.perf_counter_ns
    t0 = now_ns() + 10 * P
    for k in range(last_k + 1):
        target = t0 + k * P
        while True:
            rem = (target - now_ns()) * 1e-9
            if rem <= 0.0:
                break
            ex.spin_once(timeout_sec=max(rem - SPIN_OVERHEAD_S, 1e-6))
        t = now_ns()
        if t - target > dl:
            misses += 1
            continue
        ks[n], ts[n] = k, t
        n += 1
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    result.write_text(json.dumps({'samples': last_k + 1, 'misses': misses,
                                  'scheduling': scheduling,
                                  'k': ks[:n].tolist(), 't': ts[:n].tolist()}))
    return 0


def role_inprocess(result: Path, argv: list[str]) -> int:
    """``tsmc_ros.tools.inprocess.run`` for ``duration`` sim s (wall time inside the loop)."""
    from tsmc_ros.tools import inprocess

    controller, duration = argv[0], float(argv[1])
    data = inprocess.run(controller, duration)
    steps = len(data.stamp_ns)
    result.write_text(json.dumps({'steps': steps, 'wall': data.wall_time,
                                  'rate': steps / data.wall_time}))
    return 0


def role_compute(result: Path, argv: list[str]) -> int:
    """Per-sample cost of each ControlLoop.step and of ArmPlant.step in a closed loop."""
    from tsmc_ros.sim.plant import ArmPlant, PlantParams
    from tsmc_ros.core.controllers import Reference, make_control_loop
    from tsmc_ros.core.trajectory import ReferenceManager

    samples = int(argv[0])
    out: dict[str, Any] = {}
    clock = time.perf_counter_ns
    pp = PlantParams.default()
    plant_ns: list[int] = []
    for ctype in CONTROLLERS:
        loop = make_control_loop(ctype, {}, joint_count=pp.n, period=pp.period)
        manager = ReferenceManager(pp.n, 'paper')
        law = np.zeros(samples, dtype=np.int64)
        ref_ns = np.zeros(samples, dtype=np.int64)
        with ArmPlant(pp, seed=0) as plant:
            plant.reset()
            for k in range(samples + 100):     # 100 warm-up samples, not timed
                s_ns = k * pp.period_ns
                y = plant.measure()
                a = clock()
                sp = manager.sample(s_ns, y)
                ref = Reference(sp.q_d, sp.q_d_dot, sp.q_d_ddot)
                b = clock()
                u = loop.step(s_ns, y, ref).u
                c = clock()
                plant.step(u)
                d = clock()
                if k >= 100:
                    law[k - 100], ref_ns[k - 100] = c - b, b - a
                    plant_ns.append(d - c)
        out[ctype] = {'median_us': float(np.median(law)) * 1e-3,
                      'p99_us': float(np.percentile(law, 99)) * 1e-3,
                      'ref_median_us': float(np.median(ref_ns)) * 1e-3}
    pl = np.asarray(plant_ns)
    out['plant'] = {'median_us': float(np.median(pl)) * 1e-3,
                    'p99_us': float(np.percentile(pl, 99)) * 1e-3}
    result.write_text(json.dumps(out))
    return 0


def role_metrics(result: Path, argv: list[str]) -> int:
    """Table I indices of one bag (``compute_and_write``, tables only), timed."""
    from tsmc_ros.io.bag import read_info
    from tsmc_ros.tools.metrics_cli import compute_and_write

    bag, out = Path(argv[0]), Path(argv[1])
    info = read_info(bag)
    decoded_topics = ('/tsmc_controller/tracking', '/tsmc_controller/reference',
                      '/joint_states', '/armature_current_cmd', '/sim_driver/ground_truth')
    decoded = sum(info.counts.get(t, 0) for t in decoded_topics)
    t0 = time.perf_counter()
    compute_and_write([bag], out, figures=False)
    wall = time.perf_counter() - t0
    result.write_text(json.dumps({'wall': wall, 'decoded': decoded,
                                  'total': sum(info.counts.values()),
                                  'rate': decoded / wall,
                                  'sim_s': realtime_bag_seconds(info.counts)}))
    return 0


def realtime_bag_seconds(counts: dict[str, int]) -> float:
    return counts.get('/joint_states', 0) * PERIOD_NS * 1e-9


ROLES: dict[str, Callable[[Path, list[str]], int]] = {
    'pong': role_pong, 'ping': role_ping, 'driver': role_driver,
    'composed': lambda r, a: role_driver(r, a, composed=True),
    'bare': role_bare, 'inprocess': role_inprocess, 'compute': role_compute,
    'metrics': role_metrics,
}


# ============================================================================================
# statistics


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
        return 'met' if self.check(self.median) else '**not met**'


# ============================================================================================
# the benchmark


class Bench:
    def __init__(self, cfg: BenchConfig, workdir: Path, env: dict[str, str],
                 log: Callable[[str], None]) -> None:
        self.cfg, self.workdir, self.env, self.log = cfg, workdir, env, log
        self.runner = Runner(workdir, env)
        self.reps: list[dict[str, Any]] = []
        self.mem: dict[str, list[float]] = {}
        self.cpu_shares: dict[str, list[float]] = {}
        self.notes: list[str] = []

    def _mem(self, c: Child, label: str) -> None:
        self.mem.setdefault(label, []).append(c.maxrss_mb)

    def _one_child(self, role: str, stem: str, r: int, label: str, timeout: float,
                   *args: str, mem_label: str | None = None) -> dict[str, Any]:
        """Run one child ``role`` to completion; its JSON result (peak RSS recorded)."""
        res = self.workdir / f'{stem}{r}.json'
        c = self.runner.role(role, role, res, '--', *args)
        c.wait(timeout)
        _check(c, label)
        self._mem(c, mem_label or label)
        return _load(res)

    # -- items 1-3 --------------------------------------------------------------------------
    def pingpong(self, r: int, transport: str) -> dict[str, Any]:
        res_pong = self.workdir / f'pong_{transport}{r}.json'
        res_ping = self.workdir / f'ping_{transport}{r}.json'
        pong = self.runner.role('pong', 'pong', res_pong, transport)
        try:
            _wait_line(pong, 'pong: ready', 60.0)
            ping = self.runner.role('ping', 'ping', res_ping, str(self.cfg.pingpong_count),
                                    transport)
            ping.wait(120.0)
            _check(ping, 'ping-pong')
        finally:
            pong.stop()
        self._mem(ping, f'ping-pong ({transport}): ping')
        self._mem(pong, f'ping-pong ({transport}): pong')
        return _load(res_ping)

    def _driver_params(self, mode: str, duration: float, subscribers: int) -> list[str]:
        return ['--ros-args', '-p', f'mode:={mode}', '-p', f'duration:={duration!r}',
                '-p', f'wait_for_subscribers:={subscribers}']

    def _ctrl_args(self, controller: str = 'tsmc') -> list[str]:
        from tsmc_ros.io.config import config_path
        return ['--ros-args', '--params-file', str(config_path(controller)),
                '-p', f'controller_type:={controller}']

    def lockstep_separate(self, r: int) -> dict[str, Any]:
        res = self.workdir / f'lockstep{r}.json'
        ctrl = self.runner.start('controller', ['controller', *self._ctrl_args()])
        try:
            drv = self.runner.role('sim_driver', 'driver', res, '--', *self._driver_params(
                'lockstep', self.cfg.lockstep_duration, 1))
            drv.wait(600.0)
            _check(drv, 'lockstep sim_driver')
        finally:
            ctrl.stop()
        _check(ctrl, 'lockstep controller')
        self._mem(drv, 'lockstep: sim_driver')
        self._mem(ctrl, 'lockstep: controller')
        return self._driver_result(res)

    def composed(self, r: int) -> dict[str, Any]:
        res = self.workdir / f'composed{r}.json'
        drv = self.runner.role('composed', 'composed', res, '--', '--controller-args',
                               *self._ctrl_args(), '--driver-args',
                               *self._driver_params('lockstep', self.cfg.lockstep_duration, 1))
        drv.wait(600.0)
        _check(drv, 'composed')
        self._mem(drv, 'composed: driver + controller')
        return self._driver_result(res)

    def _driver_result(self, res: Path) -> dict[str, Any]:
        d = _load(res)
        if d['rc'] != 0:
            raise BenchError(f'driver exited with {d["rc"]}')
        d['rate'] = loop_rate(d['k'], d['t'])
        d['split'] = lockstep_split_us(d['t'], d.get('tc', []))
        return d

    def inprocess(self, r: int) -> dict[str, Any]:
        return self._one_child('inprocess', 'inprocess', r, 'in-process backend', 600.0,
                               'tsmc', repr(self.cfg.lockstep_duration))

    # -- items 4, 5 -------------------------------------------------------------------------
    def bare(self, r: int, priority: int = 0) -> dict[str, Any]:
        d = self._one_child('bare', f'bare_p{priority}_', r, 'bare deadline loop',
                            self.cfg.bare_duration + 120.0, repr(self.cfg.bare_duration),
                            str(priority), mem_label='bare deadline loop' if priority == 0
                            else f'bare deadline loop, SCHED_FIFO {priority}')
        d['jitter'] = jitter_us(d['k'], d['t'])
        d['miss_rate'] = d['misses'] / d['samples']
        d['fifo_applied'] = float('SCHED_FIFO priority' in d.get('scheduling', ''))
        return d

    def realtime(self, r: int, priority: int = 0) -> dict[str, Any]:
        """Driver (realtime), controller and recorder; ``priority`` > 0: driver and controller
        with ``sched_priority:=priority`` (the recorder keeps normal scheduling)."""
        from tsmc_ros.nodes.recorder import READY_TEXT

        bag = self.workdir / f'realtime_bag_p{priority}_{r}'
        res = self.workdir / f'realtime_p{priority}_{r}.json'
        label = 'realtime' if priority == 0 else f'realtime SCHED_FIFO {priority}'
        prio = ['-p', f'sched_priority:={priority}']
        rec = self.runner.start('recorder', ['recorder', '--ros-args', '-p', f'output:={bag}',
                                             '-p', 'overwrite:=true', '-p', 'run_name:=bench',
                                             '-p', 'controller_type:=tsmc'])
        ctrl = drv = None
        samples: list[tuple[float, float, float, float]] = []   # wall, cpu rec, ctrl, drv
        try:
            _wait_line(rec, READY_TEXT.split('{')[0].strip(), 60.0)
            ctrl = self.runner.start('controller', ['controller', *self._ctrl_args(), *prio])
            # The driver only waits for its own peers; give the recorder time to match the
            # controller's publishers too, so the first commands are recorded.
            _wait_line(ctrl, 'active: answering', 60.0)
            time.sleep(1.0)
            drv = self.runner.role('sim_driver', 'driver', res, '--', *self._driver_params(
                'realtime', self.cfg.realtime_duration, 2), *prio)
            end = time.monotonic() + self.cfg.realtime_duration + 120.0
            while drv.alive():
                if time.monotonic() > end:
                    raise BenchError(f'realtime run overran; driver log:\n{drv.tail()}')
                if 'realtime at' in drv.text() or samples:
                    samples.append((time.monotonic(), rec.cpu_now(), ctrl.cpu_now(),
                                    drv.cpu_now()))
                time.sleep(0.25)
            _check(drv, 'realtime sim_driver')
            time.sleep(0.3)
        finally:
            if ctrl is not None:
                ctrl.stop()
            rec.stop()
        _check(rec, 'recorder')
        self._mem(drv, f'{label}: sim_driver')
        self._mem(ctrl, f'{label}: controller')
        self._mem(rec, f'{label}: recorder')
        d = self._driver_result(res)
        d['fifo_applied'] = float('SCHED_FIFO priority' in drv.text()
                                  and 'SCHED_FIFO priority' in ctrl.text())
        d['jitter'] = jitter_us(d['k'], d['t'])
        steps = max(d['counts'].get('steps', 0), 1)
        d['miss_rate'] = d['counts'].get('deadline_misses', 0) / steps
        d['bag'] = str(bag)
        closed = [ln for ln in rec.text().splitlines() if 'tsmc_recorder: closed' in ln]
        if not closed:
            raise BenchError(f'recorder did not report closing the bag; log:\n{rec.tail()}')
        words = closed[-1].split()
        d['rec_messages'] = int(words[words.index('messages,') - 1])
        d['rec_reported'] = int(words[words.index('stamp') - 1])     # '<g> stamp gaps'
        # The recorder reports gaps in /joint_states stamps apart from drops: in realtime mode
        # they are the samples the driver skipped after an overrun (never published). Drops
        # proper: middleware message-lost events + driver samples published but not in the bag.
        from tsmc_ros import topics
        from tsmc_ros.io.bag import read_info
        info = read_info(bag)
        rec_drops = json.loads(info.custom.get('drops', '{}') or '{}')
        published = len(d['k'])
        d['rec_lost_events'] = int(rec_drops.get('message_lost_events', 0))
        d['rec_drops'] = d['rec_lost_events'] + sum(
            max(0, published - info.counts.get(t, 0))
            for t in (topics.JOINT_STATES, topics.CLOCK, topics.GROUND_TRUTH))
        d['rec_missing_cmd'] = published - info.counts.get(topics.CURRENT_CMD, 0)
        # CPU share over the middle of the run (startup and teardown excluded): skip the
        # first 20 % of the samples (imports, discovery, the startup wait).
        if len(samples) >= 4:
            a = samples[max(1, len(samples) // 5)]
            b = samples[-1]
            dt = b[0] - a[0]
            d['cpu_share'] = {name: (b[i] - a[i]) / dt for i, name in
                              ((1, 'recorder'), (2, 'controller'), (3, 'sim_driver'))}
        else:
            d['cpu_share'] = {'recorder': math.nan, 'controller': math.nan,
                              'sim_driver': math.nan}
        return d

    def metrics(self, r: int, bag: str) -> dict[str, Any]:
        return self._one_child('metrics', 'metrics', r, 'metrics', 600.0, bag,
                               str(self.workdir / f'metrics_out{r}'))

    def compute(self, r: int) -> dict[str, Any]:
        return self._one_child('compute', 'compute', r, 'compute', 600.0,
                               str(self.cfg.compute_samples), mem_label='compute microbenchmark')

    # -- all --------------------------------------------------------------------------------
    def run(self) -> None:
        for r in range(self.cfg.repeat):
            rep: dict[str, Any] = {}
            t0 = time.monotonic()
            self.log(f'repetition {r + 1}/{self.cfg.repeat}: ping-pong ceilings')
            rep['pingpong'] = self.pingpong(r, 'cdr')
            rep['pingpong_msg'] = self.pingpong(r, 'msg')
            self.log('  lockstep, separate processes')
            rep['lockstep'] = self.lockstep_separate(r)
            self.log('  lockstep, composed')
            rep['composed'] = self.composed(r)
            self.log('  in-process backend')
            rep['inprocess'] = self.inprocess(r)
            self.log('  ping-pong ceilings (again, after the loops)')
            rep['pingpong2'] = self.pingpong(r + 1000, 'cdr')
            rep['pingpong_msg2'] = self.pingpong(r + 1000, 'msg')
            self.log('  compute per sample')
            rep['compute'] = self.compute(r)
            self.log(f'  bare absolute-deadline loop, {self.cfg.bare_duration:g} s')
            rep['bare'] = self.bare(r)
            self.log(f'  realtime 1 kHz with the recorder, {self.cfg.realtime_duration:g} s')
            rep['realtime'] = self.realtime(r)
            p = self.cfg.fifo_priority
            self.log(f'  the same two with SCHED_FIFO priority {p}')
            rep['bare_fifo'] = self.bare(r, p)
            rep['realtime_fifo'] = self.realtime(r, p)
            self.log('  metrics on the realtime bag')
            rep['metrics'] = self.metrics(r, rep['realtime']['bag'])
            self.log(f'  repetition {r + 1} took {time.monotonic() - t0:.0f} s')
            self.reps.append(rep)

    def rows(self) -> list[Row]:
        R = self.reps

        def col(f: Callable[[dict[str, Any]], float]) -> list[float]:
            out = []
            for rep in R:
                try:
                    out.append(float(f(rep)))
                except (KeyError, TypeError, ValueError, ZeroDivisionError):
                    out.append(math.nan)
            return out

        def ceiling(rep: dict[str, Any], key: str = 'pingpong') -> float:
            # ping-pong measured before and after the loops; the better of the two
            return max(rep[key]['rate'], rep[key + '2']['rate'])

        def jitter_rows(key: str, rate_label: str, label: str) -> list[Row]:
            # achieved rate and period jitter p50 / p99 / max of the run stored under ``key``
            def j(q: str) -> list[float]:
                return col(lambda r: r[key]['jitter'][q])
            return [Row('4', f'{rate_label}: achieved rate', 'Hz', j('rate'), fmt='.1f'),
                    Row('4', f'{label}: period jitter p50', 'us', j('p50'), fmt='.1f'),
                    Row('4', f'{label}: period jitter p99', 'us', j('p99'), fmt='.0f'),
                    Row('4', f'{label}: period jitter max', 'us', j('max'), fmt='.0f')]

        rows = [
            Row('1', 'lockstep, separate processes', 'steps/s', col(lambda r: r['lockstep']['rate']),
                fmt='.0f'),
            Row('1', 'lockstep, separate processes: real-time factor', 'x',
                col(lambda r: r['lockstep']['rate'] * PERIOD_NS * 1e-9), fmt='.2f'),
            Row('1', 'ceiling: rclpy ping-pong JointState as CDR bytes (as the nodes), '
                '2 processes', 'round trips/s', col(ceiling), fmt='.0f'),
            Row('1', 'ping-pong (CDR bytes) round trip p50', 'us',
                col(lambda r: r['pingpong']['rtt_p50_us']), fmt='.0f'),
            Row('1', 'lockstep / ping-pong ceiling', 'ratio',
                col(lambda r: r['lockstep']['rate'] / ceiling(r)), '>= 0.7',
                lambda v: v >= 0.7, '.2f'),
            Row('1', 'lockstep step, first part: sample out -> its command in (median)', 'us',
                col(lambda r: r['lockstep']['split']['out_to_cmd']), fmt='.0f'),
            Row('1', 'lockstep step, second part: command in -> next sample out (median)', 'us',
                col(lambda r: r['lockstep']['split']['cmd_to_next']), fmt='.0f'),
            Row('1', 'for reference: rclpy ping-pong with message objects', 'round trips/s',
                col(lambda r: ceiling(r, 'pingpong_msg')), fmt='.0f'),
            Row('1', 'ping-pong (message objects) round trip p50', 'us',
                col(lambda r: r['pingpong_msg']['rtt_p50_us']), fmt='.0f'),
            Row('1', 'lockstep / message-object ping-pong', 'ratio',
                col(lambda r: r['lockstep']['rate'] / ceiling(r, 'pingpong_msg')), fmt='.2f'),
            Row('2', 'lockstep, composed (one process)', 'steps/s',
                col(lambda r: r['composed']['rate']), fmt='.0f'),
            Row('2', 'lockstep, composed: real-time factor', 'x',
                col(lambda r: r['composed']['rate'] * PERIOD_NS * 1e-9), '>= 5',
                lambda v: v >= 5.0, '.2f'),
            Row('3', 'in-process backend', 'steps/s', col(lambda r: r['inprocess']['rate']),
                fmt='.0f'),
            Row('3', 'in-process backend: real-time factor', 'x',
                col(lambda r: r['inprocess']['rate'] * PERIOD_NS * 1e-9), '>= 15',
                lambda v: v >= 15.0, '.2f'),
            *jitter_rows('realtime', 'realtime 1 kHz + recorder', 'realtime'),
            Row('4', 'realtime: deadline-miss rate', '%',
                col(lambda r: 100 * r['realtime']['miss_rate']), '<= bare + 1 pp',
                None, '.3f'),
            *jitter_rows('bare', 'ceiling: bare deadline loop', 'bare loop'),
            Row('4', 'bare loop: miss rate', '%', col(lambda r: 100 * r['bare']['miss_rate']),
                fmt='.3f'),
            Row('4', 'realtime miss rate - bare miss rate', 'pp',
                col(lambda r: 100 * (r['realtime']['miss_rate'] - r['bare']['miss_rate'])),
                '<= 1', lambda v: v <= 1.0, '.3f'),
            Row('4', f'with sched_priority {self.cfg.fifo_priority} (SCHED_FIFO) for driver and '
                'controller: realtime deadline-miss rate', '%',
                col(lambda r: 100 * r['realtime_fifo']['miss_rate']), fmt='.3f'),
            Row('4', 'SCHED_FIFO applied to driver, controller and bare loop (1 = yes)', '',
                col(lambda r: min(r['realtime_fifo']['fifo_applied'],
                                  r['bare_fifo']['fifo_applied'])), fmt='.0f'),
            Row('4', 'SCHED_FIFO: realtime period jitter p99', 'us',
                col(lambda r: r['realtime_fifo']['jitter']['p99']), fmt='.0f'),
            Row('4', 'SCHED_FIFO: bare loop miss rate (same priority)', '%',
                col(lambda r: 100 * r['bare_fifo']['miss_rate']), fmt='.3f'),
            Row('4', 'SCHED_FIFO: realtime miss rate - bare miss rate', 'pp',
                col(lambda r: 100 * (r['realtime_fifo']['miss_rate']
                                     - r['bare_fifo']['miss_rate'])),
                '<= 1', lambda v: v <= 1.0, '.3f'),
            Row('4', 'SCHED_FIFO: recorder drops (recorder at normal priority)', 'messages',
                col(lambda r: r['realtime_fifo']['rec_drops']), '0', lambda v: v == 0, '.0f'),
            Row('5', 'recorder: drops (all package topics, 1 kHz)', 'messages',
                col(lambda r: r['realtime']['rec_drops']), '0', lambda v: v == 0, '.0f'),
            Row('5', 'recorder: stamp gaps it reports (= samples the driver skipped)', 'samples',
                col(lambda r: r['realtime']['rec_reported']), fmt='.0f'),
            Row('5', 'driver: samples skipped after an overrun (same run)', 'samples',
                col(lambda r: r['realtime']['counts']['skipped_samples']), fmt='.0f'),
            Row('5', 'samples published without a recorded command (late or missed)', 'samples',
                col(lambda r: r['realtime']['rec_missing_cmd']), fmt='.0f'),
            Row('5', 'recorder: messages written', 'messages',
                col(lambda r: r['realtime']['rec_messages']), fmt='.0f'),
            Row('5', 'recorder: CPU share of one core', '%',
                col(lambda r: 100 * r['realtime']['cpu_share']['recorder']), fmt='.1f'),
            Row('5', 'controller node: CPU share of one core (same run)', '%',
                col(lambda r: 100 * r['realtime']['cpu_share']['controller']), fmt='.1f'),
            Row('5', 'sim_driver node: CPU share of one core (same run)', '%',
                col(lambda r: 100 * r['realtime']['cpu_share']['sim_driver']), fmt='.1f'),
        ]
        for c in CONTROLLERS:
            rows.append(Row('6', f'{c} loop.step (filter + law + update) median', 'us',
                            col(lambda r, c=c: r['compute'][c]['median_us']),
                            '<= 30' if c == 'tsmc' else '',
                            (lambda v: v <= 30.0) if c == 'tsmc' else None, '.1f'))
            rows.append(Row('6', f'{c} loop.step p99', 'us',
                            col(lambda r, c=c: r['compute'][c]['p99_us']), fmt='.1f'))
        rows += [
            Row('6', 'reference (paper sinusoids) per sample, median', 'us',
                col(lambda r: r['compute']['tsmc']['ref_median_us']), fmt='.1f'),
            Row('6', 'plant step (PyBullet + actuator solve) median', 'us',
                col(lambda r: r['compute']['plant']['median_us']), fmt='.1f'),
            Row('6', 'plant step p99', 'us', col(lambda r: r['compute']['plant']['p99_us']),
                fmt='.1f'),
            Row('7', 'metrics: JointState messages decoded per second', 'messages/s',
                col(lambda r: r['metrics']['rate']), '>= 100k', lambda v: v >= 1e5, '.3g'),
            Row('7', 'metrics: wall time for the bag', 's', col(lambda r: r['metrics']['wall']),
                fmt='.2f'),
            Row('7', 'metrics: bag length (published samples x 1 ms)', 's',
                col(lambda r: r['metrics']['sim_s']), fmt='.1f'),
        ]
        for label, vals in self.mem.items():
            rows.append(Row('8', f'peak RSS: {label}', 'MB', vals, fmt='.0f'))
        return rows


# ============================================================================================
# machine and report


def machine() -> dict[str, Any]:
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
            'python': platform.python_version(), 'load': os.getloadavg()}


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


def render(bench: Bench, cfg: BenchConfig, m0: dict[str, Any], m1: dict[str, Any],
           steal: float, busy: float, started: datetime, wall: float) -> str:
    rows = bench.rows()
    r = cfg.repeat
    lines = [
        '# tsmc_ros benchmarks', '',
        f'Generated by `tsmc bench{" --quick" if cfg.quick else ""} --repeat {r}` '
        f'(tsmc_ros {__version__}) on {started:%Y-%m-%d %H:%M} UTC, {wall:.0f} s wall.', '',
        f'- machine: `{m0["host"]}`, {m0["cores"]} cores ({m0["cpu"] or "unknown CPU"}), '
        f'{m0["os"]}, Python {m0["python"]}',
        f'- load average before: {m0["load"][0]:.2f} / {m0["load"][1]:.2f} / '
        f'{m0["load"][2]:.2f} (1/5/15 min), after: {m1["load"][0]:.2f} / {m1["load"][1]:.2f}'
        f' / {m1["load"][2]:.2f}',
        f'- during the run: CPU busy {100 * busy:.0f} % of all cores, steal '
        f'{100 * steal:.1f} % (from /proc/stat)',
        f'- {r} repetition(s); each value is the median over them, with min and max. '
        f'Lockstep runs {cfg.lockstep_duration:g} s of sim time; realtime runs '
        f'{cfg.realtime_duration:g} s at 1 kHz; the bare loop {cfg.bare_duration:g} s; ping-pong '
        f'{cfg.pingpong_count} round trips (run before and after the loops, the faster one is '
        f'the ceiling); compute {cfg.compute_samples} samples per controller.',
        '- ROS: rclpy (Jazzy), Fast DDS, loopback only, EventsExecutor, reliable QoS depth 1000.',
        '', '| item | measurement | unit | median | min | max | target | verdict |',
        '|---|---|---|---|---|---|---|---|']
    for row in rows:
        v = [x for x in row.values if not math.isnan(x)]
        lo = min(v) if v else math.nan
        hi = max(v) if v else math.nan
        lines.append(f'| {row.item} | {row.name} | {row.unit} | {row.cell(row.median)} | '
                     f'{row.cell(lo)} | {row.cell(hi)} | {row.target} | {row.verdict()} |')
    lines += ['', '## Definitions', '',
              '- steps/s: (k_last - k_first) / (t_last - t_first) over the driver\'s published '
              'samples (start-up and discovery excluded); real-time factor = steps/s / 1000.',
              '- ping-pong: one sensor_msgs/JointState out, one back, between two processes, '
              'each round trip waited for with `EventsExecutor.spin_once` as the driver waits '
              'for its command. The ceiling sends them as the nodes do, CDR bytes encoded and '
              'decoded with `tsmc_ros.io.cdr` (`raw=True` subscriptions); the reference row uses '
              'rclpy message objects. The driver-controller loop does the same round trip plus '
              '/clock and ground truth out, four state topics back, the plant step and the law. '
              'Its two parts are timed by the driver: from the start of publishing sample k to '
              'the return of its wait for the command, and from there to the next sample.',
              '- period jitter: |t_{k+1} - t_k - 1 ms| between consecutive published samples; '
              'deadline-miss rate: samples whose command did not arrive within 0.8 ms '
              '(driver counter `deadline_misses`, skipped samples included) / steps. Bare loop: '
              'the same absolute-deadline wait with no work; a miss is a wake-up later than '
              '0.8 ms after its deadline (the driver\'s overrun rule).',
              '- recorder CPU share: CPU seconds of the recorder process per wall second, over '
              'the last 80 % of the realtime run (from /proc/<pid>/stat); drops: middleware '
              'message-lost events + samples of /joint_states, /clock and ground truth that the '
              'driver published but the bag lacks. The recorder\'s own drop count also counts '
              'samples the driver skipped (stamp gaps); that count is listed separately.',
              '- compute: `ControlLoop.step` (velocity filter, law, weight update) and '
              '`ArmPlant.step` timed with perf_counter_ns inside a closed in-process loop.',
              '- metrics: `compute_and_write` (tables, no figures) on the realtime bag; '
              'messages/s counts the JointState messages it decodes (5 of the 10 topics).',
              '- peak RSS: ru_maxrss of each child process (wait4).', '']
    lines += limits(rows, busy)
    return '\n'.join(lines) + '\n'


FIXES = [
    '## What profiling found and fixed', '',
    'Profiles: py-spy 0.4 (`record --native`, from PyPI in a separate venv, not a dependency), '
    '`perf record -g` over both node processes, cProfile for the in-process loop. Medians of '
    '`tsmc bench --repeat 3` on this VM, before (2026-12-13 19:09 UTC) -> after (range of the '
    'medians of four runs, 20:16 to 21:23 UTC; the spread is this shared machine\'s):',
    '',
    '- rclpy message objects on the 1 kHz topics: creating a JointState in Python and converting '
    'it to C and back (`convert_from_py` / `convert_to_py`) cost more than Fast DDS itself. The '
    'nodes now publish bytes and take `raw=True` subscriptions through `tsmc_ros/io/cdr.py` (one '
    'precompiled `struct.Struct` per layout, byte-identical to rclpy\'s serialization): '
    'lockstep across processes 1327 -> 2108-2220 steps/s, composed 3.0x -> 5.9-6.9x.',
    '- `ArmPlant.step`: numpy on 3-element arrays, `np.array` of PyBullet tuples and back: '
    'per-joint float arithmetic and a cofactor solve, 41 -> 18.4-18.8 us.',
    '- `ControlLoop.step` (tsmc): ~45 numpy calls per sample: per-joint floats for the manifold, '
    'sig, robust term and filter; phi as one matrix-vector product; the weight update as one '
    'BLAS rank-1 update; 30 -> 14.1-14.6 us (results equal to 1e-15).',
    '- the paper reference per sample: scalar `math.sin`/`cos`, 5.6 -> 3.2-3.4 us.',
    '- the in-process backend wrote 16 numpy rows per sample; it now logs one tuple per sample '
    'and stacks them every 1000 samples: 9.7x -> 15.1-19.5x real time (17-21x on a quiet '
    'machine).',
    '- realtime: a `sched_priority` parameter (SCHED_FIFO) for driver and controller; the '
    'deadline-miss rate above the bare loop went 42 pp -> 8.0-10.8 pp (normal scheduling, from '
    'the cheaper loop) and 1.4-5.2 pp with SCHED_FIFO (single repetitions 0.56-6.1 pp).', '']


def limits(rows: list[Row], busy: float) -> list[str]:
    """'What limits it' for every missed target, from this run's medians and the profiles
    taken while writing the benchmark (FIXES)."""
    med = {r.name: r.median for r in rows}
    verdict = {r.name: r.verdict() for r in rows}
    out = ['## What limits the missed targets', '']

    def missed(name: str) -> bool:
        return verdict.get(name) == '**not met**'

    plant = med.get('plant step (PyBullet + actuator solve) median', math.nan)
    law = med.get('tsmc loop.step (filter + law + update) median', math.nan)
    ref = med.get('reference (paper sinusoids) per sample, median', math.nan)
    load = (f'The machine was {100 * busy:.0f} % busy during the run (other work included), '
            'so every Python-bound number here is slower than on an idle core.')
    if missed('lockstep / ping-pong ceiling'):
        rtt = med.get('ping-pong (CDR bytes) round trip p50', math.nan)
        first = med.get('lockstep step, first part: sample out -> its command in (median)',
                        math.nan)
        second = med.get('lockstep step, second part: command in -> next sample out (median)',
                         math.nan)
        out.append(
            f'- (1) lockstep/ping-pong = {med["lockstep / ping-pong ceiling"]:.2f}: the ping-pong '
            f'round trip is {rtt:.0f} us; a lockstep step is {first:.0f} us from the sample going '
            f'out to its command being in (the same round trip plus the controller\'s decode, '
            f'reference {ref:.0f} us, law {law:.0f} us, encode) and {second:.0f} us from the '
            f'command to the next sample (plant step, {plant:.0f} us when timed alone, encode, '
            'loop). Timed inside the running loop each piece costs about 3x its isolated '
            'figure (instrumented once: the plant step 54 us, the controller from sample in to '
            'command out 69 us, against 19 and ~20 us alone): both processes sleep between '
            'steps, so every step starts with cold caches and a wake-up of a halted vCPU, and the '
            'ping-pong pays that for a handful of lines only. Tried without effect: busy polling '
            'in the driver or the controller (slower or the same: it takes the core the DDS '
            'threads need), UDP instead of shared memory (same), asynchronous publishing '
            '(slower), pinning the processes to separate cores and raising the GC thresholds '
            '(within the noise).')
    if missed('lockstep, composed: real-time factor'):
        out.append(
            f'- (2) composed {med["lockstep, composed: real-time factor"]:.2f}x: one process does '
            'all of it on one core, serially: plant + law + 8 publishes + 2 takes through Fast '
            'DDS per step.')
    if missed('in-process backend: real-time factor'):
        rt = med['in-process backend: real-time factor']
        out.append(
            f'- (3) in-process {rt:.2f}x: 15x needs <= 66.7 us per step; plant {plant:.0f} us, '
            f'tsmc step {law:.0f} us, reference {ref:.0f} us, then the per-sample logging.')
    if missed('tsmc loop.step (filter + law + update) median'):
        out.append(f'- (6) tsmc {law:.1f} us: the RBF network (l = 21, 12 inputs) is 6 numpy '
                   'calls, the per-joint terms plain floats. ' + load)
    for prefix, label in (('', 'normal scheduling'), ('SCHED_FIFO: ', 'SCHED_FIFO')):
        if missed(prefix + 'realtime miss rate - bare miss rate'):
            gap = med[prefix + 'realtime miss rate - bare miss rate']
            out.append(
                f'- (4, {label}) {gap:.2f} pp above the bare loop: the bare loop misses only when '
                'its own wake-up is more than 0.8 ms late (platform stalls: the same ~6 % of '
                'periods at any priority). The loop misses also when a smaller delay of the '
                'driver, the controller or the recorder (which shares the 2 cores) plus the '
                'response time (sample out -> command in) exceeds 0.8 ms, so its miss rate '
                'includes the tail of the bare loop\'s jitter below 0.8 ms. '
                + ('SCHED_FIFO (sched_priority) removes most of the competition. '
                   if not prefix else 'What remains is the jitter tail itself. ') + load)
    if missed('recorder: drops (all package topics, 1 kHz)'):
        out.append(
            '- (5) recorder drops: messages published by the driver that the bag lacks; at 1 kHz '
            'with 10 topics the recorder is one Python callback per message (~8 k/s).')
    if missed('metrics: JointState messages decoded per second'):
        out.append('- (7) metrics: chunk scanning is a Python loop over every record (all topics '
                   'of the bag); decoding is column-wise numpy.')
    if len(out) == 2:
        out.append('- none: every target was met in this run.')
    out.append('')
    return out + FIXES


def _ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('MPLBACKEND', 'Agg')
    return env


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='tsmc bench', description=__doc__.split('\n\n')[0])
    ap.add_argument('--quick', action='store_true',
                    help='short smoke run: 1 repetition, sub-second runs (numbers not meaningful)')
    ap.add_argument('--repeat', type=int, default=None, help='repetitions (default 3; quick 1)')
    ap.add_argument('--out', type=Path, default=Path('BENCHMARKS.md'), help='report file')
    ap.add_argument('--workdir', type=Path, default=None,
                    help='keep logs, results and bags here (default: a temporary directory)')
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID of every child (default: $ROS_DOMAIN_ID, else 101)')
    ap.add_argument('--lockstep-duration', type=float, default=None, help='sim s, items 1-3')
    ap.add_argument('--realtime-duration', type=float, default=None, help='s, items 4, 5, 7')
    ap.add_argument('--role', help=argparse.SUPPRESS)
    ap.add_argument('--result', type=Path, help=argparse.SUPPRESS)
    ap.add_argument('rest', nargs='*', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeat is not None and args.repeat < 1:
        ap.error('--repeat must be >= 1')
    for name in ('lockstep_duration', 'realtime_duration'):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            ap.error(f'--{name.replace("_", "-")} must be a positive number of seconds')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error('--domain-id must be in 0..232')
    return args


def main(argv: list[str] | None = None) -> int:
    """``tsmc bench [--quick] [--repeat N] [--out BENCHMARKS.md]``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    # Items with a module of their own: `tsmc bench fastrun ...` / `tsmc bench campaign ...`
    # (also `--item NAME`).
    item = argv[1] if argv[:1] == ['--item'] and len(argv) > 1 else argv[0] if argv else ''
    if item in ITEM_MODULES:
        rest = argv[2:] if argv[0] == '--item' else argv[1:]
        return importlib.import_module(ITEM_MODULES[item]).main(rest)
    if '--role' in argv:       # child process: the rest after '--' goes to the role verbatim
        i = argv.index('--') if '--' in argv else len(argv)
        args = parse_args(argv[:i])
        if args.role not in ROLES or args.result is None:
            print(f'tsmc bench: unknown role {args.role!r}', file=sys.stderr)
            return 2
        return int(ROLES[args.role](args.result, argv[i + 1:]) or 0)
    args = parse_args(argv)
    cfg = BenchConfig.quick_config() if args.quick else BenchConfig()
    over: dict[str, Any] = {}
    if args.repeat is not None:
        over['repeat'] = args.repeat
    if args.lockstep_duration is not None:
        over['lockstep_duration'] = args.lockstep_duration
    if args.realtime_duration is not None:
        over['realtime_duration'] = over['bare_duration'] = args.realtime_duration
    if over:
        cfg = BenchConfig(**{**cfg.__dict__, **over})
    domain = args.domain_id if args.domain_id is not None else \
        int(os.environ.get('ROS_DOMAIN_ID', '101'))
    env = _ros_env(domain)
    tmp = None
    if args.workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix='tsmc_bench_')
        workdir = Path(tmp.name)
    else:
        workdir = args.workdir
        workdir.mkdir(parents=True, exist_ok=True)

    def log(text: str) -> None:
        print(f'[{time.strftime("%H:%M:%S")}] {text}', file=sys.stderr, flush=True)

    started = datetime.now(timezone.utc)
    t0 = time.monotonic()
    m0, c0 = machine(), cpu_times()
    log(f'tsmc bench: {cfg.repeat} repetition(s), ROS_DOMAIN_ID={domain} (loopback), '
        f'work dir {workdir}')
    bench = Bench(cfg, workdir, env, log)
    prev = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_signal)
    try:
        bench.run()
    except BenchError as exc:
        print(f'tsmc bench: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('tsmc bench: interrupted; no report written', file=sys.stderr)
        return 0
    finally:
        bench.runner.stop_all()
        for s, h in prev.items():
            signal.signal(s, h)
        if tmp is not None:
            tmp.cleanup()
    steal, busy = steal_share(c0, cpu_times())
    if args.workdir is not None:     # raw results (without the per-sample time series)
        def strip(x: Any) -> Any:
            if isinstance(x, dict):
                return {k: strip(v) for k, v in x.items() if k not in ('k', 't')}
            return x
        (workdir / 'results.json').write_text(json.dumps(
            {'config': cfg.__dict__, 'repetitions': strip(bench.reps), 'peak_rss_mb': bench.mem,
             'machine': m0, 'busy': busy, 'steal': steal}, indent=1, default=float))
    text = render(bench, cfg, m0, machine(), steal, busy, started, time.monotonic() - t0)
    print(text)
    args.out.write_text(keep_sections(text, args.out))    # keeps the items' own sections
    log(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
