"""Command-line plumbing shared by the nodes: ROS-argument errors, a stop flag for signals, and
the start-up (matched subscribers) and exit (acknowledged messages) contracts of publishers.

Not part of the pure core (imports rclpy).
"""
from __future__ import annotations

import argparse
import gc
import importlib.util
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from importlib import import_module
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from tsmc_ros.errors import BagError, ParameterError
from tsmc_ros.io.config import use_package_dds_profile


def init_rclpy(prog: str, argv: list[str] | None = None) -> None:
    """``rclpy.init`` for a node process of the package: the package's DDS profile, the ROS
    arguments, and no rclpy signal handlers (each node stops on its own :class:`StopFlag`)."""
    from rclpy.signals import SignalHandlerOptions
    use_package_dds_profile()
    rclpy.init(args=[prog, *(argv or [])], signal_handler_options=SignalHandlerOptions.NO)


def parse_node_args(parser: argparse.ArgumentParser, prog: str,
                    argv: list[str]) -> argparse.Namespace | None:
    """Parse the non-ROS arguments; None (after printing why) if ``--ros-args`` do not parse,
    e.g. ``-p name:=<not YAML>``: the caller exits 2 without a traceback."""
    try:
        return parser.parse_args(remove_ros_args([prog, *argv])[1:])
    except RCLInvalidROSArgsError as exc:
        print(f'{prog}: error: invalid --ros-args: {exc}', file=sys.stderr)
        return None


def reliable_qos(depth: int) -> QoSProfile:
    """KEEP_LAST ``depth``, RELIABLE, VOLATILE: the loop's topics. Readers keep
    ``topics.DEPTH_1KHZ``; writers keep ``topics.DEPTH_REPAIR`` so a late reader's repairs are
    still in their history."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


def teardown(executor: Any | None, *nodes: Any | None) -> None:
    """The last lines of every node's ``main``: stop the executor, close (where a node has
    ``close``) and destroy each node that was built, then shut rclpy down once."""
    if executor is not None:
        executor.shutdown()
    for node in nodes:
        if node is not None:
            if callable(getattr(node, 'close', None)):
                node.close()
            node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()


def set_realtime_priority(priority: int) -> str:
    """Put every thread of this process (the executor's and the middleware's; threads started
    later inherit it) in ``SCHED_FIFO`` at ``priority`` (1-99); 0 leaves normal scheduling.

    Returns what was done, for the log. Without the permission (root, CAP_SYS_NICE or an
    ``rtprio`` limit) it changes nothing and says so: the node still runs, without priority.
    A sample loop that shares its cores with a recorder and other processes misses fewer
    deadlines in the FIFO class (measured in docs/BENCHMARKS.md, item 4).
    """
    if priority == 0:
        return 'normal scheduling (sched_priority 0)'
    if not hasattr(os, 'sched_setscheduler'):
        return f'sched_priority {priority} ignored: no SCHED_FIFO on this platform'
    try:
        tids = _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO,
                                                               os.sched_param(priority)))
    except PermissionError:
        return (f'sched_priority {priority} not applied: SCHED_FIFO is not permitted for this '
                'user (needs root, CAP_SYS_NICE or an rtprio limit in '
                '/etc/security/limits.conf); running with normal scheduling')
    return f'SCHED_FIFO priority {priority} for {len(tids)} threads'


def freeze_gc(enabled: bool) -> str:
    """Collect once, then move every object alive now (the imports, the nodes, the
    middleware's Python side: ~6e4 here) into the collector's permanent generation, so that a
    full collection in the middle of the loop walks only what the loop allocated since: here
    ~0.01 ms instead of ~20 ms, which is a run of missed samples at 1 kHz. Nothing is
    disabled: the young generations still collect the loop's garbage. Returns what was done,
    for the log."""
    if not enabled:
        return 'gc: not frozen (gc_freeze false)'
    gc.collect()
    gc.freeze()
    return f'gc: {gc.get_freeze_count()} startup objects frozen out of the collector'


MAX_TIMER_SLACK_NS = 10**9      # a bound for the parameter check: one second
_PR_SET_TIMERSLACK = 29


def check_process_options(gc_freeze: object, timer_slack_ns: object,
                          cpu_affinity: object = -1) -> None:
    """The loop nodes' ``gc_freeze`` (:func:`freeze_gc`), ``timer_slack_ns``
    (:func:`set_timer_slack`) and ``cpu_affinity`` (:func:`set_cpu_affinity`); ParameterError
    naming the bad one."""
    if not isinstance(gc_freeze, bool):
        raise ParameterError(f'gc_freeze must be true or false, got {gc_freeze!r}')
    if isinstance(timer_slack_ns, bool) or not isinstance(timer_slack_ns, int) \
            or not 0 <= timer_slack_ns <= MAX_TIMER_SLACK_NS:
        raise ParameterError(f'timer_slack_ns must be an integer 0-{MAX_TIMER_SLACK_NS} (ns; '
                             f'0 = the platform default), got {timer_slack_ns!r}')
    allowed = sorted(os.sched_getaffinity(0))
    if isinstance(cpu_affinity, bool) or not isinstance(cpu_affinity, int) \
            or not (cpu_affinity == -1 or cpu_affinity in allowed):
        raise ParameterError(f'cpu_affinity must be -1 (no pinning) or one of the CPUs this '
                             f'process may run on {allowed}, got {cpu_affinity!r}')


def set_timer_slack(ns: int) -> str:
    """Let every timed wait of every thread of this process (the executor's, the middleware's;
    later threads inherit it) oversleep by at most ``ns`` instead of Linux's 50 us: a 1 kHz
    loop sleeps to a deadline and spins the executor with a timeout every sample, and each
    such wait otherwise ends up to 50 us late. ``ns`` 0 leaves the platform's default. No
    permission is needed for one's own threads (/proc/<tid>/timerslack_ns; this
    thread by prctl); where the platform refuses, the returned text, for the log, says so.
    Measured: docs/BENCHMARKS.md, item 4."""
    if ns == 0:
        return 'timer slack: the platform default (timer_slack_ns 0)'
    try:
        import ctypes
        if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))

        def one(tid: int) -> None:
            if tid and tid != threading.get_native_id():
                with open(f'/proc/{tid}/timerslack_ns', 'w') as f:   # no per-task file
                    f.write(str(ns))
        tids = _each_thread(one)
    except (AttributeError, OSError) as exc:
        return f'timer slack {ns} ns not applied ({exc}); the platform default applies'
    return f'timer slack {ns} ns for {len(tids)} threads'


def set_cpu_affinity(*cpus: int) -> str:
    """Pin every thread of this process (the loop's, the executor's, the middleware's; later
    threads inherit it) to ``cpus``, so that two loop processes on a machine with 2 or more
    cores can be kept apart (each on its own core, the middleware's receive threads beside
    their loop). ``cpus`` are the nodes' ``cpu_affinity`` values; -1 asks for none, and none
    asked for leaves the kernel's choice. The caller checked the values
    (:func:`check_process_options`); where the platform refuses, nothing changes and the
    returned text, for the log, says so. Measured: docs/BENCHMARKS.md, item 4."""
    want = sorted({c for c in cpus if c >= 0})
    if not want:
        return 'cpu affinity: the kernel\'s choice (cpu_affinity -1)'
    try:
        tids = _each_thread(lambda tid: os.sched_setaffinity(tid, want))
    except (AttributeError, OSError) as exc:
        return f'cpu affinity {want} not applied ({exc}); the kernel\'s choice applies'
    return f'cpu affinity {want} for {len(tids)} threads'


#: The recorder's ``scheduling`` choices (:func:`demote`).
DEMOTIONS = ('idle', 'nice', 'normal')
NICE_STEP = 10


def recorder_scheduling(mode: str) -> str:
    """The recorder's ``scheduling`` beside a driver in ``mode``: ``idle`` in realtime, where
    it was measured to help; ``normal`` in lockstep, where the loop runs as fast as the cores
    allow and leaves an idle-class recorder almost nothing (measured: the demo's recorder fell
    behind, lost messages and was killed at its close)."""
    return 'idle' if mode == 'realtime' else 'normal'


def demote(mode: str) -> str:
    """Give every thread of this process (threads started later inherit it) way to the sample
    loop's processes: ``idle`` puts them in ``SCHED_IDLE`` (they run only on an otherwise idle
    core), ``nice`` raises their nice value by 10, ``normal`` leaves them. Lowering one's own
    priority needs no permission; where the platform refuses, nothing changes and the returned
    text, for the log, says so. ``mode``: one of :data:`DEMOTIONS` (the caller checked it). A
    recorder beside a 1 kHz loop on 2 cores: docs/BENCHMARKS.md.
    """
    if mode == 'normal':
        return 'normal scheduling'
    try:
        if mode == 'idle':
            n = _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_IDLE,
                                                               os.sched_param(0)))
            return f'SCHED_IDLE for {len(n)} threads'
        n = _each_thread(lambda tid: os.setpriority(
            os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + NICE_STEP))
        return f'nice +{NICE_STEP} for {len(n)} threads'
    except (AttributeError, OSError) as exc:
        return f'scheduling {mode} not applied ({exc}); running with normal scheduling'


def _each_thread(apply: Callable[[int], object]) -> list[int]:
    """``apply(tid)`` for every thread of this process (0: this thread, where /proc is
    missing); a thread that ended meanwhile is skipped. Returns the thread ids."""
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            apply(tid)
        except ProcessLookupError:
            pass
    return tids


class StopFlag:
    """Set by SIGINT/SIGTERM instead of rclpy's handler, which shuts the context down at once:
    a node that must finish a file or deliver its queue polls this flag and stops cleanly."""

    def __init__(self) -> None:
        self.signum = 0
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum != 0


# /diagnostics key prefix of the publishing nodes: ``matched subscribers <topic>`` = the subscribers
# their DDS writer is matched with, i.e. the readers that actually receive (and must acknowledge)
# what it publishes. The ROS graph can list a subscriber a second before that.
MATCHED = 'matched subscribers'

# At exit: the longest a process waits for its subscribers' acknowledgements. A recorder at the
# end of a lockstep run can be seconds of data behind (it writes ~8 topics per sample).
FLUSH_TIMEOUT_S = 5.0


def flush_publishers(node: Any, publishers: Iterable[Any], timeout: float = FLUSH_TIMEOUT_S,
                     what: str = 'exit') -> list[str]:
    """Wait (<= ``timeout`` s in all) until every reliable subscriber acknowledged everything
    ``publishers`` published; return the topics that were not acknowledged in time (logged).

    The exit contract of every publishing process of the package (normal end, SIGINT, SIGTERM):
    a DDS writer that is destroyed drops what it has not delivered yet, so a recorder behind by a
    few hundred samples at the end of a run would lose the run's tail.
    """
    from rclpy.duration import Duration
    end = time.monotonic() + timeout
    late: list[str] = []
    for p in publishers:
        left = max(0.0, end - time.monotonic())
        try:
            ok = p.wait_for_all_acked(Duration(seconds=left))
        except Exception as exc:  # noqa: BLE001  (destroyed publisher, shut-down context)
            node.get_logger().warning(f'{what}: could not wait for {p.topic_name}: {exc}')
            ok = False
        if not ok:
            late.append(p.topic_name)
    if late:
        node.get_logger().warning(
            f'{what}: gave up after {timeout:g} s waiting for subscribers to acknowledge the '
            f'last messages of {", ".join(late)}; a reader there may miss the tail')
    return late


def wait_matched_subscribers(node: Any, executor: Any, publishers: Iterable[Any],
                             timeout: float, stop: Callable[[], bool] = lambda: False,
                             minimum: dict[str, int] | None = None) -> list[str]:
    """Spin ``executor`` until each publisher has at least as many *matched* subscribers as the
    ROS graph shows for its topic (and at least ``minimum[topic]``), at most ``timeout`` s.

    Graph discovery runs ahead of endpoint matching (up to a second here): a subscriber that the
    graph already lists can still miss the first messages. Returns the topics given up on
    (logged with the counts), [] when all are matched.
    """
    pubs = list(publishers)
    minimum = minimum or {}
    end = time.monotonic() + timeout
    logged = False
    while True:
        short = []
        for p in pubs:
            t = p.topic_name
            graph = len(node.get_subscriptions_info_by_topic(t))
            matched = p.get_subscription_count()
            want = max(graph, minimum.get(t, 0))
            if matched < want:
                short.append((t, matched, want))
        if not short or stop():
            return []
        if not logged:
            node.get_logger().info('waiting for matched subscribers before sample 0: ' + ', '.join(
                f'{t} {m}/{w}' for t, m, w in short))
            logged = True
        if time.monotonic() > end:
            node.get_logger().warning(
                f'gave up after {timeout:g} s waiting for matched subscribers: ' + ', '.join(
                    f'{t} has {m} matched of {w} wanted' for t, m, w in short)
                + '; starting anyway, those readers may miss the first samples')
            return [t for t, _, _ in short]
        executor.spin_once(timeout_sec=0.01)


def poll_subscription(sub: Any, on_raw: Callable[[bytes], None], until_ns: int,
                      done: Callable[[], bool]) -> int:
    """Busy-wait: take ``sub``'s messages (CDR bytes) straight from its history and hand each
    to ``on_raw`` until ``done()`` or ``time.perf_counter_ns() >= until_ns``; the number taken.

    Why: a process that blocks between lockstep steps lets its vCPU halt, and every step then
    starts from cold caches (the plant step timed ~3x its hot figure here). An empty take
    costs ~0.7 us, an ``EventsExecutor.spin_once(0)`` ~90 us. ``sub`` may also be on an
    EventsExecutor: its event for a message taken here finds nothing and calls no callback.
    The process's other callbacks (services, timers) wait until the executor spins again.
    """
    h, ty, pc = sub.handle, sub.msg_type, time.perf_counter_ns
    taken = 0
    with h:
        while not done() and pc() < until_ns:
            r = h.take_message(ty, True)
            if r is not None:
                taken += 1
                on_raw(r[0])
    return taken


# -- message classes of type names (replay publishes, the recorder subscribes by name) ------

#: A ROS 2 interface type name as bags store it: ``package/msg/Name`` (``srv``/``action`` for
#: the topics of services and actions; ``package/Name`` read as ``package/msg/Name``, as the
#: bag writer does).
_TYPE_NAME = re.compile(r'([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)')


class Unpublishable(Exception):
    """A well-formed message type that cannot be published here (its package is missing)."""


def message_class(msgtype: str, topic: str = '') -> type:
    """The generated Python class of ``package/msg/Name``, with its type support loaded: what an
    rclpy publisher of serialized bytes needs.

    BagError (bad input) if ``msgtype`` is not a ROS 2 type name; :class:`Unpublishable`, saying
    why, if it is one but does not load here (e.g. ``tf2_msgs``, which has no PyPI wheel).
    Only a package with a ``msg`` (``srv``, ``action``) subpackage is imported.
    """
    m = _TYPE_NAME.fullmatch(msgtype)
    if m is None:
        raise BagError(f'topic {topic} has the message type {msgtype!r}, not a ROS 2 type name '
                       f'package/msg/Name: a broken bag (leave the topic out with --topics)')
    pkg, ns, name = m.group(1), m.group(2) or 'msg', m.group(3)
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        raise Unpublishable(f'message package {pkg} is not installed')
    if not any((Path(d) / ns / '__init__.py').is_file()
               for d in (spec.submodule_search_locations or [])):
        raise Unpublishable(f'{pkg} is not a message package with {ns} types')
    try:
        cls = getattr(import_module(f'{pkg}.{ns}'), name, None)
    except Exception as exc:  # noqa: BLE001  (a broken install: whatever its import raises)
        raise Unpublishable(f'{pkg}.{ns} does not import: {type(exc).__name__}: {exc}') from exc
    if not isinstance(cls, type):
        raise Unpublishable(f'message package {pkg} has no {ns} type {name} (another version?)')
    try:
        from rclpy.type_support import check_is_valid_msg_type
        check_is_valid_msg_type(cls)
    except Exception as exc:  # noqa: BLE001
        raise Unpublishable(f'{msgtype} is no message type rclpy can publish here: '
                            f'{type(exc).__name__}: {exc}') from exc
    return cls
