"""``sim_driver``: the simulated test bed as a ROS 2 node (docs/MODEL.md §3, docs/ARCHITECTURE.md).

Each sample k (stamp t_k = epoch + k T, integer ns): publish ``/clock`` = t_k, ``/joint_states``
(encoder positions, effort = G Kt i delivered at the joint), ground truth (q, q_dot, applied
current); wait for the ``/armature_current_cmd`` stamped t_k; apply it over [t_k, t_k+1] with
:meth:`ArmPlant.step`; k += 1.

* ``lockstep``: wait up to ``lockstep_timeout`` wall seconds for the command, re-publishing the
  same sample ``lockstep_retries`` times; then hold / zero as the watchdog says. Sample 0 waits
  up to ``startup_timeout`` instead (the first command is not a watchdog matter).
* ``realtime``: sample k goes out at the absolute wall deadline t0 + k T; its command must arrive
  before t0 + (k + deadline) T, else a counted miss and the previous command is held. If the
  driver itself is so late (a platform stall) that sample k's deadline passed before it went out,
  the sample is skipped (counted; the plant steps with the held command), so sim time keeps to
  the wall clock.
* Watchdog, in sim time: when the last valid command is ``watchdog_timeout`` old, current = 0.

The loop is a plain ``while`` around ``executor.spin_once`` (no timers: they lose ticks under
load here). Messages go out and come in as CDR bytes through :mod:`tsmc_ros.io.cdr` (no rclpy
message objects per sample), with no per-step parameter lookups or logging.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
import rclpy.parameter
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from sim_driver.plant import DRIVER_KEYS, ArmPlant, PlantParams
from sim_driver.tf_publisher import make_tf_publisher
from tsmc_ros import topics
from tsmc_ros.io.cdr import JointStateDecoder, JointStateEncoder, encode_clock
from tsmc_ros.io.arm import DEFAULT_ARM
from tsmc_ros.io.config import (DDS_PROFILE_VARS, dds_profile_is_the_packages, default_field,
                                node_defaults)
from tsmc_ros.errors import MessageError, ParameterError, PlantDivergedError, TsmcError
from tsmc_ros.nodes.node_cli import (MATCHED, check_process_options, init_rclpy,
                                     flush_publishers, parse_node_args, freeze_gc, reliable_qos,
                                     set_cpu_affinity, set_realtime_priority, set_timer_slack,
                                     poll_subscription, teardown, wait_matched_subscribers)

MODES = ('lockstep', 'realtime')
SPIN_OVERHEAD_S = 100e-6   # spin_once(timeout) overshoots by ~0.1 ms here: aim that much early
GRAPH_MATCH_TIMEOUT_S = 5.0  # before sample 0: longest wait for a graph-listed reader to match
_IDENTITY = np.arange(0)  # permutation cache entry: the command lists the joints in driver order


def _default(name: str) -> Any:
    """A driver parameter's default: config/sim_driver.yaml, its one home."""
    return default_field(topics.DRIVER_NODE, name)


@dataclass(frozen=True)
class DriverParams:
    """Loop parameters of the driver node (the plant's are :class:`PlantParams`); every default
    is config/sim_driver.yaml's (explained there).

    discovery_wait: wall s from start in which DDS discovers readers already running. A new
    participant learns of one running before it at that one's next announcement, every 250 ms
    with the package's Fast DDS profile (config/fastdds.xml); Fast DDS's own default is 3 s
    (0-2.5 s measured idle, more than 3 s at load 9 on 2 cores), for which 4.0 s is needed.
    """

    mode: str = _default('mode')                        # lockstep | realtime
    duration: float = _default('duration')              # sim s; 0 = forever
    seed: int = _default('seed')
    watchdog_timeout: float = _default('watchdog_timeout')  # sim s without a valid command
    lockstep_timeout: float = _default('lockstep_timeout')  # wall s per sample
    lockstep_retries: int = _default('lockstep_retries')    # re-publications within that
    lockstep_busy_wait: float = _default('lockstep_busy_wait')  # wall s polled first
    startup_timeout: float = _default('startup_timeout')    # wall s: discovery, first command
    wait_for_subscribers: int = _default('wait_for_subscribers')  # before sample 0; 0 = none
    wait_for_recorder: bool = _default('wait_for_recorder')  # readers of /clock, ground truth
    discovery_wait: float = _default('discovery_wait')
    deadline: float = _default('deadline')              # realtime: fraction of T
    publish_velocity: bool = _default('publish_velocity')
    diagnostics_period: float = _default('diagnostics_period')  # wall s
    sched_priority: int = _default('sched_priority')    # SCHED_FIFO 1-99; 0 = normal
    gc_freeze: bool = _default('gc_freeze')             # startup objects out of the collector
    timer_slack_ns: int = _default('timer_slack_ns')    # timed waits oversleep <= this; 0 = OS's
    cpu_affinity: int = _default('cpu_affinity')        # the CPU every thread runs on; -1 any
    tf_rate: float = _default('tf_rate')                # Hz of /tf where tf2_msgs imports

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ParameterError(f'mode must be one of {MODES}, got {self.mode!r}')
        for name in ('duration', 'watchdog_timeout', 'lockstep_timeout', 'startup_timeout',
                     'diagnostics_period', 'tf_rate', 'discovery_wait', 'lockstep_busy_wait'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ParameterError(f'{name} must be finite and >= 0 s, got {v}')
        for name in ('lockstep_timeout', 'diagnostics_period'):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f'{name} must be > 0 s, got {getattr(self, name)}')
        if self.lockstep_retries < 0 or self.wait_for_subscribers < 0:
            raise ParameterError('lockstep_retries and wait_for_subscribers must be >= 0, got '
                                 f'{self.lockstep_retries}, {self.wait_for_subscribers}')
        if not 0 <= self.sched_priority <= 99:
            raise ParameterError(f'sched_priority must be 0 (normal scheduling) or a SCHED_FIFO '
                                 f'priority 1-99, got {self.sched_priority}')
        if not 0.0 < self.deadline <= 1.0:
            raise ParameterError(f'deadline must be in (0, 1] (fraction of the period), '
                                 f'got {self.deadline}')
        check_process_options(self.gc_freeze, self.timer_slack_ns, self.cpu_affinity)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'DriverParams':
        kw: dict[str, Any] = {}
        for f in cls.__dataclass_fields__.values():
            if f.name not in d:
                continue
            v = d[f.name]
            try:
                if f.type in ('int', int):
                    if isinstance(v, bool) or float(v) != int(v):
                        raise ValueError('expected an integer')
                    v = int(v)
                elif f.type in ('float', float):
                    if isinstance(v, bool):
                        raise ValueError('expected a number')
                    v = float(v)
                elif f.type in ('bool', bool):
                    if not isinstance(v, bool):
                        raise ValueError('expected true or false')
                else:
                    v = str(v)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f'sim_driver parameter {f.name} = {v!r}: {exc}') from exc
            kw[f.name] = v
        return cls(**kw)


class SimDriver(Node):
    """The driver node: owns an :class:`ArmPlant` and runs the sample loop in :meth:`run`."""

    def __init__(self, shares_thread: bool = False, **node_kw: Any) -> None:
        """``shares_thread``: the controller runs on this node's thread (``tsmc composed``),
        so a busy wait for its command is refused."""
        super().__init__(topics.DRIVER_NODE, **node_kw)
        self._t_created = time.perf_counter()   # discovery_wait counts from here
        dyn = ParameterDescriptor(dynamic_typing=True)
        values: dict[str, Any] = {}
        defaults = node_defaults(topics.DRIVER_NODE)
        # The arm first: its folder gives the defaults of the per-joint plant parameters.
        arm = self.declare_parameter('arm', defaults.pop('arm') or DEFAULT_ARM, dyn).value
        values['arm'] = arm
        for name, default in defaults.items():
            values[name] = self.declare_parameter(name, default, dyn).value
        for name, default in PlantParams(arm=str(arm or DEFAULT_ARM)).to_dict().items():
            if name not in values:
                values[name] = self.declare_parameter(name, default, dyn).value
        # rclpy's own (use_sim_time, start_type_description_service) are declared by now
        unknown = sorted(k for k in self._parameter_overrides
                         if k not in values and not self.has_parameter(k)
                         and not k.startswith('qos_overrides.'))
        if unknown:
            raise ParameterError(f'unknown sim_driver parameter(s) {unknown}; known: {sorted(values)}')
        if self.get_parameter('use_sim_time').value:
            # The driver is the clock source: it never runs on /clock itself.
            self.get_logger().warning('use_sim_time ignored: sim_driver publishes /clock')
            self.set_parameters([rclpy.parameter.Parameter('use_sim_time', value=False)])
        self.dp = DriverParams.from_dict({k: v for k, v in values.items() if k in DRIVER_KEYS})
        if shares_thread and self.dp.lockstep_busy_wait > 0:
            raise ParameterError(
                f'lockstep_busy_wait must be 0 here, got {self.dp.lockstep_busy_wait:g}: driver '
                'and controller share one thread, so polling for the command would keep the '
                'controller from computing it')
        self.pp = PlantParams.from_dict({k: v for k, v in values.items() if k not in DRIVER_KEYS})
        self.plant = ArmPlant(self.pp, seed=self.dp.seed)
        n, names = self.pp.n, list(self.pp.joint_names)
        self._n = n
        self._names = frozenset(names)
        self._index = {nm: i for i, nm in enumerate(names)}
        self._period_ns = self.pp.period_ns
        self._busy_ns = int(round(self.dp.lockstep_busy_wait * 1e9))

        qos, wqos = reliable_qos(topics.DEPTH_1KHZ), reliable_qos(topics.DEPTH_REPAIR)
        self._pub_clock = self.create_publisher(Clock, topics.CLOCK, wqos)
        self._pub_js = self.create_publisher(JointState, topics.JOINT_STATES, wqos)
        self._pub_gt = self.create_publisher(JointState, topics.GROUND_TRUTH, wqos)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        # raw=True: the callback gets the CDR bytes (tsmc_ros.io.cdr decodes them several times
        # faster than rclpy builds a message object).
        self._sub_cmd = self.create_subscription(JointState, topics.CURRENT_CMD,
                                                 self._on_command, qos, raw=True)
        # /tf, /tf_static, /robot_description where tf2_msgs exists (full ROS), else None
        self._tf = make_tf_publisher(self, self.pp.urdf_path, names, self.pp.rate,
                                     self.dp.tf_rate)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)

        # Serialized messages (tsmc_ros.io.cdr), re-published unchanged when a sample is repeated.
        self._enc_js = JointStateEncoder(names, (n, n if self.dp.publish_velocity else 0, n))
        self._enc_gt = JointStateEncoder(names, (n, n, n))
        self._dec_cmd = JointStateDecoder()
        self._clock_raw = self._js_raw = self._gt_raw = b''
        self._published = 0                   # messages on each of the three sample topics
        self._finished = False                # the run ended: the next status is the last

        # Command state (written by the subscription callback).
        self._await_ns = -1
        self._late_ns = -1                    # realtime: stamp whose deadline passed unanswered
        self._cmd_ready = False
        self._cmd = np.zeros(n)
        self._perm_cache: dict[tuple[str, ...], np.ndarray] = {}
        # Loop state and counters.
        self._epoch_ns = 0
        self._stop = False
        self._paused = False
        self._reset_req = False
        self._u = np.zeros(n)                 # command applied over the current period
        self._last_valid_k: int | None = None
        self._watchdog = 'waiting'           # waiting (no command yet) | ok | tripped
        self.counts = {k: 0 for k in (
            'steps', 'deadline_misses', 'late_commands', 'stale_commands', 'republished',
            'watchdog_trips', 'rejected_non_finite', 'rejected_names', 'rejected_length',
            'rejected_malformed',
            'overruns', 'skipped_samples', 'reanchors', 'lockstep_timeouts', 'resets')}
        self._clamps_before_reset = 0
        self._diverged = ''
        self._win_start_ns = time.perf_counter_ns()
        self._win_steps = 0
        self._jit_n = 0
        self._jit_sum = 0
        self._jit_sq = 0
        self._jit_max = 0
        self._last_pub_ns = 0
        self._pub_ns = 0                      # wall time the awaited sample was published
        self._lat_n = self._lat_sum = self._lat_max = 0   # publish -> command latency (ns)
        self._rate = 0.0
        self.get_logger().info(
            f'{self.dp.mode} at {self.pp.rate:g} Hz ({self.pp.substeps} physics step(s) of '
            f'{self.pp.physics_dt:g} s), duration {self.dp.duration:g} s, seed {self.dp.seed}, '
            f'urdf {self.pp.urdf_path}')
        if not dds_profile_is_the_packages() and self.dp.discovery_wait < 4.0:
            theirs = ', '.join(f'{v}={os.environ[v]}' for v in DDS_PROFILE_VARS
                               if os.environ.get(v)) or os.environ.get('RMW_IMPLEMENTATION', '')
            self.get_logger().warning(
                f'DDS profile not the package\'s ({theirs}): a reader started before the driver '
                f'may be discovered up to 3 s late; discovery_wait {self.dp.discovery_wait:g} s '
                'assumes 250 ms announcements (4.0 s covers the Fast DDS default)')

    # -- callbacks ------------------------------------------------------------------------------
    def _on_command(self, raw: bytes) -> None:
        try:
            msg = self._dec_cmd.decode(raw)
        except MessageError:
            self.counts['rejected_malformed'] += 1
            return
        names = key = msg.names
        perm = self._perm_cache.get(key)
        if perm is None:
            if len(names) != self._n or set(names) != self._names:
                self.counts['rejected_names'] += 1
                return
            idx = [self._index[nm] for nm in names]
            perm = np.array(idx) if idx != sorted(idx) else _IDENTITY
            if len(self._perm_cache) < 64:
                self._perm_cache[key] = perm
        eff = msg.effort
        n = self._n
        if len(eff) != n or len(msg.position) not in (0, n) or len(msg.velocity) not in (0, n):
            self.counts['rejected_length'] += 1
            return
        if not all(map(math.isfinite, eff)):
            self.counts['rejected_non_finite'] += 1
            return
        if perm is _IDENTITY:
            u = np.array(eff)
        else:
            u = np.empty(n)
            u[perm] = eff
        stamp_ns = msg.stamp_ns
        if stamp_ns == self._await_ns:
            if not self._cmd_ready:
                self._cmd = u
                self._cmd_ready = True
                lat = time.perf_counter_ns() - self._pub_ns
                self._lat_n += 1
                self._lat_sum += lat
                if lat > self._lat_max:
                    self._lat_max = lat
        elif stamp_ns == self._late_ns:
            self.counts['late_commands'] += 1      # answered a sample after its deadline
        else:
            self.counts['stale_commands'] += 1

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._reset_req = True
        response.success = True
        response.message = 'plant reset to its initial state; sim time continues from the next sample'
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self._paused = bool(request.data)
        response.success = True
        response.message = 'paused' if self._paused else 'running'
        return response

    def request_stop(self, *_: object) -> None:
        """Signal handler: finish the current sample and exit cleanly."""
        self._stop = True

    # -- publishing -----------------------------------------------------------------------------
    def _publish_sample(self) -> None:
        plant = self.plant
        stamp_ns = self._epoch_ns + plant.k * self._period_ns
        self._await_ns = stamp_ns
        self._cmd_ready = False
        vel = plant.measured_velocity().tolist() if self.dp.publish_velocity else ()
        y = plant.measure().tolist()
        self._js_raw = self._enc_js.encode(stamp_ns, y, vel, plant.tau_joint.tolist())
        # /joint_states goes out first: the controller starts on it while the rest is built.
        self._pub_js.publish(self._js_raw)
        self._clock_raw = encode_clock(stamp_ns)
        self._pub_clock.publish(self._clock_raw)
        self._gt_raw = self._enc_gt.encode(stamp_ns, plant.q.tolist(), plant.q_dot.tolist(),
                                           plant.current.tolist())
        self._pub_gt.publish(self._gt_raw)
        if self._tf is not None:
            self._tf.sample(plant.k, stamp_ns, y)
        self._published += 1

    def _republish(self) -> None:
        self._pub_js.publish(self._js_raw)
        self._pub_clock.publish(self._clock_raw)
        self._pub_gt.publish(self._gt_raw)
        self._published += 1

    def diagnostics(self) -> dict[str, Any]:
        """Current counters and loop statistics (what /diagnostics carries)."""
        now = time.perf_counter_ns()
        win = now - self._win_start_ns
        if win > 0.2e9 or self._rate == 0.0:
            self._rate = self._win_steps / (win * 1e-9) if win > 0 else 0.0
            self._win_start_ns, self._win_steps = now, 0
        jn = max(self._jit_n, 1)
        mean = self._jit_sum / jn
        d: dict[str, Any] = {
            'mode': self.dp.mode,
            'sim_time': (self._epoch_ns + self.plant.k * self._period_ns) * 1e-9,
            'achieved_rate_hz': round(self._rate, 1),
            'period_jitter_rms_us': round(math.sqrt(max(self._jit_sq / jn - mean * mean, 0.0)) * 1e-3, 2),
            'period_jitter_max_us': round(self._jit_max * 1e-3, 2),
            'response_latency_mean_us': round(self._lat_sum / max(self._lat_n, 1) * 1e-3, 1),
            'response_latency_max_us': round(self._lat_max * 1e-3, 1),
            'watchdog': self._watchdog,
            'clamps': self._clamps_before_reset + self.plant.saturation_count,
            'paused': self._paused,
        }
        d.update(self.counts)
        d.update({f'published {t}': n for t, n in self.published_counts().items()})
        d.update({f'{MATCHED} {p.topic_name}': p.get_subscription_count()
                  for p in (self._pub_js, self._pub_clock, self._pub_gt)})
        d['final'] = self._finished
        d['rejected'] = (self.counts['rejected_non_finite'] + self.counts['rejected_names']
                         + self.counts['rejected_length'] + self.counts['rejected_malformed'])
        self._jit_n = self._jit_sum = self._jit_sq = self._jit_max = 0
        self._lat_n = self._lat_sum = self._lat_max = 0
        return d

    def publish_diagnostics(self) -> dict[str, Any]:
        d = self.diagnostics()
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: loop'
        st.hardware_id = 'tsmc_arm_sim'
        if self._diverged:
            st.level, st.message = DiagnosticStatus.ERROR, f'plant diverged: {self._diverged}'
        elif self._watchdog == 'tripped' or d['deadline_misses'] or d['rejected']:
            st.level = DiagnosticStatus.WARN
            st.message = (f"watchdog {self._watchdog}, {d['deadline_misses']} misses, "
                          f"{d['rejected']} rejected")
        else:
            st.level, st.message = DiagnosticStatus.OK, 'running'
        if self._finished:
            st.message = 'finished: ' + st.message
        st.values = [KeyValue(key=k, value=str(v)) for k, v in d.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [st]
        self._pub_diag.publish(msg)
        return d

    # -- the loop -------------------------------------------------------------------------------
    def _spin_until(self, ex: Any, deadline_ns: int, until_command: bool = True) -> None:
        """Process callbacks until the deadline, a stop/reset request or (until_command) the
        awaited command."""
        while not ((until_command and self._cmd_ready) or self._stop or self._reset_req):
            rem = (deadline_ns - time.perf_counter_ns()) * 1e-9
            if rem <= 0.0:
                return
            ex.spin_once(timeout_sec=max(rem - SPIN_OVERHEAD_S, 1e-6))

    def _wait_discovery(self, ex: Any) -> None:
        """Wait for matched endpoints (not just graph entries) before sample 0.

        /joint_states needs ``wait_for_subscribers`` matched readers and the command topic a
        matched writer; with ``wait_for_recorder`` /clock and the ground truth need a matched
        reader too, so that a recorder gets sample 0 of every topic.
        """
        need = self.dp.wait_for_subscribers
        if need == 0:
            return
        end = time.perf_counter() + self.dp.startup_timeout
        while not self._stop:
            pubs = self._sub_cmd.get_publisher_count()
            subs = self._pub_js.get_subscription_count()
            rec_ok = (not self.dp.wait_for_recorder
                      or (self._pub_clock.get_subscription_count() >= 1
                          and self._pub_gt.get_subscription_count() >= 1))
            if pubs >= 1 and subs >= need and rec_ok:
                return
            if time.perf_counter() > end:
                self.get_logger().warning(
                    f'startup_timeout {self.dp.startup_timeout:g} s: {pubs} matched publisher(s) '
                    f'of {topics.CURRENT_CMD}, {subs} matched subscriber(s) of '
                    f'{topics.JOINT_STATES} (wanted 1 and {need}), recorder matched: {rec_ok}; '
                    'starting anyway')
                return
            ex.spin_once(timeout_sec=0.01)

    def _wait_graph_subscribers(self, ex: Any) -> None:
        """Before sample 0: a reader started before the driver (a recorder) gets the run from
        sample 0. DDS discovers a participant already running only when it next announces itself
        (every 3 s), so first wait until ``discovery_wait`` s after start-up; then every
        subscriber of the sample topics that the graph lists must be *matched* (graph discovery
        runs ahead of endpoint matching), at most GRAPH_MATCH_TIMEOUT_S. Both logged."""
        pubs = (self._pub_js, self._pub_clock, self._pub_gt)
        left = self.dp.discovery_wait - (time.perf_counter() - self._t_created)
        if left > 0:
            self.get_logger().info(f'discovery_wait: {left:.2f} s more for DDS to discover '
                                   'readers already running before sample 0')
            end = time.perf_counter() + left
            while not self._stop and time.perf_counter() < end:
                ex.spin_once(timeout_sec=min(0.05, max(end - time.perf_counter(), 1e-3)))
        wait_matched_subscribers(self, ex, pubs,
                                 min(GRAPH_MATCH_TIMEOUT_S, self.dp.startup_timeout),
                                 stop=lambda: self._stop)
        self.get_logger().info('sample 0 goes out with matched subscribers: ' + ', '.join(
            f'{p.topic_name} {p.get_subscription_count()}' for p in pubs))

    def published_counts(self) -> dict[str, int]:
        """Messages published so far on each sample topic (= the DDS writer's last sequence
        number): announced in /diagnostics so that a recorder can tell a missing tail."""
        n = self._published
        return {topics.JOINT_STATES: n, topics.CLOCK: n, topics.GROUND_TRUTH: n}

    def _wait_over(self) -> bool:
        """A lockstep wait ends: the command came, or a stop or reset was asked for."""
        return self._cmd_ready or self._stop or self._reset_req

    def _wait_lockstep(self, ex: Any, total_s: float) -> None:
        slice_ns = int(self.dp.lockstep_timeout / (self.dp.lockstep_retries + 1) * 1e9)
        start = time.perf_counter_ns()
        end = start + int(total_s * 1e9)
        nxt = start + slice_ns
        if self._busy_ns:
            # poll first: the core stays awake and the step after the command runs hot
            poll_subscription(self._sub_cmd, self._on_command, min(start + self._busy_ns, nxt),
                              self._wait_over)
        while True:
            self._spin_until(ex, min(nxt, end))
            if self._wait_over():
                return
            now = time.perf_counter_ns()
            if now >= end:
                self.counts['lockstep_timeouts'] += 1
                return
            if now >= nxt:
                self._republish()
                self.counts['republished'] += 1
                nxt += slice_ns

    def _choose_command(self) -> None:
        """Set self._u for the coming period: the awaited command, else hold or zero."""
        k = self.plant.k
        if self._cmd_ready:
            self._u = self._cmd
            self._last_valid_k = k
            self._watchdog = 'ok'
            return
        if self.dp.mode == 'realtime' and self._last_valid_k is not None:
            self.counts['deadline_misses'] += 1
        if self._last_valid_k is None:
            self._u = np.zeros(self._n)
            return
        age = (k - self._last_valid_k) * self._period_ns * 1e-9
        if age >= self.dp.watchdog_timeout - 1e-12:
            if self._watchdog != 'tripped':
                self.counts['watchdog_trips'] += 1
                self._watchdog = 'tripped'
                self._u = np.zeros(self._n)

    def _do_reset(self) -> None:
        self._reset_req = False
        next_ns = self._epoch_ns + (self.plant.k + 1) * self._period_ns
        self._clamps_before_reset += self.plant.saturation_count
        self.plant.reset()
        self._epoch_ns = next_ns          # /clock stays monotonic across a reset
        self._u = np.zeros(self._n)
        self._last_valid_k = None
        self._watchdog = 'waiting'
        self.counts['resets'] += 1

    def _step_plant(self) -> bool:
        """plant.step with the chosen command; False (logged, diagnosed) if it diverged."""
        try:
            self.plant.step(self._u)
        except PlantDivergedError as exc:
            self._diverged = str(exc)
            self.get_logger().fatal(str(exc))
            return False
        self.counts['steps'] += 1
        self._win_steps += 1
        return True

    def run(self, ex: Any) -> int:
        """Run the sample loop until duration, a stop request or divergence; exit code."""
        dp, plant, P = self.dp, self.plant, self._period_ns
        last_k = int(round(dp.duration / self.pp.period)) if dp.duration > 0 else -1
        realtime = dp.mode == 'realtime'
        dl_ns = int(dp.deadline * P)
        diag_ns = int(dp.diagnostics_period * 1e9)
        self._wait_discovery(ex)
        self._wait_graph_subscribers(ex)
        self._win_start_ns, self._win_steps = time.perf_counter_ns(), 0   # rate: the run only
        next_diag = time.perf_counter_ns() + diag_ns
        t0 = self._run_start_ns = time.perf_counter_ns()
        k0 = 0                  # sample index at the realtime anchor t0
        first = True
        rc = 0
        while not self._stop:
            if self._reset_req:
                self._do_reset()
                first, t0, k0 = True, time.perf_counter_ns(), 0
            if self._paused:
                ex.spin_once(timeout_sec=0.05)
                if time.perf_counter_ns() >= next_diag:
                    self.publish_diagnostics()
                    next_diag += diag_ns
                if not self._paused:
                    t0, k0 = time.perf_counter_ns(), plant.k
                continue
            k = plant.k
            skip = False                # realtime overrun: sample k is not published
            if realtime:
                target = t0 + (k - k0) * P
                self._spin_until(ex, target, until_command=False)  # late messages meanwhile
                behind = time.perf_counter_ns() - target
                if behind > dl_ns:
                    # Overrun (a platform stall): sample k's deadline passed before it went out.
                    # As on a real drive, time went on: the sample is skipped (a counted miss)
                    # and the plant steps with the held command, so sim time keeps to the wall
                    # clock (no drift). After a very long stall (> 1 s: suspended process)
                    # re-anchor instead of computing through the backlog.
                    self.counts['overruns'] += 1
                    if behind > 1_000_000_000:
                        t0, k0 = time.perf_counter_ns(), k
                        target = t0
                        self.counts['reanchors'] += 1
                    else:
                        self.counts['skipped_samples'] += 1
                        self._cmd_ready = False
                        self._late_ns, self._await_ns = self._epoch_ns + k * P, -1
                        skip = True
            if not skip:
                self._publish_sample()
                now = time.perf_counter_ns()
                if self._last_pub_ns:
                    dev = (now - self._last_pub_ns) - P
                    self._jit_n += 1
                    self._jit_sum += dev
                    self._jit_sq += dev * dev
                    if abs(dev) > self._jit_max:
                        self._jit_max = abs(dev)
                self._last_pub_ns = self._pub_ns = now
                if realtime:
                    self._spin_until(ex, target + dl_ns)
                    if not self._cmd_ready:          # deadline passed: what comes now is late
                        self._late_ns, self._await_ns = self._await_ns, -1
                else:
                    self._wait_lockstep(ex, dp.startup_timeout if first else dp.lockstep_timeout)
                if self._stop or self._reset_req:
                    continue
            if k == last_k:                      # last sample published (and answered) or skipped
                break
            self._choose_command()
            first = False
            if not self._step_plant():
                rc = 1
                break
            now = time.perf_counter_ns()
            if now >= next_diag:
                self.publish_diagnostics()
                next_diag = now + diag_ns
        wall = (time.perf_counter_ns() - self._run_start_ns) * 1e-9
        d = self.finish()
        self.get_logger().info(
            f"stopped at sample {plant.k} (t = {plant.t:.3f} s): {d['steps']} steps in "
            f"{wall:.2f} s wall ({d['steps'] / max(wall, 1e-9):.0f} steps/s), "
            f"{d['deadline_misses']} misses, {d['rejected']} rejected, {d['clamps']} clamps, "
            f"{d['watchdog_trips']} watchdog trips; final diagnostics {d}")
        return rc

    def finish(self) -> dict[str, Any]:
        """End of run (duration, SIGINT, SIGTERM): announce the published counts in a last
        /diagnostics status (``final`` True, message ``finished: ...``), then wait (bounded,
        logged) until every subscriber acknowledged the samples and the announcement. Returns
        the final counters."""
        self._finished = True
        d = self.publish_diagnostics()
        flush_publishers(self, (self._pub_js, self._pub_clock, self._pub_gt, self._pub_diag))
        return d

    def close(self) -> None:
        self.plant.close()


def main(argv: list[str] | None = None) -> int:
    """``tsmc sim-driver [--ros-args ...]`` / ``ros2 run tsmc_ros sim_driver``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    prog = 'sim_driver'
    parser = argparse.ArgumentParser(
        prog=prog, description='PyBullet arm with DC-motor drives; parameters via --ros-args '
        '(-p name:=value, --params-file config/sim_driver.yaml).')
    if parse_node_args(parser, prog, argv) is None:
        return 2
    init_rclpy(prog, argv)
    node: SimDriver | None = None
    ex = None
    try:
        try:
            node = SimDriver()
        except TsmcError as exc:
            print(f'{prog}: {exc}', file=sys.stderr)
            return 2
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, node.request_stop)
        ex = EventsExecutor(context=node.context)
        ex.add_node(node)
        node.get_logger().info(set_realtime_priority(node.dp.sched_priority))
        node.get_logger().info(freeze_gc(node.dp.gc_freeze))
        node.get_logger().info(set_timer_slack(node.dp.timer_slack_ns))
        node.get_logger().info(set_cpu_affinity(node.dp.cpu_affinity))
        return node.run(ex)
    finally:
        teardown(ex, node)


if __name__ == '__main__':
    sys.exit(main())
