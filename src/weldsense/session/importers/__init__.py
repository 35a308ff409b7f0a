"""Importers: other recordings -> a session folder (DESIGN.md §4).

``import_broad`` (BROAD benchmark HDF5) and ``import_xio`` (x-io NGIMU / x-IMU3 CSV).
``IMPORTERS`` maps the CLI's format names to them.
"""

from .broad import import_broad
from .xio import import_xio

IMPORTERS = {"broad": import_broad, "xio": import_xio}

__all__ = ["import_broad", "import_xio", "IMPORTERS"]
