"""Per-draw dispersion of the initial truth (scenario ``[dispersions]``, :func:`jaxnav.sim.disperse_initial`).

Independent references: the displacement of each draw's start measured in metres through a NumPy WGS-84
geodetic → ECEF → local NED transformation (not the curvature radii the code uses), Euler angles and speeds
recomputed with NumPy, sample statistics of many draws against the requested standard deviations
(sampling error of a normal sample), and the draw's first logged row of a closed-loop flight.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav import scenario as S
from jaxnav import sim
from jaxnav.studies import montecarlo
from jaxnav.studies.setup import closed_loop_setup

A_M, F = 6378137.0, 1.0 / 298.257223563  # WGS-84 semi-major axis and flattening (NIMA TR8350.2, Table 3.1)
STD = dict(position_std_m=(40.0, 25.0, 10.0), attitude_std_deg=(2.0, 1.0, 3.0), speed_std_mps=4.0)
N_DRAWS = 4000


def _ecef(lat, lon, h):
    e2 = F * (2.0 - F)
    n = A_M / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - e2) + h) * np.sin(lat)], axis=-1)  # fmt: skip


def _ned_offset(lat0, lon0, h0, lat, lon, h):
    d = _ecef(lat, lon, h) - _ecef(lat0, lon0, h0)
    sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
    R = np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])  # ECEF → NED
    return d @ R.T


def _euler(C):
    """(roll, pitch, yaw) of body-to-NED DCMs, 3-2-1 (NumPy)."""
    return np.stack([np.arctan2(C[..., 2, 1], C[..., 2, 2]), -np.arcsin(C[..., 2, 0]),
                     np.arctan2(C[..., 1, 0], C[..., 0, 0])], axis=-1)  # fmt: skip


@pytest.fixture(scope="module")
def scenario():
    sc = S.load_example("simple_ins")
    return S.validate_scenario(dataclasses.replace(sc, dispersions=S.DispersionConfig(**STD)))


@pytest.fixture(scope="module")
def draws(scenario):
    init = closed_loop_setup(scenario).init
    key = jax.random.key(int(scenario.montecarlo.seed))
    f = jax.jit(jax.vmap(lambda i: sim.disperse_initial(init, key, i)))
    return init, key, f(jnp.arange(N_DRAWS, dtype=jnp.int32))


def test_the_offsets_have_the_requested_spread(draws):
    init, _, d = draws
    nav0, nav = init.nav, d.nav
    ned = _ned_offset(float(nav0.lat_rad), float(nav0.lon_rad), float(nav0.alt_m), np.asarray(nav.lat_rad),
                      np.asarray(nav.lon_rad), np.asarray(nav.alt_m))  # fmt: skip
    ang = _euler(np.asarray(nav.C_bl)) - _euler(np.asarray(nav0.C_bl))[None]
    ang[:, 2] = (ang[:, 2] + np.pi) % (2 * np.pi) - np.pi
    speed = np.linalg.norm(np.asarray(d.aircraft.vel_b_mps), axis=-1) - float(np.linalg.norm(init.aircraft.vel_b_mps))
    x = np.column_stack([ned, np.degrees(ang), speed])
    want = np.array([*STD["position_std_m"], *STD["attitude_std_deg"], STD["speed_std_mps"]])
    # a normal sample of n: mean within 4σ/√n, std within 4σ/√(2n); the components uncorrelated (|ρ| < 4/√n)
    n = x.shape[0]
    assert np.all(np.abs(x.mean(axis=0)) < 4.0 * want / math.sqrt(n)), x.mean(axis=0)
    np.testing.assert_allclose(x.std(axis=0, ddof=1), want, rtol=4.0 / math.sqrt(2 * n))
    rho = np.corrcoef(x.T)
    assert np.max(np.abs(rho - np.eye(7))) < 4.0 / math.sqrt(n)
    # every draw's start is consistent: v_NED = C_bl v_b, the body velocity keeps its direction
    v_ned = np.einsum("nij,nj->ni", np.asarray(nav.C_bl), np.asarray(d.aircraft.vel_b_mps))
    np.testing.assert_allclose(np.asarray(nav.vel_ned_mps), v_ned, rtol=0, atol=1e-9)
    u = np.asarray(d.aircraft.vel_b_mps) / np.linalg.norm(np.asarray(d.aircraft.vel_b_mps), axis=-1, keepdims=True)
    u0 = np.asarray(init.aircraft.vel_b_mps) / float(np.linalg.norm(init.aircraft.vel_b_mps))
    np.testing.assert_allclose(u, np.broadcast_to(u0, u.shape), rtol=0, atol=1e-12)
    # the rest of the aircraft state is the nominal (trim) one
    np.testing.assert_array_equal(np.asarray(d.aircraft.omega_b_radps[17]), np.asarray(init.aircraft.omega_b_radps))
    np.testing.assert_array_equal(np.asarray(d.aircraft.power_pct[17]), np.asarray(init.aircraft.power_pct))


def test_a_draws_start_depends_on_the_seed_and_its_index_only(draws):
    init, key, d = draws
    from jaxnav import streams

    # the draw: z_i = normal(fold_in(fold_in(key, i), DRAW_DISPERSION)), the same bits in any batch
    z = lambda i: jax.random.normal(streams.fan_out(key, i).dispersion, (7,), dtype=jnp.float64)  # noqa: E731
    many = jax.jit(jax.vmap(z))(jnp.arange(N_DRAWS, dtype=jnp.int32))
    for i in (0, 7, N_DRAWS - 1):
        np.testing.assert_array_equal(np.asarray(jax.jit(z)(i)), np.asarray(many[i]))
        # the start made from it: the same numbers, to the last bits (another batch may round differently)
        one = sim.disperse_initial(init, key, i)
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(d)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=4e-16, atol=1e-15)
    other = sim.disperse_initial(init, jax.random.key(1), 7)
    assert float(other.nav.lat_rad) != float(d.nav.lat_rad[7])


def test_no_section_no_dispersion_and_a_dispersed_study_flies_every_draw(scenario):
    plain = S.load_example("simple_ins")
    init = closed_loop_setup(plain).init
    assert init.dispersion_std is None and sim.disperse_initial(init, jax.random.key(0), 3) is init
    assert "dispersed" in montecarlo.per_draw_truth_reason(scenario)
    assert montecarlo.identical_draws_reason(scenario) is None  # the thesis preset's errors are fixed, the starts vary
    assert montecarlo.identical_draws_reason(plain) is not None
    zero = dataclasses.replace(scenario, dispersions=S.DispersionConfig())
    assert montecarlo.identical_draws_reason(zero) is not None  # all zero: nothing differs
    assert "dispersed" in montecarlo.per_draw_truth_reason(zero)  # the program still draws the start
    setup = closed_loop_setup(scenario)
    with pytest.raises(ValueError, match="dispersion_std"):
        sim.fly_truth(setup.config, setup.params, setup.init, n_log=1, decimate=1)


def test_bad_dispersions_are_one_line_per_field(scenario):
    d = S.scenario_to_dict(scenario)
    d["dispersions"] = {"position_std_m": [1.0, -2.0, 3.0], "attitude_std_deg": 45.0, "speed": 1.0}
    with pytest.raises(S.ScenarioError) as exc:
        S.scenario_from_dict(d)
    text = str(exc.value)
    assert "dispersions.position_std_m[1]: got -2.0; allowed: a number in [0, 10000] m" in text
    assert "dispersions.attitude_std_deg: got 45.0; allowed: a number in [0, 30] deg" in text
    assert "dispersions.speed" in text


def test_a_dispersed_flight_starts_where_its_draw_says(scenario):
    setup = closed_loop_setup(scenario)
    key = jax.random.key(int(scenario.montecarlo.seed))
    for i in (0, 1):
        res = sim.run(setup, max_time_s=2.0, decimate=20, key=key, draw_index=i)
        start = sim.disperse_initial(setup.init, key, i)
        assert float(res.log.lat_rad[0]) == float(start.nav.lat_rad)
        assert float(res.log.alt_m[0]) == float(start.nav.alt_m)
        assert bool(res.health.active) and not bool(res.health.crashed) and not bool(res.health.nonfinite)
        # the external INS starts at the dispersed truth (its error is the drawn initial error, here zero)
        np.testing.assert_allclose(np.asarray(res.log.ins_pos_err_ned_m[0]), 0.0, atol=1e-6)
