"""Campaign statistics and figures from the store alone (pure: numpy, matplotlib; no dask).

For every controller, grid point and joint, of each index (L2e, eF, L2u, um) over the runs
that finished (status ok): the number of runs, the median, the interquartile range [Q1, Q3]
(numpy's linear quantiles) and a 95 % percentile-bootstrap interval of the median
(:data:`BOOTSTRAP` resamples, generator seeded with 0: the report is reproducible).

Paired comparison: for every grid point and every pair of controllers (a, b) in the spec's
order, the runs of equal seed (the same plant draw) give differences d = index(a) - index(b);
the report gives their median with its bootstrap interval and the share of draws in which each
controller has the smaller index (all four indices are better smaller).

Outputs: ``DIR/report.md`` and ``DIR/figures/box_<index>.png`` (box plots, one panel per
joint, one box per controller and grid point), ``DIR/figures/paired_<index>.png`` (box plots
of the paired differences).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tsmc_ros.tools.campaign.store import read_rows
from tsmc_ros.core.metrics import INDEX_NAMES

BOOTSTRAP = 2000
UNITS = {'L2e': 'rad', 'eF': 'rad', 'L2u': 'A', 'um': 'A'}


@dataclass(frozen=True)
class Summary:
    """Statistics of one sample of an index: n, median, Q1, Q3, 95 % CI of the median."""

    n: int
    median: float
    q1: float
    q3: float
    lo: float
    hi: float


def bootstrap_median_ci(x: np.ndarray, rng: np.random.Generator, b: int = BOOTSTRAP,
                        level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median of ``x`` (shape (m,)): the (1 - level) / 2
    and (1 + level) / 2 quantiles of the medians of ``b`` resamples with replacement."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    idx = rng.integers(0, x.size, size=(b, x.size))
    meds = np.median(x[idx], axis=1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(meds, a)), float(np.quantile(meds, 1.0 - a))


def summarize(x: np.ndarray, rng: np.random.Generator) -> Summary:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return Summary(0, math.nan, math.nan, math.nan, math.nan, math.nan)
    lo, hi = bootstrap_median_ci(x, rng)
    q1, med, q3 = np.quantile(x, [0.25, 0.5, 0.75])
    return Summary(int(x.size), float(med), float(q1), float(q3), lo, hi)


def _key(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v, separators=(',', ':'))  # as the store


def _label(point: tuple[Any, ...], keys: list[str]) -> str:
    return ', '.join(f'{k.split(".", 1)[1]}={v}' for k, v in zip(keys, point)) or '-'


@dataclass
class CampaignData:
    """The store's rows, grouped: ``spec`` (canonical dict), ``joints``, ``rows``."""

    spec: dict[str, Any]
    joints: list[str]
    rows: list[dict[str, Any]]

    @property
    def grid_keys(self) -> list[str]:
        return list(self.spec.get('grid', {}))

    def points(self) -> list[tuple[Any, ...]]:
        seen: dict[tuple[Any, ...], None] = {}
        for r in self.rows:
            seen.setdefault(tuple(r[k] for k in self.grid_keys), None)
        order = {tuple(_key(v) for v in combo): i for i, combo in enumerate(_product(
            [self.spec['grid'][k] for k in self.grid_keys]))}
        return sorted(seen, key=lambda p: order.get(tuple(_key(v) for v in p), 1 << 30))

    def values(self, controller: str, point: tuple[Any, ...], col: str) -> dict[int, float]:
        """seed -> value of ``col`` over the ok runs of (controller, point)."""
        return {int(r['seed']): float(r[col]) for r in self.rows
                if r['controller'] == controller and r['status'] == 'ok'
                and tuple(r[k] for k in self.grid_keys) == point and r[col] is not None}


def _product(lists: list[list[Any]]) -> list[tuple[Any, ...]]:
    import itertools
    return list(itertools.product(*lists))


def load(directory: Path) -> CampaignData:
    meta, rows = read_rows(directory)
    spec = json.loads(meta['spec_json'])
    cols = json.loads(meta['columns'])
    joints = [c[len('L2e_'):] for c in cols if c.startswith('L2e_')]
    for r in rows:       # grid values stored as JSON text (lists) back to hashable text
        for k in spec.get('grid', {}):
            r[k] = _key(r[k]) if not isinstance(r[k], (int, float, str)) else r[k]
    return CampaignData(spec, joints, rows)


def statistics(data: CampaignData) -> dict[str, Any]:
    """Every number of the report: ``{'groups': [...], 'paired': [...]}`` (JSON-able)."""
    rng = np.random.default_rng(0)
    groups: list[dict[str, Any]] = []
    paired: list[dict[str, Any]] = []
    ctrls = data.spec['controllers']
    for point in data.points():
        for c in ctrls:
            for j in data.joints:
                for name in INDEX_NAMES:
                    vals = np.array(list(data.values(c, point, f'{name}_{j}').values()))
                    s = summarize(vals, rng)
                    groups.append({'controller': c, 'point': list(point), 'joint': j,
                                   'index': name, **s.__dict__})
        for ia, a in enumerate(ctrls):
            for b in ctrls[ia + 1:]:
                for j in data.joints:
                    for name in INDEX_NAMES:
                        va = data.values(a, point, f'{name}_{j}')
                        vb = data.values(b, point, f'{name}_{j}')
                        seeds = sorted(set(va) & set(vb))
                        d = np.array([va[s] - vb[s] for s in seeds])
                        s = summarize(d, rng)
                        paired.append({'a': a, 'b': b, 'point': list(point), 'joint': j,
                                       'index': name, **s.__dict__,
                                       'a_wins': float(np.mean(d < 0)) if d.size else math.nan,
                                       'b_wins': float(np.mean(d > 0)) if d.size else math.nan,
                                       'diffs': d.tolist()})
    return {'groups': groups, 'paired': paired}


def _g(x: float) -> str:
    return '-' if not math.isfinite(x) else f'{x:.4g}'


def write_report(directory: Path, figures: bool = True) -> Path:
    """Write ``report.md`` (and the figures) of the campaign in ``directory`` from its store."""
    directory = Path(directory)
    data = load(directory)
    st = statistics(data)
    spec = data.spec
    ok = sum(r['status'] == 'ok' for r in data.rows)
    failed = [r for r in data.rows if r['status'] == 'failed']
    keys = data.grid_keys
    lines = [f'# Campaign {spec["name"]}', '',
             f'- {len(data.rows)} runs stored: {ok} ok, {len(failed)} failed; controllers '
             f'{", ".join(spec["controllers"])}; {len(spec["seeds"])} seeds '
             f'(Monte Carlo draws, paired across controllers); {spec["duration"]:g} s of sim '
             f'time per run, reference {spec["reference"]}',
             f'- fixed: {_kv(spec["fixed"])}; grid: {_kv(spec["grid"])}; random: '
             f'{_kv(spec["random"])}',
             f'- statistics over the ok runs: median, interquartile range [Q1, Q3], 95 % '
             f'bootstrap interval of the median ({BOOTSTRAP} resamples)', '']
    if data.rows:
        wall = [float(r['wall_s'] or 0.0) for r in data.rows]
        lines += [f'- run wall time: median {np.median(wall):.2f} s, total {sum(wall):.1f} s '
                  'of worker time', '']
    for name in INDEX_NAMES:
        lines += [f'## {name} ({UNITS[name]})', '',
                  '| controller | grid point | joint | n | median | IQR | 95 % CI of median |',
                  '|---|---|---|---|---|---|---|']
        for g in st['groups']:
            if g['index'] != name:
                continue
            lines.append(f'| {g["controller"]} | {_label(tuple(g["point"]), keys)} | '
                         f'{g["joint"]} | {g["n"]} | {_g(g["median"])} | '
                         f'[{_g(g["q1"])}, {_g(g["q3"])}] | [{_g(g["lo"])}, {_g(g["hi"])}] |')
        lines.append('')
    if st['paired']:
        lines += ['## Paired differences (same seed = same plant draw)', '',
                  'd = index(a) - index(b) per draw; negative favours a. "a wins": share of draws '
                  'with the smaller index for a.', '',
                  '| a - b | grid point | joint | index | n | median d | 95 % CI | a wins | '
                  'b wins |', '|---|---|---|---|---|---|---|---|---|']
        for p in st['paired']:
            lines.append(f'| {p["a"]} - {p["b"]} | {_label(tuple(p["point"]), keys)} | '
                         f'{p["joint"]} | {p["index"]} | {p["n"]} | {_g(p["median"])} | '
                         f'[{_g(p["lo"])}, {_g(p["hi"])}] | {_pct(p["a_wins"])} | '
                         f'{_pct(p["b_wins"])} |')
        lines.append('')
    if failed:
        lines += ['## Failed runs', '', '| run_id | controller | seed | error |', '|---|---|---|---|']
        for r in failed[:50]:
            err = str(r['error'] or '').replace('|', '/').replace('\n', ' ')[:200]
            lines.append(f'| {r["run_id"]} | {r["controller"]} | {r["seed"]} | {err} |')
        if len(failed) > 50:
            lines.append(f'| ... | {len(failed) - 50} more | | |')
        lines.append('')
    if figures and ok:
        names = _figures(directory / 'figures', data, st)
        lines += ['## Figures', ''] + [f'![{n}](figures/{n})' for n in names] + ['']
    out = directory / 'report.md'
    tmp = out.with_suffix('.md.tmp')
    tmp.write_text('\n'.join(lines))
    tmp.replace(out)
    (directory / 'statistics.json').write_text(json.dumps(
        {'groups': st['groups'], 'paired': [{k: v for k, v in p.items() if k != 'diffs'}
                                            for p in st['paired']]}, indent=1))
    return out


def _values(point: tuple[Any, ...]) -> str:
    return ', '.join(str(v) for v in point)


def _pct(x: float) -> str:
    return '-' if not math.isfinite(x) else f'{100 * x:.0f} %'


def _kv(d: dict[str, Any]) -> str:
    return ', '.join(f'`{k}` = {json.dumps(v)}' for k, v in d.items()) or 'none'


def _figures(fig_dir: Path, data: CampaignData, st: dict[str, Any]) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    keys = data.grid_keys
    names: list[str] = []
    points = data.points()
    for name in INDEX_NAMES:
        fig, axes = plt.subplots(1, len(data.joints), figsize=(4.2 * len(data.joints), 3.6),
                                 squeeze=False)
        for ax, j in zip(axes[0], data.joints):
            series, labels = [], []
            for point in points:
                for c in data.spec['controllers']:
                    series.append(list(data.values(c, point, f'{name}_{j}').values()))
                    labels.append(c if len(points) == 1 else f'{c}\n{_values(point)}')
            ax.boxplot(series, showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7,
                          rotation=0 if len(labels) <= 9 else 60)
            if keys:
                ax.set_xlabel('controller / ' + ', '.join(k.split('.', 1)[1] for k in keys),
                              fontsize=8)
            ax.set_title(f'{j}', fontsize=9)
            ax.set_ylabel(f'{name} ({UNITS[name]})')
            ax.grid(True, axis='y', alpha=0.3)
        fig.suptitle(f'{data.spec["name"]}: {name} per controller', fontsize=10)
        fig.tight_layout()
        fn = f'box_{name}.png'
        fig.savefig(fig_dir / fn, dpi=90)
        plt.close(fig)
        names.append(fn)
        pairs = [p for p in st['paired'] if p['index'] == name]
        if not pairs:
            continue
        fig, axes = plt.subplots(1, len(data.joints), figsize=(4.2 * len(data.joints), 3.6),
                                 squeeze=False)
        for ax, j in zip(axes[0], data.joints):
            sel = [p for p in pairs if p['joint'] == j]
            ax.boxplot([p['diffs'] for p in sel])
            ax.set_xticks(range(1, len(sel) + 1),
                          [f'{p["a"]}-{p["b"]}' + ('' if len(points) == 1 else
                                                   f'\n{_values(tuple(p["point"]))}')
                           for p in sel], fontsize=7, rotation=0 if len(sel) <= 9 else 60)
            if keys:
                ax.set_xlabel('pair / ' + ', '.join(k.split('.', 1)[1] for k in keys),
                              fontsize=8)
            ax.axhline(0.0, color='k', lw=0.8)
            ax.set_title(f'{j}', fontsize=9)
            ax.set_ylabel(f'paired difference of {name} ({UNITS[name]})')
            ax.grid(True, axis='y', alpha=0.3)
        fig.suptitle(f'{data.spec["name"]}: paired differences of {name} (same plant draw)',
                     fontsize=10)
        fig.tight_layout()
        fn = f'paired_{name}.png'
        fig.savefig(fig_dir / fn, dpi=90)
        plt.close(fig)
        names.append(fn)
    return names
