"""How accurate the referee is: direct transcription and fast marching against known answers.

    python3 accuracy.py [--rop PATH_TO_ROP] [--cases 0,2,3,4,7] [--seed 1]

1. Flat ground (K = 0.5, 700 ft): the optimum is the straight line, cost D / V (1 - K).
2. The shipped single hill (hill_k1_a40_simplified.toml) at K = 0.5: direct on 100 /
   200 / 400 intervals, fast marching on 2 ft and 1 ft cells, and rop plan's cost when
   --rop is given.
3. Family cases (static ones get fast marching too): the best direct solution on 100
   intervals re-solved on 400, and its simulated cost (RK4 of the solved heading).
"""

import argparse
import math
import os
import subprocess
import sys
import json
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import direct  # noqa: E402
import family  # noqa: E402
import fmm  # noqa: E402
import problem  # noqa: E402

FLAT = """name = "flat"
length_unit = "ft"
formulation = "simplified"
k = 0.5
airspeed_lu_per_s = 100.0
[start]
north_lu = 0.0
east_lu = 0.0
[target]
north_lu = 700.0
east_lu = 0.0
"""


def refine(p, n_list, paths=()):
    """Best of the usual starts on n_list[0] intervals, then re-solved on each n."""
    tr = direct.Transcription(p, n_list[0])
    end, _ = direct.intercept(p)
    best = None
    for _, path in [(o, direct.bulge_path(p, end, o)) for o in direct.BULGES] + list(paths):
        r = tr.solve(tr.guess_from_path(path))
        if r["ok"] and (best is None or r["cost"] < best["cost"]):
            best = r
    out = [(n_list[0], best["cost"], direct.simulate(p, tr, best["w"]))]
    for n in n_list[1:]:
        t2 = direct.Transcription(p, n)
        r = t2.solve(tr.interpolate_to(t2, best["w"]))
        out.append((n, r["cost"], direct.simulate(p, t2, r["w"])))
    return out


def rop_cost(rop, path):
    r = subprocess.run([rop, "plan", path, "--json"], capture_output=True, text=True, timeout=300)
    return json.loads(r.stdout.strip().splitlines()[-1]).get("cost") if r.returncode == 0 else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rop")
    ap.add_argument("--cases", default="2,3,4,7,8")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="rop-ref-accuracy-")
    flat = os.path.join(tmp, "flat.toml")
    with open(flat, "w") as f:
        f.write(FLAT)
    p = problem.load(flat)
    exact = 700.0 / 100.0 * 0.5
    (n, c, (sc, miss)), = refine(p, [100])
    fm = fmm.solve(p, h=1.0)
    print(flush=True)
    print(f"flat: exact {exact:.8f}  direct(100) {c:.8f} ({c / exact - 1:+.1e})  fmm(1 ft) {fm['value']:.8f} ({fm['value'] / exact - 1:+.1e})")
    # The shipped single hill (A = 40 ft, b = 10,000 ft², 700 ft) at K = 0.5: at K = 1 the
    # problem has no minimum (g tends to 0 far from the hill, so ever wider detours cost
    # ever less; the shipped K = 1 results are local extremals), at K = 0 it is the line.
    root = os.path.abspath(os.path.join(HERE, "..", ".."))
    with open(os.path.join(root, "config", "scenarios", "hill_k1_a40_simplified.toml")) as f:
        text = f.read().replace("k = 1.0", "k = 0.5")
    path = os.path.join(tmp, "hill_k05_a40.toml")
    with open(path, "w") as f:
        f.write(text)
    p = problem.load(path)
    rows = refine(p, [100, 200, 400])
    f2 = fmm.solve(p, h=2.0)["value"]
    f1 = fmm.solve(p, h=1.0)["value"]
    rc = rop_cost(a.rop, path) if a.rop else None
    d = "  ".join(f"n={n}: {c:.7f} (sim {sc:.7f}, miss {m:.1e} ft)" for n, c, (sc, m) in rows)
    print(f"hill K=0.5 A=40: {d}  fmm 2 ft {f2:.7f}, 1 ft {f1:.7f}" + (f"  rop {rc:.7f}" if rc is not None else ""), flush=True)
    for i in [int(x) for x in a.cases.split(",") if x]:
        c = family.case(a.seed, i)
        path = os.path.join(tmp, c["name"] + ".toml")
        with open(path, "w") as f:
            f.write(family.toml_text(c))
        p = problem.load(path)
        extra = []
        fv = ""
        if p.static:
            fr = fmm.solve(p, h=1.0)
            extra = [("fmm", fr["path"])]
            fv = f"  fmm 1 ft {fr['value']:.6f}, geodesic {fr['path_cost']:.6f}"
        rows = refine(p, [100, 400], extra)
        (n1, c1, (s1, m1)), (n4, c4, (s4, m4)) = rows
        print(
            f"{c['name']} {c['kind']}: n=100 {c1:.7f}, n=400 {c4:.7f} (rel diff {c1 / c4 - 1:+.1e}), "
            f"simulated {s4:.7f} (miss {m4:.1e} ft){fv}" + (f", fmm vs direct {fr['value'] / c4 - 1:+.2e}" if p.static else ""),
            flush=True,
        )


if __name__ == "__main__":
    main()
