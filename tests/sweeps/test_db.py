"""The results database: one made by an older version (fewer metric columns) opens, takes
new rows and keeps its old ones."""

from __future__ import annotations

import sqlite3

from testbed.sweeps import db


def _row(key: str) -> dict:
    row = dict.fromkeys(db._RUN_COLUMNS)
    row.update(
        key=key,
        world="w",
        pair="a->b",
        seed=0,
        weight=0.0,
        lidar_range_m=6.0,
        status="done",
        config="{}",
        ape_rmse_m=0.1,
    )
    return row


def test_a_database_without_the_newer_metric_columns_gets_them(tmp_path):
    path = tmp_path / "old.db"
    con = db.connect(path)
    db.write_run(con, _row("old"))
    newer = db.METRIC_NAMES[-1]
    con.execute(f"ALTER TABLE runs DROP COLUMN {newer}")  # as an older version made it
    con.close()
    con = db.connect(path)
    db.write_run(con, {**_row("new"), newer: 1.5})
    rows = dict(con.execute(f"SELECT key, {newer} FROM runs"))
    assert rows == {"old": None, "new": 1.5}
    assert con.execute("SELECT COUNT(*) FROM runs WHERE ape_rmse_m = 0.1").fetchone() == (2,)
    con.close()
    assert sqlite3.connect(path).execute("PRAGMA integrity_check").fetchone() == ("ok",)
