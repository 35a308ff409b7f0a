"""The history of passes: an embedded SQLite database, one row per pass.

Default file ``~/.local/share/weldsense/history.db`` (``$XDG_DATA_HOME`` respected),
overridden by the environment variable ``WELDSENSE_HISTORY`` or ``--history PATH``.

Durability: the database runs in WAL mode with ``synchronous=FULL`` and every
pass is written in one transaction, so a process killed mid-write (SIGKILL,
power cut of the process) leaves every committed pass and no partial one —
SQLite's own atomic commit does the work; we never write the file ourselves.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sqlite3
from pathlib import Path

import numpy as np

from ..errors import ConfigError

QUANTITY_NAMES = ("travel_angle", "work_angle", "travel_speed", "ctwd", "aim")
_QCOLS = [f"{q}_{k}" for q in QUANTITY_NAMES for k in ("mean", "std", "pct", "longest_s")]
_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS passes (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    welder TEXT NOT NULL,
    procedure TEXT,
    date TEXT NOT NULL,              -- ISO 8601, UTC
    score REAL,
    duration_s REAL,
    arc_on_s REAL,
    {", ".join(c + " REAL" for c in _QCOLS)},
    weave_freq_hz REAL,
    weave_amp_mm REAL,
    vision_pct REAL,
    session_path TEXT,
    out_dir TEXT,
    summary_json TEXT
);
CREATE INDEX IF NOT EXISTS passes_by_welder ON passes (welder, date, id);
"""
COLUMNS = (
    ["id", "welder", "procedure", "date", "score", "duration_s", "arc_on_s"]
    + _QCOLS
    + ["weave_freq_hz", "weave_amp_mm", "vision_pct", "session_path", "out_dir", "summary_json"]
)


def default_history_path() -> Path:
    env = os.environ.get("WELDSENSE_HISTORY")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "weldsense" / "history.db"


def score_trend(scores) -> float | None:
    """Least-squares slope of the score per pass (points per pass); None for fewer than 2 passes."""
    y = np.asarray([s for s in scores if s is not None], dtype=float)
    if y.size < 2:
        return None
    return float(np.polyfit(np.arange(y.size, dtype=float), y, 1)[0])


class History:
    """``History(path=None)``: open (and create) the database; ``add_pass`` / ``passes`` / ``trend``."""

    def __init__(self, path=None, create: bool = True):
        self.path = Path(path).expanduser() if path else default_history_path()
        if not create and not self.path.is_file():
            raise ConfigError(f"{self.path}: no history database there")
        if create:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise ConfigError(f"{self.path}: not a usable history database ({exc})") from None

    # -- context manager ------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self._db is not None:
            self._db.close()
            self._db = None

    # -- writing --------------------------------------------------------------------------
    def add_pass(
        self,
        welder: str,
        procedure: str | None = None,
        score: float | None = None,
        quantities: dict | None = None,
        date: str | None = None,
        duration_s=None,
        arc_on_s=None,
        weave: dict | None = None,
        vision_pct=None,
        session_path=None,
        out_dir=None,
        summary: dict | None = None,
    ) -> int:
        """Insert one pass in one transaction; returns its id.

        ``quantities``: {name: {"mean", "std", "pct_in_tolerance", "longest_excursion_s"}}
        as in summary.json.  ``date`` ISO 8601 (default: now, UTC).
        """
        if not welder:
            raise ConfigError("history: a pass needs a welder name")
        row = {
            "welder": str(welder),
            "procedure": procedure,
            "date": date or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "score": score,
            "duration_s": duration_s,
            "arc_on_s": arc_on_s,
            "weave_freq_hz": (weave or {}).get("frequency_hz"),
            "weave_amp_mm": (weave or {}).get("amplitude_mm"),
            "vision_pct": vision_pct,
            "session_path": str(Path(session_path).resolve()) if session_path else None,
            "out_dir": str(Path(out_dir).resolve()) if out_dir else None,
            "summary_json": json.dumps(summary, allow_nan=False) if summary is not None else None,
        }
        for q, st in (quantities or {}).items():
            if q in QUANTITY_NAMES and isinstance(st, dict):
                row[f"{q}_mean"] = st.get("mean")
                row[f"{q}_std"] = st.get("std")
                row[f"{q}_pct"] = st.get("pct_in_tolerance")
                row[f"{q}_longest_s"] = st.get("longest_excursion_s")
        keys = list(row)
        sql = f"INSERT INTO passes ({', '.join(keys)}) VALUES ({', '.join('?' * len(keys))})"
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            cur = db.execute(sql, [row[k] for k in keys])
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        return int(cur.lastrowid)

    def add_summary(
        self, summary: dict, welder: str | None = None, out_dir=None, session_path=None
    ) -> int:
        """Insert a pass from a summary.json dict (see :func:`weldsense.report.summary.build_summary`)."""
        proc = summary.get("procedure")
        if isinstance(proc, dict):
            proc = proc.get("name")
        return self.add_pass(
            welder=welder or summary.get("welder") or "unknown",
            procedure=proc,
            score=summary.get("score"),
            quantities=(summary.get("scoring") or {}).get("quantities")
            or summary.get("quantities"),
            date=summary.get("date"),
            duration_s=summary.get("duration_s"),
            arc_on_s=summary.get("arc_on_s"),
            weave=summary.get("weave"),
            vision_pct=(summary.get("sensor_use_pct") or {}).get("vision_pct"),
            session_path=session_path or summary.get("session"),
            out_dir=out_dir,
            summary={k: v for k, v in summary.items() if k not in ("history",)},
        )

    # -- reading --------------------------------------------------------------------------
    def passes(
        self, welder: str | None = None, procedure: str | None = None, with_summary: bool = False
    ) -> list[dict]:
        """Passes in the order they were added (date, then id), optionally of one welder / procedure."""
        cols = [c for c in COLUMNS if with_summary or c != "summary_json"]
        sql = f"SELECT {', '.join(cols)} FROM passes"
        cond, args = [], []
        if welder is not None:
            cond.append("welder = ?")
            args.append(welder)
        if procedure is not None:
            cond.append("procedure = ?")
            args.append(procedure)
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        sql += " ORDER BY date, id"
        return [dict(r) for r in self._db.execute(sql, args)]

    def welders(self) -> list[str]:
        return [
            r[0] for r in self._db.execute("SELECT DISTINCT welder FROM passes ORDER BY welder")
        ]

    def trend(self, welder: str | None = None, procedure: str | None = None) -> float | None:
        """Slope of the score per pass (points/pass) over the selected passes."""
        return score_trend([r["score"] for r in self.passes(welder, procedure)])

    def integrity_check(self) -> str:
        return str(self._db.execute("PRAGMA integrity_check").fetchone()[0])


def open_existing(path=None) -> History | None:
    """The history at ``path`` (default location when None) if the file exists, else None."""
    p = Path(path).expanduser() if path else default_history_path()
    return History(p) if p.is_file() else None


def record_pass(
    result_summary=None,
    out_dir=None,
    session_path=None,
    welder=None,
    history_path=None,
    *,
    procedure=None,
    db_path=None,
) -> int:
    """Enter a processed pass into the history; returns the pass id.

    ``result_summary`` is the summary dict (``Result.summary``) or, when it is a folder
    path, the output folder whose summary.json is read.  Where ``out_dir`` holds a
    summary.json, its entries win: the one the report completed (its date, which tells this
    pass from others written to the same folder, and its procedure, by which passes are
    compared).  The summary is completed with scores if it lacks them (``estimates.csv`` in
    ``out_dir`` is then read).  ``history_path``/``db_path`` (alias) select the database
    (default: see module docs).
    """
    if isinstance(result_summary, str | os.PathLike) and out_dir is None:
        out_dir, result_summary = result_summary, None
    summary = dict(result_summary or {})
    if out_dir is not None:
        p = Path(out_dir) / "summary.json"
        if p.is_file():
            disk = json.loads(p.read_text(encoding="utf-8"))
            summary = {**summary, **disk} if summary else disk
    if (
        "scoring" not in summary
        and out_dir is not None
        and (Path(out_dir) / "estimates.csv").is_file()
    ):
        import pandas as pd

        from .summary import build_summary

        df = pd.read_csv(Path(out_dir) / "estimates.csv")
        summary = build_summary(df, summary, procedure)
    if procedure is not None and not summary.get("procedure"):
        summary["procedure"] = getattr(procedure, "name", procedure)
    who = welder or summary.get("welder") or "unknown"
    with History(history_path or db_path) as h:
        return h.add_summary(summary, welder=who, out_dir=out_dir, session_path=session_path)
