"""The one symbolic model of the fish, in CasADi SX.

Every method of the package (direct simulation, the closed-form inverse, the collocation NLP)
calls the functions built here; the equations are typed once.

State and input
---------------

=====  ========  ======  ==========================================================
index  symbol    unit    meaning / sign convention
=====  ========  ======  ==========================================================
0      X         m       centre of mass, inertial frame (Fig. 2)
1      Y         m       centre of mass, inertial frame; X, Y, Z right-handed, Z up
2      ψ (psi)   rad     heading of the body x axis from the inertial X axis,
                         positive counter-clockwise seen from above
3      v_cx      m/s     surge velocity, body frame, positive forwards (head)
4      v_cy      m/s     sway velocity, body frame, positive to the fish's left
5      ω_z       rad/s   yaw rate, ψ̇, positive counter-clockwise
=====  ========  ======  ==========================================================

Inputs: the tail angle θ [rad] (positive counter-clockwise seen from above, i.e. the tail,
which points backwards, swings to the fish's *right* for θ > 0, eq. (11)) and its angular
acceleration θ̈ [rad/s²].  Thrust (7)-(8) and moment (12) are driven by θ̈.

Smoothness
----------
‖v_c‖, |ω_z| and the angle of attack β (3) are not differentiable at zero.  The model is built
with smooth surrogates

* ‖v_c‖ ≈ sqrt(v_cx² + v_cy² + ε_v²),
* |ω_z| ≈ sqrt(ω_z² + ε_ω²),
* β = atan2(v_cy, v_cx) = 2 atan(v_cy / (‖v_c‖ + v_cx)) (the half-angle form, quadrant-correct
  and, with ε_v > 0, finite at rest; every β term is multiplied by ‖v_c‖ and vanishes there).

The surrogate errors are bounded by ε_v and ε_ω.  Simulation uses ε = 1e-9; the NLP uses larger
values given by its ``method`` options, and reports their effect.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca

from fishocp.model.params import Coefficients, FishParams

STATE_NAMES = ("X", "Y", "psi", "v_cx", "v_cy", "omega_z")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
NX = len(STATE_NAMES)
SIM_EPS = 1e-9


@dataclass(frozen=True)
class FishModel:
    """Symbolic model for one parameter set and one choice of smoothing constants.

    Parameters
    ----------
    params : FishParams
        Table I values (SI).
    eps_v : float
        Smoothing of ‖v_c‖ [m/s].
    eps_w : float
        Smoothing of |ω_z| [rad/s].
    """

    params: FishParams = field(default_factory=FishParams)
    eps_v: float = SIM_EPS
    eps_w: float = SIM_EPS

    @cached_property
    def coef(self) -> Coefficients:
        return Coefficients.from_params(self.params)

    # ---------------------------------------------------------------- building blocks
    def _norm_v(self, vx, vy):
        return ca.sqrt(vx ** 2 + vy ** 2 + self.eps_v ** 2)

    def _abs_w(self, w):
        return ca.sqrt(w ** 2 + self.eps_w ** 2)

    def _beta(self, vx, vy):
        """Angle of attack β = atan2(v_cy, v_cx) (3), half-angle form [rad]."""
        return 2.0 * ca.atan(vy / (self._norm_v(vx, vy) + vx))

    def _hydro(self, vx, vy, w, k: Coefficients | None = None):
        """Drag/lift/moment terms of (13)-(15) without the tail: returns
        (a_x, a_y, a_w) such that m1 v̇cx = a_x - c3 θ̈ sinθ, m2 v̇cy = a_y + c3 θ̈ cosθ and
        ω̇ = a_w - c5 θ̈ cosθ - c6 θ̈, eqs (3), (4), (13)-(15); ``k`` the coefficients
        (default this model's)."""
        k = self.coef if k is None else k
        n = self._norm_v(vx, vy)
        beta = self._beta(vx, vy)
        a_x = k.m2 * vy * w - k.c1 * vx * n + k.c2 * vy * n * beta
        a_y = -k.m1 * vx * w - k.c1 * vy * n - k.c2 * vx * n * beta
        a_w = (k.m1 - k.m2) / k.J * vx * vy - k.c4 * w * self._abs_w(w)
        return a_x, a_y, a_w

    # ---------------------------------------------------------------- symbols
    @cached_property
    def _sym(self):
        return {
            "x": ca.SX.sym("x", NX),
            "theta": ca.SX.sym("theta"),
            "theta_ddot": ca.SX.sym("theta_ddot"),
            "vel": ca.SX.sym("vel", 3),   # [v_cx, v_cy, omega_z]
            "acc": ca.SX.sym("acc", 3),   # [v̇_cx, v̇_cy, ω̇_z]
            "pd": ca.SX.sym("pd", 4),     # [Ẋ, Ẏ, Ẍ, Ÿ]
            "psi": ca.SX.sym("psi"),
            "sign": ca.SX.sym("sign"),
        }

    # ---------------------------------------------------------------- direct dynamics
    def _rhs(self, x, th, thdd, k: Coefficients):
        """ẋ for the coefficients ``k``: eqs (13)-(15) for the body velocities and (16) for
        the position."""
        psi, vx, vy, w = x[2], x[3], x[4], x[5]
        a_x, a_y, a_w = self._hydro(vx, vy, w, k)
        vx_dot = (a_x - k.c3 * thdd * ca.sin(th)) / k.m1                       # (13)
        vy_dot = (a_y + k.c3 * thdd * ca.cos(th)) / k.m2                       # (14)
        w_dot = a_w - k.c5 * thdd * ca.cos(th) - k.c6 * thdd                   # (15)
        X_dot = ca.cos(psi) * vx - ca.sin(psi) * vy                            # (16)
        Y_dot = ca.sin(psi) * vx + ca.cos(psi) * vy
        return ca.vertcat(X_dot, Y_dot, w, vx_dot, vy_dot, w_dot)

    @cached_property
    def f(self) -> ca.Function:
        """ẋ = f(x, θ, θ̈): eqs (13)-(15) for the body velocities and (16) for the position."""
        s = self._sym
        x, th, thdd = s["x"], s["theta"], s["theta_ddot"]
        xdot = self._rhs(x, th, thdd, self.coef)
        return ca.Function("f", [x, th, thdd], [xdot], ["x", "theta", "theta_ddot"], ["xdot"])

    def f_with(self, names) -> ca.Function:
        """ẋ = f(x, θ, θ̈, p): the same equations with the fish parameters ``names`` (fields
        of :class:`~fishocp.model.params.FishParams`) as the symbolic input ``p`` and the others at
        this model's values — for identification; the coefficients (30)-(38) are computed from
        them as always."""
        import dataclasses
        import types

        names = list(names)
        p = ca.SX.sym("p", len(names))
        values = {f.name: getattr(self.params, f.name) for f in dataclasses.fields(self.params)}
        values.update({n: p[i] for i, n in enumerate(names)})
        k = Coefficients.from_params(types.SimpleNamespace(**values))
        s = self._sym
        xdot = self._rhs(s["x"], s["theta"], s["theta_ddot"], k)
        return ca.Function("f_p", [s["x"], s["theta"], s["theta_ddot"], p], [xdot],
                           ["x", "theta", "theta_ddot", "p"], ["xdot"])

    @cached_property
    def path_derivs(self) -> ca.Function:
        """[Ẋ, Ẏ, Ẍ, Ÿ] of the centre of mass: (16) and its time derivative along (13)-(15)."""
        s = self._sym
        x, th, thdd = s["x"], s["theta"], s["theta_ddot"]
        xdot = self.f(x, th, thdd)
        vel = xdot[:2]
        acc = ca.jtimes(vel, x, xdot)          # (16) depends on the state only
        return ca.Function("path_derivs", [x, th, thdd], [ca.vertcat(vel, acc)],
                           ["x", "theta", "theta_ddot"], ["path_derivs"])

    # ---------------------------------------------------------------- inverse-dynamics terms
    @cached_property
    def g(self) -> ca.Function:
        """[g1, g2, g3](vel, acc), eqs (20)-(22); vel = [v_cx, v_cy, ω_z], acc their rates.

        g1 = θ̈ sinθ (17) and g2 = θ̈ cosθ (18) [rad/s²]; g3 = θ̈ (c5 cosθ + c6) (19) [rad/s²].
        """
        s = self._sym
        vel, acc = s["vel"], s["acc"]
        k = self.coef
        a_x, a_y, a_w = self._hydro(vel[0], vel[1], vel[2])
        g1 = (-k.m1 * acc[0] + a_x) / k.c3                                     # (20)
        g2 = (k.m2 * acc[1] - a_y) / k.c3                                      # (21)
        g3 = -acc[2] + a_w                                                     # (22)
        return ca.Function("g", [vel, acc], [ca.vertcat(g1, g2, g3)], ["vel", "acc"], ["g"])

    @cached_property
    def residual_26(self) -> ca.Function:
        """Compatibility residual of (26) in the smooth form of (25):
        r = (g3 - c5 g2)/c6 - θ̈  [rad/s²], zero for every motion of the direct model."""
        s = self._sym
        gv = self.g(s["vel"], s["acc"])
        k = self.coef
        r = (gv[2] - k.c5 * gv[1]) / k.c6 - s["theta_ddot"]
        return ca.Function("residual_26", [s["vel"], s["acc"], s["theta_ddot"]], [r],
                           ["vel", "acc", "theta_ddot"], ["r"])

    # ---------------------------------------------------------------- path -> body frame
    @cached_property
    def body_kinematics(self) -> ca.Function:
        """(v_cx, v_cy, v̇_cx, v̇_cy) from ψ, ψ̇ = ω_z and the path derivatives, eqs (28)-(29)."""
        s = self._sym
        psi, pd = s["psi"], s["pd"]
        w = ca.SX.sym("w")
        Xd, Yd, Xdd, Ydd = pd[0], pd[1], pd[2], pd[3]
        c, si = ca.cos(psi), ca.sin(psi)
        vx = Xd * c + Yd * si                                                  # (28)
        vy = Yd * c - Xd * si
        vx_dot = Xdd * c - Xd * si * w + Ydd * si + Yd * c * w                 # (29)
        vy_dot = Ydd * c - Yd * si * w - Xdd * si - Xd * c * w
        return ca.Function("body_kinematics", [psi, w, pd], [ca.vertcat(vx, vy, vx_dot, vy_dot)],
                           ["psi", "omega_z", "path_derivs"], ["v"])

    @cached_property
    def inverse_terms(self) -> ca.Function:
        """Along a path: [g1, g2, ω̇ of (27) without the sign term, sqrt(g1²+g2²)].

        The yaw ODE (27) is ω̇ = (m1-m2)/J v_cx v_cy - c4 ω|ω| - c5 g2 - sgn(θ̈) c6 sqrt(g1²+g2²);
        g1, g2 depend on ψ, ω through (28)-(29) but not on ω̇.
        """
        s = self._sym
        psi, pd = s["psi"], s["pd"]
        w = ca.SX.sym("w")
        bk = self.body_kinematics(psi, w, pd)
        vel = ca.vertcat(bk[0], bk[1], w)
        acc = ca.vertcat(bk[2], bk[3], 0)
        gv = self.g(vel, acc)
        k = self.coef
        a_w = self._hydro(bk[0], bk[1], w)[2]
        root = ca.sqrt(gv[0] ** 2 + gv[1] ** 2)
        base = a_w - k.c5 * gv[1]
        return ca.Function("inverse_terms", [psi, w, pd],
                           [ca.vertcat(gv[0], gv[1], base, root, bk)],
                           ["psi", "omega_z", "path_derivs"], ["terms"])

    @cached_property
    def yaw_ode(self) -> ca.Function:
        """The yaw ODE (27) with (28)-(29): d/dt [ψ, ω_z] given the path derivatives and sgn θ̈."""
        s = self._sym
        psi, pd, sign = s["psi"], s["pd"], s["sign"]
        w = ca.SX.sym("w")
        terms = self.inverse_terms(psi, w, pd)
        w_dot = terms[2] - sign * self.coef.c6 * terms[3]                       # (27)
        return ca.Function("yaw_ode", [ca.vertcat(psi, w), pd, sign], [ca.vertcat(w, w_dot)],
                           ["psi_omega", "path_derivs", "sign"], ["rate"])
