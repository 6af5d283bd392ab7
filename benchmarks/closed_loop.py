"""Benchmark: one 600 s closed-loop flight of the shipped route — what a notebook user waits for.

The shipped ``simple_ins`` scenario (six waypoints over the Jacksboro
terrain: the F-16 under waypoint guidance and the autopilots, with the true
INS, the quaternion supervisor and the external INS on erroneous IMU outputs;
major step 0.01 s) is flown for 600 s of simulated time by
``jaxnav.sim.run`` with the aerodynamic and navigational data logged every
0.1 s, once per solver: RK4 (the default), RK45, ABM4 and ABMVar.

Every solver runs in a **fresh Python process**, so that nothing is cached
from an earlier run (JAX's persistent compilation cache is off unless the
environment turns it on — this script reports whether it was). Reported
per solver, in seconds:

* ``import_s``: ``import jaxnav`` and the scenario loading;
* ``setup_s``: ``jaxnav.studies.setup.closed_loop_setup`` (the initial trim; the lineariser
  tables of the shipped c.g. come from package data);
* ``compile_s``: ``jax.jit(simulate).lower(...).compile()``;
* ``run_s``: the compiled call, ``block_until_ready`` (first call);
* ``rerun_s``: median of two more calls (what a notebook re-run costs);
* ``total_s``: from process start to the first result (import + setup +
  compile + run) — the number the ≤ 30 s target is about.

A sanity block per solver (waypoints reached, crash/non-finite/supervisor
flags, the largest true-INS/supervisor differences) makes sure a broken run
is not timed silently. The last line is a summary with the target check.

Run:  python benchmarks/closed_loop.py [--solvers rk4,rk45,abm4,abmvar] [--time 600]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import time

TARGET_TOTAL_S = 30.0


def _child(solver: str, t_sim: float) -> dict:
    t_start = time.perf_counter()
    import jax

    import jaxnav  # noqa: F401  (float64 on import)
    from jaxnav import scenario, sim
    from jaxnav.studies.setup import closed_loop_setup

    sc = scenario.load_example("simple_ins")
    t_import = time.perf_counter() - t_start

    t = time.perf_counter()
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, solver=solver))
    setup = closed_loop_setup(sc)  # the scenario's tolerances for the adaptive solvers
    t_setup = time.perf_counter() - t

    decimate = 10
    n_log = int(round(t_sim / (decimate * setup.config.dt_s)))
    key = jax.random.key(0)
    index = jax.numpy.asarray(0, jax.numpy.int32)
    t = time.perf_counter()
    compiled = sim.simulate_jit.lower(
        setup.config, setup.params, setup.init, key, index, n_log=n_log, decimate=decimate
    ).compile()
    t_compile = time.perf_counter() - t

    t = time.perf_counter()
    res = jax.block_until_ready(compiled(setup.params, setup.init, key, index))
    t_run = time.perf_counter() - t
    t_total = time.perf_counter() - t_start
    reruns = []
    for _ in range(2):
        t = time.perf_counter()
        jax.block_until_ready(compiled(setup.params, setup.init, key, index))
        reruns.append(time.perf_counter() - t)

    h = res.health
    log = res.log
    return dict(
        kind="closed_loop",
        solver=solver,
        solver_object=repr(setup.config.solver),
        sim_time_s=t_sim,
        major_step_s=setup.config.dt_s,
        major_steps=n_log * decimate,
        import_s=t_import,
        setup_s=t_setup,
        compile_s=t_compile,
        run_s=t_run,
        rerun_s=statistics.median(reruns),
        total_s=t_total,
        us_per_major_step=1e6 * statistics.median(reruns) / (n_log * decimate),
        sanity=dict(
            waypoints_reached=int(log.wp_index[-1]) + (1 if bool(h.finished) else 0),
            waypoints=int(setup.params.route.lat_rad.shape[0]),
            finished=bool(h.finished),
            crashed=bool(h.crashed),
            nonfinite=bool(h.nonfinite),
            envelope_exit=bool(h.envelope_exit),
            supervisor_warning=bool(h.supervisor.warning),
            sup_horizontal_max_m=float(log.sup_horizontal_m.max()),
            sup_alt_max_m=float(log.sup_alt_m.max()),
        ),
        jax=jax.__version__,
        device=str(jax.devices()[0].platform),
        n_devices=jax.device_count(),
        persistent_cache=str(jax.config.jax_compilation_cache_dir),
        python=platform.python_version(),
        loadavg=list(os.getloadavg()),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", default="rk4,rk45,abm4,abmvar")
    ap.add_argument("--time", type=float, default=600.0, help="simulated time [s]")
    ap.add_argument("--child", default="", help="internal: run one solver in this process")
    opts = ap.parse_args(argv)
    if opts.child:
        print(json.dumps(_child(opts.child, opts.time)), flush=True)
        return 0
    print(json.dumps(dict(kind="machine", cpu=platform.processor() or platform.machine(), nproc=os.cpu_count(),
                          loadavg=list(os.getloadavg()), python=platform.python_version())), flush=True)  # fmt: skip
    rows = []
    for solver in opts.solvers.split(","):
        out = subprocess.run(
            [sys.executable, __file__, "--child", solver, "--time", str(opts.time)],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if out.returncode != 0:
            print(json.dumps(dict(kind="error", solver=solver, stderr=out.stderr[-2000:])), flush=True)
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(json.dumps(row), flush=True)
    ok = {r["solver"]: r["total_s"] <= TARGET_TOTAL_S for r in rows}
    print(json.dumps(dict(kind="summary", target_total_s=TARGET_TOTAL_S,
                          total_s={r["solver"]: round(r["total_s"], 2) for r in rows},
                          target_met=ok, all_sane=all(not r["sanity"]["crashed"] and not r["sanity"]["nonfinite"]
                                                      for r in rows))), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
