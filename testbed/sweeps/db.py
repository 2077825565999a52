"""The results database of sweeps: one SQLite file, one row per run, readable by pandas.

Tables (``pandas.read_sql("SELECT * FROM sweep_results", sqlite3.connect(path))`` reads
them as they are):

- ``runs``: one row per run, keyed by ``key`` (a hash of the run's resolved config and
  seed, :func:`~testbed.sweeps.runs.run_key`); a column per metric of
  :data:`METRICS` (SI units, named as in :class:`~testbed.studies.compare_stats.SummaryRow`
  and :class:`~testbed.experiments.records.RunSummary`; NaN is ``NULL``), the identity
  columns ``world``, ``pair``, ``seed``, ``weight`` (the risk weight the path was planned
  with, 0 for a shortest path) and ``lidar_range_m``, ``status`` (``done`` or
  ``failed``) with ``error``, ``config`` (the resolved run config as JSON), the timings
  ``started_at`` / ``finished_at`` (ISO 8601, UTC) and ``wall_s``, ``host`` and
  ``code_version``.
- ``sweeps``: one row per sweep name: its spec (JSON) and swept fields.
- ``sweep_runs``: which run is which (point, planner, pair, seed) of which sweep;
  ``point_values`` holds the point's swept values as JSON. Two points may share a run
  (every risk weight drives the same shortest path).
- ``sweep_results``: a view, ``sweep_runs`` joined with ``runs``.
- ``search_trials``: a search's finished trials (:mod:`~testbed.sweeps.search`): its
  ``number`` (the point of its runs in ``sweep_runs``), ``params`` (the point's values
  as JSON) and the objective's ``value`` (``NULL`` where no run gave one).

Only the coordinating process writes, one transaction per finished run, in WAL mode:
a process killed at any moment leaves every committed run whole and no other, and
readers (a report, a notebook) can read while a sweep appends.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from testbed.experiments.records import RunSummary
from testbed.studies.compare_stats import SummaryRow

# Columns of SummaryRow that identify a run rather than measure it.
_IDENTITY = ("pair", "planner", "seed")
# RunSummary fields SummaryRow already has (``reached`` is ``success``).
_DUPLICATES = ("ape_rmse_m", "ape_mean_m", "ape_max_m", "collisions", "outcome", "reached")
_SQL_TYPES = {"bool": "INTEGER", "int": "INTEGER", "int | None": "INTEGER", "str": "TEXT"}

# Every metric of a run: (column, SQLite type).
METRICS: tuple[tuple[str, str], ...] = tuple(
    (f.name, _SQL_TYPES.get(str(f.type), "REAL"))
    for f in (
        *(f for f in fields(SummaryRow) if f.name not in _IDENTITY),
        *(f for f in fields(RunSummary) if f.name not in _DUPLICATES),
    )
)
METRIC_NAMES = tuple(name for name, _ in METRICS)
# Metrics measured on the wall clock: they differ between two runs of the same config.
WALL_CLOCK_METRICS = ("planning_time_s", "real_time_factor")

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    world TEXT NOT NULL,
    pair TEXT NOT NULL,
    seed INTEGER NOT NULL,
    weight REAL NOT NULL,
    lidar_range_m REAL NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('done', 'failed')),
    error TEXT,
    {", ".join(f"{name} {kind}" for name, kind in METRICS)},
    config TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    wall_s REAL,
    host TEXT,
    code_version TEXT
);
CREATE TABLE IF NOT EXISTS sweeps (
    name TEXT PRIMARY KEY,
    spec TEXT NOT NULL,
    fields TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS sweep_runs (
    sweep TEXT NOT NULL REFERENCES sweeps (name),
    point INTEGER NOT NULL,
    point_values TEXT NOT NULL,
    planner TEXT NOT NULL,
    pair TEXT NOT NULL,
    seed INTEGER NOT NULL,
    key TEXT NOT NULL,
    PRIMARY KEY (sweep, point, planner, pair, seed)
);
CREATE INDEX IF NOT EXISTS sweep_runs_key ON sweep_runs (key);
CREATE TABLE IF NOT EXISTS search_trials (
    sweep TEXT NOT NULL REFERENCES sweeps (name),
    number INTEGER NOT NULL,
    params TEXT NOT NULL,
    value REAL,
    finished_at TEXT NOT NULL,
    PRIMARY KEY (sweep, number)
);
CREATE VIEW IF NOT EXISTS sweep_results AS
    SELECT m.sweep, m.point, m.point_values, m.planner, r.*
    FROM sweep_runs AS m JOIN runs AS r ON r.key = m.key;
"""

_RUN_COLUMNS = (
    "key",
    "world",
    "pair",
    "seed",
    "weight",
    "lidar_range_m",
    "status",
    "error",
    *METRIC_NAMES,
    "config",
    "started_at",
    "finished_at",
    "wall_s",
    "host",
    "code_version",
)


@dataclass(frozen=True)
class Member:
    """One (point, planner, pair, seed) of a sweep and the run that answers it."""

    point: int
    point_values: dict[str, Any]
    planner: str
    pair: str
    seed: int
    key: str


def connect(path: str | Path) -> sqlite3.Connection:
    """Open (or create) a results database, schema in place, WAL journal on."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(target, timeout=30.0)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA synchronous=NORMAL")
    con.executescript(_SCHEMA)
    _add_new_metrics(con)
    return con


def _add_new_metrics(con: sqlite3.Connection) -> None:
    """Give a database made by an older version the metric columns it lacks (NULL in its
    rows), so it resumes and takes new rows instead of failing on their columns."""
    have = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
    with con:
        for name, kind in METRICS:
            if name not in have:
                con.execute(f"ALTER TABLE runs ADD COLUMN {name} {kind}")


def register_sweep(
    con: sqlite3.Connection,
    name: str,
    spec: dict[str, Any],
    swept: Sequence[str],
    members: Iterable[Member],
    now: str,
) -> None:
    """Record (or replace) a sweep's spec and its members, in one transaction."""
    with con:
        con.execute(
            "INSERT INTO sweeps (name, spec, fields, updated_at) VALUES (?, ?, ?, ?) "
            "ON CONFLICT (name) DO UPDATE SET spec = excluded.spec, fields = excluded.fields, "
            "updated_at = excluded.updated_at",
            (name, json.dumps(spec), json.dumps(list(swept)), now),
        )
        con.execute("DELETE FROM sweep_runs WHERE sweep = ?", (name,))
        _insert_members(con, name, members)


def add_members(con: sqlite3.Connection, name: str, members: Iterable[Member]) -> None:
    """Add members to a registered sweep (a search's next trial), in one transaction."""
    with con:
        _insert_members(con, name, members)


def _insert_members(con: sqlite3.Connection, name: str, members: Iterable[Member]) -> None:
    con.executemany(
        "INSERT OR REPLACE INTO sweep_runs (sweep, point, point_values, planner, pair, seed, key) "
        "VALUES (?, ?, ?, ?, ?, ?, ?)",
        [
            (name, m.point, json.dumps(m.point_values), m.planner, m.pair, m.seed, m.key)
            for m in members
        ],
    )


def write_trial(
    con: sqlite3.Connection,
    name: str,
    number: int,
    params: dict[str, Any],
    value: float | None,
    now: str,
) -> None:
    """Record a search's finished trial, in one transaction."""
    with con:
        con.execute(
            "INSERT OR REPLACE INTO search_trials (sweep, number, params, value, finished_at) "
            "VALUES (?, ?, ?, ?, ?)",
            (name, number, json.dumps(params), value, now),
        )


def trials(con: sqlite3.Connection, name: str) -> list[tuple[int, dict[str, Any], float | None]]:
    """A search's finished trials, ``(number, params, value)`` in number order."""
    rows = con.execute(
        "SELECT number, params, value FROM search_trials WHERE sweep = ? ORDER BY number", (name,)
    )
    return [(n, json.loads(p), v) for n, p, v in rows]


def statuses(con: sqlite3.Connection) -> dict[str, str]:
    """``{key: status}`` of every run in the database."""
    return dict(con.execute("SELECT key, status FROM runs"))


def write_run(con: sqlite3.Connection, row: dict[str, Any]) -> None:
    """Insert one finished run (a dict of :data:`_RUN_COLUMNS`), in one transaction.

    A failed run is replaced by its retry; a ``done`` row is never changed.
    """
    names = ", ".join(_RUN_COLUMNS)
    marks = ", ".join("?" for _ in _RUN_COLUMNS)
    updates = ", ".join(f"{c} = excluded.{c}" for c in _RUN_COLUMNS if c != "key")
    with con:
        con.execute(
            f"INSERT INTO runs ({names}) VALUES ({marks}) ON CONFLICT (key) DO UPDATE SET "
            f"{updates} WHERE runs.status != 'done'",
            [row[c] for c in _RUN_COLUMNS],
        )
