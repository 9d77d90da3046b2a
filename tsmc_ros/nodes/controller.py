"""``tsmc controller`` / ``ros2 run tsmc_ros controller``: the ROS face of the control-law core.

A thin lifecycle node (``tsmc_controller``): every ``/joint_states`` sample is answered with one
``/armature_current_cmd`` (sensor_msgs/JointState, effort = armature current u in A) stamped with
the sample's stamp, computed by :func:`tsmc_ros.core.controllers.make_control_loop`. Per answered
sample it also publishes the state topics of ARCHITECTURE.md (all sensor_msgs/JointState, same
stamp): ``reference`` (q_d, q_d_dot, q_d_ddot), ``tracking`` (e, e_dot, S), ``control_terms``
(W^T phi, feedback, robust u0) and ``network`` (position ||W_hat[:, i]||, velocity
sum_j phi_j(x), repeated per joint).

Stamps (ARCHITECTURE.md): reference time t = (stamp_ns - stamp_ns of the first sample after
activation) * 1e-9; a sample with the stamp last answered is re-answered with the cached command
(no second weight update); older samples are ignored, except after a stale period (no fresh
sample for ``state_timeout`` s of steady time), where stamps going back mean the driver restarted:
a new run (loop reset: zero weights and filter, reference time restarted, injected trajectory
dropped).

Trajectories on ``/tsmc_controller/joint_trajectory`` are validated and interpolated by
:mod:`tsmc_ros.core.trajectory` (JointTrajectoryController rules); the trajectory time axis is the
sample-stamp axis (sim time), so ``header.stamp`` 0 means "from the last sample on".
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
import rclpy.experimental
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from tsmc_ros import topics
from tsmc_ros.io.cdr import JointStateData, JointStateDecoder, JointStateEncoder
from tsmc_ros.io.arm import DEFAULT_ARM, load_arm
from tsmc_ros.io.config import flatten, node_default, node_defaults
from tsmc_ros.core.controllers import (CONTROLLER_TYPES, ControlLoop, default_params,
                                       make_control_loop)
from tsmc_ros.core.trajectory import (REFERENCE_MODES, ReferenceManager, TrajectoryPoint, arm_reference,
                                      validate_trajectory)
from tsmc_ros.errors import MessageError, ParameterError, TrajectoryError
from tsmc_ros.nodes.node_cli import (MATCHED, init_rclpy, FLUSH_TIMEOUT_S, StopFlag, flush_publishers,
                                     freeze_gc, parse_node_args, reliable_qos,
                                     set_cpu_affinity, set_realtime_priority, set_timer_slack,
                                     teardown, check_process_options)

VELOCITY_SOURCES: tuple[str, ...] = ('filter', 'message')
# Keys that belong to the control law: an override under these prefixes that the law does not
# know is a typo, and fatal (it would otherwise be silently ignored).
LAW_PREFIXES: tuple[str, ...] = ('gains.', 'rbf.', 'velocity_filter.')
_WINDOW = 4096          # compute-time samples kept per diagnostics window (ring buffer)


@dataclass(frozen=True)
class NodeParams:
    """Node-level parameters (config/controller.yaml), all read-only.

    state_timeout (s): a state older than this (steady time since the last fresh sample, or sim
    time behind /clock) is stale. period (s): nominal sample period for the velocity filter and
    the weight update (must match the driver). diagnostics_period (s).
    """

    controller_type: str
    velocity_source: str
    reference: str
    state_timeout: float
    autostart: bool
    joint_names: tuple[str, ...]
    period: float
    diagnostics_period: float
    sched_priority: int
    gc_freeze: bool
    timer_slack_ns: int                    # timed waits oversleep <= this (ns); 0 = the OS's
    cpu_affinity: int                      # the CPU every thread runs on; -1 = any
    arm: str                               # whose joint names, reference and designs apply

    def __post_init__(self) -> None:
        if self.controller_type not in CONTROLLER_TYPES:
            raise ParameterError(f'controller_type = {self.controller_type!r}: must be one of '
                                 f'{", ".join(CONTROLLER_TYPES)}')
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ParameterError(f'velocity_source = {self.velocity_source!r}: must be one of '
                                 f'{", ".join(VELOCITY_SOURCES)}')
        if self.reference not in REFERENCE_MODES:
            raise ParameterError(f'reference = {self.reference!r}: must be one of '
                                 f'{", ".join(REFERENCE_MODES)}')
        for name in ('state_timeout', 'period', 'diagnostics_period'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ParameterError(f'{name} = {v!r}: must be a finite number > 0 (s)')
        if isinstance(self.sched_priority, bool) or not isinstance(self.sched_priority, int) \
                or not 0 <= self.sched_priority <= 99:
            raise ParameterError(f'sched_priority = {self.sched_priority!r}: 0 (normal '
                                 'scheduling) or a SCHED_FIFO priority 1-99')
        check_process_options(self.gc_freeze, self.timer_slack_ns, self.cpu_affinity)
        if not self.joint_names or len(set(self.joint_names)) != len(self.joint_names) or \
                not all(isinstance(j, str) and j for j in self.joint_names):
            raise ParameterError(f'joint_names = {list(self.joint_names)!r}: must be distinct, '
                                 'non-empty names')


def node_parameter_defaults() -> dict[str, Any]:
    """Node-level parameters and their defaults: config/controller.yaml, their one home (the
    law's parameters come from config/<controller_type>.yaml)."""
    fields = [f.name for f in dataclasses.fields(NodeParams)]
    return {k: v for k, v in node_defaults(topics.CONTROLLER_NODE, fields).items()
            if k != 'controller_type'}


def stamp_to_ns(t: Time) -> int:
    """builtin_interfaces/Time -> integer ns (ARCHITECTURE.md: one conversion, integer math)."""
    return t.sec * 1_000_000_000 + t.nanosec


class ControllerNode(LifecycleNode):
    """Lifecycle node ``tsmc_controller`` wrapping one :class:`ControlLoop`.

    unconfigured --configure--> inactive (loop built, topics created) --activate--> active
    (answers samples) --deactivate--> inactive (one zero command, then silent) --cleanup-->
    unconfigured. Parameters are validated in the constructor (ParameterError names the value).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.CONTROLLER_NODE, **kwargs)
        ro = ParameterDescriptor(read_only=True)
        ctype = self.declare_parameter(
            'controller_type', node_default(topics.CONTROLLER_NODE, 'controller_type'), ro).value
        defaults = node_parameter_defaults()
        defaults['arm'] = defaults['arm'] or DEFAULT_ARM
        node_vals = {k: self.declare_parameter(
            k, v, ParameterDescriptor(read_only=True, dynamic_typing=True) if v == [] else ro
        ).value for k, v in defaults.items()}
        node_vals['arm'] = str(node_vals['arm'] or DEFAULT_ARM)     # '' = the default arm
        arm = load_arm(node_vals['arm'])
        self.p = NodeParams(controller_type=str(ctype),
                            joint_names=tuple(node_vals.pop('joint_names') or arm.joint_names),
                            **node_vals)  # type: ignore[arg-type]
        # The law's parameters: every flattened key of its YAML, read-only, any type (the core
        # validates values and names the bad one; a wrong ROS type must not abort declaration).
        law_ro = ParameterDescriptor(read_only=True, dynamic_typing=True)
        self._law_params: dict[str, Any] = {}
        for key, default in flatten(default_params(self.p.controller_type, self.p.arm)).items():
            self._law_params[key] = self.declare_parameter(key, default, law_ro).value
        overrides = getattr(self, '_parameter_overrides', {})  # rclpy keeps -p / params-file here
        for key in sorted(overrides):
            if self.has_parameter(key):
                continue
            if key == 'rbf.centres' and self.p.controller_type != 'pd':
                self._law_params[key] = self.declare_parameter(key, None, law_ro).value
            elif key.startswith(LAW_PREFIXES):
                raise ParameterError(f'unknown parameter "{key}" for controller_type '
                                     f'{self.p.controller_type}; known: '
                                     f'{", ".join(sorted(self._law_params))}')
            else:
                self.get_logger().warning(f'ignoring unknown parameter "{key}"')
        self.n = len(self.p.joint_names)
        self._build_loop()      # validate now: a bad value fails start-up, not configure
        self._timeout_ns = int(round(self.p.state_timeout * 1e9))
        self._use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._active = False
        self._subs: list[Any] = []
        self._pubs: list[Any] = []
        self._timers: list[Any] = []
        self._counters = dict.fromkeys(
            ('samples_answered', 'duplicates_reanswered', 'older_ignored', 'stale_events',
             'stale_samples', 'nonfinite_states', 'nonfinite_outputs', 'bad_joint_names',
             'malformed_states',
             'rejected_trajectories', 'accepted_trajectories', 'new_runs'), 0)
        self._compute_ns = np.zeros(_WINDOW, dtype=np.int64)
        self._compute_count = 0
        self._compute_max_total = 0
        self._logged: set[str] = set()
        self._zeros = 0                         # zero commands published (deactivation)
        self._pub_base = (0, 0, 0)
        self._final = False
        self._reset_run()

    # ------------------------------------------------------------ setup

    def _build_loop(self) -> ControlLoop:
        self.loop = make_control_loop(self.p.controller_type, dict(self._law_params),
                                      joint_count=self.n, period=self.p.period, arm=self.p.arm)
        return self.loop

    def _reset_run(self) -> None:
        """Forget the current run (activation, driver restart)."""
        self.manager = ReferenceManager(self.n, self.p.reference, arm_reference(self.p.arm))
        self.loop.reset()
        self._last_ns: int | None = None        # stamp of the last processed sample
        self._last_rx: int | None = None        # perf_counter_ns when it arrived
        self._last_sample_ns: int | None = None  # stamp of the last sample received at all
        self._cached: bytes | None = None       # command answering _last_ns (CDR)
        self._stale = False
        self._name_key: tuple[str, ...] | None = None
        self._perm: np.ndarray | None = None    # None: the sample lists our joints in order

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._build_loop()
        except ParameterError as exc:
            self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        self._reset_run()
        fast, wfast = reliable_qos(topics.DEPTH_1KHZ), reliable_qos(topics.DEPTH_REPAIR)
        self.cmd_pub = self.create_publisher(JointState, topics.CURRENT_CMD, wfast)
        self.ref_pub = self.create_publisher(JointState, topics.REFERENCE, wfast)
        self.trk_pub = self.create_publisher(JointState, topics.TRACKING, wfast)
        self.terms_pub = self.create_publisher(JointState, topics.CONTROL_TERMS, wfast)
        self.net_pub = self.create_publisher(JointState, topics.NETWORK, wfast)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._pubs = [self.cmd_pub, self.ref_pub, self.trk_pub, self.terms_pub, self.net_pub,
                      self.diag_pub]
        # New writers (sequence numbers from 1): published counts are taken from here on.
        self._pub_base = (self._counters['samples_answered'],
                          self._counters['duplicates_reanswered'], self._zeros)
        # Per sample the messages go out and come in as CDR bytes (tsmc_ros.io.cdr): several times
        # cheaper than rclpy message objects, and the same bytes on the wire.
        names, n = self.p.joint_names, self.n
        self._enc_cmd = JointStateEncoder(names, (0, 0, n))
        self._enc_full = JointStateEncoder(names, (n, n, n))
        self._enc_net = JointStateEncoder(names, (n, n, 0))
        self._dec_state = JointStateDecoder()
        self._subs = [
            self.create_subscription(JointState, topics.JOINT_STATES, self._on_state, fast,
                                     raw=True),
            self.create_subscription(JointTrajectory, topics.TRAJECTORY, self._on_trajectory,
                                     10),
        ]
        # Steady-clock timers: they must fire when /clock stops (a stopped driver).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timers = [
            self.create_timer(self.p.diagnostics_period, self._publish_diagnostics, clock=steady),
            self.create_timer(min(0.05, self.p.state_timeout / 2), self._watchdog, clock=steady),
        ]
        self.get_logger().info(
            f'configured: controller_type={self.p.controller_type} reference={self.p.reference} '
            f'velocity_source={self.p.velocity_source} state_timeout={self.p.state_timeout} s')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._reset_run()
        self._active = True
        self.get_logger().info('active: answering ' + topics.JOINT_STATES)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._publish_zero()
        self.get_logger().info('inactive: published zero current once; not answering')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._active:
            self._active = False
            self._publish_zero()
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def _destroy_entities(self) -> None:
        for t in self._timers:
            self.destroy_timer(t)
        for s in self._subs:
            self.destroy_subscription(s)
        for p in self._pubs:
            self.destroy_publisher(p)
        self._timers, self._subs, self._pubs = [], [], []

    def _publish_zero(self) -> None:
        """One zero-current command, stamped with the last sample received (if any)."""
        if not self._pubs:
            return
        stamp = self._last_sample_ns if self._last_sample_ns is not None else 0
        self.cmd_pub.publish(self._enc_cmd.encode(stamp, (), (), [0.0] * self.n))
        self._zeros += 1

    def published_counts(self) -> dict[str, int]:
        """Messages published on each 1 kHz topic by the current writers (= each writer's last
        sequence number), announced in /diagnostics so that a recorder can tell a missing tail."""
        if not self._pubs:
            return {}
        a0, d0, z0 = self._pub_base
        answered = self._counters['samples_answered'] - a0
        cmd = answered + self._counters['duplicates_reanswered'] - d0 + self._zeros - z0
        return {topics.CURRENT_CMD: cmd, topics.REFERENCE: answered, topics.TRACKING: answered,
                topics.CONTROL_TERMS: answered, topics.NETWORK: answered}

    def _log_once(self, key: str, text: str) -> None:
        if key not in self._logged:
            self._logged.add(key)
            self.get_logger().warning(text + ' (logged once)')

    # ------------------------------------------------------------ per sample

    def _positions(self, msg: JointStateData) -> tuple[np.ndarray, np.ndarray | None] | None:
        """q (rad) and, if used and present, q_dot (rad/s) in controller joint order."""
        if msg.names != self._name_key:
            names = list(msg.names)
            try:
                idx = [names.index(j) for j in self.p.joint_names]
            except ValueError:
                self._counters['bad_joint_names'] += 1
                self._log_once('names', f'/joint_states names {names} lack some of '
                                        f'{list(self.p.joint_names)}; samples skipped')
                return None
            perm = None if idx == list(range(len(names))) else np.array(idx)
            self._name_key, self._perm = msg.names, perm
        perm = self._perm
        if len(msg.position) < len(msg.names):
            self._counters['bad_joint_names'] += 1
            self._log_once('poslen', 'a /joint_states sample has fewer positions than names; '
                                     'skipped')
            return None
        q = np.array(msg.position) if perm is None else np.array(msg.position)[perm]
        q_dot = None
        if self.p.velocity_source == 'message' and len(msg.velocity) == len(msg.names):
            q_dot = np.array(msg.velocity) if perm is None else np.array(msg.velocity)[perm]
        return q, q_dot

    def _on_state(self, raw: bytes) -> None:
        t_in = time.perf_counter_ns()
        if not self._active:
            return
        try:
            msg = self._dec_state.decode(raw)
        except MessageError as exc:
            self._counters['malformed_states'] += 1
            self._log_once('malformed', f'undecodable /joint_states sample ({exc}); skipped')
            return
        s_ns = msg.stamp_ns
        self._last_sample_ns = s_ns
        last = self._last_ns
        if last is not None:
            age = t_in - self._last_rx  # type: ignore[operator]
            if s_ns == last:
                # The driver re-sent sample k: same answer, no second law step. Not from a stale
                # state, though.
                if self._cached is not None and age <= self._timeout_ns:
                    self.cmd_pub.publish(self._cached)
                    self._counters['duplicates_reanswered'] += 1
                return
            if s_ns < last:
                if not (self._stale or age > self._timeout_ns):
                    self._counters['older_ignored'] += 1
                    return
                self.get_logger().info(
                    f'stamps went back from {last * 1e-9:.6f} s to {s_ns * 1e-9:.6f} s after a '
                    'stale period: driver restarted, new run (weights, filter, reference reset)')
                self._counters['new_runs'] += 1
                self._reset_run()
                self._last_sample_ns = s_ns
            elif age > self._timeout_ns and not self._stale:
                self._mark_stale(age)   # the watchdog had not seen the gap yet
        if self._use_sim_time:
            now_ns = self.get_clock().now().nanoseconds
            if now_ns - s_ns > self._timeout_ns:
                self._counters['stale_samples'] += 1
                self._log_once('simstale', f'sample stamped {s_ns * 1e-9:.6f} s is older than '
                               f'state_timeout behind /clock ({now_ns * 1e-9:.6f} s); skipped')
                return
        got = self._positions(msg)
        if got is None:
            return
        q, q_dot = got
        if not (np.isfinite(q).all() and (q_dot is None or np.isfinite(q_dot).all())):
            self._counters['nonfinite_states'] += 1
            self._log_once('nonfinite', f'non-finite state at {s_ns * 1e-9:.6f} s: q={q.tolist()}'
                           '; no command from it (counted in /diagnostics)')
            return
        if self._stale:
            self._stale = False
            self.get_logger().info(f'fresh state again at {s_ns * 1e-9:.6f} s')
        self._last_ns, self._last_rx = s_ns, t_in
        sp = self.manager.sample(s_ns, q)
        if sp is None:
            self._log_once('topic', 'reference=topic: no trajectory yet on '
                           f'{topics.TRAJECTORY}; no command until one is accepted')
            self._cached = None
            return
        out = self.loop.step(s_ns, q, sp, q_dot)         # sp is the law's Reference
        u = out.u
        if not np.isfinite(u).all():
            self._counters['nonfinite_outputs'] += 1
            self._log_once('nonfinite_u', f'non-finite control output {u.tolist()} at '
                           f'{s_ns * 1e-9:.6f} s; not published')
            self._cached = None
            return
        cmd = self._enc_cmd.encode(s_ns, (), (), u.tolist())
        # compute time: sample in -> command handed to the middleware (taken before publish: a
        # stall after it would count time in which the subscriber already has the command)
        t_cmd = time.perf_counter_ns()
        self.cmd_pub.publish(cmd)
        self._cached = cmd
        self._counters['samples_answered'] += 1
        full = self._enc_full.encode
        self.ref_pub.publish(full(s_ns, sp.q_d.tolist(), sp.q_d_dot.tolist(),
                                  sp.q_d_ddot.tolist()))
        self.trk_pub.publish(full(s_ns, out.e.tolist(), out.e_dot.tolist(), out.S.tolist()))
        self.terms_pub.publish(full(s_ns, out.nn.tolist(), out.feedback.tolist(),
                                    out.robust.tolist()))
        # velocity: sum_j phi_j(x), the same for every joint: ~0 means the Gaussians miss the
        # inputs.
        self.net_pub.publish(self._enc_net.encode(s_ns, out.w_norm.tolist(),
                                                  [float(out.phi.sum())] * self.n, ()))
        dt = t_cmd - t_in
        self._compute_ns[self._compute_count % _WINDOW] = dt
        self._compute_count += 1

    def _mark_stale(self, age_ns: int) -> None:
        self._stale = True
        self._counters['stale_events'] += 1
        self.get_logger().warning(
            f'state stale: no fresh /joint_states sample for {age_ns * 1e-9:.3f} s '
            f'(state_timeout {self.p.state_timeout} s); publishing nothing until one arrives')

    def _watchdog(self) -> None:
        if self._active and self._last_rx is not None and not self._stale:
            age = time.perf_counter_ns() - self._last_rx
            if age > self._timeout_ns:
                self._mark_stale(age)

    # ------------------------------------------------------------ trajectories

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            if not self._active:
                raise TrajectoryError('controller is not active')
            points = [TrajectoryPoint(stamp_to_ns(p.time_from_start), p.positions, p.velocities,
                                      p.accelerations, p.effort) for p in msg.points]
            spec = validate_trajectory(msg.joint_names, points, self.p.joint_names,
                                       start_ns=stamp_to_ns(msg.header.stamp),
                                       now_ns=self.manager.last_stamp_ns)
            self.manager.submit(spec)
        except TrajectoryError as exc:
            self._counters['rejected_trajectories'] += 1
            self.get_logger().warning(f'trajectory rejected: {exc}; keeping the active reference')
            return
        self._counters['accepted_trajectories'] += 1
        self.get_logger().info(
            f'trajectory accepted: {len(msg.points)} points, {spec.kind} interpolation, '
            f'ends {spec.times_ns[-1] * 1e-9:.3f} s after '
            + ('now' if spec.start_ns == 0 else f'{spec.start_ns * 1e-9:.6f} s'))

    # ------------------------------------------------------------ diagnostics

    def compute_stats_us(self) -> tuple[float, float]:
        """Median and max compute time (us, sample in -> command published) of this window."""
        k = min(self._compute_count, _WINDOW)
        if k == 0:
            return float('nan'), float('nan')
        w = self._compute_ns[:k]
        return float(np.median(w)) * 1e-3, float(w.max()) * 1e-3

    def _publish_diagnostics(self) -> None:
        if not self._pubs:
            return
        med, mx = self.compute_stats_us()
        if self._compute_count:
            self._compute_max_total = max(self._compute_max_total,
                                          int(self._compute_ns[:min(self._compute_count,
                                                                    _WINDOW)].max()))
        window = self._compute_count
        self._compute_count = 0
        st = DiagnosticStatus()
        st.name = f'{topics.CONTROLLER_NODE}: control loop'
        st.hardware_id = topics.CONTROLLER_NODE
        if not self._active:
            st.level, st.message = DiagnosticStatus.OK, 'inactive'
        elif self._final:
            st.level, st.message = DiagnosticStatus.OK, 'finished'
        elif self._stale or self._last_rx is None:
            st.level, st.message = DiagnosticStatus.WARN, 'waiting for fresh /joint_states'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'answering'
        traj = self.manager.active
        values = {
            'controller_type': self.p.controller_type,
            'reference': self.p.reference,
            'velocity_source': self.p.velocity_source,
            'active_trajectory': traj.kind if traj is not None else 'none',
            'window_samples': window,
            'compute_median_us': f'{med:.1f}',
            'compute_max_us': f'{mx:.1f}',
            'compute_max_us_total': f'{self._compute_max_total * 1e-3:.1f}',
            **self._counters,
            **{f'published {t}': n for t, n in self.published_counts().items()},
            # writer-side matches: who the answers are delivered to (the graph can list a
            # subscriber before its endpoint is matched, and until then it receives nothing)
            **{f'{MATCHED} {p.topic_name}': p.get_subscription_count() for p in self._pubs},
            'final': self._final,
        }
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def flush_on_exit(self, timeout: float = FLUSH_TIMEOUT_S) -> bool:
        """Stop answering, announce the published counts in a last /diagnostics status
        (``final`` True), and wait (<= ``timeout`` s) until every reliable subscriber (the
        recorder) acknowledged everything published. Without it, a controller
        stopped right after the driver finished dropped the last ~0.1 s of its topics from a bag
        whose recorder was behind (seen under load: 141 samples of /armature_current_cmd
        missing)."""
        self._active = False
        if not self._pubs:
            return True
        self._final = True
        self._publish_diagnostics()
        return not flush_publishers(self, self._pubs, timeout)

    @property
    def counters(self) -> dict[str, int]:
        """Event counts since start (also in /diagnostics)."""
        return dict(self._counters)


def main(argv: list[str] | None = None) -> int:
    """Run the node: ``tsmc controller [--ros-args ...]``; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    prog = 'tsmc controller'
    parser = argparse.ArgumentParser(
        prog=prog, description='TSMC / LSMC / PD controller node (tsmc_controller). Parameters '
        'via --ros-args -p name:=value or --params-file config/controller.yaml and '
        'config/<controller_type>.yaml.')
    if parse_node_args(parser, prog, argv) is None:
        return 2
    # Own SIGINT/SIGTERM handling (not rclpy's, which shuts the context down at once): the
    # publishers must outlive the signal long enough to deliver what is queued (flush_on_exit).
    init_rclpy(prog, argv)
    stop = StopFlag()
    node: ControllerNode | None = None
    try:
        try:
            node = ControllerNode()
        except (ParameterError, ParameterException) as exc:
            # ParameterException: rclpy's own, e.g. state_timeout:=abc (string for a double);
            # its message names the parameter.
            rclpy.logging.get_logger(topics.CONTROLLER_NODE).error(f'bad parameter: {exc}')
            return 2
        if node.p.autostart:
            if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                return 1
            if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                return 1
        executor = rclpy.experimental.EventsExecutor()
        executor.add_node(node)
        node.get_logger().info(set_realtime_priority(node.p.sched_priority))
        node.get_logger().info(freeze_gc(node.p.gc_freeze))
        node.get_logger().info(set_timer_slack(node.p.timer_slack_ns))
        node.get_logger().info(set_cpu_affinity(node.p.cpu_affinity))
        try:
            # spin_once in a loop, not spin(): EventsExecutor.spin() in rclpy 7.1.6 does not
            # return when SIGINT/SIGTERM shut the context down; spin_once raises then.
            while rclpy.ok() and not stop:
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown()
        node.flush_on_exit()
        return 0
    finally:
        teardown(None, node)


if __name__ == '__main__':
    sys.exit(main())
