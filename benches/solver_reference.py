#!/usr/bin/env python3
"""Reference solvers on the swing-solver benchmark's instances: CasADi/IPOPT and SciPy SLSQP.

`cargo bench --bench solver` writes the instances (and its own and the slsqp crate's
objectives) to target/solver-bench/instances.jsonl; this script rebuilds the arm model from the
file's header line (an independent implementation of the modified-DH kinematics), solves every
instance with IPOPT (exact Hessian) and SciPy's SLSQP (CasADi gradients), times both, and
reports how often aadc's objective is within 1e-6 (relative) of IPOPT's.

Usage: python benches/solver_reference.py [INSTANCES.jsonl]   (pins: benches/requirements.txt)
"""

import json
import os
import sys
import time

import casadi as ca
import numpy as np
from scipy.optimize import minimize


def dh(alpha, a, d, theta):
    """Modified DH (Craig): RotX(alpha) TransX(a) RotZ(theta) TransZ(d), eq 8 with +cos(alpha)."""
    ct, st, ca_, sa = ca.cos(theta), ca.sin(theta), np.cos(alpha), np.sin(alpha)
    rot = ca.vertcat(
        ca.horzcat(ct, -st, 0),
        ca.horzcat(st * ca_, ct * ca_, -sa),
        ca.horzcat(st * sa, ct * sa, ca_),
    )
    return rot, ca.DM([a, -d * sa, d * ca_])


def build(model):
    """CasADi functions of (q, p) with p = [tau_t(3), q_now(4), load, g(3), w1(3), w2(4), d_s]."""
    q = ca.SX.sym("q", 4)
    p = ca.SX.sym("p", 19)
    tau_t, q_now, load, g, w1, w2, d_s = p[0:3], p[3:7], p[7], p[8:11], p[11:14], p[14:18], p[18]
    rot, pos = ca.SX.eye(3), ca.DM(model["mount_m"])
    points = []
    for i, (alpha, a, d, off) in enumerate(model["dh"]):
        r, t = dh(alpha, a, d, q[i] + off)
        pos = pos + rot @ t
        rot = rot @ r
        points.append(pos + rot @ ca.DM(model["coms_m"][i]))
    payload = pos + rot @ ca.DM(model["payload_point_m"])
    moment = sum(m * pt for m, pt in zip(model["masses_kg"], points)) + load * payload
    tau = ca.cross(moment, g)
    e = tau - tau_t
    f = 0.5 * ca.sumsqr(ca.sqrt(w1) * e) + 0.5 * ca.sumsqr(ca.sqrt(w2) * (q - q_now))
    cons = ca.vertcat(*[points[i][2] - d_s for i in (1, 2, 3)])
    return q, p, f, cons, tau


def params(inst):
    return np.concatenate([
        inst["tau_target"], inst["q_now"], [inst["load_kg"]], inst["gravity_body"],
        inst["w1"], inst["w2"], [inst["d_s"]],
    ])


def summary(times_ms):
    t = np.sort(np.asarray(times_ms))
    return np.median(t), t[int(round((len(t) - 1) * 0.99))]


def main():
    target = os.environ.get("CARGO_TARGET_DIR", "target")
    path = sys.argv[1] if len(sys.argv) > 1 else f"{target}/solver-bench/instances.jsonl"
    with open(path) as fh:
        header = json.loads(fh.readline())
        instances = [json.loads(line) for line in fh]
    model = header["model"]
    q, p, f, cons, tau = build(model)
    tau_fun = ca.Function("tau", [q, p], [tau])
    nlp = {"x": q, "p": p, "f": f, "g": cons}
    ipopt = ca.nlpsol("ipopt", "ipopt", nlp, {
        "print_time": False,
        # No bound relaxation (IPOPT's default relaxes bounds and constraints by 1e-8, which
        # buys it a slightly lower F at a slightly infeasible point).
        "ipopt": {"print_level": 0, "tol": 1e-10, "acceptable_iter": 0, "sb": "yes",
                  "bound_relax_factor": 0.0, "constr_viol_tol": 1e-12},
    })
    f_fun = ca.Function("f", [q, p], [f, ca.gradient(f, q)])
    g_fun = ca.Function("g", [q, p], [cons, ca.jacobian(cons, q)])
    lb, ub = np.array(model["q_min"]), np.array(model["q_max"])

    rows = {}
    for inst in instances:
        pv = params(inst)
        x0 = np.clip(inst["q_now"], lb, ub)
        t0 = time.perf_counter()
        sol = ipopt(x0=x0, p=pv, lbx=lb, ubx=ub, lbg=0, ubg=np.inf)
        t_ipopt = (time.perf_counter() - t0) * 1e3
        ok_ipopt = ipopt.stats()["success"]
        f_ipopt = float(sol["f"])
        x_ipopt = np.asarray(sol["x"]).ravel()
        violation = max(0.0, -float(np.min(np.asarray(sol["g"]))),
                        float(np.max(np.maximum(lb - x_ipopt, x_ipopt - ub))))

        t0 = time.perf_counter()
        res = minimize(
            lambda x: float(f_fun(x, pv)[0]),
            x0,
            jac=lambda x: np.asarray(f_fun(x, pv)[1]).ravel(),
            bounds=list(zip(lb, ub)),
            constraints=[{
                "type": "ineq",
                "fun": lambda x: np.asarray(g_fun(x, pv)[0]).ravel(),
                "jac": lambda x: np.asarray(g_fun(x, pv)[1]),
            }],
            method="SLSQP",
            options={"ftol": 1e-12, "maxiter": 200},
        )
        t_scipy = (time.perf_counter() - t0) * 1e3

        tau_at = np.asarray(tau_fun(x_ipopt, pv)).ravel()
        beyond_reach = np.linalg.norm(tau_at - np.asarray(inst["tau_target"])) > 0.05
        ours = inst["aadc_objective"]
        scale = abs(f_ipopt)
        within = abs(ours - f_ipopt) <= 1e-6 * scale + 1e-12
        not_worse = ours <= f_ipopt + 1e-6 * scale + 1e-12
        r = rows.setdefault(inst["set"], {"ipopt": [], "scipy": [], "n": 0, "within": 0,
                                           "not_worse": 0, "ipopt_fail": 0, "scipy_within": 0,
                                           "beyond_reach": 0})
        r["beyond_reach"] += beyond_reach
        r["ipopt_violation"] = max(r.get("ipopt_violation", 0.0), violation)
        r["ipopt"].append(t_ipopt)
        r["scipy"].append(t_scipy)
        r["n"] += 1
        r["within"] += within
        r["not_worse"] += not_worse
        r["ipopt_fail"] += not ok_ipopt
        r["scipy_within"] += abs(res.fun - f_ipopt) <= 1e-6 * scale + 1e-12

    print(f"instances: {path}")
    print("| solver | instances | n | median ms | p99 ms |")
    print("|---|---|---|---|---|")
    for name, r in rows.items():
        for solver in ("ipopt", "scipy"):
            med, p99 = summary(r[solver])
            label = "CasADi/IPOPT (exact Hessian, tol 1e-10, no bound relaxation)" if solver == "ipopt" else "SciPy SLSQP (CasADi gradients)"
            print(f"| {label} | {name} | {r['n']} | {med:.3f} | {p99:.3f} |")
    print()
    for name, r in rows.items():
        n = r["n"]
        print(f"{name}: aadc objective within 1e-6 rel. of IPOPT on {r['within']}/{n} "
              f"({100.0 * r['within'] / n:.2f}%), not worse on {r['not_worse']}/{n}; "
              f"SciPy SLSQP within on {r['scipy_within']}/{n}; IPOPT reported failure on {r['ipopt_fail']}; "
              f"residual > 0.05 N·m at IPOPT's optimum on {r['beyond_reach']}/{n}; "
              f"IPOPT's max violation {r['ipopt_violation']:.1e}")


if __name__ == "__main__":
    main()
