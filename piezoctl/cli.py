"""Command line: parses, calls the library, prints. Heavy imports happen inside the commands.

Exit codes: 0 success; 1 the run completed but the design does not meet its spec; 2 usage or
input error. With ``--json`` stdout holds only the JSON document; tables, progress and logs go to
stderr.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import List, Optional

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robust structured control design for uncertain piezoelectric "
                       "microactuators: nu-gap, shaping filter, HKA-tuned PID, H-infinity "
                       "baseline, verification.")

_STATE = {"traceback": False}


@app.callback()
def _root(traceback: bool = typer.Option(False, "--traceback",
                                         help="Show the Python traceback of an input error.")):
    _STATE["traceback"] = traceback


def _stderr():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def guarded(fn):
    """Turn input errors into one message on stderr and exit code 2 (no traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from piezoctl.errors import InputError

        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            if _STATE["traceback"]:
                raise
            msg = str(exc)
            sys.stderr.write(f"piezoctl: error: {msg}\n")
            raise typer.Exit(2)

    return wrapper


def _emit_json(doc) -> None:
    from piezoctl.output import dumps

    sys.stdout.write(dumps(doc) + "\n")
    sys.stdout.flush()


def _table(title: str, rows: list[tuple[str, str]]):
    from rich.table import Table

    t = Table(title=title, show_header=False, title_justify="left")
    t.add_column(style="bold")
    t.add_column()
    for k, v in rows:
        t.add_row(k, v)
    _stderr().print(t)


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.10g}"
    return str(x)


JSON_OPT = typer.Option(False, "--json", help="Print only a JSON document on stdout.")


@app.command()
@guarded
def nugap(args: List[str] = typer.Argument(..., metavar="P1 P2 | SPEC",
                                           help="Two transfer-function expressions, or a spec "
                                                "file (worst case over its parameter box)."),
          json_out: bool = JSON_OPT,
          method: str = typer.Option("auto", help="auto | grid | ncf (pairs only)."),
          out: Optional[Path] = typer.Option(None, "--out", help="Artifact folder (spec mode)."),
          seed: Optional[int] = typer.Option(None, help="Override the spec's seed.")):
    """Vinnicombe nu-gap of two systems, or its worst case over a spec's parameter box."""
    from piezoctl.errors import InputError

    if len(args) == 1:
        if not Path(args[0]).is_file():
            raise InputError(f"nugap: expected two expressions (P1 P2) or one spec file; "
                             f"{args[0]!r} is not a file")
        from piezoctl import pipeline

        res = pipeline.run_stage("nugap", args[0], out=out, seed=seed, quiet=json_out)
        if json_out:
            _emit_json(res)
        return
    if len(args) != 2:
        raise InputError("nugap takes two expressions (P1 P2) or one spec file")
    from piezoctl.nugap import nugap as _nugap

    P1 = _parse_arg("P1", args[0])
    P2 = _parse_arg("P2", args[1])
    r = _nugap(P1, P2, method=method)
    doc = {"nugap": r.value, "winding_ok": r.winding_ok, "peak_frequency": r.peak_frequency,
           "chordal_sup": r.chordal_sup, "method": r.method, "winding": r.winding,
           "P1": args[0], "P2": args[1], "P1_normalized": str(P1), "P2_normalized": str(P2)}
    if json_out:
        _emit_json(doc)
    else:
        _table("nu-gap", [("P1", str(P1)), ("P2", str(P2)), ("nu-gap", _fmt(r.value)),
                          ("winding condition", "holds" if r.winding_ok else
                           "fails (nu-gap = 1)"),
                          ("peak frequency [rad/s]", _fmt(r.peak_frequency)),
                          ("method", r.method)])


def _parse_arg(name: str, text: str):
    from piezoctl.errors import ExpressionError, InputError
    from piezoctl.system import DelayTF

    try:
        return DelayTF.parse(text)
    except ExpressionError as exc:
        raise InputError(f"{name}: {exc}") from None


@app.command()
@guarded
def margin(G: str = typer.Argument(..., help="Plant expression."),
           K: str = typer.Argument(..., help="Controller expression."),
           json_out: bool = JSON_OPT,
           weight: Optional[str] = typer.Option(None, "--weight", "-W",
                                                help="Also report ||W S||_inf for this W.")):
    """Generalized stability margin b(G, K) with exact closed-loop stability (delay exact)."""
    from piezoctl.margins import stability_margin, weighted_sensitivity_norm

    Gs, Ks = _parse_arg("G", G), _parse_arg("K", K)
    r = stability_margin(Gs, Ks)
    doc = r.to_dict()
    doc.update({"G": str(Gs), "K": str(Ks)})
    if weight is not None:
        Ws = _parse_arg("W", weight)
        n = weighted_sensitivity_norm(Gs, Ks, Ws)
        doc["ws_norm"] = n.value
        doc["ws_peak_frequency"] = n.frequency
    if json_out:
        _emit_json(doc)
    else:
        rows = [("G", str(Gs)), ("K", str(Ks)),
                ("closed loop", "stable" if r.stable else
                 f"UNSTABLE ({r.stability.n_rhp} RHP poles)"),
                ("b(G,K)", _fmt(r.b)), ("at [rad/s]", _fmt(r.frequency)),
                ("stability test", r.stability.method)]
        if weight is not None:
            rows.append(("||W S||_inf", _fmt(doc["ws_norm"])))
        _table("stability margin", rows)


def main():  # console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
