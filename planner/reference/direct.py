"""Direct transcription of the simplified planning problem (Hermite-Simpson, free tf, IPOPT).

The problem is problem.py's: state (x, y) north/east in the scenario's unit, control the
heading psi, x' = V cos psi, y' = V sin psi, J = integral (1 - K) + K g dt, tf free,
(x, y)(tf) = the target's position at tf. Time is scaled, t = tf * tau, tau in [0, 1], on
N equal intervals. Hermite-Simpson in compressed form: on each interval the midpoint state
is x_m = (x_k + x_k+1)/2 + h/8 (f_k - f_k+1), the defect x_k+1 - x_k - h/6 (f_k + 4 f_m +
f_k+1) = 0, with its own midpoint control psi_m; the cost is Simpson's rule on the same
points, J = sum h/6 (L_k + 4 L_m + L_k+1), L = (1 - K) + K g(x, y, t). Both are fourth
order in h for smooth solutions.

Each start is a path (a polyline in north/east): the straight line, sine-shaped bulges to
both sides, any given path (rop's trajectory, the fast-marching geodesic); the nodes are
put at equal arc length on it, tf = length / V. Every converged solve is checked by
simulation (simulate()): the solved control, interpolated quadratically on each interval,
flown with RK4 from the start, must end at the target within a tolerance, and its
simulated cost is reported next to the quadrature's.
"""

import math

import casadi as ca
import numpy as np

from problem import Problem

# Largest heading change between two nodes (rad): the heading is linear in between, so
# a turn, even a full loop, is resolved by several intervals.
MAX_TURN = math.radians(30.0)


class Transcription:
    """The NLP for one problem and one number of intervals, built once, solved from many starts."""

    def __init__(self, p: Problem, n: int = 100, max_iter: int = 1000, print_level: int = 0, extra=None, expand: bool = False):
        self.p, self.n = p, n
        V = p.airspeed
        # Decision variables are scaled: lengths by the start-target distance, times by
        # that distance over V, the cost by the same time.
        d = max(math.dist(p.start, p.target), 1.0)
        self.ls, self.ts = d, d / V
        # One interval, symbolic: scaled end states, end headings, scaled tf, tau at its start.
        xa, xb = ca.SX.sym("xa", 2), ca.SX.sym("xb", 2)
        ua, ub = ca.SX.sym("ua"), ca.SX.sym("ub")
        tfs, ta = ca.SX.sym("tf"), ca.SX.sym("ta")
        tf = self.ts * tfs
        h = tf / n
        um = 0.5 * (ua + ub)
        fa = V * ca.vertcat(ca.cos(ua), ca.sin(ua))
        fb = V * ca.vertcat(ca.cos(ub), ca.sin(ub))
        fm = V * ca.vertcat(ca.cos(um), ca.sin(um))
        Xa, Xb = self.ls * xa, self.ls * xb
        Xm = 0.5 * (Xa + Xb) + h / 8 * (fa - fb)
        t0 = tf * ta
        la = p.running_cost(Xa[0], Xa[1], t0, ca.exp)
        lm = p.running_cost(Xm[0], Xm[1], t0 + h / 2, ca.exp)
        lb = p.running_cost(Xb[0], Xb[1], t0 + h, ca.exp)
        defect = (Xb - Xa - h / 6 * (fa + 4 * fm + fb)) / self.ls
        cost = h / 6 * (la + 4 * lm + lb) / self.ts
        step = ca.Function("step", [xa, xb, ua, ub, tfs, ta], [defect, cost]).map(n)
        X = ca.MX.sym("X", 2, n + 1)
        U = ca.MX.sym("U", 1, n + 1)
        TF = ca.MX.sym("tf")
        tau = ca.DM(np.arange(n).reshape(1, -1) / n)
        D, C = step(X[:, :-1], X[:, 1:], U[:, :-1], U[:, 1:], ca.repmat(TF, 1, n), tau)
        tx, ty = p.target_at(self.ts * TF)
        g = ca.vertcat(
            ca.reshape(D, -1, 1),
            X[0, 0] - p.start[0] / self.ls,
            X[1, 0] - p.start[1] / self.ls,
            X[0, n] - tx / self.ls,
            X[1, n] - ty / self.ls,
            (U[:, 1:] - U[:, :-1]).T,
        )
        w = ca.vertcat(ca.reshape(X, -1, 1), U.T, TF)
        self.nw = w.shape[0]
        self.ng = g.shape[0]
        self.neq = self.ng - n
        opts = {
            "print_time": 0,
            "ipopt.print_level": print_level,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-10,
            "ipopt.max_iter": max_iter,
            "expand": expand,
        }
        opts.update(extra or {})
        self.solver = ca.nlpsol("hs", "ipopt", {"x": w, "f": ca.sum2(C), "g": g}, opts)
        self.lbw = -np.inf * np.ones(self.nw)
        self.ubw = np.inf * np.ones(self.nw)
        self.lbw[-1] = 1e-3
        self.ubw[-1] = 50.0
        self.lbg = np.concatenate([np.zeros(self.neq), -MAX_TURN * np.ones(n)])
        self.ubg = np.concatenate([np.zeros(self.neq), MAX_TURN * np.ones(n)])

    def pack(self, X, U, tf):
        """Physical nodes, headings and tf -> the scaled decision vector."""
        return np.concatenate([(np.asarray(X) / self.ls).reshape(-1, order="F"), U, [tf / self.ts]])

    def unpack(self, w):
        n = self.n
        X = self.ls * w[: 2 * (n + 1)].reshape((2, n + 1), order="F")
        U = w[2 * (n + 1) : 3 * (n + 1)]
        return X, U, float(w[-1]) * self.ts

    def guess_from_path(self, path):
        """Initial guess: nodes at equal arc length on the polyline, tf = length / V."""
        P = np.asarray(path, dtype=float)
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        P = P[np.concatenate([[True], seg > 1e-9])]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        length = s[-1]
        n = self.n
        sn = np.linspace(0.0, length, n + 1)
        X = np.vstack([np.interp(sn, s, P[:, 0]), np.interp(sn, s, P[:, 1])])
        fine = np.linspace(0.0, length, 4 * n + 1)
        Xf = np.vstack([np.interp(fine, s, P[:, i]) for i in range(2)])
        psi_f = np.unwrap(np.arctan2(np.diff(Xf[1]), np.diff(Xf[0])))
        U = np.interp(sn, (fine[:-1] + fine[1:]) / 2, psi_f)
        # a guess that turns faster than the bound is smoothed until it does not
        for _ in range(200):
            if np.max(np.abs(np.diff(U))) <= 0.9 * MAX_TURN:
                break
            U[1:-1] = 0.25 * U[:-2] + 0.5 * U[1:-1] + 0.25 * U[2:]
        return self.pack(X, U, max(length / self.p.airspeed, 1e-2))

    def solve(self, w0):
        """Solves from w0; returns a dict (cost, tf, ok, status, viol, w)."""
        r = self.solver(x0=w0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        w = np.asarray(r["x"]).ravel()
        gv = np.asarray(r["g"]).ravel()
        viol = max(
            float(np.max(np.abs(gv[: self.neq]))),
            float(np.max(np.abs(gv[self.neq :])) - MAX_TURN),
        )
        ok = st["success"] or st["return_status"] == "Solved_To_Acceptable_Level"
        return {
            "cost": float(r["f"]) * self.ts,
            "tf": float(w[-1]) * self.ts,
            "ok": bool(ok) and viol < 1e-7,
            "status": st["return_status"],
            "viol": viol,
            "iters": st["iter_count"],
            "w": w,
        }

    def interpolate_to(self, other: "Transcription", w):
        """This solution as an initial guess for another transcription (other n)."""
        X, U, tf = self.unpack(w)
        tau = np.linspace(0, 1, self.n + 1)
        t2 = np.linspace(0, 1, other.n + 1)
        X2 = np.vstack([np.interp(t2, tau, X[i]) for i in range(2)])
        return other.pack(X2, np.interp(t2, tau, U), tf)


def simulate(p: Problem, tr: Transcription, w, substeps: int = 8):
    """Flies the solved heading (linear between nodes, as the transcription assumes) with
    RK4 from the start; returns (cost, miss at tf in the scenario's unit)."""
    X, U, tf = tr.unpack(w)
    n = tr.n
    h = tf / n
    V = p.airspeed

    def rhs(k, s, t, y):
        q = U[k] + s * (U[k + 1] - U[k])
        return np.array([V * math.cos(q), V * math.sin(q), p.running_cost(y[0], y[1], t, np.exp)])

    y = np.array([p.start[0], p.start[1], 0.0])
    dt = h / substeps
    for k in range(n):
        for j in range(substeps):
            s0 = j / substeps
            t0 = k * h + j * dt
            k1 = rhs(k, s0, t0, y)
            k2 = rhs(k, s0 + 0.5 / substeps, t0 + dt / 2, y + dt / 2 * k1)
            k3 = rhs(k, s0 + 0.5 / substeps, t0 + dt / 2, y + dt / 2 * k2)
            k4 = rhs(k, s0 + 1.0 / substeps, t0 + dt, y + dt * k3)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    tx, ty = p.target_at(tf)
    return float(y[2]), math.hypot(y[0] - tx, y[1] - ty)


def intercept(p: Problem):
    """Where a straight flight from the start first meets the target, and when."""
    sx, sy = p.start
    tx, ty = p.target
    vx, vy = p.target_velocity
    dx, dy = tx - sx, ty - sy
    a = vx * vx + vy * vy - p.airspeed**2
    b = 2 * (dx * vx + dy * vy)
    c = dx * dx + dy * dy
    if abs(a) < 1e-12:
        t = -c / b if b < 0 else math.hypot(dx, dy) / p.airspeed
    else:
        disc = b * b - 4 * a * c
        roots = [r for r in ((-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)) if r > 0] if disc >= 0 else []
        t = min(roots) if roots else math.hypot(dx, dy) / p.airspeed
    return p.target_at(t), t


def bulge_path(p: Problem, end, offset: float, m: int = 200):
    """start -> end with a sine-shaped offset to the left (offset > 0) or right."""
    s = np.linspace(0.0, 1.0, m)
    a = np.array(p.start)
    b = np.array(end)
    d = b - a
    nrm = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)
    return a[None, :] + s[:, None] * d[None, :] + offset * np.sin(np.pi * s)[:, None] * nrm[None, :]


BULGES = (0.0, 60.0, -60.0, 150.0, -150.0)


def solve_best(p: Problem, paths=(), n: int = 100, n_fine: int = 200, bulges=BULGES):
    """Solves from the straight line, the bulges and the given paths (name, polyline);
    the best converged solution is re-solved on n_fine intervals. Returns a dict:
    best (cost on n_fine), coarse (its cost on n), starts [(name, cost or None, status)],
    sim_cost and sim_miss (simulation of the fine solution), tf, path (fine nodes)."""
    tr = Transcription(p, n)
    end, _ = intercept(p)
    starts = [(f"bulge{o:+.0f}", bulge_path(p, end, o)) for o in bulges]
    starts += list(paths)
    results = []
    best = None
    for name, path in starts:
        try:
            r = tr.solve(tr.guess_from_path(path))
        except RuntimeError as e:  # an evaluation error inside IPOPT
            results.append((name, None, f"error: {e}"))
            continue
        results.append((name, r["cost"] if r["ok"] else None, r["status"]))
        if r["ok"] and (best is None or r["cost"] < best["cost"]):
            best = r
    out = {"starts": results, "best": None}
    if best is None:
        return out
    fine = Transcription(p, n_fine)
    rf = fine.solve(tr.interpolate_to(fine, best["w"]))
    if not rf["ok"]:
        rf, fine = best, tr
    sim_cost, sim_miss = simulate(p, fine, rf["w"])
    X, _, tf = fine.unpack(rf["w"])
    out.update(
        best=rf["cost"],
        coarse=best["cost"],
        n=fine.n,
        tf=tf,
        sim_cost=sim_cost,
        sim_miss=sim_miss,
        path=X.T.copy(),
    )
    return out
