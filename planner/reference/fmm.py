"""The fast-marching value of a static planning problem (scikit-fmm, second order).

With a fixed target and no moving threat the simplified problem is an eikonal: the least
cost to come T(x, y) solves |grad T| = c(x, y) / V, c = (1 - K) + K g, T = 0 at the start,
and the optimal cost is T at the target. skfmm.travel_time(phi, speed = V / c, dx, order=2)
solves it on a grid laid along the start-target line (the equation is isotropic, so any
rotation of the frame is allowed).

The start is a point, the classic weak spot of fast marching: the front starts from the
curve where the straight flight from the source has cost tau0 = c(source) r0 / V (r0 = 16
units, at least 3 cells), resolved on the grid and accurate to high order (near a point source geodesics
are straight), and tau0 is added back. T at the target is interpolated bilinearly.

Where the fine grid must reach is found by a coarse pass from both ends (solve()); the
geodesic through the best crossing of the segment's bisector is the direct solver's seed,
and its exact cost (the line integral of c / V along it) is a feasible path's cost, an
upper bound of the optimum that the grid value is not.
"""

import math

import numpy as np
import skfmm

from problem import Problem


class Field:
    """The fast-marching cost to come from `source` ("start" or "target") on a grid along
    the course: `along` and `across` are the (min, max) extents, in the scenario's unit,
    measured from the start along the start-target direction and to its left."""

    def __init__(self, p: Problem, h: float, along, across, source: str = "start", r0: float = 16.0):
        if not p.static:
            raise ValueError(f"{p.name}: fast marching needs a static problem (fixed target, no moving threat)")
        self.p, self.h = p, h
        sx, sy = p.start
        tx, ty = p.target
        self.d = math.hypot(tx - sx, ty - sy)
        self.e1 = np.array([(tx - sx) / self.d, (ty - sy) / self.d])  # along the course
        self.e2 = np.array([-self.e1[1], self.e1[0]])  # to its left
        self.a0, self.b0 = along[0], across[0]
        na = int(math.ceil((along[1] - along[0]) / h)) + 1
        nb = int(math.ceil((across[1] - across[0]) / h)) + 1
        a = self.a0 + h * np.arange(na)
        b = self.b0 + h * np.arange(nb)
        A, B = np.meshgrid(a, b, indexing="ij")
        self.extent = (along, across)
        self.source = (0.0, 0.0) if source == "start" else (self.d, 0.0)
        V = p.airspeed

        def world(A, B):
            return sx + A * self.e1[0] + B * self.e2[0], sy + A * self.e1[1] + B * self.e2[1]

        X, Y = world(A, B)
        self.c = p.running_cost(X, Y, 0.0, np.exp) * np.ones_like(X)
        if not np.min(self.c) > 1e-9:
            raise ValueError(f"{p.name}: the running cost vanishes on the grid (K = 1 on flat ground): no finite speed")
        # The front starts from an iso-cost curve of the straight rays from the source:
        # rho = cost of the straight flight from it (Gauss-Legendre on the ray), exact to
        # high order near a point source, where geodesics are straight.
        sa, sb = self.source
        xg, wg = np.polynomial.legendre.leggauss(6)
        rho = np.zeros_like(A)
        for xi, wi in zip(0.5 * (xg + 1.0), 0.5 * wg):
            rho += wi * p.running_cost(*world(sa + xi * (A - sa), sb + xi * (B - sb)), 0.0, np.exp)
        rho *= np.hypot(A - sa, B - sb) / V
        c0 = p.running_cost(*world(sa, sb), 0.0, np.exp)
        r0 = max(r0, 3.0 * h)
        self.tau0 = c0 * r0 / V
        phi = rho - self.tau0
        T = skfmm.travel_time(phi, V / self.c, dx=h, order=2)
        self.T = np.asarray(T, dtype=float) + self.tau0
        inside = phi < 0
        self.T[inside] = rho[inside]
        self.r0 = r0
        self.A, self.B = A, B

    def _ab(self, x, y):
        v = np.array([x - self.p.start[0], y - self.p.start[1]])
        return float(v @ self.e1), float(v @ self.e2)

    def _xy(self, a, b):
        sx, sy = self.p.start
        return sx + a * self.e1[0] + b * self.e2[0], sy + a * self.e1[1] + b * self.e2[1]

    def _bilinear(self, F, a, b):
        i = (a - self.a0) / self.h
        j = (b - self.b0) / self.h
        i0 = min(max(int(math.floor(i)), 0), F.shape[0] - 2)
        j0 = min(max(int(math.floor(j)), 0), F.shape[1] - 2)
        fi, fj = i - i0, j - j0
        return (
            F[i0, j0] * (1 - fi) * (1 - fj)
            + F[i0 + 1, j0] * fi * (1 - fj)
            + F[i0, j0 + 1] * (1 - fi) * fj
            + F[i0 + 1, j0 + 1] * fi * fj
        )

    def value_at(self, x, y) -> float:
        a, b = self._ab(x, y)
        return float(self._bilinear(self.T, a, b))

    def descend(self, a, b, max_steps: int = 200000):
        """From (along, across) down grad T to the source: [(along, across)], source last."""
        ga, gb = np.gradient(self.T, self.h)
        step = 0.5 * self.h
        sa, sb = self.source
        pts = [(a, b)]

        def direction(a, b):
            va = self._bilinear(ga, a, b)
            vb = self._bilinear(gb, a, b)
            n = math.hypot(va, vb)
            if n > 0:
                return va / n, vb / n
            r = max(math.hypot(a - sa, b - sb), 1e-12)
            return (a - sa) / r, (b - sb) / r

        for _ in range(max_steps):
            if math.hypot(a - sa, b - sb) <= 2 * self.r0:
                break
            da, db = direction(a, b)
            da, db = direction(a - 0.5 * step * da, b - 0.5 * step * db)
            a, b = a - step * da, b - step * db
            pts.append((a, b))
        pts.append((sa, sb))
        return pts


def path_cost(p: Problem, path, sub: int = 8) -> float:
    """The cost of flying a polyline at V in a static field: integral of c ds / V, each
    segment by Gauss-Legendre with `sub` points."""
    P = np.asarray(path, dtype=float)
    xg, wg = np.polynomial.legendre.leggauss(sub)
    s = 0.5 * (xg + 1.0)
    total = 0.0
    for (x0, y0), (x1, y1) in zip(P[:-1], P[1:]):
        ln = math.hypot(x1 - x0, y1 - y0)
        if ln == 0:
            continue
        cx = x0 + s * (x1 - x0)
        cy = y0 + s * (y1 - y0)
        total += ln * 0.5 * float(np.sum(wg * p.running_cost(cx, cy, 0.0, np.exp)))
    return total / p.airspeed


def solve(p: Problem, h: float = 1.0, coarse_h: float = 4.0, margin: float = 150.0, coarse_margin: float = 700.0, slack: float = 0.05) -> dict:
    """A coarse pass (cell coarse_h, coarse_margin around the segment) from both ends: the
    sum S = T_start + T_target is the cost of the best path through a point, its least
    value on the bisector of the segment (every path crosses it) marks the optimum, and
    the geodesic through that point (descending both fields) is the seed path. The fine
    grid (cell h) covers every point with S within `slack` of that least value, with
    `margin` around. Returns value (fine T at the target), coarse_value, path (the coarse
    geodesic), path_cost (its exact cost) and the fine grid's extent."""
    d = math.dist(p.start, p.target)
    box = ((-coarse_margin, d + coarse_margin), (-coarse_margin, coarse_margin))
    fs = Field(p, coarse_h, *box, source="start")
    ft = Field(p, coarse_h, *box, source="target")
    S = fs.T + ft.T
    i_mid = int(round((d / 2 - fs.a0) / coarse_h))
    j = int(np.argmin(S[i_mid]))
    a_mid, b_mid = float(fs.A[i_mid, j]), float(fs.B[i_mid, j])
    best = float(S[i_mid, j])
    near = S <= best * (1.0 + slack)
    along = (min(-margin, fs.A[near].min() - margin), max(d + margin, fs.A[near].max() + margin))
    across = (min(-margin, fs.B[near].min() - margin), max(margin, fs.B[near].max() + margin))
    ab = fs.descend(a_mid, b_mid)[::-1] + ft.descend(a_mid, b_mid)[1:]
    path = np.array([fs._xy(a, b) for a, b in ab])
    f = Field(p, h, along, across, source="start")
    return {
        "value": f.value_at(*p.target),
        "coarse_value": fs.value_at(*p.target),
        "coarse_bisector": best,
        "path": path,
        "path_cost": path_cost(p, path),
        "extent": f.extent,
    }
