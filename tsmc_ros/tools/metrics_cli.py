"""``tsmc metrics BAG [BAG...] --out DIR``: the paper's Table I indices and Figs. 3-9 from bags.

Runs without ROS (reads MCAP with ``tsmc_ros.io.bag``). Per bag (one controller each):

* e from ``/tsmc_controller/tracking`` position; without that topic, e = reference position -
  ``/joint_states`` position on the stamps present in both;
* u from ``/armature_current_cmd`` effort;
* a second, ground-truth error table from ``/sim_driver/ground_truth`` position when recorded;
* header stamps, not log times; samples with equal stamps counted once (lockstep re-publish).

Outputs in DIR: ``table.md``, ``table.csv``, ``table.json`` (``{run: {joint: {L2e, eF, L2u,
um}}}``), ``table_ground_truth.*`` when available, ``figures/*.png``.
"""
from __future__ import annotations

import argparse
import csv
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tsmc_ros import topics
from tsmc_ros.io.bag import JointStateSeries, read_info, read_joint_states
from tsmc_ros.core import metrics
from tsmc_ros.core.controllers import CONTROLLER_TYPES
from tsmc_ros.errors import BagError, TsmcError

Table = dict[str, dict[str, dict[str, float]]]


@dataclass
class Run:
    """Indices and plot series of one bag."""

    name: str
    bag: Path
    joints: tuple[str, ...]
    indices: list[metrics.Indices]
    gt_indices: list[metrics.Indices] | None
    series: Any          # figures.RunSeries
    messages: int


def _rel(s: JointStateSeries, t0: int) -> np.ndarray:
    return (s.stamp_ns - t0) * 1e-9


def _need(s: JointStateSeries | None, field: str, what: str, bag: Path, topic: str) -> np.ndarray:
    if s is None:
        raise BagError(f'{bag}: topic {topic} is missing ({what}); record it '
                       f'(recorder topics parameter) and rerun')
    a = getattr(s, field)
    if a.shape[0] < 2 or a.shape[1] == 0:
        raise BagError(f'{bag}: {topic} has no {field} data ({len(s)} samples) for {what}')
    return a


def load_run(bag: Path, progress: Callable[[int], None] | None = None,
             final_window: float = 2.0) -> Run:
    """Read one bag and compute its indices (:class:`Run`). Raises BagError with the reason."""
    from tsmc_ros.tools.figures import RunSeries

    bag = Path(bag)
    info = read_info(bag)
    for w in info.warnings():       # a killed recorder's bag: say what is lost, then use the rest
        print(f'tsmc metrics: warning: {w}', file=sys.stderr)
    ours = [t for t in info.topics if t in topics.PACKAGE_TOPICS]
    if not ours:
        raise BagError(f'{bag}: none of the tsmc_ros topics are in this bag (it has '
                       f'{sorted(info.topics)}): a bag from another package?')
    if sum(info.counts.values()) == 0:
        raise BagError(f'{bag}: the bag holds no messages')
    want = [topics.TRACKING, topics.REFERENCE, topics.JOINT_STATES, topics.CURRENT_CMD,
            topics.GROUND_TRUTH]
    js = read_joint_states(bag, [t for t in want if info.counts.get(t, 0)], progress)
    cmd = js.get(topics.CURRENT_CMD)
    u = _need(cmd, 'effort', 'control input u', bag, topics.CURRENT_CMD)
    assert cmd is not None
    trk, ref, meas, gt = (js.get(t) for t in (topics.TRACKING, topics.REFERENCE,
                                              topics.JOINT_STATES, topics.GROUND_TRUTH))
    if trk is not None and trk.position.shape[1]:
        e_ns, e = trk.stamp_ns, trk.position
    else:
        qd = _need(ref, 'position', 'tracking error e (no /tsmc_controller/tracking)', bag,
                   topics.REFERENCE)
        q = _need(meas, 'position', 'tracking error e (no /tsmc_controller/tracking)', bag,
                  topics.JOINT_STATES)
        assert ref is not None and meas is not None
        ia, ib = metrics.match_stamps(ref.stamp_ns, meas.stamp_ns)
        if len(ia) < 2:
            raise BagError(f'{bag}: reference and joint_states share fewer than 2 stamps')
        e_ns, e = ref.stamp_ns[ia], qd[ia] - q[ib]
    n = e.shape[1]
    if u.shape[1] != n:
        raise BagError(f'{bag}: {n} joints in e but {u.shape[1]} in u')
    t0 = int(min(e_ns[0], cmd.stamp_ns[0]))
    t_e = (e_ns - t0) * 1e-9
    idx = metrics.indices(t_e, e, _rel(cmd, t0), u, final_window)
    names = cmd.names or (trk.names if trk is not None else ()) or topics.JOINT_NAMES[:n]
    joints = tuple(names[:n]) if len(names) >= n else tuple(f'joint{i + 1}' for i in range(n))

    gt_idx = None
    if gt is not None and gt.position.shape[1] == n:
        if ref is not None and ref.position.shape[1] == n:
            ia, ib = metrics.match_stamps(ref.stamp_ns, gt.stamp_ns)
            g_ns, g_e = ref.stamp_ns[ia], ref.position[ia] - gt.position[ib]
        elif meas is not None and meas.position.shape[1] == n:   # q_d = e + q_measured
            ia, ib = metrics.match_stamps(e_ns, meas.stamp_ns)
            ja, jb = metrics.match_stamps(e_ns[ia], gt.stamp_ns)
            g_ns = e_ns[ia][ja]
            g_e = e[ia][ja] + meas.position[ib][ja] - gt.position[jb]
        else:
            g_ns, g_e = np.zeros(0, dtype=np.int64), np.zeros((0, n))
        if len(g_ns) >= 2:
            gt_idx = metrics.indices((g_ns - t0) * 1e-9, g_e, _rel(cmd, t0), u, final_window)

    t_q = q_d = q = None
    if ref is not None and meas is not None and ref.position.shape[1] and \
            meas.position.shape[1]:
        ia, ib = metrics.match_stamps(ref.stamp_ns, meas.stamp_ns)
        t_q, q_d, q = (ref.stamp_ns[ia] - t0) * 1e-9, ref.position[ia], meas.position[ib]
    series = RunSeries(info.run_name, joints, t_e, e, _rel(cmd, t0), u, t_q, q_d, q)
    return Run(info.run_name, bag, joints, idx, gt_idx, series, sum(info.counts.values()))


def _table(runs: Sequence[Run], attr: str) -> Table:
    out: Table = {}
    for r in runs:
        idx = getattr(r, attr)
        if idx is not None:
            out[r.name] = {j: i.as_dict() for j, i in zip(r.joints, idx)}
    return out


HEADINGS = {'L2e': 'L2[e] (rad)', 'eF': 'eF (rad)', 'L2u': 'L2[u] (A)', 'um': 'um (A)'}


def _shown(key: str, v: float) -> str:
    """Errors to 3 significant figures (rad), currents to 3 decimals (A): what a reader compares."""
    return f'{v:#.3g}' if key in ('L2e', 'eF') else f'{v:.3f}'


def _label(run: str, joint: str) -> tuple[str, str]:
    """``TSMC``, ``1`` for run ``tsmc`` and joint ``joint1``; other names are shown as recorded."""
    m = re.fullmatch(r'joint(\d+)', joint)
    return (run.upper() if run in CONTROLLER_TYPES else run), (m.group(1) if m else joint)


def table_markdown(table: Table) -> str:
    """Table I as Markdown: one row per run and joint, one column per index (the README's form).

    Bold marks the best (smallest) shown value of each index and joint among the runs, every one
    of them when they are equal as printed; a single run gets no bold.
    """
    shown = {r: {j: {k: _shown(k, v[k]) for k in metrics.INDEX_NAMES} for j, v in joints.items()}
             for r, joints in table.items()}
    lines = ['| controller | joint | ' + ' | '.join(HEADINGS[k] for k in metrics.INDEX_NAMES) + ' |',
             '|---|---|' + '---|' * len(metrics.INDEX_NAMES)]
    for run, joints in shown.items():
        for j, cells in joints.items():
            row = []
            for k in metrics.INDEX_NAMES:
                peers = [float(s[j][k]) for s in shown.values() if j in s]
                best = len(peers) > 1 and float(cells[k]) == min(peers)
                row.append(f'**{cells[k]}**' if best else cells[k])
            lines.append('| ' + ' | '.join([*_label(run, j), *row]) + ' |')
    return '\n'.join(lines)


def write_table(table: Table, out: Path, stem: str, title: str) -> None:
    """``<stem>.json``, ``<stem>.csv`` (run, joint, indices, full precision) and ``<stem>.md``
    (:func:`table_markdown` under a title, with the definitions of the indices)."""
    (out / f'{stem}.json').write_text(json.dumps(table, indent=2, sort_keys=False) + '\n')
    with open(out / f'{stem}.csv', 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['run', 'joint', *metrics.INDEX_NAMES])
        for run, joints in table.items():
            for j, v in joints.items():
                w.writerow([run, j, *(repr(v[k]) for k in metrics.INDEX_NAMES)])
    lines = [f'# {title}', '', table_markdown(table), '',
             'L2[e], L2[u]: RMS over [0, Tf] (trapezoidal rule on the recorded 1 ms stamps); '
             'eF: max |e| over the last 2 s; um: max |u|. Bold: best of each joint and index.', '']
    (out / f'{stem}.md').write_text('\n'.join(lines))


def write_animation(run: Run, fdir: Path) -> Path | None:
    """``<run>_arm.gif`` (tsmc_ros.tools.animation); a bag without joint positions gets none, with
    the reason on stderr."""
    from tsmc_ros.tools.animation import write_arm_animation
    from tsmc_ros.tools.figures import _safe

    try:
        return write_arm_animation(run.bag, fdir / f'{_safe(run.name)}_arm.gif', run.name)
    except BagError as exc:
        print(f'tsmc metrics: no arm animation for {run.name}: {exc}', file=sys.stderr)
        return None


def compute_and_write(bags: Sequence[Path], out: Path, figures: bool = True,
                      progress: Callable[[str, int], None] | None = None) -> Table:
    """Indices of every bag, tables and figures written under ``out``; returns the JSON table
    ``{run_name: {joint: {"L2e", "eF", "L2u", "um"}}}``. Run names are the bags' recorded
    ``controller_type`` (else the bag name), made unique with the bag name if they clash."""
    from tsmc_ros.tools import figures as fig

    if not bags:
        raise BagError('no bag given')
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs: list[Run] = []
    for b in bags:
        cb = (lambda n, b=b: progress(str(b), n)) if progress else None
        runs.append(load_run(Path(b), cb))
    seen: dict[str, int] = {}
    for r in runs:
        seen[r.name] = seen.get(r.name, 0) + 1
    for r in runs:
        if seen[r.name] > 1:
            r.name = f'{r.name} ({r.bag.name})'
            r.series.name = r.name
    table = _table(runs, 'indices')
    write_table(table, out, 'table', 'Performance indices (measured, quantized position)')
    gt = _table(runs, 'gt_indices')
    if gt:
        write_table(gt, out, 'table_ground_truth', 'Performance indices (ground-truth position)')
    if figures:
        fdir = out / 'figures'
        for r in runs:
            fig.run_figures(r.series, fdir)
            write_animation(r, fdir)
        fig.overlay_figures([r.series for r in runs], fdir)
    return table


def main(argv: list[str] | None = None) -> int:
    """``tsmc metrics BAG [BAG...] --out DIR [--no-figures] [--quiet]``."""
    ap = argparse.ArgumentParser(prog='tsmc metrics', description=__doc__.split('\n')[0])
    ap.add_argument('bags', nargs='+', type=Path, help='bag directories or .mcap files')
    ap.add_argument('--out', type=Path, required=True, help='output directory')
    ap.add_argument('--no-figures', action='store_true', help='tables only')
    ap.add_argument('--quiet', action='store_true', help='no progress output')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    t0 = time.monotonic()

    def progress(bag: str, n: int) -> None:
        if n % 50000 == 0:
            print(f'{bag}: {n} messages read', file=sys.stderr, flush=True)

    try:
        table = compute_and_write(args.bags, args.out, not args.no_figures,
                                  None if args.quiet else progress)
    except TsmcError as exc:
        print(f'tsmc metrics: error: {exc}', file=sys.stderr)
        return 2            # bad input (a missing, broken or foreign bag): exit 2 as every tool
    if not args.quiet:
        print((args.out / 'table.md').read_text())
        print(f'wrote {args.out} in {time.monotonic() - t0:.1f} s', file=sys.stderr)
    return 0 if table else 1


if __name__ == '__main__':
    sys.exit(main())
