"""Figures.  Imported only by commands that draw; every function returns the figure and never
calls ``show()``.  Units are on every axis."""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path


def _config_dir():
    """matplotlib writes a cache under $HOME/.config: with no HOME, or one that cannot be
    written, it would create folders elsewhere or fail; use a temporary folder instead."""
    home = os.environ.get("HOME")
    if "MPLCONFIGDIR" not in os.environ and not (home and os.access(home, os.W_OK)):
        os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="fishocp-matplotlib-")


_config_dir()
import matplotlib  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fishocp.model.parts import NOSE_AHEAD_M, TIME_EPS_S  # noqa: E402
from fishocp.model.fish import STATE_NAMES, STATE_UNITS  # noqa: E402
from fishocp.model.tail import law_text  # noqa: E402

BODY_FRONT = NOSE_AHEAD_M   # m ahead of the centre of mass
#: the fish's length, nose to tail tip [m], and the smallest path extent, in fish lengths, at
#: which outlines are drawn at full size (smaller paths get smaller outlines)
FISH_LENGTH_M = 0.25
OUTLINE_EXTENT_BODIES = 4.0
#: with a tank, the path figure shows this much around the path [m] (walls beyond are cut)
TANK_VIEW_PAD_M = 0.25
BODY_WIDTH = 0.08   # m
#: the body's half-width along it, as (fraction of the way from the nose to the tail joint,
#: fraction of BODY_WIDTH / 2): a streamlined fish, widest a third of the way back
BODY_PROFILE = ((0.0, 0.0), (0.04, 0.45), (0.12, 0.75), (0.3, 1.0), (0.55, 0.9),
                (0.8, 0.55), (1.0, 0.22))
#: the caudal fin's span at the tail's tip, as a fraction of l2 (a forked fin)
FIN_SPAN = 0.9
#: outlines are drawn at least this many (drawn) fish lengths apart along the path
OUTLINE_SPACING_BODIES = 1.2


def _nice(v: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k at or above ``v``."""
    p = 10 ** math.floor(math.log10(v))
    return next(m * p for m in (1, 2, 2.5, 5, 10) if m * p >= v - 1e-12)


def fish_outline(X, Y, psi, theta, l1=0.07, l2=0.05, scale=1.0):
    """The fish seen from above, ``scale`` x its size about the centre of mass, in the
    inertial frame [m]: the body (a closed polygon from the nose, NOSE_AHEAD_M ahead of the
    centre of mass, to the tail joint l1 behind it, (11)) and the caudal fin (the segment l2
    at theta from the joint, (7)-(8), with its forked tip) as one polyline."""
    l1, l2 = l1 * scale, l2 * scale
    front, half = BODY_FRONT * scale, 0.5 * BODY_WIDTH * scale
    u = np.array([p[0] for p in BODY_PROFILE])
    w = np.array([p[1] for p in BODY_PROFILE]) * half
    xb = front - u * (front + l1)
    bx = np.concatenate([xb, xb[::-1]])
    by = np.concatenate([w, -w[::-1]])
    # the fin: joint -> tip, then the fork's two rays back from the tip
    ct, st = math.cos(theta), math.sin(theta)
    tip = np.array([-l1 - l2 * ct, -l2 * st])
    back = np.array([-ct, -st])                # along the fin, away from the body
    side = np.array([-st, ct])
    r1 = tip + FIN_SPAN * l2 * (0.35 * back + 0.5 * side)
    r2 = tip + FIN_SPAN * l2 * (0.35 * back - 0.5 * side)
    tx = np.array([-l1, tip[0], r1[0], tip[0], r2[0]])
    ty = np.array([0.0, tip[1], r1[1], tip[1], r2[1]])
    c, si = math.cos(psi), math.sin(psi)

    def tr(x, y):
        return X + c * x - si * y, Y + si * x + c * y

    return tr(bx, by), tr(tx, ty)


def draw_fish(ax, t, x, theta, every_s, params=None, color="0.3", scale=1.0):
    l1 = params.l1 if params else 0.07
    l2 = params.l2 if params else 0.05
    if every_s <= 0:
        return
    idx = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + TIME_EPS_S, every_s)))
    idx = idx[idx < len(t)]
    for i in idx:
        (bx, by), (tx, ty) = fish_outline(x[i, 0], x[i, 1], x[i, 2], theta[i], l1, l2, scale)
        ax.fill(bx, by, facecolor="0.88", edgecolor=color, lw=0.7, alpha=0.8, zorder=1.5)
        ax.plot(tx, ty, color=color, lw=1.2, zorder=1.5, solid_capstyle="round")


def path_figure(t, x, theta, *, title, desired=None, extra=(), params=None, every_s=None,
                tank=None, label="centre of mass", caption_text=None):
    """The path seen from above with fish outlines at intervals (as in the paper's Fig. 6).

    ``desired`` is (X, Y) of a desired path; ``extra`` a list of (X, Y, label, style);
    ``tank`` a TankSpec: its walls, and the region the centre of mass keeps to, are drawn."""
    fig, ax = plt.subplots(figsize=(9.5, 6))
    if tank is not None:
        draw_tank(ax, tank)
    if desired is not None:
        ax.plot(desired[0], desired[1], "k--", lw=1.2, label="desired path")
    ax.plot(x[:, 0], x[:, 1], "C0", lw=1.2, label=label)
    for X, Y, label, style in extra:
        ax.plot(X, Y, style, lw=1.0, label=label)
    extent = float(max(np.ptp(x[:, 0]), np.ptp(x[:, 1]), 1e-9))
    # in a tank the outlines are to scale: the clearance to a wall or an obstacle is what
    # the figure shows (a smaller outline would make it look larger than it is)
    scale = 1.0 if tank is not None else min(1.0, extent / OUTLINE_EXTENT_BODIES / FISH_LENGTH_M)
    if every_s is None:                 # about 12 outlines, none on top of the one before
        length = float(np.sum(np.hypot(np.diff(x[:, 0]), np.diff(x[:, 1]))))
        apart = OUTLINE_SPACING_BODIES * FISH_LENGTH_M * scale * (t[-1] - t[0]) / max(
            length, 1e-9)
        every_s = _nice(max(1.0, (t[-1] - t[0]) / 12, apart))
    draw_fish(ax, t, x, theta, every_s, params, scale=scale)
    ax.plot(x[0, 0], x[0, 1], "o", ms=9, mfc="none", mec="g", mew=2, zorder=5,
            label=f"start (t = {t[0]:g} s)")
    ax.plot(x[-1, 0], x[-1, 1], "s", ms=5, color="r", zorder=6,
            label=f"end (t = {t[-1]:g} s)")
    ax.set_aspect("equal", adjustable="box")          # the axes follow the data: no blank bands
    ax.margins(0.04)
    if tank is not None:             # the path and the walls near it, not the whole tank
        xs = np.concatenate([x[:, 0]] + ([desired[0]] if desired is not None else []))
        ys = np.concatenate([x[:, 1]] + ([desired[1]] if desired is not None else []))
        pad = TANK_VIEW_PAD_M
        ax.set_xlim(max(np.nanmin(xs) - pad, tank.x[0] - 0.05),
                    min(np.nanmax(xs) + pad, tank.x[1] + 0.05))
        ax.set_ylim(max(np.nanmin(ys) - pad, tank.y[0] - 0.05),
                    min(np.nanmax(ys) + pad, tank.y[1] + 0.05))
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fit_height(fig, ax)
    outlines = f"fish outlines every {every_s:g} s" + (f", drawn at {scale:.2g} x their size"
                                                       if scale < 1 else "")
    caption(fig, (caption_text or "") + ("; " if caption_text else "") + outlines)
    legend_outside(ax)
    return fig


#: a path figure's axes take about this fraction of its width (the legend beside them); its
#: height follows the data's aspect within these bounds [in]
AXES_WIDTH_FRACTION, MIN_HEIGHT_IN, MAX_HEIGHT_IN = 0.6, 2.9, 7.5


def fit_height(fig, ax):
    """The figure's height to the data's aspect (equal axes), so that no blank band is left
    above or below a wide path or beside a tall one."""
    ax.autoscale_view()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    w = fig.get_figwidth() * AXES_WIDTH_FRACTION
    h = w * (y1 - y0) / max(x1 - x0, 1e-12) + 1.6          # the title, labels and caption
    fig.set_size_inches(fig.get_figwidth(), min(MAX_HEIGHT_IN, max(MIN_HEIGHT_IN, h)))


def legend_outside(ax):
    """The legend to the right of the axes, off the data."""
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    # above the caption, whose text the layout does not see
    ax.figure.tight_layout(rect=(0, getattr(ax.figure, "caption_bottom", 0.0), 1, 1))


#: characters of an 8 pt caption line per inch of figure width (for the room it needs)
CAPTION_CHARS_PER_INCH = 17


def caption(fig, text):
    """A caption line under the axes (the verdict and how to read the figure)."""
    fig.text(0.01, 0.005, text, fontsize=8, ha="left", va="bottom", wrap=True)
    lines = math.ceil(len(text) / CAPTION_CHARS_PER_INCH / fig.get_figwidth())
    fig.caption_bottom = 0.03 * lines / (fig.get_figheight() / 6)   # the wrapped lines' room
    fig.subplots_adjust(bottom=0.11 + fig.caption_bottom)


def draw_tank(ax, tank):
    """The tank's walls (solid) and the allowed region of the centre of mass (dashed)."""
    (x0, x1), (y0, y1) = tank.x, tank.y
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "-", color="0.2", lw=2.0,
            label="tank walls")
    a0, a1, b0, b1 = tank.allowed
    ax.plot([a0, a1, a1, a0, a0], [b0, b0, b1, b1, b0], ":", color="0.45", lw=1.0,
            label=f"centre of mass's bound (walls less {tank.inset:g} m)")
    from fishocp.spec.constraints import of_tank

    for c in of_tank(tank):                 # each constraint draws itself
        c.draw(ax)


def states_figure(t, x, theta, theta_ddot, *, title, stall=None):
    """States over time: X, Y, ψ, v_cx, v_cy, ω_z and θ, θ̈."""
    fig, axes = plt.subplots(4, 2, figsize=(10, 9), sharex=True)
    for k, ax in enumerate(axes.flat[:6]):
        ax.plot(t, x[:, k], lw=0.8)
        ax.set_ylabel(f"{STATE_NAMES[k]} [{STATE_UNITS[k]}]")
    ax = axes.flat[6]
    ax.plot(t, np.degrees(theta), lw=0.8)
    if stall is not None:
        for b in stall:
            ax.axhline(math.degrees(b), color="r", ls="--", lw=0.8)
    ax.set_ylabel("theta [deg]")
    ax = axes.flat[7]
    ax.plot(t, theta_ddot, lw=0.8)
    ax.set_ylabel("theta_ddot [rad/s^2]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


#: an overlaid track sampled faster than this [Hz] is drawn as a line (a simulation), else as
#: dots (a camera)
DENSE_TRACK_HZ = 60.0
#: the resolution of the raster images [dpi] (print quality for a column-wide figure)
PNG_DPI = 150
#: the metadata that would date a figure's file, left out (and an SVG's ids salted alike)
UNDATED = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}
matplotlib.rcParams["svg.hashsalt"] = "fishocp"


def save(fig, path, formats=("png",)):
    """Write ``fig`` to ``path`` (its suffix replaced by each of ``formats``; any backend: no
    display is needed to save) and close it."""
    path = Path(path)
    for fmt in formats:
        # tight: the legend and an inset beside the axes are never cut; no date in a PDF or
        # an SVG, so that the same figure is the same file
        fig.savefig(path.with_suffix(f".{fmt}"), dpi=PNG_DPI if fmt == "png" else None,
                    bbox_inches="tight", pad_inches=0.08, metadata=UNDATED.get(fmt))
    plt.close(fig)


#: how overlaid tracks are told apart: a line's dashes, a camera's markers (at most this many)
TRACK_DASHES = ("--", "-.", ":")
TRACK_MARKERS = ("o", "s", "^")
MAX_TRACK_MARKERS = 400


def overlay_tracks(ax, result, tracks):
    """Measured centre-of-mass tracks (t, X, Y) over a path figure, as the paper's Fig. 3
    shows its experiment: each with the RMS distance from the result's centre of mass at the
    track's times within the horizon."""
    for k, tr in enumerate(tracks):
        src = Path(tr.source)
        label = f"{src.parent.name}/{src.stem}" if src.stem in ("path", "trajectory") else src.stem
        d = result.distance_to(tr)
        if d["rms_m"] is not None:
            label += f" (RMS {d['rms_m'] * 1e3:.3g} mm from the centre of mass)"
        else:
            label += " (outside the horizon)"
        dense = len(tr.t) > 1 and np.median(np.diff(tr.t)) < 1.0 / DENSE_TRACK_HZ
        color = f"C{3 + k}"
        if dense:            # a simulation's output: a line, each track its own dashes
            ax.plot(tr.X, tr.Y, TRACK_DASHES[k % len(TRACK_DASHES)], lw=1.6, color=color,
                    alpha=0.9, zorder=2.5, label=label)
        else:                # a camera's samples: hollow rings, thinned, beneath the plan
            step = max(1, len(tr.t) // MAX_TRACK_MARKERS)
            ax.plot(tr.X[::step], tr.Y[::step], TRACK_MARKERS[k % len(TRACK_MARKERS)], ms=3.5,
                    mfc="none", mec=color, mew=0.8, alpha=0.7, zorder=1.2,
                    label=label + (f", every {step}th sample" if step > 1 else ""))
    legend_outside(ax)


def inverse_figure(inv, *, stall, title):
    """θ(t) of the closed-form inverse against the stall bounds, reversal windows shaded, and the
    consistency residual d²θ/dt² − θ̈."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    t = inv.t
    a1.plot(t, np.degrees(inv.theta_raw), color="0.75", lw=0.8, label="(23) as computed")
    a1.plot(t, np.degrees(inv.theta), "C0", lw=1.0, label="theta (23), repaired at reversals")
    for b in stall:
        a1.axhline(math.degrees(b), color="r", ls="--", lw=0.8)
    a1.plot([], [], "r--", lw=0.8, label="stall bounds")
    for tr in inv.diagnostics["reversals"]["times_s"]:
        a1.axvline(tr, color="C1", lw=0.4, alpha=0.6)
    a1.plot([], [], color="C1", lw=0.6, label="tail reversals (0/0 in (23))")
    lo, hi = (math.degrees(b) for b in stall)
    a1.set_ylim(min(lo, np.degrees(np.nanmin(inv.theta))) - 5,
                max(hi, np.degrees(np.nanmax(inv.theta))) + 5)
    a1.set_ylabel("theta [deg]")
    a1.legend(fontsize=8, loc="upper right")
    a2.plot(t, inv.theta_ddot, "C2", lw=0.8)
    a2.set_ylabel("theta_ddot (24) [rad/s^2]")
    a3.plot(t, inv.consistency, "C3", lw=0.8)
    a3.set_ylabel("d2theta/dt2 - theta_ddot\n[rad/s^2]")
    a3.set_xlabel("t [s]")
    for ax in (a1, a2, a3):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figures(result, tracks=()) -> dict:
    """The figures of an API result (:mod:`fishocp.api`) by name, never shown; ``tracks``
    (:class:`fishocp.identification.track.Track`) are overlaid on the path figure of a simulation or a
    solve."""
    from fishocp.results.records import InverseResult, SimulationResult, SolveResult

    if isinstance(result, SolveResult):
        figs = solution_figures(result)
    elif isinstance(result, SimulationResult):
        figs = simulation_figures(result)
    else:
        figs = None
    if figs is not None:
        if tracks:
            overlay_tracks(figs["path"].axes[0], result, tracks)
        return figs
    if isinstance(result, InverseResult):
        p, tail = result.problem, result.problem.tail
        return {"inverse": inverse_figure(result.solution, stall=(tail.stall_min, tail.stall_max),
                                          title=f"{p.name}: closed-form inverse, sign rule "
                                                f"'{result.summary['sign_rule']}'")}
    raise TypeError(f"no figures for {type(result).__name__}")


def _law_line(law) -> str:
    d = law.describe()
    if d["type"] == "sinusoid":
        return (f"theta0 = {d['offset_deg']:.2f} deg, A = {d['amplitude_deg']:.2f} deg, "
                f"f = {d['frequency_hz']:.3g} Hz")
    return f"tail table ({d['knots']} knots)"


def simulation_figures(result) -> dict:
    """`simulate`: the path with fish outlines (and the fitted steady circle), the states."""
    problem, t = result.problem, result.t
    title = "Direct dynamics (13)-(16)"
    fig = path_figure(t, result.x, result.theta, title=title, params=problem.fish,
                      tank=problem.tank, caption_text=f"{problem.name}: "
                      f"{_law_line(result.tail)}, from the initial state")
    c = result.summary.get("steady_circle")
    if c:
        a = np.linspace(0, 2 * math.pi, 200)
        fig.axes[0].plot(c["center_m"][0] + c["radius_m"] * np.cos(a),
                         c["center_m"][1] + c["radius_m"] * np.sin(a), ":", color="C1",
                         lw=1, label=f"fitted circle R = {c['radius_m']:.3f} m")
        legend_outside(fig.axes[0])
    states = states_figure(t, result.x, result.theta, result.theta_ddot, title=title,
                           stall=(problem.tail.stall_min, problem.tail.stall_max))
    return {"path": fig, "states": states}


#: path.png's title for each verdict: what the drawn plan is
SOLUTION_TITLES = {
    "feasible": "Desired path and the plan (feasible: certified)",
    "infeasible": "Desired path and the closest path found (infeasible)",
    "undecided": "Desired path and the best plan found (undecided: not certified)",
}


def verdict_caption(result) -> str:
    """The verdict and its deviations as summary.json and the verdict line give them, each
    named: the plan's (collocation) and the servo frames' re-simulated."""
    s, tol = result.summary, result.problem.tolerance_m
    text = (f"{result.problem.name}: {result.status}; the plan's largest deviation "
            f"{s['max_deviation_m'] * 1000:.2f} mm")
    resim = (s.get("certificate") or {}).get("max_deviation_resimulated_m")
    if resim is not None:
        text += f", the servo frames' re-simulated {resim * 1000:.2f} mm"
    best = (s.get("search") or {}).get("best_max_deviation_m")
    if result.status == "infeasible" and best is not None and \
            abs(best - s["max_deviation_m"]) > 5e-5:      # the evidence is another solve's
        text += (f" (the closest path in the mean); the smallest worst-case deviation found "
                 f"{best * 1000:.2f} mm, re-simulated")
    return text + f"; tolerance {tol * 1000:g} mm"


def solution_figures(result) -> dict:
    """`solve` figures: desired vs closest path with fish outlines (and the servo frames
    re-simulated), the tail against its limits, and the deviation over time."""
    from fishocp.model.tail import ModulatedSinusoid

    problem = result.problem
    s = result.sample()                              # on the plan's output grid
    t = s["t"]
    x = np.column_stack([s[k] for k in ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")])
    # the distance from the desired path where it is scored (0 during a run-up, after a free
    # timing's end)
    deviation = np.nan_to_num(np.hypot(s["X"] - s["X_desired"], s["Y"] - s["Y_desired"]))
    tol = problem.tolerance_m
    extra = []
    cert = result.certificate
    if cert is not None and cert.resim is not None and cert.resim.success:
        extra.append((cert.resim.x[:, 0], cert.resim.x[:, 1], "servo frames, re-simulated",
                      "C2:"))
    fig = path_figure(t, x, s["theta"], desired=(s["X_desired"], s["Y_desired"]),
                      extra=extra, params=problem.fish, tank=problem.tank,
                      label="plan (collocation)", caption_text=verdict_caption(result),
                      title=SOLUTION_TITLES.get(result.status, SOLUTION_TITLES["undecided"]))
    ax = fig.axes[0]
    spans = _spans(deviation > tol)
    for k, (a, b) in enumerate(spans):           # outside the tolerance: thick red
        ax.plot(s["X"][a:b], s["Y"][a:b], "-", color="tab:red", lw=3.5, alpha=0.35, zorder=1,
                label="outside the tolerance" if k == 0 else None)
    i = int(np.argmax(deviation))
    ax.plot([s["X_desired"][i], s["X"][i]], [s["Y_desired"][i], s["Y"][i]], "r-",
            lw=2, label=f"largest deviation, t = {t[i]:.2f} s")
    legend_outside(ax)
    inset_at(ax, i, s, extra, deviation[i], tol)
    path_fig = fig

    tail = problem.tail
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    a1.plot(t, np.degrees(s["theta"]), "C0", lw=1)
    main = getattr(result.tail, "then", result.tail)    # the law after a run-up
    if isinstance(main, ModulatedSinusoid):    # the envelope it steers the stroke with
        env = np.degrees(main.envelope(t))
        env[:, t < result.runup_s] = np.nan
        a1.plot(t, env[0], "k", lw=1.2, label="offset theta0(t)")
        a1.plot(t, env[0] + env[3], "k:", lw=0.8, label="theta0(t) +- A(t)")
        a1.plot(t, env[0] - env[3], "k:", lw=0.8)
        a1.legend(fontsize=8, loc="best")
    for b in (tail.stall_min, tail.stall_max):
        a1.axhline(math.degrees(b), color="r", ls="--", lw=0.8)
    a1.set_ylabel("theta [deg]")
    a2.plot(t, np.degrees(s["theta_dot"]), "C1", lw=1)
    if tail.max_rate is not None:
        for b in (-tail.max_rate, tail.max_rate):
            a2.axhline(math.degrees(b), color="r", ls="--", lw=0.8)
    a2.set_ylabel("theta_dot [deg/s]")
    a3.plot(t, deviation * 1000, "C3", lw=1, label="distance from the desired path")
    a3.axhline(tol * 1000, color="k", ls="--", lw=0.8, label="tolerance")
    for k, (a, b) in enumerate(spans):
        for ax_ in (a1, a2, a3):
            ax_.axvspan(t[a], t[b - 1], color="tab:red", alpha=0.12, lw=0,
                        label="outside the tolerance" if (k == 0 and ax_ is a3) else None)
    if result.runup_s > 0:
        for ax_ in (a1, a2, a3):
            ax_.axvspan(0.0, result.runup_s, color="0.5", alpha=0.12, lw=0,
                        label="run-up from rest (not scored)" if ax_ is a3 else None)
    a3.set_ylabel("deviation [mm]")
    a3.set_xlabel("t [s]")
    a3.legend(fontsize=8)
    for ax in (a1, a2, a3):
        ax.grid(alpha=0.3)
    fig.suptitle("Tail profile against its limits, and the deviation", fontsize=10)
    fig.tight_layout()
    caption(fig, f"{verdict_caption(result)}; {law_text(result.summary['tail']['law'])}")
    return {"path": path_fig, "tail": fig}


#: an inset magnifies the largest deviation when it is smaller than this fraction of the plot
INSET_BELOW_FRACTION = 0.02
#: the inset's size [in]
INSET_SIZE_IN = 2.0


def inset_at(ax, i, s, extra, dev, tol):
    """A magnified view of the largest deviation (sample ``i``), to the right of the legend,
    when it is smaller than INSET_BELOW_FRACTION of the plot: the desired path, the plan, the
    re-simulated frames and the deviation at the scale of the tolerance; a grey box on the
    path shows where it is."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if not dev > 0 or dev >= INSET_BELOW_FRACTION * max(x1 - x0, y1 - y0):
        return None
    fig = ax.figure
    fig.canvas.draw()                                 # where the legend ended up
    inv = fig.transFigure.inverted()
    leg = ax.get_legend()
    right = (leg.get_window_extent().transformed(inv).x1 if leg is not None
             else ax.get_position().x1)
    top = ax.get_position().y1
    w, h = INSET_SIZE_IN / fig.get_figwidth(), INSET_SIZE_IN / fig.get_figheight()
    inset = fig.add_axes([right + 0.6 / fig.get_figwidth(), top - h, w, h])
    cx, cy = 0.5 * (s["X"][i] + s["X_desired"][i]), 0.5 * (s["Y"][i] + s["Y_desired"][i])
    half = max(2.0 * dev, 0.6 * tol)
    inset.plot(s["X_desired"], s["Y_desired"], "k--", lw=1.0)
    inset.plot(s["X"], s["Y"], "C0", lw=1.0)
    for X, Y, _, style in extra:
        inset.plot(X, Y, style, lw=1.0)
    inset.plot([s["X_desired"][i], s["X"][i]], [s["Y_desired"][i], s["Y"][i]], "r-", lw=2)
    inset.set_xlim(cx - half, cx + half)
    inset.set_ylim(cy - half, cy + half)
    inset.set_aspect("equal", adjustable="box")
    inset.tick_params(labelsize=6)
    for axis in (inset.xaxis, inset.yaxis):
        axis.set_major_locator(matplotlib.ticker.MaxNLocator(3))
    inset.set_title(f"the grey box, magnified {(x1 - x0) / (2 * half):.0f}x:\nthe largest "
                    f"deviation, {dev * 1e3:.3g} mm", fontsize=7)
    inset.grid(alpha=0.3)
    shown = ax.indicate_inset([cx - half, cy - half, 2 * half, 2 * half], inset,
                              edgecolor="0.35")
    lines = shown.connectors if hasattr(shown, "connectors") else shown[1]   # matplotlib < 3.10
    for line in lines or ():                           # the box only: no lines across the legend
        line.set_visible(False)
    return inset


def _spans(mask) -> list[tuple[int, int]]:
    """[start, end) index ranges where ``mask`` holds."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))
