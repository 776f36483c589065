"""The ``comanip`` command line (console script and ``python -m comanip``).

Commands::

    comanip run SCENARIO_OR_FILE [--controller NAME] [--out DIR] [--set key=value ...]
    comanip list
    comanip validate FILE [--set key=value ...]
    comanip plot RESULT_DIR
    comanip compare SCENARIO [--controllers paper,zhu,fixed,oracle,pd] [--out DIR] [--set ...]

Global options (before or after the command): ``--debug`` shows tracebacks, ``--quiet`` hides the
progress bar and notes.

Exit codes: 0 success; 2 usage or configuration error (one line on stderr,
``comanip: error: <message>``); 3 a run failed -- diverged, singular or an event could not be
applied -- after its data were saved (the message says where); 130 / 143 interrupted by SIGINT
(Ctrl-C) / SIGTERM: the run stops at the next control step, the data recorded so far are saved,
the figures are skipped (``comanip plot DIR`` draws them later).
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn, TextIO

from comanip.errors import ComanipError, ConfigError
from comanip.results import (
    SimResult,
    format_event_table,
    format_metric_table,
    load_result,
    save_result,
)

__all__ = [
    "EXIT_CONFIG",
    "EXIT_DIVERGED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_TERMINATED",
    "main",
]

EXIT_OK = 0
EXIT_CONFIG = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143  # 128 + SIGTERM

DEFAULT_COMPARE = "paper,zhu,fixed,oracle,pd"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"comanip: error: {message} (see '{self.prog} --help')\n")


def _common() -> _Parser:
    # SUPPRESS: a value given before the command is not reset by the subcommand's default.
    p = _Parser(add_help=False)
    p.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks"
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        default=argparse.SUPPRESS,
        help="no progress bar or notes",
    )
    return p


_FORMATS: dict[str, Any] = {
    "default": "png,pdf",
    "metavar": "F,...",
    "help": "figure formats, comma-separated (default: png,pdf)",
}


def _formats(text: str) -> tuple[str, ...]:
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    allowed = ("png", "pdf", "svg")
    bad = [f for f in fmts if f not in allowed]
    if bad or not fmts:
        raise ConfigError(
            f"--formats: unknown format {bad[0] if bad else text!r} (allowed: png, pdf, svg)"
        )
    return fmts


def _parser() -> _Parser:
    common = _common()
    parser = _Parser(
        prog="comanip",
        description="Simulate N mobile manipulators carrying one object under adaptive VDC "
        "(Brahmi et al. 2013).",
        parents=[common],
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    sets = _Parser(add_help=False)
    sets.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value by its dotted key path, e.g. scenario.duration=2.0 "
        "(the value is read as TOML; repeatable)",
    )

    run = sub.add_parser(
        "run", parents=[common, sets], help="run a scenario and save its result and figures"
    )
    run.add_argument("scenario", metavar="SCENARIO_OR_FILE", help="built-in name or TOML file")
    run.add_argument("--controller", metavar="NAME", help="use this controller instead")
    run.add_argument(
        "--plant",
        choices=("pinocchio", "mujoco"),
        help="physics engine of the plant (default: the scenario's plant.engine, pinocchio)",
    )
    run.add_argument(
        "--out", metavar="DIR", help="output directory (default: results/<scenario name>)"
    )
    run.add_argument("--no-plots", action="store_true", help="do not write figures")
    run.add_argument("--formats", **_FORMATS)

    sub.add_parser("list", parents=[common], help="list built-in scenarios and controllers")

    val = sub.add_parser(
        "validate", parents=[common, sets], help="check a scenario file (and its start pose)"
    )
    val.add_argument("file", metavar="FILE", help="TOML file or built-in name")

    plot = sub.add_parser("plot", parents=[common], help="(re)draw the figures of a result")
    plot.add_argument("result", metavar="RESULT_DIR")
    plot.add_argument("--formats", **_FORMATS)

    cmp_ = sub.add_parser(
        "compare", parents=[common, sets], help="run several controllers on one scenario"
    )
    cmp_.add_argument("scenario", metavar="SCENARIO", help="built-in name or TOML file")
    cmp_.add_argument(
        "--controllers",
        default=DEFAULT_COMPARE,
        metavar="A,B,...",
        help=f"comma-separated controller names (default: {DEFAULT_COMPARE})",
    )
    cmp_.add_argument(
        "--out",
        metavar="DIR",
        help="save each controller's result in DIR/NAME/ and the overlay figure in DIR "
        "(default: only the figure, in results/<scenario name>/)",
    )
    cmp_.add_argument(
        "--plots", action="store_true", help="also write every controller's own figures"
    )
    cmp_.add_argument("--no-plots", action="store_true", help="no overlay figure")
    cmp_.add_argument("--formats", **_FORMATS)

    schema = sub.add_parser(
        "schema", parents=[common], help="print the JSON Schema of scenario files (for editors)"
    )
    schema.add_argument("--out", metavar="FILE", help="write it to FILE instead")
    return parser


class _Context:
    def __init__(self, args: argparse.Namespace, argv: Sequence[str], out: TextIO, err: TextIO):
        self.args = args
        self.argv = list(argv)
        self.out = out
        self.err = err
        self.quiet = bool(getattr(args, "quiet", False))
        self.debug = bool(getattr(args, "debug", False))

    def note(self, text: str) -> None:
        if not self.quiet:
            print(f"comanip: {text}", file=self.err)

    def progress(self) -> bool | None:
        return False if self.quiet else None


def _interrupt_signal(result: SimResult) -> int | None:
    """The signal number that interrupted the run, or None."""
    import signal

    outcome = result.meta.get("outcome") or {}
    if outcome.get("status") != "interrupted":
        return None
    name = outcome.get("signal") or "SIGINT"
    return int(getattr(signal, str(name), signal.SIGINT))


def _exit_code(result: SimResult) -> int:
    if result.success:
        return EXIT_OK
    signum = _interrupt_signal(result)
    if signum is not None:
        from comanip.interrupts import exit_code_of

        return exit_code_of(signum)
    return EXIT_DIVERGED


def _build(sc: Any, label: str) -> Any:
    """Build a scenario; its errors name the source like the loader's."""
    from comanip.scenario import build

    try:
        return build(sc)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from exc


def _run_one(ctx: _Context, sc: Any, label: str) -> SimResult:
    from comanip.interrupts import stop_on_signals
    from comanip.scenario.run import run_scenario
    from comanip.sim import StopRequest

    built = _build(sc, label)
    meta = {"command": ["comanip", *ctx.argv], "source": label}
    # Ctrl-C / SIGTERM stop the loop at a control step; the data recorded so far are kept.
    with stop_on_signals(StopRequest()) as stop:
        return run_scenario(
            built, stop=stop, progress=ctx.progress(), progress_file=ctx.err, meta=meta
        )


def _report_failure(ctx: _Context, result: SimResult, where: Path | None) -> None:
    saved = f"; data saved in {where}" if where is not None else ""
    kind = (result.meta.get("failure") or {}).get("kind", "failed")
    print(f"comanip: {kind}: {result.message}{saved}", file=ctx.err)


def _cmd_run(ctx: _Context) -> int:
    from comanip.scenario import load_scenario, with_controller

    a = ctx.args
    formats = _formats(a.formats)  # refused before the run, not after it
    sets = [*a.sets, f'plant.engine="{a.plant}"'] if a.plant else a.sets
    sc = load_scenario(a.scenario, sets)
    if a.controller:
        sc, dropped = with_controller(sc, a.controller)
        if dropped:
            ctx.note(
                f"controller {a.controller!r} does not take {', '.join(dropped)}; "
                "those scenario options are not used"
            )
    result = _run_one(ctx, sc, a.scenario)
    out = Path(a.out) if a.out else Path("results") / sc.scenario.name
    save_result(result, out)
    n_fig = 0
    interrupted = _interrupt_signal(result) is not None
    if interrupted:
        ctx.note(f"figures skipped; draw them with: comanip plot {out}")
    elif not a.no_plots:
        from comanip.plots import plot_result

        n_fig = len(plot_result(result, out, formats))
    metrics = result.metrics()
    print(format_metric_table([(sc.controller.name, metrics)]), file=ctx.out)
    events = format_event_table([(sc.controller.name, metrics)])
    if events:
        print(f"\nevents (position error |e_pos| before / after each):\n{events}", file=ctx.out)
    figs = f", {n_fig} figure files in {out / 'figures'}" if n_fig else ""
    print(
        f"wrote {out}: result.npz, meta.json, metrics.json, timeseries.csv{figs} "
        f"(simulated {result.t[-1] if result.n_samples else 0.0:.3f} s in "
        f"{result.wall_time_s:.2f} s wall)",
        file=ctx.out,
    )
    if not result.success:
        _report_failure(ctx, result, out)
    return _exit_code(result)


def _controller_doc(factory: Any) -> str:
    doc = getattr(factory, "__doc__", None) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def _cmd_list(ctx: _Context) -> int:
    from comanip import control
    from comanip.scenario import builtin_scenarios

    scen = builtin_scenarios()
    print("Scenarios:", file=ctx.out)
    w = max((len(n) for n in scen), default=0)
    for name, desc in scen.items():
        print(f"  {name.ljust(w)}  {desc}", file=ctx.out)
    print("Controllers:", file=ctx.out)
    descriptions = getattr(control, "CONTROLLER_DESCRIPTIONS", {})
    names = sorted(control.CONTROLLERS)
    w = max((len(n) for n in names), default=0)
    for name in names:
        desc = descriptions.get(name) or _controller_doc(control.CONTROLLERS[name])
        print(f"  {name.ljust(w)}  {desc}".rstrip(), file=ctx.out)
    return EXIT_OK


def _cmd_validate(ctx: _Context) -> int:
    from comanip.scenario import load_scenario

    a = ctx.args
    sc = load_scenario(a.file, a.sets)
    _build(sc, a.file)
    run = sc.scenario
    print(
        f"{a.file}: ok (scenario {run.name!r}: {len(sc.robots)} robots, controller "
        f"{sc.controller.name!r}, {run.duration:g} s in {run.n_steps} control steps of "
        f"{run.control_period:g} s, {run.substeps} plant step(s) each, {run.integrator})",
        file=ctx.out,
    )
    return EXIT_OK


def _cmd_plot(ctx: _Context) -> int:
    from comanip.plots import plot_result

    formats = _formats(ctx.args.formats)
    result = load_result(ctx.args.result)
    paths = plot_result(result, ctx.args.result, formats)
    print(f"wrote {len(paths)} figure files in {Path(ctx.args.result) / 'figures'}", file=ctx.out)
    return EXIT_OK


def _cmd_compare(ctx: _Context) -> int:
    from comanip.scenario import controller_names, load_scenario, with_controller

    a = ctx.args
    formats = _formats(a.formats)
    names = [n.strip() for n in a.controllers.split(",") if n.strip()]
    if not names:
        raise ConfigError("--controllers: expected a comma-separated list of controller names")
    known = controller_names()
    for n in names:
        if n not in known:
            raise ConfigError(
                f"--controllers: unknown controller {n!r} (allowed: {', '.join(known)})"
            )
    base = load_scenario(a.scenario, a.sets)
    out = Path(a.out) if a.out else None
    results: dict[str, SimResult] = {}
    rows: list[tuple[str, dict[str, Any]]] = []
    for n in names:
        sc, dropped = with_controller(base, n)
        if dropped:
            ctx.note(f"{n}: does not take {', '.join(dropped)}; those options are not used")
        result = _run_one(ctx, sc, a.scenario)
        results[n] = result
        rows.append((n, result.metrics()))
        if out is not None:
            save_result(result, out / n)
            if a.plots:
                from comanip.plots import plot_result

                plot_result(result, out / n, formats)
        if not result.success:
            _report_failure(ctx, result, out / n if out is not None else None)
        if _interrupt_signal(result) is not None:
            break
    print(format_metric_table(rows), file=ctx.out)
    events = format_event_table(rows)
    if events:
        print(f"\nevents (position error |e_pos| before / after each):\n{events}", file=ctx.out)
    fig_dir = out if out is not None else Path("results") / base.scenario.name
    if out is not None:
        fig_dir.mkdir(parents=True, exist_ok=True)
        (fig_dir / "compare.json").write_text(
            json.dumps({n: m for n, m in rows}, indent=2, default=str) + "\n", encoding="utf-8"
        )
    codes = [_exit_code(r) for r in results.values()]
    interrupted = [c for c in codes if c > 128]
    if not a.no_plots and not interrupted:
        from comanip.plots import plot_comparison

        paths = plot_comparison(results, fig_dir, formats)
        print(f"wrote {', '.join(str(p) for p in paths)}", file=ctx.out)
    if interrupted:
        return interrupted[0]
    return EXIT_DIVERGED if EXIT_DIVERGED in codes else EXIT_OK


def _cmd_schema(ctx: _Context) -> int:
    from comanip.scenario.model import scenario_json_schema

    text = json.dumps(scenario_json_schema(), indent=2, ensure_ascii=False) + "\n"
    if ctx.args.out is None:
        ctx.out.write(text)
        return EXIT_OK
    try:
        Path(ctx.args.out).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--out {ctx.args.out}: cannot write: {exc.strerror or exc}") from exc
    print(f"wrote {ctx.args.out}", file=ctx.out)
    return EXIT_OK


_COMMANDS = {
    "run": _cmd_run,
    "list": _cmd_list,
    "validate": _cmd_validate,
    "plot": _cmd_plot,
    "compare": _cmd_compare,
    "schema": _cmd_schema,
}


def main(
    argv: Sequence[str] | None = None, *, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """Run the command line; returns the exit code (see the module docstring)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    parser = _parser()
    try:
        old_out, old_err = sys.stdout, sys.stderr
        sys.stdout, sys.stderr = out, err  # argparse prints help and usage errors there
        try:
            args = parser.parse_args(args_list)
        finally:
            sys.stdout, sys.stderr = old_out, old_err
    except SystemExit as exc:  # --help (0) or a usage error (2)
        return int(exc.code) if isinstance(exc.code, int) else EXIT_CONFIG
    ctx = _Context(args, args_list, out, err)
    from comanip.interrupts import Interrupted, exit_code_of, raise_on_sigterm

    try:
        with raise_on_sigterm():
            return _COMMANDS[args.command](ctx)
    except ComanipError as exc:
        if ctx.debug:
            traceback.print_exc(file=err)
        print(f"comanip: error: {_one_line(str(exc))}", file=err)
        return EXIT_CONFIG
    except Interrupted as exc:
        print(f"comanip: interrupted by {exc}", file=err)
        return exit_code_of(exc.signum)
    except KeyboardInterrupt:
        print("comanip: interrupted by SIGINT", file=err)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if ctx.debug:
            raise
        print(
            f"comanip: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
            "(rerun with --debug for the traceback)",
            file=err,
        )
        return 1


def _one_line(text: str) -> str:
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
