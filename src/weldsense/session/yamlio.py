"""YAML of the session folder: tolerant loading (EuRoC's ``%YAML:1.0``, OpenCV tags) and typed fields.

Every error is a :class:`SessionError` naming the file (relative to the session) and
the key, e.g. ``mav0/imu0/sensor.yaml: rate_hz: expected a positive number, got 'fast'``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from ..errors import SessionError


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads OpenCV FileStorage tags (``!!opencv-matrix``) as plain maps."""


def _map(loader, node):
    return loader.construct_mapping(node, deep=True)


_Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _map)
_Loader.add_constructor("tag:yaml.org,2002:opencv-nd-matrix", _map)

_DIRECTIVE = re.compile(r"^%YAML[:\s]\s*\d+\.\d+\s*$")


def load_yaml(root: Path, rel: str) -> dict | None:
    """The mapping in ``root/rel``, None when the file is absent, SessionError when it is bad.

    EuRoC's sensor.yaml files begin with ``%YAML:1.0`` (OpenCV's spelling), which
    PyYAML rejects; that directive line is blanked (line numbers stay right).
    """
    path = root / rel
    if not path.exists():
        return None
    if not path.is_file():
        raise SessionError(f"{rel}: is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SessionError(f"{rel}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = text.splitlines()
    for i, line in enumerate(lines[:3]):
        if _DIRECTIVE.match(line.strip()):
            lines[i] = ""
            # OpenCV writes '---' after the directive; harmless for PyYAML once the directive is gone.
    try:
        data = yaml.load("\n".join(lines), Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SessionError(f"{rel}{where}: invalid YAML ({problem})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SessionError(
            f"{rel}: expected a mapping of keys to values, got {type(data).__name__}"
        )
    return data


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def number(d: dict, key: str, rel: str, *, prefix: str = "", positive: bool = False, default=None):
    """A finite float at ``d[key]`` (None/default when absent)."""
    if key not in d or d[key] is None:
        return default
    v = d[key]
    if isinstance(v, str):  # YAML 1.1 reads '1e-3' (no dot) as a string
        try:
            v = float(v)
        except ValueError:
            pass
    what = "a positive number" if positive else "a number"
    if not _is_number(v) or not np.isfinite(v) or (positive and v <= 0):
        raise SessionError(f"{rel}: {prefix}{key}: expected {what}, got {d[key]!r}")
    return float(v)


def integer(d: dict, key: str, rel: str, *, prefix: str = "", default=None, minimum=None):
    if key not in d or d[key] is None:
        return default
    v = d[key]
    if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
        raise SessionError(f"{rel}: {prefix}{key}: expected an integer, got {v!r}")
    v = int(v)
    if minimum is not None and v < minimum:
        raise SessionError(f"{rel}: {prefix}{key}: expected an integer >= {minimum}, got {v}")
    return v


def string(d: dict, key: str, rel: str, *, prefix: str = "", default=None, choices=None):
    if key not in d or d[key] is None:
        return default
    v = d[key]
    if isinstance(v, dict | list | bool):
        raise SessionError(f"{rel}: {prefix}{key}: expected a string, got {v!r}")
    v = str(v)
    if choices is not None:
        lookup = {c.lower(): c for c in choices}
        if v.lower() not in lookup:
            raise SessionError(
                f"{rel}: {prefix}{key}: expected one of {', '.join(choices)}, got {v!r}"
            )
        v = lookup[v.lower()]
    return v


def mapping(d: dict, key: str, rel: str, *, prefix: str = "") -> dict | None:
    if key not in d or d[key] is None:
        return None
    v = d[key]
    if not isinstance(v, dict):
        raise SessionError(f"{rel}: {prefix}{key}: expected a mapping, got {v!r}")
    return v


def numbers(
    d: dict, key: str, rel: str, *, prefix: str = "", lengths=None, default=None
) -> np.ndarray | None:
    """A list of finite numbers at ``d[key]``; ``lengths`` the accepted list lengths."""
    if key not in d or d[key] is None:
        return default
    v = d[key]
    ok = isinstance(v, list) and all(_is_number(x) for x in v)
    if ok:
        arr = np.array(v, dtype=float)
        ok = bool(np.all(np.isfinite(arr))) and (lengths is None or len(v) in lengths)
    if not ok:
        n = " or ".join(str(n) for n in lengths) if lengths else "a list of"
        raise SessionError(f"{rel}: {prefix}{key}: expected a list of {n} numbers, got {v!r}")
    return arr


def matrix(d: dict, key: str, rel: str, *, prefix: str = "", shape=(4, 4), rigid: bool = True):
    """An ASL/Kalibr matrix ``{rows, cols, data}`` (or a nested list) at ``d[key]``; None if absent.

    With ``rigid`` the 4x4 must be a rigid transform: last row [0, 0, 0, 1] and an
    orthonormal rotation block with determinant +1 (to 1e-4).
    """
    if key not in d or d[key] is None:
        return None
    v = d[key]
    name = f"{prefix}{key}"
    expected = f"expected a {shape[0]}x{shape[1]} matrix {{rows: {shape[0]}, cols: {shape[1]}, data: [...]}}"
    try:
        if isinstance(v, dict):
            rows, cols, data = v.get("rows"), v.get("cols"), v.get("data")
            if (
                rows != shape[0]
                or cols != shape[1]
                or not isinstance(data, list)
                or len(data) != rows * cols
            ):
                raise ValueError
            if not all(_is_number(x) for x in data):
                raise ValueError
            A = np.array(data, dtype=float).reshape(shape)
        elif isinstance(v, list):
            if not all(isinstance(r, list) and all(_is_number(x) for x in r) for r in v):
                raise ValueError
            A = np.array(v, dtype=float)
            if A.shape != shape:
                raise ValueError
        else:
            raise ValueError
    except ValueError:
        raise SessionError(f"{rel}: {name}: {expected}, got {v!r}") from None
    if not np.all(np.isfinite(A)):
        raise SessionError(f"{rel}: {name}: expected finite numbers")
    if rigid and shape == (4, 4):
        R = A[:3, :3]
        if (
            not np.allclose(A[3], [0, 0, 0, 1], atol=1e-9)
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-4)
            or np.linalg.det(R) < 0
        ):
            raise SessionError(
                f"{rel}: {name}: expected a rigid transform (orthonormal rotation, last row 0 0 0 1)"
            )
    return A
