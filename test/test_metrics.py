"""Pure tests of the paper's indices (no ROS): analytic answers on synthetic signals and bags."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tsmc_ros.io import bag

from tsmc_ros import topics
from tsmc_ros.core import metrics
from tsmc_ros.errors import BagError
from tsmc_ros.tools.metrics_cli import compute_and_write, main, table_markdown

J = list(topics.JOINT_NAMES)


def test_rms_of_sine_over_whole_periods_is_amplitude_over_sqrt2() -> None:
    t = np.arange(0, 4001) * 1e-3          # 4 s at 1 ms, w = 2 pi / 2 s: two whole periods
    a = 0.3
    e = a * np.sin(math.pi * t)
    assert metrics.rms(t, e) == pytest.approx(a / math.sqrt(2), rel=1e-12)


def test_indices_of_known_signals() -> None:
    t = np.arange(0, 10001) * 1e-3         # Tf = 10 s
    e = np.column_stack([0.2 * np.sin(2 * math.pi * t), np.full_like(t, -0.05),
                         0.01 * t])       # ramp: L2 = 0.01 sqrt(Tf^2/3)
    u = np.column_stack([np.full_like(t, 2.0), 3 * np.cos(math.pi * t), -t])
    idx = metrics.indices(t, e, t, u)
    assert idx[0].L2e == pytest.approx(0.2 / math.sqrt(2), rel=1e-9)
    assert idx[1].L2e == pytest.approx(0.05, rel=1e-12)
    assert idx[2].L2e == pytest.approx(0.01 * math.sqrt(100 / 3), rel=1e-6)
    assert idx[0].eF == pytest.approx(0.2, rel=1e-6)
    assert idx[2].eF == pytest.approx(0.1)          # max of the ramp over [8, 10]
    assert idx[0].L2u == pytest.approx(2.0)
    assert idx[1].L2u == pytest.approx(3 / math.sqrt(2), rel=1e-9)
    assert idx[2].um == pytest.approx(10.0)
    assert idx[1].um == pytest.approx(3.0)


def test_final_accuracy_looks_at_last_two_seconds_only() -> None:
    t = np.arange(0, 5001) * 1e-3
    e = np.where(t < 2.9, 1.0, 0.01)      # large early error, small in [3, 5]
    assert metrics.final_max(t, e) == pytest.approx(0.01)
    assert metrics.peak(e) == 1.0


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match='increasing'):
        metrics.rms(np.array([0.0, 0.0, 1.0]), np.ones(3))
    with pytest.raises(ValueError, match='non-finite'):
        metrics.rms(np.array([0.0, 1.0]), np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match='2 samples'):
        metrics.rms(np.array([0.0]), np.array([1.0]))


def write_run(path: Path, duration: float, amp: tuple[float, ...] = (0.3, 0.2, 0.1),
              controller: str | None = 'tsmc', tracking: bool = True, duplicate_every: int = 0,
              gt_offset: float = 0.0) -> Path:
    """A synthetic bag of a 1 kHz run with e_i = amp_i sin(2 pi t), u_i = 1 + i."""
    w = bag.BagWriter(path, bag.WriterOptions(overwrite=True))
    for t in (topics.JOINT_STATES, topics.CURRENT_CMD, topics.REFERENCE, topics.TRACKING,
              topics.GROUND_TRUTH):
        if t == topics.TRACKING and not tracking:
            continue
        w.add_topic(t, 'sensor_msgs/msg/JointState', [bag.QosProfile(depth=1000)])
    n = int(round(duration * 1000))
    a = np.asarray(amp)
    for k in range(n + 1):
        ns = k * 1_000_000
        tk = ns * 1e-9
        qd = np.array([0.1, 0.05, -0.1]) + 0.3 * math.sin(tk)
        e = a * math.sin(2 * math.pi * tk)
        q = qd - e
        u = np.array([1.0, 2.0, 3.0])
        reps = 2 if duplicate_every and k % duplicate_every == 0 else 1
        for _ in range(reps):
            w.write(topics.JOINT_STATES, bag.encode_joint_state(ns, J, q, [], u), ns + 7)
            w.write(topics.REFERENCE, bag.encode_joint_state(ns, J, qd, [0, 0, 0], [0, 0, 0]),
                    ns + 8)
            if tracking:
                w.write(topics.TRACKING, bag.encode_joint_state(ns, J, e, [0, 0, 0], [0, 0, 0]),
                        ns + 8)
            w.write(topics.GROUND_TRUTH, bag.encode_joint_state(ns, J, q + gt_offset), ns + 8)
            w.write(topics.CURRENT_CMD, bag.encode_joint_state(ns, J, [], [], u), ns + 9)
    if controller:
        w.set_custom({'controller_type': controller, 'seed': 1})
    w.close()
    return path


def test_metrics_of_synthetic_bags(tmp_path: Path) -> None:
    b1 = write_run(tmp_path / 'a', 3.0, controller='tsmc', duplicate_every=7, gt_offset=0.001)
    b2 = write_run(tmp_path / 'b', 3.0, amp=(0.02, 0.02, 0.02), controller=None, tracking=False)
    out = tmp_path / 'out'
    table = compute_and_write([b1, b2], out)
    assert set(table) == {'tsmc', 'b'}           # controller_type, else the bag name
    for i, a in enumerate((0.3, 0.2, 0.1)):
        v = table['tsmc'][J[i]]
        assert v['L2e'] == pytest.approx(a / math.sqrt(2), rel=1e-9)
        assert v['eF'] == pytest.approx(a, rel=1e-4)
        assert v['L2u'] == pytest.approx(i + 1.0)
        assert v['um'] == pytest.approx(i + 1.0)
    # fallback e = reference - joint_states gives the same analytic value
    assert table['b'][J[0]]['L2e'] == pytest.approx(0.02 / math.sqrt(2), rel=1e-9)
    assert json.loads((out / 'table.json').read_text()) == table
    csv_rows = (out / 'table.csv').read_text().splitlines()
    assert csv_rows[0] == 'run,joint,L2e,eF,L2u,um' and len(csv_rows) == 1 + 6
    md = (out / 'table.md').read_text()
    rows = [r for r in md.splitlines() if r.startswith('| ') and 'controller' not in r]
    # one row per run and joint (the README's form), 2 labels + 4 indices each
    assert [r.split(' | ')[:2] for r in rows] == [['| TSMC', j] for j in '123'] + \
        [['| b', j] for j in '123']
    assert all(r.count(' | ') == 5 for r in rows)
    # ground truth offset by +1 mrad: e_gt = e - 0.001
    gt = json.loads((out / 'table_ground_truth.json').read_text())
    t = np.arange(0, 3001) * 1e-3
    expect = metrics.rms(t, 0.3 * np.sin(2 * np.pi * t) - 0.001)
    assert gt['tsmc'][J[0]]['L2e'] == pytest.approx(float(expect), rel=1e-9)
    assert gt['tsmc'][J[0]]['L2e'] != pytest.approx(table['tsmc'][J[0]]['L2e'], rel=1e-6)
    pngs = sorted(p.name for p in (out / 'figures').glob('*.png'))
    assert pngs == sorted(['tsmc_reference.png', 'tsmc_error.png', 'tsmc_input.png',
                           'b_reference.png', 'b_error.png', 'b_input.png',
                           'overlay_error.png', 'overlay_input.png'])
    assert all((out / 'figures' / p).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' for p in pngs)


def test_duplicated_stamps_are_counted_once(tmp_path: Path) -> None:
    b = write_run(tmp_path / 'dup', 1.0, duplicate_every=3)
    s = bag.read_joint_states(b, [topics.JOINT_STATES])[topics.JOINT_STATES]
    assert len(s) == 1001 and s.duplicates == 334
    assert np.all(np.diff(s.stamp_ns) == 1_000_000)


def test_cli_errors_are_clear(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'empty_0.mcap').write_bytes(b'')
    assert main([str(empty), '--out', str(tmp_path / 'o')]) == 2
    assert 'empty' in capsys.readouterr().err
    good = write_run(tmp_path / 'good', 0.5)
    data = (good / 'good_0.mcap').read_bytes()
    trunc = tmp_path / 'trunc.mcap'
    trunc.write_bytes(data[: len(data) // 2])
    assert main([str(trunc), '--out', str(tmp_path / 'o')]) == 2
    assert 'truncated' in capsys.readouterr().err
    # a bag of another package: right format, none of our topics
    other = bag.BagWriter(tmp_path / 'other')
    other.add_topic('/chatter', 'std_msgs/msg/String')
    other.write('/chatter', b'\x00\x01\x00\x00\x03\x00\x00\x00hi\x00', 1)
    other.close()
    with pytest.raises(BagError, match='another package'):
        compute_and_write([tmp_path / 'other'], tmp_path / 'o')
    # missing command topic
    w = bag.BagWriter(tmp_path / 'nocmd')
    w.add_topic(topics.TRACKING, 'sensor_msgs/msg/JointState')
    for k in range(3):
        w.write(topics.TRACKING, bag.encode_joint_state(k * 10**6, J, [0, 0, 0]), k)
    w.close()
    with pytest.raises(BagError, match='armature_current_cmd is missing'):
        compute_and_write([tmp_path / 'nocmd'], tmp_path / 'o')
    assert main([str(tmp_path / 'nope'), '--out', str(tmp_path / 'o')]) == 2
    assert 'no bag at' in capsys.readouterr().err
    assert main([str(good), '--out', str(tmp_path / 'o'), '--quiet']) == 0


def test_table_markdown_bolds_the_best_of_each_joint_and_index() -> None:
    row = {'L2e': 0.01, 'eF': 0.02, 'L2u': 0.5, 'um': 1.0}
    table = {'tsmc': {'joint1': row, 'joint2': dict(row, L2e=0.03)},
             'pd': {'joint1': dict(row, eF=0.00999, um=1.0004), 'joint2': row}}
    lines = table_markdown(table).splitlines()
    assert lines[0] == '| controller | joint | L2[e] (rad) | eF (rad) | L2[u] (A) | um (A) |'
    assert lines[2:] == [
        '| TSMC | 1 | **0.0100** | 0.0200 | **0.500** | **1.000** |',   # equal as printed: both
        '| TSMC | 2 | 0.0300 | **0.0200** | **0.500** | **1.000** |',
        '| PD | 1 | **0.0100** | **0.00999** | **0.500** | **1.000** |',
        '| PD | 2 | **0.0100** | **0.0200** | **0.500** | **1.000** |']
    # a single run has nothing to be best against; an unknown run name is shown as recorded
    assert table_markdown({'b (x.mcap)': {'wrist': row}}).splitlines()[2] == \
        '| b (x.mcap) | wrist | 0.0100 | 0.0200 | 0.500 | 1.000 |'
