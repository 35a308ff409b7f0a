"""``weldsense import FORMAT FILE --out SESSION``: convert another recording to a session folder."""

from __future__ import annotations

NAME = "import"
HELP = (
    "convert a recording from another format (broad: BROAD HDF5, xio: x-io CSV) to a session folder"
)
EXAMPLE = """
weldsense import broad 02_undisturbed_slow_rotation_B.hdf5 --out broad02
weldsense import xio sensors.csv --out xio-session --force
"""

FORMATS = ("broad", "xio")


def add_arguments(p) -> None:
    from .common import add_force

    p.add_argument("format", metavar="FORMAT", help=f"input format: {', '.join(FORMATS)}")
    p.add_argument(
        "file", metavar="FILE", help="the recording to convert (.hdf5 for broad, .csv for xio)"
    )
    p.add_argument("--out", required=True, metavar="SESSION", help="session folder to write")
    add_force(p)


def run(args) -> int:
    import logging

    from ..errors import WeldsenseError
    from ..session.importers import IMPORTERS
    from ..session.reader import load_session

    fmt = args.format.lower()
    if fmt not in IMPORTERS:
        raise WeldsenseError(
            f"unknown format {args.format!r} (expected one of {', '.join(sorted(IMPORTERS))})"
        )
    out = IMPORTERS[fmt](args.file, args.out, force=args.force)
    s = load_session(out)  # proves the result reads back
    logging.getLogger(__name__).info("wrote %s", out)
    mag = "" if s.imu.mag is None else ", magnetometer"
    truth = "" if s.truth is None else f", {len(s.truth.t)} truth rows"
    print(f"{out}: {len(s.imu.t)} IMU samples at {s.imu.rate_hz:.6g} Hz{mag}{truth}")
    return 0
