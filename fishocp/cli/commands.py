"""The commands of the command line that run beside the solve: the browser app, the studies,
the closed loop, the live loop and the simulated tank."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from fishocp.cli.exits import EXIT_INFEASIBLE, EXIT_OK, EXIT_UNDECIDED
from fishocp.errors import ProblemError
from fishocp.io.folders import check_target


def _app(args) -> int:
    from fishocp.app.web import serve

    if not 0 <= args.port <= 65535:
        raise ProblemError(None, "--port", f"must be 0 ... 65535, got {args.port}")
    if args.problems is not None and not args.problems.is_dir():
        raise ProblemError(args.problems, "--problems", "not a folder")
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"fishocp: warning: serving on {args.host}: anyone who can reach this machine "
              "can run solves on it", file=sys.stderr)

    def ready(url):
        print(f"fishocp app: serving the planner on {url} (Ctrl-C to stop)", flush=True)

    from fishocp.runtime.interrupt import Interrupted

    try:
        serve(host=args.host, port=args.port, problems_dir=args.problems,
                  open_browser=not args.no_browser, ready=ready)
    except Interrupted as exc:           # Ctrl-C or SIGTERM: the way the server stops
        print(f"fishocp app: stopped ({exc}); its jobs ended, its temporary folder removed",
              file=sys.stderr)
        return exc.exit_code
    return EXIT_OK


def _study(args) -> int:
    """`fishocp sweep` and `fishocp robust` (fishocp.studies.core)."""
    from fishocp import api
    from fishocp.studies import core as studies
    from fishocp.studies.cluster import MAX_WORKERS
    from fishocp.runtime.interrupt import Interrupted

    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise ProblemError(None, "--workers", f"must be 1 ... {MAX_WORKERS}, got "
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


def closed_loop_options(args):
    """The camera and controller flags of `closed-loop` and `check --closed-loop`, checked
    before any work: the simulated camera (fishocp.control.camera.Camera)."""
    from fishocp.control.camera import Camera
    from fishocp.control.controller import Controller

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
    try:
        Controller.check_options(replan_hz=args.replan_hz, horizon_s=args.horizon_s)
    except ProblemError as exc:                 # the API's argument is the CLI's option
        raise ProblemError(None, "--" + exc.key.replace("_", "-"), exc.message) from None
    return Camera(rate_hz=args.camera_hz, latency_s=args.latency_s, noise_m=args.noise_m,
                  seed=args.seed)


def loop_plan(folder: Path, plain: bool) -> Path:
    """The result folder whose plan the closed loop, the live loop and tank-sim run: its
    ``tightened/`` plan (held inside for the closed loop, fishocp.search.tightened) where it
    has one, unless ``plain`` (:func:`say_loop_plan` says which, once the input is checked)."""
    from fishocp.results.records import TIGHTENED_DIR

    held = Path(folder) / TIGHTENED_DIR
    if plain or not (held / "summary.json").is_file():
        return Path(folder)
    return held


def loop_plan_note(plan_dir: Path) -> str | None:
    """What to say where :func:`loop_plan` chose a folder's tightened/ plan (None: not)."""
    from fishocp.results.records import TIGHTENED_DIR

    if plan_dir.name != TIGHTENED_DIR:
        return None
    return (f"running {plan_dir}, the plan held inside for the closed loop (--plain: the plan "
            "itself)")


def say_loop_plan(plan_dir: Path) -> None:
    """:func:`loop_plan_note` on stderr."""
    note = loop_plan_note(plan_dir)
    if note:
        print(f"fishocp: {note}", file=sys.stderr, flush=True)


def _closed_loop(args) -> int:
    """`fishocp closed-loop` (fishocp.control.closed_loop; with --sample, fishocp.studies.core)."""
    from fishocp import api
    from fishocp.control import closed_loop as control
    from fishocp.control.plant import true_fish
    from fishocp.control.record import write_closed_loop
    from fishocp.studies import core as studies
    from fishocp.studies.cluster import MAX_WORKERS
    from fishocp.runtime.interrupt import Interrupted

    camera = closed_loop_options(args)
    if args.fish and args.sample:
        raise ProblemError(None, "--sample", "give --fish KEY=VALUE (one true fish) or --sample "
                           "KEY=LO:HI (a study), not both")
    if (args.workers is not None or args.scheduler is not None) and not args.sample:
        raise ProblemError(None, "--workers" if args.workers is not None else "--scheduler",
                           "runs a study's cases (--sample); one closed loop runs here")
    figures = api.check_figures(args.figures)
    plan_dir = loop_plan(args.result_dir, args.plain)
    if args.sample:
        if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
            raise ProblemError(None, "--workers", f"must be 1 ... {MAX_WORKERS}, got "
                               f"{args.workers}")
        out = args.out or Path(f"{args.result_dir}-closed-loop-study")
        say_loop_plan(plan_dir)
        try:
            result = studies.closed_loop_study(
                plan_dir, sample=args.sample, samples=args.samples, seed=args.seed,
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
    result = api.load_result(plan_dir)
    true_fish(result.problem.fish, fish)          # bad keys before any work
    out = args.out or Path(f"{args.result_dir}-closed-loop")
    check_target(out, command="closed-loop")
    say_loop_plan(plan_dir)
    print(f"fishocp: closed loop of {plan_dir} over {result.plan_s:g} s "
          f"(re-plans at {args.replan_hz:g} Hz) ...", file=sys.stderr, flush=True)
    cl = control.closed_loop(result, fish=fish, camera=camera, replan_hz=args.replan_hz,
                             horizon_s=args.horizon_s)
    if cl.status == "failed":                   # nothing to score or write
        print(f"fishocp: {result.problem.name}: closed loop not scored: {cl.message}; nothing "
              f"written", file=sys.stderr)
        return EXIT_UNDECIDED
    write_closed_loop(cl, out, plots=not args.no_plots, figures=figures)
    med, p95 = cl.replan_time_s                   # this machine's (run.json, not the result)
    print(f"{result.problem.name}: {cl.message}; re-plans took {med * 1e3:.0f} ms "
          f"median, {p95 * 1e3:.0f} ms p95 here -> {out}")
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
    """`fishocp live` (fishocp.control.live)."""
    import time

    from fishocp import api
    from fishocp.control import live

    live.resolve_address(args.camera, "--camera")
    live.resolve_address(args.servo, "--servo")
    if args.camera_from is not None:
        live.parse_sender(args.camera_from)
    if not (math.isfinite(args.replan_hz) and args.replan_hz > 0):
        raise ProblemError(None, "--replan-hz", f"must be a number > 0, got {args.replan_hz:g}")
    plan_dir = loop_plan(args.result_dir, args.plain)
    result = api.load_result(plan_dir)
    if result.tail is None:
        raise ProblemError(plan_dir, "status", f"the plan is {result.status} without a "
                           "tail: nothing to run")
    out = args.out or Path(f"{args.result_dir}-live-{time.strftime('%Y%m%d-%H%M%S')}")
    r = live.run_live(result, camera=args.camera, servo=args.servo, out=out,
                      replan_hz=args.replan_hz, duration_s=args.duration_s,
                      latency_s=args.latency_s,
                      silence_s=live.SILENCE_S if args.silence_s is None else args.silence_s,
                      camera_from=args.camera_from, note=loop_plan_note(plan_dir))
    return r.exit_code


def _tank_sim(args) -> int:
    """`fishocp tank-sim` (fishocp.control.tanksim.TankSim)."""
    import numpy as np

    from fishocp import api
    from fishocp.control.camera import Camera
    from fishocp.control.plant import true_fish
    from fishocp.control import live, tanksim
    from fishocp.io.csvio import write_csv
    from fishocp.runtime.interrupt import Interrupted

    live.resolve_address(args.camera, "--camera")
    live.resolve_address(args.servo, "--servo")
    for key, v, lo in (("--camera-hz", args.camera_hz, 0), ("--latency-s", args.latency_s, -1),
                       ("--noise-m", args.noise_m, -1), ("--duration-s", args.duration_s, 0)):
        if not (math.isfinite(v) and (v > lo if lo == 0 else v >= 0)):
            raise ProblemError(None, key, f"must be a number {'>' if lo == 0 else '>='} 0, got "
                               f"{v:g}")
    plan_dir = loop_plan(args.result_dir, args.plain)
    result = api.load_result(plan_dir)
    fish = _fish_changes(args.fish)
    true_fish(result.problem.fish, fish)
    if args.out is not None:
        check_target(args.out, command="tank-sim")
    say_loop_plan(plan_dir)
    cam = Camera(rate_hz=args.camera_hz, latency_s=args.latency_s,
                         noise_m=args.noise_m, seed=args.seed)
    sim = tanksim.TankSim(result, camera=args.camera, servo=args.servo, fish=fish, cam=cam,
                       duration_s=args.duration_s)
    print(f"fishocp tank-sim: the fish at rest at the plan's pose; camera -> {args.camera}, "
          f"servo frames <- {args.servo}", file=sys.stderr, flush=True)
    code = EXIT_OK
    try:
        out = sim.run()
    except Interrupted as exc:
        out, code = {"truth": np.array(sim.truth), "stopped": False}, exc.exit_code
    how = ("stopped by fishocp" if out["stopped"] else "ended" if out.get("diverged_s") is None
           else f"ended: the true fish diverged at t = {out['diverged_s']:.3f} s")
    print(f"fishocp tank-sim: {how}; {len(sim.received)} datagrams of frames, "
          f"{sim.malformed} refused", file=sys.stderr, flush=True)
    if out.get("diverged_s") is not None and code == EXIT_OK:
        code = EXIT_UNDECIDED
    tr = out["truth"]
    if sim.grid0 is not None and len(tr):       # the truth on the plan's clock, scored
        tp = tr[:, 0] - sim.grid0
        Xd, Yd = result.scored_desired(tp, tr[:, 1], tr[:, 2])
        dev = np.hypot(tr[:, 1] - Xd, tr[:, 2] - Yd)
        if np.isfinite(dev).any():
            mx, tol = float(np.nanmax(dev)), result.problem.tolerance_m
            print(f"fishocp tank-sim: the true fish was at most {mx * 1e3:.3g} mm from the path "
                  f"({'within' if mx <= tol else 'outside'} the {tol * 1e3:g} mm tolerance), "
                  f"at its camera's exposures", file=sys.stderr, flush=True)
    if args.out is not None and len(out["truth"]):
        from fishocp.io.folders import staged_dir

        with staged_dir(args.out, command="tank-sim") as tmp:
            tr = out["truth"]
            write_csv(tmp / "truth.csv", ["t", "X", "Y", "psi"], [tr[:, i] for i in range(4)])
    return code
