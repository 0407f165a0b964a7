"""The certificate behind a ``feasible`` verdict.

A plan is only as good as what the fish does with it.  :func:`certify` takes the tail law a
solve found and decides on what the servo will execute:

1. the servo frames at the export rate (:func:`fishocp.model.servo.frames`), exactly those that
   ``servo.csv`` holds; with a servo calibration, as the servo receives them: pulse widths
   rounded to the firmware's resolution and mapped back through the calibration
   (:func:`fishocp.model.servo.received`);
2. the profile the servo executes through them (:data:`fishocp.model.servo.SERVO_MODEL`), whose
   θ, |θ̇| and |θ̈| extremes are found exactly and compared with the stall, rate and
   acceleration limits at every instant; the frames' energy above ``tail.bandwidth_hz``
   (:func:`fishocp.model.servo.energy_above`) against
   :data:`~fishocp.model.parts.BAND_ENERGY_MAX` (without a band, the energy above the model's
   validated :data:`~fishocp.model.parts.VALIDATED_BAND_HZ` is reported, not held);
3. the direct dynamics (13)-(16), integrated by CVODES (:func:`fishocp.sim.simulate.simulate`,
   at its simulation tolerances, with the unsmoothed model) from the plan's state at t = 0
   under that profile; the distance from the desired path at every output sample.

The plan is certified when the integrated path stays within ``tolerance_m`` of the desired
path at every sample and the executed profile is inside every limit.  Nothing of the
collocation enters but the tail law and the initial state: a certificate does not depend on
whether Ipopt converged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fishocp.spec.constraints import of_tank
from fishocp.model.parts import BAND_ENERGY_MAX, LIMIT_SLACK, VALIDATED_BAND_HZ
from fishocp.model.fish import FishModel
from fishocp.model.params import FishParams
from fishocp.model.servo import (Extremes, band_text, energy_above, extremes, frames, received,
                                servo_law)
from fishocp.sim.simulate import Trajectory, simulate



class Verdicts:
    """What a certificate's figures say, for the in-memory :class:`Certificate` and the one
    a result folder keeps (:class:`fishocp.results.records.CertificateRecord`): both have
    ``max_deviation_m``, ``tolerance_m`` [m] and ``violations``."""

    @property
    def within_tolerance(self) -> bool:
        return bool(self.max_deviation_m <= self.tolerance_m)

    @property
    def within_limits(self) -> bool:
        return not self.violations


@dataclass
class Certificate(Verdicts):
    """Outcome of :func:`certify`.  ``ok``: within the tolerance and every limit."""

    ok: bool
    message: str
    rate_hz: float
    t_frames: np.ndarray                 # [s]
    theta_frames: np.ndarray             # [rad]
    resim: Trajectory
    deviation: np.ndarray                # [m] at the output samples
    max_deviation_m: float
    time_of_max_deviation_s: float
    tolerance_m: float
    extremes: Extremes | None
    margins: dict = field(default_factory=dict)   # limit key -> margin (deg, deg/s, deg/s²)
    violations: list = field(default_factory=list)
    walls: list = field(default_factory=list)      # the tank's walls crossed (TankSpec.outside)
    end_gap_m: float | None = None                 # closest approach to the end to reach [m]
    calibration: dict | None = None                # the frames quantised through it (None: not)
    quantisation_deg: float = 0.0                  # largest |received - planned| frame [deg]
    bandwidth_hz: float | None = None              # tail.bandwidth_hz (None: none kept)
    energy_above_band: float | None = None         # fraction of the frames' energy above the
    #                                                band, or the validated band without one

    @property
    def band_hz(self) -> float:
        """The band :attr:`energy_above_band` is measured against [Hz]."""
        return VALIDATED_BAND_HZ if self.bandwidth_hz is None else self.bandwidth_hz

    @property
    def within_validated_band(self) -> bool | None:
        """At most :data:`BAND_ENERGY_MAX` of the frames' energy above the validated band."""
        if self.energy_above_band is None:
            return None
        return self.band_hz <= VALIDATED_BAND_HZ and self.energy_above_band <= BAND_ENERGY_MAX

    def summary(self) -> dict:
        """What summary.json's ``certificate`` holds."""
        ex = self.extremes
        return {
            "certified": self.ok, "message": self.message,
            "frame_rate_hz": self.rate_hz, "frames": int(len(self.t_frames)),
            "servo_model": "not-a-knot cubic spline through the frames",
            "integrator": "CVODES BDF, rtol 1e-10, atol 1e-12, unsmoothed model",
            "max_deviation_resimulated_m": self.max_deviation_m,
            "time_of_max_deviation_s": self.time_of_max_deviation_s,
            "tolerance_m": self.tolerance_m,
            "within_tolerance": self.within_tolerance,
            "within_limits": self.within_limits,
            "limit_margins": self.margins,
            "violations": self.violations,
            **({} if self.end_gap_m is None else {"closest_to_path_end_m": self.end_gap_m}),
            **({} if self.calibration is None else {
                "frames_as_received": "pulse widths rounded to "
                f"{self.calibration.get('resolution_us', 1.0):g} us and mapped back through "
                "the calibration", "max_quantisation_deg": self.quantisation_deg}),
            **({} if self.energy_above_band is None else {"energy_above_band": {
                "bandwidth_hz": self.band_hz, "fraction": self.energy_above_band,
                "max_fraction": BAND_ENERGY_MAX,
                "held": self.bandwidth_hz is not None,
                "band": "tail.bandwidth_hz" if self.bandwidth_hz is not None else
                "the model's validated range (reported, not held: tail.bandwidth_hz holds it)",
                "within_validated_band": self.within_validated_band,
                "measure": "periodogram of the servo frames, mean removed, no window"}}),
            "executed_profile": None if ex is None else {
                "theta_range_deg": [math.degrees(ex.theta_min), math.degrees(ex.theta_max)],
                "max_abs_rate_deg_s": math.degrees(ex.max_abs_rate),
                "max_abs_accel_deg_s2": math.degrees(ex.max_abs_accel)},
        }


def certify(params: FishParams, law, x0, desired, t, *, tolerance: float,
            stall: tuple[float, float], max_rate: float | None, max_accel: float | None,
            rate_hz: float, tank=None, end=None, calibration: dict | None = None,
            constraints=None, bandwidth: float | None = None) -> Certificate:
    """Certify the tail law ``law`` from the state ``x0`` at t = 0 (where the servo frames
    start: the fish at rest before a run-up) against the desired path sampled at ``t`` (a
    :class:`~fishocp.model.paths.PathSample` whose X, Y are NaN where nothing is scored: a run-up,
    or a free timing's fish past the curve's end).  Limits in rad, rad/s, rad/s² (None: no
    limit); ``rate_hz`` the servo frame rate; ``tolerance`` [m]; ``tank`` a
    :class:`~fishocp.model.parts.TankSpec` whose allowed region the re-simulated centre of mass must
    not leave at any sample; ``end`` (X, Y) [m] a point the re-simulated fish must come
    within the tolerance of by the last sample (the end of a free timing's curve);
    ``calibration`` (``export.calibration``) the servo's pulse map: the frames are certified
    as the servo receives them (quantised to its resolution, :func:`fishocp.model.servo.received`);
    ``constraints`` the problem's list (:func:`fishocp.spec.constraints.of_problem`; None: the
    tank's), each checked on the re-simulated states; ``bandwidth`` [Hz] ``tail.bandwidth_hz``
    (None: no band)."""
    t = np.asarray(t, float)
    tf, planned = frames(law, float(t[-1]), rate_hz)
    thf = received(calibration, planned)
    quant = float(np.degrees(np.max(np.abs(thf - planned)))) if calibration else 0.0
    executed = servo_law(tf, thf)
    ex = extremes(executed, 0.0, float(tf[-1]))
    lo, hi = stall
    checks = [("tail.stall_deg (max)", hi - ex.theta_max, hi, ex.t_theta_max, "deg"),
              ("tail.stall_deg (min)", ex.theta_min - lo, lo, ex.t_theta_min, "deg")]
    if max_rate is not None:
        checks.append(("tail.max_rate_deg_s", max_rate - ex.max_abs_rate, max_rate, ex.t_rate,
                       "deg/s"))
    if max_accel is not None:
        checks.append(("tail.max_accel_deg_s2", max_accel - ex.max_abs_accel, max_accel,
                       ex.t_accel, "deg/s^2"))
    margins, violations = {}, []
    for name, margin, limit, when, unit in checks:
        margins[name] = math.degrees(margin)
        if margin < -LIMIT_SLACK * abs(limit):
            violations.append(f"{name}: the executed profile exceeds it by "
                              f"{math.degrees(-margin):.3g} {unit} at t = {when:.2f} s")
    band = energy_above(tf, thf, VALIDATED_BAND_HZ if bandwidth is None else bandwidth)
    if bandwidth is not None and band > BAND_ENERGY_MAX:
        violations.append(band_text(band, bandwidth))
    sim = simulate(FishModel(params), executed, x0, t)
    if not sim.success:
        dev = np.full(len(t), np.inf)
        return Certificate(False, f"not certified: the re-simulation failed ({sim.message})",
                           rate_hz, tf, thf, sim, dev, math.inf, math.nan, tolerance, ex, margins,
                           violations, calibration=calibration, quantisation_deg=quant,
                           bandwidth_hz=bandwidth, energy_above_band=band)
    dev = np.hypot(sim.x[:, 0] - np.asarray(desired.X, float),
                   sim.x[:, 1] - np.asarray(desired.Y, float))
    dev = np.where(np.isnan(dev), 0.0, dev)          # unscored samples
    cons = {c.key: c for c in (of_tank(tank) if constraints is None else constraints)}
    walls = [v for c in cons.values() for v in c.check(t, sim.x.T)]   # walls, obstacles, ...
    violations += [f"{w['wall']}: the re-simulated fish {cons[w['wall']].breach} "
                   f"{cons[w['wall']].breach_text(w)} at t = {w['at_s']:.2f} s" for w in walls]
    end_gap = None
    if end is not None:
        end_gap = float(np.min(np.hypot(sim.x[:, 0] - end[0], sim.x[:, 1] - end[1])))
        if end_gap > tolerance:
            violations.append(f"the re-simulated fish does not reach the path's end by "
                              f"t = {t[-1]:.2f} s (it comes within {end_gap * 1e3:.3g} mm)")
    i = int(np.argmax(dev))
    mx, when = float(dev[i]), float(t[i])
    ok = mx <= tolerance and not violations
    frames_txt = (f"the {rate_hz:g} Hz servo frames, re-simulated," if calibration is None else
                  f"the {rate_hz:g} Hz servo frames as the servo receives them (pulses of "
                  f"{calibration.get('resolution_us', 1.0):g} us, up to {quant:.2g} deg from the "
                  "plan), re-simulated,")
    if ok:
        limit = {name: abs(math.degrees(lim)) for name, _, lim, _, _ in checks}
        unit = {name: u for name, _, _, _, u in checks}
        key = min(margins, key=lambda k: margins[k] / limit[k])      # relative to the limit
        msg = (f"certified: {frames_txt} stay within {mx * 1e3:.3g} mm of the path (tolerance "
               f"{tolerance * 1e3:g} mm) and inside every tail limit (closest: {key}, "
               f"{margins[key]:.3g} {unit[key]} inside)" +
               ((" and the tank's walls" + (" and obstacles" if tank.obstacles else "") +
                 (" and keep-out zones" if tank.keep_out else ""))
                if tank is not None else "") +
               "".join(f" and {k}" for k in cons if k.startswith("limits.")))
    else:
        why = []
        if mx > tolerance:
            why.append(f"{frames_txt} leave the path by {mx * 1e3:.3g} mm at t = {when:.2f} s "
                       f"(tolerance {tolerance * 1e3:g} mm)")
        why += violations
        msg = "not certified: " + "; ".join(why)
    return Certificate(ok, msg, rate_hz, tf, thf, sim, dev, mx, when, tolerance, ex, margins,
                       violations, walls, end_gap, calibration, quant, bandwidth, band)
