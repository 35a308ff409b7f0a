"""History database: passes, trend, CLI, and no loss when the writer is killed mid-write."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from weldsense.cli import main
from weldsense.errors import ConfigError
from weldsense.report.history import History, default_history_path, record_pass, score_trend


def test_add_and_query_passes(tmp_path):
    db = tmp_path / "h.db"
    q = {
        "travel_angle": {
            "mean": 17.0,
            "std": 1.5,
            "pct_in_tolerance": 91.0,
            "longest_excursion_s": 0.4,
        }
    }
    with History(db) as h:
        a = h.add_pass(
            "ana",
            "gtaw-flat-butt",
            70.0,
            q,
            date="2026-12-01T10:00:00+00:00",
            session_path=tmp_path,
            out_dir=tmp_path / "o",
            summary={"score": 70.0},
        )
        b = h.add_pass("ana", "gtaw-flat-butt", 80.0, date="2026-12-02T10:00:00+00:00")
        h.add_pass("bob", "gmaw-fillet", 55.0, date="2026-12-01T11:00:00+00:00")
        assert b == a + 1
        rows = h.passes(welder="ana")
        assert [r["score"] for r in rows] == [70.0, 80.0]
        assert rows[0]["travel_angle_pct"] == 91.0 and rows[0]["travel_angle_longest_s"] == 0.4
        assert rows[0]["session_path"] == str(tmp_path.resolve())
        assert h.passes(procedure="gmaw-fillet")[0]["welder"] == "bob"
        assert h.welders() == ["ana", "bob"]
        assert h.trend("ana") == pytest.approx(10.0)
        assert json.loads(h.passes("ana", with_summary=True)[0]["summary_json"]) == {"score": 70.0}
        assert h.integrity_check() == "ok"
        mode = h._db.execute("PRAGMA journal_mode").fetchone()[0]
        assert mode.lower() == "wal"
    with pytest.raises(ConfigError, match="welder"):
        History(db).add_pass("", "x", 1.0)


def test_score_trend_is_the_least_squares_slope():
    y = [50.0, 57.0, 55.0, 66.0, 70.0]
    assert score_trend(y) == pytest.approx(np.polyfit(np.arange(5), y, 1)[0])
    assert score_trend([50.0]) is None and score_trend([None, 3.0]) is None


def test_default_path_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("WELDSENSE_HISTORY", str(tmp_path / "x.db"))
    assert default_history_path() == tmp_path / "x.db"
    monkeypatch.delenv("WELDSENSE_HISTORY")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert default_history_path() == tmp_path / "data" / "weldsense" / "history.db"


def test_not_a_database(tmp_path):
    p = tmp_path / "junk.db"
    p.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(ConfigError, match="junk.db"):
        History(p)


def test_record_pass_from_an_output_folder(tmp_path):
    from weldsense.weld.synthetic import PassSpec, synthetic_pass

    out = tmp_path / "out"
    out.mkdir()
    synthetic_pass("gtaw-flat-butt", PassSpec(duration_s=6, rate_hz=100), seed=0).to_csv(
        out / "estimates.csv", index=False
    )
    (out / "summary.json").write_text(json.dumps({"duration_s": 9.0}))
    db = tmp_path / "h.db"
    # the signature, and the live engine's (folder first, db_path=...)
    i1 = record_pass(
        {"welder": "cy", "score": 42.0, "procedure": "gtaw-flat-butt"},
        out,
        tmp_path / "s",
        "cy",
        db,
    )
    i2 = record_pass(out, welder="cy", procedure="gtaw-flat-butt", db_path=db)
    with History(db) as h:
        rows = h.passes("cy")
    assert [r["id"] for r in rows] == [i1, i2]
    assert rows[1]["score"] is not None and rows[1]["score"] > 90  # scored from estimates.csv
    assert rows[1]["out_dir"] == str(out.resolve())
    assert rows[1]["duration_s"] == 9.0


def test_history_cli(tmp_path, capsys):
    db = tmp_path / "h.db"
    with History(db) as h:
        for i, s in enumerate([50.0, 60.0, 65.0]):
            h.add_pass(
                "ana",
                "gtaw-flat-butt",
                s,
                {"aim": {"pct_in_tolerance": 80.0 + i}},
                date=f"2026-12-0{i + 1}T10:00:00+00:00",
            )
        h.add_pass("bob", "gtaw-flat-butt", 30.0)
    assert main(["history", "--history", str(db), "--welder", "ana"]) == 0
    out = capsys.readouterr().out
    assert "bob" not in out and out.count("ana") >= 3
    assert "+7.50 points per pass" in out
    assert "82" in out  # aim percent of the last pass
    assert main(["history", "--history", str(tmp_path / "none.db")]) == 0
    assert "no passes" in capsys.readouterr().out


WRITER = textwrap.dedent(
    """
    import sys
    from weldsense.report.history import History
    h = History(sys.argv[1])
    big = {"blob": "x" * 400_000}        # a large summary makes every commit a long write
    q = {"travel_angle": {"mean": 1.0, "std": 2.0, "pct_in_tolerance": 3.0, "longest_excursion_s": 4.0}}
    i = 0
    while True:
        pid = h.add_pass("w", "gtaw-flat-butt", float(i % 100), q, summary=dict(big, i=i))
        print(pid, flush=True)           # printed only after the commit returned
        i += 1
    """
)


@pytest.mark.parametrize("kill_after", [5, 23])
def test_killed_writer_leaves_an_intact_database(tmp_path, kill_after):
    db = tmp_path / "h.db"
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    p = subprocess.Popen([sys.executable, str(script), str(db)], stdout=subprocess.PIPE, text=True)
    committed = []
    try:
        deadline = time.monotonic() + 60
        while len(committed) < kill_after and time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            committed.append(int(line))
        time.sleep(0.013 * kill_after % 0.05)  # land the kill at a different point of a write
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    assert len(committed) == kill_after
    # a fresh connection: the WAL is recovered, the file is sound, every committed pass is there
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    ids = [r[0] for r in con.execute("SELECT id FROM passes ORDER BY id")]
    con.close()
    assert set(committed) <= set(ids)
    assert ids == list(range(1, len(ids) + 1))  # no hole, no half-written row
    with History(db) as h:
        rows = h.passes(with_summary=True)
        assert all(json.loads(r["summary_json"])["i"] == r["id"] - 1 for r in rows)
        h.add_pass("w", "gtaw-flat-butt", 1.0)  # and it takes new passes
