"""The ``weldsense`` command: a thin layer that parses, calls the library and prints.

Each sub-command lives in its own module of this package and defines
``NAME``, ``HELP``, ``EXAMPLE``, ``add_arguments(parser)`` and ``run(args) -> int``.
Library imports happen inside ``run`` so ``weldsense --help`` stays fast.
Bad input raises a :class:`weldsense.WeldsenseError`; it is printed as one line
and the exit status is 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ..errors import WeldsenseError

COMMANDS = [
    "demo",
    "simulate",
    "calibrate",
    "calibrate_imu",
    "process",
    "importer",
    "live",
    "report",
    "history",
]


def _load(name):
    try:
        return importlib.import_module(f"weldsense.cli.{name}")
    except ModuleNotFoundError as exc:  # a command whose module is not there yet
        if exc.name == f"weldsense.cli.{name}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="weldsense",
        description="Camera + IMU monitoring of a welder's torch (travel/work angle, speed, arc length, aim).",
        epilog="example:\n  weldsense demo\n  weldsense process SESSION --out OUT",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"weldsense {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        mod = _load(name)
        if mod is None:
            continue
        p = sub.add_parser(
            mod.NAME,
            help=mod.HELP,
            description=mod.HELP,
            epilog="example:\n  " + "\n  ".join(mod.EXAMPLE.strip().splitlines()),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("-v", "--verbose", action="count", default=0, help="more detail (-vv: debug)")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    level = {0: logging.WARNING, 1: logging.INFO}.get(args.verbose, logging.DEBUG)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args._run(args) or 0)
    except WeldsenseError as exc:
        print(f"weldsense {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"weldsense {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
