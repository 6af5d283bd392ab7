"""Benchmark: closed-loop Monte Carlo throughput, trajectory-steps per second, vs batch size and device count.

What is timed is the kernel of ``jaxnav.studies.montecarlo.run_study``: one compiled
single-device program of ``lanes`` draws of the shipped ``simple_ins``
closed loop (F-16 + guidance + autopilots + true INS + supervisor + IMU
errors + external INS, RK4 at 100 Hz, float64), dispatched to every device
at once (batch b to device b mod D), ``steps`` major steps per call.
trajectory-steps/s = lanes × D × steps / wall time of one round (median of
``--repeats`` rounds after a warm-up round).

Each device count runs in its own subprocess (``jax_num_cpu_devices`` must
be set before JAX starts). Also reported, per process:

* ``compile_s`` cold (no persistent cache) and, in a second subprocess on
  the same cache folder, from JAX's persistent compilation cache;
* FLOPs per trajectory-step from XLA's cost analysis of the compiled
  program (which counts a loop body once: the scan body is one major step
  of the batch, so FLOPs per step = reported FLOPs / lanes), times the
  trajectory-step rate, divided by a float64 matrix-multiply rate (1024 × 1024, measured
  in the same process on all its devices at once) — the fraction of the
  machine's float64 peak that the closed loop reaches;
* peak resident memory (``ru_maxrss``) of the process.

With ``--truth shared`` the truth is flown once when the runner is built
(:func:`jaxnav.sim.fly_truth`, counted in ``compile_s``) and the timed call
runs only the draws' sensor chains along it (IMU and barometer errors,
external INS): the rate is then draw-steps/s.

Run:  python benchmarks/montecarlo.py [--lanes 1,4,16,64,256,1024] [--steps 200] [--truth per_draw|shared]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def _child(opts) -> None:
    import faulthandler

    # a child that stops making progress leaves its Python stacks on stderr (relayed by the parent on a timeout)
    faulthandler.dump_traceback_later(opts.stack_dump_s, repeat=True)
    import jax

    jax.config.update("jax_num_cpu_devices", opts.devices)
    import jax.numpy as jnp
    import numpy as np

    import jaxnav  # noqa: F401
    from jaxnav.studies import montecarlo
    from jaxnav import scenario
    from jaxnav.studies.setup import closed_loop_setup

    if opts.cache:
        montecarlo.enable_compilation_cache(opts.cache)
    devices = jax.local_devices()[: opts.devices]
    sc = scenario.load_example("simple_ins")
    setup = closed_loop_setup(sc)  # the IMU's error values do not change the cost of a step
    # float64 matmul rate on all devices at once
    n = 1024
    mats = [jax.device_put(jnp.ones((n, n), jnp.float64) * (1.0 + 1e-3 * i), d) for i, d in enumerate(devices)]
    mm = jax.jit(lambda a: a @ a)
    jax.block_until_ready([mm(a) for a in mats])
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        jax.block_until_ready([mm(a) for a in mats])
        ts.append(time.perf_counter() - t)
    matmul_flops = len(devices) * 2.0 * n**3 / statistics.median(ts)
    print(json.dumps(dict(kind="matmul_f64", devices=len(devices), n=n, flops_per_s=matmul_flops)), flush=True)

    for lanes in [int(x) for x in opts.lanes.split(",")]:
        t = time.perf_counter()
        runner = montecarlo._ChunkRunner(setup, opts.steps, 1, montecarlo.DEFAULT_VARIABLES, devices, lanes, 0,
                                         opts.truth)  # fmt: skip
        compile_s = time.perf_counter() - t
        print(json.dumps(dict(kind="stage", devices=len(devices), lanes=lanes, compiled_s=compile_s)), flush=True)
        cost = runner.compiled[0].cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        flops = float(cost.get("flops", float("nan"))) if cost else float("nan")
        idx = np.arange(lanes * len(devices), dtype=np.int32)
        t = time.perf_counter()
        runner(idx)  # warm-up
        print(json.dumps(dict(kind="stage", devices=len(devices), lanes=lanes, warmup_s=time.perf_counter() - t)),
              flush=True)  # fmt: skip
        ts = []
        for _ in range(opts.repeats):
            t = time.perf_counter()
            out, flags, _ = runner(idx)
            ts.append(time.perf_counter() - t)
        run_s = statistics.median(ts)
        steps = lanes * len(devices) * opts.steps
        # XLA's cost analysis counts a while-loop body once: the scan body is one major step of the batch
        fps = flops / lanes
        print(json.dumps(dict(
            kind="closed_loop_mc", truth=opts.truth, devices=len(devices), lanes=lanes, batch=lanes * len(devices), steps=opts.steps,
            compile_s=compile_s, cache=bool(opts.cache), run_s=run_s, run_s_all=ts,
            trajectory_steps_per_s=steps / run_s, flops_per_traj_step=fps,
            fraction_of_f64_matmul_peak=(fps * steps / run_s) / matmul_flops,
            finite=bool(np.all(np.isfinite(out["ins_pos_err_ned_m"]))), crashed=int(flags["crashed"].sum()),
            maxrss_MiB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            loadavg=list(os.getloadavg()), jax=jax.__version__,
        )), flush=True)  # fmt: skip


def _stream_child(cmd, devices, timeout_s):
    """Run one child, relaying each JSON line as it is printed; a child past ``timeout_s`` is killed and reported."""
    import threading

    rows = []
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        timer = threading.Timer(timeout_s, proc.kill)
        timer.start()
        try:
            for line in proc.stdout:
                print(line, end="", flush=True)
                rows.append(json.loads(line))
            proc.wait()
        finally:
            timer.cancel()
        if proc.returncode:
            err.seek(0)
            last = rows[-1] if rows else None
            print(json.dumps(dict(kind="error", devices=devices, returncode=proc.returncode,
                                  killed_after_timeout_s=timeout_s if proc.returncode == -9 else None,
                                  last_row=last, stderr=err.read()[-8000:])), flush=True)  # fmt: skip
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", default="1,4,16,64,256,1024")
    ap.add_argument("--steps", type=int, default=200, help="major steps (0.01 s) per call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device-counts", default="1,2")
    ap.add_argument("--truth", choices=("per_draw", "shared"), default="per_draw",
                    help="per_draw: every draw flies the whole loop; shared: the truth is flown once (outside the "
                         "timed call) and the draws run their sensor chains along it")  # fmt: skip
    ap.add_argument("--child-timeout", type=float, default=3600.0, help="seconds before a child process is killed")
    ap.add_argument("--stack-dump-s", type=float, default=900.0, help="child: dump Python stacks every this many s")
    ap.add_argument("--devices", type=int, default=0, help="internal: child process with this many devices")
    ap.add_argument("--cache", default="", help="internal: persistent compilation cache folder")
    opts = ap.parse_args(argv)
    if opts.devices:
        _child(opts)
        return 0
    print(json.dumps(dict(kind="machine", nproc=os.cpu_count(), python=platform.python_version(),
                          loadavg=list(os.getloadavg()))), flush=True)  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for d in [int(x) for x in opts.device_counts.split(",")]:
            cmd = [sys.executable, __file__, "--devices", str(d), "--lanes", opts.lanes, "--steps", str(opts.steps),
                   "--repeats", str(opts.repeats), "--stack-dump-s", str(opts.stack_dump_s), "--truth", opts.truth]  # fmt: skip
            rows += _stream_child(cmd, d, opts.child_timeout)
        # compile time: cold into an empty persistent cache, then from it (1 device, 64 lanes)
        for when in ("cold_into_cache", "from_cache"):
            cmd = [sys.executable, __file__, "--devices", "1", "--lanes", "64", "--steps", str(opts.steps),
                   "--repeats", "1", "--cache", cache, "--truth", opts.truth]  # fmt: skip
            out = subprocess.run(cmd, capture_output=True, text=True, check=False)
            for line in out.stdout.splitlines():
                r = json.loads(line)
                if r["kind"] == "closed_loop_mc":
                    print(json.dumps(dict(kind="compile_cache", when=when, compile_s=r["compile_s"])), flush=True)
    mc_rows = [r for r in rows if r["kind"] == "closed_loop_mc"]
    if mc_rows:
        best = max(mc_rows, key=lambda r: r["trajectory_steps_per_s"])
        print(json.dumps(dict(kind="summary", best_trajectory_steps_per_s=best["trajectory_steps_per_s"],
                              best_devices=best["devices"], best_lanes=best["lanes"], truth=opts.truth,
                              target=3.0e6 if opts.truth == "shared" else 0.6e6,
                              target_met=best["trajectory_steps_per_s"] >= (3.0e6 if opts.truth == "shared" else 0.6e6),
                              study_10000x600s_minutes=10000 * 60000 / best["trajectory_steps_per_s"] / 60.0)),
              flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
