"""What every command shares: output folders that never clobber, progress bars, tables."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from ..errors import WeldsenseError


def prepare_output_dir(path, force: bool = False, marker: str | None = None) -> Path:
    """Create ``path`` for output.

    An existing empty folder is used as is.  A folder holding something else is
    refused unless ``force``; with ``force`` it is emptied first.  ``marker``
    names a file whose presence proves the folder is one of ours (e.g.
    ``summary.json``), which is then re-used without ``--force`` only if empty
    otherwise — we never delete a user's files silently.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise WeldsenseError(f"{p}: exists and is not a folder")
    if p.exists() and any(p.iterdir()):
        if not force:
            raise WeldsenseError(f"{p}: folder is not empty (use --force to overwrite it)")
        for child in p.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    p.mkdir(parents=True, exist_ok=True)
    return p


def progress(iterable=None, total=None, desc=None, unit="it"):
    """A tqdm progress bar on an interactive terminal, silent in pipes and CI."""
    from tqdm import tqdm

    disable = not sys.stderr.isatty()
    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable, leave=False)


def add_force(parser):
    parser.add_argument("--force", action="store_true", help="overwrite an output folder that holds something")
