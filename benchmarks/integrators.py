"""Integrator benchmark: function evaluations and wall time to reach an accuracy.

For each classic problem with a known solution (Arenstorf orbit over one
period, Euler's rigid body over 12 time units) every jaxnav solver is run over
a sweep of tolerances (adaptive) or step counts (fixed step), and SciPy's
``solve_ivp`` (RK45, DOP853, LSODA) is run over the same tolerance sweep in
the same process. Each run prints one JSON line:

    {"kind": "run", "solver": ..., "problem": ..., "setting": ..., "error": ...,
     "nfev": ..., "wall_s": ..., "compile_s": ..., ...}

followed by "summary" lines: for each target accuracy, the cheapest setting of
each solver that reaches it (its nfev and wall time).

Run:  python benchmarks/integrators.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

import jax
import jax.numpy as jnp

import jaxnav  # noqa: F401  (float64)
from jaxnav.math.integrate import problems, solve
from jaxnav.math.integrate.abm import ABM4, ABMVar
from jaxnav.math.integrate.rk4 import RK4
from jaxnav.math.integrate.rk45 import RK45


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _meta():
    return {
        "jax": jax.__version__,
        "device": str(jax.devices()[0].device_kind),
        "n_devices": jax.device_count(),
        "dtype": "float64",
        "python": platform.python_version(),
    }


def run_jaxnav(solver, prob, repeats):
    ts = jnp.array([prob.t0, prob.t1])

    @jax.jit
    def run(y0, args):
        sol = solve(solver, prob.fun, ts, y0, args)
        return sol.ys[-1], sol.state.nfev, sol.state.failed

    t0 = time.perf_counter()
    y1, nfev, failed = jax.block_until_ready(run(prob.y0, prob.args))
    compile_s = time.perf_counter() - t0
    wall = _median_time(lambda: jax.block_until_ready(run(prob.y0, prob.args)), repeats)
    err = float(np.max(np.abs(np.asarray(y1) - prob.exact(prob.t1))))
    return err, int(nfev), wall, compile_s, bool(failed)


def run_scipy(method, prob, rtol, repeats):
    from scipy.integrate import solve_ivp

    rhs = _NUMPY_RHS[prob.name]
    param = float(prob.args)

    # A plain NumPy right-hand side, so SciPy is timed on its own terms.
    def f_np(t, y):
        return rhs(t, y, param)

    kw = dict(method=method, rtol=rtol, atol=rtol * 1e-3)
    res = solve_ivp(f_np, (prob.t0, prob.t1), np.asarray(prob.y0), **kw)
    wall = _median_time(lambda: solve_ivp(f_np, (prob.t0, prob.t1), np.asarray(prob.y0), **kw), repeats)
    err = float(np.max(np.abs(res.y[:, -1] - prob.exact(prob.t1))))
    return err, int(res.nfev), wall, 0.0, not res.success


def _arenstorf_np(t, y, mu):
    mup = 1.0 - mu
    x, yy, vx, vy = y
    d1 = ((x + mu) ** 2 + yy**2) ** 1.5
    d2 = ((x - mup) ** 2 + yy**2) ** 1.5
    return np.array([vx, vy,
                     x + 2 * vy - mup * (x + mu) / d1 - mu * (x - mup) / d2,
                     yy - 2 * vx - mup * yy / d1 - mu * yy / d2])


def _rigid_np(t, y, m):
    return np.array([y[1] * y[2], -y[0] * y[2], -m * y[0] * y[1]])


_NUMPY_RHS = {"arenstorf_orbit": _arenstorf_np, "euler_rigid_body": _rigid_np}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small sweep (smoke test)")
    ap.add_argument("--repeats", type=int, default=5)
    opts = ap.parse_args()

    meta = _meta()
    if opts.quick:
        rtols = [1e-4, 1e-8]
        steps = {"arenstorf_orbit": [20000], "euler_rigid_body": [200]}
    else:
        rtols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]
        steps = {"arenstorf_orbit": [5000, 10000, 20000, 40000, 80000, 160000],
                 "euler_rigid_body": [50, 100, 200, 400, 800, 1600]}
    probs = [problems.arenstorf_orbit(), problems.euler_rigid_body()]
    rows = []

    def emit(row):
        row.update(meta)
        rows.append(row)
        print(json.dumps(row), flush=True)

    for prob in probs:
        for n in steps[prob.name]:
            for name, solver in (("jaxnav.RK4", RK4(substeps=n)), ("jaxnav.ABM4", ABM4(substeps=n))):
                err, nfev, wall, comp, failed = run_jaxnav(solver, prob, opts.repeats)
                emit(dict(kind="run", solver=name, problem=prob.name, setting=f"steps={n}",
                          error=err, nfev=nfev, wall_s=wall, compile_s=comp, failed=failed))
        for rtol in rtols:
            atol = rtol * 1e-3
            for name, solver in (("jaxnav.RK45", RK45(rtol=rtol, atol=atol, max_steps=200000)),
                                 ("jaxnav.ABMVar", ABMVar(rtol=rtol, atol=atol, max_steps=200000))):
                err, nfev, wall, comp, failed = run_jaxnav(solver, prob, opts.repeats)
                emit(dict(kind="run", solver=name, problem=prob.name, setting=f"rtol={rtol:g}",
                          error=err, nfev=nfev, wall_s=wall, compile_s=comp, failed=failed))
            for method in ("RK45", "DOP853", "LSODA"):
                err, nfev, wall, comp, failed = run_scipy(method, prob, rtol, opts.repeats)
                emit(dict(kind="run", solver=f"scipy.{method}", problem=prob.name,
                          setting=f"rtol={rtol:g}", error=err, nfev=nfev, wall_s=wall,
                          compile_s=comp, failed=failed))

    # Targets per problem: the Arenstorf orbit's close approach amplifies local
    # errors by ~1e4 over one period, so its end-point targets are looser.
    targets = {"arenstorf_orbit": (1e-3, 1e-6), "euler_rigid_body": (1e-4, 1e-8)}
    for prob in probs:
        for target in targets[prob.name]:
            for solver in sorted({r["solver"] for r in rows}):
                ok = [r for r in rows if r["solver"] == solver and r["problem"] == prob.name
                      and r["error"] <= target and not r["failed"]]
                if not ok:
                    print(json.dumps(dict(kind="summary", problem=prob.name, target=target,
                                          solver=solver, reached=False)))
                    continue
                best = min(ok, key=lambda r: r["nfev"])
                fastest = min(ok, key=lambda r: r["wall_s"])
                print(json.dumps(dict(kind="summary", problem=prob.name, target=target,
                                      solver=solver, reached=True,
                                      min_nfev=best["nfev"], min_nfev_setting=best["setting"],
                                      min_wall_s=fastest["wall_s"],
                                      min_wall_setting=fastest["setting"])), flush=True)


if __name__ == "__main__":
    main()
