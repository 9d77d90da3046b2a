"""Index-only runs in batches: B runs of one law on one arm advanced together (pure: no rclpy).

:func:`run_indices_batch` is the batched counterpart of
:func:`tsmc_ros.tools.inprocess.run_indices`: the same indices per run, for runs that share the
controller type, the arm (URDF, joint names, rate) and the duration, and differ in plant
parameters, designs and seeds (a campaign's Monte Carlo plants and design sweeps).
"""
# mypy: disable-error-code="no-untyped-def"
# (the Numba kernels' arguments are typed by Numba at their first call)
from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_driver.plant import PlantParams
from sim_driver.batch_plant import SHARED, JointLimitReached
from tsmc_ros.core.controllers import make_control_loop
from tsmc_ros.errors import ParameterError
from tsmc_ros.tools.inprocess import RunIndices, run_indices, steps_of


@dataclass(frozen=True)
class BatchRun:
    """One run of a batch: its plant, its law's parameters (nested, over the arm's design) and
    the seed of its random streams (encoder noise, noise disturbance)."""

    plant: PlantParams
    controller_params: dict[str, Any]
    seed: int


def batch_key(controller_type: str, duration: float, reference: str, plant: PlantParams
              ) -> tuple[Any, ...]:
    """Runs with equal keys can share a batch: the same law, length and reference, and the plant
    fields a BatchPlant's runs share (``SHARED``: the arm's structure, rate, gravity, ...)."""
    return (controller_type, float(duration), reference,
            *(getattr(plant, f) for f in SHARED))


def run_indices_batch(controller_type: str, duration: float, runs: Sequence[BatchRun],
                      reference: str = 'paper', *, single: bool = False
                      ) -> list[RunIndices | Exception]:
    """The indices of each run (in order), or the error that run raised (ParameterError,
    PlantDivergedError, ...): one bad run never spoils the others.

    Batched (:class:`sim_driver.batch_plant.BatchPlant` and
    :class:`tsmc_ros.core.batch.BatchControlLoop`, the indices accumulated as the runs go) for
    the ``paper`` reference; other references, and ``single=True``, run them one at a time with
    :func:`run_indices` (PyBullet), and so is a run that reaches a URDF joint limit (the
    batched plant has no limit stops). ``wall_time`` of a batched run is the batch's divided by
    B.
    """
    if single or reference != 'paper' or not runs:
        return [_one(controller_type, duration, r, reference) for r in runs]
    t_wall = time.perf_counter()
    out: list[RunIndices | Exception | None] = [None] * len(runs)
    good: list[int] = []
    loops = []
    for i, r in enumerate(runs):          # each run's law built (and checked) as a single run's
        try:
            loops.append(make_control_loop(controller_type, r.controller_params, r.plant.n,
                                           r.plant.period, r.plant.arm))
            good.append(i)
        except Exception as exc:   # noqa: BLE001  (a run's failure is that run's result)
            out[i] = exc
    # one batch per network size (rbf.num_centres may be a campaign's grid key)
    sizes: dict[int, list[int]] = {}
    for i, lp in zip(good, loops):
        net = getattr(lp.controller, 'net', None)
        sizes.setdefault(net.params.l if net is not None else 0, []).append(i)
    by_index = dict(zip(good, loops))
    for members in sizes.values():
        try:
            res = _batch(controller_type, duration, [runs[i] for i in members],
                         [by_index[i] for i in members])
        except ParameterError as exc:        # a bad duration: every run's error
            res = [exc] * len(members)
        for i, r in zip(members, res):
            # a run at a joint limit: PyBullet's limit stop is the single run's to simulate
            out[i] = _one(controller_type, duration, runs[i], reference) \
                if isinstance(r, JointLimitReached) else r
    wall = (time.perf_counter() - t_wall) / len(runs)
    return [dataclasses.replace(r, wall_time=wall) if isinstance(r, RunIndices) else r
            for r in out if r is not None]


def _one(controller_type: str, duration: float, r: BatchRun, reference: str
         ) -> RunIndices | Exception:
    try:
        return run_indices(controller_type, duration, plant_params=r.plant,
                           controller_params=r.controller_params, seed=r.seed,
                           reference=reference)
    except Exception as exc:   # noqa: BLE001  (a run's failure is that run's result)
        return exc


def _batch(controller_type: str, duration: float, runs: Sequence[BatchRun],
           loops: Sequence[Any]) -> list[RunIndices | Exception]:
    """The batched loop of :func:`run_indices_batch` (runs already checked one by one)."""
    from sim_driver.batch_plant import BatchPlant
    from tsmc_ros.core.batch import BatchControlLoop
    from tsmc_ros.core.trajectory import ReferenceManager, arm_reference

    p0 = runs[0].plant
    period_ns, n, B = p0.period_ns, p0.n, len(runs)
    steps = steps_of(duration, period_ns)
    plant = BatchPlant([r.plant for r in runs], [r.seed for r in runs])
    loop = BatchControlLoop.from_loops(loops)
    manager = ReferenceManager(n, 'paper', arm_reference(p0.arm))
    # indices as metrics.indices computes them on the stamps t_k = k T (s): RMS by the
    # trapezoidal rule, the max |e| over [t_N - 2 s, t_N], the max |u|
    t = np.arange(steps, dtype=np.int64) * period_ns * 1e-9
    k_final = int(np.searchsorted(t, t[-1] - 2.0 - 1e-12, side='left'))
    e2_sum, u2_sum = np.zeros((B, n)), np.zeros((B, n))
    e2_prev, u2_prev = np.zeros((B, n)), np.zeros((B, n))
    e_fin, u_max = np.zeros((B, n)), np.zeros((B, n))
    for k in range(steps):
        y = plant.measure()
        sp = manager.sample(k * period_ns, y[0])     # the paper's: the same for every run
        assert sp is not None
        o = loop.step(y, (sp.q_d, sp.q_d_dot, sp.q_d_ddot))
        _accumulate(o.e, o.u, (t[k] - t[k - 1]) / 2.0 if k else 0.0, k > 0, k >= k_final,
                    e2_sum, u2_sum, e2_prev, u2_prev, e_fin, u_max)
        if k < steps - 1:
            plant.step(o.u)
    tf = t[-1] - t[0]
    with np.errstate(invalid='ignore'):
        L2e, L2u = np.sqrt(e2_sum / tf), np.sqrt(u2_sum / tf)
    out: list[RunIndices | Exception] = []
    for b in range(B):
        err = plant.errors[b]
        if err is None and not (np.isfinite(L2e[b]).all() and np.isfinite(L2u[b]).all()):
            err = ValueError('rms: non-finite values')
        out.append(err if err is not None else RunIndices(
            L2e=L2e[b].copy(), eF=e_fin[b].copy(), L2u=L2u[b].copy(), um=u_max[b].copy(),
            steps=steps, saturation_count=int(plant.saturation_count[b]), wall_time=0.0))
    return out


@njit(cache=True)
def _accumulate(e, u, w, trapezoid, final, e2_sum, u2_sum, e2_prev, u2_prev,
                e_fin, u_max):
    """One sample into the running indices, as metrics.indices orders them: the trapezoid
    sums of e^2 and u^2 (weight w = (t_k - t_{k-1}) / 2, from the second sample on), max |e|
    over the final window, max |u|."""
    B, n = e.shape
    for b in range(B):
        for j in range(n):
            e2, u2 = e[b, j] * e[b, j], u[b, j] * u[b, j]
            if trapezoid:
                e2_sum[b, j] += w * (e2 + e2_prev[b, j])
                u2_sum[b, j] += w * (u2 + u2_prev[b, j])
            e2_prev[b, j], u2_prev[b, j] = e2, u2
            if final:
                e_fin[b, j] = max(e_fin[b, j], abs(e[b, j]))
            u_max[b, j] = max(u_max[b, j], abs(u[b, j]))
