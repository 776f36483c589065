"""The ``comanip`` command line (console script and ``python -m comanip``).

Commands::

    comanip run SCENARIO_OR_FILE [--controller NAME] [--out DIR] [--set key=value ...]
                [--formats png,pdf] [--jobs N] [--no-plots]
    comanip list
    comanip validate FILE [--set key=value ...]
    comanip plot RESULT_DIR [--formats png,pdf] [--jobs N]
    comanip compare SCENARIO [--controllers paper,zhu,fixed,oracle,pd] [--out DIR] [--set ...]
    comanip sweep STUDY_OR_FILE [--out DIR] [--workers N | --scheduler ADDRESS] [--limit N]
                  [--jobs N] [--no-plots]
    comanip warmup [--jobs N]      compile the numba kernels once (the install step runs it)

Global options (before or after the command): ``--debug`` shows tracebacks, ``--quiet`` hides the
progress bar and notes.

Exit codes: 0 success; 1 internal error (a bug: rerun with ``--debug``); 2 usage, configuration
or input error, including an unusable output directory (checked before the run, nothing is
simulated) and a damaged result folder given to ``plot`` (one line on stderr,
``comanip: error: <message>``); 3 a run failed -- diverged, singular or an event could not be
applied -- after its data were saved (the message says where); 4 the run was done but could not
be saved where asked (disk full, quota, ...): its data were saved in a fallback folder named in the
message (or, if even that failed, nowhere), or its figures could not be written; 130 / 143
interrupted by SIGINT (Ctrl-C) / SIGTERM: a run stops at the next control step, the data
recorded so far are saved, the figures are skipped (``comanip plot DIR`` draws them later); also
for a signal during start-up.

The output directory of ``run`` (``--out``, default ``results/<scenario name>`` with the name made
a safe folder name) is replaced as a whole by a new run; an existing directory that holds
anything but a comanip result is refused.

Figures are PNG unless ``--formats`` asks for more (``png,pdf``; ``svg``), drawn by ``--jobs``
processes (default one per core) forked once the run is in memory, while ``run`` writes the
data files; ``sweep`` draws its figures the same way (PNG) once the study's table is written.

Only the standard library is imported at start-up; ``--help``, ``list`` and ``validate`` never
load Pinocchio or matplotlib (except ``validate`` of a scenario with a URDF robot, whose file is
read by Pinocchio's parser); ``run --no-plots`` and ``replay`` never load matplotlib.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from comanip.errors import ComanipError, ConfigError

if TYPE_CHECKING:
    from comanip.results import SimResult

__all__ = [
    "EXIT_CONFIG",
    "EXIT_DIVERGED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_SAVE_FALLBACK",
    "EXIT_TERMINATED",
    "main",
]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_CONFIG = 2
EXIT_DIVERGED = 3
EXIT_SAVE_FALLBACK = 4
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
    "default": "png",
    "metavar": "F,...",
    "help": "figure formats, comma-separated, of png, pdf, svg (default: png)",
}
_JOBS: dict[str, Any] = {
    "type": int,
    "default": None,
    "metavar": "N",
    "help": "processes drawing the figures (default: one per core, at most one per figure)",
}


def _jobs(value: int | None) -> int:
    """The number of figure-drawing processes: ``--jobs`` or one per core."""
    if value is None:
        return max(1, os.cpu_count() or 1)
    if value < 1:
        raise ConfigError(f"--jobs: expected an integer >= 1, got {value}")
    return value


def _formats(text: str) -> tuple[str, ...]:
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    allowed = ("png", "pdf", "svg")
    bad = [f for f in fmts if f not in allowed]
    if bad or not fmts:
        raise ConfigError(
            f"--formats: unknown format {bad[0] if bad else text!r} (allowed: png, pdf, svg)"
        )
    return fmts


def _count(text: str) -> int:
    """A count argument: an integer >= 0."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return n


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
        "--backend",
        dest="plant",
        choices=("compiled", "pinocchio", "mujoco"),
        help="physics engine (backend) of the plant, sets plant.engine (default: the "
        "scenario's, compiled by default)",
    )
    run.add_argument(
        "--out", metavar="DIR", help="output directory (default: results/<scenario name>)"
    )
    run.add_argument("--no-plots", action="store_true", help="do not write figures")
    run.add_argument("--formats", **_FORMATS)
    run.add_argument("--jobs", **_JOBS)

    sub.add_parser(
        "list", parents=[common], help="list built-in scenarios, studies and controllers"
    )

    val = sub.add_parser(
        "validate", parents=[common, sets], help="check a scenario file (and its start pose)"
    )
    val.add_argument("file", metavar="FILE", help="TOML file or built-in name")

    plot = sub.add_parser("plot", parents=[common], help="(re)draw the figures of a result")
    plot.add_argument("result", metavar="RESULT_DIR")
    plot.add_argument("--formats", **_FORMATS)
    plot.add_argument("--jobs", **_JOBS)

    cmp_ = sub.add_parser(
        "compare", parents=[common, sets], help="run several controllers on one scenario"
    )
    cmp_.add_argument("scenario", metavar="SCENARIO", help="built-in name or TOML file")
    cmp_.add_argument(
        "--backend",
        dest="plant",
        choices=("compiled", "pinocchio", "mujoco"),
        help="physics engine (backend) of the plant, sets plant.engine (default: the "
        "scenario's, compiled by default)",
    )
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
    cmp_.add_argument("--jobs", **_JOBS)

    swp = sub.add_parser(
        "sweep",
        parents=[common, sets],
        help="run a study: many runs over grid and random axes, on Dask (docs/robustness.md)",
    )
    swp.add_argument("study", metavar="STUDY_OR_FILE", help="built-in study name or TOML file")
    swp.add_argument(
        "--out", metavar="DIR", help="output directory (default: results/<study name>)"
    )
    swp.add_argument(
        "--workers",
        type=_count,
        metavar="N",
        help="worker processes of a local Dask cluster (default: one per core; 0: run serially "
        "in this process, without Dask)",
    )
    swp.add_argument(
        "--scheduler", metavar="ADDRESS", help="use the existing Dask scheduler at ADDRESS"
    )
    swp.add_argument(
        "--limit",
        type=_count,
        metavar="N",
        help="run only N runs, a seeded subset of the study (a larger N runs a superset)",
    )
    swp.add_argument("--no-plots", action="store_true", help="do not write figures")
    swp.add_argument("--jobs", **_JOBS)

    schema = sub.add_parser(
        "schema", parents=[common], help="print the JSON Schema of scenario files (for editors)"
    )
    schema.add_argument("--out", metavar="FILE", help="write it to FILE instead")

    rep = sub.add_parser(
        "replay", parents=[common], help="write replay.html: the run animated in 3-D in a browser"
    )
    rep.add_argument("result", metavar="RESULT_DIR")
    rep.add_argument("--out", metavar="FILE", help="output file (default: RESULT_DIR/replay.html)")
    rep.add_argument(
        "--fps", type=float, default=50.0, help="frames per simulated second (default: 50)"
    )

    warm = sub.add_parser(
        "warmup",
        parents=[common],
        help="compile the numba kernels into their on-disk cache (once, after installation)",
    )
    warm.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="processes compiling kernel groups at once (default: one per core)",
    )

    anim = sub.add_parser(
        "animate", parents=[common], help="render the run to a video (MP4 or GIF) with matplotlib"
    )
    anim.add_argument("result", metavar="RESULT_DIR")
    anim.add_argument(
        "--format", dest="video_format", default="mp4", metavar="mp4|gif", help="default: mp4"
    )
    anim.add_argument(
        "--fps", type=float, default=25.0, help="frames per second of simulated time (default: 25)"
    )
    anim.add_argument(
        "--out", metavar="FILE", help="output file (default: RESULT_DIR/animation.FORMAT)"
    )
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


def _build(sc: Any, label: str, plant: bool = False) -> Any:
    """Build a scenario (with its plant for a run); its errors name the source like the
    loader's."""
    from comanip.scenario import build

    try:
        built = build(sc)
        if plant:
            _ = built.initial_state  # builds the plant: its errors are configuration errors
        return built
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from exc


def _simulate(ctx: _Context, built: Any, label: str) -> SimResult:
    from comanip.interrupts import stop_on_signals
    from comanip.scenario.run import run_scenario
    from comanip.sim import StopRequest

    meta = {"command": ["comanip", *ctx.argv], "source": label}
    # Ctrl-C / SIGTERM stop the loop at a control step; the data recorded so far are kept.
    with stop_on_signals(StopRequest()) as stop:
        return run_scenario(
            built, stop=stop, progress=ctx.progress(), progress_file=ctx.err, meta=meta
        )


def _default_out(name: str) -> Path:
    """``results/<name>`` with the scenario name made one safe folder name."""
    from comanip.results import safe_folder_name

    return Path("results") / safe_folder_name(name, "scenario")


def _fallback_dirs(name: str) -> list[Path]:
    """Where a run that cannot be saved where asked is kept: a new folder in the system's
    temporary directory, else in the current directory."""
    import tempfile
    import time

    from comanip.results import safe_folder_name

    stamp = time.strftime("%Y%m%d-%H%M%S")
    leaf = f"comanip-{safe_folder_name(name, 'result')[:60]}-{stamp}"
    return [Path(tempfile.gettempdir()) / leaf, Path.cwd() / leaf]


def _save(ctx: _Context, result: SimResult, out: Path) -> tuple[Path | None, int]:
    """Save ``result`` in ``out``; if that fails, in a fallback folder (said on stderr).

    Returns the folder it is in (None if nowhere) and EXIT_OK or EXIT_SAVE_FALLBACK.
    """
    from comanip.results import save_result

    try:
        return save_result(result, out), EXIT_OK
    except OSError as exc:
        reason = f"{exc.strerror or type(exc).__name__}" + (
            f" ({exc.filename})" if exc.filename else ""
        )
    for place in _fallback_dirs(result.name):
        try:
            save_result(result, place)
        except OSError:
            continue
        print(
            f"comanip: error: could not save the result in {out}: {reason}; the run is kept in "
            f"{place}",
            file=ctx.err,
        )
        return place, EXIT_SAVE_FALLBACK
    print(
        f"comanip: error: could not save the result in {out}: {reason}; no fallback folder "
        "could be written either: the run is lost",
        file=ctx.err,
    )
    return None, EXIT_SAVE_FALLBACK


def _report_failure(ctx: _Context, result: SimResult, where: Path | None) -> None:
    saved = f"; data saved in {where}" if where is not None else ""
    kind = (result.meta.get("failure") or {}).get("kind", "failed")
    print(f"comanip: {kind}: {result.message}{saved}", file=ctx.err)


def _cmd_run(ctx: _Context) -> int:
    from comanip.results import check_output_dir
    from comanip.scenario import load_scenario, with_controller

    a = ctx.args
    formats = _formats(a.formats)  # refused before the run, not after it
    jobs = _jobs(a.jobs)
    sets = [*a.sets, f'plant.engine="{a.plant}"'] if a.plant else a.sets
    sc = load_scenario(a.scenario, sets)
    if a.controller:
        sc, dropped = with_controller(sc, a.controller)
        if dropped:
            ctx.note(
                f"controller {a.controller!r} does not take {', '.join(dropped)}; "
                "those scenario options are not used"
            )
    out = Path(a.out) if a.out else _default_out(sc.scenario.name)
    check_output_dir(out, "--out" if a.out else "output directory")  # before the run
    built = _build(sc, a.scenario, plant=True)
    result = _simulate(ctx, built, a.scenario)
    interrupted = _interrupt_signal(result) is not None
    drawing = None
    if not interrupted and not a.no_plots:
        from comanip.plots import start_figures

        # The figures are drawn (in forked workers) while the data files are written.
        drawing = start_figures(result, formats, jobs=jobs)
    try:
        saved, save_code = _save(ctx, result, out)
    except BaseException:
        if drawing is not None:
            drawing.cancel()
        raise
    n_fig = 0
    if interrupted and saved is not None:
        ctx.note(f"figures skipped; draw them with: comanip plot {saved}")
    elif drawing is not None and saved is None:
        drawing.cancel()
    elif drawing is not None and saved is not None:
        try:
            n_fig = len(drawing.write(saved))
        except OSError as exc:
            print(
                f"comanip: error: could not write the figures in {saved / 'figures'}: "
                f"{exc.strerror or exc}; draw them later with 'comanip plot {saved}'",
                file=ctx.err,
            )
            save_code = EXIT_SAVE_FALLBACK
    from comanip.results import format_event_table, format_metric_table

    metrics = result.metrics()
    print(format_metric_table([(sc.controller.name, metrics)]), file=ctx.out)
    events = format_event_table([(sc.controller.name, metrics)])
    if events:
        print(f"\nevents (position error |e_pos| before / after each):\n{events}", file=ctx.out)
    if saved is not None:
        figs = f", {n_fig} figure files in {saved / 'figures'}" if n_fig else ""
        print(
            f"wrote {saved}: result.npz, meta.json, metrics.json, timeseries.csv{figs} "
            f"(simulated {result.t[-1] if result.n_samples else 0.0:.3f} s in "
            f"{result.wall_time_s:.2f} s wall)",
            file=ctx.out,
        )
    if not result.success:
        _report_failure(ctx, result, saved)
    return save_code if save_code != EXIT_OK else _exit_code(result)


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
    from comanip.study.expand import builtin_studies

    studies = builtin_studies()
    print("Studies:", file=ctx.out)
    w = max((len(n) for n in studies), default=0)
    for name, desc in studies.items():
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
    _build(sc, a.file)  # robots, start pose, estimates and controller; not the plant
    run = sc.scenario
    print(
        f"{a.file}: ok (scenario {run.name!r}: {len(sc.robots)} robots, controller "
        f"{sc.controller.name!r}, {run.duration:g} s in {run.n_steps} control steps of "
        f"{run.control_period:g} s, {run.substeps} plant step(s) each, {run.integrator})",
        file=ctx.out,
    )
    return EXIT_OK


def _cmd_plot(ctx: _Context) -> int:
    from comanip.results import load_result

    formats = _formats(ctx.args.formats)
    jobs = _jobs(ctx.args.jobs)
    result = load_result(ctx.args.result)
    from comanip.plots import plot_result

    try:
        paths = plot_result(result, ctx.args.result, formats, jobs=jobs)
    except OSError as exc:
        raise ConfigError(
            f"{Path(ctx.args.result) / 'figures'}: cannot write the figures: {exc.strerror or exc}"
        ) from exc
    print(f"wrote {len(paths)} figure files in {Path(ctx.args.result) / 'figures'}", file=ctx.out)
    return EXIT_OK


def _cmd_compare(ctx: _Context) -> int:
    from comanip.results import check_output_dir, format_event_table, format_metric_table
    from comanip.scenario import controller_names, load_scenario, with_controller

    a = ctx.args
    formats = _formats(a.formats)
    jobs = _jobs(a.jobs)
    names = [n.strip() for n in a.controllers.split(",") if n.strip()]
    if not names:
        raise ConfigError("--controllers: expected a comma-separated list of controller names")
    known = controller_names()
    for n in names:
        if n not in known:
            raise ConfigError(
                f"--controllers: unknown controller {n!r} (allowed: {', '.join(known)})"
            )
    sets = [*a.sets, f'plant.engine="{a.plant}"'] if a.plant else a.sets
    base = load_scenario(a.scenario, sets)
    out = Path(a.out) if a.out else None
    fig_dir = out if out is not None else _default_out(base.scenario.name)
    # Every output place is checked before the first run.
    if out is not None:
        for n in names:
            check_output_dir(out / n, "--out")
    if out is not None or not a.no_plots:
        check_output_dir(fig_dir, "--out" if out is not None else "output directory", False)
    builts = {}
    for n in names:
        sc, dropped = with_controller(base, n)
        if dropped:
            ctx.note(f"{n}: does not take {', '.join(dropped)}; those options are not used")
        builts[n] = _build(sc, a.scenario, plant=True)
    results: dict[str, SimResult] = {}
    rows: list[tuple[str, dict[str, Any]]] = []
    save_code = EXIT_OK
    for n in names:
        result = _simulate(ctx, builts[n], a.scenario)
        results[n] = result
        rows.append((n, result.metrics()))
        where: Path | None = None
        if out is not None:
            where, code = _save(ctx, result, out / n)
            save_code = max(save_code, code)
            if a.plots and where is not None:
                from comanip.plots import plot_result

                plot_result(result, where, formats, jobs=jobs)
        if not result.success:
            _report_failure(ctx, result, where)
        if _interrupt_signal(result) is not None:
            break
    print(format_metric_table(rows), file=ctx.out)
    events = format_event_table(rows)
    if events:
        print(f"\nevents (position error |e_pos| before / after each):\n{events}", file=ctx.out)
    codes = [_exit_code(r) for r in results.values()]
    interrupted = [c for c in codes if c > 128]
    try:
        if out is not None:
            import json

            fig_dir.mkdir(parents=True, exist_ok=True)
            (fig_dir / "compare.json").write_text(
                json.dumps({n: m for n, m in rows}, indent=2, default=str) + "\n", encoding="utf-8"
            )
        if not a.no_plots and not interrupted:
            from comanip.plots import plot_comparison

            paths = plot_comparison(results, fig_dir, formats)
            print(f"wrote {', '.join(str(p) for p in paths)}", file=ctx.out)
    except OSError as exc:
        print(
            f"comanip: error: could not write the comparison in {fig_dir}: {exc.strerror or exc}",
            file=ctx.err,
        )
        save_code = EXIT_SAVE_FALLBACK
    if interrupted:
        return interrupted[0]
    if save_code != EXIT_OK:
        return save_code
    return EXIT_DIVERGED if EXIT_DIVERGED in codes else EXIT_OK


def _cmd_sweep(ctx: _Context) -> int:
    import os

    from comanip.study import sweep

    a = ctx.args
    if a.scheduler is not None and a.workers is not None:
        raise ConfigError("--workers: not used with --scheduler (the cluster has its workers)")
    if a.limit == 0:
        raise ConfigError("--limit: expected an integer >= 1, got 0")
    workers = a.workers if a.workers is not None else (os.cpu_count() or 1)
    jobs = _jobs(a.jobs)
    report = sweep(
        a.study,
        overrides=a.sets,
        out=Path(a.out) if a.out else None,
        workers=workers,
        scheduler=a.scheduler,
        limit=a.limit,
        plots=not a.no_plots,
        progress=not ctx.quiet,
        progress_file=ctx.err,
        jobs=jobs,
    )
    st = report.stats
    rate = st.n_executed / st.wall_time_s if st.n_executed and st.wall_time_s > 0 else 0.0
    statuses = ", ".join(f"{n} {s}" for s, n in sorted(report.statuses.items()))
    print(
        f"{report.plan.label}: {st.n_runs} runs ({statuses}); {st.n_cached} from the cache, "
        f"{st.n_executed} run on {st.backend} in {st.wall_time_s:.1f} s ({rate:.2f} runs/s)",
        file=ctx.out,
    )
    figs = f", {len(report.figures)} figures in {report.out / 'figures'}" if report.figures else ""
    print(
        f"wrote {report.out}: runs.parquet, runs.csv, study.resolved.toml, cache/{figs}",
        file=ctx.out,
    )
    return EXIT_OK


def _cmd_schema(ctx: _Context) -> int:
    import json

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


def _cmd_replay(ctx: _Context) -> int:
    from comanip.replay import write_replay

    a = ctx.args
    path = write_replay(a.result, a.out, fps=a.fps)
    size_mb = path.stat().st_size / 1e6
    print(f"wrote {path} ({size_mb:.1f} MB; open it in a browser)", file=ctx.out)
    return EXIT_OK


def _cmd_warmup(ctx: _Context) -> int:
    from comanip.warmup import warm_up

    report = warm_up(jobs=_jobs(ctx.args.jobs))
    print(
        f"warm-up: {report.compiled} kernel signatures compiled, {report.loaded} loaded from "
        f"the cache ({report.n_kernels} kernels, {len(report.runs)} short runs) in "
        f"{report.wall_time_s:.1f} s",
        file=ctx.out,
    )
    for reason in report.skipped:
        ctx.note(f"warm-up run skipped: {reason}")
    return EXIT_OK


def _cmd_animate(ctx: _Context) -> int:
    from comanip.animate import write_animation

    a = ctx.args
    report = write_animation(
        a.result,
        str(a.video_format).lower(),
        fps=a.fps,
        out=a.out,
        progress=ctx.progress(),
        progress_file=ctx.err,
    )
    print(
        f"wrote {report.path} ({report.n_frames} frames at {report.fps:g} fps, "
        f"{report.size_px[0]}x{report.size_px[1]})",
        file=ctx.out,
    )
    return EXIT_OK


_COMMANDS = {
    "run": _cmd_run,
    "list": _cmd_list,
    "validate": _cmd_validate,
    "plot": _cmd_plot,
    "compare": _cmd_compare,
    "sweep": _cmd_sweep,
    "schema": _cmd_schema,
    "replay": _cmd_replay,
    "animate": _cmd_animate,
    "warmup": _cmd_warmup,
}


def main(
    argv: Sequence[str] | None = None, *, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """Run the command line; returns the exit code (see the module docstring).

    A Ctrl-C or SIGTERM at any moment inside it -- parsing the arguments, importing what a
    command needs, building, running -- ends with ``comanip: interrupted by SIGINT`` (SIGTERM)
    and exit 130 (143), never a traceback; during a run the data recorded so far are saved.
    """
    from comanip.interrupts import Interrupted, exit_code_of, raise_on_sigterm

    err = stderr if stderr is not None else sys.stderr
    signum = int(_SIGINT)
    try:
        with raise_on_sigterm():
            return _main(argv, stdout, err)
    except Interrupted as exc:
        signum = exc.signum
    except KeyboardInterrupt:
        pass
    with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C while printing
        print(f"comanip: interrupted by {_signal_name(signum)}", file=err)
    code = exit_code_of(signum)
    if argv is None and stdout is None and stderr is None:
        _exit_now(code)
    return code


def _exit_now(code: int) -> NoReturn:
    """End the command-line process with ``code`` at once (everything was saved and reported).

    A Ctrl-C that lands while a C extension runs Python code during its import (numba's, in
    the first second or two of a run) leaves CPython's "unhandled KeyboardInterrupt" flag set
    even though :func:`main` caught the interrupt; a normal exit then kills the process with
    SIGINT (status -2) instead of exiting 130. ``os._exit`` after flushing skips that."""
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    os._exit(code)


_SIGINT = 2  # signal.SIGINT on every platform Python supports (no import of signal needed)


def _signal_name(signum: int) -> str:
    import signal

    return signal.Signals(signum).name


def _main(argv: Sequence[str] | None, stdout: TextIO | None, err: TextIO) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    out = stdout if stdout is not None else sys.stdout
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
    try:
        return _COMMANDS[args.command](ctx)
    except ComanipError as exc:
        if ctx.debug:
            import traceback

            traceback.print_exc(file=err)
        print(f"comanip: error: {_one_line(str(exc))}", file=err)
        return EXIT_CONFIG
    except Exception as exc:
        if ctx.debug:
            raise
        print(
            f"comanip: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
            "(rerun with --debug for the traceback)",
            file=err,
        )
        return EXIT_INTERNAL


def _one_line(text: str) -> str:
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
