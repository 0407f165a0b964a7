"""Each section of a problem document validated into its typed part: the fish, the tank and
its obstacles, the initial state and the run-up, the tail law and its limits, the desired path,
the method, the solver and the export (angles in the file in degrees, in the parts in rad)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fishocp.errors import ProblemError
from fishocp.io.csvio import read_table
from fishocp.model import paths as P
from fishocp.model.params import FishParams
from fishocp.model.parts import (DEFAULT_CONSISTENCY_REL_TOL, DEFAULT_ENVELOPE_KNOT_S,  # noqa: F401
                   DEFAULT_STALL_DEG, FREE, VALIDATED_BAND_HZ, ControlMargin,
                   LIMIT_SLACK, MAX_BODY_SPEED_M_S, MAX_YAW_RATE_RAD_S, NOSE_AHEAD_M,
                   TANK_MIN_ROOM_M, TANK_POINTS, TIME_EPS_S, VARYING, LawSpec, TailSpec,
                   TankSpec)
from fishocp.model.servo import pulse_map
from fishocp.spec.schema import (CALIBRATION_KEYS, DEFAULT_SPEED_RANGE, IPOPT_OPTIONS, KEEP_OUT_VERTICES,
                                 METHOD_KEYS, SCHEMA, _FISH_FIELDS)
from fishocp.spec.yamlfile import MAX_SMOOTH_ROWS, _Section, _did_you_mean, _is_finite_number, _show


def _runup(top: _Section, init):
    """``runup_s``: 'auto' or seconds; the default 'auto' for a start at rest, 0 otherwise."""
    at_rest = (init == "rest") if isinstance(init, str) else bool(np.all(init[3:] == 0.0))
    if not top.has("runup_s"):
        return "auto" if at_rest else 0.0
    v = top.get("runup_s")
    if v == "auto" or v > 0:
        if not at_rest:
            what = "free (already swimming)" if isinstance(init, str) else "a moving state"
            raise top.error("runup_s", f"a run-up starts the fish from rest; initial_state is "
                            f"{what}: give initial_state rest or a pose {{X, Y, psi_deg}}, or "
                            "runup_s: 0")
    return v


def _fish(sec: _Section | None, file) -> FishParams:
    if sec is None:
        return FishParams()
    kwargs = {f.name: sec.get(f.name) for f in _FISH_FIELDS}      # the schema's ranges
    sec.finish()
    return FishParams(**kwargs)


def _tank(sec: _Section, fish: FishParams) -> TankSpec:
    x, y = sec.get("x"), sec.get("y")
    margin = sec.get("margin_m")
    if margin is None:                          # the tail's reach behind the centre of mass
        margin = fish.l1 + fish.l2
    points = sec.get("points")
    obstacles = _obstacles(sec, x, y)
    keep_out = _keep_out(sec, x, y)
    sec.finish()
    tank = TankSpec(x, y, margin, points, reach=max(NOSE_AHEAD_M, fish.l1 + fish.l2),
                    obstacles=obstacles, keep_out=keep_out)
    x0, x1, y0, y1 = tank.allowed
    if x1 - x0 < TANK_MIN_ROOM_M or y1 - y0 < TANK_MIN_ROOM_M:
        what = " plus the fish's reach" if points == "outline" else ""
        raise sec.error("margin_m", f"{margin:g} m{what} from each wall leaves no room (less "
                        f"than {TANK_MIN_ROOM_M * 100:g} cm) in a tank of {x[1] - x[0]:g} m x "
                        f"{y[1] - y[0]:g} m")
    return tank


def _obstacles(sec: _Section, x, y) -> tuple:
    """``tank.obstacles``: a list of discs ``{center: [x, y], radius: r}`` [m] inside the tank."""
    v = sec.raw("obstacles", [])
    if not isinstance(v, list):
        raise sec.error("obstacles", f"must be a list of {{center: [x, y], radius: r}}, got "
                        f"{_show(v)}")
    out = []
    for i, o in enumerate(v):
        key = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise sec.error(key, f"must be {{center: [x, y], radius: r}} [m], got {_show(o)}")
        o_sec = _Section(o, sec.path(key), sec.file)
        c, r = o_sec.get("center"), o_sec.get("radius")
        o_sec.finish()
        if not (x[0] < c[0] < x[1] and y[0] < c[1] < y[1]):
            raise o_sec.error("center", f"({c[0]:g}, {c[1]:g}) m is outside the tank "
                              f"x {list(x)}, y {list(y)}")
        out.append(((float(c[0]), float(c[1])), float(r)))
    return tuple(out)


def _keep_out(sec: _Section, x, y) -> tuple:
    """``tank.keep_out``: a list of convex polygons ``{polygon: [[x, y], ...]}`` [m] inside
    the tank, each returned counter-clockwise."""
    v = sec.raw("keep_out", [])
    if not isinstance(v, list):
        raise sec.error("keep_out", f"must be a list of {{polygon: [[x, y], ...]}}, got "
                        f"{_show(v)}")
    lo, hi = KEEP_OUT_VERTICES
    out = []
    for i, o in enumerate(v):
        key = f"keep_out[{i}]"
        if not isinstance(o, dict):
            raise sec.error(key, f"must be {{polygon: [[x, y], ...]}} [m], got {_show(o)}")
        o_sec = _Section(o, sec.path(key), sec.file)
        pts = o_sec.raw("polygon", None)
        if pts is None:
            raise o_sec.missing("polygon", ": the zone's corners [[x, y], ...] [m]")
        what = f"{lo} to {hi} corners [[x, y], ...] [m], convex"
        if not isinstance(pts, list) or not lo <= len(pts) <= hi or not all(
                isinstance(p, list) and len(p) == 2 and all(_is_finite_number(c) for c in p)
                for p in pts):
            raise o_sec.error("polygon", f"must be {what}, got {_show(pts)}")
        o_sec.finish()
        V = np.array(pts, float)
        if not all(x[0] < px < x[1] and y[0] < py < y[1] for px, py in V):
            raise o_sec.error("polygon", f"has a corner outside the tank x {list(x)}, y "
                              f"{list(y)}")
        e = np.roll(V, -1, axis=0) - V
        if np.any(np.hypot(e[:, 0], e[:, 1]) <= 1e-9):
            raise o_sec.error("polygon", "has two corners at the same point")
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        area = 0.5 * float(np.sum(V[:, 0] * np.roll(V[:, 1], -1) - np.roll(V[:, 0], -1) * V[:, 1]))
        scale = float(np.max(np.hypot(e[:, 0], e[:, 1]))) ** 2
        if abs(area) <= 1e-9 * scale or not (np.all(cross >= -1e-12 * scale) or
                                             np.all(cross <= 1e-12 * scale)):
            raise o_sec.error("polygon", "must be convex, its corners in order around it (a "
                              "zone that is not convex: give it as several convex ones)")
        if area < 0:
            V = V[::-1]                     # counter-clockwise
        out.append(tuple((float(a), float(b)) for a, b in V))
    return tuple(out)


def _initial_state(top: _Section, file):
    if not top.has("initial_state"):
        return "rest"
    v = top.raw("initial_state")
    if isinstance(v, str):
        if v not in ("rest", "free"):
            raise top.error("initial_state", f"must be rest, free or a mapping of X, Y, psi_deg, "
                            f"v_cx, v_cy, omega_z, got {v!r}{_did_you_mean(v, ['rest', 'free'])}")
        return v
    sec = _Section(v, "initial_state", file)
    x = [sec.get("X"), sec.get("Y"), math.radians(sec.get("psi_deg")), sec.get("v_cx"),
         sec.get("v_cy"), sec.get("omega_z")]
    sec.finish()
    return np.array(x)


def _check_law_can_stop(law, file) -> None:
    """``end: rest`` needs a law the solver can bring to rest at the horizon: a free tail, or
    a sinusoid whose amplitude varies (and whose offset varies or is 0)."""
    if law is None or law.type == "free":
        return
    if law.type == "sinusoid" and "amplitude" in law.varying and (
            "offset" in law.varying or law.offset == 0.0):
        return
    what = ("a table law is played as it is" if law.type == "table" else
            "a sinusoid of constant amplitude never stops" if "amplitude" not in law.varying
            else "a constant offset other than 0 holds the tail bent")
    raise ProblemError(file, "end", f"rest needs a tail the solver can bring to rest: "
                       f"tail.law.type: free, or a sinusoid with amplitude_deg: varying (and "
                       f"offset_deg: varying or 0); {what}")


def _tail(sec: _Section | None, file, horizon) -> TailSpec:
    if sec is None:
        s = math.radians(DEFAULT_STALL_DEG)
        return TailSpec(-s, s, None, None, None, None, 0.0)
    v = sec.get("stall_deg")                   # a number s: [-s, s]; or [min, max]
    lo, hi = v if isinstance(v, tuple) else (-v, v)
    rate, acc = sec.get("max_rate_deg_s"), sec.get("max_accel_deg_s2")
    freq, phase = sec.get("frequency_hz"), sec.get("phase_deg")
    band = sec.get("bandwidth_hz")
    law_sec = sec.sub("law")
    law = _law(law_sec, file) if law_sec is not None else None
    sec.finish()
    if law is not None and law.type == "sinusoid":
        if freq is None and law.frequency != FREE:
            freq = law.frequency
        if phase is None and law.phase != FREE:
            phase = math.degrees(law.phase)
        _check_sinusoid_in_stall(law, lo, hi, file)
        if band is not None and law.frequency != FREE and law.frequency > band:
            raise ProblemError(file, "tail.law.frequency_hz", f"{law.frequency:g} Hz is above "
                               f"tail.bandwidth_hz ({band:g} Hz), the highest stroke frequency "
                               "a plan may use; lower it, or widen tail.bandwidth_hz (above "
                               f"{VALIDATED_BAND_HZ:g} Hz: outside the model's validated range)")
    if law is not None and law.type == "table":
        th = law.table["theta_deg"]
        bad = np.nonzero((th < lo) | (th > hi))[0]
        if bad.size:
            raise ProblemError(file, "tail.law.file", f"row {bad[0] + 2}: theta_deg = {th[bad[0]]:g} "
                               f"is outside the stall bounds [{lo:g}, {hi:g}] deg")
        if law.table["t"][-1] < horizon - TIME_EPS_S or law.table["t"][0] > TIME_EPS_S:
            raise ProblemError(file, "tail.law.file", f"covers t = {law.table['t'][0]:g}..."
                               f"{law.table['t'][-1]:g} s; it must cover 0...horizon_s = {horizon:g} s")
    return TailSpec(math.radians(lo), math.radians(hi),
                    None if rate is None else math.radians(rate),
                    None if acc is None else math.radians(acc), law, freq,
                    math.radians(phase or 0.0), band)


def _control(sec: _Section | None, tail: TailSpec, tank) -> tuple[ControlMargin | None, bool]:
    """``control:``: the margin a plan reserves for the closed loop (:class:`ControlMargin`),
    or None (``control.margin`` absent or none); and ``control.tightened_plan`` (a certified
    plan gets a tightened one beside it, :mod:`fishocp.search.tightened`)."""
    if sec is None:
        return None, True
    beside = bool(sec.get("tightened_plan"))
    return _margin(sec, tail, tank), beside


def _margin(sec: _Section, tail: TailSpec, tank) -> ControlMargin | None:
    """``control.margin`` (:func:`_control`)."""
    if not sec.has("margin"):
        sec.finish()
        return None
    v = sec.raw("margin")
    if not isinstance(v, (str, dict)) or isinstance(v, str) and v not in ("none", "auto"):
        hint = _did_you_mean(v, ["none", "auto"]) if isinstance(v, str) else ""
        raise sec.error("margin", f"must be none, auto or a mapping of walls_m, tail_deg, "
                        f"rate_deg_s, got {_show(v)}{hint}")
    if isinstance(v, str):
        sec.finish()
        if v == "none":
            return None
        m = ControlMargin.auto(tail)
        return m if tank is not None else dataclasses.replace(m, walls=0.0)
    msec = _Section(v, "control.margin", sec.file)
    walls, tail_deg, rate = msec.get("walls_m"), msec.get("tail_deg"), msec.get("rate_deg_s")
    msec.finish()
    sec.finish()
    if walls and tank is None:
        raise msec.error("walls_m", f"{walls:g} m, but the problem has no tank: there are no "
                         "walls or obstacles to keep it from")
    half = math.degrees(0.5 * (tail.stall_max - tail.stall_min))
    if tail_deg >= half:
        raise msec.error("tail_deg", f"{tail_deg:g} deg leaves no stall range: it must be less "
                         f"than half of tail.stall_deg's range ({half:g} deg)")
    if rate and tail.max_rate is None:
        raise msec.error("rate_deg_s", f"{rate:g} deg/s, but tail.max_rate_deg_s is not set: "
                         "there is no rate limit to take it off")
    if rate and rate >= math.degrees(tail.max_rate):
        raise msec.error("rate_deg_s", f"{rate:g} deg/s leaves no rate: it must be less than "
                         f"tail.max_rate_deg_s ({math.degrees(tail.max_rate):g} deg/s)")
    if walls:
        x0, x1, y0, y1 = tank.allowed
        if min(x1 - x0, y1 - y0) - 2 * walls < TANK_MIN_ROOM_M:
            raise msec.error("walls_m", f"{walls:g} m inside the tank's margin leaves no room "
                             f"(less than {TANK_MIN_ROOM_M * 100:g} cm) in its allowed region of "
                             f"{x1 - x0:g} m x {y1 - y0:g} m")
    return ControlMargin(walls, math.radians(tail_deg), math.radians(rate), "set")


def _check_sinusoid_in_stall(law: LawSpec, lo, hi, file):
    if {FREE, VARYING} & {law.offset, law.amplitude}:
        return
    top = math.degrees(law.offset + law.amplitude)
    bot = math.degrees(law.offset - law.amplitude)
    slack = LIMIT_SLACK * max(abs(lo), abs(hi), 1.0)
    if top > hi + slack or bot < lo - slack:
        raise ProblemError(file, "tail.law", f"offset ± amplitude spans [{bot:g}, {top:g}] deg, "
                           f"outside the stall bounds [{lo:g}, {hi:g}] deg (tail.stall_deg)")


def _law(sec: _Section, file) -> LawSpec:
    kind = sec.get("type")
    if kind == "free":
        spacing = sec.get("knot_spacing_s", "free")
        sec.finish(["type", "knot_spacing_s"])
        return LawSpec("free", knot_spacing=spacing)
    if kind == "table":
        rel = sec.get("file")
        path = (file.parent / rel)
        sec.finish(["type", "file"])
        table = read_table(path, key="tail.law.file", problem_file=file, required=("t", "theta_deg"),
                           min_rows=4)
        return LawSpec("table", file=path, table=table)

    def ang(k):
        v = sec.get(k)
        return v if isinstance(v, str) else math.radians(v)     # a word, or degrees

    law = LawSpec("sinusoid", offset=ang("offset_deg"), amplitude=ang("amplitude_deg"),
                  frequency=sec.get("frequency_hz"), phase=ang("phase_deg"))
    if sec.has("knot_spacing_s"):
        if not law.varying:
            raise sec.error("knot_spacing_s", "is only allowed with offset_deg or amplitude_deg "
                            "set to 'varying'")
        law.knot_spacing = sec.get("knot_spacing_s")
    sec.finish(["type", "offset_deg", "amplitude_deg", "frequency_hz", "phase_deg",
                "knot_spacing_s"])
    return law


def _path(sec: _Section, file, horizon):
    """The desired path: (timed path or None, curve or None, speed range, time scale)."""
    kind = sec.get("type")
    timing = sec.get("timing")
    if timing == "free":
        geom, rng = _free_path(sec, file, kind, horizon)
        return None, geom, rng, 1.0
    for k in ("speed_range", "laps", "length_m"):
        if sec.has(k):
            raise sec.error(k, "is for path.timing: free (the tool chooses the timing); with "
                            "a fixed timing the path gives its speed or time stamps")
    k = sec.get("time_scale")
    if kind == "circle":
        p = P.Circle(center=sec.get("center"), radius=sec.get("radius"),
                     speed=sec.get("speed") / k,
                     direction=1 if sec.get("direction") == "ccw" else -1,
                     start_angle=math.radians(sec.get("start_angle_deg")))
    elif kind == "line":
        p = P.Line(start=sec.get("start"), heading=math.radians(sec.get("heading_deg")),
                   speed=sec.get("speed") / k)
    elif kind == "figure_eight":
        p = P.FigureEight(center=sec.get("center"), radius=sec.get("radius"),
                          speed=sec.get("speed") / k)
    elif kind == "lemniscate":
        p = P.Lemniscate(center=sec.get("center"), size=sec.get("size"),
                         period=sec.get("period_s") * k)
    elif kind == "waypoints":
        arr, fit = _points(sec, 3, "[t, x, y]")
        arr[:, 0] *= k
        bad = np.nonzero(np.diff(arr[:, 0]) <= 0)[0]
        if bad.size:
            raise sec.error(f"points[{bad[0] + 1}]", f"t = {arr[bad[0] + 1, 0] / k:g} s does "
                            "not increase; t must be strictly increasing")
        p = P.SplinePath(arr[:, 0], arr[:, 1], arr[:, 2], fit=fit, kind="waypoints")
    else:
        rel = sec.get("file")
        path = file.parent / rel
        cols = read_table(path, key="path.file", problem_file=file, required=("t", "X", "Y"),
                          optional=("X_dot", "Y_dot", "X_ddot", "Y_ddot"), min_rows=6)
        dnames = ("X_dot", "Y_dot", "X_ddot", "Y_ddot")
        present = [d in cols for d in dnames]
        if any(present) and not all(present):
            raise ProblemError(file, f"path.file ({path})", "give all of X_dot,Y_dot,X_ddot,Y_ddot "
                               "or none")
        derivs = ([cols[d] / k ** (1 + i // 2) for i, d in enumerate(dnames)]
                  if all(present) else None)
        fit = sec.get("fit", "csv")
        if fit == "smooth" and derivs is None and len(cols["t"]) > MAX_SMOOTH_ROWS:
            raise ProblemError(file, "path.fit", f"{rel} has {len(cols['t']):,} rows, more than "
                               f"the {MAX_SMOOTH_ROWS:,} the smoothing fit takes; resample the "
                               "track, or use fit: interpolate for noise-free data")
        try:
            p = P.SplinePath(cols["t"] * k, cols["X"], cols["Y"], derivs=derivs, fit=fit,
                             kind="csv", source=rel)
        except (ValueError, np.linalg.LinAlgError) as exc:    # scipy's fit refused the data
            raise ProblemError(file, "path.fit", f"the {fit} fit of {rel} "
                               f"({len(cols['t'])} rows) failed: {exc}; try fit: interpolate, "
                               "or fewer rows") from None
    sec.finish()
    if p.t_start > TIME_EPS_S or p.t_end < horizon - TIME_EPS_S:
        scaled = f" (path.time_scale {k:g})" if k != 1 else ""
        raise ProblemError(file, "path", f"covers t = {p.t_start:g}...{p.t_end:g} s{scaled}; "
                           f"it must cover 0...horizon_s = {horizon:g} s")
    p.time_scale = k
    return p, None, DEFAULT_SPEED_RANGE, k


def _points(sec: _Section, width: int, what: str):
    """``path.points`` as an array of rows of ``width`` numbers, and ``path.fit``."""
    pts = sec.raw("points")
    if pts is None:
        raise sec.error("points", f"missing (required): a list of {what} in s and m"
                        if width == 3 else f"missing (required): a list of {what} in m")
    if (not isinstance(pts, list) or
            not all(isinstance(r, (list, tuple)) and len(r) == width for r in pts)):
        other = ("; [x, y] pairs are for path.timing: free" if width == 3 and
                 isinstance(pts, list) and pts and all(isinstance(r, (list, tuple)) and
                                                       len(r) == 2 for r in pts) else
                 "; [t, x, y] triples are for path.timing: fixed" if width == 2 and
                 isinstance(pts, list) and pts and all(isinstance(r, (list, tuple)) and
                                                       len(r) == 3 for r in pts) else "")
        raise sec.error("points", f"must be a list of {what}, got {_show(pts)}{other}")
    for i, r in enumerate(pts):
        if not all(_is_finite_number(c) for c in r):
            raise sec.error(f"points[{i}]", f"must be {width} finite numbers, got {_show(r)}")
    arr = np.array(pts, float)
    fit = sec.get("fit", "waypoints")
    need = 4 if fit == "cubic" else 2
    if len(arr) < need:
        raise sec.error("points", f"{len(arr)} point(s); a {fit} fit needs at least {need}")
    return arr, fit


def _free_path(sec: _Section, file, kind, horizon):
    """A path without its timing (``path.timing: free``): the curve and the speed range."""
    if kind in ("figure_eight", "lemniscate"):
        raise sec.error("timing", f"free is for circle, line, waypoints and csv paths, not "
                        f"{kind}")
    for k in ("speed", "time_scale", "period_s"):
        if sec.has(k):
            raise sec.error(k, "is for path.timing: fixed; with timing free the tool chooses "
                            "the speed (bound it with path.speed_range: [min, max] m/s)")
    rng = sec.get("speed_range")
    try:
        if kind == "circle":
            g = P.CircleGeometry(center=sec.get("center"), radius=sec.get("radius"),
                                 direction=1 if sec.get("direction") == "ccw" else -1,
                                 start_angle=math.radians(sec.get("start_angle_deg")),
                                 laps=sec.get("laps"))
        elif kind == "line":
            g = P.LineGeometry(start=sec.get("start"),
                               heading=math.radians(sec.get("heading_deg")),
                               length_m=sec.get("length_m"))
        elif kind == "waypoints":
            arr, fit = _points(sec, 2, "[x, y]")
            g = P.DrawnGeometry(arr[:, 0], arr[:, 1], fit=fit, kind="waypoints")
        else:
            rel = sec.get("file")
            cols = read_table(file.parent / rel, key="path.file", problem_file=file,
                              required=("X", "Y"), min_rows=2)
            fit = sec.get("fit", "csv, timing free")
            g = P.DrawnGeometry(cols["X"], cols["Y"], fit="cubic", kind="csv", source=rel,
                                smooth=fit == "smooth")
    except ProblemError:                      # a key of its own: named as it is
        raise
    except ValueError as exc:
        key = "points" if kind == "waypoints" else "file"
        raise sec.error(key, f"cannot make a curve of it: {exc}") from None
    sec.finish()
    if g.length > rng[1] * horizon:
        raise sec.error("speed_range", f"the curve is {g.length:.3g} m long: at most "
                        f"{rng[1]:g} m/s over horizon_s = {horizon:g} s does not reach its end "
                        f"({rng[1] * horizon:.3g} m); raise horizon_s or the speed range")
    return g, rng


def _method(sec: _Section | None) -> dict:
    if sec is None:
        return {k: SCHEMA[f"method.{k}"].default for k in METHOD_KEYS}
    m = {k: sec.get(k) for k in METHOD_KEYS}
    sec.finish()
    return m


def _solver(sec: _Section | None) -> dict:
    if sec is None:
        return {}
    out = {k: sec.get(k) for k in IPOPT_OPTIONS if sec.has(k)}     # the schema's solver.*
    sec.finish(list(IPOPT_OPTIONS))
    return out


def _export(sec: _Section | None) -> dict | None:
    if sec is None:
        return None
    e = {"rate_hz": sec.get("rate_hz")}
    e["format"] = sec.get("format")
    e["clip"] = sec.get("clip")
    cal = sec.raw("calibration")
    e["calibration"] = None if cal is None else parse_calibration(cal, sec.file,
                                                                  sec.path("calibration"))
    sec.finish()
    return e


def _check_calibration_covers_stall(cal: dict, tail: TailSpec, file):
    """The servo calibration must map the whole stall range into its pulse range: otherwise a
    plan that uses the stall range could not be exported (found now, not after the solve)."""
    th = np.linspace(math.degrees(tail.stall_min), math.degrees(tail.stall_max), 181)
    us = pulse_map(cal)(th)
    if us.min() < cal["min_us"] * (1 - LIMIT_SLACK) or us.max() > cal["max_us"] * (1 + LIMIT_SLACK):
        raise ProblemError(file, "export.calibration", f"maps the stall bounds "
                           f"[{th[0]:g}, {th[-1]:g}] deg to pulses {us.min():.0f}...{us.max():.0f} "
                           f"us, outside its range [{cal['min_us']:g}, {cal['max_us']:g}] us; "
                           "narrow tail.stall_deg or widen min_us/max_us")


def parse_calibration(cal, file, key="export.calibration") -> dict:
    """A linear servo map (center_us, us_per_deg, min_us, max_us, trim_deg) or a monotone
    table [[theta_deg, pulse_us], ...]."""
    if isinstance(cal, list):
        ok = all(isinstance(r, (list, tuple)) and len(r) == 2 and
                 all(_is_finite_number(c) for c in r) for r in cal)
        if not ok or len(cal) < 2:
            raise ProblemError(file, key, "a table must be >= 2 pairs [theta_deg, pulse_us]")
        arr = np.array(cal, float)
        d_th, d_us = np.diff(arr[:, 0]), np.diff(arr[:, 1])
        if np.any(d_th <= 0):
            raise ProblemError(file, key, "table theta_deg must be strictly increasing")
        if not (np.all(d_us > 0) or np.all(d_us < 0)):
            raise ProblemError(file, key, "table pulse_us must be strictly monotone in theta_deg")
        return {"type": "table", "theta_deg": arr[:, 0].tolist(), "pulse_us": arr[:, 1].tolist(),
                "min_us": float(arr[:, 1].min()), "max_us": float(arr[:, 1].max())}
    sec = _Section(cal, key, file)
    c = {"type": "linear", **{k: sec.get(k) for k in CALIBRATION_KEYS}}
    if c["min_us"] >= c["max_us"]:
        raise sec.error("min_us", f"must be < max_us ({c['max_us']:g}), got {c['min_us']:g}")
    sec.finish()
    return c
