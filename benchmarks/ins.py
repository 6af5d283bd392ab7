"""Benchmark: trajectory-driven INS error draws per second, jaxnav vs vectorised NumPy (float64).

jaxnav: :func:`jaxnav.studies.ins_draws.run_ins_draws` — one jitted, vmapped
call of ``batch`` draws, each drawing IMU errors (thesis §3.5: misalignment,
scale factor, bias, Gauss–Markov bias, white noise generated per step) and
an initial navigation error, then running the strapdown mechanisation
(thesis (2.6)/(2.7)/(2.15), RK4, Gram–Schmidt after every step) along a
kinematic trajectory (a coordinated level turn).

NumPy baseline (in this file): the same mechanisation, RK4 and IMU model
written with NumPy arrays whose leading axis is the batch, random numbers
from ``numpy.random.Generator``. Before timing, the NumPy mechanisation is fed
the erroneous IMU samples and initial state of jaxnav's draw 0 and its
errors are checked against jaxnav's draw 0 (relative 1e-9).

Each measurement prints one JSON line: jax version, device, n_devices,
dtype, batch, steps, compile_s (first call minus the median run),
run_s (median of ``--repeats`` ≥ 3), draws/s, INS-steps/s. A summary line
gives the jaxnav/NumPy speed-up at jaxnav's best batch. Unless
``--devices`` is given, the script then re-runs itself in a subprocess with
2 virtual CPU devices (``jax_num_cpu_devices`` set before JAX starts), the
draw axis sharded with ``NamedSharding`` on a 1-axis ``'batch'`` mesh, and
checks that the sharded draws equal the 1-device draws (to 1e-12 relative;
whether they are bitwise equal is reported too).

Run:  python benchmarks/ins.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np


def _parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes (CI smoke run)")
    p.add_argument("--devices", type=int, default=0, help="run only jaxnav on this many virtual CPU devices")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-subprocess", action="store_true", help="skip the 2-device run")
    return p.parse_args(argv)


# ---------------------------------------------------------------------------
# NumPy reference mechanisation (batch axis first)
# ---------------------------------------------------------------------------


class NumpyIns:
    """Vectorised NumPy strapdown INS: thesis (2.6)/(2.7)/(2.15), RK4, Gram–Schmidt."""

    def __init__(self, earth):
        self.a = earth.A_M
        self.e2 = earth.E2
        self.f = earth.FLATTENING
        self.m = earth.M_GRAV
        self.ge = earth.GAMMA_E_MPS2
        self.k = earth.K_SOMIGLIANA
        self.we = earth.OMEGA_E_RADPS

    # WGS-84 (Titterton & Weston §3.7; NIMA TR8350.2 (4-1), (4-3))
    def _gravity(self, lat, h):
        s = np.sin(lat)
        s2 = s * s
        w2 = 1.0 - self.e2 * s2
        g0 = self.ge * (1.0 + self.k * s2) / np.sqrt(w2)
        c1 = (2.0 / self.a) * (1.0 + self.f + self.m - 2.0 * self.f * s2)
        g_down = g0 * (1.0 - c1 * h + (3.0 / self.a**2) * h * h)
        dg0 = self.ge * (self.k * w2 + 0.5 * self.e2 * (1.0 + self.k * s2)) / (w2 * np.sqrt(w2)) * np.sin(2.0 * lat)
        integral = dg0 * (h - 0.5 * c1 * h * h) + g0 * (2.0 * self.f / self.a) * np.sin(2.0 * lat) * h * h
        r_m = self.a * (1.0 - self.e2) / (w2 * np.sqrt(w2))
        return -integral / (r_m + h), g_down

    @staticmethod
    def _cross(a, b):
        return np.stack(
            [a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2], a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]],
            axis=1,
        )

    @staticmethod
    def _skew(v):
        z = np.zeros_like(v[:, 0])
        return np.stack(
            [np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1), np.stack([-v[:, 1], v[:, 0], z], 1)],
            axis=1,
        )

    def derivative(self, y, f_b, w_ib):
        lat, lon, h, v, C = y
        s, c = np.sin(lat), np.cos(lat)
        w2 = 1.0 - self.e2 * s * s
        r_n = self.a * (1.0 - self.e2) / (w2 * np.sqrt(w2)) + h
        r_e = self.a / np.sqrt(w2) + h
        w_ie = self.we * np.stack([c, np.zeros_like(c), -s], axis=1)
        rate_e = v[:, 1] / r_e
        w_el = np.stack([rate_e, -v[:, 0] / r_n, -rate_e * np.tan(lat)], axis=1)
        g_n, g_d = self._gravity(lat, h)
        g = np.stack([g_n, np.zeros_like(g_n), g_d], axis=1)
        v_dot = np.einsum("bij,bj->bi", C, f_b) - self._cross(2.0 * w_ie + w_el, v) + g
        C_dot = C @ self._skew(w_ib) - self._skew(w_ie + w_el) @ C
        return (v[:, 0] / r_n, v[:, 1] / (r_e * c), -v[:, 2], v_dot, C_dot)

    def step(self, y, f_b, w_ib, h):
        add = lambda y, k, a: tuple(yi + a * ki for yi, ki in zip(y, k))  # noqa: E731
        k1 = self.derivative(y, f_b, w_ib)
        k2 = self.derivative(add(y, k1, 0.5 * h), f_b, w_ib)
        k3 = self.derivative(add(y, k2, 0.5 * h), f_b, w_ib)
        k4 = self.derivative(add(y, k3, h), f_b, w_ib)
        y = tuple(yi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for yi, a, b, c, d in zip(y, k1, k2, k3, k4))
        lat, lon, alt, v, C = y
        return (lat, lon, alt, v, self.orthonormalize(C))

    def orthonormalize(self, C):
        """Gram–Schmidt on the rows of C (thesis §2.1.3), row 3 = row 1 × row 2."""
        r1, r2 = C[:, 0], C[:, 1]
        e1 = r1 / np.sqrt(np.sum(r1 * r1, axis=1))[:, None]
        u2 = r2 - np.sum(r2 * e1, axis=1)[:, None] * e1
        e2 = u2 / np.sqrt(np.sum(u2 * u2, axis=1))[:, None]
        return np.stack([e1, e2, self._cross(e1, e2)], axis=1)

    def errors(self, y, truth):
        """nav_errors (INS − truth): δp_NED [m], δv [m/s], ψ = −unskew(Ĉ Cᵀ) [rad]."""
        lat, lon, alt, v, C = y
        tl, tL, th, tv, tC = truth
        s = np.sin(tl)
        w2 = 1.0 - self.e2 * s * s
        r_n = self.a * (1.0 - self.e2) / (w2 * np.sqrt(w2)) + th
        r_e = (self.a / np.sqrt(w2) + th) * np.cos(tl)
        dlon = np.pi - np.mod(np.pi - (lon - tL), 2.0 * np.pi)
        pos = np.stack([(lat - tl) * r_n, dlon * r_e, -(alt - th)], axis=1)
        M = C @ np.swapaxes(tC, -1, -2)
        psi = -0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
        return pos, v - tv, psi


def numpy_draws(ins: NumpyIns, traj_np, spec_np, batch, dt, rng):
    """``batch`` error draws with the thesis §3.5 IMU model in NumPy; returns final errors.

    The same random quantities as jaxnav per step: white noise, Gauss–Markov
    drivers and bias random-walk drivers for both triads (6 normal triplets).
    """
    f_seq, w_seq, nav_truth = traj_np
    steps = f_seq.shape[0]
    (mis_a, mis_g, sf_a, sf_g, b_a, b_g, n_a, n_g, gm_a, tau_a, gm_g, tau_g, rw_a, rw_g, sig0) = spec_np

    def skew_small(th):
        return ins._skew(th)

    z = lambda: rng.standard_normal((batch, 3))  # noqa: E731
    M_a = np.eye(3) - skew_small(mis_a.std * z())
    M_g = np.eye(3) - skew_small(mis_g.std * z())
    s_a, s_g = sf_a.mean + sf_a.std * z(), sf_g.mean + sf_g.std * z()
    bias_a, bias_g = b_a.mean + b_a.std * z(), b_g.mean + b_g.std * z()
    beta_a, beta_g = gm_a * z(), gm_g * z()
    r_a, r_g = np.zeros((batch, 3)), np.zeros((batch, 3))
    phi_a, phi_g = np.exp(-dt / tau_a), np.exp(-dt / tau_g)
    q_a, q_g = gm_a * np.sqrt(-np.expm1(-2.0 * dt / tau_a)), gm_g * np.sqrt(-np.expm1(-2.0 * dt / tau_g))
    sq = np.sqrt(dt)
    # initial state: truth + error, Ĉ = orth((I − [ψ×]) C)
    tl, tL, th, tv, tC = (x[0] for x in nav_truth)
    dx = sig0 * rng.standard_normal((batch, 9))
    s = np.sin(tl)
    w2 = 1.0 - ins.e2 * s * s
    r_n = ins.a * (1.0 - ins.e2) / (w2 * np.sqrt(w2)) + th
    r_e = (ins.a / np.sqrt(w2) + th) * np.cos(tl)
    C0 = ins.orthonormalize((np.eye(3) - ins._skew(dx[:, 6:9])) @ tC)
    y = (tl + dx[:, 0] / r_n, tL + dx[:, 1] / r_e, th - dx[:, 2], tv + dx[:, 3:6], C0)
    for k in range(steps):
        f_true = np.broadcast_to(f_seq[k], (batch, 3))
        w_true = np.broadcast_to(w_seq[k], (batch, 3))
        f_m = (1.0 + s_a) * np.einsum("bij,bj->bi", M_a, f_true) + bias_a + beta_a + r_a + n_a * z() / sq
        w_m = (1.0 + s_g) * np.einsum("bij,bj->bi", M_g, w_true) + bias_g + beta_g + r_g + n_g * z() / sq
        beta_a = phi_a * beta_a + q_a * z()
        beta_g = phi_g * beta_g + q_g * z()
        r_a = r_a + rw_a * sq * z()
        r_g = r_g + rw_g * sq * z()
        y = ins.step(y, f_m, w_m, dt)
    truth_end = tuple(np.broadcast_to(x[-1], (batch,) + x[-1].shape) for x in nav_truth)
    return ins.errors(y, truth_end)


# ---------------------------------------------------------------------------


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    args = _parse(argv)
    import jax

    if args.devices > 1:
        jax.config.update("jax_num_cpu_devices", args.devices)
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from jaxnav.math import earth
    from jaxnav import streams
    from jaxnav.nav import imu
    from jaxnav.studies import ins_draws as mc
    from jaxnav.nav import ins_draw
    from jaxnav.nav import trajectory as tr

    repeats = max(3, args.repeats)
    dt = 0.01
    if args.quick:
        steps, batches = 200, [1, 16, 256]
        segments = tr.level_turn(0.05, 200.0, 1.0, 0.5)
    else:
        steps, batches = 2000, [1, 16, 256, 1024, 4096]
        segments = tr.level_turn(0.05, 200.0, 12.0, 4.0)
    decimate = steps // 10
    f64 = jnp.float64
    start = tr.KinematicState(f64(np.deg2rad(58.4)), f64(np.deg2rad(15.6)), f64(3000.0), f64(200.0), f64(0.3), f64(0.0), f64(0.0))
    traj = jax.jit(lambda s: tr.generate(s, segments, dt))(start)
    assert traj.f_b_mps2.shape[0] == steps
    spec = ins_draw.InsDrawSpec(imu.PRESETS["tactical"], np.full(3, 3.0), np.full(3, 0.1), np.full(3, 1e-3))
    key = jax.random.key(7)
    meta = {
        "jax": jax.__version__,
        "device": str(jax.devices()[0].device_kind),
        "n_devices": jax.device_count(),
        "dtype": "float64",
        "python": platform.python_version(),
        "nproc": os.cpu_count(),
        "loadavg_1min": round(os.getloadavg()[0], 2),
    }

    sharding = None
    if args.devices > 1:
        mesh = jax.make_mesh((args.devices,), ("batch",), axis_types=(jax.sharding.AxisType.Auto,))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        # sharded draws equal the 1-device draws (reported: bitwise or not, and the largest relative difference)
        n_chk = 8 * args.devices
        one = mc.run_ins_draws(traj, spec, key, n_chk, decimate=decimate)
        many = mc.run_ins_draws(traj, spec, key, n_chk, decimate=decimate, sharding=sharding)
        bitwise = all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(one.errors, many.errors))
        rel = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(a)))) for a, b in zip(one.errors, many.errors))
        ok = rel <= 1e-12
        print(json.dumps({"kind": "check", "what": f"{args.devices}-device sharded draws == 1-device draws", "batch": n_chk,
                          "bitwise": bitwise, "max_rel_diff": rel, "ok": ok, **meta}), flush=True)
        if not ok:
            return 1
        batches = [b for b in batches if b % args.devices == 0]

    records = []
    for batch in batches:
        def run(batch=batch):
            r = mc.run_ins_draws(traj, spec, key, batch, decimate=decimate, keep_errors=False, sharding=sharding)
            jax.block_until_ready(r.rms)

        t0 = time.perf_counter()
        run()
        first = time.perf_counter() - t0
        run_s = _median_time(run, repeats)
        rec = {"kind": "run", "impl": "jaxnav", **meta, "batch": batch, "steps": steps, "compile_s": round(max(first - run_s, 0.0), 3),
               "run_s": round(run_s, 4), "draws_per_s": round(batch / run_s, 2), "ins_steps_per_s": round(batch * steps / run_s, 1)}
        records.append(rec)
        print(json.dumps(rec), flush=True)

    if args.devices > 1:
        return 0

    # --- NumPy baseline: agreement check on draw 0, then timing ---------------
    ins = NumpyIns(earth)
    f_seq = np.asarray(traj.f_b_mps2)
    w_seq = np.asarray(traj.omega_ib_b_radps)
    nav_truth = tuple(np.asarray(x) for x in traj.nav)

    @jax.jit
    def draw0_inputs(key):
        k0 = jax.random.fold_in(key, 0)
        errors = imu.draw_imu_errors(jax.random.fold_in(k0, streams.DRAW_IMU_ERRORS), spec.imu)
        nk = jax.random.fold_in(k0, streams.DRAW_IMU_NOISE)
        gm0 = imu.init_imu_noise_state(errors, nk)
        nav0 = ins_draw.draw_initial_nav(jax.tree_util.tree_map(lambda a: a[0], traj.nav), spec, jax.random.fold_in(k0, streams.DRAW_INITIAL_NAV))

        def step(gm, x):
            k, f, w = x
            fm, wm, gm = imu.imu_measure(f, w, errors, nk, k, dt, gm)
            return gm, (fm, wm)

        _, (fm, wm) = jax.lax.scan(step, gm0, (jnp.arange(steps, dtype=jnp.int64), traj.f_b_mps2, traj.omega_ib_b_radps))
        return nav0, fm, wm

    nav0, fm, wm = draw0_inputs(key)
    y = tuple(np.asarray(x)[None] for x in nav0)
    fm, wm = np.asarray(fm), np.asarray(wm)
    for k in range(steps):
        y = ins.step(y, fm[k : k + 1], wm[k : k + 1], dt)
    np_err = ins.errors(y, tuple(x[-1][None] for x in nav_truth))
    jx = mc.run_ins_draws(traj, spec, key, 1, decimate=decimate).errors
    worst = 0.0
    for a, b in zip(np_err, jx):
        b_end = np.asarray(b)[0, -1]
        worst = max(worst, float(np.max(np.abs(a[0] - b_end)) / np.max(np.abs(b_end))))
    ok = worst < 1e-9
    print(json.dumps({"kind": "check", "what": "NumPy mechanisation == jaxnav on draw 0 (max relative difference of final errors)", "max_rel_diff": worst, "ok": ok}), flush=True)
    if not ok:
        return 1

    sig0 = np.concatenate([np.asarray(spec.pos_std_ned_m), np.asarray(spec.vel_std_ned_mps), np.asarray(spec.att_std_rad)])
    p = spec.imu
    spec_np = (p.accel_misalignment_rad, p.gyro_misalignment_rad, p.accel_scale_factor, p.gyro_scale_factor,
               p.accel_bias_mps2, p.gyro_bias_radps, p.accel_noise_density_mps2_rthz, p.gyro_noise_density_radps_rthz,
               p.accel_gm_std_mps2, p.accel_gm_time_s, p.gyro_gm_std_radps, p.gyro_gm_time_s,
               p.accel_rw_density_mps3_rthz, p.gyro_rw_density_radps2_rthz, sig0)
    np_records = {}
    for batch in batches:
        rng = np.random.default_rng(0)
        run_s = _median_time(lambda: numpy_draws(ins, (f_seq, w_seq, nav_truth), spec_np, batch, dt, rng), repeats)
        rec = {"kind": "run", "impl": "numpy", "numpy": np.__version__, "dtype": "float64", "batch": batch, "steps": steps,
               "run_s": round(run_s, 4), "draws_per_s": round(batch / run_s, 2), "ins_steps_per_s": round(batch * steps / run_s, 1),
               "loadavg_1min": round(os.getloadavg()[0], 2)}
        np_records[batch] = rec
        print(json.dumps(rec), flush=True)

    best = max(records, key=lambda r: r["draws_per_s"])
    best_np = max(np_records.values(), key=lambda r: r["draws_per_s"])
    print(json.dumps({
        "kind": "summary", "n_devices": 1, "best_batch": best["batch"], "jaxnav_draws_per_s": best["draws_per_s"],
        "numpy_draws_per_s_same_batch": np_records[best["batch"]]["draws_per_s"],
        "speedup_at_best_batch": round(best["draws_per_s"] / np_records[best["batch"]]["draws_per_s"], 2),
        "speedup_best_vs_best": round(best["draws_per_s"] / best_np["draws_per_s"], 2),
        "per_batch_speedup": {r["batch"]: round(r["draws_per_s"] / np_records[r["batch"]]["draws_per_s"], 2) for r in records},
    }), flush=True)

    if not args.no_subprocess:
        cmd = [sys.executable, os.path.abspath(__file__), "--devices", "2", "--repeats", str(repeats)] + (["--quick"] if args.quick else [])
        out = subprocess.run(cmd, capture_output=True, text=True)
        sys.stdout.write(out.stdout)
        if out.returncode != 0:
            sys.stderr.write(out.stderr)
            return out.returncode
        two = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
        two_runs = {r["batch"]: r for r in two if r.get("kind") == "run"}
        if two_runs:
            b2 = max(two_runs.values(), key=lambda r: r["draws_per_s"])
            one_same = next((r for r in records if r["batch"] == b2["batch"]), None)
            print(json.dumps({
                "kind": "summary", "n_devices": 2, "best_batch": b2["batch"], "jaxnav_draws_per_s": b2["draws_per_s"],
                "speedup_vs_numpy_same_batch": round(b2["draws_per_s"] / np_records[b2["batch"]]["draws_per_s"], 2),
                "speedup_vs_1_device_same_batch": round(b2["draws_per_s"] / one_same["draws_per_s"], 2) if one_same else None,
            }), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
