"""The flat-foot compliant-ankle walker (the study's Example 2) written out by hand in numpy and
integrated with scipy, one cell at a time: the baseline of benchmarks/cellmap.py.

This is what a researcher writes today: the equations of motion with numpy arrays
(Jacobians of the five mass points and four contact points, M = sum m J^T J +
diag(inertias), `numpy.linalg.solve`), scipy's RK45 (Dormand-Prince 5(4), the pair
of jaxwalk's dopri5) or RK23 (Bogacki-Shampine 3(2), the pair of jaxwalk's bosh3)
with the same rtol, atol and largest step, stepped in
a Python loop with the event strategies applied after every accepted step: ground
clearance, phases DSLF / LFS / DSRF / RFS with the section located inside the step
(depth interpolation and the step's dense output), step statistics, the
periodicity test and failure detection, as documented in `jaxwalk._sim._strategies`.
It shares no code with jaxwalk; the initial states come from jaxwalk's reduced
state construction, so that both start every cell from the same full state.

State y = (x, y, phi_L, phi_R, phi_fL, phi_fR, and their rates), slope frame,
absolute angles from the downward normal, counter-clockwise positive.
"""

from __future__ import annotations

import math

import numpy as np

# outcome codes, as jaxwalk.OUTCOME_NAMES
WALKING, PERIODIC, FELL, TIMEOUT, DIVERGED = 0, 1, 2, 3, 4


def _sramp(x, w):
    """max(x, 0), C1-smoothed over a band of width w (elementwise)."""
    if w <= 0:
        return np.maximum(x, 0.0)
    h = 0.5 * w
    xc = np.clip(x, -h, h)
    return np.where(x >= h, x, np.where(x <= -h, 0.0, (xc + h) ** 2 / (2 * w)))


def _cubic(x, x0, y0, x1, y1):
    d = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
    return y0 + (y1 - y0) * d * d * (3 - 2 * d)


class FlatFoot:
    """Equations of motion and strategies of the flat-foot walker for one
    parameter dict (the flattened config sections, as `jaxwalk.Config.params`)."""

    def __init__(self, p: dict, opts):
        f = {k: float(v) for k, v in p.items() if isinstance(v, int | float)}
        if f.get("step_height", 0.0) != 0.0:
            raise ValueError("the reference walker has no step block")
        self.p = f
        self.o = opts
        lf, hf, rf = f["l_f"], f["h_f"], f["r_f"]
        self.heel = np.array([-rf * lf, -hf])
        self.toe = np.array([(1 - rf) * lf, -hf])
        self.fcom = (self.heel + self.toe) / 3.0
        j_fa = f["J_f"] + f["m_f"] * float(self.fcom @ self.fcom)
        self.c_a = math.sqrt(j_fa * f["k_a"])
        self.theta0 = math.radians(f["theta_a0_deg"]) - math.pi / 2
        gam = math.radians(f["slope_deg"])
        self.grav = f["g"] * np.array([math.sin(gam), -math.cos(gam)])
        self.inertia = np.array([0, 0, f["J_l"], f["J_l"], f["J_f"], f["J_f"]])
        self.ref_length = f["l_l"] + f["h_f"]
        self._tables()

    # -- kinematics ---------------------------------------------------------
    # Points: 0-1 leg centres of mass (left, right), 2-3 foot centres of mass,
    # 4 hip (lumped mass), 5-8 contacts (left heel, left toe, right heel, right
    # toe). ARM[k, j] is the vector from body j's joint towards point k in body j's
    # frame (zero when body j is not on the point's path from the hip).
    def _tables(self):
        f = self.p
        arm = np.zeros((9, 4, 2))
        ankle = np.array([0.0, -f["l_l"]])
        for side in (0, 1):
            arm[side, side] = (0.0, -f["c_l"])
            arm[2 + side, side] = ankle
            arm[2 + side, 2 + side] = self.fcom
            for n, pt in enumerate((self.heel, self.toe)):
                arm[5 + 2 * side + n, side] = ankle
                arm[5 + 2 * side + n, 2 + side] = pt
        self.arm = arm
        self.mass = np.array([f["m_l"], f["m_l"], f["m_f"], f["m_f"], f["m_a"]])

    def _points(self, q, qd):
        """Positions (9, 2), velocities (9, 2), Jacobians (9, 2, 6) and
        velocity-product accelerations (9, 2) of the points."""
        c, s = np.cos(q[2:6]), np.sin(q[2:6])
        ax, ay = self.arm[..., 0], self.arm[..., 1]
        rx, ry = c * ax - s * ay, s * ax + c * ay  # world arms (9, 4)
        w = qd[2:6]
        pos = q[:2] + np.stack([rx.sum(1), ry.sum(1)], 1)
        vel = qd[:2] + np.stack([-(ry @ w), rx @ w], 1)
        acc = -np.stack([rx @ (w * w), ry @ (w * w)], 1)
        jac = np.zeros((9, 2, 6))
        jac[:, 0, 0] = jac[:, 1, 1] = 1.0
        jac[:, 0, 2:] = -ry
        jac[:, 1, 2:] = rx
        return pos, vel, jac, acc

    def _contact(self, pos, vel, gates):
        f = self.p
        depth = -pos[5:, 1]
        rate = -vel[5:, 1]
        d = _sramp(depth, f["smooth_depth"])
        fn = d * np.sqrt(d) * f["c_c"] * _sramp(f["k_c"] / f["c_c"] + rate, f["smooth_rate"])
        fn = fn * np.repeat(gates, 2)
        v = vel[5:, 0]
        inner = _cubic(v, -f["v_s"], -f["mu_s"], f["v_s"], f["mu_s"])
        outer = np.sign(v) * _cubic(np.abs(v), f["v_s"], f["mu_s"], f["v_d"], f["mu_d"])
        mu = np.where(np.abs(v) < f["v_s"], inner, outer)
        return depth, fn, -mu * fn

    def contact_forces(self, q, qd, gates):
        """(depth, normal, friction, x) of the four contacts; gates per foot."""
        pos, vel, _, _ = self._points(q, qd)
        depth, fn, ft = self._contact(pos, vel, gates)
        return depth, fn, ft, pos[5:, 0]

    def rhs(self, y, gates):
        f = self.p
        q, qd = y[:6], y[6:]
        pos, vel, jac, acc = self._points(q, qd)
        jm = jac[:5].reshape(10, 6)
        wm = np.repeat(self.mass, 2)
        mm = (jm * wm[:, None]).T @ jm + np.diag(self.inertia)
        force = jm.T @ (wm * (np.tile(self.grav, 5) - acc[:5].reshape(10)))
        # ankles (leg, foot) and the hip spring (left, right): tau on the first
        for a, b, k, cd, th0 in ((0, 2, f["k_a"], self.c_a, self.theta0),
                                 (1, 3, f["k_a"], self.c_a, self.theta0),
                                 (0, 1, f["k_h"], 0.0, 0.0)):
            tau = -k * (q[2 + a] - q[2 + b] - th0) - cd * (qd[2 + a] - qd[2 + b])
            force[2 + a] += tau
            force[2 + b] -= tau
        _, fn, ft = self._contact(pos, vel, gates)
        force += jac[5:].reshape(8, 6).T @ np.stack([ft, fn], 1).reshape(8)
        return np.concatenate([qd, np.linalg.solve(mm, force)])

    # -- strategies -----------------------------------------------------------
    def observe(self, y, gates):
        depth, fn, _, x = self.contact_forces(y[:6], y[6:], gates)
        force = fn.reshape(2, 2).sum(1)
        fdepth = depth.reshape(2, 2).max(1)
        fx = x.reshape(2, 2).mean(1)
        loaded = force > self.o.force_threshold
        above = (fdepth < 0) & (fx > fx[::-1])
        finite = bool(np.all(np.isfinite(y)) and np.all(np.isfinite(force)))
        return dict(loaded=loaded, above=above, depth=fdepth, x=fx, finite=finite)

    def rollout(self, y0, scipy_method="RK45"):
        """One cell: (outcome, n_steps, integration steps, t_end, gait speed)."""
        from scipy.integrate import RK23, RK45

        o = self.o
        method = {"RK45": RK45, "RK23": RK23}[scipy_method]
        gates = np.ones(2)
        solver = method(lambda t, y: self.rhs(y, gates), 0.0, np.array(y0, float), o.t_max,
                        max_step=o.dt_max, rtol=o.rtol, atol=o.atol, first_step=o.dt0)
        prev = self.observe(solver.y, gates)
        phase, t_phase, n = 0, 0.0, 0
        last_t, last_x = 0.0, float(y0[0])
        speeds = []
        outcome = WALKING
        n_iter = 0
        while outcome == WALKING and solver.status == "running" and n < o.max_steps:
            t0 = solver.t
            solver.step()
            n_iter += 1
            t, y = solver.t, solver.y
            obs = self.observe(y, gates)
            on = obs["loaded"] & ~prev["loaded"]
            off = ~obs["loaded"] & prev["loaded"]
            up = obs["above"] & ~prev["above"]
            # ground clearance (switches where the foot's force is zero)
            gates[off] = 0.0
            gates[up] = 1.0
            # phases and sections
            lead = 1 if phase == 1 else 0
            section = (phase == 1 and on[1]) or (phase == 3 and on[0])
            if phase == 0 and off[1]:
                phase, t_phase = 1, t
            elif phase == 2 and off[0]:
                phase, t_phase = 3, t
            elif section:
                d0, d1 = prev["depth"][lead], obs["depth"][lead]
                frac = min(max(-d0 / (d1 - d0), 0.0), 1.0) if d1 - d0 > 0 else 1.0
                ts = t0 + frac * (t - t0)
                xs = float(solver.dense_output()(ts)[0])
                period = ts - last_t
                speeds.append((xs - last_x) / period)
                n += 1
                last_t, last_x = ts, xs
                phase, t_phase = (2 if lead == 1 else 0), ts
            # failure detection
            if not obs["finite"]:
                outcome = DIVERGED
            elif np.max(np.abs(y[6:])) > o.max_rate:
                outcome = DIVERGED
            elif y[1] < o.min_hip_height * self.ref_length:
                outcome = FELL
            elif t - t_phase > o.phase_timeout:
                outcome = TIMEOUT
            # periodicity
            if (outcome == WALKING and section and len(speeds) >= o.n_check
                    and np.std(speeds[-o.n_check:]) < o.eps_check and o.stop_when_periodic):
                outcome = PERIODIC
            prev = obs
        speed = float(np.mean(speeds[-o.n_check:])) if outcome == PERIODIC else math.nan
        return outcome, n, n_iter, solver.t, speed
