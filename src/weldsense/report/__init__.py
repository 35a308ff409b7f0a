"""Reports: summary.json (:mod:`.summary`), plots (:mod:`.plots`), report.html (:mod:`.html`)
and the history of passes (:mod:`.history`, SQLite)."""
