"""tsmc tune and tsmc verdict: reproducible, resumable tuning; tuned beats default on its own
objective (checked by direct in-process runs); the verdict report comes from its store.

Real Optuna (RDB storage on real sqlite), real PyBullet runs, a real Dask LocalCluster. Tiny:
runs of 0.3 s sim time, 8 trials, the shipped specs with command-line overrides.
"""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim_driver.plant import PlantParams
from tsmc_ros.tools import inprocess
from tsmc_ros.io.config import unflatten
from conftest import BATCH_REL
from tsmc_ros.core import metrics
from tsmc_ros.tools.campaign.resolve import parse_sets
from tsmc_ros.io.config import flatten
from tsmc_ros.core.controllers import default_params
from tsmc_ros.tools.tuning import tune, verdict

ROOT = Path(__file__).resolve().parent.parent
TUNE_SPEC = str(ROOT / 'config' / 'campaigns' / 'tune.yaml')
VERDICT_SPEC = str(ROOT / 'config' / 'campaigns' / 'verdict.yaml')
DURATION = 0.3
TRIALS = 8          # two batches of the spec's 4
CONTROLLERS = 'tsmc,pd'
ARGS = ['--trials', str(TRIALS), '--duration', str(DURATION), '--controllers', CONTROLLERS,
        '--engine', 'serial', '--quiet']
# The hand-set design from before the tuning, written out: the shipped specs pin it in `fixed`
# (the base of the input scales, trial 0, the verdict's default design), whatever
# config/<type>.yaml ships.
HAND_SET = {'rbf.width': 1.0, 'rbf.input_min': [-1.5, -1.5, -3.0, -30.0],
            'rbf.input_max': [1.5, 1.5, 3.0, 30.0], 'velocity_filter.time_constant': 0.005}


def _hand_set(controller: str) -> dict[str, object]:
    keys = flatten(default_params(controller))
    return {k: v for k, v in HAND_SET.items() if k in keys}


def _history(out: Path) -> list[dict[str, str]]:
    with (out / 'trials.csv').open() as f:
        return [{k: v for k, v in row.items() if k != 'wall_s'} for row in csv.DictReader(f)]


@pytest.fixture(scope='module')
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('tune') / 'a'
    assert tune.main([TUNE_SPEC, '--out', str(out), *ARGS, '--runner', 'single']) == 0
    return out


# The fixture runs the single-run path; the rerun evaluates the same trials on tune's default
# --runner batch, in the default chunks or in chunks of 3.
@pytest.mark.parametrize('runner', [(), ('--batch-size', '3')], ids=['batch', 'batch3'])
def test_outputs_and_rerun_identical(tuned: Path, tmp_path: Path, runner: tuple[str, ...]
                                     ) -> None:
    best = json.loads((tuned / 'best.json').read_text())
    assert set(best) == {'tsmc', 'pd'}
    assert set(best['pd']) == {'velocity_filter.time_constant'}        # PD has no network
    assert {'rbf.width', 'rbf.input_min', 'rbf.input_max'} <= set(best['tsmc'])
    for c in best:
        assert (tuned / 'figures' / f'history_{c}.png').stat().st_size > 0
        doc = (tuned / 'params' / f'{c}.yaml').read_text()
        assert 'tsmc_controller:' in doc and 'ros__parameters:' in doc
        lines = (tuned / 'params' / f'{c}.set').read_text().splitlines()
        # The --set lines of tsmc experiment, through the campaign's own parser.
        assert parse_sets(lines, (c,)) == {f'controller.{k}': v for k, v in best[c].items()}
    # The params file loads as a law file that the controller core accepts.
    from tsmc_ros.io.config import load_params
    from tsmc_ros.core.controllers import make_control_loop
    p = load_params(tuned / 'params' / 'tsmc.yaml', 'tsmc_controller')
    assert p.pop('controller_type') == 'tsmc' and p['rbf']['width'] == best['tsmc']['rbf.width']
    make_control_loop('tsmc', p)
    hist = _history(tuned)
    assert len(hist) == 2 * TRIALS and all(r['state'] == 'COMPLETE' for r in hist)
    assert [r['design'] for r in hist if r['trial'] == '0'] == ['default', 'default']
    # The same command again, fresh directory: the same trials, the same best.
    again = tmp_path / 'b'
    assert tune.main([TUNE_SPEC, '--out', str(again), *ARGS, *runner]) == 0
    assert (again / 'best.json').read_bytes() == (tuned / 'best.json').read_bytes()
    assert (again / 'best_trials.json').read_bytes() == (tuned / 'best_trials.json').read_bytes()
    assert _history(again) == hist


def _trials(db: Path) -> list[tuple[int, int, str]]:
    if not db.exists():
        return []
    con = sqlite3.connect(f'file:{db}?mode=ro', uri=True)
    try:
        return con.execute('SELECT study_id, number, state FROM trials').fetchall()
    except sqlite3.OperationalError:        # tables not created yet
        return []
    finally:
        con.close()


def test_sigkill_resume(tuned: Path, tmp_path: Path) -> None:
    out = tmp_path / 'killed'
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, '-m', 'tsmc_ros.cli', 'tune', TUNE_SPEC,
                             '--out', str(out), *ARGS], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    db = out / 'study.sqlite'
    try:
        # Kill once the second batch is being asked/evaluated (a trial number >= batch exists).
        while proc.poll() is None and not any(n >= 4 for _, n, _ in _trials(db)):
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    at_kill = _trials(db)
    assert any(state == 'RUNNING' for _, _, state in at_kill)    # it really died mid-study
    assert tune.main([TUNE_SPEC, '--out', str(out), *ARGS]) == 0
    hist = _history(out)
    assert sum(r['stale'] == 'True' for r in hist) == \
        sum(state == 'RUNNING' for _, _, state in at_kill)
    for c in ('tsmc', 'pd'):
        done = [r for r in hist if r['controller'] == c and r['stale'] == 'False']
        assert len(done) == TRIALS and all(r['state'] == 'COMPLETE' for r in done)
        keys = [k for k in done[0] if k.startswith('controller.')]
        assert len({tuple(r[k] for k in keys) for r in done}) == TRIALS    # nothing repeated
        assert sum(r['design'] == 'default' for r in done) == 1
    # A kill during an evaluation (not inside the few ms of telling a batch) resumes to the very
    # trials of the uninterrupted run.
    complete = {}
    for sid, _, state in at_kill:
        complete[sid] = complete.get(sid, 0) + (state == 'COMPLETE')
    if all(n % 4 == 0 for n in complete.values()):
        assert (out / 'best.json').read_bytes() == (tuned / 'best.json').read_bytes()
        fresh = [{k: v for k, v in r.items() if k not in ('trial', 'stale')}
                 for r in hist if r['stale'] == 'False']
        assert fresh == [{k: v for k, v in r.items() if k not in ('trial', 'stale')}
                         for r in _history(tuned)]


def _direct_objective(controller: str, params: dict[str, object], plants: dict) -> float:
    """Mean over plants of mean over joints of L2[e], e = q_d - y, from full in-process runs."""
    js = []
    for p in plants.values():
        draws = {k[len('plant.'):]: v for k, v in p['draws'].items()}
        pp = PlantParams.from_dict({**PlantParams.default().to_dict(), **draws})
        d = inprocess.run(controller, DURATION, plant_params=pp,
                          controller_params=unflatten(dict(params)), seed=p['seed'])
        idx = metrics.indices(d.t, d.q_d - d.y, d.t, d.u)
        js.append(np.mean([i.L2e for i in idx]))
    return float(np.mean(js))


def test_tuned_beats_default_on_its_objective(tuned: Path) -> None:
    best = json.loads((tuned / 'best.json').read_text())
    info = json.loads((tuned / 'best_trials.json').read_text())
    plants = json.loads((tuned / 'plants.json').read_text())
    assert list(plants)[0] == 'nominal' and len(plants) == 4
    for c in ('tsmc', 'pd'):
        j_best = _direct_objective(c, best[c], plants)
        j_default = _direct_objective(c, _hand_set(c), plants)
        assert j_best == pytest.approx(info[c]['value'], rel=1e-12)
        assert j_default == pytest.approx(info[c]['default_value'], rel=1e-12)
        assert j_best < j_default


def test_verdict_report_from_store(tuned: Path, tmp_path: Path) -> None:
    out = tmp_path / 'verdict'
    args = [VERDICT_SPEC, '--tuned', str(tuned), '--out', str(out), '--seeds', '3',
            '--duration', str(DURATION), '--controllers', CONTROLLERS, '--engine', 'serial',
            '--quiet']
    assert verdict.main(args) == 0
    con = sqlite3.connect(out / 'verdict.sqlite')
    rows = con.execute('SELECT design, controller, seed, status, params_json, L2e_joint1, '
                       'L2e_joint2, L2e_joint3, um_joint2 FROM runs').fetchall()
    assert len(rows) == 3 * 2 * 2 and all(r[3] == 'ok' for r in rows)
    assert {r[2] for r in rows} == {0, 1, 2}
    best = json.loads((tuned / 'best.json').read_text())
    for d, c, _, _, pj, *_ in rows:
        params = flatten(json.loads(pj)['controller_params'])
        want = {**flatten(default_params(c)), **_hand_set(c)}
        if d == 'tuned':
            want.update(best[c])
        assert params == want
    # Paired: one plant per seed, the same for every design and controller.
    plants = {}
    for _, _, s, _, pj, *_ in rows:
        plants.setdefault(s, set()).add(json.dumps(json.loads(pj)['plant'], sort_keys=True))
    assert all(len(v) == 1 for v in plants.values())
    rep = json.loads((out / 'report.json').read_text())
    md = (out / 'report.md').read_text()
    for d in ('tuned', 'default'):
        assert f'## Design: {d} (3 plants)' in md
        for c, label in (('tsmc', 'TSMC'), ('pd', 'PD')):
            sel = [r for r in rows if r[0] == d and r[1] == c]
            for j in range(3):
                cell = rep['tables'][d]['cells'][f'{c}/L2e_joint{j + 1}']
                assert cell['median'] == float(np.median([r[5 + j] for r in sel]))
                assert cell['lo'] <= cell['median'] <= cell['hi']
            um2 = rep['tables'][d]['cells'][f'{c}/um_joint2']['median']
            assert um2 == float(np.median([r[8] for r in sel]))
            section = md.split(f'## Design: {d}')[1].split('## Design')[0]
            for j in range(3):
                row = next(ln for ln in section.splitlines()
                           if ln.startswith(f'| {label} | {j + 1} |'))
                assert len(row.split('|')) == 2 + 2 + 4
                for k, name in enumerate(('L2e', 'eF', 'L2u', 'um')):
                    cell = rep['tables'][d]['cells'][f'{c}/{name}_joint{j + 1}']
                    text = f"{cell['median']:.3g} [{cell['lo']:.3g}, {cell['hi']:.3g}]"
                    assert row.split('|')[3 + k].strip() in (text, f'**{text}**')
        by_seed = {(r[1], r[2]): r for r in rows if r[0] == d}
        share = np.mean([by_seed[('tsmc', s)][5] < by_seed[('pd', s)][5] for s in range(3)])
        assert rep['wins'][d]['tsmc<pd/L2e_joint1'] == share
    # The tuning's objective, paired tuned vs default, from the store.
    for c in ('tsmc', 'pd'):
        j = {(r[0], r[2]): np.mean(r[5:8]) for r in rows if r[1] == c}
        share = np.mean([j[('tuned', s)] < j[('default', s)] for s in range(3)])
        assert rep['objective']['pairs'][f'tuned<default/{c}']['share'] == share
    assert '## Objective of the tuning on the held-out plants' in md
    # Rerun: nothing missing, nothing added; the report is rebuilt from the store alone.
    assert verdict.main(args) == 0
    assert con.execute('SELECT count(*) FROM runs').fetchone()[0] == 12
    con.close()
    (out / 'report.md').unlink()
    assert verdict.main(['report', str(out)]) == 0
    assert (out / 'report.md').read_text() == md


def _verdict_rows(out: Path) -> dict[str, tuple[object, ...]]:
    con = sqlite3.connect(out / 'verdict.sqlite')
    try:
        cur = con.execute('SELECT * FROM runs')
        names = [d[0] for d in cur.description]
        return {r[0]: tuple(v for n, v in zip(names, r) if n != 'wall_s') for r in cur}
    finally:
        con.close()


def test_verdict_is_the_same_with_either_runner(tuned: Path, tmp_path: Path) -> None:
    """--runner single and --runner batch (chunks of at most 5, mixing designs and seeds) store
    the same rows and write the same report."""
    outs = {}
    for name, extra in (('single', ['--runner', 'single']), ('batch', ['--batch-size', '5'])):
        outs[name] = tmp_path / name
        assert verdict.main([VERDICT_SPEC, '--tuned', str(tuned), '--out', str(outs[name]),
                             '--seeds', '3', '--duration', str(DURATION), '--controllers',
                             CONTROLLERS, '--engine', 'serial', '--quiet', *extra]) == 0
    single, batch = _verdict_rows(outs['single']), _verdict_rows(outs['batch'])
    assert len(single) == 12 and batch.keys() == single.keys()
    for k, row in batch.items():             # the indices to BATCH_REL, the rest equal
        for a, b in zip(row, single[k]):
            if isinstance(a, float) and isinstance(b, float):
                assert a == pytest.approx(b, rel=BATCH_REL, abs=1e-15), (k, a, b)
            else:
                assert a == b, (k, a, b)
    # the report's rounded figures are the same
    assert (outs['batch'] / 'report.md').read_text() == (outs['single'] / 'report.md').read_text()


def test_batch_size_needs_the_batch_runner(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:
    out = tmp_path / 'out'
    for main, spec in ((tune.main, TUNE_SPEC), (verdict.main, VERDICT_SPEC)):
        assert main([spec, '--out', str(out), '--engine', 'serial', '--runner', 'single',
                     '--batch-size', '4']) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and '--batch-size' in err, err
        assert not out.exists()


def test_shipped_specs_pin_the_hand_set_design() -> None:
    """The shipped specs resolve the same runs whatever config/<type>.yaml ships: the verdict's
    default design is the hand-set one, a tuned design's values override the spec's fixed keys,
    and the tuning's trial 0 and input scales start from the hand-set design."""
    from tsmc_ros.tools.tuning.spec import load_spec
    vspec = load_spec(VERDICT_SPEC, 'verdict').replace_campaign(seeds=(0,))
    tsmc_tuned = {'rbf.width': 1.8086, 'rbf.input_min': [-2.8785, -3.306, -4.656, -33.63],
                  'rbf.input_max': [2.8785, 3.306, 4.656, 33.63],
                  'velocity_filter.time_constant': 0.013425}
    best = {'tsmc': tsmc_tuned, 'lsmc': {'rbf.width': 1.0084},
            'pd': {'velocity_filter.time_constant': 0.0298}}
    runs = {(d, r.controller): r for d, r in verdict.verdict_runs(vspec, best)}
    assert len(runs) == 6 and all(not r.error for r in runs.values())
    for c in ('tsmc', 'lsmc', 'pd'):
        default = flatten(runs[('default', c)].controller_params)
        tuned = flatten(runs[('tuned', c)].controller_params)
        for k, v in _hand_set(c).items():
            assert default[k] == v, (c, k)
            assert tuned[k] == best[c].get(k, v), (c, k)
        # Only the design keys differ from the shipped config: the gains are the paper's.
        config = flatten(default_params(c))
        assert {k for k in default if default[k] != config[k]} <= set(HAND_SET)
    # The shipped defaults are not the hand-set design any more, so the pin is what holds.
    assert flatten(default_params('tsmc'))['rbf.width'] != HAND_SET['rbf.width']
    tspec = load_spec(TUNE_SPEC, 'tune')
    for c in ('tsmc', 'lsmc', 'pd'):
        dims = tune._dims(tspec, c)
        first = tune._default_values(tspec, c, dims)
        for d in dims:
            want = 1.0 if d.key.startswith('controller.rbf.input_scale.') \
                else HAND_SET[d.key[len('controller.'):]]
            assert first[d.key] == want, (c, d.key)
        if c == 'pd':
            assert set(first) == {'controller.velocity_filter.time_constant'}
            continue
        scales = {**first, 'controller.rbf.input_scale.q': 2.0,
                  'controller.rbf.input_scale.q_r_ddot': 0.5}
        run = tune.training_runs(tspec, c, scales)[0]
        p = flatten(run.controller_params)
        # Group-wise scales of the hand-set ranges, broadcast to the 3 joints (q, q_dot, q_r_dot,
        # q_r_ddot): 2 x 1.5, 1 x 1.5, 1 x 3, 0.5 x 30.
        assert p['rbf.input_max'] == [3.0, 1.5, 3.0, 15.0]
        assert p['rbf.input_min'] == [-3.0, -1.5, -3.0, -15.0]
        assert p['rbf.width'] == 1.0


@pytest.mark.parametrize('text, needle', [
    ('bogus: 1\n', 'bogus: unknown key'),
    ('search: {}\n', 'search: empty'),
    ('search:\n  controller.rbf.width: {low: 2.0, high: 1.0}\n', 'search.controller.rbf.width'),
    ('search:\n  plant.payload_mass: {low: 0.0, high: 1.0}\n', 'controller keys only'),
    ('search:\n  controller.rbf.input_scale.x: {low: 0.5, high: 2}\n', 'unknown input group'),
    ('random:\n  plant.payload_mass: {dist: gamma}\n', 'random.plant.payload_mass.dist'),
    ('controllers: [tsmc, mpc]\n', "unknown controller 'mpc'"),
    ('duration: -1\n', 'duration: expected a positive'),
    ('duration: 1\nduration: 2\n', 'duplicate key'),
    ('tune: {trials: 0}\n', 'tune.trials'),
    ('grid:\n  plant.payload_mass: [0.0, 1.0]\n', 'grid: not used'),
])
def test_bad_tune_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                       needle: str) -> None:
    base = {'name': 'x', 'duration': 0.2, 'controllers': '[tsmc]',
            'search': '\n  controller.rbf.width: {low: 0.5, high: 2.0}'}
    keys = {ln.split(':')[0] for ln in text.splitlines() if ln and not ln.startswith(' ')}
    body = ''.join(f'{k}: {v}\n' for k, v in base.items() if k not in keys) + text
    spec = tmp_path / 'bad.yaml'
    spec.write_text(body)
    out = tmp_path / 'out'
    assert tune.main([str(spec), '--out', str(out), '--engine', 'serial']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and str(spec) in err, err
    assert not out.exists()


def test_bad_verdict_input(tuned: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'out'
    spec = tmp_path / 'v.yaml'
    text, count = re.subn(r'^seeds: \d+', 'seeds: [5, 1002]', Path(VERDICT_SPEC).read_text(),
                          flags=re.M)
    assert count == 1
    spec.write_text(text.replace('training_spec: tune.yaml', f'training_spec: {TUNE_SPEC}'))
    cases = [([str(spec), '--tuned', str(tuned)], 'held-out plants must be disjoint'),
             ([VERDICT_SPEC, '--tuned', str(tuned)], "no tuned design for controller 'lsmc'"),
             ([VERDICT_SPEC], 'needs --tuned'),
             ([VERDICT_SPEC, '--tuned', str(tmp_path / 'nope')], 'cannot read the tuned')]
    for args, needle in cases:
        assert verdict.main([*args, '--out', str(out), '--engine', 'serial']) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
        assert not out.exists()


def test_bad_tune_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'out'
    cases = [(['--storage', 'nope'], '--storage'),
             (['--storage', 'postgresql://nobody@127.0.0.1:1/none'], 'cannot open'),
             (['--controllers', 'tsmc,mpc'], '--controllers'),
             (['--trials', '0'], '--trials'),
             (['--duration', '-1'], '--duration')]
    for extra, needle in cases:
        assert tune.main([TUNE_SPEC, '--out', str(out), '--engine', 'serial', *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
        assert not out.exists()


def test_verdict_on_the_six_joint_arm_reports_every_joint(tmp_path: Path) -> None:
    """The PUMA 560 verdict spec (plant.arm fixed): the store holds the indices of all six joints
    and the report one row per joint and controller (a 3-joint store would drop joints 4-6)."""
    for name in ('verdict_puma560.yaml', 'tune_puma560.yaml'):
        text = (ROOT / 'config' / 'campaigns' / name).read_text()
        (tmp_path / name).write_text(text.replace('designs: [tuned, default]', 'designs: [default]'))
    out = tmp_path / 'verdict'
    assert verdict.main([str(tmp_path / 'verdict_puma560.yaml'), '--out', str(out), '--seeds', '2',
                         '--duration', '0.2', '--controllers', 'tsmc,pd', '--engine', 'serial',
                         '--quiet']) == 0
    con = sqlite3.connect(out / 'verdict.sqlite')
    rows = con.execute('SELECT status, L2e_joint6, params_json FROM runs').fetchall()
    con.close()
    assert len(rows) == 4 and all(r[0] == 'ok' and r[1] is not None and r[1] > 0 for r in rows)
    assert {json.loads(r[2])['plant']['arm'] for r in rows} == {'puma560'}
    md = (out / 'report.md').read_text()
    for label in ('TSMC', 'PD'):
        assert [j for j in range(1, 8) if f'| {label} | {j} |' in md] == [1, 2, 3, 4, 5, 6]
    assert '(joints 1 / 2 / 3 / 4 / 5 / 6)' in md
