"""The cases of a study: the varied keys (``--vary``), the samples of a robustness study,
and how one case is computed (a solve, the re-simulation of a plan on a perturbed fish, a
closed loop)."""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError
from fishocp.studies.cluster import _ONE_AT_A_TIME

#: the most cases one study may have (each is a solve or a simulation)
MAX_CASES = 10_000


# ============================================================================ varied keys
@dataclass(frozen=True)
class Vary:
    """One ``--vary KEY=VALUES``: a dotted problem key and its values (in the given order)."""

    key: str
    values: tuple

    @classmethod
    def parse(cls, text: str, option: str = "--vary") -> "Vary":
        """``KEY=a,b,c`` (numbers or words, as YAML reads them) or ``KEY=start:stop:n`` (n
        values evenly spaced, both ends included)."""
        key, sep, spec = str(text).partition("=")
        key = key.strip()
        if not sep or not key or not spec.strip():
            raise ProblemError(None, option, f"must be KEY=VALUES (e.g. path.radius=0.2,0.3 or "
                               f"path.radius=0.2:0.6:5), got {text!r}")
        if any(not part or not part.replace("_", "").isalnum() for part in key.split(".")):
            raise ProblemError(None, option, f"{key!r} is not a dotted problem key (e.g. "
                               "path.radius, fish.C_D)")
        spec = spec.strip()
        if spec.count(":") == 2 and "," not in spec:
            a, b, n = (s.strip() for s in spec.split(":"))
            try:
                start, stop, count = float(a), float(b), int(n)
            except ValueError:
                raise ProblemError(None, option, f"{key}: start:stop:n needs two numbers and a "
                                   f"whole number, got {spec!r}") from None
            if not (math.isfinite(start) and math.isfinite(stop)) or not 1 <= count <= MAX_CASES:
                raise ProblemError(None, option, f"{key}: start:stop:n needs finite ends and "
                                   f"1 <= n <= {MAX_CASES}, got {spec!r}")
            # rounded to 12 digits: 0.05:0.55:11 gives 0.15, not 0.15000000000000002
            values = tuple(float(f"{v:.12g}") for v in np.linspace(start, stop, count))
        else:
            values = tuple(_scalar(s.strip(), option, key) for s in spec.split(","))
        if len(set(map(repr, values))) != len(values):
            raise ProblemError(None, option, f"{key}: a value is given twice in {spec!r}")
        return cls(key, values)


def _scalar(token: str, option: str, key: str):
    """A value as a problem file would read it (numbers, true/false, words)."""
    import yaml

    from fishocp.spec.yamlfile import _Loader

    if not token:
        raise ProblemError(None, option, f"{key}: an empty value")
    try:
        v = yaml.load(token, Loader=_Loader)
    except yaml.YAMLError:
        raise ProblemError(None, option, f"{key}: cannot read the value {token!r}") from None
    if isinstance(v, (dict, list)) or v is None:
        raise ProblemError(None, option, f"{key}: a value must be a number or a word, got "
                           f"{token!r}")
    return v


@dataclass(frozen=True)
class Sample:
    """One ``--sample KEY=LO:HI``: a fish parameter drawn in [LO, HI]."""

    key: str
    lo: float
    hi: float

    @classmethod
    def parse(cls, text: str) -> "Sample":
        key, sep, spec = str(text).partition("=")
        parts = spec.split(":")
        try:
            lo, hi = (float(p) for p in parts) if len(parts) == 2 else (None, None)
        except ValueError:
            lo = hi = None
        if not sep or lo is None or not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ProblemError(None, "--sample", f"must be KEY=LO:HI with LO < HI (e.g. "
                               f"fish.C_D=1.8:2.6), got {text!r}")
        return cls(key.strip(), lo, hi)


def set_key(doc: dict, key: str, value) -> dict:
    """A copy of the problem document ``doc`` with the dotted ``key`` set to ``value``
    (mappings on the way are created; a value on the way that is not a mapping is an error)."""
    import copy

    out = copy.deepcopy(doc)
    node, parts = out, key.split(".")
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        if not isinstance(nxt, dict):
            raise ProblemError(None, "--vary", f"{key}: {'.'.join(parts[:i + 1])} is "
                               f"{nxt!r} in the problem, not a mapping of keys")
        node = nxt
    node[parts[-1]] = value
    return out


def grid(varies: list[Vary]) -> list[dict]:
    """Every combination of the varied values, the first key varying slowest."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise ProblemError(None, "--vary", f"a key is varied twice: {', '.join(keys)}")
    n = math.prod(len(v.values) for v in varies)
    if n > MAX_CASES:
        raise ProblemError(None, "--vary", f"{n:,} cases, more than {MAX_CASES:,}")
    return [dict(zip(keys, combo)) for combo in itertools.product(*(v.values for v in varies))]


def latin_hypercube(samples: list[Sample], n: int, seed: int) -> list[dict]:
    """``n`` points of a Latin hypercube (scipy.stats.qmc, seeded) over the sampled ranges."""
    from scipy.stats import qmc

    keys = [s.key for s in samples]
    if len(set(keys)) != len(keys):
        raise ProblemError(None, "--sample", f"a key is sampled twice: {', '.join(keys)}")
    if not 1 <= n <= MAX_CASES:
        raise ProblemError(None, "--samples", f"must be 1 ... {MAX_CASES}, got {n}")
    if not 0 <= seed < 2 ** 32:
        raise ProblemError(None, "--seed", f"must be a whole number in [0, 2^32), got {seed}")
    u = qmc.LatinHypercube(d=len(samples), seed=seed).random(n)
    lo = np.array([s.lo for s in samples])
    hi = np.array([s.hi for s in samples])
    pts = qmc.scale(u, lo, hi)
    return [dict(zip(keys, map(float, row))) for row in pts]


# ============================================================================ the cases
def sweep_cases(problem, varies: list[Vary]) -> tuple[object, list[dict], list]:
    """The base problem, the grid of varied values and a validated problem per case.  A bad
    key or value is a ProblemError naming it and the case, raised before anything runs."""
    from fishocp.api import load_problem
    from fishocp.spec.problem import problem_from_document
    from fishocp.search.pipeline import build_ocp

    base = load_problem(problem)
    values = grid(varies)
    problems = []
    for i, case in enumerate(values):
        doc = dict(base.raw)
        for k, v in case.items():
            doc = set_key(doc, k, v)
        doc["name"] = f"{base.name}-{i:04d}"
        try:
            case_problem = problem_from_document(doc, base.file)
            build_ocp(case_problem)        # what `check` refuses (a table law, no path, ...)
            problems.append(case_problem)
        except ProblemError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in case.items())
            raise ProblemError(exc.file, exc.key, f"{exc.message} (in the case {shown} of "
                               "--vary)") from None
    return base, values, problems


def solve_case(problem) -> dict:
    """One sweep case on a worker: :func:`fishocp.solve` as `fishocp check` runs it; a row."""
    from fishocp import api

    t0 = time.perf_counter()
    row = {"status": "error", "max_deviation_m": math.nan, "rms_deviation_m": math.nan}
    with _ONE_AT_A_TIME:
        try:
            r = api.solve(problem, crosscheck=False, suggest=False, tightened=False)   # the sweep is the search
        except Exception as exc:                  # noqa: BLE001 -- a row, the others go on
            row["error"] = f"{type(exc).__name__}: {exc}"
        else:
            s = r.summary
            row.update(status=r.status, max_deviation_m=r.max_deviation_m,
                       rms_deviation_m=r.rms_deviation_m,
                       ipopt_iterations=s.get("search", {}).get("ipopt_iterations"),
                       message=r.message)
            row.update(_law_columns(s.get("tail", {})))
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


def _law_columns(tail: dict) -> dict:
    law = tail.get("law") or {}
    out = {k: law.get(k) for k in ("offset_deg", "amplitude_deg", "frequency_hz", "phase_deg")}
    rng = tail.get("range_deg") or [None, None]
    out.update(theta_min_deg=rng[0], theta_max_deg=rng[1])
    return out


def _worker() -> str:
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name) if str(w.name) != str(w.address) else str(w.address)
    except (ImportError, ValueError):
        return "local"


SWEEP_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "offset_deg", "amplitude_deg",
                 "frequency_hz", "phase_deg", "theta_min_deg", "theta_max_deg",
                 "ipopt_iterations", "message", "error")


@dataclass
class Plan:
    """What a robustness study re-simulates: a solve's servo frames (``t`` [s],
    ``theta_deg``), the state at the first frame, the fish, the desired path sampled at
    ``t_out``, the tolerance [m], and whether the timing is free (then a fish is scored
    from the nearest point of the curve, not from the plan's point at that time)."""

    source: str
    t: np.ndarray
    theta_deg: np.ndarray
    x0: np.ndarray
    fish: dict
    t_out: np.ndarray
    X_desired: np.ndarray
    Y_desired: np.ndarray
    tolerance_m: float
    free_timing: bool = False

    def deviation(self, X, Y) -> np.ndarray:
        """The distance [m] of the points (X, Y) at ``t_out`` from the desired path (NaN
        where it is not scored).  A free timing: from the nearest point of the curve the
        desired samples trace, within :data:`fishocp.model.paths.CURVE_WINDOW_M` of arc
        length of the plan's point (:func:`fishocp.model.paths.nearest_on_curve`)."""
        Xd, Yd = self.X_desired, self.Y_desired
        if self.free_timing:
            from fishocp.model.paths import CURVE_WINDOW_M, nearest_on_curve

            ok = np.isfinite(Xd) & np.isfinite(Yd)
            s = np.full(len(Xd), np.nan)
            s[ok] = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(Xd[ok]),
                                                              np.diff(Yd[ok])))])
            Xd, Yd = nearest_on_curve(s[ok], Xd[ok], Yd[ok], s, X, Y, CURVE_WINDOW_M)
        return np.hypot(np.asarray(X) - Xd, np.asarray(Y) - Yd)

    @classmethod
    def from_folder(cls, result_dir) -> "Plan":
        from fishocp.results.export import load_plan_files, read_servo

        result_dir = Path(result_dir)
        plan = load_plan_files(result_dir)
        servo = result_dir / "servo.csv"
        if not servo.is_file():
            raise ProblemError(result_dir, "servo.csv", "missing: run `fishocp export "
                               f"{result_dir}` first (the study re-simulates the servo frames)")
        t_frames, theta_deg = read_servo(servo, key="servo.csv", where=result_dir)
        cols = plan.columns
        return cls(str(result_dir), t_frames, theta_deg, plan.initial_state, plan.fish,
                   cols["t"], cols["X_desired"], cols["Y_desired"], plan.tolerance_m,
                   plan.free_timing)


def plan_of(result, what: str, out) -> tuple[Plan, object]:
    """The plan a study of a solve re-simulates, and what its cases load: from a result folder
    (path-like, or a result written or loaded, :attr:`SolveResult.folder`) its servo.csv and
    the folder; from a result only in memory its servo frames (:func:`fishocp.servo_frames`,
    those its folder's servo.csv would hold) and the result itself, with ``out`` required
    (there is no folder to put the study beside)."""
    from fishocp.api import servo_frames
    from fishocp.results.output import _check_result
    from fishocp.results.records import SolveResult

    if isinstance(result, (str, Path)):
        return Plan.from_folder(result), str(result)
    _check_result(result, what, SolveResult)
    if result.folder is not None:
        return Plan.from_folder(result.folder), str(result.folder)
    if out is None:
        raise ProblemError(result.problem.file, "out", f"{what} of a result only in memory "
                           "needs out=FOLDER (there is no result folder to put it beside)")
    frames = servo_frames(result)
    s = result.sample(["X_desired", "Y_desired"])
    plan = Plan(f"{result.problem.file} (solved in memory)", frames.t, frames.theta_deg,
                np.asarray(result.initial_state, float), result.problem.fish.as_dict(),
                s["t"], s["X_desired"], s["Y_desired"], float(result.problem.tolerance_m),
                result.problem.free_timing)
    return plan, result


def robust_cases(plan: Plan, values: list[dict]) -> list[dict]:
    """The fish of each case: the plan's fish with the varied ``fish.<field>`` keys set, each
    validated (a bad key or value is a ProblemError naming it)."""
    from fishocp.spec.problem import problem_from_document

    fishes = []
    for case in values:
        fish = dict(plan.fish)
        for key, v in case.items():
            head, _, name = key.partition(".")
            if head != "fish" or not name:
                raise ProblemError(None, "--vary", f"{key}: a robustness study varies the "
                                   "fish's parameters, fish.<field> (e.g. fish.C_D)")
            fish[name] = v
        try:   # the same validation as a problem file's fish: section
            problem_from_document({"horizon_s": 1.0, "fish": fish}, Path("<robust>"))
        except ProblemError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in case.items())
            raise ProblemError(None, exc.key, f"{exc.message} (in the case {shown})") from None
        fishes.append(fish)
    return fishes


def resimulate_case(fish: dict, plan: Plan, keep_path: bool = True) -> dict:
    """One robustness case on a worker: the plan's servo frames through the servo model, the
    direct dynamics with ``fish`` from the plan's first state; deviation from the desired
    path at the plan's output times."""
    from fishocp.model.fish import FishModel
    from fishocp.model.params import FishParams
    from fishocp.model.servo import servo_law
    from fishocp.sim.simulate import simulate

    t0 = time.perf_counter()
    law = servo_law(plan.t, np.radians(plan.theta_deg))
    sim = simulate(FishModel(FishParams(**fish)), law, plan.x0, plan.t_out)
    row = {"status": "done" if sim.success else "failed"}
    if sim.success:
        # scored where the path is (not during a run-up, whose desired path is empty)
        dev = plan.deviation(sim.x[:, 0], sim.x[:, 1])
        scored = np.isfinite(dev)
        i = int(np.argmax(np.where(scored, dev, -np.inf)))
        row.update(max_deviation_m=float(dev[i]), time_of_max_deviation_s=float(plan.t_out[i]),
                   rms_deviation_m=float(np.sqrt(np.mean(dev[scored] ** 2))),
                   within_tolerance=bool(dev[i] <= plan.tolerance_m))
        if keep_path:
            step = max(1, len(plan.t_out) // 400)          # enough for the fan figure
            row["_path"] = [sim.x[::step, 0].tolist(), sim.x[::step, 1].tolist()]
    else:
        row.update(max_deviation_m=math.nan, error=sim.message)
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


ROBUST_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "time_of_max_deviation_s",
                  "within_tolerance", "error")
#: a closed-loop study's table (closed_loop_study.csv)
CLOSED_LOOP_COLUMNS = ("status", "max_deviation_m", "rms_deviation_m", "time_of_max_deviation_s",
                       "within_tolerance", "open_loop_max_deviation_m",
                       "open_loop_within_tolerance", "replans", "deadline_misses",
                       "constraints_kept", "tail_within_limits", "error")


def closed_loop_case(fish: dict, result_dir, camera: dict, options: dict) -> dict:
    """One closed-loop case on a worker: :func:`fishocp.control.closed_loop.closed_loop` of the plan in
    ``result_dir`` (a folder's path, or the SolveResult) on the true fish ``fish`` (all its parameters), the camera and controller
    ``options`` given."""
    from fishocp.control.closed_loop import closed_loop
    from fishocp.control.camera import Camera
    from fishocp.model.params import FishParams

    t0 = time.perf_counter()
    cl = closed_loop(result_dir, fish=FishParams(**fish), camera=Camera(**camera), **options)
    row = {"status": "done" if cl.status != "failed" else "failed"}
    if cl.status != "failed":
        s = cl.summary
        tol = s["tolerance_m"]
        row.update(max_deviation_m=s["max_deviation_m"], rms_deviation_m=s["rms_deviation_m"],
                   time_of_max_deviation_s=s["time_of_max_deviation_s"],
                   within_tolerance=bool(s["within_tolerance"]),
                   open_loop_max_deviation_m=s["open_loop_max_deviation_m"],
                   open_loop_within_tolerance=bool(s["open_loop_max_deviation_m"] <= tol),
                   replans=s["replans"], deadline_misses=s["deadline_misses"],
                   constraints_kept=bool(s["constraints_kept"]),
                   tail_within_limits=bool(s["executed_tail"]["within_limits"]),
                   replan_time_median_s=s["replan_time_s"]["median"],
                   replan_time_p95_s=s["replan_time_s"]["p95"])
        step = max(1, len(cl.t) // 400)                      # enough for the fan figure
        row["_path"] = [cl.x[::step, 0].tolist(), cl.x[::step, 1].tolist()]
    else:
        row.update(max_deviation_m=math.nan, error=cl.message)
    row["time_s"] = time.perf_counter() - t0
    row["worker"] = _worker()
    return row


def _closed_loop_item(item) -> dict:
    return closed_loop_case(*item)

