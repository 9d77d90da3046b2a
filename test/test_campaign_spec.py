"""Campaign specs, run resolution, paired draws, the store and the report statistics, without
Dask (serial engine, real sqlite, real in-process runs of a fraction of a second)."""
from __future__ import annotations

import csv
import hashlib
import json
import math
import sqlite3
import statistics
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import foreign_imports, tsmc_cmd
from tsmc_ros.tools.campaign import cli
from tsmc_ros.tools.campaign.resolve import parse_sets, resolve_run
from tsmc_ros.tools.campaign.spec import load_spec, spec_from_dict
from tsmc_ros.errors import SpecError

GOOD = """\
name: tiny
duration: 0.2
controllers: [tsmc, pd]
seeds: 3
fixed:
  controller.rbf.width: 1.5
grid:
  plant.payload_mass: [0.0, 0.5]
random:
  plant.torque_constant: {dist: uniform, low: 0.054, high: 0.066}
  plant.motor_coulomb: {dist: loguniform, low: 0.005, high: 0.02}
"""

# (spec text, words the one-line message must contain: the key and the problem)
MALFORMED: list[tuple[str, tuple[str, ...]]] = [
    (GOOD + 'colour: blue\n', ('colour', 'unknown key')),
    (GOOD.replace('duration: 0.2', 'duration: soon'), ('duration', 'positive number')),
    (GOOD.replace('duration: 0.2', 'duration: -1.0'), ('duration', 'positive number')),
    (GOOD.replace('  plant.payload_mass: [0.0, 0.5]\n', '').replace('grid:\n', 'grid: {}\n'),
     ('grid', 'empty')),
    (GOOD.replace('dist: uniform', 'dist: gauss'), ('random.plant.torque_constant.dist',
                                                    'gauss')),
    (GOOD.replace('low: 0.054, high: 0.066', 'low: 0.07, high: 0.066'),
     ('random.plant.torque_constant', 'low', 'high')),
    (GOOD.replace('[tsmc, pd]', '[tsmc, pid]'), ('controllers[1]', 'pid')),
    (GOOD.replace('seeds: 3', 'seeds: 3\nseeds: 4'), ('seeds', 'duplicate key')),
    (GOOD.replace('plant.payload_mass', 'plant.payload_mas'), ('grid.plant.payload_mas',
                                                               'unknown plant parameter')),
    (GOOD.replace('controller.rbf.width', 'controller.rbf.widht'), ('fixed.controller.rbf.widht',
                                                                    'not a parameter')),
    (GOOD.replace('[0.0, 0.5]', '[0.0, heavy]'), ('grid.plant.payload_mass[1]', 'number')),
    (GOOD.replace('low: 0.005', 'low: 0.0'), ('random.plant.motor_coulomb.low', 'low > 0')),
    (GOOD.replace('  plant.payload_mass: [0.0, 0.5]\n', '  plant.payload_mass: [0.0, 0.5]\n'
                  '  controller.rbf.width: [1.0, 2.0]\n'),
     ('grid.controller.rbf.width', 'also given')),
    (GOOD.replace('controllers: [tsmc, pd]\n', ''), ('controllers', 'missing')),
    (GOOD.replace('seeds: 3', 'seeds: 0'), ('seeds', '>= 1')),
    (GOOD.replace('seeds: 3', 'seeds: [1, 2, 1]'), ('seeds', 'twice')),
    (GOOD.replace('[0.0, 0.5]', '[0.0, 0.5'), ('not valid YAML',)),
    (GOOD.replace('controller.rbf.width: 1.5', 'plant.torque_constant: [0.06, 0.06]'),
     ('plant.torque_constant', '3 values')),
    (GOOD.replace('{dist: uniform, low: 0.054, high: 0.066}', '{dist: normal, mean: 0.06, std: 0}'),
     ('random.plant.torque_constant.std', '> 0')),
    (GOOD.replace('{dist: uniform, low: 0.054, high: 0.066}', '{dist: uniform, low: 0.054}'),
     ('random.plant.torque_constant.high', 'missing')),
    (GOOD.replace('plant.payload_mass', 'payload_mass'), ('grid.payload_mass', 'controller.')),
    (GOOD.replace('reference: paper\n', '') + 'reference: /no/such/trajectory.yaml\n',
     ('reference', 'not supported')),
]


def _sha(directory: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.iterdir()) if p.is_file()}


@pytest.fixture(scope='module')
def campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A finished serial campaign of GOOD: (spec file, directory)."""
    d = tmp_path_factory.mktemp('campaign_spec')
    spec = d / 'tiny.yaml'
    spec.write_text(GOOD)
    out = d / 'out'
    assert cli.main([str(spec), '--out', str(out), '--engine', 'serial', '--quiet']) == 0
    return spec, out


def test_malformed_specs_exit_2_with_one_line_and_leave_the_store_alone(
        campaign: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, out = campaign
    before = _sha(out)
    capsys.readouterr()
    for i, (text, words) in enumerate(MALFORMED):
        bad = tmp_path / f'bad{i}.yaml'
        bad.write_text(text)
        rc = cli.main([str(bad), '--out', str(out), '--engine', 'serial', '--quiet'])
        err = capsys.readouterr().err.strip()
        assert rc == 2, (i, err)
        assert len(err.splitlines()) == 1, (i, err)
        assert err.startswith(f'tsmc campaign: error: {bad}'), (i, err)
        for w in words:
            assert w in err, (i, w, err)
        assert _sha(out) == before, i
    # a valid spec of another campaign in the same directory is refused too
    other = tmp_path / 'other.yaml'
    other.write_text(GOOD.replace('seeds: 3', 'seeds: 4'))
    assert cli.main([str(other), '--out', str(out), '--engine', 'serial', '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert 'another spec' in err and 'seeds' in err and len(err.splitlines()) == 1
    assert _sha(out) == before
    assert len(MALFORMED) >= 12


def test_a_malformed_spec_prints_no_traceback_from_the_command(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text(MALFORMED[5][0])
    res = subprocess.run(tsmc_cmd('campaign', str(bad), '--out', str(tmp_path / 'o')),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    # PyBullet prints its build banner on import (not ours); everything else is one line
    lines = [ln for ln in res.stderr.strip().splitlines()
             if not ln.startswith('pybullet build time')]
    assert 'Traceback' not in res.stderr and len(lines) == 1, res.stderr
    assert lines[0].startswith(f'tsmc campaign: error: {bad}: random.plant.torque_constant')
    assert not (tmp_path / 'o').exists()            # nothing written


def test_draws_are_paired_seeded_and_follow_the_documented_generator() -> None:
    spec = spec_from_dict({
        'name': 'd', 'duration': 1.0, 'controllers': ['tsmc', 'lsmc', 'pd'], 'seeds': 40,
        'random': {'plant.torque_constant': {'dist': 'uniform', 'low': 0.05, 'high': 0.07},
                   'plant.motor_coulomb': {'dist': 'loguniform', 'low': 0.005, 'high': 0.02},
                   'plant.payload_mass': {'dist': 'normal', 'mean': 0.5, 'std': 1.0,
                                          'low': 0.0, 'high': 1.0},
                   'plant.joint_viscous': {'dist': 'uniform', 'low': [0.1, 0.2, 0.3],
                                           'high': [0.2, 0.3, 0.4]},
                   'plant.disturbance_type': {'dist': 'choice', 'values': ['none', 'step']}}})
    kt, coul, mass, types = [], [], [], []
    for seed in spec.seeds:
        runs = [resolve_run(spec, c, seed, {}) for c in spec.controllers]
        assert all(r.point == runs[0].point for r in runs)          # paired
        assert len({r.run_id for r in runs}) == 3
        p = runs[0].point
        # U[0,1) of SeedSequence([seed, crc32(key)]) scaled to [low, high)
        u = np.random.default_rng(np.random.SeedSequence(
            [seed, zlib.crc32(b'plant.torque_constant')])).random()
        assert p["plant.torque_constant"] == 0.05 + (0.07 - 0.05) * u
        assert runs[0].plant is not None and runs[0].plant.torque_constant == (p["plant.torque_constant"],) * 3
        for lo, v, hi in zip((0.1, 0.2, 0.3), p['plant.joint_viscous'], (0.2, 0.3, 0.4)):
            assert lo <= v < hi
        kt.append(p['plant.torque_constant'])
        coul.append(p['plant.motor_coulomb'])
        mass.append(p['plant.payload_mass'])
        types.append(p['plant.disturbance_type'])
    assert len(set(kt)) == 40                                       # seeds differ
    assert all(0.005 <= c < 0.02 for c in coul) and all(0.0 <= m <= 1.0 for m in mass)
    assert set(types) == {'none', 'step'}
    # loguniform: log(c) uniform over [log 0.005, log 0.02): median near the geometric mean
    assert abs(np.median(np.log(coul)) - math.log(0.01)) < 0.35
    assert spec.draws(7) == spec.draws(7)


def test_resolution_skips_absent_controller_keys_and_coerces_numbers() -> None:
    spec = spec_from_dict({'name': 'r', 'duration': 1.0, 'controllers': ['tsmc', 'pd'],
                           'fixed': {'controller.rbf.width': 2}})
    t = resolve_run(spec, 'tsmc', 0, {'plant.payload_mass': 1})
    p = resolve_run(spec, 'pd', 0, {'plant.payload_mass': 1})
    assert t.controller_params['rbf']['width'] == 2.0 and isinstance(
        t.controller_params['rbf']['width'], float)
    assert 'rbf' not in p.controller_params and t.plant is not None and t.plant.payload_mass == 1.0
    spec_f = spec_from_dict({'name': 'r', 'duration': 1.0, 'controllers': ['tsmc', 'pd'],
                             'fixed': {'controller.rbf.width': 2.0}})
    assert resolve_run(spec_f, 'tsmc', 0, {'plant.payload_mass': 1.0}).run_id == t.run_id
    bad = resolve_run(spec, 'tsmc', 0, {'plant.payload_mass': -1.0})
    assert bad.plant is None and 'payload_mass' in bad.error
    assert parse_sets(['controller.gains.K=[0.5, 0.5, 0.7]', 'plant.encoder_noise=1e-4'],
                      ('tsmc',)) == {'controller.gains.K': [0.5, 0.5, 0.7],
                                     'plant.encoder_noise': 1e-4}
    with pytest.raises(SpecError, match='controller.rbf.widht'):
        parse_sets(['controller.rbf.widht=2'], ('tsmc',))


def test_store_rows_csv_and_report_statistics(campaign: tuple[Path, Path]) -> None:
    spec_path, out = campaign
    spec = load_spec(spec_path)
    con = sqlite3.connect(out / 'campaign.sqlite')
    assert con.execute('PRAGMA journal_mode').fetchone()[0] == 'wal'
    n, distinct = con.execute('SELECT COUNT(*), COUNT(DISTINCT run_id) FROM runs').fetchone()
    assert n == distinct == spec.run_count == 2 * 2 * 3
    with (out / 'runs.csv').open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n and {r['status'] for r in rows} == {'ok'}
    for col in ('plant.payload_mass', 'plant.torque_constant', 'plant.motor_coulomb',
                'params_json', 'L2e_joint1', 'um_joint3'):
        assert col in rows[0]
    # the report's medians and win shares, recomputed from the CSV with the stdlib
    st = json.loads((out / 'statistics.json').read_text())
    for g in st['groups']:
        vals = [float(r[f'{g["index"]}_{g["joint"]}']) for r in rows
                if r['controller'] == g['controller']
                and float(r['plant.payload_mass']) == g['point'][0]]
        assert g['n'] == 3 and g['median'] == pytest.approx(statistics.median(vals), rel=1e-12)
        assert min(vals) <= g['lo'] <= g['median'] <= g['hi'] <= max(vals)
    for p in st['paired']:
        by = {(r['controller'], r['seed']): float(r[f'{p["index"]}_{p["joint"]}']) for r in rows
              if float(r['plant.payload_mass']) == p['point'][0]}
        d = [by[(p['a'], s)] - by[(p['b'], s)] for s in ('0', '1', '2')]
        assert p['median'] == pytest.approx(statistics.median(d), rel=1e-12, abs=1e-15)
        assert p['a_wins'] == sum(x < 0 for x in d) / 3
    text = (out / 'report.md').read_text()
    assert '## Paired differences' in text and 'tsmc - pd' in text
    assert (out / 'figures' / 'box_L2e.png').stat().st_size > 1000
    # rebuilt from the store alone
    (out / 'report.md').unlink()
    assert cli.main(['report', str(out)]) == 0
    assert (out / 'report.md').read_text() == text
    # rerun: nothing left to do, nothing duplicated
    assert cli.main([str(spec_path), '--out', str(out), '--engine', 'serial', '--quiet']) == 0
    assert con.execute('SELECT COUNT(*) FROM runs').fetchone()[0] == n


def test_experiment_set_goes_through_the_resolver_and_into_the_bag_metadata(
        tmp_path: Path) -> None:
    from tsmc_ros.io.bag import read_info
    from tsmc_ros.tools.campaign.resolve import resolve_params
    from tsmc_ros.tools.campaign.runner import run_indices
    from tsmc_ros.tools.metrics_cli import load_run

    out = tmp_path / 'exp'
    res = subprocess.run(tsmc_cmd('experiment', '--backend', 'inprocess', '--duration', '0.4',
                                  '--controllers', 'tsmc', '--no-figures', '--out', str(out),
                                  '--set', 'controller.rbf.width=2', '--set',
                                  'plant.payload_mass=0.5'),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    bag = out / 'bags' / 'tsmc'
    assert json.loads(read_info(bag).custom['overrides']) == {
        'controller.rbf.width': 2, 'plant.payload_mass': 0.5}
    params, plant = resolve_params('tsmc', {'controller.rbf.width': 2.0,
                                            'plant.payload_mass': 0.5})
    assert params['rbf']['width'] == 2.0 and plant.payload_mass == 0.5
    want = run_indices('tsmc', 0.4, plant_params=plant, controller_params=params)
    nominal = run_indices('tsmc', 0.4)
    got = load_run(bag).indices
    for i in range(3):
        assert got[i].L2e == pytest.approx(float(want.L2e[i]), rel=1e-12)
        assert got[i].um == pytest.approx(float(want.um[i]), rel=1e-12)
    assert got[1].L2e != pytest.approx(float(nominal.L2e[1]), rel=1e-6)   # the override acted
    bad = subprocess.run(tsmc_cmd('experiment', '--backend', 'inprocess', '--out', str(out),
                                  '--set', 'plant.payload_mass=heavy'),
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and 'Traceback' not in bad.stderr
    assert '--set plant.payload_mass: expected a number' in bad.stderr


def test_pure_campaign_modules_import_neither_ros_nor_dask() -> None:
    mods = [f'tsmc_ros.tools.campaign.{m}' for m in ('spec', 'resolve', 'runner', 'store',
                                                     'report', 'cli')]
    then = ('from tsmc_ros.tools.campaign import cli, spec\n'
            'cli.build_runs(spec.spec_from_dict({"name": "x", "duration": 1.0, '
            '"controllers": ["tsmc"]}))')
    assert foreign_imports(mods, ('rclpy', 'sensor_msgs', 'dask', 'distributed'), then) == []


def test_bench_rewrite_keeps_the_campaigns_section(tmp_path: Path) -> None:
    from tsmc_ros.tools.bench.campaign import SECTION, with_section, write_section

    f = tmp_path / 'BENCHMARKS.md'
    f.write_text('# old bench\n\nrows\n')
    write_section(f'{SECTION}\n\n| a | 1 |\n', f)
    assert f.read_text() == f'# old bench\n\nrows\n\n{SECTION}\n\n| a | 1 |\n'
    write_section(f'{SECTION}\n\n| a | 2 |\n', f)                  # replaced, not appended
    assert f.read_text().count(SECTION) == 1 and '| a | 2 |' in f.read_text()
    assert with_section('# new bench\n', f) == f'# new bench\n\n{SECTION}\n\n| a | 2 |\n'
