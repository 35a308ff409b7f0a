"""weldsense history: the passes in the history database and the trend of the score."""

from __future__ import annotations

NAME = "history"
HELP = "list recorded passes (scores, per-quantity percent in tolerance) and the score trend"
EXAMPLE = """
weldsense history
weldsense history --welder alice --history ~/welds/history.db
"""


def add_arguments(p):
    p.add_argument("--welder", help="only this welder's passes")
    p.add_argument("--procedure", help="only passes on this procedure")
    p.add_argument(
        "--history",
        metavar="PATH",
        help="database file (default: $WELDSENSE_HISTORY or ~/.local/share/weldsense/history.db)",
    )
    p.add_argument("--limit", type=int, default=30, help="show the last N passes (default 30)")


def format_table(rows, limit=30) -> str:
    from ..report.history import QUANTITY_NAMES

    head = ["id", "date", "welder", "procedure", "score"] + [f"{q}%" for q in QUANTITY_NAMES]
    body = []
    for r in rows[-limit:]:

        def f(v, spec=".0f"):
            return "–" if v is None else format(v, spec)

        body.append([str(r["id"]), str(r["date"])[:16].replace("T", " "), str(r["welder"]), str(r["procedure"] or "–"),
                     f(r["score"], ".1f")] + [f(r.get(f"{q}_pct")) for q in QUANTITY_NAMES])  # fmt: skip
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)
    ]

    def line(cells):
        return "  ".join(
            c.rjust(w) if i >= 4 or i == 0 else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )

    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(b) for b in body])


def run(args) -> int:
    from ..report.history import History, default_history_path, score_trend

    path = args.history or default_history_path()
    from pathlib import Path

    if not Path(path).expanduser().is_file():
        print(f"no passes recorded yet ({path})")
        return 0
    with History(path) as h:
        rows = h.passes(welder=args.welder, procedure=args.procedure)
    if not rows:
        who = f" for welder {args.welder!r}" if args.welder else ""
        print(f"no passes{who} in {path}")
        return 0
    print(format_table(rows, args.limit))
    print()
    welders = sorted({r["welder"] for r in rows})
    for w in welders:
        sc = [r["score"] for r in rows if r["welder"] == w]
        tr = score_trend(sc)
        trend = "–" if tr is None else f"{tr:+.2f} points per pass"
        n = sum(s is not None for s in sc)
        print(
            f"{w}: {n} scored pass(es), last {sc[-1] if sc[-1] is None else round(sc[-1], 1)}, trend {trend}"
        )
    return 0
