"""The results database of a campaign, ``DIR/campaign.sqlite``: one transaction per finished run,
so an interrupted campaign keeps every run that finished.

Schema::

    campaign(key TEXT PRIMARY KEY, value TEXT)         -- store_format, name, definition hash, file text, ...
    runs(run_index INTEGER PRIMARY KEY, grp TEXT, status TEXT ('ok' | 'failed'), error TEXT,
         stop_reason TEXT, sim_time_s REAL, wall_time_s REAL, worker TEXT, finished_at TEXT,
         params_json TEXT, metrics_json TEXT)
    params(run_index INTEGER, name TEXT, value, PRIMARY KEY (run_index, name))   -- the factors, SI
    metrics(run_index INTEGER, name TEXT, value REAL, PRIMARY KEY (run_index, name))  -- SI, NULL = n/a

Values are SI (angles in radians). ``campaign.store_format`` says what the stored values mean;
a database of another format is refused, never misread:

* format 1 (no ``store_format`` key): ``heading_error`` and ``heading_error_canopy`` were the
  flight-path (canopy) direction minus the direction into the wind;
* format 2: they are the study's delta-lambda, the direction into the wind minus the
  flight-path (canopy) direction (`metrics.heading_error`).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import sqlite3
from pathlib import Path

from .campaign import CampaignError

DB_NAME = "campaign.sqlite"
STORE_FORMAT = "2"
_FORMAT_CHANGES = {"1": "heading_error was the flight-path direction minus the direction into the wind; format 2 "
                        "has the study's sign, the direction into the wind minus the flight-path direction"}
_TABLES = {"campaign", "runs", "params", "metrics"}


class StoreError(CampaignError):
    """A campaign database cannot be used (names the file and why)."""


_SCHEMA = """
CREATE TABLE IF NOT EXISTS campaign (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_index INTEGER PRIMARY KEY,
    grp TEXT,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error TEXT,
    stop_reason TEXT,
    sim_time_s REAL,
    wall_time_s REAL,
    worker TEXT,
    finished_at TEXT,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS params (
    run_index INTEGER NOT NULL REFERENCES runs (run_index),
    name TEXT NOT NULL,
    value,
    PRIMARY KEY (run_index, name)
);
CREATE TABLE IF NOT EXISTS metrics (
    run_index INTEGER NOT NULL REFERENCES runs (run_index),
    name TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (run_index, name)
);
"""


def nan_to_none(v):
    return None if isinstance(v, float) and math.isnan(v) else v


class Store:
    """The campaign's SQLite file (only this process writes).

    A new (or empty) file gets the schema and this STORE_FORMAT; an existing one must be a
    campaign database of this format, else StoreError (with create=False it must exist).
    """

    def __init__(self, path: Path, *, create: bool = True):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise StoreError(f"{self.path} does not exist (no campaign has run into this folder)")
        try:
            self.conn = sqlite3.connect(str(self.path))
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the campaign database: {exc}") from None
        try:
            self._open()
        except sqlite3.Error as exc:
            self.conn.close()
            raise StoreError(f"{self.path} is not a usable campaign database (SQLite: {exc})") from None
        except StoreError:
            self.conn.close()
            raise

    def _open(self):
        tables = {r[0] for r in self.conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if tables and not _TABLES <= tables:
            raise StoreError(f"{self.path} is an SQLite file but not a campaign database (tables: "
                             f"{', '.join(sorted(tables))}): use another --out folder")
        if tables:
            fmt = dict(self.conn.execute("SELECT key, value FROM campaign")).get("store_format", "1")
            if fmt != STORE_FORMAT:
                why = _FORMAT_CHANGES.get(fmt, "a format this version does not know (a newer parafoil-cosim?)")
                raise StoreError(f"{self.path} holds campaign results in format {fmt}, this version reads format "
                                 f"{STORE_FORMAT} ({why}): its runs would be misread; run the campaign again into "
                                 f"another --out folder")
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        if not tables:
            self.conn.executescript(_SCHEMA)
            self.set_meta({"store_format": STORE_FORMAT})

    def close(self):
        self.conn.close()

    def meta(self) -> dict[str, str]:
        return dict(self.conn.execute("SELECT key, value FROM campaign"))

    def set_meta(self, values: dict[str, object]):
        with self.conn:
            self.conn.executemany("INSERT OR REPLACE INTO campaign (key, value) VALUES (?, ?)",
                                  [(k, str(v)) for k, v in values.items()])

    def done(self) -> set[int]:
        return {r[0] for r in self.conn.execute("SELECT run_index FROM runs")}

    def record(self, rec: dict, group: str, factors: dict):
        metrics = {k: nan_to_none(v) for k, v in rec["metrics"].items()}
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        i = rec["index"]
        with self.conn:
            self.conn.execute("DELETE FROM params WHERE run_index = ?", (i,))
            self.conn.execute("DELETE FROM metrics WHERE run_index = ?", (i,))
            self.conn.execute(
                "INSERT OR REPLACE INTO runs (run_index, grp, status, error, stop_reason, sim_time_s, wall_time_s, "
                "worker, finished_at, params_json, metrics_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (i, group, rec["status"], rec["error"], rec["stop_reason"], rec["sim_time_s"], rec["wall_time_s"],
                 rec["worker"], now, json.dumps(factors), json.dumps(metrics)))
            self.conn.executemany("INSERT INTO params (run_index, name, value) VALUES (?, ?, ?)",
                                  [(i, k, v) for k, v in factors.items()])
            self.conn.executemany("INSERT INTO metrics (run_index, name, value) VALUES (?, ?, ?)",
                                  [(i, k, v) for k, v in metrics.items()])

    def rows(self, limit: int | None = None) -> list[dict]:
        """Every recorded run, by index; metrics NaN where not applicable."""
        q = ("SELECT run_index, grp, status, error, stop_reason, sim_time_s, wall_time_s, worker, params_json, "
             "metrics_json FROM runs ORDER BY run_index")
        out = []
        for r in self.conn.execute(q):
            if limit is not None and r[0] >= limit:
                break
            m = {k: (math.nan if v is None else float(v)) for k, v in json.loads(r[9]).items()}
            out.append({"index": r[0], "group": r[1], "status": r[2], "error": r[3], "stop_reason": r[4],
                        "sim_time_s": r[5], "wall_time_s": r[6], "worker": r[7], "params": json.loads(r[8]),
                        "metrics": m})
        return out
