"""Figures like the paper's Figs. 3-9 from recorded runs (matplotlib, Agg backend, headless).

Per run: reference vs measured position, tracking error and control input, one subplot per joint.
Across runs: overlays of the tracking error and of the control input.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use('Agg')  # headless: never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


@dataclass
class RunSeries:
    """What the figures need of one run; times in s from the run's first sample.

    ``t_e``/``e`` (N,), (N, n) rad; ``t_u``/``u`` (M,), (M, n) A; ``t_q``/``q_d``/``q``
    reference and measured positions (K, n) rad, or None when the bag lacks them.
    """

    name: str
    joints: tuple[str, ...]
    t_e: np.ndarray
    e: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    t_q: np.ndarray | None = None
    q_d: np.ndarray | None = None
    q: np.ndarray | None = None


def _safe(name: str) -> str:
    return ''.join(c if c.isalnum() or c in '-_.' else '_' for c in name) or 'run'


def _grid(n: int, title: str) -> tuple[plt.Figure, np.ndarray]:
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_figures(run: RunSeries, out: Path) -> list[Path]:
    """Write ``<run>_reference.png`` (if positions known), ``<run>_error.png``,
    ``<run>_input.png`` into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    n = len(run.joints)
    s = _safe(run.name)
    if run.t_q is not None and run.q_d is not None and run.q is not None:
        fig, axes = _grid(n, f'{run.name}: reference and measured position')
        for i, ax in enumerate(axes):
            ax.plot(run.t_q, run.q_d[:, i], 'k--', lw=1.0, label='$q_d$')
            ax.plot(run.t_q, run.q[:, i], 'C0', lw=0.8, label='$q$')
            ax.set_ylabel(f'{run.joints[i]} (rad)')
            ax.legend(loc='upper right', fontsize=8)
        axes[-1].set_xlabel('t (s)')
        paths.append(_save(fig, out / f'{s}_reference.png'))
    for t, x, color, sym, unit, title, stem in (
            (run.t_e, run.e, 'C3', 'e', 'rad', 'tracking error $e = q_d - q$', 'error'),
            (run.t_u, run.u, 'C2', 'u', 'A', 'control input (armature current)', 'input')):
        fig, axes = _grid(n, f'{run.name}: {title}')
        for i, ax in enumerate(axes):
            ax.plot(t, x[:, i], color, lw=0.8)
            ax.set_ylabel(f'${sym}_{i + 1}$ ({unit})')
        axes[-1].set_xlabel('t (s)')
        paths.append(_save(fig, out / f'{s}_{stem}.png'))
    return paths


def overlay_figures(runs: Sequence[RunSeries], out: Path) -> list[Path]:
    """``overlay_error.png`` and ``overlay_input.png``: every run on the same axes per joint."""
    out.mkdir(parents=True, exist_ok=True)
    if not runs:
        return []
    n = max(len(r.joints) for r in runs)
    paths = []
    for key, label, unit in (('e', 'tracking error', 'rad'), ('u', 'control input', 'A')):
        fig, axes = _grid(n, f'{label}: ' + ', '.join(r.name for r in runs))
        for k, r in enumerate(runs):
            t = r.t_e if key == 'e' else r.t_u
            x = r.e if key == 'e' else r.u
            for i in range(min(n, x.shape[1])):
                axes[i].plot(t, x[:, i], f'C{k % 10}', lw=0.8, label=r.name)
        for i, ax in enumerate(axes):
            ax.set_ylabel(f'joint{i + 1} ({unit})')
            ax.legend(loc='upper right', fontsize=8)
        axes[-1].set_xlabel('t (s)')
        paths.append(_save(fig, out / f'overlay_{"error" if key == "e" else "input"}.png'))
    return paths
