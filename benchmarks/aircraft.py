"""Aircraft benchmark: jaxnav's F-16 against JSBSim's F-16, aircraft-steps per second.

jaxnav side: open-loop F-16 trajectories on a flat earth (the Stevens & Lewis
model of :mod:`jaxnav.aircraft` with actuator and engine states, plus Euler
angles and NED position), classic RK4 at 120 Hz, float64, from a trimmed
level-flight state with slightly perturbed initial conditions per batch lane,
``jax.jit(jax.vmap(simulate))`` with ``simulate`` a ``lax.scan`` of RK4 steps.
Batches 1 … 16384, on 1 XLA CPU device and on 2 virtual CPU devices (the batch
axis sharded over a ``('batch',)`` mesh). Each device count runs in its own
subprocess (``jax_num_cpu_devices`` must be set before JAX starts). Compile
time (``lower().compile()``) is reported apart from run time (median of
repeated calls after a warm-up call, ``block_until_ready``);
aircraft-steps/s = batch × steps / run time.

JSBSim side, in the same run: the ``jsbsim`` package's own ``f16`` model,
trimmed in level flight at the same condition, ``dt = 1/120 s``, stepped by
``FGFDMExec.run()``; one process per core (each pinned to its own core, each
with its own ``FGFDMExec``), all starting each timing interval together at a
barrier. Each process flies trajectories of ``jsb_steps`` steps, each from a
fresh trim (the trim is not timed; open-loop flight of hours would end on
the ground), until its stepping time reaches the interval; its rate is steps
over stepping time, and the aggregate is the sum of the per-process rates of
the same interval (median over intervals). The single-process rate is
measured too. JSBSim is measured before and after the jaxnav runs (on a
shared machine the load can change); the summary uses the faster of the two.

Each configuration prints one JSON line; a ``sanity`` line reports the
airspeed and altitude drift of the unperturbed lane (and of JSBSim's
aircraft) so a broken model cannot be timed silently; an ``agreement`` line
gives the largest difference between the 1- and 2-device results for the
same inputs; the last ``summary`` line gives the best jaxnav rate, the JSBSim
2-process aggregate, their ratio and whether the 10× target holds.

Run:  python benchmarks/aircraft.py [--quick]
(``--quick``: small batches and short runs, a smoke test of under a minute.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

FT_TO_M = 0.3048  # exact (international foot)
DT_S = 1.0 / 120.0  # integration step of both simulators [s]
TARGET_RATIO = 10.0

# Flight condition of both simulators: level flight, 500 ft/s at 10 000 ft.
AIRSPEED_FPS = 500.0
ALT_FT = 10000.0
XCG = 0.35  # c.g. position, fraction of c̄ (Stevens & Lewis reference)

# steps: RK4 steps per jaxnav trajectory; jsb_steps: steps per JSBSim trajectory
FULL = dict(batches=[1, 4, 16, 64, 256, 1024, 4096, 16384], steps=600, repeats=3,
            jsb_steps=12000, jsb_interval_s=3.0, jsb_repeats=3)
QUICK = dict(batches=[1, 256], steps=120, repeats=3,
             jsb_steps=1200, jsb_interval_s=0.5, jsb_repeats=2)


def _emit(row):
    print(json.dumps(row), flush=True)


# ---------------------------------------------------------------------------
# JSBSim
# ---------------------------------------------------------------------------

def _jsbsim_props(fdm, names):
    return {n: float(fdm[n]) for n in names}


def _jsbsim_make(alt_ft, vt_fps):
    """A JSBSim FGFDMExec with the f16 at a level-flight initial condition (not yet trimmed)."""
    import jsbsim

    fdm = jsbsim.FGFDMExec(root_dir=jsbsim.get_default_root_dir())
    fdm.set_debug_level(0)
    fdm.load_model("f16")
    fdm.set_dt(DT_S)
    fdm["ic/h-sl-ft"] = alt_ft
    fdm["ic/vt-fps"] = vt_fps
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/psi-true-deg"] = 0.0
    fdm["ic/phi-deg"] = 0.0
    fdm["ic/lat-geod-deg"] = 47.0
    fdm["ic/long-gc-deg"] = 122.0
    fdm.run_ic()
    fdm["gear/gear-cmd-norm"] = 0.0
    return fdm


def _jsbsim_trim(fdm):
    """Reset to the initial condition and trim; return None or the trim failure text."""
    fdm.reset_to_initial_conditions(0)
    fdm["propulsion/set-running"] = -1
    try:
        fdm.do_trim(1)  # 1 = full longitudinal trim
    except Exception as exc:  # JSBSim raises TrimFailureError on failure
        return f"{type(exc).__name__}: {exc}"
    return None


_JSB_KEYS = ["velocities/vt-fps", "position/h-sl-ft", "aero/alpha-deg", "fcs/throttle-cmd-norm",
             "fcs/pitch-trim-cmd-norm", "fcs/elevator-pos-deg"]


def _jsbsim_worker(index, n_procs, cfg, barrier, queue):
    """One process: its own FGFDMExec; trajectories of cfg["steps"] steps, each from a fresh trim.

    Only the stepping is timed (each trim is outside the clock): a timing
    interval ends when the stepping time reaches cfg["interval_s"]. Without
    the re-trim, hours of open-loop flight end on the ground.
    """
    # JSBSim writes its banner to stdout; keep this script's stdout JSON only.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    cpus = sorted(os.sched_getaffinity(0))
    if n_procs > 1 and len(cpus) >= n_procs:
        os.sched_setaffinity(0, {cpus[index]})
    fdm = _jsbsim_make(cfg["alt_ft"], cfg["vt_fps"])
    trim_error = _jsbsim_trim(fdm)
    start = _jsbsim_props(fdm, _JSB_KEYS)
    vt0, h0 = start["velocities/vt-fps"], start["position/h-sl-ft"]
    # first trajectory (also a warm-up), drift tracked at every step
    vt_dev, h_dev = 0.0, 0.0
    for _ in range(cfg["steps"]):
        fdm.run()
        vt_dev = max(vt_dev, abs(float(fdm["velocities/vt-fps"]) - vt0))
        h_dev = max(h_dev, abs(float(fdm["position/h-sl-ft"]) - h0))
    first = dict(steps=cfg["steps"], sim_time_s=float(fdm["simulation/sim-time-sec"]),
                 vt_dev_fps=vt_dev, h_dev_ft=h_dev, end=_jsbsim_props(fdm, _JSB_KEYS))
    end_vt_dev, end_h_dev, trajectories = 0.0, 0.0, 0
    rates = []
    for _ in range(cfg["repeats"]):
        barrier.wait()
        n, busy = 0, 0.0
        while busy < cfg["interval_s"]:
            err = _jsbsim_trim(fdm)
            trim_error = trim_error or err
            t0 = time.perf_counter()
            for _ in range(cfg["steps"]):
                fdm.run()
            busy += time.perf_counter() - t0
            n += cfg["steps"]
            trajectories += 1
            end_vt_dev = max(end_vt_dev, abs(float(fdm["velocities/vt-fps"]) - vt0))
            end_h_dev = max(end_h_dev, abs(float(fdm["position/h-sl-ft"]) - h0))
        rates.append(n / busy)
    queue.put(dict(index=index, rates=rates, trim_error=trim_error, start=start, first=first,
                   trajectories=trajectories, end_vt_dev_fps=end_vt_dev, end_h_dev_ft=end_h_dev,
                   cpu=sorted(os.sched_getaffinity(0)),
                   integrators=_jsbsim_props(fdm, [
                       "simulation/integrator/rate/rotational",
                       "simulation/integrator/rate/translational",
                       "simulation/integrator/position/rotational",
                       "simulation/integrator/position/translational"])))


def run_jsbsim(n_procs, cfg):
    """Run ``n_procs`` concurrent JSBSim processes; return their reports."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(n_procs)
    queue = ctx.Queue()
    procs = [ctx.Process(target=_jsbsim_worker, args=(i, n_procs, cfg, barrier, queue))
             for i in range(n_procs)]
    for p in procs:
        p.start()
    reports = [queue.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
        if p.exitcode != 0:
            raise RuntimeError(f"JSBSim worker exited with code {p.exitcode}")
    return sorted(reports, key=lambda r: r["index"])


def jsbsim_rows(cfg, when):
    """JSON rows for 1 and 2 JSBSim processes, and the JSBSim sanity row."""
    import jsbsim

    rows = []
    for n_procs in (1, 2):
        reps = run_jsbsim(n_procs, cfg)
        per_proc = [statistics.median(r["rates"]) for r in reps]
        # aggregate per common interval, then the median over intervals
        agg = statistics.median(sum(r["rates"][k] for r in reps) for k in range(cfg["repeats"]))
        row = dict(kind="jsbsim", when=when, jsbsim=jsbsim.__version__, model="f16", processes=n_procs,
                   dt_s=DT_S, interval_s=cfg["interval_s"], repeats=cfg["repeats"],
                   steps_per_s_per_process=per_proc, steps_per_s=agg,
                   cpus=[r["cpu"] for r in reps],
                   trimmed=all(r["trim_error"] is None for r in reps),
                   trim_error=reps[0]["trim_error"],
                   integrators=reps[0]["integrators"], python=platform.python_version(),
                   loadavg=list(os.getloadavg()))
        _emit(row)
        rows.append((row, reps))
    row1, reps1 = rows[0]
    r = reps1[0]
    _emit(dict(kind="sanity", simulator="jsbsim", when=when, trimmed=row1["trimmed"],
               trim=dict(alpha_deg=r["start"]["aero/alpha-deg"],
                         throttle=r["start"]["fcs/throttle-cmd-norm"],
                         pitch_trim_cmd_norm=r["start"]["fcs/pitch-trim-cmd-norm"],
                         elevator_deg=r["start"]["fcs/elevator-pos-deg"]),
               steps=r["first"]["steps"], sim_time_s=r["first"]["sim_time_s"],
               airspeed_start_mps=r["start"]["velocities/vt-fps"] * FT_TO_M,
               airspeed_end_mps=r["first"]["end"]["velocities/vt-fps"] * FT_TO_M,
               alt_start_m=r["start"]["position/h-sl-ft"] * FT_TO_M,
               alt_end_m=r["first"]["end"]["position/h-sl-ft"] * FT_TO_M,
               max_abs_airspeed_drift_mps=r["first"]["vt_dev_fps"] * FT_TO_M,
               max_abs_alt_drift_m=r["first"]["h_dev_ft"] * FT_TO_M,
               timed_trajectories=r["trajectories"],
               timed_max_abs_end_airspeed_drift_mps=r["end_vt_dev_fps"] * FT_TO_M,
               timed_max_abs_end_alt_drift_m=r["end_h_dev_ft"] * FT_TO_M))
    return rows[0][0], rows[1][0]


# ---------------------------------------------------------------------------
# jaxnav (runs in a subprocess per device count)
# ---------------------------------------------------------------------------

def jax_main(opts, cfg):
    import jax

    jax.config.update("jax_num_cpu_devices", opts.devices)
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from jax.sharding import NamedSharding, PartitionSpec

    from jaxnav.aircraft import F16Config, default_params
    from jaxnav.aircraft.flat_earth import flat_earth_derivative
    from jaxnav.math.integrate import RK4

    if jax.device_count() != opts.devices:
        raise RuntimeError(f"asked for {opts.devices} CPU devices, JAX has {jax.device_count()}")

    params = default_params(XCG)
    config = F16Config()
    x_trim, u_trim, trim = _jaxnav_trim(params, config, AIRSPEED_FPS * FT_TO_M, ALT_FT * FT_TO_M)
    solver = RK4()

    def field(t, y, args):
        del t  # autonomous: constant controls
        controls, p = args
        return flat_earth_derivative(y, controls, p, config)

    def scan_rk4(y0, args, output):
        """``steps`` RK4 steps of DT_S from y0; per-step ``output(y)`` stacked."""
        s0 = solver.init(field, 0.0, y0, args)

        def body(carry, k):
            y, s = carry
            t0 = k.astype(jnp.float64) * DT_S
            y, s = solver.step(field, t0, t0 + DT_S, y, args, s)
            return (y, s), output(y)

        (y, _), out = jax.lax.scan(body, (y0, s0), jnp.arange(cfg["steps"]))
        return y, out

    def simulate(y0, controls, p):
        """One open-loop trajectory; returns its final state."""
        return scan_rk4(y0, (controls, p), lambda y: None)[0]

    batched = jax.jit(jax.vmap(simulate, in_axes=(0, None, None)))
    mesh = jax.make_mesh((opts.devices,), ("batch",), axis_types=(jax.sharding.AxisType.Auto,))
    lane_sharding = NamedSharding(mesh, PartitionSpec("batch"))
    replicated = NamedSharding(mesh, PartitionSpec())

    meta = dict(jax=jax.__version__, device=str(jax.devices()[0].device_kind),
                platform=jax.devices()[0].platform, n_devices=jax.device_count(),
                dtype=str(jnp.asarray(1.0).dtype), model="jaxnav.aircraft.flat_earth",
                solver="RK4", dt_s=DT_S, steps=cfg["steps"], trim=trim["source"],
                python=platform.python_version())

    results = {}
    for batch in cfg["batches"]:
        y0 = _perturbed_batch(x_trim, batch, jnp)
        # a batch that does not split evenly runs on one device
        sharded = opts.devices > 1 and batch % opts.devices == 0
        if sharded:
            y0 = jax.device_put(y0, lane_sharding)
            u, p = jax.device_put((u_trim, params), replicated)
        else:
            u, p = u_trim, params
        t0 = time.perf_counter()
        compiled = batched.lower(y0, u, p).compile()
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(y0, u, p))
        first_s = time.perf_counter() - t0
        times = []
        for _ in range(cfg["repeats"]):
            t0 = time.perf_counter()
            out = jax.block_until_ready(compiled(y0, u, p))
            times.append(time.perf_counter() - t0)
        run_s = statistics.median(times)
        flat = np.concatenate([np.asarray(leaf).reshape(batch, -1)
                               for leaf in jax.tree_util.tree_leaves(out)], axis=1)
        results[f"b{batch}"] = flat
        row = dict(kind="jaxnav", batch=batch, sharded=sharded, compile_s=compile_s,
                   first_call_s=first_s, run_s=run_s, run_s_all=times,
                   steps_per_s=batch * cfg["steps"] / run_s,
                   finite_lanes=int(np.all(np.isfinite(flat), axis=1).sum()),
                   loadavg=list(os.getloadavg()))
        row.update(meta)
        _emit(row)
    if opts.save:
        np.savez(opts.save, **results)

    if opts.devices == 1:
        # Airspeed and altitude along the unperturbed trajectory.
        def track(y0):
            def out(y):
                return _airspeed_mps(y), _alt_m(y), y.pos_ned_m[0]

            return scan_rk4(y0, (u_trim, params), out)[1]

        vt, h, north = (np.asarray(a) for a in jax.jit(track)(x_trim))
        vt0, h0 = float(_airspeed_mps(x_trim)), float(_alt_m(x_trim))
        vt_drift = float(np.max(np.abs(vt - vt0)))
        h_drift = float(np.max(np.abs(h - h0)))
        t_s = cfg["steps"] * DT_S
        # level flight heading north: the distance flown is V_T t
        north_err = float(north[-1] - float(x_trim.pos_ned_m[0]) - vt0 * t_s)
        # open-loop flight from a trim: metres, not hundreds of metres
        sane = bool(np.all(np.isfinite(vt)) and vt_drift < 5.0 and h_drift < 50.0
                    and abs(north_err) < 1e-3 * vt0 * t_s)
        # the perturbed lanes of the largest batch, for spread
        vt_lanes = np.linalg.norm(np.asarray(out.f16.vel_b_mps), axis=1)
        _emit(dict(kind="sanity", simulator="jaxnav", trim=trim, steps=cfg["steps"],
                   sim_time_s=t_s, airspeed_start_mps=vt0,
                   airspeed_end_mps=float(vt[-1]), alt_start_m=h0, alt_end_m=float(h[-1]),
                   max_abs_airspeed_drift_mps=vt_drift, max_abs_alt_drift_m=h_drift,
                   north_flown_m=float(north[-1] - float(x_trim.pos_ned_m[0])),
                   north_flown_minus_vt_t_m=north_err,
                   lanes_final_airspeed_mps=dict(min=float(vt_lanes.min()), max=float(vt_lanes.max()),
                                                 std=float(vt_lanes.std())),
                   sane=sane))


def _perturbed_batch(x_trim, batch, jnp):
    """Lane 0 is the trim state; lanes 1… get small seeded perturbations.

    Perturbations (1σ): body velocity (1, 0.2, 0.2) m/s, body rates 0.002 rad/s,
    Euler angles 0.002 rad, position (100, 100, 10) m (north, east, down).
    """
    rng = np.random.default_rng(20240101)
    scale = dict(vel=np.array([1.0, 0.2, 0.2]), omega=0.002, euler=0.002,
                 pos=np.array([100.0, 100.0, 10.0]))
    z = {k: rng.standard_normal((batch, 3)) * s for k, s in scale.items()}
    for k in z:
        z[k][0] = 0.0

    def tile(a):
        a = jnp.asarray(a, dtype=jnp.float64)
        return jnp.broadcast_to(a, (batch,) + a.shape)

    f16 = x_trim.f16
    f16 = f16._replace(vel_b_mps=tile(f16.vel_b_mps) + jnp.asarray(z["vel"]),
                       omega_b_radps=tile(f16.omega_b_radps) + jnp.asarray(z["omega"]),
                       **{k: tile(getattr(f16, k))
                          for k in ("elevator_rad", "aileron_rad", "rudder_rad", "power_pct")})
    return x_trim._replace(f16=f16, euler_rad=tile(x_trim.euler_rad) + jnp.asarray(z["euler"]),
                           pos_ned_m=tile(x_trim.pos_ned_m) + jnp.asarray(z["pos"]))


def _airspeed_mps(y):
    import jax.numpy as jnp
    return jnp.linalg.norm(y.f16.vel_b_mps, axis=-1)


def _alt_m(y):
    return -y.pos_ned_m[..., 2]


def _jaxnav_trim(params, config, vt_mps, alt_m):
    """Trimmed level-flight state, controls and a description (``jaxnav.aircraft.trim.trim_level``)."""
    from jaxnav.aircraft.trim import trim_level

    res = trim_level(vt_mps, alt_m, params, config=config)
    state, controls = res.state, res.controls
    v = np.asarray(state.f16.vel_b_mps)
    info = dict(source="jaxnav.aircraft.trim.trim_level", airspeed_mps=vt_mps, alt_m=alt_m,
                converged=bool(res.converged), residual_norm=float(res.residual_norm),
                alpha_deg=math.degrees(math.atan2(v[2], v[0])), throttle=float(controls.throttle),
                elevator_deg=math.degrees(float(controls.elevator_cmd_rad)))
    return state, controls, info


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------

def _machine():
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return dict(kind="machine", cpu=model, nproc=os.cpu_count(),
                affinity=len(os.sched_getaffinity(0)), loadavg=list(os.getloadavg()),
                python=platform.python_version())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small batches and short runs (smoke test)")
    ap.add_argument("--devices", type=int, default=0,
                    help="internal: run only the jaxnav part on this many CPU devices")
    ap.add_argument("--save", default="", help="internal: .npz file for the final states")
    ap.add_argument("--skip-jsbsim", action="store_true", help="time jaxnav only")
    opts = ap.parse_args()
    cfg = dict(QUICK if opts.quick else FULL)
    cfg.update(alt_ft=ALT_FT, vt_fps=AIRSPEED_FPS)

    if opts.devices:
        jax_main(opts, cfg)
        return

    _emit(_machine())
    jsb_cfg = dict(alt_ft=ALT_FT, vt_fps=AIRSPEED_FPS, steps=cfg["jsb_steps"],
                   interval_s=cfg["jsb_interval_s"], repeats=cfg["jsb_repeats"])
    jsb = []  # JSBSim is measured before and after jaxnav (the machine may be shared)
    if not opts.skip_jsbsim:
        jsb.append(jsbsim_rows(jsb_cfg, "before"))

    rows, saved = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for n_dev in (1, 2):
            path = os.path.join(tmp, f"dev{n_dev}.npz")
            cmd = [sys.executable, os.path.abspath(__file__), "--devices", str(n_dev), "--save", path]
            if opts.quick:
                cmd.append("--quick")
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
            for line in proc.stdout.splitlines():
                print(line, flush=True)
                if line.startswith("{"):
                    rows.append(json.loads(line))
            if proc.returncode != 0:
                raise SystemExit(f"jaxnav run on {n_dev} device(s) failed (exit {proc.returncode})")
            with np.load(path) as f:
                saved[n_dev] = {k: f[k] for k in f.files}
    if not opts.skip_jsbsim:
        jsb.append(jsbsim_rows(jsb_cfg, "after"))
    diffs = {k: float(np.max(np.abs(saved[1][k] - saved[2][k]))) for k in saved[1]}
    # relative to each state component's magnitude (floored at 1)
    rel = max(float(np.max(np.abs(saved[1][k] - saved[2][k]) / np.maximum(np.abs(saved[1][k]), 1.0)))
              for k in saved[1])
    _emit(dict(kind="agreement", what="final states, 2 devices vs 1 device, same inputs",
               max_abs_diff=max(diffs.values()), max_rel_diff=rel, max_abs_diff_by_batch=diffs,
               bit_identical=all(d == 0.0 for d in diffs.values())))

    jax_rows = [r for r in rows if r.get("kind") == "jaxnav"]
    best = max(jax_rows, key=lambda r: r["steps_per_s"])
    sanity = [r for r in rows if r.get("kind") == "sanity" and r.get("simulator") == "jaxnav"]
    summary = dict(kind="summary", best_jaxnav_steps_per_s=best["steps_per_s"],
                   best_jaxnav_batch=best["batch"], best_jaxnav_devices=best["n_devices"],
                   jaxnav_sane=bool(sanity and sanity[0]["sane"]),
                   loadavg_end=list(os.getloadavg()))
    if jsb:
        # the faster of the two JSBSim measurements: the ratio is not flattered by load
        jsb1 = max((j[0] for j in jsb), key=lambda r: r["steps_per_s"])
        jsb2 = max((j[1] for j in jsb), key=lambda r: r["steps_per_s"])
        ratio = best["steps_per_s"] / jsb2["steps_per_s"]
        summary.update(jsbsim_1proc_steps_per_s=jsb1["steps_per_s"],
                       jsbsim_2proc_aggregate_steps_per_s=jsb2["steps_per_s"],
                       jsbsim_2proc_aggregate_by_when={j[1]["when"]: j[1]["steps_per_s"] for j in jsb},
                       ratio=ratio, target_ratio=TARGET_RATIO, target_met=bool(ratio >= TARGET_RATIO))
    _emit(summary)


if __name__ == "__main__":
    main()
