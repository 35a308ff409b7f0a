"""Welding procedures: targets and tolerance bands for the five quantities of DESIGN.md §3.

A procedure is a TOML file (read with :mod:`tomllib`)::

    [procedure]
    name = "gmaw-flat-butt"
    process = "GMAW"                 # GTAW | GMAW | SMAW
    description = "..."

    [travel_angle]                   # degrees, > 0 push, < 0 drag
    target = 10.0
    low = 5.0
    high = 15.0
    weight = 1.0                     # optional, default 1; weight in the overall score

    [work_angle]    # degrees
    [travel_speed]  # mm/s
    [ctwd]          # mm (arc length for GTAW)
    [aim]           # mm, lateral offset of the tip from the joint line

Every quantity section is optional (a missing one is not scored).  Unknown keys
and out-of-range values raise :class:`weldsense.errors.ConfigError` naming the
file and the key.  Built-in presets live in ``weld/procedures/*.toml`` and are
named by their file stem (``load_procedure("gtaw-flat-butt")``).

Units here are the edge units (deg, mm, mm/s) because the procedure is what an
instructor writes; the scoring reads the ``*_deg``/``*_mm`` columns of
estimates.csv, so nothing is converted.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..errors import ConfigError

#: quantity -> (estimates.csv column, unit, allowed value range for target/low/high)
QUANTITIES: dict[str, tuple[str, str, tuple[float, float]]] = {
    "travel_angle": ("travel_angle_deg", "deg", (-90.0, 90.0)),
    "work_angle": ("work_angle_deg", "deg", (0.0, 180.0)),
    "travel_speed": ("travel_speed_mm_s", "mm/s", (0.0, 200.0)),
    "ctwd": ("ctwd_mm", "mm", (0.0, 100.0)),
    "aim": ("aim_mm", "mm", (-50.0, 50.0)),
}

#: human names used in reports
LABELS = {
    "travel_angle": "Travel angle",
    "work_angle": "Work angle",
    "travel_speed": "Travel speed",
    "ctwd": "CTWD / arc length",
    "aim": "Aim (lateral offset)",
}

PROCESSES = ("GTAW", "GMAW", "SMAW")
_BAND_KEYS = {"target", "low", "high", "weight"}
_META_KEYS = {"name", "process", "description", "sources"}


@dataclass(frozen=True)
class Band:
    """Target and tolerance band of one quantity, in edge units (deg, mm, mm/s)."""

    quantity: str
    target: float
    low: float
    high: float
    weight: float = 1.0

    @property
    def column(self) -> str:
        return QUANTITIES[self.quantity][0]

    @property
    def unit(self) -> str:
        return QUANTITIES[self.quantity][1]

    @property
    def width(self) -> float:
        return self.high - self.low

    def contains(self, value):
        """True where low <= value <= high (NaN -> False)."""
        import numpy as np

        v = np.asarray(value, dtype=float)
        return (v >= self.low) & (v <= self.high)


@dataclass(frozen=True)
class Procedure:
    name: str
    process: str
    bands: dict[str, Band]
    description: str = ""
    sources: tuple[str, ...] = ()
    path: str | None = field(default=None, compare=False)

    def band(self, quantity: str) -> Band | None:
        return self.bands.get(quantity)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "process": self.process,
            "description": self.description,
            "path": self.path,
            "bands": {
                q: {
                    "target": b.target,
                    "low": b.low,
                    "high": b.high,
                    "weight": b.weight,
                    "unit": b.unit,
                }
                for q, b in self.bands.items()
            },
        }


def preset_names() -> list[str]:
    """Names of the built-in presets (file stems of weld/procedures/*.toml)."""
    d = resources.files("weldsense.weld") / "procedures"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def _number(where: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: key '{key}' must be a number, got {value!r}")
    v = float(value)
    if v != v or v in (float("inf"), float("-inf")):
        raise ConfigError(f"{where}: key '{key}' must be finite, got {value!r}")
    return v


def parse_procedure(data: dict, where: str = "<procedure>") -> Procedure:
    """Validate a parsed TOML mapping; ``where`` names the file in error messages."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a TOML table")
    unknown = set(data) - {"procedure"} - set(QUANTITIES)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key '{sorted(unknown)[0]}' (expected [procedure] and any of "
            f"{', '.join(QUANTITIES)})"
        )
    meta = data.get("procedure", {})
    if not isinstance(meta, dict):
        raise ConfigError(f"{where}: 'procedure' must be a table")
    bad = set(meta) - _META_KEYS
    if bad:
        raise ConfigError(
            f"{where}: unknown key 'procedure.{sorted(bad)[0]}' (expected {sorted(_META_KEYS)})"
        )
    name = meta.get("name", Path(where).stem)
    process = str(meta.get("process", "GTAW")).upper()
    if process not in PROCESSES:
        raise ConfigError(
            f"{where}: key 'procedure.process' must be one of {PROCESSES}, got {process!r}"
        )
    sources = meta.get("sources", [])
    if not isinstance(sources, list) or not all(isinstance(s, str) for s in sources):
        raise ConfigError(f"{where}: key 'procedure.sources' must be a list of strings")
    bands: dict[str, Band] = {}
    for q, (_col, unit, (vmin, vmax)) in QUANTITIES.items():
        if q not in data:
            continue
        sec = data[q]
        if not isinstance(sec, dict):
            raise ConfigError(f"{where}: '{q}' must be a table with target, low, high")
        bad = set(sec) - _BAND_KEYS
        if bad:
            raise ConfigError(
                f"{where}: unknown key '{q}.{sorted(bad)[0]}' (expected {sorted(_BAND_KEYS)})"
            )
        for k in ("target", "low", "high"):
            if k not in sec:
                raise ConfigError(f"{where}: missing key '{q}.{k}'")
        vals = {k: _number(where, f"{q}.{k}", sec[k]) for k in ("target", "low", "high")}
        for k, v in vals.items():
            if not vmin <= v <= vmax:
                raise ConfigError(
                    f"{where}: key '{q}.{k}' = {v:g} {unit} is out of range [{vmin:g}, {vmax:g}]"
                )
        if not vals["low"] <= vals["target"] <= vals["high"] or vals["low"] == vals["high"]:
            raise ConfigError(
                f"{where}: key '{q}': expected low < high and low <= target <= high, got "
                f"low={vals['low']:g}, target={vals['target']:g}, high={vals['high']:g}"
            )
        w = _number(where, f"{q}.weight", sec.get("weight", 1.0))
        if not 0.0 <= w <= 100.0:
            raise ConfigError(f"{where}: key '{q}.weight' = {w:g} is out of range [0, 100]")
        bands[q] = Band(q, vals["target"], vals["low"], vals["high"], w)
    if not bands:
        raise ConfigError(f"{where}: no quantity section (expected any of {', '.join(QUANTITIES)})")
    if sum(b.weight for b in bands.values()) <= 0:
        raise ConfigError(f"{where}: the weights of all quantities are zero")
    return Procedure(
        str(name), process, bands, str(meta.get("description", "")), tuple(sources), where
    )


def load_procedure(name_or_path, base_dir=None) -> Procedure:
    """A built-in preset by name (``gtaw-flat-butt``) or a TOML file by path.

    weld.yaml's ``procedure:`` value is passed here unchanged; a relative path is
    looked up in ``base_dir`` (e.g. the session folder) when it is not found as given.
    """
    if isinstance(name_or_path, Procedure):
        return name_or_path
    s = str(name_or_path)
    p = Path(s).expanduser()
    if (
        base_dir is not None
        and not p.is_absolute()
        and not p.is_file()
        and (Path(base_dir) / p).is_file()
    ):
        p = Path(base_dir) / p
    if s in preset_names() and not p.is_file():
        res = resources.files("weldsense.weld") / "procedures" / f"{s}.toml"
        where = f"weld/procedures/{s}.toml"
        text = res.read_text(encoding="utf-8")
    elif p.is_file():
        where = str(p)
        text = p.read_text(encoding="utf-8")
    else:
        raise ConfigError(
            f"procedure '{s}': neither a file nor a built-in preset (presets: {', '.join(preset_names())})"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    proc = parse_procedure(data, where)
    return proc


def procedure_for(process: str | None = None, joint: str = "flat-butt") -> Procedure:
    """The preset for a process (GTAW/GMAW/SMAW) and joint, the default being flat butt."""
    proc = (process or "GTAW").lower()
    name = f"{proc}-{joint}"
    if name not in preset_names():
        name = f"{proc}-flat-butt" if f"{proc}-flat-butt" in preset_names() else "gtaw-flat-butt"
    return load_procedure(name)
