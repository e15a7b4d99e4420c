"""A seeded family of random planning scenarios in rop's TOML format (feet, simplified).

Case i of seed S depends only on (S, i) (numpy's default_rng([S, i])), so the first 50
cases are the same whatever the number asked for. Each case: start at the origin, a
target 500-1000 ft away on a random bearing, V = 100 ft/s, K in [0.1, 0.9], 1 to 6
Gaussian hills A exp(-r^2/b) (A 20-60 ft, b 5,000-20,000 ft^2) centred between start and
target and up to +-120 ft either side of the line; one case in five has a threat moving
across the path (timed to cross near when the aircraft passes), one in five a moving
target (10-40 ft/s), the rest are static.

    python3 family.py --cases 50 --seed 1 --out DIR      # writes DIR/case_000.toml ...
"""

import argparse
import math
import os

import numpy as np

AIRSPEED = 100.0


def _f(x: float) -> str:
    return repr(round(float(x), 3))


def case(seed: int, i: int) -> dict:
    """The parameters of case i (plain floats, feet, degrees)."""
    rng = np.random.default_rng([seed, i])
    dist = rng.uniform(500.0, 1000.0)
    bearing = rng.uniform(-180.0, 180.0)
    b_rad = math.radians(bearing)
    along = (math.cos(b_rad), math.sin(b_rad))
    cross = (-along[1], along[0])  # 90 deg left of the course
    k = rng.uniform(0.1, 0.9)
    kind = ("moving_threat", "moving_target", "static", "static", "static")[i % 5]
    hills = []
    for _ in range(int(rng.integers(1, 7))):
        s = rng.uniform(0.15, 0.85) * dist
        d = rng.uniform(-120.0, 120.0)
        hills.append(
            {
                "north": s * along[0] + d * cross[0],
                "east": s * along[1] + d * cross[1],
                "height": rng.uniform(20.0, 60.0),
                "width_b": rng.uniform(5000.0, 20000.0),
            }
        )
    c = {
        "name": f"case_{i:03d}",
        "kind": kind,
        "k": k,
        "target": (dist * along[0], dist * along[1]),
        "hills": hills,
        "threats": [],
    }
    if kind == "moving_threat":
        s = rng.uniform(0.3, 0.7) * dist
        side = rng.choice([-1.0, 1.0])
        off = rng.uniform(200.0, 400.0)
        # crosses the course where the aircraft is at about s / V
        speed = off / (s / AIRSPEED) * rng.uniform(0.7, 1.3)
        heading = bearing + (90.0 if side < 0 else -90.0)  # from its side toward the course
        c["threats"].append(
            {
                "north": s * along[0] + side * off * cross[0],
                "east": s * along[1] + side * off * cross[1],
                "height": rng.uniform(30.0, 60.0),
                "width_b": rng.uniform(5000.0, 15000.0),
                "speed": speed,
                "heading": heading,
            }
        )
    if kind == "moving_target":
        c["target_speed"] = rng.uniform(10.0, 40.0)
        c["target_heading"] = rng.uniform(-180.0, 180.0)
    return c


def toml_text(c: dict) -> str:
    lines = [
        f"# Reference family case (planner/reference/family.py): {c['kind']}, {len(c['hills'])} hill(s).",
        f'name = "{c["name"]}"',
        f'description = "random reference case, {c["kind"]}"',
        'length_unit = "ft"',
        'formulation = "simplified"',
        f"k = {_f(c['k'])}",
        f"airspeed_lu_per_s = {_f(AIRSPEED)}",
        "",
        "[start]",
        "north_lu = 0.0",
        "east_lu = 0.0",
        "",
        "[target]",
        f"north_lu = {_f(c['target'][0])}",
        f"east_lu = {_f(c['target'][1])}",
    ]
    if "target_speed" in c:
        lines += [f"speed_lu_per_s = {_f(c['target_speed'])}", f"heading_deg = {_f(c['target_heading'])}"]
    for h in c["hills"]:
        lines += [
            "",
            "[[terrain.hills]]",
            f"north_lu = {_f(h['north'])}",
            f"east_lu = {_f(h['east'])}",
            f"height_lu = {_f(h['height'])}",
            f"width_b_lu2 = {_f(h['width_b'])}",
        ]
    for t in c["threats"]:
        lines += [
            "",
            "[[threats]]",
            f"north_lu = {_f(t['north'])}",
            f"east_lu = {_f(t['east'])}",
            f"height_lu = {_f(t['height'])}",
            f"width_b_lu2 = {_f(t['width_b'])}",
            f"speed_lu_per_s = {_f(t['speed'])}",
            f"heading_deg = {_f(t['heading'])}",
        ]
    return "\n".join(lines) + "\n"


def write(seed: int, cases: int, out: str) -> list:
    """Writes cases 0..cases-1 into out; returns [(name, kind, path)]."""
    os.makedirs(out, exist_ok=True)
    written = []
    for i in range(cases):
        c = case(seed, i)
        path = os.path.join(out, c["name"] + ".toml")
        with open(path, "w") as f:
            f.write(toml_text(c))
        written.append((c["name"], c["kind"], path))
    return written


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    for name, kind, path in write(a.seed, a.cases, a.out):
        print(f"{name} {kind} {path}")


if __name__ == "__main__":
    main()
