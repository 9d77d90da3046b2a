"""Specs of the tuning and the verdict: a campaign spec plus a few keys of their own. Pure.

The campaign keys (``name``, ``duration``, ``controllers``, ``seeds``, ``reference``, ``fixed``,
``random``) mean what they mean for ``tsmc campaign`` and are validated by the campaign's own
:func:`~tsmc_ros.tools.campaign.spec.spec_from_dict` (so the draws, the paired seeds and the error
messages are the campaign's). ``grid`` is refused: the tuner's trials and the verdict's designs
take its place. The extra keys:

``tsmc tune``
    ``nominal`` (bool, default true: the plant without draws is a training plant too),
    ``search`` (``controller.<key>: {low, high, log}``; ``controller.rbf.input_scale.<group>``,
    group q, q_dot, q_r_dot, q_r_ddot, scales that group's entries of the base design's
    ``rbf.input_min``/``rbf.input_max``), ``tune`` (trials, batch, startup_trials,
    sampler_seed, saturation_limit).
``tsmc verdict``
    ``designs`` (list of ``default`` = the base design and ``tuned`` = the ``best.json`` of
    ``--tuned`` over it), ``training_spec`` (the tuning spec, relative to this file: its seeds
    must be disjoint from the verdict's).

The base design of a controller (:func:`base_params`) is ``config/<type>.yaml`` updated with the
spec's ``fixed`` controller keys. The shipped specs pin the hand-set design that came before
tuning there, so their trials and designs do not move when the shipped defaults change. A
searched key may also be fixed: the fixed value is then the base (trial 0), not a constraint.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from tsmc_ros.tools.campaign import spec as cspec
from tsmc_ros.tools.campaign.resolve import ResolvedRun, resolve_run
from tsmc_ros.io.config import flatten
from tsmc_ros.core.controllers import default_params
from tsmc_ros.errors import ParameterError, SpecError

INPUT_GROUPS: tuple[str, ...] = ('q', 'q_dot', 'q_r_dot', 'q_r_ddot')
SCALE_PREFIX = 'controller.rbf.input_scale.'
TUNE_KEYS = ('nominal', 'search', 'tune')
VERDICT_KEYS = ('designs', 'training_spec')
DESIGNS = ('default', 'tuned')
TUNE_OPTIONS: dict[str, Any] = {'trials': 50, 'batch': 4, 'startup_trials': 10,
                                'sampler_seed': 0, 'saturation_limit': 0.05}


@dataclass(frozen=True)
class SearchDim:
    """One search key: a float in [low, high], sampled on a log scale if ``log``."""

    key: str            # controller.<...>
    low: float
    high: float
    log: bool = False


@dataclass(frozen=True)
class Spec:
    """A validated tuning or verdict spec: the campaign part and the extra keys."""

    path: str
    kind: str                                  # 'tune' | 'verdict'
    campaign: cspec.CampaignSpec
    nominal: bool = True
    search: tuple[SearchDim, ...] = ()
    trials: int = 50
    batch: int = 4
    startup_trials: int = 10
    sampler_seed: int = 0
    saturation_limit: float = 0.05             # max share of (sample, joint) pairs clamped
    designs: tuple[str, ...] = ()
    training_spec: str = ''

    @property
    def name(self) -> str:
        return self.campaign.name

    @property
    def controllers(self) -> tuple[str, ...]:
        return self.campaign.controllers

    @property
    def seeds(self) -> tuple[int, ...]:
        return self.campaign.seeds

    @property
    def duration(self) -> float:
        return self.campaign.duration

    def replace_campaign(self, **kw: Any) -> 'Spec':
        """This spec with campaign fields replaced (command-line overrides)."""
        return dataclasses.replace(self, campaign=dataclasses.replace(self.campaign, **kw))

    def with_options(self, *, duration: float | None, controllers: str | None,
                     workers: int | None, scheduler: str | None, engine: str) -> 'Spec':
        """This spec with the options ``tsmc tune`` and ``tsmc verdict`` share applied
        (``--duration``, ``--controllers a,b``), after checking them and ``--workers``,
        ``--scheduler`` / ``--engine``; SpecError names the option."""
        kw: dict[str, Any] = {}
        if duration is not None:
            if not math.isfinite(duration) or duration <= 0:
                raise SpecError(f'--duration: must be > 0, got {duration}')
            kw['duration'] = duration
        if controllers is not None:
            cs = tuple(c for c in controllers.split(',') if c)
            bad = [c for c in cs if c not in self.controllers]
            if not cs or bad:
                raise SpecError(f'--controllers: {bad or controllers!r} not in the spec '
                                f'controllers {list(self.controllers)}')
            kw['controllers'] = cs
        if workers is not None and workers <= 0:
            raise SpecError(f'--workers: must be > 0, got {workers}')
        if scheduler is not None and engine == 'serial':
            raise SpecError('--scheduler and --engine serial exclude each other')
        return self.replace_campaign(**kw)


@dataclass(frozen=True)
class _NoDraws:
    """The spec's fixed overrides without its random draws: the nominal plant."""

    duration: float
    reference: str
    fixed: dict[str, Any]
    random: dict[str, Any] = field(default_factory=dict)


def _where(path: str, key: str) -> str:
    return f'{path}: {key}'


def _num(path: str, key: str, v: Any, *, positive: bool = False, integer: bool = False) -> Any:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(f'{_where(path, key)}: expected a finite number, got {v!r}')
    if integer and int(v) != v:
        raise SpecError(f'{_where(path, key)}: expected an integer, got {v!r}')
    if positive and v <= 0:
        raise SpecError(f'{_where(path, key)}: must be > 0, got {v!r}')
    return int(v) if integer else float(v)


def _read(path: str | Path) -> dict[str, Any]:
    """The YAML document, with the campaign loader's rules (duplicate keys refused)."""
    doc = cspec.read_document(path)
    if not isinstance(doc, dict):
        raise SpecError(f'{Path(path)}: the spec must be a mapping of keys')
    return doc


def _search(path: str, raw: Any, controllers: tuple[str, ...],
            fixed: Mapping[str, Any]) -> tuple[SearchDim, ...]:
    if not isinstance(raw, dict) or not raw:
        raise SpecError(f'{_where(path, "search")}: empty or not a mapping (nothing to tune)')
    out = []
    for key, v in raw.items():
        where = f'search.{key}'
        if not isinstance(key, str) or not key.startswith('controller.'):
            raise SpecError(f'{_where(path, where)}: the search space holds controller keys only')
        if key.startswith(SCALE_PREFIX):
            if key[len(SCALE_PREFIX):] not in INPUT_GROUPS:
                raise SpecError(f'{_where(path, where)}: unknown input group; one of '
                                f'{", ".join(INPUT_GROUPS)}')
            if not any('rbf.input_min' in flatten(default_params(c)) for c in controllers):
                raise SpecError(f'{_where(path, where)}: no controller of the spec has a network')
        else:
            info = cspec.key_info(key, controllers, _where(path, where))
            if info.kind != 'number':
                raise SpecError(f'{_where(path, where)}: only scalar float keys can be searched')
        if not isinstance(v, dict) or not {'low', 'high'} <= set(v) <= {'low', 'high', 'log'}:
            raise SpecError(f'{_where(path, where)}: expected {{low, high[, log]}}, got {v!r}')
        lo = _num(path, f'{where}.low', v['low'])
        hi = _num(path, f'{where}.high', v['high'])
        log = v.get('log', False)
        if not isinstance(log, bool):
            raise SpecError(f'{_where(path, where)}.log: expected true or false, got {log!r}')
        if lo >= hi:
            raise SpecError(f'{_where(path, where)}: low ({lo:g}) must be < high ({hi:g})')
        if log and lo <= 0:
            raise SpecError(f'{_where(path, where)}.low: a log scale needs low > 0')
        out.append(SearchDim(key, lo, hi, log))
    return tuple(out)


def load_spec(path: str | Path, kind: str) -> Spec:
    """Read and validate a ``kind`` ('tune' or 'verdict') spec; SpecError naming file and key."""
    p = str(path)
    doc = _read(path)
    own = TUNE_KEYS if kind == 'tune' else VERDICT_KEYS
    if 'grid' in doc:
        raise SpecError(f'{_where(p, "grid")}: not used by tsmc {kind} (the '
                        f'{"trials" if kind == "tune" else "designs"} take its place)')
    extra = {k: doc.pop(k) for k in list(doc) if k in own}
    for k in doc:
        if k not in cspec.TOP_KEYS:
            raise SpecError(f'{_where(p, str(k))}: unknown key; known: '
                            f'{", ".join(k for k in (*cspec.TOP_KEYS, *own) if k != "grid")}')
    camp = cspec.spec_from_dict(doc, p)
    if kind == 'tune':
        nominal = extra.get('nominal', True)
        if not isinstance(nominal, bool):
            raise SpecError(f'{_where(p, "nominal")}: expected true or false, got {nominal!r}')
        search = _search(p, extra.get('search'), camp.controllers, camp.fixed)
        opts = extra.get('tune') or {}
        if not isinstance(opts, dict):
            raise SpecError(f'{_where(p, "tune")}: expected a mapping of {", ".join(TUNE_OPTIONS)}')
        for k in opts:
            if k not in TUNE_OPTIONS:
                raise SpecError(f'{_where(p, f"tune.{k}")}: unknown key; known: '
                                f'{", ".join(TUNE_OPTIONS)}')
        o = {**TUNE_OPTIONS, **opts}
        for k in ('trials', 'batch', 'startup_trials'):
            o[k] = _num(p, f'tune.{k}', o[k], integer=True, positive=True)
        o['sampler_seed'] = _num(p, 'tune.sampler_seed', o['sampler_seed'], integer=True)
        o['saturation_limit'] = _num(p, 'tune.saturation_limit', o['saturation_limit'],
                                     positive=True)
        spec = Spec(path=p, kind=kind, campaign=camp, nominal=nominal, search=search, **o)
    else:
        designs = extra.get('designs', ['default'])
        if not isinstance(designs, list) or not designs or any(d not in DESIGNS for d in designs):
            raise SpecError(f'{_where(p, "designs")}: expected a non-empty list of '
                            f'{" | ".join(DESIGNS)}, got {designs!r}')
        if len(set(designs)) != len(designs):
            raise SpecError(f'{_where(p, "designs")}: a design is listed twice: {designs!r}')
        training = extra.get('training_spec', '')
        if not isinstance(training, str):
            raise SpecError(f'{_where(p, "training_spec")}: expected the path of the tuning spec')
        if training:
            tpath = Path(path).parent / training
            tspec = load_spec(tpath, 'tune')
            common = sorted(set(tspec.seeds) & set(camp.seeds))
            if common:
                raise SpecError(f'{_where(p, "seeds")}: {len(common)} seed(s) also train the '
                                f'tuning of {tpath} (e.g. {common[0]}); held-out plants must '
                                'be disjoint')
        spec = Spec(path=p, kind=kind, campaign=camp, designs=tuple(designs),
                    training_spec=training)
    return spec


def base_params(controller: str, fixed: Mapping[str, Any]) -> dict[str, Any]:
    """Flat parameters of ``controller``'s base design: ``config/<type>.yaml`` updated with the
    ``controller.*`` keys of ``fixed`` (a spec's ``fixed``) that the law has. The base of the
    input scales, trial 0 of a tuning and the verdict's ``default`` design."""
    from tsmc_ros.tools.campaign.resolve import controller_overrides
    base = flatten(default_params(controller))
    base.update(controller_overrides(controller, {k: v for k, v in fixed.items()
                                                  if k.startswith('controller.')}))
    return base


def trial_point(controller: str, values: Mapping[str, float],
                fixed: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted ``controller.*`` overrides of a trial's search ``values`` for ``controller``:
    the keys it has, and ``rbf.input_min``/``input_max`` of the base design
    (:func:`base_params` of the spec's ``fixed``) scaled group-wise by the input scales
    (4 values, one per group [q, q_dot, q_r_dot, q_r_ddot], broadcast to the joints)."""
    base = base_params(controller, fixed)
    out: dict[str, Any] = {}
    scales: dict[str, float] = {}
    for k, v in values.items():
        if k.startswith(SCALE_PREFIX):
            scales[k[len(SCALE_PREFIX):]] = float(v)
        elif k[len('controller.'):] in base:
            out[k] = float(v)
    if scales and 'rbf.input_min' in base:
        lo = [float(x) for x in base['rbf.input_min']]
        hi = [float(x) for x in base['rbf.input_max']]
        if len(lo) != len(INPUT_GROUPS) or len(hi) != len(INPUT_GROUPS):
            raise ParameterError('rbf.input_scale.* needs rbf.input_min/input_max with one value '
                                 f'per input group ({len(INPUT_GROUPS)}), got {len(lo)}')
        s = [scales.get(g, 1.0) for g in INPUT_GROUPS]
        out['controller.rbf.input_min'] = [a * b for a, b in zip(lo, s)]
        out['controller.rbf.input_max'] = [a * b for a, b in zip(hi, s)]
    return out


def training_plants(spec: Spec) -> list[tuple[str, int | None]]:
    """(name, seed) of the training plants: ('nominal', None) first, then the seeds."""
    return ([('nominal', None)] if spec.nominal else []) + [(str(s), s) for s in spec.seeds]


def resolve(spec: Spec, controller: str, seed: int | None, point: Mapping[str, Any]
            ) -> ResolvedRun:
    """The campaign's resolution of one run; seed None = the nominal plant (no draws, seed 0)."""
    c = spec.campaign
    if seed is None:
        return resolve_run(_NoDraws(c.duration, c.reference, dict(c.fixed)), controller, 0,
                           point)
    return resolve_run(c, controller, seed, point)
