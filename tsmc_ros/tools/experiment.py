"""``tsmc experiment``: the paper's Section IV experiment in simulation, end to end.

For each controller (tsmc, pd, lsmc by default) it runs the scenario q(0) = 0 with the paper's
sinusoids at 1 kHz for ``--duration`` s of sim time, records a bag, and then computes the
Table I indices and the figures of Figs. 3-9.

Backends:

* ``ros`` (default): the real nodes, each in its own process (sim_driver, controller, recorder)
  over loopback DDS, lockstep by default (``--mode realtime`` available).
* ``composed``: driver and controller in one process on one executor (lower latency), recorder
  in its own process.
* ``inprocess``: the same plant and controller objects in a plain loop, no ROS; writes the same
  bag layout (for fast sweeps).

Every process started here gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the run's own
``ROS_DOMAIN_ID``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tsmc_ros import __version__, topics
from tsmc_ros.tools.campaign.resolve import controller_overrides, parse_sets
from tsmc_ros.tools.campaign.resolve import plant_overrides as plant_set
from tsmc_ros.io.arm import load_arm
from tsmc_ros.io.config import node_defaults, unflatten, use_package_dds_profile
from tsmc_ros.core.controllers import CONTROLLER_TYPES
from tsmc_ros.errors import NodeStartError, ParameterError, SpecError, TsmcError
from tsmc_ros.tools import procs
from tsmc_ros.tools.procs import Child, ros_env

DEFAULT_DURATION = 8 * np.pi          # s: two periods of the slowest reference sinusoid (0.5 rad/s)
RECORDER_READY = 'tsmc_recorder: ready'  # printed by tsmc_ros.nodes.recorder once subscribed
# Controller topics the recorder must be matched to before the driver publishes sample 0.
CONTROLLER_TOPICS = (topics.CURRENT_CMD, topics.REFERENCE, topics.TRACKING,
                     topics.CONTROL_TERMS, topics.NETWORK)
BACKENDS = ('ros', 'composed', 'inprocess')

# Robustness scenarios: plant parameter overrides.
SCENARIOS: tuple[str, ...] = ('nominal', 'payload', 'disturbance', 'kt_error', 'encoder_noise')


def scenario_overrides(name: str, arm: str = '') -> dict[str, Any]:
    """Plant parameters of a robustness scenario, for ``arm`` (default: the configured arm):
    payload 0.5 kg at the tool; a 2 N m pulse on joint 2 at t = 10 s for 0.5 s; every torque
    constant 20 % below the arm's (the controller's model is not told); encoder noise of one
    count of 1.3e-4 rad."""
    if name not in SCENARIOS:
        raise SpecError(f'--scenario {name!r}: one of {", ".join(SCENARIOS)}')
    a = load_arm(arm)                        # '' = the default arm
    if name == 'payload':
        return {'payload_mass': 0.5}
    if name == 'disturbance':
        amp = [0.0] * a.n
        amp[1] = 2.0
        return {'disturbance_type': 'pulse', 'disturbance_amplitude': amp,
                'disturbance_start': 10.0, 'disturbance_duration': 0.5}
    if name == 'kt_error':
        return {'torque_constant': [0.8 * k for k in a.drive['torque_constant']]}
    if name == 'encoder_noise':
        return {'encoder_noise': 1.3e-4}
    return {}


def start(name: str, args: list[str], env: dict[str, str], log_dir: Path) -> Child:
    """Child ``name`` of the run, its log ``log_dir/<name>.log``."""
    return procs.start(name, args, env, log_dir / f'{name}.log')


def _ros_args(params: dict[str, Any]) -> list[str]:
    out: list[str] = []
    for k, v in params.items():
        if isinstance(v, bool):
            val = 'true' if v else 'false'
        elif isinstance(v, (list, tuple)):
            val = '[' + ','.join(_scalar(x) for x in v) + ']'
        else:
            val = _scalar(v)
        out += ['-p', f'{k}:={val}']
    return out


def _scalar(v: Any) -> str:
    if isinstance(v, str):           # YAML single-quoted: JSON and paths stay strings
        return "'" + v.replace("'", "''") + "'"
    if isinstance(v, float):
        return repr(float(v))
    return str(v)


@dataclass
class RunResult:
    controller: str
    bag: Path
    wall_time: float
    sim_time: float
    diagnostics: dict[str, str] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float('nan')


class DiagnosticsMonitor:
    """Follows the driver's /diagnostics (1 Hz) for progress; one rclpy context per run."""

    def __init__(self, env: dict[str, str]) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context

        # This process is a DDS participant too: same loopback-only discovery as its children.
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        use_package_dds_profile()
        self.ctx = Context()
        # rclpy's own SIGINT handler would shut this context down and swallow a Ctrl-C, so the
        # run loop saw children exiting instead of an interrupt: keep Python's KeyboardInterrupt
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(context=self.ctx, domain_id=int(env['ROS_DOMAIN_ID']),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('tsmc_experiment_monitor', context=self.ctx)
        self.values: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 10)
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.ctx)   # 1 Hz traffic: any executor will do
        self.ex.add_node(self.node)

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name.startswith(topics.DRIVER_NODE):
                self.values = {kv.key: kv.value for kv in st.values}

    def spin(self, seconds: float) -> None:
        self.ex.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        import rclpy
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _wait_for_line(proc: Child, text: str, timeout: float) -> None:
    if procs.wait_for_text(proc, text, timeout):
        return
    if proc.returncode is not None:
        raise NodeStartError(f'{proc.name} exited with code {proc.popen.returncode} before '
                             f'it was ready; its log ({proc.log_path}):\n{proc.tail(15)}')
    raise NodeStartError(f'{proc.name} not ready after {timeout:.0f} s (waited for "{text}"); '
                         f'its log ({proc.log_path}):\n{proc.tail(15)}')


def _wait_for_matched(rec: Child, names: tuple[str, ...], timeout: float,
                      others: list[Child]) -> None:
    """Wait until the recorder printed a matched publisher for every topic in ``names``."""
    end = time.monotonic() + timeout
    missing = list(names)
    while time.monotonic() < end:
        text = rec.text()
        missing = [t for t in names if f'matched {t} publishers=' not in text]
        if not missing:
            return
        for p in (rec, *others):
            if not p.alive():
                raise NodeStartError(f'{p.name} exited with code {p.popen.returncode} during '
                                     f'start-up; its log ({p.log_path}):\n{p.tail(15)}')
        time.sleep(0.02)
    raise NodeStartError(f'the recorder did not match publishers of {missing} within '
                         f'{timeout:.0f} s; controller or DDS discovery failed. Recorder log '
                         f'({rec.log_path}):\n{rec.tail(15)}')


# How long a stopping child may show no progress before it is killed (procs.Child.stop).
CLOSE_IDLE_S = 15.0


def run_ros(controller: str, args: argparse.Namespace, bag: Path, plant_overrides: dict[str, Any],
            env: dict[str, str]) -> RunResult:
    """One controller over real ROS processes; returns when the driver has finished."""
    log_dir = args.out / 'logs' / bag.name
    meta = {'scenario': args.scenario, 'backend': args.backend, 'mode': args.mode,
            'duration': args.duration, 'overrides': args.overrides}
    children: list[Child] = []
    arm = str(plant_overrides.get('arm') or '')
    urdf = str(plant_overrides.get('urdf') or (load_arm(arm).urdf if arm else ''))
    # the controller takes the arm (joint names, reference, designs) from the same parameter
    arm_params = {k: plant_overrides[k] for k in ('arm', 'joint_names') if k in plant_overrides}
    from tsmc_ros.nodes.node_cli import recorder_scheduling   # (rclpy: imported when run)
    try:
        rec = start('recorder', ['recorder', '--ros-args', *_ros_args({
            'output': str(bag), 'overwrite': True, 'run_name': controller,
            'controller_type': controller, 'seed': args.seed,
            'scheduling': recorder_scheduling(args.mode),
            'metadata_json': json.dumps(meta), **({'urdf': urdf} if urdf else {})})],
            env, log_dir)
        children.append(rec)
        _wait_for_line(rec, RECORDER_READY, args.startup_timeout)
        driver_params = {'mode': args.mode, 'duration': float(args.duration), 'seed': args.seed,
                         'wait_for_subscribers': 2, 'wait_for_recorder': True,
                         # its recorder is waited for by name above: no discovery grace needed
                         'discovery_wait': 0.0,
                         **plant_overrides}
        # no --params-file: the node reads config/<type>.yaml itself, with the arm's design of
        # the law over it (a params file would override that design)
        ctrl_args = ['--ros-args',
                     *_ros_args({'controller_type': controller, **arm_params,
                                 **controller_overrides(controller, args.overrides)})]
        if args.backend == 'composed':
            drv = start('composed', ['composed', '--controller-args', *ctrl_args,
                                     '--driver-args', '--ros-args',
                                     *_ros_args(driver_params)], env, log_dir)
            children.append(drv)
            # composed: the driver waits for the recorder's matched /joint_states reader; the
            # controller's writers live in the same participant, matched in the same exchange.
            _wait_for_matched(rec, CONTROLLER_TOPICS, args.startup_timeout, [drv])
        else:
            ctrl = start('controller', ['controller', *ctrl_args], env, log_dir)
            children.append(ctrl)
            _wait_for_matched(rec, CONTROLLER_TOPICS, args.startup_timeout, [ctrl])
            drv = start('sim_driver', ['sim-driver', '--ros-args', *_ros_args(driver_params)],
                        env, log_dir)
            children.append(drv)
        t0 = time.monotonic()
        last_report = t0
        deadline = t0 + args.run_timeout
        monitor = DiagnosticsMonitor(env)
        while drv.alive():
            monitor.spin(0.05)
            for p in children:
                if p is not drv and not p.alive():
                    raise NodeStartError(f'{p.name} died (exit code {p.popen.returncode}) during '
                                         f'the {controller} run; its log ({p.log_path}):\n'
                                         f'{p.tail(15)}')
            if time.monotonic() > deadline:
                raise NodeStartError(f'{controller} run did not finish within '
                                     f'{args.run_timeout:.0f} s; driver log:\n{drv.tail(15)}')
            if time.monotonic() - last_report > 5.0:
                last_report = time.monotonic()
                sim = float(monitor.values.get('sim_time', 'nan'))
                print(f'  {controller}: t = {sim:6.2f} / {args.duration:.2f} s sim, '
                      f'{last_report - t0:5.0f} s wall, '
                      f'{monitor.values.get("achieved_rate_hz", "?")} steps/s', flush=True)
        monitor.close()
        wall = time.monotonic() - t0
        if drv.popen.returncode != 0:
            raise NodeStartError(f'{drv.name} exited with code {drv.popen.returncode}; its log '
                                 f'({drv.log_path}):\n{drv.tail(15)}')
        time.sleep(0.3)          # let the recorder take the last messages off the wire
    finally:
        for p in reversed(children):
            # 15 s without progress (output or CPU work), not 15 s in all: a recorder
            # finishing a long bag is never killed while it works
            rc = p.stop(signal.SIGINT, CLOSE_IDLE_S)
            if p.killed:
                print(f'warning: {p.name} made no progress for {CLOSE_IDLE_S:g} s after SIGINT '
                      f'and was killed; log {p.log_path}'
                      + (f'; `tsmc recover {bag}` salvages the bag' if p.name == 'recorder'
                         else ''), file=sys.stderr)
            elif rc not in (0, -signal.SIGINT) and p.name == 'recorder':
                print(f'warning: recorder exited with {rc}; log {p.log_path}', file=sys.stderr)
    return RunResult(controller, bag, wall, float(args.duration))


def run_inprocess(controller: str, args: argparse.Namespace, bag: Path,
                  plant_overrides: dict[str, Any]) -> RunResult:
    from sim_driver.plant import PlantParams
    from tsmc_ros.tools import inprocess

    base = node_defaults(topics.DRIVER_NODE)
    base.update(plant_overrides)
    pp = PlantParams.from_dict(base)
    t0 = time.monotonic()
    data = inprocess.run(controller, args.duration, plant_params=pp, seed=args.seed,
                         controller_params=unflatten(controller_overrides(controller,
                                                                          args.overrides)))
    wall = time.monotonic() - t0
    inprocess.write_bag(bag, data, {'run_name': controller, 'controller_type': controller,
                              'seed': args.seed, 'backend': 'inprocess',
                              'scenario': args.scenario, 'duration': args.duration,
                              'overrides': args.overrides},
                       joint_names=pp.joint_names, urdf=pp.urdf_path)
    return RunResult(controller, bag, wall, float(args.duration))


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='tsmc experiment', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out', type=Path, default=Path('results'), help='output directory')
    ap.add_argument('--controllers', default='tsmc,pd,lsmc',
                    help='comma-separated subset of tsmc,pd,lsmc (default: all three)')
    ap.add_argument('--duration', type=float, default=DEFAULT_DURATION,
                    help=f'sim seconds per controller (default {DEFAULT_DURATION:.2f} = 8 pi)')
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--backend', choices=BACKENDS, default='ros')
    ap.add_argument('--scenario', choices=SCENARIOS, default='nominal',
                    help='plant variation (robustness scenarios)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID for the run (default: $ROS_DOMAIN_ID or from the pid)')
    ap.add_argument('--startup-timeout', type=float, default=60.0)
    ap.add_argument('--run-timeout', type=float, default=1800.0)
    ap.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter, repeatable: controller.rbf.width=2.0 (keys of '
                         'config/<type>.yaml), plant.payload_mass=0.5 (config/sim_driver.yaml); '
                         'as in a campaign spec, recorded in the bag metadata')
    args = ap.parse_args(argv)
    ctrls = [c.strip() for c in args.controllers.split(',') if c.strip()]
    bad = [c for c in ctrls if c not in CONTROLLER_TYPES]
    if bad or not ctrls:
        ap.error(f'--controllers: unknown {bad}; choose from {",".join(CONTROLLER_TYPES)}')
    if not (args.duration > 0 and np.isfinite(args.duration)):
        ap.error('--duration must be a positive number of seconds')
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        ap.error('--domain-id must be in 0..101')
    args.controller_list = ctrls
    try:
        args.overrides = parse_sets(args.set, tuple(ctrls))
        if 'plant.arm' in args.overrides:
            load_arm(str(args.overrides['plant.arm']))      # a bad arm fails here, exit 2
    except (SpecError, ParameterError) as exc:
        ap.error(str(exc))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _main(args)
    except TsmcError as exc:
        print(f'tsmc experiment: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('tsmc experiment: interrupted', file=sys.stderr)
        return 130


def _main(args: argparse.Namespace) -> int:
    from tsmc_ros.tools.metrics_cli import compute_and_write

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    # The tables and the summary describe a finished experiment: an earlier one's must not sit
    # beside this one's bags if this one is interrupted (they are written again at the end).
    for f in [*out.glob('table*.md'), *out.glob('table*.csv'), *out.glob('table*.json'),
              out / 'summary.md']:
        f.unlink(missing_ok=True)
    env = ros_env(args.domain_id)
    given = plant_set(args.overrides)
    plant_overrides = {**scenario_overrides(args.scenario, str(given.get('arm') or '')),
                       **given}
    results: list[RunResult] = []
    t_all = time.monotonic()
    print(f'tsmc experiment: {", ".join(args.controller_list)}; {args.duration:.2f} s each; '
          f'backend {args.backend}, mode {args.mode}, scenario {args.scenario}; '
          f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} (loopback only); output {out}', flush=True)
    for c in args.controller_list:
        bag = out / 'bags' / c
        if bag.exists():
            shutil.rmtree(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
        print(f'[{c}] running ...', flush=True)
        if args.backend == 'inprocess':
            r = run_inprocess(c, args, bag, plant_overrides)
        else:
            r = run_ros(c, args, bag, plant_overrides, env)
        print(f'[{c}] done: {r.wall_time:.1f} s wall, {r.real_time_factor:.2f}x real time',
              flush=True)
        results.append(r)
    print('computing indices and figures ...', flush=True)
    table = compute_and_write([r.bag for r in results], out, figures=not args.no_figures)
    write_summary(out, args, results, table, time.monotonic() - t_all)
    print((out / 'table.md').read_text())
    print(f'outputs in {out}/ (table.md, table.csv, table.json, figures/, summary.md, bags/)')
    return 0


def driver_diagnostics(bag: Path) -> dict[str, str]:
    """Key/values of the last sim_driver status recorded in ``bag`` (empty if none)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from tsmc_ros.io.bag import iter_raw
    last: dict[str, str] = {}
    for m in iter_raw(bag, [topics.DIAGNOSTICS]):
        for st in deserialize_message(m.data, DiagnosticArray).status:
            if st.name.startswith(topics.DRIVER_NODE):
                last = {kv.key: kv.value for kv in st.values}
    return last


# The driver's fault counts (its final /diagnostics in the bag) that the summary shows per run:
# realtime faults first (ARCHITECTURE.md: what each one means), then lockstep's and the plant's.
SUMMARY_FAULTS = (('deadline_misses', 'deadline misses'), ('late_commands', 'late commands'),
                  ('overruns', 'overruns'), ('skipped_samples', 'skipped samples'),
                  ('watchdog_trips', 'watchdog trips'), ('lockstep_timeouts', 'lockstep timeouts'),
                  ('clamps', 'current clamps'))


def write_summary(out: Path, args: argparse.Namespace, results: list[RunResult],
                  table: dict[str, Any], total_wall: float) -> None:
    lines = ['# tsmc experiment summary', '',
             f'- package version {__version__}, python {platform.python_version()}, '
             f'{os.cpu_count()} cores, {platform.node()}',
             f'- backend `{args.backend}`, mode `{args.mode}`, scenario `{args.scenario}`, '
             f'seed {args.seed}, {args.duration:.3f} s of sim time per controller, 1 kHz',
             f'- total wall time {total_wall:.1f} s', '',
             '| controller | wall time (s) | real-time factor | ' + ' | '.join(
                 h for _, h in SUMMARY_FAULTS) + ' |',
             '|---|---|---' + '|---' * len(SUMMARY_FAULTS) + '|']
    for r in results:
        d = driver_diagnostics(r.bag)
        lines.append(f'| {r.controller} | {r.wall_time:.1f} | {r.real_time_factor:.2f} | '
                     + ' | '.join(str(d.get(k, '-')) for k, _ in SUMMARY_FAULTS) + ' |')
    lines += ['', '## Table I (this simulation)', '', (out / 'table.md').read_text()]
    (out / 'summary.md').write_text('\n'.join(lines) + '\n')


if __name__ == '__main__':
    sys.exit(main())
