"""The optimal-control problem of one planning scenario, read from its TOML file.

Independent of rop's code: this reads the subset of rop's planning-scenario format
(config/README.md, "Planning scenarios") that family.py writes -- simplified formulation,
Gaussian hills, Gaussian threats moving at constant velocity, a target moving at constant
velocity, no wind -- and states the problem in the scenario's own length unit:

    state (x, y) = (north, east), control heading psi (from north toward east),
    x' = V cos psi,  y' = V sin psi                      (report eq. 2.61-2.62, no wind)
    g(x, y, t) = base + sum_hills A exp(-r^2/b) + sum_threats A exp(-|p - c(t)|^2/b)
    J = integral_0^tf (1 - K) + K g dt,  tf free,  (x, y)(tf) = target position at tf.

Each field evaluator works on numpy arrays and on CasADi expressions alike (it only
uses +, *, and the exp/cos/sin passed in).
"""

import math
import tomllib
from dataclasses import dataclass, field


@dataclass
class Bump:
    """A Gaussian A exp(-r^2/b) centred at (north, east) + velocity * t."""

    north: float
    east: float
    height: float
    width_b: float
    v_north: float = 0.0
    v_east: float = 0.0


@dataclass
class Problem:
    name: str
    unit: str
    k: float
    airspeed: float
    start: tuple
    target: tuple
    target_velocity: tuple = (0.0, 0.0)
    base: float = 0.0
    hills: list = field(default_factory=list)
    threats: list = field(default_factory=list)

    @property
    def static(self) -> bool:
        """No moving threat and a fixed target: the eikonal (fmm.py) applies."""
        moving = any(t.v_north != 0.0 or t.v_east != 0.0 for t in self.threats)
        return not moving and self.target_velocity == (0.0, 0.0)

    def target_at(self, t):
        return (
            self.target[0] + self.target_velocity[0] * t,
            self.target[1] + self.target_velocity[1] * t,
        )

    def g(self, x, y, t, exp):
        """The penalty g (terrain height plus threats) in the scenario's unit."""
        total = self.base
        for h in self.hills:
            dx, dy = x - h.north, y - h.east
            total = total + h.height * exp(-(dx * dx + dy * dy) / h.width_b)
        for th in self.threats:
            dx = x - (th.north + th.v_north * t)
            dy = y - (th.east + th.v_east * t)
            total = total + th.height * exp(-(dx * dx + dy * dy) / th.width_b)
        return total

    def running_cost(self, x, y, t, exp):
        """The integrand (1 - K) + K g."""
        return (1.0 - self.k) + self.k * self.g(x, y, t, exp)


ALLOWED_TOP = {
    "name",
    "description",
    "length_unit",
    "formulation",
    "k",
    "airspeed_lu_per_s",
    "clearance_lu",
    "start",
    "target",
    "terrain",
    "threats",
}


def _velocity(spec):
    speed = float(spec.get("speed_lu_per_s", 0.0))
    heading = math.radians(float(spec.get("heading_deg", 0.0)))
    if speed == 0.0:
        return 0.0, 0.0
    return speed * math.cos(heading), speed * math.sin(heading)


def load(path) -> Problem:
    """Reads a scenario file; refuses what this reference does not model."""
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    extra = set(doc) - ALLOWED_TOP
    if extra:
        raise ValueError(f"{path}: keys this reference does not model: {sorted(extra)}")
    if doc.get("formulation") != "simplified":
        raise ValueError(f"{path}: only the simplified formulation is modelled")
    terrain = doc.get("terrain", {})
    if "dem" in terrain:
        raise ValueError(f"{path}: DEM terrain is not modelled")
    hills = [
        Bump(float(h["north_lu"]), float(h["east_lu"]), float(h["height_lu"]), float(h["width_b_lu2"]))
        for h in terrain.get("hills", [])
    ]
    threats = []
    for t in doc.get("threats", []):
        vn, ve = _velocity(t)
        threats.append(
            Bump(float(t["north_lu"]), float(t["east_lu"]), float(t["height_lu"]), float(t["width_b_lu2"]), vn, ve)
        )
    tgt = doc["target"]
    return Problem(
        name=doc.get("name", str(path)),
        unit=doc["length_unit"],
        k=float(doc["k"]),
        airspeed=float(doc["airspeed_lu_per_s"]),
        start=(float(doc["start"]["north_lu"]), float(doc["start"]["east_lu"])),
        target=(float(tgt["north_lu"]), float(tgt["east_lu"])),
        target_velocity=_velocity(tgt),
        base=float(terrain.get("base_height_lu", 0.0)),
        hills=hills,
        threats=threats,
    )
