"""One campaign run -> the paper's indices (pure: no rclpy, no dask).

:func:`run_indices` is :func:`tsmc_ros.tools.inprocess.run_indices`: the indices-only in-process
run (no per-sample log, no bag), equal to ``tsmc metrics`` on the same run's bag.

:func:`execute` is the task a campaign ships to a worker: it takes a :class:`ResolvedRun` and
returns the row fragment of the store (status, error, wall_s and the indices per joint). It
never raises for a failing run: the error is the row's ``error``.
"""
from __future__ import annotations

import os
import time
import traceback
from typing import Any

from tsmc_ros.tools.campaign.resolve import ResolvedRun
from tsmc_ros.core.metrics import INDEX_NAMES
from tsmc_ros.tools.inprocess import RunIndices, run_indices

__all__ = ['RunIndices', 'execute', 'index_columns', 'run_indices']


def index_columns(joint_names: tuple[str, ...]) -> list[str]:
    """``L2e_joint1, eF_joint1, L2u_joint1, um_joint1, L2e_joint2, ...``."""
    return [f'{name}_{j}' for j in joint_names for name in INDEX_NAMES]


def _loopback_env() -> None:
    # Workers import nothing ROS, but keep DDS on loopback in case anything ever does.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)


def execute(run: ResolvedRun) -> dict[str, Any]:
    """Simulate ``run`` (fresh plant and controller) and return its row fragment:
    ``run_id, status ('ok' | 'failed'), error, wall_s, steps, saturation_count`` and the
    index columns of :func:`index_columns`."""
    _loopback_env()
    row: dict[str, Any] = {'run_id': run.run_id, 'status': 'failed', 'error': run.error,
                           'wall_s': 0.0, 'steps': None, 'saturation_count': None}
    if run.error or run.plant is None:
        return row
    t0 = time.perf_counter()
    try:
        res = run_indices(run.controller, run.duration, plant_params=run.plant,
                          controller_params=run.controller_params, seed=run.seed,
                          reference=run.reference)
    except Exception as exc:        # noqa: BLE001 (any failure of a run is that run's result)
        row['error'] = f'{type(exc).__name__}: {exc}'
        if not isinstance(exc, (ValueError, RuntimeError, ArithmeticError)):
            row['error'] += ' | ' + traceback.format_exc(limit=3).replace('\n', ' ')[-600:]
        row['wall_s'] = time.perf_counter() - t0
        return row
    row.update(status='ok', error='', wall_s=time.perf_counter() - t0, steps=res.steps,
               saturation_count=res.saturation_count)
    for i, j in enumerate(run.plant.joint_names):
        for name in INDEX_NAMES:
            row[f'{name}_{j}'] = float(getattr(res, name)[i])
    return row
