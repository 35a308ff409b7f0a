"""weldsense report OUT: (re)build OUT/report.html and OUT/summary.json from OUT/estimates.csv."""

from __future__ import annotations

NAME = "report"
HELP = "(re)build the HTML report (and summary.json) of a processed output folder"
EXAMPLE = """
weldsense report OUT
weldsense report OUT --procedure gmaw-fillet --history ~/welds/history.db
"""


def add_arguments(p):
    p.add_argument(
        "out", help="output folder of 'weldsense process' (holds estimates.csv, summary.json)"
    )
    p.add_argument(
        "--procedure", help="procedure preset name or TOML file (default: the one in summary.json)"
    )
    p.add_argument(
        "--history",
        metavar="PATH",
        help="history database for the comparison with previous passes "
        "(default: $WELDSENSE_HISTORY or ~/.local/share/weldsense/history.db)",
    )
    p.add_argument(
        "--no-history", action="store_true", help="leave out the comparison with previous passes"
    )


def run(args) -> int:
    from pathlib import Path

    from ..errors import SessionError
    from ..report.html import write_report

    out = Path(args.out)
    if not out.is_dir():
        raise SessionError(
            f"{out}: no such output folder (expected the --out folder of 'weldsense process')"
        )
    history = False if args.no_history else (args.history or None)
    path = write_report(out, procedure=args.procedure, history=history)
    import json

    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    score = s.get("score")
    print(f"{path}  score {'–' if score is None else f'{score:.0f}'}/100")
    return 0
