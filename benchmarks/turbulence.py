"""Benchmark: the full per-draw closed loop with wind and turbulence on, beside the same loop in still air.

What is timed is the kernel of ``jaxnav.studies.montecarlo.run_study`` with every draw flying the whole
loop (``truth="per_draw"``): one compiled single-device program of ``lanes`` draws of the shipped
``simple_ins`` closed loop (F-16 + guidance + autopilots + true INS + supervisor + IMU errors + external
INS, RK4 at 100 Hz, float64), ``steps`` major steps per call, median of ``--repeats`` rounds after a
warm-up, trajectory-steps/s = lanes × steps / round time. Two configurations in the same process:

* ``still``: the scenario as shipped (no ``[wind]``, no ``[turbulence]``);
* ``turbulence``: a 10 m/s wind from 270° (log law near the ground) and moderate Dryden turbulence drawn
  per draw (``[turbulence]`` without a seed: each draw advances its own six shaping filters every step).

JSBSim's own ``f16`` (one process, 120 Hz, trimmed level flight; ``benchmarks/study.py``'s set-up) is timed
before and after, and each rate is also given as a multiple of it. One device (one core): the ratio of
the two configurations is what this measures.

Run:  python benchmarks/turbulence.py [--lanes 256] [--steps 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200, help="major steps (0.01 s) per call")
    ap.add_argument("--repeats", type=int, default=3)
    opts = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    import study  # benchmarks/study.py: the JSBSim timing

    import jax
    import numpy as np

    import jaxnav  # noqa: F401
    from jaxnav import scenario as S
    from jaxnav.studies import montecarlo
    from jaxnav.studies.setup import closed_loop_setup

    print(json.dumps(dict(kind="machine", nproc=os.cpu_count(), python=platform.python_version(),
                          loadavg=list(os.getloadavg()), jax=jax.__version__)), flush=True)  # fmt: skip
    before = study._jsbsim_rate()
    print(json.dumps(dict(before, when="before")), flush=True)
    still = S.load_example("simple_ins")
    windy = dataclasses.replace(still, wind=S.WindConfig(speed_mps=10.0, from_deg=270.0, law="log"),
                                turbulence=S.TurbulenceConfig(model="dryden", severity="moderate"))  # fmt: skip
    windy = S.validate_scenario(windy)
    assert montecarlo.per_draw_truth_reason(windy) and "turbulence" in montecarlo.per_draw_truth_reason(windy)
    rows = []
    device = jax.local_devices()[:1]
    for name, sc in (("still", still), ("turbulence", windy)):
        setup = closed_loop_setup(sc)
        t = time.perf_counter()
        runner = montecarlo._ChunkRunner(setup, opts.steps, 1, montecarlo.DEFAULT_VARIABLES, device, opts.lanes, 0,
                                         "per_draw")  # fmt: skip
        compile_s = time.perf_counter() - t
        idx = np.arange(opts.lanes, dtype=np.int32)
        runner(idx)  # warm-up
        ts = []
        for _ in range(opts.repeats):
            t = time.perf_counter()
            out, flags, _ = runner(idx)
            ts.append(time.perf_counter() - t)
        run_s = statistics.median(ts)
        row = dict(kind="per_draw_loop", air=name, lanes=opts.lanes, steps=opts.steps, compile_s=compile_s,
                   run_s=run_s, run_s_all=ts, trajectory_steps_per_s=opts.lanes * opts.steps / run_s,
                   finite=bool(np.all(np.isfinite(out["ins_pos_err_ned_m"]))), crashed=int(flags["crashed"].sum()),
                   loadavg=list(os.getloadavg()))  # fmt: skip
        rows.append(row)
        print(json.dumps(row), flush=True)
    after = study._jsbsim_rate()
    print(json.dumps(dict(after, when="after")), flush=True)
    jsb = statistics.median([before["steps_per_s"], after["steps_per_s"]])
    rate = {r["air"]: r["trajectory_steps_per_s"] for r in rows}
    print(json.dumps(dict(kind="summary", jsbsim_steps_per_s=jsb,
                          still_trajectory_steps_per_s=rate["still"], still_times_jsbsim=rate["still"] / jsb,
                          turbulence_trajectory_steps_per_s=rate["turbulence"],
                          turbulence_times_jsbsim=rate["turbulence"] / jsb,
                          turbulence_over_still=rate["turbulence"] / rate["still"])), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
