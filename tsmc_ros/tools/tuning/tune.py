"""``tsmc tune SPEC.yaml --out DIR``: equal-budget tuning of each controller's free choices.

Protocol (docs/TUNING.md):

* one Optuna study per controller (``<spec name>-<controller>``) in ``DIR/study.sqlite`` (or
  ``--storage URL``); TPE, seeded; the same trial count and the same training plants (the nominal
  plant and the spec's Monte Carlo draws) for every controller;
* trial 0 of every study is the base design (config defaults with the spec's ``fixed``
  controller keys; the shipped spec pins the hand-set design there), so the tuning never
  reports a design worse than its baseline on its own objective;
* objective J = mean over training plants of the mean over joints of L2[e] (rad);
* a trial is FAILED (Optuna ``TrialState.FAIL``, reason in the user attribute ``fail_reason``)
  when a run diverges or raises, or clamps the current on more than ``tune.saturation_limit``
  of its (sample, joint) pairs. Failed, not penalised: a made-up penalty value would show in the
  history as if it were a measured L2[e];
* batches: each round asks ``tune.batch`` trials of every study, evaluates all their runs in one
  engine map (``--runner batch``, the default: chunks of runs simulated together, see
  :mod:`tsmc_ros.tools.campaign.runner`; ``--runner single``: one PyBullet task per run; see
  docs/CAMPAIGNS.md for how far their rows agree), and tells the studies in trial order. Before
  each batch the study gets a fresh TPE sampler seeded from (``tune.sampler_seed``, controller,
  trials before the batch), so a batch
  depends on the stored history alone: a rerun and a run resumed after a client died during an
  evaluation ask the same parameters as an uninterrupted run, whatever the engine and the
  worker count (a client killed in the milliseconds while it tells a batch leaves that batch
  partly told; the resumed run completes the batch, with other parameters for its rest);
* resume: trials left RUNNING by a client that died are told FAIL with the user attribute
  ``stale = true`` and do not count (TPE ignores failed trials); the study continues until it
  has ``trials`` finished (complete or failed, not stale) trials.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import zlib
from pathlib import Path
from typing import Any

import yaml

from tsmc_ros.tools.campaign.engine import (add_engine_options, add_runner_options, engine_kind,
                                            open_engine)
from tsmc_ros.tools.campaign.resolve import ResolvedRun, resolve_params
from tsmc_ros.io.config import flatten
from tsmc_ros.core.controllers import PARAMS_NODE, default_params
from tsmc_ros.errors import SpecError, TsmcError
from tsmc_ros.tools.tuning.spec import (SCALE_PREFIX, Spec, base_params, load_spec, resolve,
                                  trial_point, training_plants)

Row = dict[str, Any]          # a run's row fragment from tsmc_ros.tools.campaign.runner.execute
STALE = 'stale'
FAIL_REASON = 'fail_reason'


def training_runs(spec: Spec, controller: str, values: dict[str, float]) -> list[ResolvedRun]:
    """The runs of one trial: one per training plant (nominal first, then the seeds)."""
    point = trial_point(controller, values, spec.campaign.fixed)
    return [resolve(spec, controller, seed, point) for _, seed in training_plants(spec)]


def objective(rows: list[Row | BaseException], limit: float) -> tuple[float | None, str]:
    """(J, '') or (None, reason): J = mean over plants of mean over joints of L2[e] (rad)."""
    js = []
    for i, r in enumerate(rows):
        if isinstance(r, BaseException):
            return None, f'plant {i}: {type(r).__name__}: {r}'
        if r['status'] != 'ok':
            return None, f'plant {i}: {r["error"]}'
        l2e = [v for k, v in r.items() if k.startswith('L2e_')]
        share = r['saturation_count'] / (r['steps'] * len(l2e))
        if share > limit:
            return None, (f'plant {i}: current clamped on {100 * share:.1f} % of samples '
                          f'(limit {100 * limit:g} %)')
        js.append(sum(l2e) / len(l2e))
    return sum(js) / len(js), ''


def _study_name(spec: Spec, controller: str) -> str:
    return f'{spec.name}-{controller}'


def _dims(spec: Spec, controller: str) -> list[Any]:
    """Search dimensions that apply to ``controller`` (rbf.* not for PD)."""
    keys = set(flatten(default_params(controller)))
    return [d for d in spec.search
            if d.key[len('controller.'):] in keys
            or (d.key.startswith(SCALE_PREFIX) and 'rbf.input_min' in keys)]


def _default_values(spec: Spec, controller: str, dims: list[Any]) -> dict[str, float]:
    """Trial 0: the base design (config defaults with the spec's fixed keys), scales 1."""
    base = base_params(controller, spec.campaign.fixed)
    out = {}
    for d in dims:
        v = 1.0 if d.key.startswith(SCALE_PREFIX) else float(base[d.key[len('controller.'):]])
        out[d.key] = min(max(v, d.low), d.high)
    return out


class _Study:
    """One controller's study and the helpers around it."""

    def __init__(self, spec: Spec, controller: str, storage: Any, trials: int) -> None:
        import optuna
        self.optuna = optuna
        self.spec, self.controller, self.trials = spec, controller, trials
        self.dims = _dims(spec, controller)
        self.study = optuna.create_study(storage=storage, study_name=_study_name(spec, controller),
                                         direction='minimize', load_if_exists=True)
        self.stale = self._mark_stale()
        TS = optuna.trial.TrialState
        if not self.finished() and not self.study.get_trials(deepcopy=False,
                                                             states=(TS.WAITING,)):
            self.study.enqueue_trial(_default_values(spec, controller, self.dims),
                                     user_attrs={'design': 'default'})

    def _mark_stale(self) -> int:
        TS = self.optuna.trial.TrialState
        n = 0
        for t in self.study.get_trials(deepcopy=False, states=(TS.RUNNING,)):
            self.study._storage.set_trial_user_attr(t._trial_id, STALE, True)
            self.study.tell(t.number, state=TS.FAIL)
            n += 1
        return n

    def finished(self) -> int:
        TS = self.optuna.trial.TrialState
        return sum(1 for t in self.study.get_trials(deepcopy=False, states=(TS.COMPLETE, TS.FAIL))
                   if not t.user_attrs.get(STALE))

    def ask(self) -> list[Any]:
        """Ask the rest of the current batch: batch - (finished mod batch) trials, capped to the
        trials still to run (a batch cut short by a dead client is completed, so later batches
        start where an uninterrupted run's do)."""
        done = self.finished()
        b = self.spec.batch
        k = min(b - done % b, self.trials - done)
        start = done - done % b                   # trials finished before this batch
        seed = zlib.crc32(f'{self.spec.sampler_seed}/{self.controller}/{start}'.encode())
        self.study.sampler = self.optuna.samplers.TPESampler(
            seed=seed, n_startup_trials=self.spec.startup_trials, constant_liar=True)
        out = []
        for _ in range(k):
            trial = self.study.ask()
            for d in self.dims:
                trial.suggest_float(d.key, d.low, d.high, log=d.log)
            out.append(trial)
        return out

    def tell(self, trial: Any, rows: list[Row | BaseException]) -> None:
        value, reason = objective(rows, self.spec.saturation_limit)
        trial.set_user_attr('wall_s', sum(r['wall_s'] for r in rows if isinstance(r, dict)))
        if value is None:
            trial.set_user_attr(FAIL_REASON, reason)
            self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)
        else:
            self.study.tell(trial, value)


def tune(spec: Spec, out: Path, *, engine: Any, storage: str | None = None,
         quiet: bool = False, runner: str = 'batch', batch_size: int | None = None
         ) -> dict[str, dict[str, Any]]:
    """Run (or continue) every controller's study to ``spec.trials`` on ``engine`` (an engine
    of :func:`tsmc_ros.tools.campaign.engine.open_engine`), the runs of each round through
    ``runner`` (:func:`tsmc_ros.tools.campaign.runner.map_runs`); write the outputs."""
    import optuna

    from tsmc_ros.tools.campaign.runner import map_runs
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out.mkdir(parents=True, exist_ok=True)
    url = storage or f'sqlite:///{(out / "study.sqlite").resolve()}'
    rdb = optuna.storages.RDBStorage(url)
    studies = [_Study(spec, c, rdb, spec.trials) for c in spec.controllers]
    for s in studies:
        if s.stale and not quiet:
            print(f'tsmc tune: {s.controller}: {s.stale} stale trial(s) of an interrupted client '
                  'marked failed (stale) and asked anew', file=sys.stderr)
    bar = None
    if not quiet:
        from tqdm import tqdm
        bar = tqdm(total=spec.trials * len(studies), desc='trials', unit='trial',
                   initial=sum(min(s.finished(), spec.trials) for s in studies))
    try:
        while True:
            asked = [(s, s.ask()) for s in studies if s.finished() < spec.trials]
            if not asked:
                break
            runs: list[ResolvedRun] = []
            slots: list[tuple[_Study, Any, int, int]] = []
            for s, trials in asked:
                for t in trials:
                    rs = training_runs(spec, s.controller, dict(t.params))
                    slots.append((s, t, len(runs), len(rs)))
                    runs.extend(rs)
            results = map_runs(engine, runs, runner, batch_size)
            for s, t, i0, m in slots:                 # trial order within each study
                s.tell(t, results[i0:i0 + m])
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return write_outputs(spec, out, studies)


def best_params(spec: Spec, controller: str, values: dict[str, float]) -> dict[str, Any]:
    """Flat controller parameters of a trial's values (what best.json holds): the spec's fixed
    controller keys that apply to ``controller``, then the trial's."""
    from tsmc_ros.tools.campaign.resolve import controller_overrides
    fixed = controller_overrides(controller, {k: v for k, v in spec.campaign.fixed.items()
                                              if k.startswith('controller.')})
    trial = {k[len('controller.'):]: v
             for k, v in trial_point(controller, values, spec.campaign.fixed).items()}
    # Trial keys first: best.json keeps the key order it had before the spec fixed the base.
    return {**trial, **{k: v for k, v in fixed.items() if k not in trial}}


def write_outputs(spec: Spec, out: Path, studies: list[_Study]) -> dict[str, dict[str, Any]]:
    """best.json, best_trials.json, params/<c>.yaml and .set, trials.csv, figures/."""
    import optuna
    TS = optuna.trial.TrialState
    best: dict[str, dict[str, Any]] = {}
    info: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    keys = [d.key for d in spec.search]
    (out / 'params').mkdir(exist_ok=True)
    (out / 'figures').mkdir(exist_ok=True)
    for s in studies:
        trials = s.study.get_trials(deepcopy=False)
        done = [t for t in trials if t.state == TS.COMPLETE]
        for t in trials:
            rows.append({'controller': s.controller, 'trial': t.number, 'state': t.state.name,
                         'value': '' if t.value is None else repr(t.value),
                         **{k: t.params.get(k, '') for k in keys},
                         'design': t.user_attrs.get('design', ''),
                         'stale': bool(t.user_attrs.get(STALE, False)),
                         'fail_reason': t.user_attrs.get(FAIL_REASON, ''),
                         'wall_s': t.user_attrs.get('wall_s', '')})
        if not done:
            info[s.controller] = {'trial': None, 'value': None}
            continue
        b = min(done, key=lambda t: (t.value, t.number))
        default = next((t for t in done if t.user_attrs.get('design') == 'default'), None)
        flat = best_params(spec, s.controller, dict(b.params))
        best[s.controller] = flat
        info[s.controller] = {'trial': b.number, 'value': b.value, 'search': dict(b.params),
                              'default_value': None if default is None else default.value,
                              'complete': len(done),
                              'failed': sum(1 for t in trials if t.state == TS.FAIL
                                            and not t.user_attrs.get(STALE)),
                              'stale': sum(1 for t in trials if t.user_attrs.get(STALE))}
        merged, _ = resolve_params(s.controller, {f'controller.{k}': v for k, v in flat.items()})
        doc = {PARAMS_NODE: {'ros__parameters': {'controller_type': s.controller, **merged}}}
        (out / 'params' / f'{s.controller}.yaml').write_text(
            f'# {s.controller} design tuned by tsmc tune ({spec.name}, trial {b.number}, '
            f'J = {b.value:.6g} rad)\n' + yaml.safe_dump(doc, sort_keys=False))
        (out / 'params' / f'{s.controller}.set').write_text(''.join(
            f'controller.{k}={json.dumps(v)}\n' for k, v in flat.items()))
        _history_figure(s.controller, done, out / 'figures' / f'history_{s.controller}.png')
    (out / 'best.json').write_text(json.dumps(best, indent=2) + '\n')
    (out / 'best_trials.json').write_text(json.dumps(info, indent=2) + '\n')
    with (out / 'trials.csv').open('w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=['controller', 'trial', 'state', 'value', *keys,
                                          'design', 'stale', 'fail_reason', 'wall_s'])
        w.writeheader()
        w.writerows(rows)
    plants = {}
    for (name, seed), r in zip(training_plants(spec), training_runs(spec, spec.controllers[0], {})):
        plants[name] = {'seed': r.seed, 'draws': {k: v for k, v in r.point.items()
                                                  if k.startswith('plant.')},
                        'plant': r.plant.to_dict() if r.plant is not None else None}
    (out / 'plants.json').write_text(json.dumps(plants, indent=2) + '\n')
    return best


def _history_figure(controller: str, done: list[Any], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    xs = [t.number for t in done]
    ys = [t.value * 1e3 for t in done]
    best = [min(ys[:i + 1]) for i in range(len(ys))]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(xs, ys, 'o', ms=4, alpha=0.6, label='trial')
    ax.step(xs, best, where='post', color='C3', label='best so far')
    ax.set_xlabel('trial')
    ax.set_ylabel('J = mean L2[e] (mrad)')
    ax.set_yscale('log')
    ax.set_title(f'{controller}: optimisation history')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='tsmc tune', description=__doc__.split('\n\n')[0])
    ap.add_argument('spec', help='tuning spec (YAML), e.g. config/campaigns/tune.yaml')
    ap.add_argument('--out', required=True, type=Path, help='output directory (resumable)')
    ap.add_argument('--trials', type=int, help='trials per controller (overrides tune.trials)')
    ap.add_argument('--duration', type=float, help='s of sim time per run (overrides duration)')
    ap.add_argument('--controllers', help='comma-separated subset of the spec controllers')
    ap.add_argument('--quiet', action='store_true', help='no progress bar')
    add_engine_options(ap)
    add_runner_options(ap)
    ap.add_argument('--storage', help='Optuna storage URL (default sqlite:///DIR/study.sqlite)')
    return ap.parse_args(argv)


def resolve_spec(args: argparse.Namespace) -> Spec:
    """The spec with the command-line overrides applied and checked."""
    import dataclasses
    spec = load_spec(args.spec, 'tune')
    if args.trials is not None:
        if args.trials <= 0:
            raise SpecError(f'--trials: must be > 0, got {args.trials}')
        spec = dataclasses.replace(spec, trials=args.trials)
    return spec.with_options(duration=args.duration, controllers=args.controllers,
                             workers=args.workers, scheduler=args.scheduler, engine=args.engine)


def _check_storage(url: str) -> None:
    """SpecError unless ``url`` is an RDB URL Optuna can open (e.g. postgresql://, sqlite:///)."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if '://' not in url:
        raise SpecError(f'--storage {url!r}: expected a database URL such as '
                        'sqlite:///path/study.sqlite or postgresql://user@host/db')
    try:
        optuna.storages.RDBStorage(url)
    except Exception as exc:  # noqa: BLE001 (any driver or connection problem: one line)
        raise SpecError(f'--storage {url!r}: cannot open: {str(exc).splitlines()[0]}') from None


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.runner == 'single' and args.batch_size is not None:
            raise SpecError('--batch-size applies to --runner batch, not to --runner single')
        spec = resolve_spec(args)
        if args.out.exists() and not args.out.is_dir():
            raise SpecError(f'--out {args.out}: exists and is not a directory')
        if args.storage is not None:
            _check_storage(args.storage)
        kind = engine_kind(args)
    except TsmcError as exc:
        print(f'tsmc tune: error: {exc}', file=sys.stderr)
        return 2
    try:
        with open_engine(kind, workers=args.workers, scheduler=args.scheduler) as engine:
            best = tune(spec, args.out, engine=engine, storage=args.storage, quiet=args.quiet,
                        runner=args.runner, batch_size=args.batch_size)
    except TsmcError as exc:
        print(f'tsmc tune: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('tsmc tune: interrupted; finished trials are kept in the study, rerun the same '
              'command to continue', file=sys.stderr)
        return 130
    if not args.quiet:
        info = json.loads((args.out / 'best_trials.json').read_text())
        for c in spec.controllers:
            i = info.get(c, {})
            if i.get('value') is None:
                print(f'{c}: no complete trial')
            else:
                d = i['default_value']
                print(f'{c}: best trial {i["trial"]} J = {i["value"] * 1e3:.4f} mrad (default '
                      f'{"failed" if d is None else f"{d * 1e3:.4f} mrad"}): {best[c]}')
        print(f'wrote {args.out}/best.json, params/, trials.csv, figures/')
    return 0


if __name__ == '__main__':
    sys.exit(main())
