"""Autopilot (thesis §4.3, §4.4) in closed loop with the F-16 over a flat earth.

All closed-loop scenarios run in ONE vmapped, jitted 60 s simulation
(``_BATCH``); each test reads its rows. Bounds are stated with each assert.
"""

import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav import control as C
from jaxnav.aircraft import F16Controls, default_params, engine_command_pct, engine_thrust_N
from jaxnav.aircraft.flat_earth import flat_earth_derivative, flat_earth_state, vel_b_from_airspeed
from jaxnav.aircraft.trim import trim_level
from jaxnav.studies.flat_earth import simulate_flat_earth

DEG = math.pi / 180.0
G = 9.80665
DT = 0.01
N_STEPS = 6000  # 60 s

AC = default_params(0.35)


@pytest.fixture(scope="module")
def ap():
    return C.default_autopilot_params(AC)


def _commands(n, airspeed, *, mode=None, roll=None, yaw_rate=None, az=None, nd=None):
    def arr(a, shape=(n,)):
        return jnp.broadcast_to(jnp.asarray(0.0 if a is None else a, jnp.float64), shape)

    mode = jnp.zeros(n, jnp.int32) if mode is None else jnp.asarray(mode, jnp.int32)
    return C.AutopilotCommand(
        mode=mode,
        airspeed_des_mps=arr(airspeed),
        ax_des_mps2=arr(None),
        az_des_mps2=arr(az),
        roll_des_rad=arr(roll),
        yaw_rate_des_radps=arr(yaw_rate),
        loadfactor_des_b_g=arr(nd, (n, 3)),
    )


def _roll_profile(n, airspeed):
    roll = np.zeros(n)
    roll[100:1500] = 60.0 * DEG
    roll[1500:3000] = -60.0 * DEG
    return roll, G * np.sin(roll) / airspeed  # coordinated body yaw rate g sin φ / V


def _lf_profile(n, n_pull, t_on_s=0.5, t_off_s=3.5):
    """Loadfactor mode from 0 s; 1 g until t_on, n_pull g until t_off, then waypoint mode wings level."""
    k_on, k_off = int(t_on_s / DT), int(t_off_s / DT)
    mode = np.zeros(n, np.int32)
    mode[:k_off] = 1
    nd = np.zeros((n, 3))
    nd[:k_off, 2] = -1.0
    nd[k_on:k_off, 2] = -n_pull
    return mode, nd


CORNERS = [(120.0, 500.0), (120.0, 5000.0), (280.0, 500.0), (280.0, 5000.0), (200.0, 3000.0)]


def _scenarios(ap):
    """name -> (initial state, commands, params)."""
    out = {}
    n = N_STEPS
    x = trim_level(150.0, 3000.0, AC).state
    out["speed_step"] = (x, _commands(n, 200.0), ap)
    for v, h in CORNERS:
        trim = trim_level(v, h, AC).state
        kicked = trim._replace(f16=trim.f16._replace(omega_b_radps=jnp.array([0.1, 0.05, 0.02])))
        out[f"hold_{v:.0f}_{h:.0f}"] = (kicked, _commands(n, v), ap)
        roll, r = _roll_profile(n, v)
        out[f"roll_{v:.0f}_{h:.0f}"] = (trim, _commands(n, v, roll=roll, yaw_rate=r), ap)
        mode, nd = _lf_profile(n, 3.0)
        out[f"nz3_{v:.0f}_{h:.0f}"] = (trim, _commands(n, v, mode=mode, nd=nd), ap)
    trim = trim_level(200.0, 3000.0, AC).state
    roll, r = _roll_profile(n, 200.0)
    out["roll_no_compensation"] = (trim, _commands(n, 200.0, roll=roll, yaw_rate=r), ap._replace(roll_compensation=jnp.asarray(0.0)))
    trim = trim_level(250.0, 1000.0, AC).state
    mode, nd = _lf_profile(n, 9.0, t_off_s=3.0)
    out["nz9_250_1000"] = (trim, _commands(n, 250.0, mode=mode, nd=nd), ap)
    return out


def _sim(x0, cmds, params):
    return simulate_flat_earth(x0, C.init_autopilot_state(), cmds, params, AC)


_sim_batch = jax.jit(jax.vmap(_sim))


@pytest.fixture(scope="module")
def runs(ap):
    sc = _scenarios(ap)
    names = list(sc)
    stack = lambda *xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    x0 = stack(*(sc[k][0] for k in names))
    cmds = stack(*(sc[k][1] for k in names))
    params = stack(*(sc[k][2] for k in names))
    traj = jax.device_get(_sim_batch(x0, cmds, params))
    rows = {}
    for i, k in enumerate(names):
        t = jax.tree_util.tree_map(lambda a: np.asarray(a[i]), traj)
        rows[k] = types.SimpleNamespace(
            traj=t,
            h=-t.state.pos_ned_m[:, 2],
            V=t.measurements.airspeed_mps,
            beta_deg=t.measurements.beta_rad / DEG,
            phi_deg=t.state.euler_rad[:, 2] / DEG,
            p_degps=t.measurements.omega_b_radps[:, 0] / DEG,
            q=t.measurements.omega_b_radps[:, 1],
            nz=-t.measurements.load_factor_b[:, 2],
            throttle=t.controls.throttle,
        )
    return rows


def _time_inside(x, target, tol, start):
    """Time [s] after sample ``start`` from which x stays within target ± tol (inf if it ends outside)."""
    out = np.nonzero(np.abs(x[start:] - target) > tol)[0]
    if out.size == 0:
        return 0.0
    if out[-1] == x.size - start - 1:
        return math.inf
    return (out[-1] + 1) * DT


# ---------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------


def test_linearizer_tables_balance_pitching_moment(ap):
    # Independent of the trim solver: at every tabulated (V, α, δe) the model's
    # pitch acceleration and α-rate must vanish in level flight (θ = α).
    tb = ap.tables
    qdots, ffs = [], []
    for v, a, e in zip(np.asarray(tb.airspeed_mps), np.asarray(tb.alpha_trim_rad), np.asarray(tb.elevator_trim_rad)):
        s = flat_earth_state(vel_b_from_airspeed(v, a, 0.0), C.DEFAULT_TABLE_ALT_M, pitch_rad=a, elevator_rad=e, power_pct=20.0)
        ctrl = jax.tree_util.tree_map(jnp.asarray, (0.3, e, 0.0, 0.0))
        d = flat_earth_derivative(s, F16Controls(*ctrl), AC)
        qdots.append(float(d.f16.omega_b_radps[1]))
        ffs.append(float(C.elevator_feedforward_rad(v, a, tb)) - e)
    assert np.max(np.abs(qdots)) < 1e-6  # rad/s², moment balance of a trim
    assert np.max(np.abs(ffs)) < 1e-12  # the lineariser returns the trim elevator at a trim point
    # α table strictly increasing and spans at least 0° … 20° (9 g at 250 m/s needs ≈ 13°)
    assert np.all(np.diff(np.asarray(tb.alpha_rad)) > 0)
    assert tb.alpha_rad[0] < 0.0 and tb.alpha_rad[-1] > 20.0 * DEG


def test_throttle_for_thrust_inverts_engine_model(ap):
    rng = np.random.default_rng(1)
    thr = rng.uniform(0.0, 1.0, 200)
    alt = rng.uniform(0.0, 12000.0, 200)
    mach = rng.uniform(0.1, 1.0, 200)
    f = jax.vmap(lambda t, h, m: engine_thrust_N(engine_command_pct(t, AC), h, m, AC))
    inv = jax.vmap(lambda T, h, m: C.throttle_for_thrust(T, h, m, ap.engine))
    back = np.asarray(inv(f(thr, alt, mach), alt, mach))
    np.testing.assert_allclose(back, thr, atol=1e-9)  # forward model of S&L App. A.7 inverted
    # demands beyond the engine's range saturate at the throttle limits
    assert float(C.throttle_for_thrust(1e7, 3000.0, 0.5, ap.engine)) == 1.0
    assert float(C.throttle_for_thrust(-1e5, 3000.0, 0.5, ap.engine)) == 0.0


def test_guidance_turn_acceleration_is_not_compensated_twice(ap):
    # guidance a_z in a level turn (θ = 0): −g (1/cos φ − cos φ) = −g tan φ sin φ;
    # with (4.19) in the pitch loop the mapped flight-path part must be 0.
    phi = 50.0 * DEG
    gc = types.SimpleNamespace(
        mode=0, roll_des_rad=phi, yaw_rate_des_radps=0.05, airspeed_des_mps=200.0,
        az_des_body_mps2=-G * (1.0 / math.cos(phi) - math.cos(phi)), loadfactor_des_b_g=jnp.zeros(3),
    )  # fmt: skip
    cmd = C.command_from_guidance(gc, phi, ap)
    assert abs(float(cmd.az_des_mps2)) < 1e-12
    cmd0 = C.command_from_guidance(gc, phi, ap._replace(roll_compensation=jnp.asarray(0.0)))
    assert float(cmd0.az_des_mps2) == pytest.approx(gc.az_des_body_mps2, abs=1e-12)


def test_bad_inputs_raise_value_error(ap):
    with pytest.raises(ValueError, match="airspeeds_mps"):
        C.build_linearizer_tables(AC, [200.0, 150.0], 1000.0)
    x = trim_level(200.0, 3000.0, AC).state
    cmds = _commands(3, 200.0)
    with pytest.raises(ValueError, match="substeps"):
        simulate_flat_earth(x, C.init_autopilot_state(), cmds, ap, AC, substeps=0)
    one = jax.tree_util.tree_map(lambda a: a[0], cmds)
    z, z3 = jnp.zeros(()), jnp.zeros(3)
    m = C.AutopilotMeasurements(z + 200.0, z, z, z3, z3, z, z3, z, z, z, z + 2e4)
    with pytest.raises(ValueError, match="omega_b_radps"):
        C.autopilot_step(C.init_autopilot_state(), one, m._replace(omega_b_radps=jnp.zeros(2)), ap)
    with pytest.raises(ValueError, match="command"):
        C.autopilot_step(C.init_autopilot_state(), (1, 2), m, ap)


# ---------------------------------------------------------------------------
# Closed loop (one batch)
# ---------------------------------------------------------------------------


def test_airspeed_step_150_to_200_settles_without_throttle_chatter(runs):
    r = runs["speed_step"]
    assert _time_inside(r.V, 200.0, 2.0, 0) <= 30.0  # within ±2 m/s in ≤ 30 s
    assert r.V.max() - 200.0 < 2.0  # overshoot < 2 m/s
    thr = r.throttle
    sat = (thr >= 1.0 - 1e-12) | (thr <= 1e-12)
    assert np.count_nonzero(np.diff(sat.astype(int)) == 1) <= 1  # at most one saturated stretch
    assert np.sum(np.abs(np.diff(thr))) < 2.0  # total throttle travel < 2 (one stroke up and back)
    assert np.abs(r.h - r.h[0]).max() < 20.0  # altitude held while accelerating (±20 m)


@pytest.mark.parametrize("v,h", CORNERS)
def test_level_hold_stabilises_pitch_unstable_airframe(runs, v, h):
    # from trim with a rate kick (P, Q, R) = (0.1, 0.05, 0.02) rad/s; a_z,des = 0 for 60 s
    r = runs[f"hold_{v:.0f}_{h:.0f}"]
    assert np.all(np.isfinite(r.h))
    assert np.abs(r.h - h).max() < 5.0  # |Δh| ≤ 5 m over 60 s
    assert np.abs(r.q[-500:]).max() < 1e-3  # pitch rate settled (last 5 s) [rad/s]
    assert np.abs(r.phi_deg[-500:]).max() < 0.5  # wings level again [deg]
    assert np.abs(r.beta_deg).max() < 1.0  # |β| ≤ 1°
    assert np.abs(r.V[-1] - v) < 1.0  # airspeed held within 1 m/s


@pytest.mark.parametrize("v,h", CORNERS)
def test_loadfactor_step_1g_to_3g(runs, v, h):
    r = runs[f"nz3_{v:.0f}_{h:.0f}"]
    k_on = 50
    assert np.all(np.isfinite(r.h))
    assert r.nz[k_on:350].max() < 3.5  # overshoot < 0.5 g
    t_in = _time_inside(r.nz[:350], 3.0, 0.3, k_on)
    if (v, h) == (120.0, 5000.0):
        # q̄ = 5.3 kPa: 3 g would need C_L ≈ 1.85, beyond the model's maximum lift;
        # the loop must only stay stable and pull what there is (> 2.3 g)
        assert r.nz[k_on:350].max() > 2.3
    else:
        assert t_in <= 1.5  # 3 g ± 0.3 g within 1.5 s of the step
    assert np.abs(r.phi_deg).max() < 2.0  # wings stay level
    assert np.abs(r.q[-500:]).max() < 0.02  # back in waypoint mode: pitch settles [rad/s]


def test_roll_commands_followed_with_small_overshoot(runs):
    r = runs["roll_200_3000"]
    assert r.phi_deg[100:1500].max() <= 66.0  # overshoot ≤ 10 % of 60°
    assert r.phi_deg[1500:3000].min() >= -66.0
    assert np.abs(r.p_degps).max() <= 200.0  # roll rate limit 200°/s
    assert _time_inside(r.phi_deg[:1500], 60.0, 3.0, 100) <= 3.0  # within 3° of 60° in ≤ 3 s
    assert _time_inside(r.phi_deg[:3000], -60.0, 3.0, 1500) <= 3.0


def test_coordinated_turn_small_sideslip_and_bounded_altitude_loss(runs):
    r = runs["roll_200_3000"]
    steady = slice(600, 1500)  # 6 … 15 s: steady 60° turn
    assert np.abs(r.beta_deg[steady]).max() <= 1.0  # |β| ≤ 1° in the steady turn
    loss = r.h[0] - r.h[:3000].min()
    assert loss < 40.0  # altitude loss through both turns < 40 m with roll compensation
    r0 = runs["roll_no_compensation"]
    assert r0.h[0] - r0.h[:3000].min() > 1.5 * loss  # (4.19) reduces the loss


def test_loadfactor_mode_9g_pull_up(runs):
    r = runs["nz9_250_1000"]
    k_on = 50
    assert np.all(np.isfinite(r.h))
    assert r.nz[:300].max() <= 9.5  # never above 9.5 g
    assert _time_inside(r.nz[:300], 9.0, 0.5, k_on) <= 2.0  # 9 ± 0.5 g within 2 s
    assert np.abs(r.phi_deg[:300]).max() < 2.0  # wings level


@pytest.mark.parametrize("v,h", CORNERS)
def test_all_channels_stable_over_speed_and_altitude_range(runs, v, h):
    for kind in ("hold", "roll", "nz3"):
        r = runs[f"{kind}_{v:.0f}_{h:.0f}"]
        assert np.all(np.isfinite(r.h)), kind
        assert np.abs(r.beta_deg).max() < 8.0, kind  # bounded sideslip (transients included)
        assert np.abs(r.q[-500:]).max() < 0.02, kind  # settled at the end [rad/s]
        assert np.abs(r.V[-1] - v) < 5.0, kind  # airspeed recovered within 5 m/s
    r = runs[f"roll_{v:.0f}_{h:.0f}"]
    assert r.phi_deg[100:1500].max() <= 66.0 and r.phi_deg[1500:3000].min() >= -66.0
    assert np.abs(r.phi_deg[-500:]).max() < 1.0  # back to wings level
    assert np.abs(r.p_degps).max() <= 200.0


# ---------------------------------------------------------------------------
# JAX transformations
# ---------------------------------------------------------------------------

_sim_one = jax.jit(_sim)


def test_vmap_over_gains_and_initial_states_equals_loop(ap, runs):
    # rows of the vmapped batch (different initial states, commands and gains)
    # equal single runs
    sc = _scenarios(ap)
    for name in ("hold_280_500", "roll_no_compensation"):
        single = jax.device_get(_sim_one(*sc[name]))
        np.testing.assert_allclose(single.state.pos_ned_m, runs[name].traj.state.pos_ned_m, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(single.controls.aileron_cmd_rad, runs[name].traj.controls.aileron_cmd_rad, rtol=1e-9, atol=1e-12)


_N_GRAD = 500  # 5 s


def _roll_commands(n):
    roll = jnp.where(jnp.arange(n) >= 20, 5.0 * DEG, 0.0)
    return roll, _commands(n, 200.0, roll=roll, yaw_rate=G * jnp.sin(roll) / 200.0)


def _roll_cost(gain, x0, ap):
    roll, cmds = _roll_commands(_N_GRAD)
    tr = _sim(x0, cmds, ap._replace(roll_gain_per_s=gain))
    return jnp.mean((tr.state.euler_rad[:, 2] - roll) ** 2)


def test_gradient_of_tracking_cost_matches_finite_differences(ap):
    # reverse mode (what optax uses) through the closed loop, against central
    # differences of the forward simulation (the 60 s run is causal: its first
    # 5 s are the cost's flight)
    x = trim_level(200.0, 3000.0, AC).state
    g0 = jnp.asarray(2.0)
    grad = float(jax.jit(jax.grad(_roll_cost))(g0, x, ap))
    roll, cmds = _roll_commands(N_STEPS)

    def cost(g):
        tr = _sim_one(x, cmds, ap._replace(roll_gain_per_s=jnp.asarray(g)))
        return float(jnp.mean((tr.state.euler_rad[:_N_GRAD, 2] - roll[:_N_GRAD]) ** 2))

    h = 1e-4
    fd = (cost(2.0 + h) - cost(2.0 - h)) / (2 * h)
    assert np.isfinite(grad) and grad < 0.0  # a faster roll loop tracks the step better
    assert grad == pytest.approx(fd, rel=1e-4)


def test_shipped_linearizer_tables_equal_fresh_trims():
    """The package-data tables are what build_linearizer_tables computes now (regenerate them if this fails)."""
    C._linearizer_tables_cached.cache_clear()
    for xcg in C.SHIPPED_TABLE_XCG:
        shipped = C.default_linearizer_tables(xcg)
        fresh = C.build_linearizer_tables(default_params(xcg), C.DEFAULT_TABLE_AIRSPEEDS_MPS, C.DEFAULT_TABLE_ALT_M)
        for name in C.LinearizerTables._fields:
            np.testing.assert_allclose(getattr(shipped, name), getattr(fresh, name), rtol=0, atol=1e-12, err_msg=name)
    # a position that is not shipped is trimmed on first use
    other = C.default_linearizer_tables(0.32)
    lo, hi = C.default_linearizer_tables(0.30), C.default_linearizer_tables(0.35)
    el = np.asarray(other.elevator_trim_rad)
    assert np.all((el - np.asarray(lo.elevator_trim_rad)) * (el - np.asarray(hi.elevator_trim_rad)) <= 1e-15)
