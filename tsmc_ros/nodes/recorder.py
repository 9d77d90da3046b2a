"""``tsmc recorder`` / ``ros2 run tsmc_ros recorder``: record topics into a rosbag2 MCAP bag.

Subscriptions are ``raw=True``: the serialized CDR bytes are written as received (no
deserialize/serialize round trip). The intake (parameter ``intake``) is a *tap* by default: the
subscriptions belong to a hidden node (``_tsmc_recorder_tap``) that no executor spins, so a
message costs the recorder no executor callback; a timer (``tap_period``, 20 ms) takes what
each subscription's history holds (depth ``topics.DEPTH_REPAIR``), orders the batch by
reception time and writes it, log time = the middleware's reception stamp (kept increasing
along each topic). With ``intake: callbacks`` each message is one executor callback (log time =
the callback's clock), as before; ``tsmc bench`` measures both. A topic's MCAP channel is
created at its first message, when the publishers are known, with their offered QoS (as rosbag2
does on discovery); topics that never publish get a channel at close, so ``metadata.yaml`` and
the MCAP channels always agree.

When every subscription exists it prints exactly one line on stdout::

    tsmc_recorder: ready, recording <N> topics to <bag dir>

Drops are the middleware's message-lost events. Gaps in the ``/joint_states`` header stamps at
the nominal period are counted apart (``joint_states_gaps``; equal stamps, a lockstep re-publish,
are not gaps): a gap is a drop or a sample the driver never published (realtime mode skips the
samples a stall overran, and counts them in its own ``skipped_samples``), and the recorder
cannot tell which. Both go to ``/diagnostics`` (1 Hz) and into the bag metadata at close. Other nodes'
parameters are read once ``param_delay`` s after start and again at shutdown, through their
``list_parameters`` / ``get_parameters`` services with short timeouts, never on the message path.

SIGINT / SIGTERM: the backlog is drained (until every topic is settled: see ``Recorder.drain``),
subscriptions stop, the MCAP is finished (summary, footer) and ``metadata.yaml`` written; exit
code 0. Each stage prints a ``tsmc_recorder: closing: ...`` line, so that a runner can tell a
close at work from a hung one, and the closing line says how long the close took. A topic whose
completeness cannot be proven (a matched publisher delivered nothing and announced no count) is
reported "unverified", not as 0 lost. Killed outright, the recorder leaves every chunk it wrote
readable (``tsmc recover``).

Parameters (config/recorder.yaml): output, overwrite, topics, run_name, controller_type, seed,
metadata_json, split_size_mb, split_duration, compression, chunk_size, nominal_period,
param_delay, param_timeout, urdf, derive_tf (``/tf`` derived from ``/joint_states`` and
``/robot_description``, see tsmc_ros/io/tf.py), scheduling (``normal``, the default;
``idle``: every thread in SCHED_IDLE, so that the recorder takes only what a realtime 1 kHz loop
leaves of the cores, which ``tsmc experiment --mode realtime`` and the launch file's
``mode:=realtime`` choose; ``nice``: nice +10. Measured in docs/BENCHMARKS.md. Not in lockstep,
where the loop takes what the cores give and an idle recorder falls behind; the loss accounting
proves what it kept), intake, tap_period (s between the recorder's wakes, its one timer; stored
as the bag's ``recorder_tap_period``).
"""
from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from datetime import datetime
from operator import itemgetter
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

import tsmc_ros
from tsmc_ros.io.arm import DEFAULT_ARM, load_arm
from tsmc_ros import topics
from tsmc_ros.io.config import node_defaults
from tsmc_ros.io.bag import BagWriter, QosProfile, WriterOptions, header_stamp_ns
from tsmc_ros.errors import TsmcError
from tsmc_ros.io.loss import (CONTROLLER_STATE_TOPICS, SAMPLE_TOPICS, LossLedger, Stream,
                           summary_text)
from tsmc_ros.nodes.node_cli import (DEMOTIONS, StopFlag, demote, init_rclpy, message_class,
                                     parse_node_args)
from tsmc_ros.io.tf import TF, ArmTf, JointStatesToTf

READY_TEXT = 'tsmc_recorder: ready, recording {n} topics to {path}'
MATCHED_TEXT = 'tsmc_recorder: matched {topic} publishers={n}'
_ENUM = {HistoryPolicy: {HistoryPolicy.KEEP_LAST: 'keep_last', HistoryPolicy.KEEP_ALL: 'keep_all',
                         HistoryPolicy.SYSTEM_DEFAULT: 'system_default'},
         ReliabilityPolicy: {ReliabilityPolicy.RELIABLE: 'reliable',
                             ReliabilityPolicy.BEST_EFFORT: 'best_effort',
                             ReliabilityPolicy.SYSTEM_DEFAULT: 'system_default'},
         DurabilityPolicy: {DurabilityPolicy.VOLATILE: 'volatile',
                            DurabilityPolicy.TRANSIENT_LOCAL: 'transient_local',
                            DurabilityPolicy.SYSTEM_DEFAULT: 'system_default'},
         LivelinessPolicy: {LivelinessPolicy.AUTOMATIC: 'automatic',
                            LivelinessPolicy.MANUAL_BY_TOPIC: 'manual_by_topic',
                            LivelinessPolicy.SYSTEM_DEFAULT: 'system_default'}}
_INF = (9223372036, 854775807)
DRAIN_QUIET_S = 0.5      # after SIGINT/SIGTERM: a settled backlog is done once this passes quietly
# A topic whose matched publisher has not been heard from since the signal may still have a
# repair coming: a reader that was paused or descheduled misses what overflowed its transport
# buffers, and the writer resends it only after its next heartbeat (Fast DDS: every 3 s). Seen:
# a recorder paused while 600 messages went out got all of them 2.95 s after it resumed, so it
# waits this long after the signal for such a topic (a topic is settled sooner by a message
# sent after the signal, by a count its publisher announced and the bag holds, or by its
# publishers being gone).
DRAIN_REPAIR_S = 3.6
DRAIN_MAX_S = 10.0       # ... and the drain never takes longer than this
ANNOUNCED = 'published '        # /diagnostics key prefix: ``published <topic>`` = messages sent
# The parameters this node reads (their defaults: config/recorder.yaml).
PARAMETERS = ('output', 'overwrite', 'topics', 'run_name', 'controller_type', 'seed',
              'metadata_json', 'split_size_mb', 'split_duration', 'compression', 'chunk_size',
              'nominal_period', 'param_delay', 'param_timeout', 'arm', 'urdf', 'derive_tf',
              'scheduling', 'intake', 'tap_period')
INTAKES = ('tap', 'callbacks')
# tap_period's bound: a history (topics.DEPTH_REPAIR messages, 10 s at 1 kHz) must never fill
# between two takes, however long a stall
TAP_PERIOD_MAX_S = 1.0
_TWO = inspect.Signature([inspect.Parameter(n, inspect.Parameter.POSITIONAL_ONLY)
                          for n in ('msg', 'info')])


def _dur(d: Any) -> tuple[int, int]:
    ns = d.nanoseconds
    if ns >= 0x7FFFFFFFFFFFFFFF or ns == 0:
        # rmw reports "unspecified" as 0 and infinite as INT64_MAX; rosbag2 writes both as infinite
        return _INF
    return (ns // 10**9, ns % 10**9)


def qos_of(p: QoSProfile) -> QosProfile:
    """rclpy QoS -> the rosbag2 vocabulary of :class:`tsmc_ros.io.bag.QosProfile`."""
    return QosProfile(_ENUM[HistoryPolicy].get(p.history, 'unknown'), int(p.depth),
                      _ENUM[ReliabilityPolicy].get(p.reliability, 'unknown'),
                      _ENUM[DurabilityPolicy].get(p.durability, 'unknown'),
                      _dur(p.deadline), _dur(p.lifespan),
                      _ENUM[LivelinessPolicy].get(p.liveliness, 'unknown'),
                      _dur(p.liveliness_lease_duration), bool(p.avoid_ros_namespace_conventions))


def _param_value(v: Any) -> Any:
    t = v.type
    return {ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
            ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
            ParameterType.PARAMETER_STRING: lambda: v.string_value,
            ParameterType.PARAMETER_BYTE_ARRAY: lambda: [int(b) for b in v.byte_array_value],
            ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
            ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
            ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
            ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
            }.get(t, lambda: None)()


class Recorder(Node):
    """The recording node; :meth:`close` finishes the bag."""

    def __init__(self, output_override: str | None = None) -> None:
        super().__init__(topics.RECORDER_NODE)
        # every parameter and its default: config/recorder.yaml (their one home)
        dyn = ParameterDescriptor(dynamic_typing=True)
        for name, default in node_defaults(topics.RECORDER_NODE, PARAMETERS).items():
            if name == 'arm':
                default = default or DEFAULT_ARM
            self.declare_parameter(name, default, *((dyn,) if default == [] else ()))
        g = self.get_parameter
        out = output_override or g('output').value or \
            datetime.now().strftime('tsmc_%Y_%m_%d-%H_%M_%S')
        try:
            extra = json.loads(g('metadata_json').value) if g('metadata_json').value else {}
        except ValueError as exc:
            raise TsmcError(f'metadata_json is not JSON: {exc}') from exc
        if not isinstance(extra, dict):
            raise TsmcError('metadata_json must be a JSON object')
        self.scheduling = str(g('scheduling').value)
        if self.scheduling not in DEMOTIONS:
            raise TsmcError(f'scheduling must be one of {", ".join(DEMOTIONS)}, got '
                            f'{self.scheduling!r}')
        self.intake = str(g('intake').value)
        if self.intake not in INTAKES:
            raise TsmcError(f'intake must be one of {", ".join(INTAKES)}, got {self.intake!r}')
        self.tap_period = float(g('tap_period').value)
        if not 0.0 < self.tap_period <= TAP_PERIOD_MAX_S:
            raise TsmcError(f'tap_period must be in (0, {TAP_PERIOD_MAX_S:g}] s, got '
                            f'{self.tap_period:g}')
        self.period_ns = int(round(g('nominal_period').value * 1e9))
        self.param_timeout = float(g('param_timeout').value)
        names = list(g('topics').value or topics.PACKAGE_TOPICS)     # [] = all of the package's
        unknown = [t for t in names if t not in topics.PACKAGE_TOPICS]
        self.types: dict[str, str] = {t: topics.PACKAGE_TOPICS[t] for t in names
                                      if t in topics.PACKAGE_TOPICS}
        for t in unknown:   # other topics: the type comes from the graph
            types = dict(self.get_topic_names_and_types()).get(t)
            if not types:
                raise TsmcError(f'topic {t} is not a tsmc_ros topic and has no publisher yet, '
                                'so its type is unknown; start its publisher first')
            self.types[t] = types[0]
        # the URDF is read (and parsed) before the bag exists: a bad one leaves no file behind
        # (not when the viewer topics are recorded themselves, e.g. from a driver with tf2_msgs)
        urdf_text = _read_urdf(str(g('urdf').value), str(g('arm').value)) \
            if g('derive_tf').value and not (
            {'/tf', '/tf_static', '/robot_description'} & set(self.types)) else ''
        self.writer = BagWriter(Path(out), WriterOptions(
            compression=g('compression').value, chunk_size=int(g('chunk_size').value),
            split_size=int(g('split_size_mb').value * 1e6),
            split_duration=int(g('split_duration').value * 1e9),
            overwrite=bool(g('overwrite').value)))
        # /tf from /joint_states (no DDS node publishes it here), plus /robot_description
        self.tf = JointStatesToTf(self.writer, urdf_text, time.time_ns()) \
            if urdf_text and topics.JOINT_STATES in self.types else None
        self.meta: dict[str, Any] = {
            'controller_type': g('controller_type').value, 'run_name': g('run_name').value,
            'seed': int(g('seed').value), 'package_version': tsmc_ros.__version__,
            'recorder': 'tsmc_ros.nodes.recorder', 'recorder_intake': self.intake,
            'recorder_tap_period': self.tap_period, **extra}
        self.params: dict[str, dict[str, Any]] = {}
        self._pending: dict[str, dict[str, Any]] = {}
        self._param_deadline = 0.0
        self.lost = 0
        self.gaps = 0
        self.last_js = -1
        self.received: dict[str, int] = {t: 0 for t in self.types}
        self.last_source_ns: dict[str, int] = {t: -1 for t in self.types}  # sender's clock
        self.announced_topics: set[str] = set()   # some node announced its count (even 0)
        self.max_matched: dict[str, int] = {t: 0 for t in self.types}
        self.ledger = LossLedger(self.period_ns)
        self.subs: list[Any] = []
        self._intakes = [self._make_intake(t) for t in self.types]
        self._last_log = [0] * len(self.types)     # the tap: each topic's last log time
        # tap: the subscriptions' node is never spun (their callbacks never run); their
        # message-lost events move to this node, whose executor runs them
        self._tap = Node('_' + self.get_name() + '_tap', namespace=self.get_namespace(),
                         start_parameter_services=False, enable_rosout=False) \
            if self.intake == 'tap' else None
        for t, ty, intake in zip(self.types, self.types.values(), self._intakes):
            qos = self._subscription_qos(t)
            ev = SubscriptionEventCallbacks(message_lost=self._lost_cb(t))
            owner = self._tap or self
            sub = owner.create_subscription(message_class(ty, t), t, self._callback(intake),
                                            qos, raw=True, event_callbacks=ev)
            if self._tap is not None:
                for h in sub.event_handlers:
                    self._tap.remove_waitable(h)
                    self.add_waitable(h)
            self.subs.append(sub)
        # Publishers present now have an unrecorded past; one appearing later must be recorded
        # from its first message (its head counts as loss otherwise).
        self._known = {t: {bytes(p.endpoint_gid) for p in self.get_publishers_info_by_topic(t)}
                       for t in self.types}
        self.diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self._param_timer = self.create_timer(max(0.05, g('param_delay').value),
                                              self._early_params)
        # Matched publishers per topic, printed when they change (MATCHED_TEXT): the experiment
        # starts the driver only once the recorder is matched to every controller topic, since
        # graph discovery can run ahead of endpoint matching by a second here.
        self.matched: dict[str, int] = {t: 0 for t in self.types}
        # One timer (tap_period): the tap, the match check and the parameter reader. A wake
        # costs the recorder ~0.2 ms of CPU here, more than the messages it then takes (at 7
        # topics x 1 kHz: three timers of their own at 10, 20 and 50 ms 16.6 % of a core, one
        # at 10 ms 15.1 %, at 20 ms 12.8 %, at 40 ms 10.1 %; 40 ms batches raised the misses of a
        # realtime loop beside it, 20 ms ones did not move them: docs/BENCHMARKS.md).
        self.create_timer(self.tap_period, self._tick)
        self.t_start = time.monotonic()

    def _tick(self) -> None:
        """The recorder's one timer (``tap_period``): the tap, then the housekeeping."""
        if self._tap is not None:
            self.take()
        self._check_matched()
        if self._pending:
            self._param_step()

    def _check_matched(self) -> None:
        for t, sub in zip(self.types, self.subs):
            if sub is None:
                continue
            n = sub.get_publisher_count()
            if n != self.matched[t]:
                self.matched[t] = n
                self.max_matched[t] = max(self.max_matched[t], n)
                print(MATCHED_TEXT.format(topic=t, n=n), flush=True)
                if n > 1 and t != topics.DIAGNOSTICS:
                    self.ledger.ambiguous(t)

    # -- QoS -------------------------------------------------------------------------------
    def _subscription_qos(self, topic: str) -> QoSProfile:
        """Reliable/volatile unless publishers already visible all offer something else."""
        pubs = self.get_publishers_info_by_topic(topic)
        rel = ReliabilityPolicy.RELIABLE
        dur = DurabilityPolicy.VOLATILE
        if pubs:
            if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs):
                rel = ReliabilityPolicy.BEST_EFFORT
            if all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs):
                dur = DurabilityPolicy.TRANSIENT_LOCAL
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topics.DEPTH_REPAIR,
                          reliability=rel, durability=dur)

    def _offered(self, topic: str) -> list[QosProfile]:
        return [qos_of(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)
                if p.node_name != self.get_name()]

    # -- messages ---------------------------------------------------------------------------
    def _make_intake(self, topic: str) -> Any:
        """``intake(log_times, datas, infos)``: account for a run of messages of ``topic`` (in
        arrival order) and return what to write, ``(log_time, topic, data)`` in that order
        (/tf after each /joint_states). One call per topic and batch (the tap) or per message
        (callbacks): the per-message work is what the recorder's CPU goes into at 1 kHz."""
        w = self.writer
        is_js = topic == topics.JOINT_STATES
        is_diag = topic == topics.DIAGNOSTICS
        sample = topic in SAMPLE_TOPICS
        received = self.received
        types = self.types
        tf_of = self.tf.tf_of if is_js and self.tf is not None else None
        ledger = self.ledger
        last_source = self.last_source_ns
        period = self.period_ns

        def intake(times: list[int], datas: list[bytes], infos: list[dict[str, Any]]
                   ) -> list[tuple[int, str, bytes]]:
            if topic not in w.topics:
                w.add_topic(topic, types[topic], self._offered(topic))
            received[topic] += len(datas)
            last_source[topic] = infos[-1]['source_timestamp']
            out = [(t, topic, d) for t, d in zip(times, datas)]
            if is_diag:
                for d, info in zip(datas, infos):
                    self._on_diagnostics(d, info['publication_sequence_number'])
                return out
            for new in ledger.messages(topic, [i['publication_sequence_number'] for i in infos]):
                self._label(new)
            if not sample:
                return out
            stamps = list(map(header_stamp_ns, datas))
            ledger.stamps(topic, stamps)
            if not is_js:
                return out
            last = self.last_js
            for s in stamps:
                if s > last:
                    if last >= 0:
                        missing = round((s - last) / period) - 1
                        if missing > 0:
                            self.gaps += missing
                    last = s
            self.last_js = last
            if tf_of is None:
                return out
            both = []
            for e in out:
                both.append(e)
                tf = tf_of(e[2])
                if tf is not None:
                    both.append((e[0], TF, tf))
            return both
        return intake

    def _callback(self, intake: Any) -> Any:
        """The executor callback of ``intake: callbacks`` (never called in a tap)."""
        write = self.writer.write_many

        def cb(*args: Any) -> None:
            # (msg, info): rclpy's EventsExecutor (7.1.x) hands a message-info callback one
            # (msg, info) tuple, the other executors two arguments.
            data, info = args[0] if len(args) == 1 else args
            write(intake([time.time_ns()], [data], [info]))
        cb.__signature__ = _TWO     # type: ignore[attr-defined]  # rclpy: pass message info
        return cb

    def take(self) -> int:
        """The tap: take every message the subscriptions hold, write them in reception order
        (a stable sort: each topic keeps its own order); the number taken."""
        batch: list[tuple[int, str, bytes]] = []
        last = self._last_log
        taken = 0
        for i, sub in enumerate(self.subs):
            if sub is None:
                continue
            h, ty, t_last = sub.handle, sub.msg_type, last[i]
            times: list[int] = []
            datas: list[bytes] = []
            infos: list[dict[str, Any]] = []
            with h:
                while (r := h.take_message(ty, True)) is not None:
                    # a repaired message is delivered in order but stamped when it came,
                    # after its successors: the log time stays increasing along the topic
                    t = r[1]['received_timestamp'] or time.time_ns()
                    t_last = t if t > t_last else t_last + 1
                    times.append(t_last)
                    datas.append(r[0])
                    infos.append(r[1])
            last[i] = t_last
            if datas:
                taken += len(datas)
                batch += self._intakes[i](times, datas, infos)
        if len(batch) > 1:
            batch.sort(key=itemgetter(0))     # the log time (stable: each topic in its order)
        self.writer.write_many(batch)
        return taken

    def _destroy(self, i: int) -> None:
        """Stop subscription ``i``, after writing what its history still holds (a tap)."""
        sub = self.subs[i]
        if sub is None:
            return
        if self._tap is not None:
            self.take()
            for h in sub.event_handlers:    # back home, where destroy_subscription looks
                self.remove_waitable(h)
                self._tap.add_waitable(h)
            self._tap.destroy_subscription(sub)
        else:
            self.destroy_subscription(sub)
        self.subs[i] = None

    def _label(self, stream: Stream) -> None:
        """A new publisher stream: which node, and was it there before recording began?"""
        pubs = self.get_publishers_info_by_topic(stream.topic)
        gids = {bytes(p.endpoint_gid) for p in pubs}
        new = [p for p in pubs if bytes(p.endpoint_gid) not in self._known[stream.topic]]
        stream.late_join = bool(gids) and not new
        cand = new or pubs
        if len({p.node_name for p in cand}) == 1:
            stream.publisher = cand[0].node_name

    def _on_diagnostics(self, data: bytes, seq: int) -> None:
        """/diagnostics (1 Hz per node): one stream per status name; ``published <topic>``
        values are the publisher's announcement of what it sent."""
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, DiagnosticArray)
        except Exception:  # noqa: BLE001  (a foreign or broken message is recorded, not parsed)
            return
        if not msg.status:
            return
        name = msg.status[0].name
        node = name.split(':')[0].strip()
        new = self.ledger.message(topics.DIAGNOSTICS, seq, key=name)
        if new is not None:
            self._label(new)
            new.publisher = node
        counts: dict[str, int] = {}
        for st in msg.status:
            for kv in st.values:
                if kv.key.startswith(ANNOUNCED) and kv.key[len(ANNOUNCED):] in self.types:
                    try:
                        counts[kv.key[len(ANNOUNCED):]] = int(kv.value)
                    except ValueError:
                        pass
        if counts:
            self.announced_topics.update(counts)
            self.ledger.announce(node, counts)

    def _lost_cb(self, topic: str) -> Any:
        def on_lost(info: Any) -> None:
            n = int(info.total_count_change)
            self.lost += n
            self.ledger.middleware_lost(topic, n)
        return on_lost

    @property
    def drops(self) -> int:
        """Messages lost so far by the cheap measures (sequence holes and heads, announced
        tails, middleware events); :meth:`loss_report` adds the stamp evidence."""
        r = 0
        for (t, _), lst in self.ledger.streams.items():
            if t not in self.ledger.unchecked:
                r += sum(s.lost for s in lst)
        return max(r, self.lost)

    def loss_report(self) -> dict[str, Any]:
        return self.ledger.report(list(self.types))

    def _publish_diagnostics(self) -> None:
        if not self.context.ok():
            return
        st = DiagnosticStatus(name=f'{self.get_name()}: recording',
                              hardware_id=str(self.writer.path))
        st.level = DiagnosticStatus.OK if self.drops == 0 else DiagnosticStatus.WARN
        st.message = f'{self.writer.message_count} messages, {self.drops} drops'
        kv = {'messages': self.writer.message_count, 'message_lost_events': self.lost,
              'joint_states_gaps': self.gaps, 'bytes': self.writer.bytes_written(),
              'files': len(self.writer.files)}
        kv.update({f'count {t}': n for t, n in self.received.items()})
        st.values = [KeyValue(key=k, value=str(v)) for k, v in kv.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag.publish(msg)

    # -- parameters of the other nodes ------------------------------------------------------
    def _early_params(self) -> None:
        self._param_timer.cancel()
        self.collect_parameters(None)

    def collect_parameters(self, executor: Any, timeout: float | None = None) -> None:
        """Read every other node's parameters (list_parameters, then get_parameters).

        A small state machine stepped by the recorder's timer, so nothing blocks the message
        path: a new service client is only usable once discovery matched it. With ``executor``
        (at shutdown) spin it until done or ``param_timeout`` elapsed."""
        timeout = self.param_timeout if timeout is None else timeout
        for name, ns in self.get_node_names_and_namespaces():
            full = ns.rstrip('/') + '/' + name
            if name == self.get_name() or name.startswith('_') or full in self._pending:
                continue
            self._pending[full] = {'stage': 'list', 'client': self.create_client(
                ListParameters, f'{full}/list_parameters')}
        self._param_deadline = time.monotonic() + timeout
        if executor is not None:
            while self._pending and time.monotonic() < self._param_deadline:
                executor.spin_once(timeout_sec=0.02)
            self._param_step()

    def _param_step(self) -> None:
        expired = time.monotonic() >= self._param_deadline
        for full, st in list(self._pending.items()):
            c = st['client']
            if st['stage'] in ('list', 'get') and c.service_is_ready():
                req = ListParameters.Request() if st['stage'] == 'list' else \
                    GetParameters.Request(names=st['names'])
                st['future'] = c.call_async(req)
                st['stage'] += 'ing'
            elif st['stage'] in ('listing', 'geting') and st['future'].done():
                res = st['future'].result()
                self.destroy_client(c)
                if res is None:
                    del self._pending[full]
                elif st['stage'] == 'listing':
                    st.update(stage='get', names=list(res.result.names),
                              client=self.create_client(GetParameters,
                                                        f'{full}/get_parameters'))
                else:
                    self.params[full] = {n: _param_value(v)
                                         for n, v in zip(st['names'], res.values)}
                    del self._pending[full]
                continue
            if expired and full in self._pending:
                self.destroy_client(st['client'])
                del self._pending[full]

    # -- close ------------------------------------------------------------------------------
    def unsettled(self, t_signal_ns: int) -> list[str]:
        """Topics that may still receive messages sent before the signal (``t_signal_ns``,
        wall clock): a publisher is matched, nothing it sent after the signal has arrived, and
        no count it announced proves the bag already complete."""
        out = []
        for t, sub in zip(self.types, self.subs):
            own = 1 if t == topics.DIAGNOSTICS else 0    # our own status writer is matched too
            if sub is None or sub.get_publisher_count() <= own:
                continue                     # no writer left: nothing more can come
            if self.last_source_ns[t] >= t_signal_ns:
                continue                     # in-order delivery: everything earlier is in
            streams = [st for (tt, _), lst in self.ledger.streams.items() if tt == t
                       for st in lst[-1:]]
            if streams and all(0 < st.announced <= st.last for st in streams) and not any(
                    tt == t for tt, _ in self.ledger.unseen_announced):
                continue                     # all its publishers announced, all received
            out.append(t)
        return out

    def unverified(self) -> list[str]:
        """Topics whose completeness the recorder cannot prove: a publisher was matched but
        delivered nothing and no node announced a count for it (the sequence and stamp checks
        need at least one message; a 0 there would be a guess)."""
        return [t for t in self.types if self.max_matched[t] > 0 and self.received[t] == 0
                and t not in self.announced_topics]

    def drain(self, executor: Any, t_signal_ns: int) -> None:
        """After the signal: spin until the backlog is in (see :data:`DRAIN_REPAIR_S`)."""
        t0 = time.monotonic()
        before, t_quiet = -1, t0 + DRAIN_QUIET_S
        said = False
        while (now := time.monotonic()) < t0 + DRAIN_MAX_S:
            if self.writer.message_count != before:
                before, t_quiet = self.writer.message_count, now + DRAIN_QUIET_S
            if now >= t_quiet:
                if now >= t0 + DRAIN_REPAIR_S:
                    break
                waiting = self.unsettled(t_signal_ns)
                if not waiting:
                    break
                if not said:
                    print(f'tsmc_recorder: closing: waiting up to {DRAIN_REPAIR_S:g} s for a '
                          f'possible repair on {", ".join(waiting)} (a publisher is matched and '
                          'nothing it sent after the signal has arrived)', flush=True)
                    said = True
            executor.spin_once(timeout_sec=0.02)

    def stop_subscriptions(self, executor: Any = None, timeout: float = 1.0) -> None:
        """Stop recording in causal order: first the controller's answers, then /joint_states
        once it has caught up with the last answered sample, then the rest once /clock and the
        ground truth have caught up with /joint_states (each wait <= ``timeout`` s, only with
        ``executor``). Stopped all at once, a reader a few samples behind another would make
        the stamp evidence (tsmc_ros.io.loss) count the samples still in flight as missing."""
        st = self.ledger._stamps
        stages = [(topics.CURRENT_CMD, *CONTROLLER_STATE_TOPICS), (topics.JOINT_STATES,)]
        for stage in stages:
            for t in stage:
                if t in self.types:
                    self._destroy(list(self.types).index(t))
            if executor is None:
                continue
            if stage[0] == topics.CURRENT_CMD:
                goal = max(st[t].last for t in stage)
                behind = (topics.JOINT_STATES,)
            else:
                goal = st[topics.JOINT_STATES].last - 1
                behind = (topics.CLOCK, topics.GROUND_TRUTH)
            end = time.monotonic() + timeout
            while (any(0 <= st[t].last < goal for t in behind if t in self.types)
                   and time.monotonic() < end):
                executor.spin_once(timeout_sec=0.01)
        for i in range(len(self.subs)):
            self._destroy(i)
        self.subs = []

    def destroy_node(self) -> None:
        """The tap's node too."""
        if self._tap is not None:
            self._tap.destroy_node()
            self._tap = None
        super().destroy_node()

    def close(self) -> None:
        """Write the metadata and finish the bag."""
        for t, ty in self.types.items():   # topics without messages still get a channel
            if t not in self.writer.topics:
                self.writer.add_topic(t, ty, self._offered(t))
        self.report = self.loss_report()
        self.total_lost = sum(r['lost'] for r in self.report.values())
        self.unverified_topics = self.unverified()
        for t, r in self.report.items():
            r['verified'] = t not in self.unverified_topics
        self.meta.update({
            'parameters': self.params,
            'drops': {'total': self.total_lost, 'message_lost_events': self.lost,
                      'joint_states_gaps': self.gaps,
                      # matched publisher, nothing delivered, no count announced: not a proven 0
                      'unverified_topics': self.unverified_topics,
                      'lost_topics': {t: r['lost'] for t, r in self.report.items() if r['lost']}},
            'loss': self.report,
            'received': self.received,
            'tf': {'written': self.tf.written, 'errors': self.tf.errors} if self.tf else {},
            'recorded_seconds_wall': round(time.monotonic() - self.t_start, 3),
        })
        self.writer.set_custom(self.meta)
        self.writer.close()


def _read_urdf(urdf: str, arm: str = DEFAULT_ARM) -> str:
    """The URDF text for /robot_description and /tf ('' = the arm's), checked."""
    path = Path(urdf).expanduser() if urdf else load_arm(arm).urdf   # ParameterError: a TsmcError
    try:
        text = path.read_text()
    except OSError as exc:
        raise TsmcError(f'urdf: cannot read {path}: {exc}') from exc
    ArmTf(text)                        # ParameterError (a TsmcError) naming what is wrong
    return text


def main(argv: list[str] | None = None) -> int:
    """``tsmc recorder [--output DIR] [--overwrite] [--ros-args ...]``."""
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog='tsmc recorder', description=__doc__.split('\n')[0])
    ap.add_argument('--output', '-o', help='bag directory (overrides the output parameter)')
    args = parse_node_args(ap, 'tsmc recorder', argv)
    if args is None:
        return 2
    init_rclpy('tsmc recorder', argv)
    stop = StopFlag()
    node = None
    rc = 0
    t_signal = float('nan')
    executor = EventsExecutor()
    try:
        try:
            node = Recorder(args.output)
        except (TsmcError, ParameterException) as exc:
            # bad input (a value, a type: rclpy's ParameterException names the parameter):
            # exit 2 like every other node, and no bag was started
            print(f'tsmc recorder: bad parameter: {exc}', file=sys.stderr)
            return 2
        executor.add_node(node)
        # every thread exists now (the middleware's too); later ones inherit the class
        sched = demote(node.scheduling)
        node.meta['recorder_scheduling'] = sched
        print(f'tsmc_recorder: {sched}', flush=True)
        print(READY_TEXT.format(n=len(node.types), path=node.writer.path), flush=True)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        # Drain what the middleware holds or is still delivering, then stop taking new
        # messages. One empty 20 ms spin is not the end of a backlog: a process that was
        # descheduled or paused when the signal came wakes with its readers not yet filled,
        # and what overflowed them comes back only with a writer's repair (Recorder.drain).
        # Each stage is announced on stdout: a runner waiting for the close sees progress.
        t_signal = time.monotonic()
        print('tsmc_recorder: closing: draining the backlog', flush=True)
        node.drain(executor, time.time_ns())
        print('tsmc_recorder: closing: stopping subscriptions', flush=True)
        node.stop_subscriptions(executor)
        print('tsmc_recorder: closing: reading node parameters', flush=True)
        node.collect_parameters(executor)
    except TsmcError as exc:
        print(f'tsmc recorder: error: {exc}', file=sys.stderr)
        rc = 1
    finally:
        if node is not None:
            try:
                print(f'tsmc_recorder: closing: loss accounting and the bag index of '
                      f'{node.writer.message_count} messages', flush=True)
                node.close()
                lost = summary_text(node.report)
                unv = node.unverified_topics
                print(f'tsmc_recorder: closed {node.writer.path}: {node.writer.message_count} '
                      f'messages, {node.total_lost} drops, {node.gaps} stamp gaps'
                      + (f'; LOST {lost}' if lost else '')
                      + (f'; unverified {", ".join(unv)} (a matched publisher delivered '
                         'nothing and announced no count)' if unv else '')
                      + f'; close took {time.monotonic() - t_signal:.2f} s', flush=True)
            except TsmcError as exc:
                print(f'tsmc recorder: error closing the bag: {exc}', file=sys.stderr)
                rc = 1
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
    return rc


if __name__ == '__main__':
    sys.exit(main())
