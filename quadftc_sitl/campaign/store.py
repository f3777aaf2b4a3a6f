"""One SQLite database per campaign (stdlib :mod:`sqlite3`, WAL journal).

Tables:

* ``meta(key, value)``: the campaign file's text and path, the base scenario and vehicle files'
  text, the code version, the laws and the flight count. Nothing that changes from run to run
  (no wall-clock time, no host name), so a resumed campaign's database equals an uninterrupted
  one's.
* ``flights``: one row per flight (``flight`` = case × number of laws + law index): every
  sampled parameter, the outcome and its figures (:data:`COLUMNS`).

Rows are written one chunk per transaction: a campaign killed at any moment leaves whole chunks
only, and ``--resume`` flies exactly the flights that have no row.
"""
from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from ..config import ConfigError
from ..core.faults import N_MOTORS

SCHEMA_VERSION = "2"   # 2: the FDI mode, the random reference, the FDI columns

# (column, SQL type): the sampled parameters, then the outcome (see spec.FlightParams.row and
# outcome.outcome_row, which produce exactly these keys).
PARAM_COLUMNS = [("case_id", "INTEGER"), ("law", "TEXT"), ("fdi", "TEXT"),
                 ("n_faulty", "INTEGER"),
                 ("motors", "TEXT"), ("severity", "REAL"), ("onset_s", "REAL"),
                 ("intermittent", "INTEGER"), ("on_s", "REAL"), ("off_s", "REAL"),
                 ("inertia_mismatch", "REAL")]
PARAM_COLUMNS += [(f"severity_m{m}", "REAL") for m in range(1, N_MOTORS + 1)]
PARAM_COLUMNS += [(f"onset_m{m}_s", "REAL") for m in range(1, N_MOTORS + 1)]
PARAM_COLUMNS += [("disturbance_rad_s2", "REAL"), ("dist_roll_rad_s2", "REAL"),
                  ("dist_pitch_rad_s2", "REAL"), ("dist_yaw_rad_s2", "REAL"),
                  ("init_roll_rad", "REAL"), ("init_pitch_rad", "REAL"),
                  ("init_yaw_rad", "REAL")]
PARAM_COLUMNS += [(f"ref_{a}_{q}", "REAL") for a in ("roll", "pitch", "yaw")
                  for q in ("amp_rad", "hz", "phase_rad")]
OUTCOME_COLUMNS = [("status", "TEXT"), ("reason", "TEXT"), ("t_loss_s", "REAL"),
                   ("steps", "INTEGER"), ("flown_s", "REAL")]
for _w in ("pre", "post"):
    OUTCOME_COLUMNS += [(f"rmse_{_w}_{a}_rad", "REAL") for a in ("roll", "pitch", "yaw")]
    OUTCOME_COLUMNS += [(f"peak_{_w}_{a}_rad", "REAL") for a in ("roll", "pitch", "yaw")]
OUTCOME_COLUMNS += [("peak_error_rad", "REAL"), ("tv_per_s", "REAL"), ("rms_dev", "REAL"),
                    ("sat_frac", "REAL")]
# the FDI's (analysis.outcome.fdi_columns; NULL for flights flown without it)
OUTCOME_COLUMNS += [("detections", "INTEGER"), ("false_alarms", "INTEGER"),
                    ("detect_delay_s", "REAL"), ("isolated_motor", "INTEGER"),
                    ("isolation_ok", "INTEGER"), ("relaxed_s", "REAL"),
                    ("altitude_lost_m", "REAL"), ("spin_max_rad_s", "REAL"), ("error", "TEXT")]
COLUMNS = [("flight", "INTEGER PRIMARY KEY")] + PARAM_COLUMNS + OUTCOME_COLUMNS
NAMES = [c for c, _ in COLUMNS]


class Store:
    def __init__(self, path: str | Path, conn: sqlite3.Connection):
        self.path = Path(path)
        self.conn = conn

    # -- opening --------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path) -> "Store":
        """An existing campaign database (report, export, scenario)."""
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: no such campaign database")
        conn = sqlite3.connect(str(p), timeout=30)
        try:
            names = {r[0] for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.DatabaseError as e:
            conn.close()
            raise ConfigError(f"{p}: not a campaign database: {e}") from None
        if not {"meta", "flights"} <= names:
            conn.close()
            raise ConfigError(f"{p}: not a campaign database (no meta/flights tables)")
        return cls(p, conn)

    @classmethod
    def create(cls, path: str | Path, meta: dict[str, str], resume: bool) -> "Store":
        """Create the database for a campaign, or (``resume``) reopen one made for the same
        campaign file and code version."""
        p = Path(path)
        exists = p.exists()
        if exists and not resume:
            raise ConfigError(f"{p}: exists; continue it with --resume, or choose another "
                              f"--out")
        if not exists and resume:
            raise ConfigError(f"{p}: nothing to resume (no such database)")
        p.parent.mkdir(parents=True, exist_ok=True)
        if exists:
            st = cls.open(p)
            old = st.meta()
            for key in ("campaign_text", "code_version", "schema_version"):
                if old.get(key) != meta.get(key):
                    st.close()
                    what = {"campaign_text": "the campaign file has changed",
                            "code_version": f"it was made by code version "
                                            f"{old.get(key)!r}, this is {meta.get(key)!r}",
                            "schema_version": "its schema version differs"}[key]
                    raise ConfigError(f"{p}: cannot resume: {what}; start a new database")
            st._pragmas()
            return st
        conn = sqlite3.connect(str(p), timeout=30)
        st = cls(p, conn)
        st._pragmas()
        with conn:
            conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
            conn.execute("CREATE TABLE flights (" + ", ".join(f"{c} {t}" for c, t in COLUMNS)
                         + ")")
            conn.executemany("INSERT INTO meta VALUES (?, ?)", sorted(meta.items()))
        return st

    def _pragmas(self) -> None:
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")   # WAL: durable at checkpoints, never
        #                                                  corrupt; a lost tail = lost chunks

    def close(self) -> None:
        try:
            self.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        except sqlite3.Error:
            pass
        self.conn.close()

    # -- reading and writing --------------------------------------------------------------
    def meta(self) -> dict[str, str]:
        return dict(self.conn.execute("SELECT key, value FROM meta"))

    def done_ids(self) -> set[int]:
        return {r[0] for r in self.conn.execute("SELECT flight FROM flights")}

    def add_rows(self, rows: list[dict]) -> None:
        """One chunk's rows, in one transaction (all or nothing)."""
        q = f"INSERT OR REPLACE INTO flights ({', '.join(NAMES)}) VALUES " \
            f"({', '.join('?' * len(NAMES))})"
        with self.conn:
            self.conn.executemany(q, [tuple(r.get(c) for c in NAMES) for r in rows])

    def rows(self, where: str = "", args: tuple = ()) -> list[dict]:
        cur = self.conn.execute(f"SELECT * FROM flights {where} ORDER BY flight", args)
        cols = [d[0] for d in cur.description]
        return [dict(zip(cols, r)) for r in cur]

    def row(self, flight: int) -> dict | None:
        r = self.rows("WHERE flight = ?", (int(flight),))
        return r[0] if r else None

    def count(self) -> int:
        return self.conn.execute("SELECT COUNT(*) FROM flights").fetchone()[0]


def db_size(path: str | Path) -> int:
    """Bytes on disk: the database and its WAL."""
    p = str(path)
    return sum(os.path.getsize(f) for f in (p, p + "-wal") if os.path.exists(f))
