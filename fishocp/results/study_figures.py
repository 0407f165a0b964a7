"""The figures of studies and loops: a sweep's verdicts, a robustness study's deviations, a
closed loop's track and an identification's fit, with their tolerance bands and insets."""
from __future__ import annotations

import math

import numpy as np

from fishocp.results.plots import MAX_HEIGHT_IN, MIN_HEIGHT_IN, matplotlib, plt

#: how each verdict of a sweep is drawn: (marker, colour, label)
VERDICT_STYLE = {"feasible": ("o", "tab:green", "feasible"),
                 "infeasible": ("x", "tab:red", "infeasible"),
                 "undecided": ("s", "0.6", "undecided"),
                 "error": ("^", "black", "error")}


def _label(key: str) -> str:
    """An axis label: the dotted key and its unit, from the problem format's reference (or a
    fish parameter's metadata)."""
    import dataclasses
    import re

    from fishocp.model.params import FishParams
    from fishocp.spec.schema import SCHEMA

    head, _, name = key.partition(".")
    if head == "fish":
        units = {f.name: f.metadata["unit"] for f in dataclasses.fields(FishParams)}
        unit = units.get(name)
    else:
        found = re.search(r"\[([^\]]+)\]", SCHEMA[key].meaning) if key in SCHEMA else None
        unit = found.group(1) if found else None
    return f"{key} [{unit}]" if unit and unit != "-" else key


def sweep_figure(keys, values, rows, tolerance):
    """One varied key: the largest deviation against its value, the tolerance line, each
    verdict marked.  Two keys: the verdict map over the grid (the feasibility envelope) with
    the boundary of the feasible region drawn.  More keys: the deviation against the case."""
    fig, ax = plt.subplots(figsize=(7.6, 4.4), constrained_layout=True)
    numeric = all(isinstance(r["values"][k], (int, float)) and not isinstance(
        r["values"][k], bool) for r in rows for k in keys)
    if len(keys) == 2 and numeric:
        k1, k2 = keys
        for status, (m, c, lab) in VERDICT_STYLE.items():
            pts = [(r["values"][k1], r["values"][k2]) for r in rows if r["status"] == status]
            if pts:
                a = np.array(pts)
                ax.scatter(a[:, 0], a[:, 1], marker=m, color=c, label=lab, s=48, zorder=3,
                           linewidths=2.0 if m == "x" else None, clip_on=False)
        xs = sorted({v[k1] for v in values})
        ys = sorted({v[k2] for v in values})
        z = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            if r["status"] in ("feasible", "infeasible"):
                z[ys.index(r["values"][k2]), xs.index(r["values"][k1])] = \
                    1.0 if r["status"] == "feasible" else 0.0
        if len(xs) > 1 and len(ys) > 1 and np.nanmin(z) < 0.5 < np.nanmax(z):
            ax.contour(xs, ys, np.ma.masked_invalid(z), levels=[0.5], colors="0.3",
                       linestyles="--", linewidths=1.2)
            ax.plot([], [], "--", color="0.3", label="boundary of the feasible region")
        for lim, vs in ((ax.set_xlim, xs), (ax.set_ylim, ys)):   # the edge markers whole
            pad = 0.06 * ((vs[-1] - vs[0]) or 1.0)
            lim(vs[0] - pad, vs[-1] + pad)
        ax.set_xlabel(_label(k1))
        ax.set_ylabel(_label(k2))
        ax.set_title("Verdict of each case (feasibility envelope)")
    else:
        if len(keys) == 1 and numeric:
            x = lambda r: r["values"][keys[0]]          # noqa: E731
            ax.set_xlabel(_label(keys[0]))
        else:
            x = lambda r: r["index"]                    # noqa: E731
            ax.set_xlabel("case (" + ", ".join(keys) + ")")
        pts = sorted(rows, key=x)
        ax.plot([x(r) for r in pts], [1e3 * r["max_deviation_m"] for r in pts], "-",
                color="0.7", zorder=1)
        for status, (m, c, lab) in VERDICT_STYLE.items():
            sel = [r for r in pts if r["status"] == status and
                   math.isfinite(r["max_deviation_m"] or math.nan)]
            if sel:
                ax.scatter([x(r) for r in sel], [1e3 * r["max_deviation_m"] for r in sel],
                           marker=m, color=c, label=lab, s=48, zorder=3,
                           linewidths=2.0 if m == "x" else None, clip_on=False)
        ax.axhline(1e3 * tolerance, color="tab:blue", ls=":", label="tolerance_m")
        ax.set_yscale("log")
        ax.set_ylabel("largest deviation from the path [mm]")
        ax.set_title("Largest deviation of the closest feasible path")
    ax.margins(0.06)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(alpha=0.3)
    return fig


#: robust.png labels every case up to this many (beyond, the best and the worst); its axes'
#: width [in]
MAX_CASE_LABELS = 16
ROBUST_AXES_WIDTH_IN = 4.6


def tolerance_band(ax, X, Y, tol, **kw):
    """The band within ``tol`` [m] of the path (X, Y), a polygon of its two offset curves
    (NaN samples, where nothing is scored, left out)."""
    ok = np.isfinite(X) & np.isfinite(Y)
    X, Y = np.asarray(X)[ok], np.asarray(Y)[ok]
    if len(X) < 2:
        return
    dx, dy = np.gradient(X), np.gradient(Y)
    n = np.hypot(dx, dy)
    n[n == 0] = 1.0
    nx, ny = -dy / n, dx / n
    ax.fill(np.concatenate([X + tol * nx, (X - tol * nx)[::-1]]),
            np.concatenate([Y + tol * ny, (Y - tol * ny)[::-1]]), lw=0, **kw)


def robust_figure(keys, rows, plan, closed_loop: bool = False, tolerance=None):
    """The fan: the desired path with its tolerance band and each case's open-loop
    re-simulation of the servo frames (``closed_loop``: its path with the controller in the
    loop), coloured by its largest deviation and labelled by its values."""
    ok = [r for r in rows if r["status"] == "done" and r.get("_path")]
    xs = np.concatenate([np.asarray(plan.X_desired, float)] + [np.asarray(r["_path"][0], float)
                                                               for r in ok])
    ys = np.concatenate([np.asarray(plan.Y_desired, float)] + [np.asarray(r["_path"][1], float)
                                                               for r in ok])
    aspect = (np.nanmax(ys) - np.nanmin(ys)) / max(np.nanmax(xs) - np.nanmin(xs), 1e-9)
    height = min(MAX_HEIGHT_IN, max(MIN_HEIGHT_IN + 0.6, ROBUST_AXES_WIDTH_IN * aspect + 1.3))
    fig, ax = plt.subplots(figsize=(9.0, height), constrained_layout=True)
    if tolerance:
        tolerance_band(ax, plan.X_desired, plan.Y_desired, tolerance, color="0.5", alpha=0.18,
                       label=f"within the tolerance ({tolerance * 1e3:g} mm)")
    ax.plot(plan.X_desired, plan.Y_desired, "k--", lw=1.2, label="desired path", zorder=3)
    if ok:
        devs = np.array([r["max_deviation_m"] for r in ok]) * 1e3
        norm = matplotlib.colors.Normalize(vmin=devs.min(), vmax=max(devs.max(),
                                                                      devs.min() + 1e-9))
        cmap = matplotlib.colormaps["viridis"]
        order = np.argsort(devs)
        named = set(order) if len(ok) <= MAX_CASE_LABELS else {order[0], order[-1]}
        for j in order[::-1]:                        # the worst in the legend first
            r, d = ok[j], devs[j]
            shown = ", ".join(f"{k} = {r['values'][k]:.4g}" for k in keys)
            tag = (" (worst)" if j == order[-1] and len(ok) > 1 else
                   " (best)" if j == order[0] and len(ok) > 1 else "")
            ax.plot(r["_path"][0], r["_path"][1], color=cmap(norm(d)), lw=0.9, alpha=0.8,
                    label=f"{shown}: {d:.3g} mm{tag}" if j in named else None)
        sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, ax=ax, label="largest deviation [mm]", pad=0.01, shrink=0.85,
                     aspect=25)
        if len(ok) > MAX_CASE_LABELS:
            ax.plot([], [], " ", label=f"(the other {len(ok) - 2} cases by colour)")
    ax.set_aspect("equal", adjustable="box")
    ax.margins(0.04)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(f"The plan closed loop, {len(rows)} true fish" if closed_loop else
                 f"Servo frames re-simulated open loop, {len(rows)} fish variants")
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="outside right upper")
    ax.grid(alpha=0.3)
    return fig


def closed_loop_figure(cl):
    """The closed loop (:class:`fishocp.control.record.ClosedLoopResult`): the true fish's path
    closed and open loop over the desired one; their deviations over time with the
    tolerance and the re-plans."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    Xd, Yd = cl.desired
    tol = cl.summary["tolerance_m"]
    a.plot(Xd, Yd, "k--", lw=1.2, label="desired path")
    a.plot(cl.x_open[:, 0], cl.x_open[:, 1], "-", color="tab:red", lw=1.0, alpha=0.8,
           label=f"open loop ({cl.summary['open_loop_max_deviation_m'] * 1e3:.3g} mm)")
    a.plot(cl.x[:, 0], cl.x[:, 1], "-", color="tab:blue", lw=1.2,
           label=f"closed loop ({cl.summary['max_deviation_m'] * 1e3:.3g} mm)")
    a.plot(cl.x[0, 0], cl.x[0, 1], "o", mfc="none", color="k", label="put at rest")
    if cl.summary.get("tank"):             # the walls, margins and obstacles in view
        from fishocp.model.parts import TankSpec
        from fishocp.results.plots import draw_tank

        xl, yl = a.get_xlim(), a.get_ylim()
        draw_tank(a, TankSpec.from_summary(cl.summary["tank"]))
        a.set_xlim(xl)
        a.set_ylim(yl)
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("X [m]")
    a.set_ylabel("Y [m]")
    a.legend(fontsize=8, loc="best")
    a.grid(alpha=0.3)
    a.set_title("The true fish, closed and open loop")
    Xo, Yo = cl.desired_open if cl.desired_open is not None else (Xd, Yd)
    dev = np.hypot(cl.x[:, 0] - Xd, cl.x[:, 1] - Yd) * 1e3
    dev_o = np.hypot(cl.x_open[:, 0] - Xo, cl.x_open[:, 1] - Yo) * 1e3
    b.plot(cl.t, dev_o, color="tab:red", lw=1.0, label="open loop")
    b.plot(cl.t, dev, color="tab:blue", lw=1.2, label="closed loop")
    b.axhline(tol * 1e3, color="k", ls=":", lw=1.0, label=f"tolerance {tol * 1e3:g} mm")
    runup = cl.summary.get("runup_s") or 0.0
    if runup > 0:
        b.axvspan(0.0, runup, color="0.9", label="run-up (not scored)")
    missed = [r["t"] for r in cl.replans if r.get("missed")]
    if missed:
        b.plot(missed, np.zeros(len(missed)), "x", color="tab:orange",
               label="deadline missed")
    b.set_xlabel("t [s]")
    b.set_ylabel("distance from the desired path [mm]")
    b.set_ylim(bottom=0.0)
    b.legend(fontsize=8, loc="best")
    b.grid(alpha=0.3)
    c = cl.summary["camera"]
    b.set_title(f"camera {c['rate_hz']:g} Hz, latency {c['latency_s']:g} s, noise "
                f"{c['noise_m'] * 1e3:g} mm; re-plans at {cl.summary['replan_hz']:g} Hz")
    return fig


def identify_figure(ident, track):
    """Tracked and fitted centre-of-mass paths, and the residual (fitted - tracked) over
    time."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    a.plot(track.X, track.Y, ".", ms=2.5, color="0.55", label="tracked")
    a.plot(ident.fitted[:, 0], ident.fitted[:, 1], "-", color="tab:blue", lw=1.2,
           label="fitted model")
    a.plot(track.X[0], track.Y[0], "o", mfc="none", color="k", label="first sample")
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("X [m]")
    a.set_ylabel("Y [m]")
    shown = ", ".join(f"{n} = {ident.values[n]:.4g}" for n in ident.names)
    a.set_title(f"Tracked and fitted path ({shown})")
    a.legend(fontsize=8, loc="best")
    a.grid(alpha=0.3)
    b.plot(ident.t, 1e3 * ident.residual[:, 0], lw=0.8, label="X")
    b.plot(ident.t, 1e3 * ident.residual[:, 1], lw=0.8, label="Y")
    b.set_xlabel("t [s]")
    b.set_ylabel("fitted - tracked [mm]")
    b.set_title(f"Residual, RMS {ident.residual_rms_m * 1e3:.3g} mm")
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    return fig
