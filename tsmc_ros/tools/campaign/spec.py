"""Campaign specs: YAML load and validation (pure: no rclpy, no dask).

A spec describes a set of runs: every controller x every grid point x every seed, each run with
the ``fixed`` overrides, the grid point's values and one Monte Carlo draw of the ``random`` keys
per seed (the same draw for every controller and grid point, so comparisons are paired)::

    name: payload-sweep
    duration: 8.0                      # s of sim time per run
    controllers: [tsmc, lsmc, pd]
    seeds: 4                           # seeds 0..3, or a list of distinct integers >= 0
    reference: paper                   # paper | hold
    fixed:   {controller.rbf.width: 1.5, plant.encoder_noise: 1.3e-4}
    grid:    {plant.payload_mass: [0.0, 0.5, 1.0]}
    random:  {plant.torque_constant: {dist: uniform, low: 0.048, high: 0.072}}

Override keys are dotted: ``controller.<key>`` is a key of ``config/<type>.yaml`` (``rbf.width``,
``gains.K``; applied to the controllers that have it, skipped for the others), ``plant.<key>`` a
key of ``config/sim_driver.yaml`` (plant part). Per-joint keys take a scalar (every joint) or a
list of n values.

Distributions (``random``): ``uniform`` (low, high), ``loguniform`` (0 < low < high), ``normal``
(mean, std > 0, optional low / high: truncated to [low, high]), ``choice`` (values). On a
per-joint key the numbers may be lists of n: one independent draw per joint; scalars give one
draw shared by every joint. Each (seed, key) has its own generator,
``SeedSequence([seed, crc32(key)])``, so a draw does not depend on the other keys.

Every error is a :class:`~tsmc_ros.errors.SpecError` whose message starts with the file and the
dotted key (``spec.yaml: random.plant.motor_coulomb.low: ...``).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tsmc_ros.errors import ParameterError, SpecError
from tsmc_ros.io.arm import load_arm

TOP_KEYS = ('name', 'duration', 'controllers', 'seeds', 'reference', 'fixed', 'grid', 'random')
REQUIRED = ('name', 'duration', 'controllers')
REFERENCES = ('paper', 'hold')
DISTRIBUTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # dist -> (required fields, optional fields)
    'uniform': (('low', 'high'), ()),
    'loguniform': (('low', 'high'), ()),
    'normal': (('mean', 'std'), ('low', 'high')),
    'choice': (('values',), ()),
}
# Plant fields a campaign may not override: they change what a "joint" is or open a window.
_PLANT_FIXED = frozenset({'joint_names', 'gui'})


# ------------------------------------------------------------------------------ YAML loader


class _Loader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys and reads ``1e-4`` as a float (YAML 1.2 style;
    PyYAML's YAML 1.1 resolver reads it as the string '1e-4')."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$''', re.X),
    list('-+0123456789.'))


class _DuplicateKey(Exception):
    def __init__(self, key: str, line: int) -> None:
        super().__init__(key, line)
        self.key, self.line = key, line


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise _DuplicateKey(str(key), key_node.start_mark.line + 1)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def parse_yaml_value(text: str) -> Any:
    """A YAML scalar or flow value (``2.0``, ``[1, 2, 3]``, ``1e-4``) with the spec's loader."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 (SafeLoader subclass)


# ------------------------------------------------------------------------------ keys


@dataclass(frozen=True)
class KeyInfo:
    """What an override key may take: ``kind`` 'number' | 'string' | 'vector' (per-joint or
    list-valued: a number or a list of numbers), ``length`` of a vector (0 = any)."""

    kind: str
    length: int = 0


def _kind_of(default: Any) -> KeyInfo:
    if isinstance(default, bool):
        return KeyInfo('bool')
    if isinstance(default, (int, float)):
        return KeyInfo('number')
    if isinstance(default, str):
        return KeyInfo('string')
    if isinstance(default, (list, tuple)):
        return KeyInfo('vector', len(default))
    return KeyInfo('any')


_KEYS_CACHE: dict[tuple[tuple[str, ...], str | None], dict[str, dict[str, KeyInfo]]] = {}


def known_keys(controllers: tuple[str, ...], arm: str | None = ''
               ) -> dict[str, dict[str, KeyInfo]]:
    """Override keys of the campaign: ``{'plant': {...}, 'tsmc': {...}, ...}`` (without prefix),
    with the vector lengths of ``arm`` ('' = the configured arm; None = any length, when the
    campaign varies the arm: each run is then checked against its own)."""
    key = (controllers, arm)
    if key in _KEYS_CACHE:
        return _KEYS_CACHE[key]
    from sim_driver.plant import PlantParams
    from tsmc_ros.io.config import flatten
    from tsmc_ros.core.controllers import default_params

    def kind(v: Any) -> KeyInfo:
        k = _kind_of(v)
        return KeyInfo('vector', 0) if k.kind == 'vector' and arm is None else k

    nominal = PlantParams(arm=arm) if arm else PlantParams()
    out: dict[str, dict[str, KeyInfo]] = {
        'plant': {f.name: kind(getattr(nominal, f.name))
                  for f in dataclasses.fields(PlantParams) if f.name not in _PLANT_FIXED}}
    out['plant']['motor_coulomb_negative'] = KeyInfo('vector', 0 if arm is None else nominal.n)
    for c in controllers:
        out[c] = {k: kind(v) for k, v in flatten(default_params(c, nominal.arm)).items()}
    _KEYS_CACHE[key] = out
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _where(path: str | Path, key: str) -> str:
    return f'{path}: {key}'


def check_value(info: KeyInfo, value: Any, where: str) -> None:
    """SpecError unless ``value`` has the type ``info`` asks for (values are checked later)."""
    if info.kind == 'number':
        if not _is_number(value):
            raise SpecError(f'{where}: expected a number, got {value!r}')
        if not math.isfinite(value):
            raise SpecError(f'{where}: must be finite, got {value!r}')
    elif info.kind == 'string':
        if not isinstance(value, str):
            raise SpecError(f'{where}: expected a string, got {value!r}')
    elif info.kind == 'bool':
        if not isinstance(value, bool):
            raise SpecError(f'{where}: expected true or false, got {value!r}')
    elif info.kind == 'vector':
        if _is_number(value):
            if not math.isfinite(value):
                raise SpecError(f'{where}: must be finite, got {value!r}')
            return
        if not isinstance(value, list) or not value or not all(map(_is_number, value)):
            raise SpecError(f'{where}: expected a number or a list of numbers, got {value!r}')
        if info.length and len(value) != info.length:
            raise SpecError(f'{where}: expected a scalar or {info.length} values, '
                            f'got {len(value)}')
        if not all(math.isfinite(x) for x in value):
            raise SpecError(f'{where}: must be finite, got {value!r}')


def key_info(key: str, controllers: tuple[str, ...], where: str,
             arm: str | None = '') -> KeyInfo:
    """The :class:`KeyInfo` of a dotted override key; SpecError naming it if unknown."""
    if not isinstance(key, str) or '.' not in key:
        raise SpecError(f'{where}: override keys are "controller.<key>" or "plant.<key>"')
    scope, sub = key.split('.', 1)
    keys = known_keys(controllers, arm)
    if scope == 'plant':
        if sub not in keys['plant']:
            hint = ' (the seed comes from "seeds")' if sub == 'seed' else ''
            raise SpecError(f'{where}: unknown plant parameter "{sub}"{hint}; known: '
                            f'{", ".join(sorted(keys["plant"]))}')
        return keys['plant'][sub]
    if scope == 'controller':
        infos = [keys[c][sub] for c in controllers if sub in keys[c]]
        if not infos:
            raise SpecError(f'{where}: "{sub}" is not a parameter of {", ".join(controllers)} '
                            f'(keys of config/<type>.yaml, e.g. rbf.width, gains.K)')
        return infos[0]
    raise SpecError(f'{where}: override keys start with "controller." or "plant.", '
                    f'not "{scope}."')


# ------------------------------------------------------------------------------ distributions


@dataclass(frozen=True)
class Distribution:
    """One ``random:`` entry. ``args`` maps field -> value (a float, or a tuple of n floats for
    independent per-joint draws); ``values`` holds the options of ``choice``."""

    dist: str
    args: dict[str, Any] = field(default_factory=dict)
    values: tuple[Any, ...] = ()

    @property
    def size(self) -> int:
        """Independent draws per (seed, key): n for per-joint lists, else 1."""
        sizes = {len(v) for v in self.args.values() if isinstance(v, tuple)}
        return sizes.pop() if sizes else 1

    def draw(self, seed: int, key: str) -> Any:
        """The value of ``key`` in the run of Monte Carlo draw ``seed`` (a float, a list of
        floats for per-joint draws, or one of ``values``)."""
        import numpy as np

        rng = np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(key.encode())]))
        if self.dist == 'choice':
            return self.values[int(rng.integers(len(self.values)))]
        m = self.size

        def arg(name: str, default: float) -> np.ndarray:
            v = self.args.get(name, default)
            return np.broadcast_to(np.asarray(v, dtype=float), (m,))

        u = rng.random(m)                         # U[0, 1), one per joint (or one)
        if self.dist == 'uniform':
            x = arg('low', 0) + (arg('high', 0) - arg('low', 0)) * u
        elif self.dist == 'loguniform':
            lo, hi = np.log(arg('low', 1)), np.log(arg('high', 1))
            x = np.exp(lo + (hi - lo) * u)
        else:                                     # normal, truncated by inverse CDF
            from scipy.special import ndtr, ndtri
            mu, sd = arg('mean', 0), arg('std', 1)
            a = ndtr((arg('low', -math.inf) - mu) / sd)
            b = ndtr((arg('high', math.inf) - mu) / sd)
            x = mu + sd * ndtri(a + (b - a) * u)
            x = np.clip(x, arg('low', -math.inf), arg('high', math.inf))
        vals = [float(v) for v in x]
        return vals if self.size > 1 else vals[0]

    def canonical(self) -> dict[str, Any]:
        d: dict[str, Any] = {'dist': self.dist}
        d.update({k: list(v) if isinstance(v, tuple) else v for k, v in self.args.items()})
        if self.dist == 'choice':
            d['values'] = list(self.values)
        return d


def _distribution(raw: Any, info: KeyInfo, where: str) -> Distribution:
    if not isinstance(raw, dict):
        raise SpecError(f'{where}: expected a mapping like {{dist: uniform, low: ..., high: ...}}, '
                        f'got {raw!r}')
    dist = raw.get('dist')
    if dist not in DISTRIBUTIONS:
        raise SpecError(f'{where}.dist: unknown distribution {dist!r}; one of '
                        f'{", ".join(DISTRIBUTIONS)}')
    need, opt = DISTRIBUTIONS[dist]
    extra = sorted(set(raw) - {'dist', *need, *opt})
    if extra:
        raise SpecError(f'{where}.{extra[0]}: not a field of {dist} (fields: '
                        f'{", ".join((*need, *opt))})')
    for k in need:
        if k not in raw:
            raise SpecError(f'{where}.{k}: missing (a {dist} distribution needs '
                            f'{", ".join(need)})')
    if dist == 'choice':
        vals = raw['values']
        if not isinstance(vals, list) or not vals:
            raise SpecError(f'{where}.values: expected a non-empty list, got {vals!r}')
        for i, v in enumerate(vals):
            check_value(info, v, f'{where}.values[{i}]')
        return Distribution(dist, {}, tuple(vals))
    args: dict[str, Any] = {}
    for k in (*need, *opt):
        if k not in raw:
            continue
        v = raw[k]
        if isinstance(v, list):
            if info.kind != 'vector':
                raise SpecError(f'{where}.{k}: a list is only allowed on a per-joint key')
            if not v or not all(map(_is_number, v)) or \
                    (info.length and len(v) != info.length):
                raise SpecError(f'{where}.{k}: expected a number or {info.length or "n"} '
                                f'numbers, got {v!r}')
            v = tuple(float(x) for x in v)
        elif not _is_number(v):
            raise SpecError(f'{where}.{k}: expected a number, got {v!r}')
        else:
            v = float(v)
        if not all(math.isfinite(x) for x in (v if isinstance(v, tuple) else (v,))):
            raise SpecError(f'{where}.{k}: must be finite, got {v!r}')
        args[k] = v
    if info.kind not in ('number', 'vector'):
        raise SpecError(f'{where}: {dist} draws numbers, but this key takes a {info.kind}; '
                        'use dist: choice')
    sizes = {len(v) for v in args.values() if isinstance(v, tuple)}
    if len(sizes) > 1:
        raise SpecError(f'{where}: per-joint lists of different lengths {sorted(sizes)}')

    def pairs(lo_key: str, hi_key: str) -> list[tuple[float, float]]:
        lo, hi = args[lo_key], args[hi_key]
        m = max(len(x) if isinstance(x, tuple) else 1 for x in (lo, hi))
        lo = lo if isinstance(lo, tuple) else (lo,) * m
        hi = hi if isinstance(hi, tuple) else (hi,) * m
        return list(zip(lo, hi))

    if dist in ('uniform', 'loguniform'):
        for lo, hi in pairs('low', 'high'):
            if not lo < hi:
                raise SpecError(f'{where}: low ({lo:g}) must be < high ({hi:g})')
            if dist == 'loguniform' and lo <= 0:
                raise SpecError(f'{where}.low: loguniform needs low > 0, got {lo:g}')
    else:
        std = args['std']
        if any(s <= 0 for s in (std if isinstance(std, tuple) else (std,))):
            raise SpecError(f'{where}.std: must be > 0, got {std!r}')
        if 'low' in args and 'high' in args:
            for lo, hi in pairs('low', 'high'):
                if not lo < hi:
                    raise SpecError(f'{where}: low ({lo:g}) must be < high ({hi:g})')
    return Distribution(dist, args)


# ------------------------------------------------------------------------------ the spec


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign (treat the dicts as read-only). ``fixed`` and ``grid`` map dotted
    keys to values (grid: the list of values), ``random`` dotted keys to
    :class:`Distribution`; dict order is the spec's order."""

    name: str
    duration: float                          # s of sim time per run
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    reference: str = 'paper'
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    random: dict[str, Distribution] = field(default_factory=dict)
    source: str = ''

    @property
    def columns(self) -> tuple[str, ...]:
        """The per-run columns of the store: grid keys then random keys."""
        return (*self.grid, *self.random)

    def points(self) -> list[dict[str, Any]]:
        """Grid points (cartesian product, last key fastest); ``[{}]`` without a grid."""
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*self.grid.values())]

    def draws(self, seed: int) -> dict[str, Any]:
        """The Monte Carlo draw of ``seed``: random key -> value (same for every controller)."""
        return {k: d.draw(seed, k) for k, d in self.random.items()}

    @property
    def run_count(self) -> int:
        return len(self.controllers) * len(self.points()) * len(self.seeds)

    def canonical(self) -> dict[str, Any]:
        """JSON-able form that defines the campaign (what resume compares)."""
        return {'name': self.name, 'duration': self.duration,
                'controllers': list(self.controllers), 'seeds': list(self.seeds),
                'reference': self.reference, 'fixed': self.fixed,
                'grid': {k: list(v) for k, v in self.grid.items()},
                'random': {k: d.canonical() for k, d in self.random.items()}}

    def canonical_json(self) -> str:
        return json.dumps(self.canonical(), sort_keys=True, separators=(',', ':'))


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate the spec file ``path``; SpecError (file and key named) if malformed."""
    return spec_from_dict(read_document(path), Path(path))


def read_document(path: str | Path) -> Any:
    """The YAML document of the spec file ``path`` (duplicate keys refused, ``1e-4`` a number);
    SpecError naming the file (and the line) if it cannot be read or parsed."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SpecError(f'{p}: cannot read the spec: {exc.strerror or exc}') from None
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 (SafeLoader subclass)
    except _DuplicateKey as exc:
        raise SpecError(f'{p}: {exc.key}: duplicate key (line {exc.line})') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or 'invalid YAML'
        raise SpecError(f'{p}: not valid YAML{at}: {problem}') from None


def spec_from_dict(doc: Any, path: str | Path = '<spec>') -> CampaignSpec:
    """Validate a spec given as a parsed YAML document (see the module docstring)."""
    from tsmc_ros.core.controllers import CONTROLLER_TYPES

    if not isinstance(doc, dict):
        raise SpecError(f'{path}: the spec must be a mapping with keys {", ".join(REQUIRED)}, ...')
    for k in doc:
        if k not in TOP_KEYS:
            raise SpecError(f'{_where(path, str(k))}: unknown key; known: {", ".join(TOP_KEYS)}')
    for k in REQUIRED:
        if k not in doc:
            raise SpecError(f'{_where(path, k)}: missing (required)')
    name = doc['name']
    if not isinstance(name, str) or not name.strip():
        raise SpecError(f'{_where(path, "name")}: expected a non-empty string, got {name!r}')
    duration = doc['duration']
    if not _is_number(duration) or not math.isfinite(duration) or duration <= 0:
        raise SpecError(f'{_where(path, "duration")}: expected a positive number of seconds, '
                        f'got {duration!r}')
    ctrls = doc['controllers']
    if isinstance(ctrls, str):
        ctrls = [ctrls]
    if not isinstance(ctrls, list) or not ctrls:
        raise SpecError(f'{_where(path, "controllers")}: expected a non-empty list of '
                        f'{", ".join(CONTROLLER_TYPES)}, got {doc["controllers"]!r}')
    for i, c in enumerate(ctrls):
        if c not in CONTROLLER_TYPES:
            raise SpecError(f'{_where(path, f"controllers[{i}]")}: unknown controller {c!r}; '
                            f'one of {", ".join(CONTROLLER_TYPES)}')
    if len(set(ctrls)) != len(ctrls):
        raise SpecError(f'{_where(path, "controllers")}: listed twice: {ctrls!r}')
    controllers = tuple(ctrls)
    seeds_raw = doc.get('seeds', 1)
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise SpecError(f'{_where(path, "seeds")}: expected a count >= 1 or a list, '
                            f'got {seeds_raw}')
        seeds = tuple(range(seeds_raw))
    elif isinstance(seeds_raw, list) and seeds_raw and all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds_raw):
        if len(set(seeds_raw)) != len(seeds_raw):
            raise SpecError(f'{_where(path, "seeds")}: a seed is listed twice: {seeds_raw!r}')
        seeds = tuple(seeds_raw)
    else:
        raise SpecError(f'{_where(path, "seeds")}: expected a count >= 1 or a non-empty list '
                        f'of integers >= 0, got {seeds_raw!r}')
    reference = doc.get('reference', 'paper')
    if reference not in REFERENCES:
        raise SpecError(f'{_where(path, "reference")}: {reference!r} is not supported by the '
                        f'in-process runs; one of {", ".join(REFERENCES)}')

    sections: dict[str, dict[str, Any]] = {}
    for sec in ('fixed', 'grid', 'random'):
        raw = doc.get(sec, {})
        if raw is None or (sec != 'grid' and raw == {}):
            raw = {}
        if not isinstance(raw, dict):
            raise SpecError(f'{_where(path, sec)}: expected a mapping of dotted keys, '
                            f'got {raw!r}')
        if sec == 'grid' and sec in doc and not raw:
            raise SpecError(f'{_where(path, "grid")}: empty (remove it or give a key and values)')
        sections[sec] = raw
    owner: dict[str, str] = {}
    fixed: dict[str, Any] = {}
    grid: dict[str, tuple[Any, ...]] = {}
    random: dict[str, Distribution] = {}
    # the arm the vectors are sized for: a fixed plant.arm, any length where it varies
    arm: str | None = ''
    if 'plant.arm' in sections['fixed']:
        arm = str(sections['fixed']['plant.arm'])
        try:
            load_arm(arm)
        except ParameterError as exc:
            raise SpecError(f'{_where(path, "fixed.plant.arm")}: {exc}') from exc
    elif 'plant.arm' in sections['grid'] or 'plant.arm' in sections['random']:
        arm = None
    for sec, raw in sections.items():
        for key, value in raw.items():
            where = _where(path, f'{sec}.{key}')
            info = key_info(key, controllers, where, arm)
            if key in owner:
                raise SpecError(f'{where}: also given in {owner[key]} (a key may appear in one '
                                'of fixed, grid, random)')
            owner[key] = sec
            if sec == 'fixed':
                check_value(info, value, where)
                fixed[key] = value
            elif sec == 'grid':
                if not isinstance(value, list) or not value:
                    raise SpecError(f'{where}: expected a non-empty list of values, '
                                    f'got {value!r}')
                for i, v in enumerate(value):
                    check_value(info, v, f'{where}[{i}]')
                if len({json.dumps(v) for v in value}) != len(value):
                    raise SpecError(f'{where}: a value is listed twice: {value!r}')
                grid[key] = tuple(value)
            else:
                random[key] = _distribution(value, info, where)
    return CampaignSpec(name=name.strip(), duration=float(duration), controllers=controllers,
                        seeds=seeds, reference=reference, fixed=fixed, grid=grid,
                        random=random, source=str(path))
