"""Benchmark: a sensor-error Monte Carlo study end to end from the command line, against JSBSim's F-16.

What is timed is what a user runs:

    python -m jaxnav montecarlo STUDY.toml -n N --max-time T --out DIR --quiet [--truth MODE] [--no-cache]

with every other option at its default, compile included (``--no-cache``:
an empty compilation cache, i.e. a cold start), wall time from the
process' start to its exit. STUDY.toml is the shipped ``simple_ins``
scenario with the tactical-grade IMU preset and random initial INS errors
(the sensor-error study of the README). Rates:

* truth shared (the default for this scenario, ``--truth auto``):
  draw-steps/s = N · T / 0.01 s / wall;
* every draw flying the whole loop (``--truth per_draw``): the same,
  trajectory-steps/s.

JSBSim's own ``f16`` (the ``jsbsim`` package, one process, 120 Hz, trimmed
level flight) is timed before and after, in the same run, and each rate is
also given as a multiple of it. Peak resident memory (``ru_maxrss``) of each
study process is reported.

Run:  python benchmarks/study.py [--draws 4096] [--time 300] [--per-draw-draws 256] [--per-draw-time 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def _jsbsim_rate(steps: int = 20000, repeats: int = 3) -> dict:
    """JSBSim f16 steps per second in this process (trimmed once, then ``steps`` steps per repeat; median)."""
    sys.path.insert(0, HERE)
    import aircraft  # benchmarks/aircraft.py: the JSBSim set-up of the aircraft benchmark

    devnull, saved = os.open(os.devnull, os.O_WRONLY), os.dup(1)
    os.dup2(devnull, 1)  # JSBSim prints a banner on stdout
    try:
        fdm = aircraft._jsbsim_make(10000.0, 500.0)
        aircraft._jsbsim_trim(fdm)
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps):
                fdm.run()
            rates.append(steps / (time.perf_counter() - t0))
            aircraft._jsbsim_trim(fdm)
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
    dt = float(fdm.get_delta_t())
    return dict(kind="jsbsim", steps_per_s=statistics.median(rates), rates=rates, dt_s=dt)


def _scenario_file(folder: str) -> str:
    from jaxnav import scenario as S

    d = S.scenario_to_dict(S.load_example("simple_ins"))
    d["name"] = "study_bench"
    d["sensors"]["imu"] = {"preset": "tactical"}
    d["initial_ins_errors"] = {
        "position_m": {"mean": [0.0, 0.0, 0.0], "std": [5.0, 5.0, 2.0]},
        "velocity_mps": {"mean": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.05]},
        "attitude_deg": {"mean": [0.0, 0.0, 0.0], "std": [0.01, 0.01, 0.05]},
    }
    path = os.path.join(folder, "study_bench.toml")
    with open(path, "w", encoding="utf-8") as f:
        f.write(S.dumps_toml(d))
    return path


def _measured(cmd: list[str]) -> dict:
    """Run ``cmd`` in a child that reports its wall time and the study process' peak RSS."""
    wrapper = ("import resource, subprocess, sys, time, json; t = time.perf_counter(); "
               "r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
               "print(json.dumps(dict(rc=r.returncode, wall_s=time.perf_counter() - t, "
               "maxrss_MiB=resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, "
               "stdout=r.stdout[-2000:], stderr=r.stderr[-2000:])))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", wrapper, *cmd], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=4096)
    ap.add_argument("--time", type=float, default=300.0, help="flight time of the shared-truth study [s]")
    ap.add_argument("--per-draw-draws", type=int, default=256)
    ap.add_argument("--per-draw-time", type=float, default=60.0)
    ap.add_argument("--cache", action="store_true", help="also run each study again from a warm compilation cache")
    opts = ap.parse_args(argv)
    import jax

    print(json.dumps(dict(kind="machine", nproc=os.cpu_count(), python=platform.python_version(), jax=jax.__version__,
                          loadavg=list(os.getloadavg()))), flush=True)  # fmt: skip
    before = _jsbsim_rate()
    print(json.dumps(dict(before, when="before")), flush=True)
    rows = []
    folder = tempfile.mkdtemp(prefix="jaxnav-study-bench-")
    try:
        path = _scenario_file(folder)
        cache = os.path.join(folder, "xla")
        runs = [("shared", "auto", opts.draws, opts.time), ("per_draw", "per_draw", opts.per_draw_draws,
                                                              opts.per_draw_time)]  # fmt: skip
        for label, mode, n, t_s in runs:
            for when in ("cold", "warm_cache") if opts.cache else ("cold",):
                out = os.path.join(folder, f"{label}_{when}")
                cmd = [sys.executable, "-m", "jaxnav", "montecarlo", path, "-n", str(n), "--max-time", f"{t_s:g}",
                       "--out", out, "--quiet", "--truth", mode]  # fmt: skip
                cmd += ["--cache-dir", cache] if opts.cache else ["--no-cache"]
                r = _measured(cmd)
                steps = n * round(t_s / 0.01)
                row = dict(kind="study", truth=label, when=when, draws=n, time_s=t_s, rc=r["rc"], wall_s=r["wall_s"],
                           maxrss_MiB=r["maxrss_MiB"], steps_per_s=steps / r["wall_s"],
                           summary=r["stdout"].strip().splitlines()[-1:] if r["rc"] == 0 else r["stderr"],
                           loadavg=list(os.getloadavg()))  # fmt: skip
                rows.append(row)
                print(json.dumps(row), flush=True)
                shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    after = _jsbsim_rate()
    print(json.dumps(dict(after, when="after")), flush=True)
    jsb = statistics.median([before["steps_per_s"], after["steps_per_s"]])
    for r in rows:
        print(json.dumps(dict(kind="ratio", truth=r["truth"], when=r["when"], steps_per_s=r["steps_per_s"],
                              jsbsim_steps_per_s=jsb, times_jsbsim=r["steps_per_s"] / jsb)), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
