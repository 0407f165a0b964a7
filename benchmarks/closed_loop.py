"""fishocp's re-planner beside do-mpc's MPC, in the same closed loop (issue "Closed loop").

Run from the repository root (do-mpc from the bench extra):

    .venv/bin/pip install -e '.[bench]'
    .venv/bin/python benchmarks/closed_loop.py        # writes results/benchmark_closed_loop.md
    .venv/bin/python benchmarks/closed_loop.py --only fishocp --seeds 0   # one, as a process

Both controllers close the loop of the same plan (``results/circle``, the README's main job:
the paper's circle from rest, model C_D 2.44) on the paper's fish (C_D 2.074), seen by the same
camera (30 Hz, 0.1 s latency, 1 mm noise, the same seed), re-planning at 2 Hz over a 3 s
horizon with 0.1 s steps, from the same estimate (fishocp's EKF, which learns C_D, C_L, K_D and
three accelerations; both re-plans use the model with those errors), inside the same limits
(stall, rate) and with the same deadline.  Only the re-plan differs:

* **fishocp** (:class:`fishocp.control.controller.Controller`): the plan's tail corrected by a bias and a
  gain (C² B-splines, 0.2 s breakpoints, 2 × 13 free coefficients), single shooting with RK4,
  at most three Gauss-Newton steps with qpOASES QPs, warm-started from the running
  correction;
* **do-mpc** (``do_mpc.controller.MPC``, the way its examples build a tracking MPC): the
  model's states with θ and θ̇, the input θ̈ piecewise constant per 0.1 s step, orthogonal
  collocation (its default), the same tracking cost (position and heading against the plan's
  motion, weighted as fishocp's, and the terminal velocities), a small penalty on the input's
  change, IPOPT warm-started from its last solution by do-mpc, stopped at the deadline
  (``max_cpu_time``).

A third row, do-mpc without a deadline (not real time: IPOPT runs to its end and every re-plan
is sent), separates what its formulation tracks from what the deadline costs it.

Each controller runs the same camera seeds (``--seeds``, default 0 to 5).  The ratio of the
re-plan times (the median over every re-plan of every seed, one run, one machine, measured side
by side) is what to read; the tracking errors come from the same simulated fish and noise.
"""
from __future__ import annotations

import argparse
import math
import platform
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

from fishocp.control.closed_loop import NX, closed_loop
from fishocp.control.controller import Controller
from fishocp.control.camera import Camera, Command  # noqa: F401
from fishocp.control.defaults import HEADING_ARM_M, TERMINAL_S  # noqa: F401


class DoMpcController(Controller):
    """fishocp's closed loop with do-mpc's MPC as the re-plan (module docstring): the
    estimator, the frame buffer, the deadline and the counts are the base class's."""

    #: do-mpc's penalty on the change of θ̈ between steps (its rterm), in tolerance² units
    RTERM = 1e-6

    def __init__(self, result, **kw):
        super().__init__(result, **kw)
        self._build_dompc()

    def _build_dompc(self):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc

        n, h = self.n_steps, self.step_s
        model = do_mpc.model.Model("continuous", "SX")
        x = model.set_variable("_x", "x", shape=(NX, 1))
        th = model.set_variable("_x", "th")
        thd = model.set_variable("_x", "thd")
        u = model.set_variable("_u", "thdd")
        ref = model.set_variable("_tvp", "ref", shape=(3, 1))
        wt = model.set_variable("_tvp", "wt")
        term = model.set_variable("_tvp", "term", shape=(3, 1))
        e = model.set_variable("_tvp", "e", shape=(self._ne, 1))
        na = self._na
        nominal = ca.DM([getattr(self.fish, k) for k in self.adapt])
        f = self.model.f_with(self.adapt)
        xdot = f(x, th, u, nominal * (1 + e[:na])) + ca.vertcat(ca.DM.zeros(3), e[na:])
        model.set_rhs("x", xdot)
        model.set_rhs("th", thd)
        model.set_rhs("thd", u)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = n
        mpc.settings.t_step = h
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0,
                                    "ipopt.max_cpu_time": self.budget_s}
        sc2 = wt / (self.tolerance ** 2 * n)
        lterm = sc2 * ((x[0] - ref[0]) ** 2 + (x[1] - ref[1]) ** 2 +
                       (HEADING_ARM_M * (x[2] - ref[2])) ** 2)
        st = (TERMINAL_S / self.tolerance) ** 2 * wt
        mterm = st * ((x[3] - term[0]) ** 2 + (x[4] - term[1]) ** 2 +
                      (HEADING_ARM_M * (x[5] - term[2])) ** 2)
        mpc.set_objective(lterm=lterm, mterm=mterm)
        mpc.set_rterm(thdd=self.RTERM)
        mpc.bounds["lower", "_x", "th"], mpc.bounds["upper", "_x", "th"] = self.stall
        if self.max_rate is not None:
            mpc.bounds["lower", "_x", "thd"] = -self.max_rate
            mpc.bounds["upper", "_x", "thd"] = self.max_rate
        if self.max_accel is not None:
            mpc.bounds["lower", "_u", "thdd"] = -self.max_accel
            mpc.bounds["upper", "_u", "thdd"] = self.max_accel
        if self.tank is not None:
            a0, a1, b0, b1 = self.tank.allowed
            lo, hi = np.full(NX, -np.inf), np.full(NX, np.inf)
            lo[:2], hi[:2] = (a0, b0), (a1, b1)
            mpc.bounds["lower", "_x", "x"], mpc.bounds["upper", "_x", "x"] = lo, hi
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self._tvp)
        mpc.setup()
        self._mpc, self._started = mpc, False

    def replan(self, now: float) -> Command | None:
        t_start = time.perf_counter()
        t0 = math.ceil((now + self.lead_s) * self.rate_hz - 1e-9) / self.rate_hz
        xa = self._estimate(t0)
        x0, err = xa[:NX], xa[NX:]
        law = self.buffer.law
        th0, thd0 = float(law.theta(t0)), float(law.theta_dot(t0))
        n, h = self.n_steps, self.step_s
        tn = t0 + h * np.arange(n + 1)
        ref, wt, term = self._reference(tn)
        for k in range(n + 1):
            self._tvp["_tvp", k, "ref"] = ref[:, k]
            self._tvp["_tvp", k, "wt"] = wt[k]
            self._tvp["_tvp", k, "term"] = term
            self._tvp["_tvp", k, "e"] = err
        z0 = np.concatenate([x0, [th0, thd0]])
        mpc = self._mpc
        if not self._started:
            mpc.x0 = z0
            mpc.set_initial_guess()
            self._started = True
        mpc.make_step(z0)
        stats = mpc.solver_stats
        elapsed = time.perf_counter() - t_start
        self.replan_times.append(elapsed)
        self.replans += 1
        record = {"t": now, "t0": t0, "compute_s": elapsed, "status": stats["return_status"],
                  "iterations": stats.get("iter_count"), "state": x0.tolist(),
                  "fish": self.fish_estimate, "disturbance": self.disturbance.tolist()}
        if elapsed > self.budget_s or stats["return_status"] == "Maximum_CpuTime_Exceeded":
            self.deadline_misses += 1
            record["missed"] = True
            self.log.append(record)
            return None
        if not stats["success"]:
            self.failures += 1
            self.log.append(record)
            return None
        uk = np.array([float(mpc.opt_x_num["_u", k, 0]) for k in range(n)])
        # θ over the horizon (θ̈ piecewise constant), then the plan's own frames
        tf = np.arange(int(round(n * h * self.rate_hz)) + 1) / self.rate_hz
        k = np.minimum((tf / h + 1e-9).astype(int), n - 1)
        thk, thdk = [th0], [thd0]
        for j in range(n):
            thk.append(thk[-1] + thdk[-1] * h + 0.5 * uk[j] * h * h)
            thdk.append(thdk[-1] + uk[j] * h)
        tau = tf - k * h
        theta = np.array(thk)[k] + np.array(thdk)[k] * tau + 0.5 * uk[k] * tau ** 2
        rest = t0 + tf[-1] + np.arange(1, int(round((self.plan_s - t0 - tf[-1]) *
                                                    self.rate_hz)) + 1) / self.rate_hz
        theta = np.clip(np.concatenate([theta, self._plan3(rest)[0]]), *self.stall)
        self.seq += 1
        cmd = Command(self.seq, float(t0), self.rate_hz, np.degrees(theta), compute_s=elapsed)
        self.buffer.apply(cmd)
        self.log.append(record)
        return cmd


class DoMpcNoDeadline(DoMpcController):
    """do-mpc's re-plan given all the time it takes (no deadline: the tracking its
    formulation reaches, not a real-time controller)."""

    def _build_dompc(self):
        self.budget_s = 1e6
        super()._build_dompc()


#: the controllers by the name ``--only`` takes
CONTROLLERS = {"fishocp": Controller, "do-mpc": DoMpcController,
               "do-mpc-no-deadline": DoMpcNoDeadline}


def run(plan: Path, fish: dict, seeds, controller) -> dict:
    """The closed loop of ``plan`` on ``fish`` with ``controller`` for each camera seed: the
    largest deviation (mean and worst over the seeds), the re-plan times pooled."""
    devs, rms, times, misses, failures, rate, opened = [], [], [], 0, 0, [], []
    for seed in seeds:
        cl = closed_loop(plan, fish=fish, camera=Camera(seed=seed), controller=controller)
        s = cl.summary
        devs.append(s["max_deviation_m"] * 1e3)
        rms.append(s["rms_deviation_m"] * 1e3)
        opened.append(s["open_loop_max_deviation_m"] * 1e3)
        times += [r["compute_s"] * 1e3 for r in cl.replans]
        misses += s["deadline_misses"]
        failures += s["failures"]
        rate.append(s["executed_tail"]["max_abs_theta_dot_deg_s"])
    t = np.array(times)
    return {"max_deviation_mm": float(np.mean(devs)), "worst_mm": float(np.max(devs)),
            "rms_deviation_mm": float(np.mean(rms)), "open_loop_mm": float(np.max(opened)),
            "replans": len(times), "misses": misses, "failures": failures,
            "median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)),
            "max_ms": float(t.max()), "max_rate_deg_s": float(np.max(rate)), "per_seed_mm": devs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", type=Path, default=ROOT / "results" / "circle")
    ap.add_argument("--fish", default="C_D=2.074", help="the true fish, KEY=VALUE[,KEY=VALUE]")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "benchmark_closed_loop.md")
    ap.add_argument("--only", choices=sorted(CONTROLLERS),
                    help="run one controller and print its row, writing nothing (to time each "
                    "as a whole process, one beside the other)")
    args = ap.parse_args(argv)
    fish = {k: float(v) for k, v in (p.split("=") for p in args.fish.split(","))}
    if args.only:
        r = run(args.plan, fish, args.seeds, CONTROLLERS[args.only])
        print(f"{args.only}: largest deviation {r['max_deviation_mm']:.2f} mm (mean over the "
              f"seeds), re-plan median {r['median_ms']:.1f} ms, {r['misses']} deadline misses")
        return 0
    rows = {"fishocp": run(args.plan, fish, args.seeds, Controller),
            "do-mpc": run(args.plan, fish, args.seeds, DoMpcController),
            "do-mpc, no deadline (not real time)": run(args.plan, fish, args.seeds,
                                                       DoMpcNoDeadline)}
    import do_mpc

    a, b = rows["fishocp"], rows["do-mpc"]
    lines = [
        "# The closed loop: fishocp's re-planner beside do-mpc",
        "",
        f"`python benchmarks/closed_loop.py` on {platform.machine()}, {platform.system()}, "
        f"Python {platform.python_version()}, CasADi {ca.__version__}, do-mpc "
        f"{do_mpc.__version__}; the plan {args.plan.relative_to(ROOT)} on the fish "
        f"{args.fish}, camera 30 Hz / 0.1 s / 1 mm (seeds "
        f"{' '.join(map(str, args.seeds))}), re-plans at 2 Hz over 3 s "
        "(benchmarks/closed_loop.py says what each controller does).",
        "",
        "| controller | largest deviation, mean over seeds [mm] | worst seed [mm] | RMS [mm] | "
        "re-plans | deadline misses | failures | re-plan median [ms] | p95 [ms] | max [ms] | "
        "max rate [deg/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['max_deviation_mm']:.2f} | {r['worst_mm']:.2f} | "
                     f"{r['rms_deviation_mm']:.2f} | "
                     f"{r['replans']} | {r['misses']} | {r['failures']} | "
                     f"{r['median_ms']:.1f} | {r['p95_ms']:.1f} | {r['max_ms']:.1f} | "
                     f"{r['max_rate_deg_s']:.1f} |")
    lines += ["", f"Open loop, the same fish: {a['open_loop_mm']:.1f} mm.  fishocp's median "
              f"re-plan is **{b['median_ms'] / a['median_ms']:.1f}x** faster than do-mpc's "
              f"(p95 {b['p95_ms'] / a['p95_ms']:.1f}x), at a largest deviation of "
              f"{a['max_deviation_mm']:.2f} mm against {b['max_deviation_mm']:.2f} mm (the "
              "mean over the seeds).", "",
              "Largest deviation per seed [mm]:", "",
              "| seed | " + " | ".join(rows) + " |", "|---|" + "---|" * len(rows)]
    lines += [f"| {seed} | " + " | ".join(f"{r['per_seed_mm'][i]:.2f}" for r in rows.values()) +
              " |" for i, seed in enumerate(args.seeds)]
    better = sum(x <= y for x, y in zip(a["per_seed_mm"], b["per_seed_mm"]))
    lines += ["", f"fishocp's deviation is at most do-mpc's on {better} of {len(args.seeds)} "
              "seeds.", ""]
    text = "\n".join(lines)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
