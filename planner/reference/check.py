"""Independent check of `rop plan`'s optimality on a seeded random family of scenarios.

    python3 check.py --rop PATH_TO_ROP --cases 50 --seed 1 --out DIR [--jobs 2]

For each case of family.py: `rop plan CASE.toml --json --out DIR/CASE` (its "cost" and
"valid", its trajectory.csv), the direct transcription (direct.py) from the straight line,
bulges to both sides, rop's own path and, for a static case, the fast-marching geodesic;
and for a static case the fast-marching value (fmm.py). One line per case; a case fails
when rop has no valid path, when rop's cost exceeds the best direct cost by more than
--tol (0.1 %), or (static) exceeds the fast-marching value by more than --tol. The last
line is "N passed, M failed"; the exit status is 1 when a case failed.

--fake-rop-cost-scale S multiplies rop's cost by S before the comparison (a deliberately
worse answer, to show that the checker fails it).

--loiter-limit: a failed moving-target case whose best direct solution takes more than
LOITER_FACTOR times the straight-line intercept time is reported as "loiter", not as a
failure, and the last line becomes "N passed, M failed, L loiter". Such an optimum waits
for the target by circling over open ground: there g is flat, the costates vanish and
H = 1 - K + K g (a singular arc, the heading free), which no regular extremal of rop's
indirect method (H_psipsi = A4 - H > 0) follows. This is a known limit of the method,
said as such, not a pass.
"""

import argparse
import csv
import json
import math
import multiprocessing
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import direct  # noqa: E402
import family  # noqa: E402
import fmm  # noqa: E402
import problem  # noqa: E402

FT = 0.3048
# A direct solution longer than this many straight-line intercept times loiters.
LOITER_FACTOR = 2.0


def verdict(rop_valid, rop_cost, direct_best, fmm_value, tol=1e-3):
    """(passed, reason) for one case. direct_best and fmm_value may be None (not
    available); rop's cost must not exceed either by more than the relative tol."""
    if not rop_valid or rop_cost is None or not math.isfinite(rop_cost):
        return False, "rop has no valid path"
    reasons = []
    if direct_best is not None and rop_cost > direct_best * (1.0 + tol):
        reasons.append(f"rop {100 * (rop_cost / direct_best - 1):+.3f}% above direct")
    if fmm_value is not None and rop_cost > fmm_value * (1.0 + tol):
        reasons.append(f"rop {100 * (rop_cost / fmm_value - 1):+.3f}% above fmm")
    if reasons:
        return False, "; ".join(reasons)
    return True, "ok"


def read_rop_path(path, unit):
    """rop's trajectory.csv (metres) as [(north, east)] in the scenario's unit."""
    scale = 1.0 / FT if unit == "ft" else 1.0
    pts = []
    with open(path) as f:
        for row in csv.DictReader(f):
            pts.append((float(row["north_m"]) * scale, float(row["east_m"]) * scale))
    return pts


def run_rop(rop, case_path, case_dir, timeout):
    os.makedirs(case_dir, exist_ok=True)
    t0 = time.monotonic()
    try:
        r = subprocess.run(
            [rop, "plan", case_path, "--json", "--out", case_dir],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {"valid": False, "cost": None, "error": f"rop plan did not finish within {timeout} s"}
    dt = time.monotonic() - t0
    if r.returncode != 0:
        return {"valid": False, "cost": None, "error": f"rop plan exited {r.returncode}: {r.stderr.strip()[-300:]}", "seconds": dt}
    try:
        rep = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError) as e:
        return {"valid": False, "cost": None, "error": f"rop plan printed no JSON: {e}", "seconds": dt}
    return {"valid": bool(rep.get("valid")), "cost": rep.get("cost"), "tf": rep.get("tf_s"), "seconds": dt}


def check_case(job):
    name, kind, path, a = job
    t0 = time.monotonic()
    p = problem.load(path)
    case_dir = os.path.join(a["out"], name)
    rop = run_rop(a["rop"], path, case_dir, a["rop_timeout"])
    if rop.get("cost") is not None:
        rop["cost"] *= a["scale"]
    paths = []
    traj = os.path.join(case_dir, "trajectory.csv")
    if os.path.exists(traj):
        try:
            rp = read_rop_path(traj, p.unit)
            if len(rp) >= 2:
                paths.append(("rop", rp))
        except (ValueError, KeyError) as e:
            rop["error"] = f"unreadable trajectory.csv: {e}"
    fm = None
    if p.static:
        fm = fmm.solve(p, h=a["fmm_h"])
        paths.append(("fmm", fm["path"]))
    d = direct.solve_best(p, paths=paths)
    ok, reason = verdict(rop["valid"], rop.get("cost"), d["best"], fm["value"] if fm else None, a["tol"])
    _, t_straight = direct.intercept(p)
    loiter = kind == "moving_target" and d.get("tf") is not None and d["tf"] > LOITER_FACTOR * t_straight
    # The referee's own trouble is a failure too (the check could not be made), said as such.
    if d["best"] is None:
        ok, reason = False, f"{reason}; referee: no direct solution converged"
    elif d["sim_miss"] > 0.5 or abs(d["sim_cost"] / d["best"] - 1.0) > 1e-4:
        ok, reason = False, f"{reason}; referee: direct solution does not fly (simulated cost {d['sim_cost']:.6f}, miss {d['sim_miss']:.2e})"
    return {
        "name": name,
        "kind": kind,
        "k": p.k,
        "hills": len(p.hills),
        "rop": rop,
        "direct": {key: d.get(key) for key in ("best", "coarse", "n", "tf", "sim_cost", "sim_miss")},
        "direct_starts": d["starts"],
        "fmm": None if fm is None else {key: fm[key] for key in ("value", "coarse_value", "path_cost", "extent")},
        "passed": ok,
        "loiter": loiter,
        "straight_intercept_s": t_straight,
        "reason": reason if not rop.get("error") else f"{reason} ({rop['error']})",
        "seconds": time.monotonic() - t0,
    }


def fmt(x, w=10):
    return f"{x:{w}.4f}" if x is not None else f"{'-':>{w}}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rop", required=True, help="the rop binary")
    ap.add_argument("--cases", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", required=True, help="directory for the cases, rop's output and summary.json")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--tol", type=float, default=1e-3, help="relative tolerance (default 0.1 %%)")
    ap.add_argument("--fmm-h", type=float, default=1.0, help="fast-marching cell, scenario unit")
    ap.add_argument("--rop-timeout", type=float, default=120.0)
    ap.add_argument("--fake-rop-cost-scale", type=float, default=1.0, dest="scale")
    ap.add_argument("--loiter-limit", action="store_true", dest="loiter_limit",
                    help="report a failed moving-target case whose direct optimum loiters as 'loiter', not failed")
    ap.add_argument("--kinds", default="static,moving_threat,moving_target",
                    help="which kinds of case of the family to check (comma-separated)")
    a = ap.parse_args(argv)
    if not os.access(a.rop, os.X_OK):
        print(f"check: {a.rop} is not an executable rop binary", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    cases = family.write(a.seed, a.cases, os.path.join(a.out, "cases"))
    opts = {"rop": os.path.abspath(a.rop), "out": a.out, "tol": a.tol, "fmm_h": a.fmm_h, "rop_timeout": a.rop_timeout, "scale": a.scale}
    kinds = set(a.kinds.split(","))
    unknown = kinds - {"static", "moving_threat", "moving_target"}
    if unknown:
        print(f"check: --kinds: unknown kind {sorted(unknown)[0]!r}", file=sys.stderr)
        return 2
    jobs = [(n, k, pth, opts) for n, k, pth in cases if k in kinds]
    print(f"{'case':9} {'kind':14} {'K':>5} {'hills':>5} {'rop':>10} {'direct':>10} {'fmm':>10}  verdict", flush=True)
    results = []
    with multiprocessing.Pool(max(1, a.jobs)) as pool:
        for r in pool.imap(check_case, jobs):
            results.append(r)
            fv = r["fmm"]["value"] if r["fmm"] else None
            excused = a.loiter_limit and not r["passed"] and r["loiter"]
            word = "pass" if r["passed"] else ("LOITER" if excused else "FAIL")
            print(
                f"{r['name']:9} {r['kind']:14} {r['k']:5.3f} {r['hills']:5d} {fmt(r['rop'].get('cost'))} {fmt(r['direct']['best'])} {fmt(fv)}  "
                f"{word} {'' if r['passed'] else r['reason']}"
                + (f" (direct tf {r['direct']['tf']:.1f} s, straight intercept {r['straight_intercept_s']:.1f} s)" if excused else ""),
                flush=True,
            )
    passed = sum(r["passed"] for r in results)
    loitered = sum(1 for r in results if a.loiter_limit and not r["passed"] and r["loiter"])
    failed = len(results) - passed - loitered
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump({"seed": a.seed, "tol": a.tol, "scale": a.scale, "seconds": time.monotonic() - t0, "cases": results}, f, indent=1)
    print(f"checked {len(results)} cases in {time.monotonic() - t0:.0f} s (seed {a.seed}, tol {a.tol:g})")
    print(f"{passed} passed, {failed} failed" + (f", {loitered} loiter" if a.loiter_limit else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
