"""INS error draws against the linear covariance analysis: RMS vs ±σ, per NED component.

A manoeuvring flight (straight, turns, climb, acceleration) is generated with
:func:`jaxnav.nav.trajectory.generate`; ``--draws`` Monte Carlo draws of the
external INS with a tactical-grade IMU (:data:`jaxnav.nav.imu.PRESETS`) and
random initial errors run as one jitted, vmapped call
(:func:`jaxnav.studies.ins_draws.run_ins_draws`); the linear error model
(:func:`jaxnav.studies.ins_draws.linear_error_statistics`) predicts σ(t).
The script prints, per component, max over t > 10 s of |RMS/σ − 1| and
saves ``ins_covariance_vs_montecarlo.png`` (and the numbers as ``.npz``).

Run:
    python notebooks/ins_covariance_vs_montecarlo.py --out DIR [--draws 1000 --seconds 600 --dt 0.01]

``JAXNAV_FAST=1`` shrinks the defaults (200 draws, 400 s, dt 0.1 s).
``--devices N`` splits the draw axis over N virtual CPU devices.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _segments(tr, seconds: float):
    """The flight: a fixed 346 s of manoeuvres, then straight flight to ``seconds``."""
    man = (
        tr.straight(60.0)
        + tr.level_turn(0.05, 200.0, 60.0)
        + tr.straight(60.0)
        + tr.climb(0.08, 40.0)
        + tr.accelerate(2.0, 20.0)
        + tr.level_turn(-0.04, 240.0, 80.0)
    )
    used = sum(s.duration_s for s in man)
    if seconds < used + 10.0:
        raise ValueError(f"--seconds must be >= {used + 10.0:g} (the manoeuvres take {used:g} s), got {seconds:g}")
    return man + tr.straight(seconds - used)


def main(argv=None) -> int:
    fast = os.environ.get("JAXNAV_FAST", "") == "1"
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder for the PNG and the .npz")
    p.add_argument("--draws", type=int, default=200 if fast else 1000)
    p.add_argument("--seconds", type=float, default=400.0 if fast else 600.0)
    p.add_argument("--dt", type=float, default=0.1 if fast else 0.01, help="IMU sample / INS step [s]")
    p.add_argument("--log-every", type=float, default=1.0, help="logging interval [s]")
    p.add_argument("--devices", type=int, default=1, help="virtual CPU devices for the draw axis")
    p.add_argument("--seed", type=int, default=2024)
    args = p.parse_args(argv)

    import jax

    if args.devices > 1:
        jax.config.update("jax_num_cpu_devices", args.devices)
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxnav.nav import imu
    from jaxnav.studies import ins_draws as mc
    from jaxnav.nav import ins_draw
    from jaxnav.nav import trajectory as tr

    os.makedirs(args.out, exist_ok=True)
    f64 = jnp.float64
    decimate = int(round(args.log_every / args.dt))
    stride = decimate  # linear propagation interval = logging interval (midpoint rule)
    start = tr.KinematicState(
        f64(np.deg2rad(58.4)), f64(np.deg2rad(15.6)), f64(3000.0), f64(200.0), f64(0.3), f64(0.0), f64(0.0)
    )
    segments = _segments(tr, args.seconds)
    spec = ins_draw.InsDrawSpec(imu.PRESETS["tactical"], np.full(3, 3.0), np.full(3, 0.1), np.full(3, 1e-3))

    t0 = time.perf_counter()
    traj = jax.jit(lambda s: tr.generate(s, segments, args.dt))(start)
    jax.block_until_ready(traj)
    t_traj = time.perf_counter() - t0

    sharding = None
    if args.devices > 1:
        mesh = jax.make_mesh((args.devices,), ("batch",), axis_types=(jax.sharding.AxisType.Auto,))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    t0 = time.perf_counter()
    res = mc.run_ins_draws(traj, spec, jax.random.key(args.seed), args.draws, decimate=decimate, sharding=sharding)
    jax.block_until_ready(res.rms)
    t_draws = time.perf_counter() - t0

    t0 = time.perf_counter()
    lin = jax.jit(mc.linear_error_statistics, static_argnames=("decimate", "stride"))(
        traj, spec, decimate=decimate, stride=stride
    )
    jax.block_until_ready(lin.rms)
    t_lin = time.perf_counter() - t0

    t = np.asarray(res.t_s)
    late = t > 10.0
    report = {
        "draws": args.draws,
        "seconds": args.seconds,
        "dt_s": args.dt,
        "ins_steps": int(traj.f_b_mps2.shape[0]),
        "devices": jax.device_count(),
        "trajectory_s": round(t_traj, 2),
        "draws_call_s": round(t_draws, 2),
        "linear_s": round(t_lin, 2),
    }
    ok = True
    for field, label in (("pos_ned_m", "position"), ("vel_ned_mps", "velocity"), ("psi_rad", "attitude")):
        ratio = np.asarray(getattr(res.rms, field))[late] / np.asarray(getattr(lin.rms, field))[late]
        worst = np.max(np.abs(ratio - 1.0), axis=0)
        report[f"{label}_max_rel_dev_NED"] = [round(float(x), 4) for x in worst]
        if field == "pos_ned_m":
            ok = bool(np.all(worst <= 0.10))
    report["position_within_10pct"] = ok
    report["sampling_std_of_rms"] = round(1.0 / np.sqrt(2.0 * args.draws), 4)
    print(json.dumps(report))

    pos = np.asarray(res.errors.pos_ned_m)
    rms = np.asarray(res.rms.pos_ned_m)
    sig = np.asarray(lin.rms.pos_ned_m)
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ("north", "east", "down"))):
        for i in range(min(20, args.draws)):
            ax.plot(t, pos[i, :, j], color="0.8", lw=0.6, label="draws" if i == 0 else None)
        ax.plot(t, rms[:, j], color="C0", lw=1.8, label=f"RMS of {args.draws} draws")
        ax.plot(t, -rms[:, j], color="C0", lw=1.8)
        ax.plot(t, sig[:, j], "--", color="C3", lw=1.4, label="±σ, linear covariance")
        ax.plot(t, -sig[:, j], "--", color="C3", lw=1.4)
        ax.set_ylabel(f"{name} error [m]")
        ax.grid(alpha=0.3)
        ax.set_title(
            f"{name}: max over t > 10 s of |RMS/σ − 1| = {report['position_max_rel_dev_NED'][j]:.3f}", fontsize=9
        )
    axes[0].legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"INS position error, tactical IMU, {args.draws} draws, {args.seconds:g} s at dt = {args.dt:g} s", fontsize=11
    )
    fig.tight_layout()
    png = os.path.join(args.out, "ins_covariance_vs_montecarlo.png")
    fig.savefig(png, dpi=120)
    np.savez(
        os.path.join(args.out, "ins_covariance_vs_montecarlo.npz"),
        t_s=t, rms_pos_ned_m=rms, sigma_pos_ned_m=sig,
        rms_vel_ned_mps=np.asarray(res.rms.vel_ned_mps), sigma_vel_ned_mps=np.asarray(lin.rms.vel_ned_mps),
        rms_psi_rad=np.asarray(res.rms.psi_rad), sigma_psi_rad=np.asarray(lin.rms.psi_rad),
    )
    print(f"saved {png}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
