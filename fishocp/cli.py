"""Command line: ``fishocp simulate | inverse | solve | check | export | report | keys | sweep |
robust | identify | closed-loop | live | tank-sim``.

Exit codes: 0 done (``check``: feasible), 1 infeasible (``check``), 2 bad input,
3 undecided (solver did not converge), 4 the result could not be written, 130 interrupted
(SIGINT), 143 terminated (SIGTERM).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

# MUMPS (Ipopt's linear solver) and OpenBLAS spend more time in thread overhead than in work on
# these small banded KKT systems: one thread each in the command's process and the workers it
# starts, unless the user says otherwise (set before CasADi loads: `import fishocp` leaves the
# environment as it is)
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .errors import ProblemError
from .report import verdict_line
from .folders import check_target
from .formats import SERVO_FORMATS
from .servo import DEFAULT_RATE_HZ
from . import spec as sp

EXIT_OK, EXIT_INFEASIBLE, EXIT_BAD_INPUT, EXIT_UNDECIDED = 0, 1, 2, 3
EXIT_WRITE_FAILED = 4          # the work was done, writing its result failed (disk full, ...)
EXIT_INTERRUPTED = 130         # SIGINT; SIGTERM is 143 (fishocp.interrupt.EXIT_CODES)


def _printable(text: str) -> str:
    """One line without control characters (a name or path from the user may hold some)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text.replace("\n", " "))


def _add_problem(p, out=True):
    p.add_argument("problem", type=Path, help="problem file (YAML); see README for its keys")
    if out:
        p.add_argument("--out", type=Path, default=None,
                       help="result folder (default: results/<name>/, or results/<name>-closed-form/ "
                            "for inverse; <name> from the problem)")
        p.add_argument("--no-plots", action="store_true", help="write no figures")
        p.add_argument("--figures", default="png", metavar="FORMATS",
                       help="figure formats, comma-separated: png, pdf, svg (default png)")
        p.add_argument("--track", action="append", default=[], type=Path, metavar="CSV",
                       help="a measured path t,X,Y [s, m] to overlay on the path figure, with "
                            "its RMS distance (simulate, solve; repeat for several)")


def _add_study(p, default_out):
    p.add_argument("--out", type=Path, default=None, help=f"study folder (default "
                   f"{default_out}); an interrupted study in it is resumed")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="a running dask scheduler (e.g. tcp://10.0.0.5:8786)")
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default 2; a LocalCluster)")
    p.add_argument("--no-plots", action="store_true", help="write no figure")


def _add_camera(p):
    """The simulated camera's options (closed-loop, tank-sim)."""
    p.add_argument("--camera-hz", type=float, default=sp.CAMERA_RATE_HZ, help="camera rate "
                   f"[Hz] (default {sp.CAMERA_RATE_HZ:g}, the paper's)")
    p.add_argument("--latency-s", type=float, default=sp.CAMERA_LATENCY_S, help="camera "
                   f"latency, exposure to delivery [s] (default {sp.CAMERA_LATENCY_S:g})")
    p.add_argument("--noise-m", type=float, default=sp.CAMERA_NOISE_M, help="camera noise of X "
                   f"and Y, standard deviation [m] (default {sp.CAMERA_NOISE_M:g}; the "
                   f"heading's {sp.CAMERA_HEADING_NOISE_PER_M:g} rad per m of it)")
    p.add_argument("--seed", type=int, default=0, help="seed of the camera noise (and of "
                   "closed-loop's Latin hypercube; default 0)")


def _add_search_flags(p):
    """The flags of `solve` and `check` that shape the search."""
    p.add_argument("--no-suggest", action="store_true", help="an infeasible path: do not "
                   "search the fastest speed at which it is swimmable")
    p.add_argument("--no-cache", action="store_true", help="search again even if this "
                   "problem's search was made before (it is kept, under its fingerprint, in "
                   "$FISHOCP_CACHE, default ~/.cache/fishocp/searches)")
    _add_workers(p)


def _add_workers(p):
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="run the search's further starts on N local worker processes (a "
                            "dask LocalCluster; default: in this process)")
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="run them on a running dask scheduler (e.g. tcp://10.0.0.5:8786)")



def _endpoints(p, camera_help: str, servo_help: str) -> None:
    """The live protocol's arguments of `live` and `tank-sim`: the plan's result folder and the
    two UDP endpoints, HOST:PORT each."""
    p.add_argument("result_dir", type=Path, help="a result folder written by fishocp solve")
    p.add_argument("--camera", required=True, metavar="HOST:PORT", help=camera_help)
    p.add_argument("--servo", required=True, metavar="HOST:PORT", help=servo_help)

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fishocp",
        description="Trajectory design and feasibility checks for a carangiform robotic fish "
                    "(Makrodimitris, Nanos, Papadopoulos). Exit codes: 0 done/feasible, "
                    "1 infeasible (closed-loop: outside the tolerance), 2 bad input, "
                    "3 undecided, 4 the result could not be written, 5 the camera fell "
                    "silent (live), 130 interrupted (SIGINT), 143 terminated (SIGTERM).")
    from ._version import __version__

    ap.add_argument("--version", action="version", version=f"fishocp {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    p = sub.add_parser("simulate", help="direct dynamics: tail law in, motion out (Fig. 3)",
                       description="Integrate eqs (13)-(16) for the problem's tail.law from its "
                                   "initial_state over horizon_s; write trajectory.csv, "
                                   "summary.json (with the steady circle) and figures.")
    _add_problem(p)
    p = sub.add_parser("inverse", help="the paper's closed-form inverse (23)-(29) on path:",
                       description="Integrate the yaw ODE (27) along the desired path and compute "
                                   "theta by (23) and theta_ddot by (24); write inverse.csv, "
                                   "summary.json with the method's diagnostics, and figures.")
    _add_problem(p)
    p = sub.add_parser("solve", help="collocation: feasibility, closest path and tail profile",
                       description="Solve the direct-collocation NLP with Ipopt: the closest "
                                   "feasible path to path: and the tail profile within tail: "
                                   "limits; write solution.csv, summary.json, servo export, "
                                   "figures.")
    _add_problem(p)
    p.add_argument("--verbose", action="store_true", help="show Ipopt's own log")
    p.add_argument("--quiet", action="store_true", help="no progress lines (the verdict and "
                   "warnings only)")
    _add_search_flags(p)
    p = sub.add_parser("check", help="one-line feasibility verdict (exit 0/1/3)",
                       description="Same question as solve; prints one line and writes no "
                                   "result (its search is kept, see --no-cache, so that a "
                                   "solve of the same problem continues from it). Exit 0 "
                                   "feasible, 1 infeasible, 3 undecided, 2 bad input.")
    _add_problem(p, out=False)
    p.add_argument("--verbose", action="store_true", help="show Ipopt's own log")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr (the "
                   "verdict and warnings only)")
    _add_search_flags(p)
    p = sub.add_parser("export", help="servo frames (CSV/JSON/C header) from a solve result",
                       description="Sample the tail profile of a `fishocp solve` result at the "
                                   "servo rate, check it against the limits, re-simulate it "
                                   "open loop and write " +
                                   "/".join(f.filename for f in SERVO_FORMATS.values()) +
                                   ". Exit 0 when the frames are certified, 3 when they are "
                                   "written but not certified (servo_meta.json says why).")
    p.add_argument("result_dir", type=Path, help="a result folder written by fishocp solve")
    p.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                   help=f"servo frame rate [Hz] (default {DEFAULT_RATE_HZ:g})")
    p.add_argument("--format", action="append", choices=tuple(SERVO_FORMATS),
                   help="file format; repeat for several (default csv)")
    p.add_argument("--out", type=Path, default=None, help="folder to write to (default: the "
                   "result folder, whose summary.json then records the export)")
    p.add_argument("--clip", action="store_true", help="clip frames to the limits and report "
                   "each, instead of failing")
    p = sub.add_parser("report", help="one Markdown page summarising a result folder",
                       description="Write RESULT_DIR/report.md: verdict, limits, deviations, "
                                   "export and the figures.")
    p.add_argument("result_dir", type=Path, help="a result folder written by fishocp")
    p = sub.add_parser("sweep", help="solve every combination of some problem keys on a Dask "
                       "cluster", description="Check every combination of the varied keys "
                       "(as `fishocp check` would, one case per task) on a dask.distributed "
                       "cluster; write sweep.csv (a row per case), sweep.json and sweep.png as "
                       "the cases finish. An interrupted sweep is resumed by the same command.")
    p.add_argument("problem", type=Path, help="problem file (YAML): the base case")
    p.add_argument("--vary", action="append", required=True, metavar="KEY=VALUES",
                   help="a dotted problem key and its values: a,b,c or start:stop:n "
                        "(e.g. path.radius=0.2:0.6:5); repeat for a grid of several keys")
    _add_study(p, "results/<name>-sweep/")
    p = sub.add_parser("robust", help="re-simulate a solve's servo frames with the fish's "
                       "parameters varied", description="Re-simulate the servo frames of a "
                       "`fishocp solve` result open loop for each fish variant (a grid of "
                       "--vary values, or --samples points of a Latin hypercube over --sample "
                       "ranges) on a dask.distributed cluster; write robust.csv, robust.json "
                       "(worst case, fraction within tolerance, the parameter that matters "
                       "most) and robust.png (the fan of paths).")
    p.add_argument("result_dir", type=Path, help="a result folder written by fishocp solve")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=VALUES",
                   help="a fish parameter and its values, e.g. fish.C_D=2.074,2.44")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI",
                   help="a fish parameter's range for the Latin hypercube, e.g. "
                        "fish.C_D=1.8:2.6")
    p.add_argument("--samples", type=int, default=16, help="points of the Latin hypercube "
                   "(default 16)")
    p.add_argument("--seed", type=int, default=0, help="its seed (default 0)")
    _add_study(p, "RESULT_DIR-robust/")
    p = sub.add_parser("closed-loop", help="the plan with the re-planning controller in the "
                       "loop, on a true fish that differs from the model",
                       description="Simulate a `fishocp solve` plan on a 'true' fish (--fish "
                       "KEY=VALUE changes the plan's fish) seen by an overhead camera (rate, "
                       "latency, noise), with fishocp.Controller re-planning the tail from the "
                       "camera at --replan-hz, and the same fish open loop beside it; write "
                       "closed_loop.csv, servo_executed.csv, camera.csv, replans.csv, "
                       "closed_loop.json and closed_loop.png. With --sample: that many true "
                       "fish (a Latin hypercube) on a dask cluster, and the fraction within "
                       "tolerance. Exit 0 within tolerance (a study: done), 1 outside it, "
                       "2 bad input.")
    p.add_argument("result_dir", type=Path, help="a result folder written by fishocp solve")
    p.add_argument("--fish", action="append", default=[], metavar="KEY=VALUE",
                   help="the true fish's parameter, e.g. fish.C_D=2.074 (repeat for several; "
                        "default the plan's fish)")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI",
                   help="a study instead: a true fish parameter's range for the Latin "
                        "hypercube, e.g. fish.C_D=1.952:2.928 (repeat for several)")
    p.add_argument("--samples", type=int, default=16, help="true fish of the study (default "
                   "16)")
    _add_camera(p)
    p.add_argument("--replan-hz", type=float, default=sp.REPLAN_HZ, help="re-plans per second "
                   f"[Hz] (default {sp.REPLAN_HZ:g})")
    p.add_argument("--horizon-s", type=float, default=sp.REPLAN_HORIZON_S, help="each "
                   f"re-plan's horizon [s] (default {sp.REPLAN_HORIZON_S:g})")
    _add_study(p, "RESULT_DIR-closed-loop/ (a study: RESULT_DIR-closed-loop-study/)")
    p.add_argument("--figures", default="png", metavar="FORMATS",
                   help="figure formats, comma-separated: png, pdf, svg (default png)")
    p = sub.add_parser("live", help="run the plan in the tank: camera in, servo frames out, "
                       "over UDP, re-planning in real time",
                       description="Listen for the camera's measurements on --camera, send the "
                       "plan's servo frames to the fish on --servo when the first one comes, "
                       "and re-plan them from the camera at --replan-hz (fishocp.Controller). "
                       "One JSON object per datagram (README 'The live loop'). The log folder "
                       "(camera.csv, commands.csv, replans.csv, events.txt, live.json, "
                       "servo_executed.csv, live.png) is written as the run goes. Exit 0 at "
                       "the plan's end or --duration-s, 2 bad input, 5 the camera fell silent, "
                       "130/143 interrupted; the stop datagram is always sent first.")
    _endpoints(p, "where fishocp listens for the camera's datagrams",
               "where the fish listens for servo frames")
    p.add_argument("--replan-hz", type=float, default=sp.REPLAN_HZ, help="re-plans per second "
                   f"[Hz] (default {sp.REPLAN_HZ:g})")
    p.add_argument("--duration-s", type=float, default=None, help="end after this long from "
                   "the plan's start [s] (default: the plan's end)")
    p.add_argument("--latency-s", type=float, default=sp.CAMERA_LATENCY_S, help="the camera's "
                   f"latency, exposure to delivery [s] (default {sp.CAMERA_LATENCY_S:g})")
    p.add_argument("--silence-s", type=float, default=None, help="end (exit 5) when the camera "
                   "is silent this long [s] (default 1)")
    p.add_argument("--out", type=Path, default=None, help="the log folder, new or empty "
                   "(default RESULT_DIR-live-YYYYmmdd-HHMMSS)")
    p = sub.add_parser("tank-sim", help="a simulated tank that speaks the live protocol in "
                       "real time (for a rehearsal)",
                       description="A true fish (the plan's fish with --fish changes) put at "
                       "the plan's pose, driven by the servo model through the frames it "
                       "receives on --servo, seen by a camera that sends its measurements to "
                       "--camera with its latency and noise, in real time. It ends on the stop "
                       "datagram or after --duration-s.")
    _endpoints(p, "where to send the camera's datagrams (fishocp live's --camera)",
               "where to listen for servo frames (fishocp live's --servo)")
    p.add_argument("--fish", action="append", default=[], metavar="KEY=VALUE",
                   help="the true fish's parameter, e.g. fish.C_D=2.074 (repeat for several)")
    _add_camera(p)
    p.add_argument("--duration-s", type=float, default=600.0, help="end after this long [s] "
                   "(default 600)")
    p.add_argument("--out", type=Path, default=None, help="write the true fish's path "
                   "(truth.csv) here at the end")
    p = sub.add_parser("identify", help="estimate fish parameters from a tracked run",
                       description="Fit the model to a tracked centre-of-mass path (output-error "
                       "least squares, collocation + Ipopt): the --estimate parameters and the "
                       "unknown initial state; write identify.json (estimates, std, 95 % "
                       "intervals, correlations, residual), identified.yaml (a fish: block) and "
                       "identify.png. Exit 0 identified, 1 not identifiable from this track, "
                       "3 the fit failed.")
    p.add_argument("track", type=Path, help="CSV t,X,Y [s, m] as a tracker writes it")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--tail", type=Path, help="the commanded tail: CSV t,theta_deg "
                     "(a servo.csv)")
    src.add_argument("--problem", type=Path, help="the commanded tail: this problem's tail.law "
                     "(and its fish as the starting values)")
    p.add_argument("--estimate", required=True, metavar="KEYS",
                   help="fish parameters to estimate, comma-separated (e.g. C_D or C_D,K_D), "
                        "and clock_offset_s: the offset of the track's clock from the tail's")
    p.add_argument("--fish", type=Path, default=None, help="YAML with a fish: block: the "
                   "starting and fixed values (default the problem's fish, else Table I)")
    p.add_argument("--out", type=Path, default=None, help="result folder (default "
                   "results/<track name>-identify/)")
    p.add_argument("--no-plots", action="store_true", help="write no figure")
    p.add_argument("--figures", default="png", metavar="FORMATS",
                   help="figure formats, comma-separated: png, pdf, svg (default png)")
    sub.add_parser("keys", help="print the problem-file reference (Markdown)",
                   description="Print every key of the problem format as a Markdown table.")
    p = sub.add_parser("app", help="the planner in a browser: draw a path, see the verdict",
                       description="Serve the planner's page and its HTTP API (POST /api/check, "
                                   "/api/solve with a problem document as JSON) until Ctrl-C: "
                                   "draw a path in the tank or load a problem file, drag the "
                                   "fish's start, Check or Solve, download the YAML and the "
                                   "servo files. Serves on localhost unless --host is given.")
    p.add_argument("--port", type=int, default=8050, help="the port (default 8050; 0: any "
                   "free one)")
    p.add_argument("--host", default="127.0.0.1", help="the address to serve on (default "
                   "127.0.0.1, this machine only; 0.0.0.0 serves every network the machine is "
                   "on)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("--problems", type=Path, default=None, help="the folder of problem files "
                   "the page lists (default ./problems where it exists)")
    return ap


def main(argv=None, *, supervise: bool | None = None) -> int:
    """The command line.  ``supervise`` (default: when run as a program, ``argv`` None) runs
    `solve`, `check` and `identify` in a child process that always ends
    (:mod:`fishocp.supervise`)."""
    args = build_parser().parse_args(argv)
    return _guarded(lambda: _dispatch(args, argv is None if supervise is None else supervise))


def _guarded(job) -> int:
    """Run ``job`` with the interrupt handlers and map its exceptions to one line and an exit
    code."""
    from .interrupt import Interrupted, installed
    from .folders import WriteError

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
    from . import api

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
            if exc.key != "rate_hz":
                raise
            raise ProblemError(exc.file, "--rate", exc.message) from None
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
        from .identify import FIT_BUDGET_S, Track
        track = Track.read(args.track)

        def fit_and_write() -> int:
            ident = api.identify(track, estimate=args.estimate.split(","), tail=args.tail,
                                 problem=args.problem, fish=args.fish)
            api.write_identification(ident, out, track=track, plots=not args.no_plots,
                                     figures=figures)
            print(f"{args.track.name}: {ident.message} -> {out}")
            return {"identified": EXIT_OK, "not_identifiable": EXIT_INFEASIBLE,
                    "poor_fit": EXIT_INFEASIBLE}.get(ident.status, EXIT_UNDECIDED)

        if supervise:              # as solve: a child that always ends (fishocp.supervise)
            from . import supervise as sv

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
        if supervise:
            from . import supervise as sv

            return sv.run(lambda: _guarded(lambda: _solve_or_check(args, problem, out, plots,
                                                                   write)),
                          budget_s=problem.method["time_budget_s"],
                          wall_budget_s=problem.method["wall_budget_s"],
                          target=out if args.command == "solve" else None, name=problem.name)
        return _solve_or_check(args, problem, out, plots, write)
    raise SystemExit(f"unknown command {args.command}")


def _app(args) -> int:
    from . import app

    if not 0 <= args.port <= 65535:
        raise ProblemError(None, "--port", f"must be 0 ... 65535, got {args.port}")
    if args.problems is not None and not args.problems.is_dir():
        raise ProblemError(args.problems, "--problems", "not a folder")
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"fishocp: warning: serving on {args.host}: anyone who can reach this machine "
              "can run solves on it", file=sys.stderr)

    def ready(url):
        print(f"fishocp app: serving the planner on {url} (Ctrl-C to stop)", flush=True)

    from .interrupt import Interrupted

    try:
        app.serve(host=args.host, port=args.port, problems_dir=args.problems,
                  open_browser=not args.no_browser, ready=ready)
    except Interrupted as exc:           # Ctrl-C or SIGTERM: the way the server stops
        print(f"fishocp app: stopped ({exc}); its jobs ended, its temporary folder removed",
              file=sys.stderr)
        return exc.exit_code
    return EXIT_OK


def _study(args) -> int:
    """`fishocp sweep` and `fishocp robust` (fishocp.studies)."""
    from . import api, studies
    from .interrupt import Interrupted

    if args.workers is not None and not 1 <= args.workers <= studies.MAX_WORKERS:
        raise ProblemError(None, "--workers", f"must be 1 ... {studies.MAX_WORKERS}, got "
                           f"{args.workers}")
    if args.command == "sweep":
        base = api.load_problem(args.problem)
        out = args.out or base.results_dir(suffix="-sweep")
        run = lambda: studies.sweep(base, args.vary, out=out, scheduler=args.scheduler,  # noqa
                                    workers=args.workers, progress=True,
                                    plots=not args.no_plots)
    else:
        out = args.out or studies.robust_folder(args.result_dir)
        run = lambda: studies.robust(args.result_dir, vary=args.vary, sample=args.sample,  # noqa
                                     samples=args.samples, seed=args.seed, out=out,
                                     scheduler=args.scheduler, workers=args.workers,
                                     progress=True, plots=not args.no_plots)
    try:
        result = run()
    except Interrupted as exc:
        print(f"fishocp: interrupted ({exc}); the finished cases are kept in {out}; the same "
              "command resumes", file=sys.stderr)
        return exc.exit_code
    print(f"{result.message} -> {result.folder}")
    return EXIT_OK


def _closed_loop(args) -> int:
    """`fishocp closed-loop` (fishocp.control; with --sample, fishocp.studies)."""
    from . import api, control, studies
    from .interrupt import Interrupted

    options = {"--camera-hz": (args.camera_hz, 0.0, False), "--latency-s": (args.latency_s,
                                                                          0.0, True),
               "--noise-m": (args.noise_m, 0.0, True), "--replan-hz": (args.replan_hz, 0.0,
                                                                       False),
               "--horizon-s": (args.horizon_s, 0.0, False)}
    for key, (v, lo, closed) in options.items():
        if not (math.isfinite(v) and (v >= lo if closed else v > lo)):
            raise ProblemError(None, key, f"must be a number {'>=' if closed else '>'} {lo:g}, "
                               f"got {v:g}")
    if args.replan_hz > args.camera_hz:
        raise ProblemError(None, "--replan-hz", f"{args.replan_hz:g} Hz: at most the camera's "
                           f"rate, {args.camera_hz:g} Hz (a re-plan needs a new measurement)")
    if not 0 <= args.seed < 2 ** 32:
        raise ProblemError(None, "--seed", f"must be a whole number in [0, 2^32), got "
                           f"{args.seed}")
    if args.fish and args.sample:
        raise ProblemError(None, "--sample", "give --fish KEY=VALUE (one true fish) or --sample "
                           "KEY=LO:HI (a study), not both")
    if (args.workers is not None or args.scheduler is not None) and not args.sample:
        raise ProblemError(None, "--workers" if args.workers is not None else "--scheduler",
                           "runs a study's cases (--sample); one closed loop runs here")
    try:
        control.Controller.check_options(replan_hz=args.replan_hz, horizon_s=args.horizon_s)
    except ProblemError as exc:                 # the API's argument is the CLI's option
        raise ProblemError(None, "--" + exc.key.replace("_", "-"), exc.message) from None
    camera = control.Camera(rate_hz=args.camera_hz, latency_s=args.latency_s,
                            noise_m=args.noise_m, seed=args.seed)
    figures = api.check_figures(args.figures)
    if args.sample:
        if args.workers is not None and not 1 <= args.workers <= studies.MAX_WORKERS:
            raise ProblemError(None, "--workers", f"must be 1 ... {studies.MAX_WORKERS}, got "
                               f"{args.workers}")
        out = args.out or Path(f"{args.result_dir}-closed-loop-study")
        try:
            result = studies.closed_loop_study(
                args.result_dir, sample=args.sample, samples=args.samples, seed=args.seed,
                camera=camera, replan_hz=args.replan_hz, horizon_s=args.horizon_s, out=out,
                scheduler=args.scheduler, workers=args.workers, progress=True,
                plots=not args.no_plots)
        except Interrupted as exc:
            print(f"fishocp: interrupted ({exc}); the finished cases are kept in {out}; the "
                  "same command resumes", file=sys.stderr)
            return exc.exit_code
        print(f"{result.message} -> {result.folder}")
        return EXIT_OK
    fish = _fish_changes(args.fish)
    result = api.load_result(args.result_dir)
    control.true_fish(result.problem.fish, fish)          # bad keys before any work
    out = args.out or Path(f"{args.result_dir}-closed-loop")
    check_target(out, command="closed-loop")
    print(f"fishocp: closed loop of {args.result_dir} over {result.plan_s:g} s "
          f"(re-plans at {args.replan_hz:g} Hz) ...", file=sys.stderr, flush=True)
    cl = control.closed_loop(result, fish=fish, camera=camera, replan_hz=args.replan_hz,
                             horizon_s=args.horizon_s)
    control.write_closed_loop(cl, out, plots=not args.no_plots, figures=figures)
    rt = cl.summary["replan_time_s"]                # this machine's (run.json, not the result)
    print(f"{result.problem.name}: {cl.message}; re-plans took {rt['median'] * 1e3:.0f} ms "
          f"median, {rt['p95'] * 1e3:.0f} ms p95 here -> {out}")
    return EXIT_OK if cl.feasible else EXIT_INFEASIBLE


def _fish_changes(items) -> dict:
    """--fish KEY=VALUE ... -> {KEY: VALUE}; ProblemError naming --fish otherwise."""
    fish = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ProblemError(None, "--fish", f"must be KEY=VALUE (e.g. fish.C_D=2.074), got "
                               f"{item!r}")
        if key.strip() in fish:
            raise ProblemError(None, "--fish", f"{key.strip()} is given twice")
        fish[key.strip()] = value.strip()
    return fish


def _live(args) -> int:
    """`fishocp live` (fishocp.live)."""
    import time

    from . import api, live

    live.parse_address(args.camera, "--camera")
    live.parse_address(args.servo, "--servo")
    if not (math.isfinite(args.replan_hz) and args.replan_hz > 0):
        raise ProblemError(None, "--replan-hz", f"must be a number > 0, got {args.replan_hz:g}")
    result = api.load_result(args.result_dir)
    if result.tail is None:
        raise ProblemError(args.result_dir, "status", f"the plan is {result.status} without a "
                           "tail: nothing to run")
    out = args.out or Path(f"{args.result_dir}-live-{time.strftime('%Y%m%d-%H%M%S')}")
    r = live.run_live(result, camera=args.camera, servo=args.servo, out=out,
                      replan_hz=args.replan_hz, duration_s=args.duration_s,
                      latency_s=args.latency_s,
                      silence_s=live.SILENCE_S if args.silence_s is None else args.silence_s)
    return r.exit_code


def _tank_sim(args) -> int:
    """`fishocp tank-sim` (fishocp.live.TankSim)."""
    import numpy as np

    from . import api, control, live
    from .csvio import write_csv
    from .interrupt import Interrupted

    for key, v, lo in (("--camera-hz", args.camera_hz, 0), ("--latency-s", args.latency_s, -1),
                       ("--noise-m", args.noise_m, -1), ("--duration-s", args.duration_s, 0)):
        if not (math.isfinite(v) and (v > lo if lo == 0 else v >= 0)):
            raise ProblemError(None, key, f"must be a number {'>' if lo == 0 else '>='} 0, got "
                               f"{v:g}")
    result = api.load_result(args.result_dir)
    fish = _fish_changes(args.fish)
    control.true_fish(result.problem.fish, fish)
    if args.out is not None:
        check_target(args.out, command="tank-sim")
    cam = control.Camera(rate_hz=args.camera_hz, latency_s=args.latency_s,
                         noise_m=args.noise_m, seed=args.seed)
    sim = live.TankSim(result, camera=args.camera, servo=args.servo, fish=fish, cam=cam,
                       duration_s=args.duration_s)
    print(f"fishocp tank-sim: the fish at rest at the plan's pose; camera -> {args.camera}, "
          f"servo frames <- {args.servo}", file=sys.stderr, flush=True)
    code = EXIT_OK
    try:
        out = sim.run()
    except Interrupted as exc:
        out, code = {"truth": np.array(sim.truth), "stopped": False}, exc.exit_code
    print(f"fishocp tank-sim: {'stopped by fishocp' if out['stopped'] else 'ended'}; "
          f"{len(sim.received)} datagrams of frames", file=sys.stderr, flush=True)
    if args.out is not None and len(out["truth"]):
        from .folders import staged_dir

        with staged_dir(args.out, command="tank-sim") as tmp:
            tr = out["truth"]
            write_csv(tmp / "truth.csv", ["t", "X", "Y", "psi"], [tr[:, i] for i in range(4)])
    return code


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


def _print_warnings(s, *, files=True) -> bool:
    """The solve's warnings, one line each on stderr (without ``files``, `check`, none about
    the servo file it does not write); True if one said the servo file assumes a moving
    fish."""
    for w in s.get("warnings", []):
        if files or "servo file" not in w:
            print(f"fishocp: warning: {w}", file=sys.stderr)
    return any("already swimming" in w for w in s.get("warnings", []))


def _solve_or_check(args, problem, out, plots, write=None) -> int:
    from . import api
    from .runs import write_solution
    from .solution import limit_memory

    limit_memory()
    codes = {"feasible": EXIT_OK, "infeasible": EXIT_INFEASIBLE, "undecided": EXIT_UNDECIDED}
    check = args.command == "check"
    progress = not args.quiet
    if args.workers is not None or args.scheduler is not None:
        from . import studies

        if args.workers is not None and not 1 <= args.workers <= studies.MAX_WORKERS:
            raise ProblemError(None, "--workers", f"must be 1 ... {studies.MAX_WORKERS}, got "
                               f"{args.workers}")
        with studies.client(args.scheduler, args.workers) as c:     # one worker: in process
            result = api.solve(problem, progress=progress, verbose=args.verbose,
                               crosscheck=not check, suggest=not args.no_suggest,
                               executor=None if isinstance(c, studies.InProcess) else c,
                               workers=1 if isinstance(c, studies.InProcess) else None,
                               closest=not check, cache=not args.no_cache)
    else:
        result = api.solve(problem, progress=progress, verbose=args.verbose,
                           crosscheck=not check, suggest=not args.no_suggest, closest=not check,
                           cache=not args.no_cache)
    if check:
        print(verdict_line(problem.name, result.summary))
        _print_warnings(result.summary, files=False)
        return codes[result.status]
    meta = write_solution(result, out, plots=plots, **(write or {}))
    print(verdict_line(problem.name, result.summary) + f" -> {out}")
    moving = _print_warnings(result.summary)
    if meta is not None:
        _print_export(meta, out, moving_said=moving)
    return codes[result.status] if result.status == "undecided" else EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
