"""The round-foot compass walker written out by hand, for the benchmark baselines.

Closed-form mass matrix and forces of the study's Example 1 in plain Python scalars (the `math`
module only), the Dormand-Prince 5(4) pair with the same PID controller as
jaxwalk's default (diffrax's `PIDController` with I-control: safety 0.9, factor
limits 0.2 and 10, error order 6), and the same strategies (ground clearance,
phases, step statistics, periodicity, failure). Run as plain Python it is the
"one cell at a time" baseline; compiled with numba (`numba_kernels()`), the speed
limit of this CPU.

State y = (x, y, phi_L, phi_R, xd, yd, omega_L, omega_R), slope frame, angles from
the downward normal, counter-clockwise positive (as jaxwalk).

Parameter vector P (float64):
 0 l, 1 rho, 2 m, 3 M, 4 b, 5 r_g, 6 k_c, 7 c_c, 8 mu_s, 9 mu_d, 10 v_s, 11 v_d,
 12 slope (rad), 13 g, 14 smooth_depth, 15 smooth_rate
"""

import math

import numpy as np

N_P = 16


def params_vector(p: dict) -> np.ndarray:
    keys = ("l", "rho", "m", "M", "b", "r_g", "k_c", "c_c", "mu_s", "mu_d", "v_s", "v_d")
    out = [float(p[k]) for k in keys]
    out += [math.radians(p["slope_deg"]), float(p["g"]), float(p["smooth_depth"]),
            float(p["smooth_rate"])]
    return np.array(out)


def _sramp(x, w):
    if w <= 0.0:
        return x if x > 0.0 else 0.0
    h = 0.5 * w
    if x >= h:
        return x
    if x <= -h:
        return 0.0
    return (x + h) * (x + h) / (2.0 * w)


def _step(x, x0, y0, x1, y1):
    d = (x - x0) / (x1 - x0)
    d = 0.0 if d < 0.0 else (1.0 if d > 1.0 else d)
    return y0 + (y1 - y0) * d * d * (3.0 - 2.0 * d)


def _mu(v, mu_s, mu_d, v_s, v_d):
    if abs(v) < v_s:
        return _step(v, -v_s, -mu_s, v_s, mu_s)
    s = 1.0 if v > 0 else -1.0
    return s * _step(abs(v), v_s, mu_s, v_d, mu_d)


def contact(y, leg, P):
    """(depth, normal force, friction force, contact x) of leg 0 (left) or 1."""
    l, rho, k, c = P[0], P[1], P[6], P[7]
    r = l - rho
    phi = y[2 + leg]
    w = y[6 + leg]
    s, co = math.sin(phi), math.cos(phi)
    cx = y[0] + r * s
    cy = y[1] - r * co
    vx = y[4] + r * co * w
    vy = y[5] + r * s * w
    depth = rho - cy
    rate = -vy
    slip = vx + w * rho
    d = _sramp(depth, P[14])
    dn = d * math.sqrt(d)
    if c > 0.0:
        fn = dn * c * _sramp(k / c + rate, P[15])
    else:
        fn = dn * k
    ft = -_mu(slip, P[8], P[9], P[10], P[11]) * fn
    return depth, fn, ft, cx


def rhs(y, gates, P, out):
    """Write dy/dt into `out` (closed-form equations of motion)."""
    l, rho, m, M, b, rg = P[0], P[1], P[2], P[3], P[4], P[5]
    gam, g = P[12], P[13]
    r = l - rho
    mt = M + 2.0 * m
    s1, c1 = math.sin(y[2]), math.cos(y[2])
    s2, c2 = math.sin(y[3]), math.cos(y[3])
    w1, w2 = y[6], y[7]
    gx, gy = g * math.sin(gam), -g * math.cos(gam)
    ia = m * b * b + m * rg * rg
    # Mass matrix (symmetric).
    m00 = mt
    m11 = mt
    m02 = m * b * c1
    m03 = m * b * c2
    m12 = m * b * s1
    m13 = m * b * s2
    m22 = ia
    m33 = ia
    # Generalised forces: gravity, centripetal terms, contacts.
    f0 = mt * gx + m * b * (s1 * w1 * w1 + s2 * w2 * w2)
    f1 = mt * gy - m * b * (c1 * w1 * w1 + c2 * w2 * w2)
    f2 = m * b * (c1 * gx + s1 * gy)
    f3 = m * b * (c2 * gx + s2 * gy)
    for leg in range(2):
        if gates[leg] > 0.0:
            _, fn, ft, _ = contact(y, leg, P)
            s, co = (s1, c1) if leg == 0 else (s2, c2)
            f0 += ft
            f1 += fn
            tau = r * s * fn + (r * co + rho) * ft
            if leg == 0:
                f2 += tau
            else:
                f3 += tau
    # Cholesky of the 4x4 mass matrix (m01 = 0, m23 = 0).
    l00 = math.sqrt(m00)
    l11 = math.sqrt(m11)
    l20 = m02 / l00
    l21 = m12 / l11
    l22 = math.sqrt(m22 - l20 * l20 - l21 * l21)
    l30 = m03 / l00
    l31 = m13 / l11
    l32 = (0.0 - l30 * l20 - l31 * l21) / l22
    l33 = math.sqrt(m33 - l30 * l30 - l31 * l31 - l32 * l32)
    z0 = f0 / l00
    z1 = f1 / l11
    z2 = (f2 - l20 * z0 - l21 * z1) / l22
    z3 = (f3 - l30 * z0 - l31 * z1 - l32 * z2) / l33
    a3 = z3 / l33
    a2 = (z2 - l32 * a3) / l22
    a1 = (z1 - l21 * a2 - l31 * a3) / l11
    a0 = (z0 - l20 * a2 - l30 * a3) / l00
    out[0], out[1], out[2], out[3] = y[4], y[5], y[6], y[7]
    out[4], out[5], out[6], out[7] = a0, a1, a2, a3


# Dormand-Prince 5(4) tableau.
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
E1, E3, E4, E5, E6, E7 = (
    71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40
)


# Switch state vector (float64, so that numba and numpy share it):
SW_PHASE, SW_T_PHASE, SW_N, SW_SEC_T, SW_SEC_X, SW_LAND_X, SW_OUT = range(7)
SW_GATE = 7  # 2 gates
SW_LOADED = 9  # 2 previous foot-on conditions
SW_ABOVE = 11  # 2 previous foot-above conditions
SW_DEPTH = 13  # 2 previous depths
SW_X = 15  # 2 previous contact x
N_SW = 17


def _observe(y, gates, P, fthr, out):
    """(loaded, above, depth, x) of both feet into out[0:8]."""
    for leg in range(2):
        d, fn, _, cx = contact(y, leg, P)
        if gates[leg] == 0.0:
            fn = 0.0
        out[leg] = 1.0 if fn > fthr else 0.0
        out[4 + leg] = d
        out[6 + leg] = cx
    for leg in range(2):
        out[2 + leg] = 1.0 if (out[4 + leg] < 0.0 and out[6 + leg] > out[6 + 1 - leg]) else 0.0


def init_switches(y, P, opts, sw):
    obs = np.empty(8)
    sw[SW_GATE] = 1.0
    sw[SW_GATE + 1] = 1.0
    _observe(y, sw[SW_GATE:SW_GATE + 2], P, opts[9], obs)
    sw[SW_PHASE] = 0.0
    sw[SW_T_PHASE] = 0.0
    sw[SW_N] = 0.0
    sw[SW_SEC_T] = 0.0
    sw[SW_SEC_X] = y[0]
    sw[SW_LAND_X] = obs[6]
    sw[SW_OUT] = 0.0
    for leg in range(2):
        sw[SW_LOADED + leg] = obs[leg]
        sw[SW_ABOVE + leg] = obs[2 + leg]
        sw[SW_DEPTH + leg] = obs[4 + leg]
        sw[SW_X + leg] = obs[6 + leg]


def after_step(t0, h, y, y1, P, opts, sw, out_stats, obs):
    """The strategies after an accepted step from (t0, y) to (t0 + h, y1): ground
    clearance, phases and step statistics, periodicity, failure. Returns True when
    a gate changed. `obs` is scratch space of 8 floats."""
    min_hip, n_check, eps, fthr = opts[6], int(opts[7]), opts[8], opts[9]
    phase_timeout = opts[5]
    t = t0 + h
    _observe(y1, sw[SW_GATE:SW_GATE + 2], P, fthr, obs)
    changed = False
    phase = int(sw[SW_PHASE])
    for leg in range(2):
        now_loaded = obs[leg] > 0.5
        was_loaded = sw[SW_LOADED + leg] > 0.5
        on = now_loaded and not was_loaded
        off = was_loaded and not now_loaded
        above = obs[2 + leg] > 0.5 and not sw[SW_ABOVE + leg] > 0.5
        gate = sw[SW_GATE + leg]
        if off:
            gate = 0.0
        if above:
            gate = 1.0
        if gate != sw[SW_GATE + leg]:
            changed = True
        sw[SW_GATE + leg] = gate
        if on and ((phase == 1 and leg == 1) or (phase == 3 and leg == 0)):
            d0, d1 = sw[SW_DEPTH + leg], obs[4 + leg]
            frac = -d0 / (d1 - d0) if d1 - d0 > 0 else 1.0
            frac = min(max(frac, 0.0), 1.0)
            ts = t0 + frac * h
            xs = y[0] + frac * (y1[0] - y[0])
            xl = sw[SW_X + leg] + frac * (obs[6 + leg] - sw[SW_X + leg])
            period = ts - sw[SW_SEC_T]
            n = int(sw[SW_N]) + 1
            out_stats[n, 0] = xl - sw[SW_LAND_X]
            out_stats[n, 1] = period
            out_stats[n, 2] = (xs - sw[SW_SEC_X]) / period
            sw[SW_N] = n
            sw[SW_SEC_T] = ts
            sw[SW_SEC_X] = xs
            sw[SW_LAND_X] = xl
            phase = 2 if leg == 1 else 0
            sw[SW_T_PHASE] = ts
            if n >= n_check:
                mean = 0.0
                for j in range(n - n_check + 1, n + 1):
                    mean += out_stats[j, 2]
                mean /= n_check
                var = 0.0
                for j in range(n - n_check + 1, n + 1):
                    var += (out_stats[j, 2] - mean) ** 2
                if math.sqrt(var / n_check) < eps and sw[SW_OUT] == 0.0:
                    sw[SW_OUT] = 1.0
        elif off and ((phase == 0 and leg == 1) or (phase == 2 and leg == 0)):
            phase = phase + 1
            sw[SW_T_PHASE] = t
    sw[SW_PHASE] = phase
    for leg in range(2):
        sw[SW_LOADED + leg] = obs[leg]
        sw[SW_ABOVE + leg] = obs[2 + leg]
        sw[SW_DEPTH + leg] = obs[4 + leg]
        sw[SW_X + leg] = obs[6 + leg]
    if sw[SW_OUT] == 0.0:
        finite = True
        for i in range(8):
            if not math.isfinite(y1[i]):
                finite = False
        if not finite:
            sw[SW_OUT] = 4.0
        elif y1[1] < min_hip * P[0]:
            sw[SW_OUT] = 2.0
        elif t - sw[SW_T_PHASE] > phase_timeout:
            sw[SW_OUT] = 3.0
    return changed


def rollout(y0, P, opts, out_stats):
    """One cell with the hand-written Dormand-Prince loop: integrate until
    periodic / fell / timeout / diverged / t_max.

    opts = (rtol, atol, dt_max, dt0, t_max, phase_timeout, min_hip, n_check, eps,
            force_threshold, max_steps). `out_stats` (max_steps + 1, 3) receives
    (length, period, speed) per step. Returns (outcome, n_steps, n_iter, t).
    """
    rtol, atol, dt_max, dt0, t_max = opts[0], opts[1], opts[2], opts[3], opts[4]
    max_steps = int(opts[10])
    n = 8
    y = y0.copy()
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    k5 = np.empty(n)
    k6 = np.empty(n)
    k7 = np.empty(n)
    yt = np.empty(n)
    y1 = np.empty(n)
    sw = np.zeros(N_SW)
    obs = np.empty(8)
    init_switches(y, P, opts, sw)
    gates = sw[SW_GATE:SW_GATE + 2]
    t = 0.0
    dt = dt0
    rhs(y, gates, P, k1)
    n_iter = 0
    err_order = 6.0
    while sw[SW_OUT] == 0.0 and t < t_max and sw[SW_N] < max_steps:
        n_iter += 1
        h = min(dt, t_max - t)
        for i in range(n):
            yt[i] = y[i] + h * A21 * k1[i]
        rhs(yt, gates, P, k2)
        for i in range(n):
            yt[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i])
        rhs(yt, gates, P, k3)
        for i in range(n):
            yt[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i])
        rhs(yt, gates, P, k4)
        for i in range(n):
            yt[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i])
        rhs(yt, gates, P, k5)
        for i in range(n):
            yt[i] = y[i] + h * (
                A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]
            )
        rhs(yt, gates, P, k6)
        for i in range(n):
            y1[i] = y[i] + h * (
                B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]
            )
        rhs(y1, gates, P, k7)
        err = 0.0
        for i in range(n):
            e = h * (
                E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i]
                + E7 * k7[i]
            )
            sc = atol + rtol * max(abs(y[i]), abs(y1[i]))
            err += (e / sc) ** 2
        err = math.sqrt(err / n)
        keep = err < 1.0
        inv = 1.0 / err if err > 0 else math.inf
        fac = 0.9 * inv ** (1.0 / err_order)
        if keep:
            fac = min(max(fac, 1.0), 10.0)
        else:
            fac = min(max(fac, 0.2), 0.9)
        dt = min(h * fac, dt_max)
        if not keep:
            continue
        changed = after_step(t, h, y, y1, P, opts, sw, out_stats, obs)
        t = t + h
        for i in range(n):
            y[i] = y1[i]
        if changed:
            rhs(y, gates, P, k1)
        else:
            for i in range(n):
                k1[i] = k7[i]
    return int(sw[SW_OUT]), int(sw[SW_N]), n_iter, t


def scipy_rollout(y0, P, opts, out_stats):
    """One cell the way a researcher writes it today: scipy's RK45 (the same
    Dormand-Prince pair, its own controller) stepped in a Python loop, the
    strategies applied after every step. Returns (outcome, n_steps, n_iter, t)."""
    from scipy.integrate import RK45

    rtol, atol, dt_max, dt0, t_max = opts[0], opts[1], opts[2], opts[3], opts[4]
    max_steps = int(opts[10])
    sw = np.zeros(N_SW)
    init_switches(y0, P, opts, sw)
    gates = np.array(sw[SW_GATE:SW_GATE + 2])
    buf = np.empty(8)
    obs = np.empty(8)

    def fun(t, y):
        rhs(y, gates, P, buf)
        return buf.copy()

    solver = RK45(fun, 0.0, np.array(y0, float), t_max, max_step=dt_max, rtol=rtol,
                  atol=atol, first_step=dt0)
    n_iter = 0
    while sw[SW_OUT] == 0.0 and solver.status == "running" and sw[SW_N] < max_steps:
        y_prev, t_prev = solver.y.copy(), solver.t
        solver.step()
        n_iter += 1
        h = solver.t - t_prev
        if after_step(t_prev, h, y_prev, solver.y, P, opts, sw, out_stats, obs):
            gates[:] = sw[SW_GATE:SW_GATE + 2]
            solver = RK45(fun, solver.t, solver.y, t_max, max_step=dt_max, rtol=rtol,
                          atol=atol, first_step=min(solver.step_size, dt_max))
    return int(sw[SW_OUT]), int(sw[SW_N]), n_iter, solver.t


_NAMES = ("_sramp", "_step", "_mu", "contact", "rhs", "_observe", "init_switches",
          "after_step", "rollout")
_PLAIN = {n: globals()[n] for n in _NAMES}


def numba_kernels():
    """Compile this module with numba and return `run_cells(Y0, P, opts, stats,
    out)`, a loop over cells parallel over the cores (`numba.prange`).

    The module's functions are replaced by their compiled versions (numba resolves
    the calls between them through the module globals); `_PLAIN` keeps the
    Python originals.
    """
    import numba

    for name in _NAMES:
        globals()[name] = numba.njit(_PLAIN[name], fastmath=False)
    one = globals()["rollout"]

    @numba.njit(parallel=True)
    def run_cells(Y0, P, opts, stats, out):
        for i in numba.prange(Y0.shape[0]):
            o, ns, ni, t = one(Y0[i], P, opts, stats[i])
            out[i, 0] = o
            out[i, 1] = ns
            out[i, 2] = ni
            out[i, 3] = t

    return run_cells


def numba_vector_field():
    """`eval_cells(Y0, gates, P, n_eval, out)`: `n_eval` evaluations of the
    compiled `rhs` per cell (each state nudged by 1e-9 of its derivative, so that
    no evaluation can be skipped), parallel over the cells, the final states in
    `out`: the cost of one vector-field evaluation alone. Call after
    `numba_kernels()`."""
    import numba

    f = globals()["rhs"]

    @numba.njit(parallel=True)
    def eval_cells(Y0, gates, P, n_eval, out):
        for i in numba.prange(Y0.shape[0]):
            y = Y0[i].copy()
            k = np.empty(y.size)
            for _ in range(n_eval):
                f(y, gates, P, k)
                for j in range(y.size):
                    y[j] += 1e-9 * k[j]
            out[i] = y

    return eval_cells
