"""fishocp benchmark: the tool against what a user would write instead, side by side.

Run from the repository root (after the README's install; rockit from the bench extra):

    .venv/bin/pip install -e '.[bench]'
    .venv/bin/python benchmarks/run.py            # writes results/benchmarks.md

Every comparison is made in one run on one machine, so the ratios are what to read (absolute
times on shared 2-core machines vary by tens of percent from run to run).

1. **NLP** of ``circle.yaml`` at horizons of 10, 20 and 40 s (one grid at the problem's
   ``method.intervals_per_s``, no refinement): the tool (fishocp.transcribe.ocp: one interval Function
   mapped over the grid, scaled variables, the tool's path-following guess, its Ipopt
   options) against a baseline written the straightforward way: CasADi ``Opti``, the same
   model Functions, the same grid and collocation matrices, the equations added in Python
   loops, Ipopt's defaults, started from the desired positions with everything else zero.
   Build time (NLP and solver), solve time, Ipopt iterations, time per iteration; and the
   optimal deviation cost of both, which must agree when both converge (the same NLP).
   Optionally (``--jit``) the tool's 10 s NLP with CasADi's JIT (C code compiled with gcc -O1).
2. **Direct simulation** of the 60 s Fig. 3 run: fishocp.simulate (CVODES through CasADi,
   RHS as a compiled SX graph) against ``scipy.integrate.solve_ivp`` (DOP853) of the same
   equations (the model's CasADi Function called from Python), both measured against a
   reference at tight tolerances; solve_ivp's rtol is tightened until it is at least as
   accurate as the tool.
3. **Whole commands**, fresh processes as a user runs them (wall time and the peak memory of
   the process tree): ``fishocp check`` and ``solve`` of the 10 s tracked path
   (problems/tracked.yaml) against the Opti collocation of the same fish (baseline_free_tail);
   ``fishocp check`` of the straight line at 40, 320 and 600 s, with rockit (multiple
   shooting, fatrop and Ipopt) on the same fish, grid and cost; ``fishocp check`` of
   problems/figure_eight.yaml against the shipped result; and ``check``/``solve`` of
   circle.yaml.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402

from fishocp.transcribe import guess as G  # noqa: E402
from fishocp.model.fish import FishModel  # noqa: E402
from fishocp.transcribe.ocp import SIN_PARAMS, Transcription
from fishocp.transcribe.ocpproblem import BOX_FACTOR  # noqa: F401
from fishocp.transcribe.nlp import IPOPT_SUCCESS, build_solver, solve_nlp  # noqa: F401
from fishocp.model.params import FishParams  # noqa: E402
from fishocp.spec.problem import FREE, load_problem  # noqa: E402
from fishocp.sim.simulate import simulate  # noqa: E402
from fishocp.search.pipeline import build_ocp, grid_for  # noqa: E402
from fishocp.model.tail import Sinusoid  # noqa: E402

FIG3 = Sinusoid(math.radians(-9.5), math.radians(15.5), 1.0)   # the paper's Fig. 3 law


# ============================================================================ 1. the NLP
def circle_ocp(problem_file: Path, horizon: float):
    """The NLP of the problem's circle over ``horizon`` [s], the fish already swimming (the
    NLP's scaling is the question, not the run-up: problems/circle.yaml starts from rest)."""
    problem = load_problem(problem_file)
    problem = dataclasses.replace(problem, horizon_s=horizon, initial_state="free", runup=0.0)
    ocp = build_ocp(problem)
    return problem, ocp, grid_for(ocp, problem.method)


def tool_nlp(ocp, grid, casadi_options=None) -> dict:
    t0 = time.perf_counter()
    tr = Transcription(ocp, grid)
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:      # CasADi's JIT writes its C files to "."
        os.chdir(tmp)
        try:
            solver = build_solver(tr, casadi_options=casadi_options)
        finally:
            os.chdir(here)
    build = time.perf_counter() - t0
    sol = solve_nlp(tr, G.path_following_guess(tr), solver=solver)
    return {"build_s": build, "solve_s": sol.time_s, "iterations": sol.iterations,
            "status": sol.status, "success": sol.success, "cost": sol.cost_deviation,
            "variables": tr.nw}


def _opti_point(opti, ocp, x, xp, th, thdd, t, weight):
    """The baselines' equations at one collocation point, added one by one as one writes
    them first: (16), ψ̇ = ω_z, (17), (18), (26); returns the point's share of the deviation
    cost (quadrature ``weight`` [s], scored from t = 0 on)."""
    m = ocp.model
    vel, acc = x[3:6], xp[3:6]
    g = m.g(vel, acc)
    opti.subject_to(xp[0] == ca.cos(x[2]) * x[3] - ca.sin(x[2]) * x[4])
    opti.subject_to(xp[1] == ca.sin(x[2]) * x[3] + ca.cos(x[2]) * x[4])
    opti.subject_to(xp[2] == x[5])
    opti.subject_to(g[0] == thdd * ca.sin(th))
    opti.subject_to(g[1] == thdd * ca.cos(th))
    opti.subject_to(m.residual_26(vel, acc, thdd) == 0)
    if t < 0:
        return 0
    ref = ocp.path(np.array([t]))
    return weight * ((x[0] - ref.X[0]) ** 2 + (x[1] - ref.Y[0]) ** 2) / (
        ocp.tolerance ** 2 * ocp.horizon)


def _opti_collocation(opti, ocp, X, cl, N: int, tail):
    """The baselines' collocation loop over ``N`` intervals of the states ``X`` (rows: the
    body state, then any tail states): at every collocation point the equations of
    :func:`_opti_point` with the tail's (θ, θ̈) = ``tail(k, j, t, x, xdot)``, and the
    continuity of each interval's polynomial; returns the deviation cost."""
    d = len(cl.tau) - 1
    t0 = -ocp.lead_in
    h = (ocp.horizon - t0) / N
    cost = 0
    for k in range(N):
        for j in range(1, d + 1):
            tj = t0 + (k + cl.tau[j]) * h
            xp = sum(cl.C[r, j] * X[:, k * (d + 1) + r] for r in range(d + 1)) / h
            x = X[:, k * (d + 1) + j]
            th, thdd = tail(k, j, tj, x, xp)
            cost += _opti_point(opti, ocp, x, xp, th, thdd, tj, cl.B[j] * h)
        opti.subject_to(X[:, (k + 1) * (d + 1)] ==
                        sum(cl.D[r] * X[:, k * (d + 1) + r] for r in range(d + 1)))
    return cost


def _solve_opti(opti, cost, t_build: float) -> dict:
    """Solve a baseline with Ipopt's defaults; its build time counts from ``t_build``."""
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
    build = time.perf_counter() - t_build
    t_solve = time.perf_counter()
    try:
        sol = opti.solve()
        stats, cost_v = sol.stats(), float(sol.value(cost))
    except RuntimeError:
        stats = opti.stats()
        cost_v = float(opti.debug.value(cost))
    solve = time.perf_counter() - t_solve
    status = stats.get("return_status", "unknown")
    return {"build_s": build, "solve_s": solve, "iterations": int(stats.get("iter_count", 0)),
            "status": status, "success": status in IPOPT_SUCCESS, "cost": cost_v,
            "variables": int(opti.nx)}


def baseline_nlp(ocp, grid) -> dict:
    """The straightforward formulation: Opti, Python loops, Ipopt defaults, naive guess."""
    t_build = time.perf_counter()
    cl = grid.colloc
    N, d = grid.intervals, grid.degree
    t0 = -ocp.lead_in
    h = (ocp.horizon - t0) / N
    opti = ca.Opti()
    X = opti.variable(6, N * (d + 1) + 1)
    p = opti.variable(4)
    law = ocp.law
    for i, name in enumerate(SIN_PARAMS):            # fixed parameters are fixed
        v = getattr(law, name)
        if v != FREE:
            opti.subject_to(p[i] == v)
    def tail(k, j, tj, x, xp):
        th, _, thdd = Sinusoid.expr(tj, p[0], p[1], p[2], p[3])
        return th, thdd
    cost = _opti_collocation(opti, ocp, X, cl, N, tail)
    opti.subject_to(opti.bounded(ocp.stall[0], p[0] - p[1], ocp.stall[1]))
    opti.subject_to(opti.bounded(ocp.stall[0], p[0] + p[1], ocp.stall[1]))
    opti.subject_to(p[1] >= 0)
    if ocp.max_rate is not None:
        opti.subject_to(p[1] * 2 * math.pi * p[2] <= ocp.max_rate)
    if ocp.forward_only:
        opti.subject_to(X[3, :] >= 0)
    env = ocp.swim_envelope                # the same velocity box and lead-in start as the tool
    for i in range(3):
        opti.subject_to(opti.bounded(-BOX_FACTOR * env[i], X[3 + i, :], BOX_FACTOR * env[i]))
        opti.subject_to(opti.bounded(-env[i], X[3 + i, 0], env[i]))
    opti.minimize(cost)
    t_pts = np.concatenate([t0 + (k + cl.tau) * h for k in range(N)] + [[ocp.horizon]])
    ref = ocp.path(np.maximum(t_pts, 0.0))
    opti.set_initial(X[0, :], ref.X)
    opti.set_initial(X[1, :], ref.Y)
    return _solve_opti(opti, cost, t_build)


def baseline_free_tail(ocp, intervals: int, degree: int = 3, tail_guess: float = 0.0) -> dict:
    """The straightforward Opti collocation of a free-tail problem (the tracked path's): body
    states and the tail (θ, θ̇) collocated on ``intervals`` Legendre intervals of the given
    degree, θ̈ a control at each collocation point, the same model Functions, (16)-(18) and
    (26) at every collocation point, the stall bounds on θ and the rate limit on θ̇ at every
    point, the tool's deviation cost; Ipopt's defaults; started from the desired positions
    with the tail at ``tail_guess`` [rad] and everything else zero (for the tracked Fig. 3
    path: its offset, -9.5 deg; with a zero tail guess Ipopt ends in Restoration_Failed)."""
    from fishocp.transcribe.collocation import Collocation

    t_build = time.perf_counter()
    cl = Collocation(degree, "legendre")
    N, d = intervals, degree
    t0 = -ocp.lead_in
    h = (ocp.horizon - t0) / N
    opti = ca.Opti()
    X = opti.variable(8, N * (d + 1) + 1)          # body state, θ, θ̇
    U = opti.variable(d, N)                        # θ̈ at each collocation point
    def tail(k, j, tj, x, xp):
        opti.subject_to(xp[6] == x[7])
        opti.subject_to(xp[7] == U[j - 1, k])
        return x[6], U[j - 1, k]
    cost = _opti_collocation(opti, ocp, X, cl, N, tail)
    opti.subject_to(opti.bounded(ocp.stall[0], X[6, :], ocp.stall[1]))
    if ocp.max_rate is not None:
        opti.subject_to(opti.bounded(-ocp.max_rate, X[7, :], ocp.max_rate))
    if ocp.forward_only:
        opti.subject_to(X[3, :] >= 0)
    init = ocp.initial
    if isinstance(init, str) and init == "rest":
        opti.subject_to(X[:6, 0] == 0)
    elif not isinstance(init, str):
        opti.subject_to(X[:6, 0] == np.asarray(init, float))
    opti.minimize(cost)
    t_pts = np.concatenate([t0 + (k + cl.tau) * h for k in range(N)] + [[ocp.horizon]])
    ref = ocp.path(np.maximum(t_pts, 0.0))
    opti.set_initial(X[0, :], ref.X)
    opti.set_initial(X[1, :], ref.Y)
    opti.set_initial(X[6, :], tail_guess)
    return _solve_opti(opti, cost, t_build)


def rockit_line(ocp, intervals: int, solver: str = "fatrop") -> dict:
    """What a user would write instead for a long horizon: rockit (package rockit-meco) with
    its fastest method for a long grid, multiple shooting (one RK4 step per interval) solved
    by fatrop (CasADi's structure-exploiting interior point, stage-wise Riccati, O(N) per
    iteration; rockit orders the variables stage by stage and CasADi detects the structure).
    The same fish (FishModel.f, eqs (13)-(16)), the same grid (``intervals`` over the lead-in
    and the horizon), the same deviation cost (integrated, from t = 0 on, in tolerance²
    units, per second of horizon), the same limits and initial-state box; the sinusoid's
    offset, amplitude and phase are constant states (so that the problem stays stage-wise,
    as fatrop needs); started like the baseline (desired positions, a sinusoid of 10 deg).
    Only for the sinusoid law on a straight line (the long-horizon benchmark)."""
    import rockit

    m = ocp.model
    lo, hi = ocp.stall
    t0, T = -ocp.lead_in, ocp.horizon + ocp.lead_in
    path = ocp.path
    rk = rockit.Ocp(t0=t0, T=T)
    xs = [rk.state() for _ in range(6)]
    x = ca.vertcat(*xs)
    th0, A, phi = rk.state(), rk.state(), rk.state()
    f = ocp.law.frequency
    w = 2 * math.pi * f
    th = th0 + A * ca.sin(w * rk.t + phi)
    thdd = -A * w ** 2 * ca.sin(w * rk.t + phi)
    xdot = m.f(x, th, thdd)
    for i, v in enumerate(xs):
        rk.set_der(v, xdot[i])
    for v in (th0, A, phi):
        rk.set_der(v, 0)
    p0 = path(np.array([0.0]))
    heading = math.atan2(p0.Y_dot[0], p0.X_dot[0])
    speed = math.hypot(p0.X_dot[0], p0.Y_dot[0])
    Xr = p0.X[0] + speed * math.cos(heading) * rk.t        # the straight line at its speed
    Yr = p0.Y[0] + speed * math.sin(heading) * rk.t
    scored = ca.if_else(rk.t >= 0, 1, 0)
    e2 = ((x[0] - Xr) ** 2 + (x[1] - Yr) ** 2) / ocp.tolerance ** 2
    rk.add_objective(rk.integral(scored * e2) / ocp.horizon)
    env = ocp.swim_envelope
    for i in range(3):
        rk.subject_to(-BOX_FACTOR * env[i] <= (x[3 + i] <= BOX_FACTOR * env[i]))
        rk.subject_to(-env[i] <= (rk.at_t0(x[3 + i]) <= env[i]))
    if ocp.forward_only:
        rk.subject_to(x[3] >= 0)
    rk.subject_to(lo <= (th0 - A <= hi))
    rk.subject_to(lo <= (th0 + A <= hi))
    rk.subject_to(A >= 0)
    if ocp.max_rate is not None:
        rk.subject_to(A * w <= ocp.max_rate)
    rk.method(rockit.MultipleShooting(N=intervals, intg="rk"))
    opts = {"expand": True, "print_time": False}
    if solver == "fatrop":
        opts.update(structure_detection="auto", fatrop={"print_level": 0})
    else:
        opts.update(ipopt={"print_level": 0, "sb": "yes"})
    t_build = time.perf_counter()
    rk.solver(solver, opts)
    # the guess (desired positions, A = 10 deg) set on the transcribed variables: rockit's
    # own set_initial hashes every variable per grid point (O(N^2): 55 s of a 40 s
    # problem's 56)
    _, Xv = rk.sample(xs[0], grid="control")
    _, Yv = rk.sample(xs[1], grid="control")
    ref = path(np.maximum(np.linspace(t0, t0 + T, intervals + 1), 0.0))   # the uniform grid
    opti = rk._method.opti
    ca.Opti.set_initial(opti, Xv, ref.X)
    ca.Opti.set_initial(opti, Yv, ref.Y)
    _, Av = rk.sample(A, grid="control")
    ca.Opti.set_initial(opti, Av, np.full(intervals + 1, math.radians(10)))
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:     # in case a plugin writes files to "."
        os.chdir(tmp)
        try:
            t_solve = time.perf_counter()
            error = None
            try:
                sol = rk.solve()
                stats = sol.stats
                cost = float(sol.value(rk.objective))
            except RuntimeError as exc:
                stats = rk.stats if isinstance(getattr(rk, "stats", None), dict) else {}
                cost = math.nan
                error = str(exc).strip().splitlines()[-1][:120] if str(exc).strip() else "error"
            solve = time.perf_counter() - t_solve
        finally:
            os.chdir(here)
    status = stats.get("return_status", "unknown")
    if solver == "fatrop":                  # fatrop returns a number: 0 is success
        status = "success" if str(status) == "0" else f"fatrop status {status}"
    if error:
        status = f"failed: {error}"
    return {"build_s": t_solve - t_build, "solve_s": solve,
            "iterations": int(stats.get("iter_count", 0)), "status": status,
            "success": bool(stats.get("success", False)), "cost": cost, "solver": solver}


# ============================================================================ 2. simulation
def simulation(seconds: float) -> dict:
    model = FishModel(FishParams())
    t = np.linspace(0.0, seconds, int(round(seconds * 100)) + 1)
    x0 = np.zeros(6)
    ref = simulate(model, FIG3, x0, t, rtol=1e-13, atol=1e-15)
    t1 = time.perf_counter()
    tool = simulate(model, FIG3, x0, t)
    tool_s = time.perf_counter() - t1
    err_tool = float(np.max(np.hypot(*(tool.x[:, :2] - ref.x[:, :2]).T)))

    from scipy.integrate import solve_ivp
    f = model.f

    def rhs(tt, x):
        return np.array(f(x, FIG3.theta(tt), FIG3.theta_ddot(tt))).ravel()

    rows = []
    for rtol in (1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
        t1 = time.perf_counter()
        r = solve_ivp(rhs, (t[0], t[-1]), x0, method="DOP853", t_eval=t, rtol=rtol,
                      atol=rtol * 1e-2)
        el = time.perf_counter() - t1
        err = float(np.max(np.hypot(*(r.y[:2].T - ref.x[:, :2]).T)))
        rows.append({"rtol": rtol, "time_s": el, "error_m": err, "nfev": int(r.nfev)})
        if err <= err_tool:
            break
    match = rows[-1]
    return {"seconds": seconds, "tool_s": tool_s, "tool_error_m": err_tool,
            "scipy": rows, "scipy_match": match, "same_accuracy": match["error_m"] <= err_tool,
            "ratio": match["time_s"] / tool_s}


# ============================================================================ 3. CLI
#: runs one command and reports its wall time and the peak resident memory of its process
#: tree.  A launcher of its own, because a child's ru_maxrss starts at what its parent held
#: when it forked (exec keeps the old high-water mark): children of this benchmark process
#: would all report its own ~300 MB.
LAUNCHER = """
import json, os, subprocess, sys, time
t = time.perf_counter()
p = subprocess.Popen(sys.argv[2:], stdout=open(sys.argv[1] + ".out", "w"),
                     stderr=open(sys.argv[1] + ".err", "w"))
_, status, usage = os.wait4(p.pid, 0)
json.dump({"time_s": time.perf_counter() - t, "rss_mb": usage.ru_maxrss / 1024,
           "exit": os.waitstatus_to_exitcode(status)}, open(sys.argv[1], "w"))
"""


def run_command(args, cwd=ROOT) -> dict:
    """One fishocp command in a fresh process, as a user runs it: wall time [s], peak
    resident memory [MB] of its process tree (the supervised solve included), exit code,
    the verdict and the largest deviation [m] its verdict line states."""
    import json
    import re

    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "run.json"
        subprocess.run([sys.executable, "-c", LAUNCHER, str(rec), sys.executable, "-m",
                        "fishocp", *map(str, args)], cwd=cwd, check=True)
        r = json.loads(rec.read_text())
        out = Path(str(rec) + ".out").read_text()
        err = Path(str(rec) + ".err").read_text()
    m = re.search(r": (feasible|infeasible|undecided): max deviation ([0-9.eE+-]+) m", out)
    m2 = re.search(r": (feasible|infeasible|undecided)\b", out)
    return {**r, "verdict": (m or m2).group(1) if (m or m2) else None,
            "max_deviation_m": float(m.group(2)) if m else None,
            "line": out.strip().splitlines()[0] if out.strip() else err.strip()[-300:]}


def cli(problem_file: Path) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        out["check"] = run_command(["check", problem_file])
        out["solve"] = run_command(["solve", problem_file, "--out", Path(tmp) / "solve"])
    return out


def with_horizon(problem_file: Path, horizon: float, folder: Path) -> Path:
    """A copy of a problem file (without file references) with another horizon_s."""
    import yaml

    doc = yaml.safe_load(problem_file.read_text())
    doc["horizon_s"] = horizon
    doc["name"] = f"{doc.get('name', problem_file.stem)}_{horizon:g}s"
    f = folder / f"{problem_file.stem}_{horizon:g}s.yaml"
    f.write_text(yaml.safe_dump(doc, sort_keys=False))
    return f


def commands(args) -> dict:
    """The issue's bars, whole processes side by side: the tracked path against its Opti
    baseline, the long line at two horizons (and rockit on it), the figure-eight."""
    res = {"tracked_intervals": args.tracked_intervals}
    tracked = ROOT / "problems" / "tracked.yaml"
    print("tracked path: baseline ...", file=sys.stderr, flush=True)
    ocp = build_ocp(load_problem(tracked))
    res["tracked_baseline"] = baseline_free_tail(ocp, args.tracked_intervals,
                                                 tail_guess=FIG3.offset)
    with tempfile.TemporaryDirectory() as tmp:
        print("tracked path: fishocp check, solve ...", file=sys.stderr, flush=True)
        res["tracked_check"] = run_command(["check", tracked])
        res["tracked_solve"] = run_command(["solve", tracked, "--out", Path(tmp) / "tracked"])
        res["long"] = []
        for H in args.long_horizons:
            print(f"line {H:g} s: fishocp check ...", file=sys.stderr, flush=True)
            f = with_horizon(ROOT / "problems" / "line.yaml", H, Path(tmp))
            row = {"horizon": H, **run_command(["check", f])}
            pr = load_problem(f)
            ocp_l = build_ocp(pr)
            row["intervals"] = grid_for(ocp_l, pr.method).intervals
            if args.rockit and H in args.rockit_horizons:
                for solver in ("fatrop", "ipopt"):
                    print(f"line {H:g} s: rockit + {solver} ...", file=sys.stderr, flush=True)
                    row[f"rockit_{solver}"] = _isolated(rockit_line, ocp_l, row["intervals"],
                                                        solver)
            res["long"].append(row)
        if args.figure_eight:
            print("figure_eight: fishocp check ...", file=sys.stderr, flush=True)
            res["figure_eight"] = run_command(["check", ROOT / "problems" / "figure_eight.yaml"])
    return res


def _isolated(fn, *args) -> dict:
    """``fn(*args)`` in a forked process (its memory and any crash stay there), with the
    process's peak resident memory [MB]."""
    import pickle
    import resource

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            out = fn(*args)
        except Exception as exc:              # noqa: BLE001 - reported as the row's status
            out = {"status": f"error: {exc}"[:200], "success": False}
        out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        with os.fdopen(w, "wb") as fh:
            pickle.dump(out, fh)
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        data = fh.read()
    os.waitpid(pid, 0)
    return pickle.loads(data) if data else {"status": "crashed", "success": False}


# ============================================================================ report
def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs ({cpu}); "
            f"Python {platform.python_version()}, casadi {ca.__version__}, numpy "
            f"{np.__version__}, scipy {scipy.__version__}")


def _mm(v):
    return None if v is None else 1e3 * v


def fmt(v, spec=".3g"):
    return "-" if v is None else format(v, spec)


def report(res: dict, command: str) -> str:
    L = ["# fishocp benchmarks", "",
         f"Command: `{command}`  ", f"Machine: {res['machine']}  ",
         f"Date: {res['date']}", "",
         "Ratios are from this one run; absolute times on shared machines vary.", "",
         "## NLP: circle.yaml-like problems (sinusoid law, offset/amplitude/phase free, "
         "initial state free)", "",
         "| horizon [s] | formulation | variables | build [s] | solve [s] | iterations | "
         "time/iteration [ms] | Ipopt status | deviation cost |",
         "|---|---|---|---|---|---|---|---|---|"]
    for row in res["nlp"]:
        for name in ("tool", "baseline", "tool_jit"):
            r = row.get(name)
            if r is None:
                continue
            per = 1000 * r["solve_s"] / max(r["iterations"], 1)
            L.append(f"| {row['horizon']:g} | {name.replace('_', ' + ')} | {r['variables']} | "
                     f"{r['build_s']:.2f} | {r['solve_s']:.2f} | {r['iterations']} | {per:.1f} | "
                     f"{r['status']} | {r['cost']:.6g} |")
    L += ["", "| ratio | value | target |", "|---|---|---|"]
    for k, v in res["ratios"].items():
        L.append(f"| {k} | {fmt(v[0])} | {v[1]} |")
    s = res.get("sim")
    if s:
        m = s["scipy_match"]
        L += ["", f"## Direct simulation: Fig. 3 law, {s['seconds']:g} s from rest", "",
              "| integrator | rtol | time [s] | max position error vs reference [m] |",
              "|---|---|---|---|",
              f"| fishocp (CVODES BDF via CasADi) | 1e-10 | {s['tool_s']:.3f} | "
              f"{s['tool_error_m']:.2e} |"]
        for r in s["scipy"]:
            L.append(f"| scipy solve_ivp DOP853 | {r['rtol']:.0e} | {r['time_s']:.3f} | "
                     f"{r['error_m']:.2e} |")
        L += ["", f"Same accuracy: solve_ivp at rtol {m['rtol']:.0e} "
              f"({'as accurate' if s['same_accuracy'] else 'NOT as accurate even at the tightest'}"
              f"); speed ratio {s['ratio']:.1f}x (reference: CVODES at rtol 1e-13)."]
    cm = res.get("commands")
    if cm:
        b = cm["tracked_baseline"]
        L += ["", "## Whole commands (fresh processes, as a user runs them)", "",
              "Tracked path (problems/tracked.yaml: 10 s, 2001 rows t,X,Y, free tail, from rest) "
              "against the straightforward Opti collocation of the same fish "
              f"(benchmarks/run.py baseline_free_tail: N = {cm['tracked_intervals']}, degree 3, "
              f"{b['variables']} variables, the tail guessed at its offset)", "",
              "| what | wall [s] | peak memory [MB] | iterations | status / verdict |",
              "|---|---|---|---|---|",
              f"| Opti baseline, build | {b['build_s']:.2f} | - | - | - |",
              f"| Opti baseline, solve | {b['solve_s']:.2f} | - | {b['iterations']} | "
              f"{b['status']} |"]
        for k in ("check", "solve"):
            r = cm[f"tracked_{k}"]
            L.append(f"| fishocp {k} problems/tracked.yaml | {r['time_s']:.2f} | "
                     f"{r['rss_mb']:.0f} | - | {r['verdict']} (exit {r['exit']}) |")
        L += ["", "Long line (problems/line.yaml with horizon_s changed: sinusoid law, the fish "
              "already swimming); rockit: multiple shooting, RK4, the same grid, fish and cost "
              "(benchmarks/run.py rockit_line)", "",
              "| horizon [s] | intervals | what | wall [s] | peak memory [MB] | iterations | "
              "status / verdict | max deviation [mm] |", "|---|---|---|---|---|---|---|---|"]
        for row in cm["long"]:
            L.append(f"| {row['horizon']:g} | {row['intervals']} | fishocp check | "
                     f"{row['time_s']:.2f} | {row['rss_mb']:.0f} | - | {row['verdict']} "
                     f"(exit {row['exit']}) | {fmt(_mm(row['max_deviation_m']))} |")
            for solver in ("fatrop", "ipopt"):
                rk = row.get(f"rockit_{solver}")
                if rk:
                    wall = rk.get("build_s", 0) + rk.get("solve_s", 0)
                    L.append(f"| {row['horizon']:g} | {row['intervals']} | rockit + {solver} "
                             f"(build + solve) | {wall:.2f} | {rk.get('rss_mb', 0):.0f} | "
                             f"{rk.get('iterations', '-')} | {rk.get('status')} | - |")
        f8 = cm.get("figure_eight")
        if f8:
            L += ["", "| problem | command | wall [s] | peak memory [MB] | verdict | "
                  "max deviation [mm] |", "|---|---|---|---|---|---|",
                  f"| figure_eight.yaml | fishocp check | {f8['time_s']:.1f} | "
                  f"{f8['rss_mb']:.0f} | {f8['verdict']} (exit {f8['exit']}) | "
                  f"{fmt(_mm(f8['max_deviation_m']))} |"]
    c = res.get("cli")
    if c:
        L += ["", "## CLI end to end (fresh process, circle.yaml)", "",
              "| command | wall time [s] | exit code |", "|---|---|---|"]
        for k, v in c.items():
            L.append(f"| fishocp {k} problems/circle.yaml | {v['time_s']:.2f} | {v['exit']} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", type=Path, default=ROOT / "problems" / "circle.yaml")
    ap.add_argument("--horizons", type=float, nargs="+", default=[10.0, 20.0, 40.0])
    ap.add_argument("--sim-seconds", type=float, default=60.0)
    ap.add_argument("--no-baseline", action="store_true", help="skip the Opti baseline")
    ap.add_argument("--no-cli", action="store_true",
                    help="skip every whole-process timing (the commands and the CLI)")
    ap.add_argument("--tracked-intervals", type=int, default=200,
                    help="the tracked path's Opti baseline grid (degree 3)")
    ap.add_argument("--long-horizons", type=float, nargs="+", default=[40.0, 320.0, 600.0],
                    help="horizons [s] of the long line's `fishocp check` (the first two "
                         "make the linear-cost ratio; 600: a 10-minute experiment)")
    ap.add_argument("--rockit-horizons", type=float, nargs="*", default=[40.0, 320.0],
                    help="of those, where rockit (rockit-meco) is timed too")
    ap.add_argument("--no-rockit", dest="rockit", action="store_false")
    ap.add_argument("--no-figure-eight", dest="figure_eight", action="store_false")
    ap.add_argument("--jit", action="store_true",
                    help="also time the tool's first NLP with CasADi's JIT (gcc -O1); slow: "
                         "the 10 s NLP is 18 MB of C, compiled for over 3 minutes")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks.md")
    args = ap.parse_args(argv)
    res = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "nlp": []}
    for H in args.horizons:
        _, ocp, grid = circle_ocp(args.problem, H)
        row = {"horizon": H, "intervals": grid.intervals}
        print(f"horizon {H:g} s: tool ...", file=sys.stderr, flush=True)
        row["tool"] = tool_nlp(ocp, grid)
        if not args.no_baseline:
            print(f"horizon {H:g} s: baseline ...", file=sys.stderr, flush=True)
            row["baseline"] = baseline_nlp(ocp, grid)
        if args.jit and H == args.horizons[0]:
            print(f"horizon {H:g} s: tool + jit ...", file=sys.stderr, flush=True)
            row["tool_jit"] = tool_nlp(ocp, grid, {"jit": True, "compiler": "shell",
                                                   "jit_options": {"flags": ["-O1"]}})
        res["nlp"].append(row)
    res["ratios"] = ratios(res["nlp"])
    if args.sim_seconds > 0:
        print("simulation ...", file=sys.stderr, flush=True)
        res["sim"] = simulation(args.sim_seconds)
        res["ratios"]["simulation: solve_ivp time / tool time (same accuracy)"] = (
            res["sim"]["ratio"] if res["sim"]["same_accuracy"] else None, ">= 30")
    if not args.no_cli:
        if args.rockit:
            try:
                import rockit  # noqa: F401
            except ImportError:
                print("rockit (rockit-meco) is not installed: not timed", file=sys.stderr)
                args.rockit = False
        res["commands"] = commands(args)
        res["ratios"].update(command_ratios(res["commands"]))
        print("CLI ...", file=sys.stderr, flush=True)
        res["cli"] = cli(args.problem)
    text = report(res, "python benchmarks/run.py " + " ".join(argv if argv is not None
                                                                else sys.argv[1:]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, args.out)
    print(text)
    return 0


FIG8_SHIPPED = ROOT / "results" / "figure_eight" / "summary.json"


def command_ratios(c: dict) -> dict:
    """(value, target) of the issue's whole-process bars."""
    out = {}
    b = c["tracked_baseline"]
    for k, bar in (("check", ">= 10"), ("solve", ">= 4")):
        r = c[f"tracked_{k}"]
        ok = b["success"] and r["exit"] == 0
        out[f"tracked 10 s: baseline solve / fishocp {k} (whole process)"] = (
            b["solve_s"] / r["time_s"] if ok else None, bar)
    long = c["long"]
    if len(long) >= 2:
        a, z = long[0], long[1]
        ok = a["exit"] == 0 and z["exit"] == 0
        out[f"line check {z['horizon']:g} s / {a['horizon']:g} s (x{z['horizon'] / a['horizon']:g} "
            "horizon)"] = (z["time_s"] / a["time_s"] if ok else None, "<= 10")
        out[f"line check {z['horizon']:g} s peak memory [MB]"] = (z["rss_mb"], "<= 1000")
    f8 = c.get("figure_eight")
    if f8:
        out["figure_eight check wall [s]"] = (f8["time_s"], "<= 60")
        out["figure_eight check peak memory [MB]"] = (f8["rss_mb"], "<= 1500")
        if FIG8_SHIPPED.exists() and f8["max_deviation_m"] is not None:
            import json
            shipped = json.loads(FIG8_SHIPPED.read_text())
            out["figure_eight: |max deviation - shipped result's| [mm] (same verdict: "
                f"{'yes' if f8['verdict'] == shipped['status'] else 'NO'})"] = (
                1e3 * abs(f8["max_deviation_m"] - shipped["max_deviation_m"]),
                f"<= {1e3 * shipped['tolerance_m']:g} (tolerance)")
    return out


def ratios(nlp: list) -> dict:
    """(value, target) of each ratio the issue sets; None where a side did not converge."""
    out = {}
    first = nlp[0]
    b, t = first.get("baseline"), first["tool"]
    if b is not None:
        both = b["success"] and t["success"]
        out[f"NLP {first['horizon']:g} s: baseline solve / tool solve"] = (
            b["solve_s"] / t["solve_s"] if both else None, ">= 10")
        out[f"NLP {first['horizon']:g} s: baseline (build + solve) / tool (build + solve)"] = (
            (b["solve_s"] + b["build_s"]) / (t["solve_s"] + t["build_s"]) if both else None, "-")
    per = [r["tool"]["solve_s"] / max(r["tool"]["iterations"], 1) for r in nlp]
    for (r0, p0), (r1, p1) in zip(zip(nlp, per), zip(nlp[1:], per[1:])):
        doublings = math.log2(r1["horizon"] / r0["horizon"])
        out[f"tool time/iteration {r1['horizon']:g} s vs {r0['horizon']:g} s, per doubling"] = (
            (p1 / p0) ** (1 / doublings) if doublings > 0 else None, "<= 2.2")
        out[f"tool iterations {r1['horizon']:g} s / {r0['horizon']:g} s"] = (
            r1["tool"]["iterations"] / max(r0["tool"]["iterations"], 1), "~ 1")
    if "tool_jit" in first:
        j = first["tool_jit"]
        out["jit: tool solve / jit solve"] = (t["solve_s"] / j["solve_s"], "-")
        out["jit: compile (build) time / solve time saved"] = (
            (j["build_s"] - t["build_s"]) / max(t["solve_s"] - j["solve_s"], 1e-9), "< 1 pays off")
    return out


if __name__ == "__main__":
    sys.exit(main())
