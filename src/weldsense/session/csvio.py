"""Strict, fast reading of the session's CSV files.

The fast path hands the file to pandas' C parser (a one-hour 1 kHz IMU file in about
two seconds) and checks the result with numpy.  Only when something is wrong does a
plain line-by-line scan run, to name the first bad line exactly:
``mav0/imu0/data.csv line 51: expected 7 numbers, got 'not'``.

Rules: an optional header line (starting with ``#``, or any first line whose first
field is not a number); comma separated, spaces after commas allowed; blank lines
ignored; column 0 an integer timestamp in ns, strictly increasing.  The one tolerance:
a *last* line that has no line end (the writer was killed mid-line) and does not parse
is dropped with a logged warning.  Every other defect raises :class:`SessionError`.
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import SessionError

log = logging.getLogger(__name__)

NAN_STRINGS = ["nan", "NaN", "NAN", "-nan", "-NaN"]


@dataclass
class Table:
    t_ns: np.ndarray  # (N,) int64
    values: np.ndarray  # (N, K-1) float64, or object strings when text
    first_data_line: int  # 1-based line number of the first data row
    dropped_last_line: bool = False
    path: Path | None = None

    def line(self, row: int) -> int:
        """1-based line number of data row ``row`` (blank lines counted; for error messages)."""
        if self.path is None:
            return self.first_data_line + row
        seen = -1
        with open(self.path, "rb") as f:
            for lineno, raw in enumerate(f, start=1):
                if lineno < self.first_data_line or not raw.strip():
                    continue
                seen += 1
                if seen == row:
                    return lineno
        return self.first_data_line + row


def _stamp(field: str) -> int | None:
    """An integer timestamp; integral float spellings ('1.099e9') are accepted as pandas does."""
    try:
        return int(field)
    except ValueError:
        pass
    try:
        x = float(field)
    except ValueError:
        return None
    return int(x) if np.isfinite(x) and x.is_integer() else None


def _is_float(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _split(line: str) -> list[str]:
    return [f.strip() for f in line.split(",")]


class _Spec:
    def __init__(self, rel, n_cols, text, allow_nan, what):
        self.rel, self.n_cols, self.text, self.allow_nan = rel, n_cols, text, allow_nan
        self.what = what or (
            f"{n_cols} numbers" if not text else f"{n_cols} values (timestamp, name)"
        )

    def check_fields(self, fields: list[str]) -> str | None:
        """None if the row is well formed, else the complaint (without the line prefix)."""
        if len(fields) != self.n_cols:
            bad = next((f for f in fields if not _is_float(f)), None)
            if bad is not None and not self.text:
                return f"expected {self.what}, got {bad!r}"
            return f"expected {self.what}, got {len(fields)} values"
        if _stamp(fields[0]) is None:
            if _is_float(fields[0]):
                return f"expected an integer timestamp in ns, got {fields[0]!r}"
            return f"expected {self.what}, got {fields[0]!r}"
        if self.text:
            return None if fields[1] else "expected a file name or frame index, got an empty field"
        for f in fields[1:]:
            if not _is_float(f):
                return f"expected {self.what}, got {f!r}"
            x = float(f)
            if np.isinf(x) or (np.isnan(x) and not self.allow_nan):
                allowed = "numbers or nan" if self.allow_nan else "finite numbers"
                return f"expected {allowed}, got {f!r}"
        return None


def read_table(
    root: Path,
    rel: str,
    n_cols: int,
    *,
    text: bool = False,
    allow_nan: bool = False,
    what: str | None = None,
    allow_empty: bool = False,
) -> Table:
    """Read ``root/rel``: column 0 int64 ns stamps, then ``n_cols - 1`` floats (or one text field).

    ``allow_empty``: a header without rows is a valid, empty table (cam0: no frames arrived).
    """
    spec = _Spec(rel, n_cols, text, allow_nan, what)
    path = root / rel
    if not path.is_file():
        raise SessionError(f"{rel}: missing (expected a CSV file of {spec.what} per line)")
    size = path.stat().st_size
    if size == 0:
        raise SessionError(f"{rel}: empty file (expected a header line and rows of {spec.what})")

    with open(path, "rb") as f:
        first = f.readline()
        f.seek(max(0, size - 65536))
        tail = f.read()
    first_s = first.decode("utf-8", errors="replace").strip()
    header = first_s.startswith("#") or (bool(first_s) and not _is_float(_split(first_s)[0]))
    if header:
        n_header = len(_split(first_s))
        if n_header != n_cols:
            raise SessionError(
                f"{rel} line 1: header has {n_header} columns, expected {n_cols} ({spec.what})"
            )
    skip = 1 if header else 0

    # The one tolerance: an incomplete last line (no line end) that does not parse.
    end = size
    dropped = False
    if not tail.endswith(b"\n"):
        last_nl = tail.rfind(b"\n")
        last = tail[last_nl + 1 :].decode("utf-8", errors="replace")
        if last_nl >= 0 or size > len(tail):  # there is a line before it (header or data)
            if last.strip() and spec.check_fields(_split(last)) is not None:
                end = size - len(tail[last_nl + 1 :])
                dropped = True
                log.warning(
                    "%s: dropped an incomplete last line %r (writer interrupted?)", rel, last[:80]
                )

    source: Path | io.BytesIO = path
    if dropped:
        with open(path, "rb") as f:
            source = io.BytesIO(f.read(end))

    dtype = (
        {0: np.int64, 1: str}
        if text
        else {0: np.int64, **{i: np.float64 for i in range(1, n_cols)}}
    )
    try:
        df = pd.read_csv(
            source,
            header=None,
            names=list(range(n_cols)),
            skiprows=skip,
            dtype=dtype,
            skipinitialspace=True,
            keep_default_na=False,
            na_values=[] if text else NAN_STRINGS,
            engine="c",
            index_col=False,
        )
        problem = None
    except (ValueError, pd.errors.ParserError, OverflowError) as exc:
        df, problem = (
            None,
            str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__,
        )

    if df is not None:
        t = df[0].to_numpy(dtype=np.int64)
        vals = df.iloc[:, 1:].to_numpy(dtype=object if text else np.float64)
        if len(t) == 0:
            if allow_empty and header:
                return Table(
                    t_ns=t, values=vals[:, 0] if text else vals, first_data_line=2, path=path
                )
            raise SessionError(
                f"{rel}: no data rows (expected rows of {spec.what} after the header)"
            )
        ok = bool(np.all(np.diff(t) > 0))
        if ok and not text:
            ok = (
                bool(np.all(np.isfinite(vals)))
                if not allow_nan
                else not bool(np.any(np.isinf(vals)))
            )
        if ok and text:
            ok = all(isinstance(v, str) and v.strip() for v in vals[:, 0])
        if ok:
            if text:
                vals = np.array([v.strip() for v in vals[:, 0]], dtype=object)
            return Table(
                t_ns=t, values=vals, first_data_line=skip + 1, dropped_last_line=dropped, path=path
            )

    _scan_for_error(path, spec, skip, end)
    # pandas refused something the line scan accepts (rare spellings such as '1_0').
    raise SessionError(
        f"{rel}: could not be read as rows of {spec.what} ({problem or 'unknown problem'})"
    )


def _scan_for_error(path: Path, spec: _Spec, skip: int, end: int) -> None:
    """Raise a SessionError naming the first bad line, if there is one."""
    prev_t = None
    prev_line = None
    with open(path, "rb") as f:
        data = f.read(end)
    n_rows = 0
    for lineno, raw in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        if lineno <= skip or not raw.strip():
            continue
        fields = _split(raw)
        problem = spec.check_fields(fields)
        if problem is not None:
            raise SessionError(f"{spec.rel} line {lineno}: {problem}")
        t = _stamp(fields[0])
        if not -(2**63) <= t < 2**63:
            raise SessionError(f"{spec.rel} line {lineno}: timestamp {t} does not fit in int64 ns")
        if prev_t is not None and t <= prev_t:
            kind = "duplicate" if t == prev_t else "earlier"
            raise SessionError(
                f"{spec.rel} line {lineno}: {kind} timestamp {t} (line {prev_line} has {prev_t}); "
                "expected strictly increasing timestamps"
            )
        prev_t, prev_line = t, lineno
        n_rows += 1
    if n_rows == 0:
        raise SessionError(
            f"{spec.rel}: no data rows (expected rows of {spec.what} after the header)"
        )
