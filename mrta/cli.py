"""`mrta`: the command line (README.md, Commands). Each subcommand is a thin shell.

Errors the user can fix (bad files, bad arguments) are reported in one line
on stderr with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mrta.errors import UserError
from mrta.flags import SEED


def _cmd_solve(args) -> int:
    from mrta.allocator.instance_json import InstanceError, solve_instance
    from mrta.config.files import read_json

    data = read_json(args.instance)
    try:
        out = solve_instance(data)
    except InstanceError as exc:
        raise UserError(f"{args.instance}: {exc}") from exc
    json.dump(out, sys.stdout, indent=None if args.compact else 2)
    sys.stdout.write("\n")
    return 0 if out["status"] == "optimal" else 1


MODES = ("robust", "baseline", "both")


def _live_view(args, scenario, mode: str):
    """Rerun's script flags on `mrta run`: stream the steps live (--rerun-connect/--rerun-url, --serve) and/or --save."""
    from mrta.run.args import rerun_url

    url = rerun_url(args)
    if not (url or args.serve or args.save):
        return None
    from mrta.run.live import LiveView
    from mrta.run.viz_sinks import start_web_viewer, viewer_reachable

    if url and not viewer_reachable(url):  # a gRPC sink to nobody would buffer, then block the run's end
        raise UserError(f"no Rerun viewer at {url}: start one (`rerun`), or run without --rerun-connect/--rerun-url")
    urls = [url] if url else []
    if args.serve:
        urls.append(start_web_viewer())
    save = None
    if args.save:
        save = Path(args.save)
        save = save.with_name(f"{save.stem}-{mode}{save.suffix}") if args.mode == "both" else save
    return LiveView(scenario, f"{scenario.name}-{mode}", urls, str(save) if save else None, block=True)


def _cmd_run(args) -> int:
    from mrta.config import load_scenario
    from mrta.run.embedded import run_embedded
    from mrta.run.outputs import output_dir, save, summary_table, write_run
    from mrta.run.persistence import persistence_line
    from mrta.run.plots import plot_comparison
    from mrta.run.progress import RunProgress
    from mrta.wire.process import log_level, setup_logging, stop_event

    setup_logging("run", log_level(args))
    scenario = load_scenario(args.scenario)
    if args.refit_delay is not None and args.refit_delay < 1:
        raise UserError(f"--refit-delay must be >= 1 step, got {args.refit_delay}")
    out = output_dir(Path(args.out or Path("out") / scenario.name))  # before the run: a bad --out loses nothing
    modes = ["robust", "baseline"] if args.mode == "both" else [args.mode]
    summaries: list[dict] = []
    runs, moved = {}, None
    stop = stop_event()  # Ctrl-C or SIGTERM: the steps done are written, not lost (a second one exits at once)
    for mode in modes:
        if summaries and stop.is_set():
            break
        t0 = time.perf_counter()
        progress = RunProgress(f"{scenario.name} {mode}", scenario.steps, quiet=args.quiet)
        view = _live_view(args, scenario, mode)
        try:
            result = run_embedded(
                scenario,
                mode,
                args.seed,
                progress=progress,
                on_step=None
                if view is None
                else (lambda k, t, o, view=view: view.log(k, t, o.rows, o.decision.status, o.tasks)),
                online=args.online,
                refit_delay=args.refit_delay,
                stop=stop,
            )
        except ValueError as exc:  # e.g. a damaged model file named by the scenario
            raise UserError(str(exc)) from exc
        finally:
            progress.close()
            if view is not None:
                view.close(timeout=30.0)
        wall = time.perf_counter() - t0
        run_dir = out / mode if args.mode == "both" else out
        summary, written = save(write_run, result, run_dir, wall)
        summaries.append(summary)
        moved = moved or (written != run_dir and written)
        runs[mode] = result.trace.arrays()
    if stop.is_set():
        print(f"stopped at step {summaries[-1]['steps_done']} of {scenario.steps}: the outputs hold the steps done")
    elif args.mode == "both":
        plot_comparison(scenario, runs, out)
    print(f"{scenario.name}: {scenario.description}")
    print(summary_table(summaries))
    for summary in summaries:
        if "persistence" in summary:
            print(persistence_line(summary["mode"], summary["persistence"]))
    if moved:
        raise UserError(f"--out {out}: could not be written at the end of the run: the outputs are in {moved}/")
    print(f"outputs in {out}/")
    return 0


def _cmd_scenarios(args) -> int:
    from mrta.config import SCENARIO_DIR, ScenarioError, load_scenario, shipped_scenarios

    for name in shipped_scenarios():
        try:
            sc = load_scenario(name)
        except ScenarioError as exc:  # listed anyway: the listing is how one finds the broken file
            print(f"{name:<12} error: {exc}")
            continue
        print(f"{name:<12} {len(sc.robots)} robots, {len(sc.tasks)} tasks, {sc.duration:g} s: {sc.description}")
    print(f"(shipped in {SCENARIO_DIR}; `mrta run NAME` runs one, a path runs your own)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from mrta.run.args import RERUN_URL, SCENARIO_HELP, Parser, VersionAction, add_online_args, add_rerun_args
    from mrta.wire.process import add_log_args

    parser = Parser(prog="mrta", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=VersionAction, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("solve", help="solve one MIQP instance (JSON) and print the solution JSON")
    p.add_argument("instance", help="instance JSON file (docs/method.md sec. 10)")
    p.add_argument("--compact", action="store_true", help="print the solution on one line")
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser("run", help="embedded run of a scenario: trace.csv, summary.json, plots, recording.rrd")
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--mode", choices=MODES, default="robust", help="the allocator's: robust, baseline, or both in turn")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument(
        "--seed", type=SEED, default=0, help="seed of the a-priori data-collection drive (online: of the GP optimiser)"
    )
    add_online_args(
        p,
        "robust mode learns the disturbances while the team works, from no data; refits are "
        "scheduled by step count, so the run is deterministic (and equals `mrta launch --online`)",
    )
    g = p.add_argument_group("rerun (a live view; recording.rrd in --out is written in any case)")
    g.add_argument("--headless", action="store_true", help="no live view (the default)")
    add_rerun_args(
        g, f"stream the run live to a running viewer (at {RERUN_URL}, or --rerun-url)", "the running viewer's gRPC URL"
    )
    g.add_argument(
        "--serve",
        "--serve-web",
        dest="serve",
        action="store_true",
        help="serve the web viewer on loopback and stream the run to it live",
    )
    g.add_argument(
        "--save",
        default=None,
        metavar="FILE",
        help="also save the live stream to FILE (.rrd; with --mode both, FILE-robust.rrd and FILE-baseline.rrd)",
    )
    add_log_args(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "scenarios", help="list the scenarios shipped with the package (names `run` and `launch` accept)"
    )
    p.set_defaults(func=_cmd_scenarios)

    # The benchmarks and the distributed system's processes: each package owns its arguments.
    from mrta.agents.arguments import add_command as add_agent
    from mrta.allocator.node.arguments import add_command as add_allocator
    from mrta.bench.arguments import add_command as add_bench
    from mrta.launch.arguments import add_commands as add_launch
    from mrta.launch.task import add_command as add_task
    from mrta.learner.node.arguments import add_command as add_learner
    from mrta.secure.arguments import add_command as add_secure

    add_bench(sub)
    add_agent(sub)
    add_allocator(sub)
    add_learner(sub)
    add_launch(sub)  # router, launch
    add_secure(sub)
    add_task(sub)  # task add|update|cancel|list: an operator's
    return parser


def main(argv: list[str] | None = None) -> int:
    from mrta.wire.process import interrupted_status

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except BrokenPipeError:  # `mrta --version | ...` with the reader gone (argparse's own help swallows it)
        return _closed_stdout()
    if args.command is None:  # a bare `mrta`
        parser.print_help()
        return 0
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so a closed pipe is caught below, not at the interpreter's exit
    except UserError as exc:
        print(f"mrta {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mrta {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `mrta scenarios | head`: the reader is gone; nothing to report
        return _closed_stdout()
    return interrupted_status(status)


def _closed_stdout() -> int:
    """After a BrokenPipeError on stdout: no second error at exit, the status of a program SIGPIPE ends."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())  # the interpreter's exit flushes stdout again: into /dev/null now
    return 128 + 13  # SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
