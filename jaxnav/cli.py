"""Command-line interface: ``python -m jaxnav <command>``.

Commands:
    run     one closed-loop flight of a scenario (TOML file or shipped
            example): prints a summary, writes the logged variables with
            their units to an ``.npz``.
    demo    the end-to-end demonstration of what jaxnav does today: the
            integrators on a classic orbit, the WGS-84 earth and standard
            atmosphere, a vmapped batch of open-loop F-16 flights from a
            trimmed state, an INS Monte Carlo error study checked against
            the linear covariance, and a closed-loop Monte Carlo study of the
            shipped scenario ``simple_ins`` over the Jacksboro terrain with the
            map, error, RMS and altitude plots of its flights. Prints results
            and writes plots to ``--out``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

#: IMU error choices of the demo's closed-loop study: a preset of :data:`jaxnav.nav.imu.PRESETS`
#: drawn per draw, or "scenario" for the shipped scenario's own (deterministic) thesis errors.
DEMO_MC_IMU = ("tactical", "navigation", "consumer", "scenario")
_DEMO_FLIGHT_DECIMATE = 50  # major steps per logged row of the plotted flight (0.5 s at T = 0.01 s)


def _one_cpu_device_per_core() -> None:
    """Give JAX one virtual CPU device per core, so that Monte Carlo draws run on every core.

    Only possible before JAX starts its backends; a device count set
    already (``jax_num_cpu_devices``) is kept.
    """
    import jax

    try:
        from jax._src import xla_bridge  # no public query for "backends started" exists

        if not xla_bridge.backends_are_initialized() and int(jax.config.jax_num_cpu_devices) < 1:
            jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except Exception:  # noqa: BLE001 — an already started backend keeps its devices
        pass


def _demo(out_dir: str, batch: int, seconds: float, ins_draws: int, mc_draws: int = 64,
          mc_time_s: float = 300.0, mc_imu: str = "tactical") -> int:
    """``python -m jaxnav demo``: steps 1–5 of the demonstration (module docs); returns the exit status 0."""
    _one_cpu_device_per_core()
    import matplotlib

    matplotlib.use("Agg")  # the CLI writes files; it never opens windows
    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt
    import numpy as np

    import jaxnav
    from jaxnav import atmosphere, earth
    from jaxnav.aircraft import F16Controls, default_params
    from jaxnav.aircraft.flat_earth import FlatEarthState, flat_earth_derivative
    from jaxnav.integrate import RK4, RK45, ABMVar, solve
    from jaxnav.integrate.problems import arenstorf_orbit
    from jaxnav.trim import trim_level

    os.makedirs(out_dir, exist_ok=True)
    print(f"jaxnav {jaxnav.__version__} on JAX {jax.__version__}, "
          f"{jax.device_count()} {jax.devices()[0].platform} device(s), float64")

    # 1. The integrators on the Arenstorf orbit (one period, exact return).
    print("\n[1] Arenstorf orbit, one period (exact solution: returns to its start)")
    prob = arenstorf_orbit()
    ts = jnp.linspace(prob.t0, prob.t1, 400)
    orbits = {}
    for name, solver in (("RK45 rtol 1e-10", RK45(rtol=1e-10, atol=1e-13, max_steps=100000)),
                         ("ABMVar rtol 1e-10", ABMVar(rtol=1e-10, atol=1e-13, max_steps=100000))):
        sol = jax.jit(lambda y0, s=solver: solve(s, prob.fun, ts, y0, prob.args))(prob.y0)
        err = float(jnp.max(jnp.abs(sol.ys[-1] - prob.y0)))
        print(f"    {name:18s} accepted {int(sol.state.naccept):6d}  rejected {int(sol.state.nreject):4d}"
              f"  f-evals {int(sol.state.nfev):6d}  end-point error {err:.2e}")
        orbits[name] = np.asarray(sol.ys)

    # 2. Earth and atmosphere.
    print("\n[2] WGS-84 normal gravity and radii; 1976 standard atmosphere")
    for lat_deg in (0.0, 45.0, 90.0):
        lat = jnp.deg2rad(lat_deg)
        print(f"    lat {lat_deg:4.0f} deg: g = {float(earth.normal_gravity_mps2(lat, 0.0)):.7f} m/s^2,"
              f" R_N = {float(earth.meridian_radius_m(lat)):.3f} m, R_E = {float(earth.prime_vertical_radius_m(lat)):.3f} m")
    for alt in (0.0, 5000.0, 11000.0, 20000.0):
        a = atmosphere.standard_atmosphere(alt)
        print(f"    h {alt:7.0f} m: T = {float(a.temperature_K):7.3f} K, p = {float(a.pressure_Pa):9.2f} Pa,"
              f" rho = {float(a.density_kgpm3):.5f} kg/m^3, a = {float(a.speed_of_sound_mps):.3f} m/s")

    # 3. F-16: trim, then a vmapped batch of perturbed open-loop flights.
    # x_cg = 0.30 c: at the model's reference 0.35 the open-loop F-16 is
    # unstable in pitch (relaxed static stability), so open-loop flights from
    # trim diverge within seconds; 0.30 shows the stable short period/phugoid.
    print(f"\n[3] F-16 (Stevens & Lewis model, x_cg 0.30): trim at 150 m/s, 3000 m, then {batch} perturbed "
          f"open-loop flights of {seconds:g} s (RK4, 120 Hz)")
    params = default_params(xcg=0.30)
    tr = trim_level(150.0, 3000.0, params)
    alpha_trim = float(jnp.arctan2(tr.state.f16.vel_b_mps[2], tr.state.f16.vel_b_mps[0]))
    print(f"    trim: alpha {np.degrees(alpha_trim):.3f} deg, throttle {float(tr.controls.throttle):.4f},"
          f" elevator {np.degrees(float(tr.controls.elevator_cmd_rad)):.3f} deg, residual {float(tr.residual_norm):.1e}")
    dt = 1.0 / 120.0
    n_steps = int(round(seconds / dt))
    ts_f16 = jnp.arange(n_steps + 1, dtype=jnp.float64) * dt

    def fly(x0: FlatEarthState, controls: F16Controls):
        return solve(RK4(), lambda t, x, u: flat_earth_derivative(x, u, params), ts_f16, x0, controls).ys

    key = jax.random.PRNGKey(0)
    dq = 0.02 * jax.random.normal(key, (batch,))  # pitch-rate kick, rad/s
    x0 = tr.state
    x0s = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch,) + jnp.shape(a)), x0)
    omega = x0s.f16.omega_b_radps.at[:, 1].add(dq)
    x0s = x0s._replace(f16=x0s.f16._replace(omega_b_radps=omega))
    fly_batch = jax.jit(jax.vmap(fly, in_axes=(0, None)))
    t0 = time.perf_counter()
    ys = jax.block_until_ready(fly_batch(x0s, tr.controls))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ys = jax.block_until_ready(fly_batch(x0s, tr.controls))
    t_run = time.perf_counter() - t0
    print(f"    compile + run {t_first:.2f} s; run {t_run:.3f} s = {batch * n_steps / t_run:,.0f} aircraft-steps/s")
    vel = np.asarray(ys.f16.vel_b_mps)
    airspeed = np.linalg.norm(vel, axis=-1)
    alt = -np.asarray(ys.pos_ned_m)[..., 2]
    alpha = np.degrees(np.arctan2(vel[..., 2], vel[..., 0]))
    print(f"    after {seconds:g} s: airspeed {airspeed[:, -1].min():.2f} .. {airspeed[:, -1].max():.2f} m/s,"
          f" altitude {alt[:, -1].min():.1f} .. {alt[:, -1].max():.1f} m")

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    ax = axes[0, 0]
    for name, ys_orbit in orbits.items():
        ax.plot(ys_orbit[:, 0], ys_orbit[:, 1], label=name, lw=1)
    ax.plot([-prob.args], [0.0], "o", color="tab:blue", label="earth")
    ax.plot([1.0 - prob.args], [0.0], "o", color="gray", ms=4, label="moon")
    ax.set(title="Arenstorf orbit, one period", xlabel="x", ylabel="y", aspect="equal")
    ax.legend(fontsize=8)
    t_np = np.asarray(ts_f16)
    for ax, data, label in ((axes[0, 1], airspeed, "airspeed [m/s]"),
                            (axes[1, 0], alpha, "angle of attack [deg]"),
                            (axes[1, 1], alt, "altitude [m]")):
        ax.plot(t_np, data[: min(batch, 64)].T, lw=0.6, alpha=0.6)
        ax.set(xlabel="time [s]", ylabel=label, title=f"F-16 open loop from trim: {label.split(' [')[0]}")
        ax.grid(alpha=0.3)
    fig.suptitle(f"jaxnav demo: {batch} vmapped open-loop F-16 flights (x_cg 0.30) from trim, pitch-rate kicks σ 0.02 rad/s")
    fig.tight_layout()
    path = os.path.join(out_dir, "demo.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"\nwrote {path}")

    # 4. INS Monte Carlo against the linear covariance analysis.
    _demo_ins(out_dir, ins_draws)

    # 5. Closed-loop Monte Carlo study of a shipped scenario, and the plots of one of its flights.
    _demo_study(out_dir, mc_draws, mc_time_s, mc_imu)
    return 0


def _demo_ins(out_dir: str, n_draws: int) -> None:
    """Trajectory-driven INS error draws (tactical IMU) vs the linear covariance."""
    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt
    import numpy as np

    from jaxnav.nav import imu
    from jaxnav.nav import ins_montecarlo as mc
    from jaxnav.nav import trajectory as tr

    dt, log_every = 0.05, 1.0
    decimate = int(round(log_every / dt))
    print(f"\n[4] INS error study: {n_draws} draws of a tactical-grade IMU (misalignment, scale factor, bias,"
          f"\n    Gauss-Markov drift, noise) and initial errors, 300 s of turns and a climb at dt {dt:g} s,"
          f"\n    against the linear error model's covariance")
    start = tr.KinematicState(*(jnp.float64(v) for v in (np.deg2rad(36.3), np.deg2rad(-84.2), 3000.0, 200.0,
                                                          0.3, 0.0, 0.0)))
    segments = (tr.straight(40.0) + tr.level_turn(0.05, 200.0, 60.0) + tr.straight(40.0)
                + tr.climb(0.08, 40.0) + tr.level_turn(-0.04, 200.0, 60.0) + tr.straight(60.0))
    traj = jax.jit(lambda s0: tr.generate(s0, segments, dt))(start)
    spec = mc.InsDrawSpec(imu.PRESETS["tactical"], np.full(3, 3.0), np.full(3, 0.1), np.full(3, 1e-3))
    t0 = time.perf_counter()
    res = mc.run_ins_draws(traj, spec, jax.random.key(7), n_draws, decimate=decimate, keep_errors=True)
    jax.block_until_ready(res.rms)
    t_draws = time.perf_counter() - t0
    lin = jax.jit(mc.linear_error_statistics, static_argnames=("decimate", "stride"))(
        traj, spec, decimate=decimate, stride=decimate)
    t = np.asarray(res.t_s)
    rms = np.asarray(res.rms.pos_ned_m)
    sig = np.asarray(lin.rms.pos_ned_m)
    late = t > 10.0
    dev = np.max(np.abs(rms[late] / sig[late] - 1.0), axis=0)
    n_steps = int(traj.f_b_mps2.shape[0])
    print(f"    {n_draws} draws x {n_steps} INS steps in {t_draws:.2f} s (compile included)")
    print(f"    final RMS position error N/E/D: {rms[-1, 0]:.1f} / {rms[-1, 1]:.1f} / {rms[-1, 2]:.1f} m;"
          f" linear sigma {sig[-1, 0]:.1f} / {sig[-1, 1]:.1f} / {sig[-1, 2]:.1f} m")
    print(f"    max over t > 10 s of |RMS/sigma - 1|: N {dev[0]:.3f}, E {dev[1]:.3f}, D {dev[2]:.3f}"
          f" (sampling std of an RMS of {n_draws} draws: {1.0 / np.sqrt(2.0 * n_draws):.3f})")
    pos = np.asarray(res.errors.pos_ned_m)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, layout="constrained")
    for j, (ax, name) in enumerate(zip(axes, ("north", "east", "down"))):
        ax.plot(t, pos[: min(20, n_draws), :, j].T, color="0.8", lw=0.6)
        ax.plot(t, rms[:, j], color="C0", lw=1.8, label=f"RMS of {n_draws} draws")
        ax.plot(t, -rms[:, j], color="C0", lw=1.8)
        ax.plot(t, sig[:, j], "--", color="C3", lw=1.4, label="±σ, linear covariance")
        ax.plot(t, -sig[:, j], "--", color="C3", lw=1.4)
        ax.set_ylabel(f"{name} error [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"INS position error, tactical IMU: {n_draws} Monte Carlo draws vs linear covariance")
    path = os.path.join(out_dir, "demo_ins.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"\nwrote {path}")


def _demo_scenario(mc_imu: str = "tactical"):
    """The demo's closed-loop scenario: the shipped ``simple_ins`` with its IMU errors set by ``mc_imu``.

    The shipped scenario carries the thesis' validation errors (IMU preset
    "thesis": fixed biases and scale factor, no noise, zero initial INS
    errors), so every Monte Carlo draw of it flies with the same errors and
    the study's spread is zero. With ``mc_imu`` one of "tactical",
    "navigation", "consumer" the IMU errors become that preset of
    :data:`jaxnav.nav.imu.PRESETS` (turn-on biases, scale factors and
    misalignments drawn per draw, white noise and Gauss–Markov drift) and the
    scenario is renamed ``simple_ins_<preset>_imu``; route, terrain, aircraft,
    GCAS, solver, subsystems and seed stay those of ``simple_ins``.

    Args:
        mc_imu: one of :data:`DEMO_MC_IMU`; "scenario" returns ``simple_ins`` unchanged.

    Returns:
        the validated :class:`jaxnav.scenario.Scenario`.

    Raises:
        ValueError: for an ``mc_imu`` outside :data:`DEMO_MC_IMU`.
    """
    from jaxnav import scenario as scenario_mod

    if mc_imu not in DEMO_MC_IMU:
        raise ValueError(f"mc_imu must be one of {DEMO_MC_IMU}, got {mc_imu!r}")
    sc = scenario_mod.load_example("simple_ins")
    if mc_imu == "scenario":
        return sc
    d = scenario_mod.scenario_to_dict(sc)
    d["name"] = f"{sc.name}_{mc_imu}_imu"
    d["sensors"]["imu"] = {"preset": mc_imu}
    return scenario_mod.scenario_from_dict(d)


def _demo_study(out_dir: str, n_draws: int, max_time_s: float, mc_imu: str) -> None:
    """Step 5: a Monte Carlo study of ``simple_ins`` over the Jacksboro terrain, then the plots of draw 0.

    :func:`jaxnav.montecarlo.run_study` flies ``n_draws`` closed-loop draws
    (thesis App. B §4.2 batchsim) of :func:`_demo_scenario` for
    ``max_time_s`` into ``<out_dir>/simple_ins_mc/``, logged every second
    (100 major steps of T = 0.01 s), spread over D = min(local devices,
    max(1, ⌊n_draws / 8⌋)) devices (each compiles its own program, so a
    device is used from 8 draws on) with min(64, ⌈n_draws / D⌉) draws per
    compiled call. Draw 0 is flown
    again by :func:`jaxnav.sim.run` (same key ``key(seed)``, same draw index,
    hence the same errors) and logged every 0.5 s for the plots; the
    preliminary flight path (thesis §5.1) of the route comes from
    :func:`jaxnav.planning.plan_route`. Writes ``demo_map.png``,
    ``demo_errors.png``, ``demo_mc_rms.png`` and ``demo_altitude.png``.

    Args:
        out_dir: the demo's output folder (exists).
        n_draws: number of draws N ≥ 1.
        max_time_s: flight time per draw [s], ≥ 1 (the study logs once a second).
        mc_imu: IMU errors, one of :data:`DEMO_MC_IMU` (see :func:`_demo_scenario`).

    Raises:
        SystemExit: when the study folder holds a study made with other arguments.
    """
    import textwrap

    import jax
    import numpy as np
    from matplotlib.figure import Figure

    from jaxnav import montecarlo, planning, plots, sim

    sc = _demo_scenario(mc_imu)
    grid = sc.terrain_grid()
    imu_txt = ("the scenario's own IMU errors (thesis preset: deterministic, so every draw is the same)"
               if mc_imu == "scenario" else f"{mc_imu}-grade IMU errors drawn per draw (the shipped thesis preset "
               "is deterministic)")  # fmt: skip
    print(f"\n[5] Monte Carlo study of the shipped scenario simple_ins on the {grid.name.capitalize()} terrain:"
          f"\n    {n_draws} closed-loop draws of {max_time_s:g} s (F-16, autopilot, GCAS, true INS, supervisor,"
          f"\n    external INS at T = {sc.simulation.major_step_s:g} s), {imu_txt}")  # fmt: skip
    study_dir = os.path.join(out_dir, "simple_ins_mc")
    devices = jax.local_devices()
    n_dev = max(1, min(len(devices), n_draws // 8))  # a device compiles its own program: worth it from 8 draws
    lanes = min(montecarlo.DEFAULT_LANES, -(-n_draws // n_dev))
    t0 = time.perf_counter()
    try:
        res = montecarlo.run_study(sc, n_draws, study_dir, max_time_s=max_time_s, decimate=100, lanes=lanes,
                                   devices=devices[:n_dev])  # fmt: skip
    except ValueError as exc:
        raise SystemExit(f"demo: {exc}") from None
    t_study = time.perf_counter() - t0
    print(textwrap.indent(res.summary(), "    "))
    print(f"    {n_draws} draws in {t_study:.1f} s (compile included) on {n_dev} {devices[0].platform} device(s),"
          f" draws per compiled call {lanes}; wrote {os.path.join(study_dir, 'result.npz')}")  # fmt: skip

    # Draw 0 again, logged densely, for the flight plots.
    t_end = float(res.time_s[-1])
    t0 = time.perf_counter()
    flight = sim.run(sc, max_time_s=t_end, decimate=_DEMO_FLIGHT_DECIMATE, draw_index=0)
    log = jax.device_get(flight.log)
    h = flight.health
    t_flight = time.perf_counter() - t0
    horiz = np.hypot(log.ins_pos_err_ned_m[:, 0], log.ins_pos_err_ned_m[:, 1])
    print(f"    draw 0 flown again for the plots ({t_flight:.1f} s, compile included): crashed={bool(h.crashed)},"
          f" waypoint index {int(log.wp_index[-1])} of {len(sc.route)} at {t_end:g} s; horizontal INS error"
          f" {horiz[-1]:.2f} m (in the study: {float(res.final[montecarlo.HORIZONTAL][0]):.2f} m)")  # fmt: skip

    ini = sc.initial
    start = dict(lat_deg=ini.lat_deg, lon_deg=ini.lon_deg, alt_m=ini.alt_m, heading_deg=ini.yaw_deg,
                 airspeed_mps=float(np.linalg.norm(np.asarray(ini.vel_body_mps, dtype=np.float64))))  # fmt: skip
    path, report = planning.plan_route(sc.route_pytree(), start, grid, guidance_params=sc.guidance_params())
    print(textwrap.indent(str(report), "    "))
    crashes = [report.crash] if report.crash is not None and report.crash.time_s <= t_end else []
    stretches = [w for w in report.clearance_warnings if w.start_time_s <= t_end]

    def save(fig, name):
        p = os.path.join(out_dir, name)
        fig.savefig(p, dpi=110)
        print(f"wrote {p}")

    save(plots.plot_map(grid, log, planned=path, waypoints=sc.route_pytree(), estimated="ins",
                        title=f"{sc.name}: draw 0, first {t_end:g} s, over {grid.name}"), "demo_map.png")  # fmt: skip
    save(plots.plot_nav_errors(log, title=f"{sc.name}: external INS errors of draw 0"), "demo_errors.png")
    fig = Figure(figsize=(9.0, 11.0), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 2.6])
    plots.plot_mc_rms(res, montecarlo.HORIZONTAL, fig=top, title="horizontal position error √(δN² + δE²)")
    plots.plot_mc_rms(res, "ins_pos_err_ned_m", fig=bottom, title="position error north / east / down")
    fig.suptitle(f"{sc.name}: external INS error, {res.n_used} of {res.n_draws} Monte Carlo draws")
    save(fig, "demo_mc_rms.png")
    save(plots.plot_altitude(log, crashes + stretches, clearance_warning_m=report.clearance_warning_m,
                             title=f"{sc.name}: draw 0 altitude and ground, preliminary-path warnings "
                             f"up to {t_end:g} s: {len(crashes) + len(stretches)}"), "demo_altitude.png")  # fmt: skip


def _run_scenario(scenario_arg: str, max_time_s: float | None, decimate: int, out: str | None,
                  draw_index: int) -> int:
    """``python -m jaxnav run``: one closed-loop flight of a scenario file or shipped example."""
    import jax
    import numpy as np

    from jaxnav import scenario as scenario_mod
    from jaxnav import sim

    if os.path.exists(scenario_arg):
        sc = scenario_mod.load_scenario(scenario_arg)
    elif scenario_arg in scenario_mod.list_scenarios():
        sc = scenario_mod.load_example(scenario_arg)
    else:
        raise SystemExit(f"run: {scenario_arg!r} is neither a scenario file nor a shipped example "
                         f"(shipped: {', '.join(scenario_mod.list_scenarios())})")
    if max_time_s is None:
        max_time_s = float(sc.simulation.max_time_s) if sc.simulation.max_time_s > 0 else 600.0
    t0 = time.perf_counter()
    res = sim.run(sc, max_time_s=max_time_s, decimate=decimate, draw_index=draw_index)
    jax.block_until_ready(res.log.time_s)
    wall = time.perf_counter() - t0
    log = {k: np.asarray(v) for k, v in res.log._asdict().items()}
    h = res.health
    print(f"scenario {sc.name!r}: {max_time_s:g} s simulated in {wall:.1f} s (compile included), "
          f"{log['time_s'].shape[0]} logged rows every {decimate * sc.simulation.major_step_s:g} s")
    wp = int(log["wp_index"][-1]) if "wp_index" in log else -1
    print(f"    route: {'finished' if bool(h.finished) else 'not finished'}; active waypoint index at the end {wp}"
          f" of {len(sc.route)}")
    print(f"    health: crashed={bool(h.crashed)}"
          + (f" at t = {float(h.crash_time_s):.2f} s" if bool(h.crashed) else "")
          + f", non-finite={bool(h.nonfinite)}, envelope exit={bool(h.envelope_exit)},"
          f" circling={bool(h.circling)}, supervisor warning={bool(h.supervisor.warning)}")
    clearance = log["alt_m"] - log["ground_m"]
    print(f"    minimum terrain clearance {clearance.min():.1f} m; airspeed {log['airspeed_mps'].min():.1f}"
          f" .. {log['airspeed_mps'].max():.1f} m/s; max |beta| {np.degrees(np.abs(log['beta_rad']).max()):.2f} deg")
    err = np.linalg.norm(log["ins_pos_err_ned_m"], axis=-1)
    print(f"    external INS position error at the end {err[-1]:.2f} m (max {err.max():.2f} m)")
    print(f"    supervisor max differences: horizontal {log['sup_horizontal_m'].max():.2e} m,"
          f" altitude {log['sup_alt_m'].max():.2e} m, attitude {log['sup_angle_rad'].max():.2e} rad")
    out = out or os.path.join("jaxnav_out", f"{sc.name}.npz")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    units = {f"units__{k}": np.array(sim.LOG_UNITS.get(k, "")) for k in log}
    health = {f"health__{k}": np.asarray(v) for k, v in h._asdict().items() if k != "supervisor"}
    np.savez_compressed(out, **log, **units, **health)
    print(f"wrote {out}")
    return 1 if bool(h.crashed) or bool(h.nonfinite) else 0


def _load_scenario_arg(command: str, scenario_arg: str):
    from jaxnav import scenario as scenario_mod

    if os.path.exists(scenario_arg):
        return scenario_mod.load_scenario(scenario_arg)
    if scenario_arg in scenario_mod.list_scenarios():
        return scenario_mod.load_example(scenario_arg)
    raise SystemExit(f"{command}: {scenario_arg!r} is neither a scenario file nor a shipped example "
                     f"(shipped: {', '.join(scenario_mod.list_scenarios())})")


def _montecarlo(args) -> int:
    """``jaxnav montecarlo``: a Monte Carlo study (thesis App. B §4.2 batchsim) with RMS plots."""
    import jax

    # as many virtual CPU devices as cores (only possible before JAX starts its backends)
    n_dev = args.devices or os.cpu_count() or 1
    try:
        from jax._src import xla_bridge  # no public query for "backends started" exists

        if not xla_bridge.backends_are_initialized():
            jax.config.update("jax_num_cpu_devices", n_dev)
    except Exception:  # noqa: BLE001 — an already started backend keeps its devices
        pass
    if args.coordinator:
        # several hosts (or local processes): jax.distributed gives each its process index
        jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=args.process_count,
                                   process_id=args.process_index)  # fmt: skip
    from jaxnav import montecarlo

    if not args.no_cache:
        montecarlo.enable_compilation_cache(args.cache_dir)
    sc = _load_scenario_arg("montecarlo", args.scenario)
    out = args.out or os.path.join("jaxnav_out", f"{sc.name}_mc")
    devices = jax.local_devices()[: args.devices] if args.devices else None
    t0 = time.perf_counter()
    try:
        res = montecarlo.run_study(
            sc, args.n, out, max_time_s=args.max_time, decimate=args.decimate, chunk_size=args.chunk, lanes=args.lanes,
            devices=devices, seed=args.seed,
            # under jax.distributed the study takes this process' share from JAX itself
            process_index=None if args.coordinator else args.process_index,
            process_count=None if args.coordinator else args.process_count,
            progress=True if args.progress else (False if args.quiet else None),
        )  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted: the completed chunks are in {out}; run the same command again to resume",
              file=sys.stderr)  # fmt: skip
        return 130
    if res is None:
        print(f"process {args.process_index} of {args.process_count}: its chunks are done; the result is written "
              f"by the process that completes the last chunk ({out})")  # fmt: skip
        return 0
    print(res.summary())
    fig_path = os.path.join(out, "rms.png")
    montecarlo.plot_rms(res, fig_path)
    print(f"{res.n_draws} draws in {time.perf_counter() - t0:.1f} s; wrote {os.path.join(out, 'result.npz')}, "
          f"{os.path.join(out, 'summary.txt')} and {fig_path}")  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxnav", description="jaxnav command line (also: python -m jaxnav)")
    sub = parser.add_subparsers(dest="command", required=True)
    p_demo = sub.add_parser("demo", help="end-to-end demonstration (prints results, writes plots)")
    p_demo.add_argument("--out", default="jaxnav_out", help="output folder for plots (default: jaxnav_out)")
    p_demo.add_argument("--batch", type=int, default=1024, help="number of vmapped F-16 flights (default 1024)")
    p_demo.add_argument("--seconds", type=float, default=60.0, help="flight time in seconds (default 60)")
    p_demo.add_argument("--ins-draws", type=int, default=500, help="INS Monte Carlo draws (default 500)")
    p_demo.add_argument("--mc-draws", type=int, default=64,
                        help="closed-loop Monte Carlo draws of simple_ins (default 64)")
    p_demo.add_argument("--mc-time", type=float, default=300.0,
                        help="closed-loop flight time per draw in s (default 300)")
    p_demo.add_argument("--mc-imu", choices=DEMO_MC_IMU, default="tactical",
                        help="IMU errors of the closed-loop study: a preset drawn per draw, or 'scenario' for "
                        "simple_ins' own deterministic ones (default tactical)")
    p_run = sub.add_parser("run", help="one closed-loop flight of a scenario (TOML file or shipped example name)")
    p_run.add_argument("scenario", help="path to a scenario .toml, or a shipped example (e.g. simple_ins)")
    p_run.add_argument("--max-time", type=float, default=None,
                       help="simulated time in s (default: the scenario's max_time_s, or 600)")
    p_run.add_argument("--decimate", type=int, default=10, help="major steps per logged row (default 10)")
    p_run.add_argument("--draw", type=int, default=0, help="sensor-error draw index (default 0)")
    p_run.add_argument("--out", default=None, help="results .npz (default jaxnav_out/<name>.npz)")
    p_mc = sub.add_parser("montecarlo", help="Monte Carlo study of a scenario: RMS errors over N sensor-error draws")
    p_mc.add_argument("scenario", help="path to a scenario .toml, or a shipped example (e.g. simple_ins)")
    p_mc.add_argument("-n", type=int, default=None, help="number of draws (default: the scenario's montecarlo.draws)")
    p_mc.add_argument("--out", default=None, help="study folder (default jaxnav_out/<name>_mc); rerun to resume")
    p_mc.add_argument("--max-time", type=float, default=None, help="flight time in s (default: scenario, or 600)")
    p_mc.add_argument("--decimate", type=int, default=100, help="major steps per logged time (default 100)")
    p_mc.add_argument("--chunk", type=int, default=None, help="draws per vmapped call (default from memory)")
    p_mc.add_argument("--lanes", type=int, default=64, help="draws per compiled call (default 64); results are "
                      "bit-identical for the same value")
    p_mc.add_argument("--devices", type=int, default=0, help="CPU devices to shard over (default: one per core)")
    p_mc.add_argument("--seed", type=int, default=None, help="master seed (default: the scenario's)")
    p_mc.add_argument("--process-index", type=int, default=0, help="this process' index (several processes)")
    p_mc.add_argument("--process-count", type=int, default=1, help="number of processes sharing the study folder")
    p_mc.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                      help="start jax.distributed with this coordinator (process 0's address), --process-count "
                           "processes, this one --process-index")  # fmt: skip
    p_mc.add_argument("--progress", action="store_true", help="progress lines even when not on a terminal")
    p_mc.add_argument("--quiet", action="store_true", help="no progress line")
    p_mc.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    p_mc.add_argument("--cache-dir", default=None, help="compilation cache folder (default ~/.cache/jaxnav/xla)")
    args = parser.parse_args(argv)
    if args.command == "montecarlo":
        for name in ("decimate", "process_count", "lanes"):
            if getattr(args, name) < 1:
                parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        if args.n is not None and args.n < 1:
            parser.error(f"-n must be >= 1, got {args.n}")
        if args.chunk is not None and args.chunk < 1:
            parser.error(f"--chunk must be >= 1, got {args.chunk}")
        if not 0 <= args.process_index < args.process_count:
            parser.error(f"--process-index must be in [0, {args.process_count}), got {args.process_index}")
        if args.coordinator is not None and not args.coordinator.rpartition(":")[2].isdigit():
            parser.error(f"--coordinator must be HOST:PORT, got {args.coordinator!r}")
        if args.n is None:
            args.n = int(_load_scenario_arg("montecarlo", args.scenario).montecarlo.draws)
        return _montecarlo(args)
    if args.command == "run":
        if args.decimate < 1:
            parser.error(f"--decimate must be >= 1, got {args.decimate}")
        if args.max_time is not None and not args.max_time > 0:
            parser.error(f"--max-time must be > 0, got {args.max_time}")
        if args.draw < 0:
            parser.error(f"--draw must be >= 0, got {args.draw}")
        return _run_scenario(args.scenario, args.max_time, args.decimate, args.out, args.draw)
    if args.command == "demo":
        if args.batch < 1:
            parser.error(f"--batch must be >= 1, got {args.batch}")
        if not args.seconds > 0:
            parser.error(f"--seconds must be > 0, got {args.seconds}")
        if args.ins_draws < 1:
            parser.error(f"--ins-draws must be >= 1, got {args.ins_draws}")
        if args.mc_draws < 1:
            parser.error(f"--mc-draws must be >= 1, got {args.mc_draws}")
        if not (math.isfinite(args.mc_time) and args.mc_time >= 1.0):
            parser.error(f"--mc-time must be a finite number of seconds >= 1 (the study logs once a second), "
                         f"got {args.mc_time}")
        return _demo(args.out, args.batch, args.seconds, args.ins_draws, args.mc_draws, args.mc_time, args.mc_imu)
    return 2


if __name__ == "__main__":
    sys.exit(main())
