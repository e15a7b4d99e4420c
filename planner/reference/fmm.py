"""The fast-marching value of a static planning problem (scikit-fmm, second order).

With a fixed target and no moving threat the simplified problem is an eikonal: the least
cost to come T(x, y) solves |grad T| = c(x, y) / V, c = (1 - K) + K g, T = 0 at the start,
and the optimal cost is T at the target. skfmm.travel_time(phi, speed = V / c, dx, order=2)
solves it on a grid. The grid is laid along the start-target line (the equation is
isotropic, so any rotation of the frame is allowed): `margin` on every side of the
segment, cell size `h` (1 ft by default).

The start is a point: the front starts from the curve where the straight flight from the
start has cost tau0 = c(start) r0 / V (r0 = 16 cells), resolved on the grid and exact to
high order near a point source (geodesics leave it straight); tau0 is added back. T at the target is interpolated bilinearly. The geodesic is traced back from the
target down grad T (RK2 steps of h / 2) and its exact cost, the line integral of c / V
along the polyline, is a feasible path's cost: an upper bound of the optimum that the
grid value is not.
"""

import math

import numpy as np
import skfmm

from problem import Problem


class Field:
    """The fast-marching solution on a grid along the course: `along` and `across` are the
    (min, max) extents, in the scenario's unit, measured from the start along the
    start-target direction and to its left."""

    def __init__(self, p: Problem, h: float, along, across, r0_cells: float = 16.0):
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
        V = p.airspeed

        def world(A, B):
            return sx + A * self.e1[0] + B * self.e2[0], sy + A * self.e1[1] + B * self.e2[1]

        X, Y = world(A, B)
        self.c = p.running_cost(X, Y, 0.0, np.exp) * np.ones_like(X)
        if not np.min(self.c) > 1e-9:
            raise ValueError(f"{p.name}: the running cost vanishes on the grid (K = 1 on flat ground): no finite speed")
        # The front starts from an iso-cost curve of the straight rays from the start:
        # rho = cost of the straight flight from the start (Gauss-Legendre on the ray),
        # exact to high order near a point source, where geodesics are straight.
        xg, wg = np.polynomial.legendre.leggauss(6)
        rho = np.zeros_like(A)
        for xi, wi in zip(0.5 * (xg + 1.0), 0.5 * wg):
            rho += wi * p.running_cost(*world(xi * A, xi * B), 0.0, np.exp)
        rho *= np.hypot(A, B) / V
        c0 = p.running_cost(sx, sy, 0.0, np.exp)
        self.tau0 = c0 * r0_cells * h / V
        phi = rho - self.tau0
        T = skfmm.travel_time(phi, V / self.c, dx=h, order=2)
        self.T = np.asarray(T, dtype=float) + self.tau0
        inside = phi < 0
        self.T[inside] = rho[inside]
        self.r0 = r0_cells * h

    def _ab(self, x, y):
        v = np.array([x - self.p.start[0], y - self.p.start[1]])
        return float(v @ self.e1), float(v @ self.e2)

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

    def value(self) -> float:
        """T at the target: the fast-marching estimate of the optimal cost."""
        return self.value_at(*self.p.target)

    def geodesic(self, max_steps: int = 200000):
        """The path traced from the target down grad T, as [(north, east)] from the start."""
        ga, gb = np.gradient(self.T, self.h)
        a, b = self._ab(*self.p.target)
        step = 0.5 * self.h
        pts = [(a, b)]

        def direction(a, b):
            va = self._bilinear(ga, a, b)
            vb = self._bilinear(gb, a, b)
            n = math.hypot(va, vb)
            return (va / n, vb / n) if n > 0 else (a / max(math.hypot(a, b), 1e-12), b / max(math.hypot(a, b), 1e-12))

        for _ in range(max_steps):
            if math.hypot(a, b) <= 2 * self.r0:
                break
            da, db = direction(a, b)
            am, bm = a - 0.5 * step * da, b - 0.5 * step * db
            da, db = direction(am, bm)
            a, b = a - step * da, b - step * db
            pts.append((a, b))
        pts.append((0.0, 0.0))
        pts.reverse()
        sx, sy = self.p.start
        return np.array([(sx + a * self.e1[0] + b * self.e2[0], sy + a * self.e1[1] + b * self.e2[1]) for a, b in pts])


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


def solve(p: Problem, h: float = 1.0, coarse_h: float = 4.0, margin: float = 150.0, coarse_margin: float = 700.0) -> dict:
    """A coarse pass (cell coarse_h, coarse_margin around the segment) finds where the
    geodesic goes; the fine grid (cell h) covers the segment and that geodesic, each
    with `margin` around. Returns value (fine T at the target), coarse_value, path (the
    fine geodesic), path_cost (its exact cost) and the fine grid's extent."""
    d = math.dist(p.start, p.target)
    coarse = Field(p, coarse_h, (-coarse_margin, d + coarse_margin), (-coarse_margin, coarse_margin))
    geo = coarse.geodesic()
    ab = np.array([coarse._ab(x, y) for x, y in geo])
    along = (min(-margin, ab[:, 0].min() - margin), max(d + margin, ab[:, 0].max() + margin))
    across = (min(-margin, ab[:, 1].min() - margin), max(margin, ab[:, 1].max() + margin))
    f = Field(p, h, along, across)
    path = f.geodesic()
    return {
        "value": f.value(),
        "coarse_value": coarse.value(),
        "path": path,
        "path_cost": path_cost(p, path),
        "extent": f.extent,
    }
