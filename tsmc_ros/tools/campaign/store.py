"""The campaign store: ``DIR/campaign.sqlite`` (stdlib sqlite3, WAL) and ``DIR/runs.csv``.

Table ``runs``, one row per run, primary key ``run_id``::

    run_id, controller, seed, <one column per grid / random key, named as in the spec>,
    status (ok | failed), error, wall_s, steps, saturation_count, params_json,
    L2e_joint1, eF_joint1, L2u_joint1, um_joint1, ..., um_joint<n>

Table ``meta`` (key, value) holds the spec (``spec_json``, its canonical form) that made the
directory; a store made by another spec is refused. Each row is one transaction, so a killed
client leaves whole rows only, and the primary key makes a second insert of a run impossible.
Values that are lists (per-joint draws) are stored as JSON text.

``runs.csv`` is written from the table (to a temporary file, then renamed) when a campaign ends
or is interrupted; after a SIGKILL the store is the truth and the next run rewrites the CSV.
"""
from __future__ import annotations

import csv
import json
import os
import sqlite3
from pathlib import Path
from typing import Any, Iterable

from tsmc_ros.errors import StoreError

STORE_NAME = 'campaign.sqlite'
CSV_NAME = 'runs.csv'
SCHEMA_VERSION = '1'
_BASE_COLS = ('run_id', 'controller', 'seed')
_TAIL_COLS = ('status', 'error', 'wall_s', 'steps', 'saturation_count', 'params_json')


def _q(name: str) -> str:
    """A quoted SQL identifier (column names like ``plant.payload_mass``)."""
    return '"' + name.replace('"', '""') + '"'


def _cell(v: Any) -> Any:
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v, separators=(',', ':'))
    if isinstance(v, bool):
        return int(v)
    return v


class Store:
    """One campaign directory's sqlite store. Use :meth:`open` (creates or checks)."""

    def __init__(self, conn: sqlite3.Connection, path: Path, columns: list[str]) -> None:
        self.conn, self.path, self.columns = conn, path, columns

    # -- opening -------------------------------------------------------------------------------
    @classmethod
    def open(cls, directory: Path, spec_json: str, point_columns: Iterable[str],
             index_columns: Iterable[str], *, create: bool = True) -> 'Store':
        """Open ``directory/campaign.sqlite`` for the spec ``spec_json``; create it if absent
        (``create``). StoreError if it was made by another spec or is not a campaign store;
        nothing is written then."""
        path = Path(directory) / STORE_NAME
        exists = path.exists()
        if not exists and not create:
            raise StoreError(f'{directory}: no {STORE_NAME} (not a campaign directory)')
        if exists:
            spec_old = read_meta(path).get('spec_json')
            if spec_old is None:
                raise StoreError(f'{path}: not a campaign store (no spec recorded)')
            if spec_old != spec_json:
                raise StoreError(
                    f'{directory}: holds a campaign of another spec ({_spec_diff(spec_old, spec_json)}); '
                    'use a new --out directory (or the original spec to resume)')
        Path(directory).mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(path, timeout=30.0, isolation_level=None)
        conn.execute('PRAGMA journal_mode=WAL')
        conn.execute('PRAGMA synchronous=NORMAL')      # WAL + NORMAL: safe against a killed process
        columns = [*_BASE_COLS, *point_columns, *_TAIL_COLS, *index_columns]
        if not exists:
            defs = ['run_id TEXT PRIMARY KEY', 'controller TEXT NOT NULL', 'seed INTEGER NOT NULL']
            defs += [f'{_q(c)}' for c in point_columns]
            defs += ['status TEXT NOT NULL CHECK (status IN (\'ok\', \'failed\'))', 'error TEXT',
                     'wall_s REAL', 'steps INTEGER', 'saturation_count INTEGER',
                     'params_json TEXT NOT NULL']
            defs += [f'{_q(c)} REAL' for c in index_columns]
            with conn:
                conn.execute('BEGIN')
                conn.execute('CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)')
                conn.execute(f'CREATE TABLE runs ({", ".join(defs)})')
                conn.executemany('INSERT INTO meta VALUES (?, ?)', [
                    ('schema_version', SCHEMA_VERSION), ('spec_json', spec_json),
                    ('columns', json.dumps(columns))])
        else:
            stored = json.loads(read_meta(path).get('columns', '[]'))
            if stored != columns:
                conn.close()
                raise StoreError(f'{path}: its columns differ from this version\'s; '
                                 'use a new --out directory')
        return cls(conn, path, columns)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> 'Store':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- rows ----------------------------------------------------------------------------------
    def done_ids(self) -> set[str]:
        """run_ids with a row (ok or failed): what a resumed campaign skips."""
        return {r[0] for r in self.conn.execute('SELECT run_id FROM runs')}

    def insert(self, row: dict[str, Any]) -> bool:
        """Insert one row in its own transaction; False if the run_id already has one."""
        cols = [c for c in self.columns if c in row]
        sql = (f'INSERT OR IGNORE INTO runs ({", ".join(map(_q, cols))}) '
               f'VALUES ({", ".join("?" * len(cols))})')
        cur = self.conn.execute(sql, [_cell(row[c]) for c in cols])
        return cur.rowcount == 1

    def count(self) -> tuple[int, int]:
        """(rows, failed rows)."""
        n, f = self.conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(status = 'failed'), 0) FROM runs").fetchone()
        return int(n), int(f)

    def write_csv(self, path: Path | None = None) -> Path:
        """The table as CSV (atomic: temporary file, then rename); returns its path."""
        out = Path(path) if path is not None else self.path.parent / CSV_NAME
        tmp = out.with_suffix('.csv.tmp')
        cur = self.conn.execute(f'SELECT {", ".join(map(_q, self.columns))} FROM runs '
                                'ORDER BY controller, seed, run_id')
        with tmp.open('w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            w.writerows(cur)
        os.replace(tmp, out)
        return out


def read_meta(path: Path) -> dict[str, str]:
    """The ``meta`` table of a store file (read-only); StoreError if it is not a store."""
    try:
        conn = sqlite3.connect(f'file:{path}?mode=ro', uri=True, timeout=30.0)
        try:
            return dict(conn.execute('SELECT key, value FROM meta').fetchall())
        finally:
            conn.close()
    except sqlite3.Error as exc:
        raise StoreError(f'{path}: not a campaign store ({exc})') from None


def read_rows(directory: Path) -> tuple[dict[str, str], list[dict[str, Any]]]:
    """(meta, rows as dicts) of the store in ``directory`` (read-only)."""
    path = Path(directory) / STORE_NAME
    if not path.is_file():
        raise StoreError(f'{directory}: no {STORE_NAME} (not a campaign directory)')
    meta = read_meta(path)
    conn = sqlite3.connect(f'file:{path}?mode=ro', uri=True, timeout=30.0)
    try:
        conn.row_factory = sqlite3.Row
        rows = [dict(r) for r in conn.execute('SELECT * FROM runs ORDER BY controller, seed')]
    finally:
        conn.close()
    return meta, rows


def _spec_diff(old: str, new: str) -> str:
    a, b = json.loads(old), json.loads(new)
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return 'differs in ' + ', '.join(keys) if keys else 'differs'
