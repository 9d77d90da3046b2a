"""Regression test of the README's Table I and of its comparisons, on the real PyBullet plant.

The in-process backend runs the same plant and controller objects as the lockstep ROS run
(bit-identical, tested in test_experiment.py), so the 8 pi s run of each controller takes about a
second here and its indices are reproducible to rounding. Three checks:

* the indices equal ``test/table_one.json`` (full precision) to a relative 1e-9;
* the Table I block of ``README.md`` is exactly that JSON formatted (so the README cannot drift);
* the README's comparisons hold on these numbers (PD poorest, TSMC's final accuracy, ...).

After an intended change of the numbers (plant, law, defaults), one command rewrites both the
JSON and the README block from a fresh run; review the diff, then fix any comparison the test
reports as no longer true::

    PYTHONPATH=. python test/test_table_one.py --write
"""
from __future__ import annotations

import json
import re
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXPECTED = Path(__file__).resolve().parent / 'table_one.json'
README = ROOT / 'README.md'
BEGIN, END = '<!-- table-one:begin -->', '<!-- table-one:end -->'
ORDER = ('tsmc', 'lsmc', 'pd')          # the README's row order
KEYS = ('L2e', 'eF', 'L2u', 'um')
REL = 1e-9      # lockstep-equal floats; this only absorbs BLAS summation order on another CPU

Table = dict[str, list[dict[str, float]]]


@lru_cache(maxsize=1)
def compute() -> tuple[Table, dict[str, object]]:
    """Table I of the in-process run of each controller, and the runs (for the comparisons)."""
    from tsmc_ros.tools import inprocess
    from tsmc_ros.core import metrics
    from tsmc_ros.tools.experiment import DEFAULT_DURATION

    table: Table = {}
    runs: dict[str, object] = {}
    for c in ORDER:
        d = inprocess.run(c, DEFAULT_DURATION)
        t = (d.stamp_ns - d.stamp_ns[0]) * 1e-9
        # as tsmc metrics on a bag: e from /tsmc_controller/tracking, u the command
        table[c] = [ix.as_dict() for ix in metrics.indices(t, d.e, t, d.u)]
        runs[c] = d
    return table, runs


def readme_block(table: Table) -> str:
    """The Markdown of Table I, made by the same function as ``tsmc metrics``' table.md."""
    from tsmc_ros.tools.metrics_cli import table_markdown
    return table_markdown({c: {f'joint{j + 1}': v for j, v in enumerate(table[c])} for c in ORDER})


def _readme_table() -> str:
    text = README.read_text()
    m = re.search(re.escape(BEGIN) + r'\n(.*?)\n' + re.escape(END), text, re.S)
    assert m, f'README.md has no {BEGIN} ... {END} block'
    return m.group(1)


def write() -> None:
    """Regenerate test/table_one.json and the README block from a fresh run."""
    table, _ = compute()
    EXPECTED.write_text(json.dumps(table, indent=1) + '\n')
    text = README.read_text()
    i, j = text.index(BEGIN) + len(BEGIN), text.index(END)
    README.write_text(text[:i] + '\n' + readme_block(table) + '\n' + text[j:])
    print(f'wrote {EXPECTED.relative_to(ROOT)} and the Table I block of README.md')


# ------------------------------------------------------------------ the numbers

def test_indices_equal_the_recorded_table() -> None:
    table, _ = compute()
    expected: Table = json.loads(EXPECTED.read_text())
    assert set(expected) == set(ORDER)
    for c in ORDER:
        for j in range(3):
            for k in KEYS:
                assert table[c][j][k] == pytest.approx(expected[c][j][k], rel=REL, abs=0), \
                    (c, j + 1, k, 'run PYTHONPATH=. python test/test_table_one.py --write '
                     'after an intended change')


def test_readme_table_is_the_recorded_table() -> None:
    expected: Table = json.loads(EXPECTED.read_text())
    assert _readme_table() == readme_block(expected)


# ------------------------------------------------------------------ the README's comparisons

def _col(table: Table, k: str) -> dict[str, np.ndarray]:
    return {c: np.array([j[k] for j in table[c]]) for c in ORDER}


def test_pd_is_poorest_on_every_joint() -> None:
    table, _ = compute()
    for k in ('L2e', 'eF'):
        v = _col(table, k)
        assert np.all(v['pd'] > np.maximum(v['tsmc'], v['lsmc'])), (k, v)
    # PD holds joint 2 about 0.08 rad below the reference: gravity 1.4 A over Kp = 18 A/rad
    _, runs = compute()
    d = runs['pd']
    tail = d.t >= d.t[-1] - 2.0
    assert 0.07 < float(np.mean(d.e[tail, 1])) < 0.09


def test_tsmc_has_the_best_final_accuracy_and_smallest_peak_effort_on_joints_1_and_3() -> None:
    table, _ = compute()
    eF, um, L2e = _col(table, 'eF'), _col(table, 'um'), _col(table, 'L2e')
    # eF on joints 1, 2, 3: 1.2x, 6x and 1.7x smaller than LSMC's, and smaller than PD's
    ratio = eF['lsmc'] / eF['tsmc']
    assert round(ratio[0], 1) == 1.2 and round(ratio[1]) == 6 and round(ratio[2], 1) == 1.7, ratio
    assert np.all(eF['tsmc'] < eF['pd']), eF
    # um and L2[e] smallest on joints 1 and 3
    for j in (0, 2):
        assert um['tsmc'][j] < min(um['lsmc'][j], um['pd'][j]), um
        assert L2e['tsmc'][j] < min(L2e['lsmc'][j], L2e['pd'][j]), L2e


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x ** 2, axis=0))


def test_tsmc_tracks_better_than_lsmc_after_the_transient() -> None:
    """After 1.5 s TSMC's RMS error is below LSMC's on every joint, and its joint-2 error stays
    under 0.01 rad from about 1.1 s on, LSMC's not before the last seconds of the run."""
    _, runs = compute()
    late = {c: _rms(runs[c].e[runs[c].t >= 1.5]) for c in ('tsmc', 'lsmc')}
    assert np.all(late['tsmc'] < late['lsmc']), late
    last = {}
    for c in ('tsmc', 'lsmc'):
        d = runs[c]
        last[c] = float(d.t[np.flatnonzero(np.abs(d.e[:, 1]) > 0.01)[-1]])
    assert 1.0 < last['tsmc'] < 1.2 and last['lsmc'] > 20.0, last


def test_tsmc_transient_on_joint_2() -> None:
    """TSMC's joint-2 L2[e] is 1.2x LSMC's: its error peaks at 0.18 rad in the first 0.5 s,
    LSMC's at 0.15 rad."""
    table, runs = compute()
    L2e = _col(table, 'L2e')
    assert round(L2e['tsmc'][1] / L2e['lsmc'][1], 1) == 1.2, L2e
    peak = {}
    for c in ('tsmc', 'lsmc'):
        d = runs[c]
        i = int(np.argmax(np.abs(d.e[:, 1])))
        assert d.t[i] < 0.5, (c, d.t[i])
        peak[c] = round(float(abs(d.e[i, 1])), 2)
    assert peak == {'tsmc': 0.18, 'lsmc': 0.15}, peak


def test_lsmc_limit_cycle_on_joints_1_and_2_where_tsmc_settles() -> None:
    """A sustained oscillation of about 2 Hz in the joint-1 and joint-2 errors over the last
    10 s of LSMC, over four times the amplitude of TSMC's in the same band."""
    _, runs = compute()
    for j in (0, 1):
        amp, freq = {}, {}
        for c in ('tsmc', 'lsmc'):
            d = runs[c]
            e = d.e[d.t >= d.t[-1] - 10.0, j]
            a = np.abs(np.fft.rfft(e - e.mean())) * 2 / e.size
            f = np.fft.rfftfreq(e.size, 1e-3)
            band = (f >= 1.5) & (f <= 3.5)
            amp[c] = float(a[band].max())
            freq[c] = float(f[band][np.argmax(a[band])])
        assert amp['lsmc'] > 4 * amp['tsmc'], (j + 1, amp)
        assert 1.7 <= freq['lsmc'] <= 2.3, (j + 1, freq)


def test_final_error_on_joint_1_is_the_stick_slip_after_the_reversal() -> None:
    """eF on joint 1 is set for all three by the error after the velocity reversal of joint 1 at
    t = 7.5 pi (the only one in the final window): the peak comes within 0.6 s after it and is
    1.5x (PD) to 3x (TSMC) the RMS error of the window. TSMC's is 20 % below LSMC's."""
    table, runs = compute()
    for c in ORDER:
        d = runs[c]
        w = d.t >= d.t[-1] - 2.0
        flips = d.t[w][1:][np.diff(np.sign(d.q_d_dot[w, 0])) != 0]
        assert flips.size == 1 and abs(flips[0] - 7.5 * np.pi) < 2e-3, flips
        e = np.abs(d.e[w, 0])
        i = int(np.argmax(e))
        assert 0.0 < d.t[w][i] - flips[0] < 0.6, (c, d.t[w][i])
        assert e[i] > 1.5 * _rms(d.e[w, 0]), c
    eF = _col(table, 'eF')
    assert round(1 - eF['tsmc'][0] / eF['lsmc'][0], 1) == 0.2, eF


def test_rms_effort_about_equal_and_joint_2_peak_current() -> None:
    """L2[u] on joints 2 and 3 within 1 % for all three (the gravity current dominates); on
    joint 1 within 20 %, LSMC's the largest. PD has the smallest joint-2 peak current: the
    adaptive laws peak at about 2.25 A in the first 0.5 s while the network learns gravity;
    after 2 s the three peak within 5 %."""
    table, runs = compute()
    L2u = _col(table, 'L2u')
    spread = [max(L2u[c][j] for c in ORDER) / min(L2u[c][j] for c in ORDER) for j in range(3)]
    assert spread[1] < 1.01 and spread[2] < 1.01 and 1.1 < spread[0] < 1.2, spread
    assert L2u['lsmc'][0] > max(L2u['tsmc'][0], L2u['pd'][0]), L2u
    um = _col(table, 'um')
    assert um['pd'][1] < min(um['tsmc'][1], um['lsmc'][1]), um
    assert abs(um['tsmc'][1] - 2.25) < 0.02 and abs(um['lsmc'][1] - 2.25) < 0.02, um   # "about"
    late = {}
    for c in ORDER:
        d = runs[c]
        if c != 'pd':
            assert d.t[int(np.argmax(np.abs(d.u[:, 1])))] < 0.5, c
        late[c] = float(np.max(np.abs(d.u[d.t >= 2.0, 1])))
    assert max(late.values()) / min(late.values()) < 1.05, late


if __name__ == '__main__':
    if sys.argv[1:] != ['--write']:
        sys.exit('usage: PYTHONPATH=. python test/test_table_one.py --write')
    write()
