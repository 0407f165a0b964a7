"""Command line: ``fishocp simulate | inverse | solve | check | export | report | keys | sweep |
robust | identify | closed-loop | live | tank-sim``.

Exit codes: 0 done (``check``: feasible), 1 infeasible (``check``), 2 bad input,
3 undecided (solver did not converge), 4 the result could not be written, 130 interrupted
(SIGINT), 143 terminated (SIGTERM).
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path

# MUMPS (Ipopt's linear solver) and OpenBLAS spend more time in thread overhead than in work on
# these small banded KKT systems: one thread each in the command's process and the workers it
# starts, unless the user says otherwise (set before CasADi loads: `import fishocp` leaves the
# environment as it is)
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from fishocp.cli.commands import _app, _closed_loop, _live, _study, _tank_sim  # noqa: E402
from fishocp.cli.exits import (EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_INTERRUPTED,  # noqa: E402
                               EXIT_OK, EXIT_UNDECIDED, EXIT_WRITE_FAILED)
from fishocp.cli.parser import _printable, build_parser  # noqa: E402
from fishocp.errors import ProblemError  # noqa: E402
from fishocp.io.folders import check_target  # noqa: E402
from fishocp.results.report import short_verdict, verdict_line  # noqa: E402


def main(argv=None, *, supervise: bool | None = None) -> int:
    """The command line.  ``supervise`` (default: when run as a program, ``argv`` None) runs
    `solve`, `check` and `identify` in a child process that always ends
    (:mod:`fishocp.cli.supervise`)."""
    args = build_parser().parse_args(argv)
    return _guarded(lambda: _dispatch(args, argv is None if supervise is None else supervise))


def _guarded(job) -> int:
    """Run ``job`` with the interrupt handlers and map its exceptions to one line and an exit
    code."""
    from fishocp.runtime.interrupt import Interrupted, installed
    from fishocp.io.folders import WriteError

    try:
        with installed():
            return job()
    except ProblemError as exc:
        print(f"fishocp: error: {_printable(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except WriteError as exc:
        print(f"fishocp: error: {_printable(str(exc))}", file=sys.stderr)
        return EXIT_WRITE_FAILED
    except Interrupted as exc:
        print(f"fishocp: interrupted ({exc}); previous results left unchanged", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("fishocp: interrupted (SIGINT); previous results left unchanged", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (MemoryError, ImportError) as exc:
        # an address-space limit too tight even to load a library ("failed to map segment")
        if isinstance(exc, ImportError) and "map segment" not in str(exc):
            raise
        print(f"fishocp: error: out of memory ({_printable(str(exc))[:200]}); undecided, "
              "previous results left unchanged", file=sys.stderr)
        return EXIT_UNDECIDED


def _dispatch(args, supervise: bool = False) -> int:
    from fishocp import api

    if args.command == "keys":
        print(api.keys(), end="")
        return EXIT_OK
    if args.command == "app":
        return _app(args)
    if args.command == "report":
        print(f"report -> {api.write_report(args.result_dir)}")
        return EXIT_OK
    if args.command == "export":
        try:
            meta = api.export_servo(args.result_dir, rate_hz=args.rate,
                                    formats=args.format or ["csv"], clip=args.clip, out=args.out)
        except ProblemError as exc:                 # the API's argument is the CLI's option
            if exc.key not in ("rate_hz", "formats"):
                raise
            raise ProblemError(exc.file, {"rate_hz": "--rate", "formats": "--format"}[exc.key],
                               exc.message) from None
        _print_export(meta, args.out or args.result_dir)
        return EXIT_OK if meta.get("certified") else EXIT_UNDECIDED   # written, not certified

    if args.command in ("sweep", "robust"):
        return _study(args)
    if args.command == "closed-loop":
        return _closed_loop(args)
    if args.command == "live":
        return _live(args)
    if args.command == "tank-sim":
        return _tank_sim(args)
    if args.command == "identify":
        out = args.out or Path("results") / f"{args.track.stem}-identify"
        check_target(out, command="identify")
        figures = api.check_figures(args.figures)
        from fishocp.identification.fit import FIT_BUDGET_S
        from fishocp.identification.track import Track
        track = Track.read(args.track)

        def fit_and_write() -> int:
            ident = api.identify(track, estimate=args.estimate.split(","), tail=args.tail,
                                 problem=args.problem, fish=args.fish)
            api.write_identification(ident, out, track=track, plots=not args.no_plots,
                                     figures=figures)
            print(f"{args.track.name}: {ident.message} -> {out}")
            return {"identified": EXIT_OK, "not_identifiable": EXIT_INFEASIBLE,
                    "poor_fit": EXIT_INFEASIBLE}.get(ident.status, EXIT_UNDECIDED)

        if supervise:              # as solve: a child that always ends (fishocp.cli.supervise)
            from fishocp.cli import supervise as sv

            return sv.run(lambda: _guarded(fit_and_write), budget_s=FIT_BUDGET_S, target=out,
                          name=args.track.name)
        return fit_and_write()

    problem = api.load_problem(args.problem)
    out = getattr(args, "out", None) or problem.results_dir(
        suffix="-closed-form" if args.command == "inverse" else "")
    if args.command != "check":
        check_target(out, command=args.command)   # refused before any work, nothing touched
    plots = not getattr(args, "no_plots", True)
    figures = api.check_figures(getattr(args, "figures", "png"))
    tracks = api.read_tracks(getattr(args, "track", []))
    if tracks and args.command == "inverse":
        raise ProblemError(args.problem, "--track", "overlays the path figure of simulate and "
                           "solve; the inverse draws no path")
    write = {"figures": figures, "tracks": tracks}
    if tracks and not plots:
        print("fishocp: warning: --track with --no-plots: the tracks' distances are in "
              "summary.json (tracks), no figure is drawn", file=sys.stderr)

    if args.command == "simulate":
        result = api.simulate(problem)
        api.write_results(result, out, plots=plots, **write)
        s = result.summary
        c = s.get("steady_circle")
        extra = (f"; steady circle R = {c['radius_m']:.4f} m, progression "
                 f"{c['progression_speed_m_s']:.4f} m/s, yaw rate {c['mean_yaw_rate_rad_s']:.4f} rad/s"
                 if c else "")
        print(f"{problem.name}: {s['status']}{extra} -> {out}")
        for w in s.get("warnings", []):
            print(f"fishocp: warning: {w}", file=sys.stderr)
        return EXIT_OK if s["status"] == "done" else EXIT_UNDECIDED
    if args.command == "inverse":
        result = api.inverse(problem)
        api.write_results(result, out, plots=plots, **write)
        s = result.summary
        d = s["diagnostics"]
        if s["status"] != "done":
            print(f"{problem.name}: undecided: {s['message']}")
            return EXIT_UNDECIDED
        verdict = "feasible" if s["feasible_by_paper_method"] else "not feasible"
        why = "" if s["feasible_by_paper_method"] else f" ({'; '.join(s['failed_conditions'])})"
        fit = d.get("theta_fit") or {}
        fitted = ("" if fit.get("offset_deg") is None else
                  f"; theta is not a sinusoid: the best fit of (6) is off by "
                  f"{fit['rms_residual_deg']:.2g} deg RMS" if not fit.get("is_sinusoid", True)
                  else f"; theta fits (6) with theta0 = {fit['offset_deg']:.2f} deg, A = "
                  f"{fit['amplitude_deg']:.2f} deg, f = {fit['frequency_hz']:.3f} Hz (RMS "
                  f"{fit['rms_residual_deg']:.2g} deg)")
        print(f"{problem.name}: {verdict} by the paper's method{why}{fitted}; max |theta| "
              f"{d['stall']['max_abs_theta_deg']:.2f} deg, consistency RMS "
              f"{d['consistency']['rms_rad_s2']:.3g} rad/s^2, {d['reversals']['count']} reversals "
              f"-> {out}")
        return EXIT_OK
    if args.command in ("solve", "check"):
        camera = _closed_loop_flags(args, problem)       # before any work
        # check --closed-loop: the certified plan goes to a temporary folder of its own for
        # the closed-loop study, which runs here, outside the search's supervised budget
        with (tempfile.TemporaryDirectory(prefix="fishocp-check-") if camera is not None
              else contextlib.nullcontext()) as tmp:
            args.plan_dir = Path(tmp) / "plan" if camera is not None else None
            if supervise:
                from fishocp.cli import supervise as sv

                code = sv.run(lambda: _guarded(lambda: _solve_or_check(args, problem, out,
                                                                       plots, write)),
                              budget_s=problem.method["time_budget_s"],
                              wall_budget_s=problem.method["wall_budget_s"],
                              target=out if args.command == "solve" else None,
                              name=problem.name)
            else:
                code = _solve_or_check(args, problem, out, plots, write)
            if camera is None or code != EXIT_OK or not (args.plan_dir / "servo.csv").is_file():
                return code
            return _closed_loop_verdict(args, problem, camera)
    raise SystemExit(f"unknown command {args.command}")


def _closed_loop_flags(args, problem):
    """`check --closed-loop`'s flags checked before any work: its camera
    (fishocp.control.camera.Camera), or None without --closed-loop (its own flags are then
    refused)."""
    if args.command != "check" or not args.closed_loop:
        if getattr(args, "sample", None):
            raise ProblemError(None, "--sample", "draws the true fish of --closed-loop; give "
                               "--closed-loop too")
        return None
    from fishocp.cli.commands import closed_loop_options
    from fishocp.studies.verdict import check_options

    camera = closed_loop_options(args)
    check_options(problem.fish.as_dict(), args.sample, args.samples, args.seed)
    return camera


def _closed_loop_verdict(args, problem, camera) -> int:
    """`check --closed-loop`'s second line: the closed-loop verdict of the certified plan in
    args.plan_dir (fishocp.studies.verdict), exit 0 feasible closed loop, 1 infeasible, 3
    undecided."""
    from fishocp.studies.verdict import closed_loop_verdict

    if not args.quiet:
        print(f"fishocp: closed loop of the certified plan on {args.samples} true fish ...",
              file=sys.stderr, flush=True)
    from fishocp.cli.commands import loop_plan

    v = closed_loop_verdict(loop_plan(args.plan_dir, False), sample=args.sample,
                            samples=args.samples, seed=args.seed, camera=camera,
                            replan_hz=args.replan_hz, horizon_s=args.horizon_s,
                            scheduler=args.scheduler,
                            workers=args.workers, progress=None if args.quiet else True)
    print(f"{problem.name}: {v.message}")
    return {"feasible": EXIT_OK, "infeasible": EXIT_INFEASIBLE}.get(v.status, EXIT_UNDECIDED)


def _print_export(meta, where, *, moving_said=False):
    """The export's line; its warning on stderr (``moving_said``: the solve's warnings said
    already that the frames assume a moving fish)."""
    verdict = "certified" if meta.get("certified") else "not certified"
    line = (f"servo export: {meta['frames']} frames at {meta['rate_hz']:g} Hz, {verdict}: "
            f"re-simulated open loop within {meta['max_deviation_from_path_m']:.3g} m of the "
            f"desired path ({meta['export_resimulation_error_m']:.3g} m of the plan) -> {where}")
    print(line)
    if "warning" in meta and not (moving_said and meta.get("starts_from_rest") is False and
                                  "already swimming" in meta["warning"]):
        rec = meta.get("recommended_rate_hz")
        print(f"fishocp: warning: {meta['warning']}" +
              (f"; use --rate {rec:g} or more" if rec else ""), file=sys.stderr)


def _print_details(args, name, s) -> None:
    """The verdict's details (the spans outside the tolerance, the active limits, the run-up,
    the timing, the tail's law, the search), one line on stderr unless --quiet (report.md
    holds them too)."""
    if not args.quiet:
        print(f"fishocp: details: {verdict_line(name, s)}", file=sys.stderr)


def _print_warnings(s, *, files=True) -> bool:
    """The solve's warnings, one line each on stderr (without ``files``, `check`, none about
    the servo file it does not write); True if one said the servo file assumes a moving
    fish."""
    for w in s.get("warnings", []):
        if files or "servo file" not in w:
            print(f"fishocp: warning: {w}", file=sys.stderr)
    return any("already swimming" in w for w in s.get("warnings", []))


def _solve_or_check(args, problem, out, plots, write=None) -> int:
    from fishocp import api
    from fishocp.results.runs import write_solution
    from fishocp.runtime.memory import limit_memory

    limit_memory()
    codes = {"feasible": EXIT_OK, "infeasible": EXIT_INFEASIBLE, "undecided": EXIT_UNDECIDED}
    check = args.command == "check"
    progress = not args.quiet
    # the plan held inside for the closed loop: solve writes it; check makes it only for
    # --closed-loop, which runs it (a check's answer does not need it; the solve after a check
    # makes it from the check's kept search)
    make_held = not check or bool(getattr(args, "closed_loop", False))
    if args.workers is not None or args.scheduler is not None:
        from fishocp.studies import cluster as studies

        if args.workers is not None and not 1 <= args.workers <= studies.MAX_WORKERS:
            raise ProblemError(None, "--workers", f"must be 1 ... {studies.MAX_WORKERS}, got "
                               f"{args.workers}")
        with studies.client(args.scheduler, args.workers) as c:     # one worker: in process
            result = api.solve(problem, progress=progress, verbose=args.verbose,
                               crosscheck=not check, suggest=not args.no_suggest,
                               executor=None if isinstance(c, studies.InProcess) else c,
                               workers=1 if isinstance(c, studies.InProcess) else None,
                               closest=not check, cache=not args.no_cache,
                               tightened=make_held)
    else:
        result = api.solve(problem, progress=progress, verbose=args.verbose,
                           crosscheck=not check, suggest=not args.no_suggest, closest=not check,
                           cache=not args.no_cache, tightened=make_held)
    if check:
        print(short_verdict(problem.name, result.summary))
        _print_details(args, problem.name, result.summary)
        _print_warnings(result.summary, files=False)
        if getattr(args, "plan_dir", None) is not None and result.status == "feasible":
            write_solution(result, args.plan_dir, plots=False)    # for --closed-loop
        return codes[result.status]
    meta = write_solution(result, out, plots=plots, **(write or {}))
    print(short_verdict(problem.name, result.summary, f" -> {out}"))
    _print_details(args, problem.name, result.summary)
    moving = _print_warnings(result.summary)
    if meta is not None:
        _print_export(meta, out, moving_said=moving)
    if result.suggested is not None:
        from fishocp.results.runs import SUGGESTED_DIR
        from fishocp.search.suggestion import shown_keys

        sug = result.summary.get("suggestion") or {}
        print(f"the plan certified at {shown_keys(sug.get('keys') or {})}, with its servo file, "
              f"in a result folder of its own -> {Path(out) / SUGGESTED_DIR}")
    if result.tightened is not None:
        from fishocp.results.records import TIGHTENED_DIR

        held = result.tightened
        print(f"the plan held inside for the closed loop (control.margin auto: "
              f"{held.problem.margin.text()}), certified "
              f"{held.certificate.max_deviation_m * 1e3:.3g} mm, which closed-loop, live and "
              f"tank-sim run -> {Path(out) / TIGHTENED_DIR}")
    return codes[result.status] if result.status == "undecided" else EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
