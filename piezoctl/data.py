"""Measurement files: CSV or TSV, with or without a header, time column or sample rate.

Every problem names the file and the line or column: a missing column, a non-numeric cell, a NaN,
a time axis that does not increase or is not uniform, too few samples, a constant input.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from piezoctl.errors import DataError, show

MIN_SAMPLES = 50
DATA_MAX_BYTES = 512 << 20  # read at most 512 MiB of text per measurement file


@dataclass(frozen=True)
class Experiment:
    """One measured record: input u and output y on a uniform time grid t (seconds)."""

    name: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    u_offset: float = 0.0
    y_offset: float = 0.0
    units: dict = field(default_factory=dict)
    source: str = ""

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def n(self) -> int:
        return len(self.t)


def _sniff_delimiter(text: str, path: str) -> str | None:
    sample = "\n".join(text.splitlines()[:20])
    if "\t" in sample:
        return "\t"
    for d in (",", ";"):
        if d in sample:
            return d
    return None  # whitespace


def _split(line: str, delim: str | None) -> list[str]:
    if delim is None:
        return line.split()
    return [c.strip() for c in next(csv.reader(io.StringIO(line), delimiter=delim))]


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _resolve(col, header: list[str] | None, ncols: int, path: str, role: str) -> int:
    if col is None:
        raise DataError(f"{path}: no {role} column given")
    if isinstance(col, str) and not col.lstrip("-").isdigit():
        if header is None:
            raise DataError(f"{path}: {role} column {col!r} given by name, but the file has no "
                            f"header (use a 0-based index)")
        if col not in header:
            raise DataError(f"{path}: no column named {col!r} for the {role} (columns: "
                            f"{', '.join(header)})")
        return header.index(col)
    idx = int(col)
    if not 0 <= idx < ncols:
        raise DataError(f"{path}: {role} column index {idx} is out of range (the file has "
                        f"{ncols} columns, 0-based)")
    return idx


def load_experiment(path: str | Path, *, time_col=None, input_col=0, output_col=1,
                    header: bool | None = None, sample_rate: float | None = None,
                    delimiter: str | None = None, u_offset="first", y_offset="first",
                    units: dict | None = None, name: str | None = None,
                    t_start: float | None = None, t_stop: float | None = None) -> Experiment:
    """Read one experiment.

    Parameters
    ----------
    time_col, input_col, output_col : int or str
        0-based index or header name; ``time_col=None`` needs ``sample_rate`` (Hz).
    header : bool or None
        None detects a header (first line not numeric).
    delimiter : str or None
        None detects tab, comma or semicolon, else whitespace.
    u_offset, y_offset : "first", "mean", "none", "mean:N" or a number
        Operating-point offset removed from u and y: the first sample (a record that starts at
        rest), the mean of the whole record (a periodic record), nothing, the mean of the first N
        samples, or a given value.
    """
    from piezoctl.files import read_text_file

    p = Path(path)
    src = str(path)
    if delimiter not in (None, "auto", "\\t", "tab") and (not isinstance(delimiter, str)
                                                         or len(delimiter) != 1):
        raise DataError(f"{src}: the delimiter must be one character (or tab), got "
                        f"{delimiter!r}")
    if sample_rate is not None and not (isinstance(sample_rate, (int, float))
                                        and np.isfinite(sample_rate) and sample_rate > 0):
        raise DataError(f"{src}: the sample rate must be a finite number > 0 Hz, got "
                        f"{show(sample_rate)}")
    text = read_text_file(p, "measurement file", error=DataError, max_bytes=DATA_MAX_BYTES)
    delim = delimiter if delimiter not in (None, "auto") else _sniff_delimiter(text, src)
    if delim in ("\\t", "tab"):
        delim = "\t"
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DataError(f"{src}: no data")
    first = _split(lines[0][1], delim)
    has_header = (not all(_is_number(c) for c in first)) if header is None else header
    names = first if has_header else None
    body = lines[1:] if has_header else lines
    ncols = len(first)
    cols = {}
    roles = [("input", input_col), ("output", output_col)]
    if time_col is not None:
        roles.insert(0, ("time", time_col))
    elif sample_rate is None:
        raise DataError(f"{src}: give a time column or a sample rate")
    for role, c in roles:
        cols[role] = _resolve(c, names, ncols, src, role)
    data = {role: np.empty(len(body)) for role in cols}
    for k, (lineno, ln) in enumerate(body):
        cells = _split(ln, delim)
        for role, j in cols.items():
            if j >= len(cells):
                raise DataError(f"{src}:{lineno}: missing column {j} ({role}); the line has "
                                f"{len(cells)} columns")
            try:
                v = float(cells[j])
            except ValueError:
                raise DataError(f"{src}:{lineno}: column {j} ({role}): {cells[j]!r} is not a "
                                f"number") from None
            if not np.isfinite(v):
                raise DataError(f"{src}:{lineno}: column {j} ({role}): {cells[j]!r} is not a "
                                f"finite number")
            data[role][k] = v
    n = len(body)
    if time_col is None:
        if not sample_rate > 0:
            raise DataError(f"{src}: the sample rate must be > 0 Hz, got {sample_rate}")
        t = np.arange(n) / float(sample_rate)
    else:
        t = data["time"]
        d = np.diff(t)
        bad = np.flatnonzero(d <= 0)
        if bad.size:
            lineno = body[bad[0] + 1][0]
            raise DataError(f"{src}:{lineno}: time does not increase ({show(t[bad[0] + 1])} "
                            f"after {show(t[bad[0]])})")
        if n > 2 and np.max(np.abs(d - d.mean())) > 1e-3 * d.mean():
            i = int(np.argmax(np.abs(d - d.mean())))
            raise DataError(f"{src}:{body[i + 1][0]}: time step {d[i]:.6g} s differs from the "
                            f"mean step {d.mean():.6g} s: piezoctl needs uniform sampling")
    u, y = data["input"], data["output"]
    if t_start is not None or t_stop is not None:
        sel = (t >= (t_start if t_start is not None else -np.inf)) & (
            t <= (t_stop if t_stop is not None else np.inf))
        t, u, y = t[sel], u[sel], y[sel]
        n = len(t)
    if n < MIN_SAMPLES:
        raise DataError(f"{src}: only {n} samples; at least {MIN_SAMPLES} are needed")
    if np.ptp(u) == 0:
        raise DataError(f"{src}: the input (column {cols['input']}) is constant: it excites "
                        f"nothing")
    if np.ptp(y) == 0:
        raise DataError(f"{src}: the output (column {cols['output']}) is constant: there is no "
                        f"response to fit")
    uo = _offset(u, u_offset, src, "u_offset")
    yo = _offset(y, y_offset, src, "y_offset")
    t = t - t[0]
    return Experiment(name or p.stem, t, u - uo, y - yo, uo, yo, dict(units or {}), src)


def _offset(x: np.ndarray, how, src: str, key: str) -> float:
    if isinstance(how, (int, float)) and not isinstance(how, bool):
        return float(how)
    if how in (None, "none"):
        return 0.0
    if how == "first":
        return float(x[0])
    if how == "mean":
        return float(np.mean(x))
    if isinstance(how, str) and how.startswith("mean:"):
        try:
            k = int(how.split(":", 1)[1])
        except ValueError:
            raise DataError(f"{src}: {key}: expected mean:N with an integer N") from None
        if not 1 <= k <= len(x):
            raise DataError(f"{src}: {key}: N must be between 1 and {len(x)}")
        return float(np.mean(x[:k]))
    raise DataError(f"{src}: {key}: expected first, mean, none, mean:N or a number, got "
                    f"{how!r}")
