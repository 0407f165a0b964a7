"""The command line's parser: every command, its arguments and their help."""
from __future__ import annotations

import argparse
from pathlib import Path

from fishocp.io.formats import SERVO_FORMATS
from fishocp.model import parts as sp
from fishocp.model.servo import DEFAULT_RATE_HZ
from fishocp.studies.verdict import DEFAULT_SAMPLES, DEFAULT_UNCERTAINTY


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


def _add_controller(p):
    """The re-planning controller's options (closed-loop, check --closed-loop)."""
    p.add_argument("--replan-hz", type=float, default=sp.REPLAN_HZ, help="re-plans per second "
                   f"[Hz] (default {sp.REPLAN_HZ:g})")
    p.add_argument("--horizon-s", type=float, default=sp.REPLAN_HORIZON_S, help="each "
                   f"re-plan's horizon [s] (default {sp.REPLAN_HORIZON_S:g})")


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
    _add_plain(p)


def _add_plain(p) -> None:
    """--plain (closed-loop, live, tank-sim): the plan itself, not its tightened/ plan."""
    p.add_argument("--plain", action="store_true",
                   help="run the plan itself; by default a result folder's tightened/ plan "
                        "(held inside for the closed loop) runs where it has one")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fishocp",
        description="Trajectory design and feasibility checks for a carangiform robotic fish "
                    "(Makrodimitris, Nanos, Papadopoulos). Exit codes: 0 done/feasible, "
                    "1 infeasible (closed-loop: outside the tolerance), 2 bad input, "
                    "3 undecided, 4 the result could not be written, 5 the camera fell "
                    "silent (live), 130 interrupted (SIGINT), 143 terminated (SIGTERM).")
    from fishocp._version import __version__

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
    cl = p.add_argument_group(
        "closed loop", "with --closed-loop, a certified plan is also run closed loop on "
        "--samples true fish (a Latin hypercube over --sample, each with a camera of its own "
        "seed) and a second line says whether it holds: 'feasible closed loop' (exit 0) when "
        "every one stays within the tolerance and keeps every constraint and the tail's "
        "limits, 'infeasible closed loop' (exit 1) otherwise, with the fraction, its 95 %% "
        "confidence and the worst case; --workers / --scheduler run its cases too")
    cl.add_argument("--closed-loop", action="store_true", help="the closed-loop verdict too")
    cl.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI",
                    help="a true fish parameter's range (repeat for several; default "
                         + ", ".join(f"fish.{k} within ±{f * 100:.0f} %% of the plan's"
                                     for k, f in DEFAULT_UNCERTAINTY.items()) + ")")
    cl.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                    help=f"true fish (default {DEFAULT_SAMPLES})")
    _add_camera(cl)
    _add_controller(cl)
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
    p.add_argument("--format", action="append", metavar="FORMATS",
                   help="file formats, comma-separated or the flag repeated: " +
                        ", ".join(SERVO_FORMATS) + " (default csv)")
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
    _add_plain(p)
    _add_camera(p)
    _add_controller(p)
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
    p.add_argument("--camera-from", metavar="HOST[:PORT]", default=None, help="take the "
                   "camera's datagrams only from this sender (default: the sender of the first "
                   "well-formed measurement); the others are refused and counted")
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
