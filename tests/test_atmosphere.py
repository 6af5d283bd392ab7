"""Tests of jaxnav.math.atmosphere against the published U.S. Standard Atmosphere, 1976.

Reference: NOAA / NASA / USAF, "U.S. Standard Atmosphere, 1976", NOAA-S/T 76-1562
(USSA76). Expected values below are typed from its published tables, not
computed by jaxnav.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import atmosphere as atm

# USSA76 Table I (geometric altitude, metric units, pp. 50-68):
# (Z [m], T [K], p [Pa], rho [kg/m^3], a [m/s] or None where not typed here).
TABLE_I = [
    (-5000.0, 320.676, 1.7776e5, 1.9311, 358.99),
    (0.0, 288.150, 101325.0, 1.2250, 340.294),
    (1000.0, 281.651, 89876.3, 1.11166, 336.435),
    (2000.0, 275.154, 79501.4, 1.00655, 332.532),
    (3000.0, 268.659, 70121.2, 0.909254, 328.584),
    (4000.0, 262.166, 61660.4, 0.819347, 324.589),
    (5000.0, 255.676, 54048.3, 0.736429, 320.545),
    (6000.0, 249.187, 47217.6, 0.660111, 316.452),
    (7000.0, 242.700, 41105.3, 0.590018, 312.306),
    (8000.0, 236.215, 35651.6, 0.525786, 308.105),
    (9000.0, 229.733, 30800.7, 0.467063, 303.848),
    (10000.0, 223.252, 26499.9, 0.413510, 299.532),
    (11000.0, 216.774, 22699.9, 0.364801, 295.154),
    (12000.0, 216.650, 19399.4, 0.311937, 295.069),
    (13000.0, 216.650, 16579.6, 0.266595, 295.069),
    (15000.0, 216.650, 12111.8, 0.19476, 295.07),
    (20000.0, 216.650, 5529.3, 0.088910, 295.069),
    (25000.0, 221.552, 2549.2, 0.040084, 298.39),
    (30000.0, 226.509, 1197.0, 0.018410, None),
    (35000.0, 236.513, 574.59, 8.4634e-3, None),
    (40000.0, 250.350, 287.14, 3.9957e-3, 317.19),
    (45000.0, 264.164, 149.10, 1.9663e-3, None),
    (50000.0, 270.650, 79.779, 1.0269e-3, 329.80),
]

# USSA76 Table 4 (reference levels of the layered temperature profile), with the
# pressures and densities the Standard gives at those geopotential altitudes:
# (H_b [m'], lapse rate above [K/km'], T_b [K], p_b [Pa], rho_b [kg/m^3]).
LAYER_BASES = [
    (0.0, -6.5, 288.15, 101325.0, 1.2250),
    (11000.0, 0.0, 216.65, 22632.06, 0.36392),
    (20000.0, 1.0, 216.65, 5474.889, 0.088035),
    (32000.0, 2.8, 228.65, 868.0187, 0.013225),
    (47000.0, 0.0, 270.65, 110.9063, 1.4275e-3),
    (51000.0, -2.8, 270.65, 66.93887, 8.6160e-4),
    (71000.0, -2.0, 214.65, 3.956420, 6.4211e-5),
]

G0 = 9.80665  # USSA76 standard sea-level gravity (m/s^2)
R0 = 6356766.0  # USSA76 effective earth radius for geopotential (m), eq. 19


def gravity_inverse_square(z_m):
    """USSA76 inverse-square gravity: g(Z) = g0 (r0 / (r0 + Z))^2."""
    return G0 * (R0 / (R0 + z_m)) ** 2


_state_jit = jax.jit(atm.standard_atmosphere)


def _table_columns():
    z = np.array([row[0] for row in TABLE_I])
    return z, _state_jit(jnp.asarray(z))


def test_temperature_matches_ussa76_table_i_to_printed_digit():
    z, state = _table_columns()
    expected = np.array([row[1] for row in TABLE_I])
    # Table I prints T to 0.001 K: this checks the geometric/geopotential conversion.
    np.testing.assert_allclose(np.asarray(state.temperature_K), expected, rtol=0.0, atol=1.0e-3)


@pytest.mark.parametrize(("column", "field"), [(2, "pressure_Pa"), (3, "density_kgpm3")])
def test_pressure_and_density_within_0p1_percent_of_ussa76_table_i(column, field):
    z, state = _table_columns()
    expected = np.array([row[column] for row in TABLE_I])
    got = np.asarray(getattr(state, field))
    np.testing.assert_allclose(got, expected, rtol=1.0e-3)
    # The table's 5-6 significant digits are in fact met far more tightly.
    np.testing.assert_allclose(got, expected, rtol=1.5e-4)


def test_speed_of_sound_within_0p1_percent_of_ussa76_table_i():
    rows = [row for row in TABLE_I if row[4] is not None]
    z = jnp.asarray([row[0] for row in rows])
    got = np.asarray(jax.jit(atm.speed_of_sound_mps)(z))
    expected = np.array([row[4] for row in rows])
    np.testing.assert_allclose(got, expected, rtol=1.0e-3)
    np.testing.assert_allclose(got, expected, rtol=2.0e-5)


def test_layer_bases_match_ussa76_table_4():
    h_b = jnp.asarray([row[0] for row in LAYER_BASES])
    state = _state_jit(atm.geometric_altitude_m(h_b))
    np.testing.assert_allclose(state.temperature_K, [r[2] for r in LAYER_BASES], atol=1e-9)
    np.testing.assert_allclose(state.pressure_Pa, [r[3] for r in LAYER_BASES], rtol=2e-7)
    np.testing.assert_allclose(state.density_kgpm3, [r[4] for r in LAYER_BASES], rtol=1e-4)


def test_top_of_layered_model_at_86_km_matches_ussa76():
    # USSA76 Table I at Z = 86 km (H = 84.852 km'): p = 3.7338e-1 Pa,
    # rho = 6.958e-6 kg/m^3, a = 274.10 m/s, kinetic T = 186.87 K.
    state = atm.standard_atmosphere(86000.0)
    np.testing.assert_allclose(state.pressure_Pa, 0.37338, rtol=1e-4)
    np.testing.assert_allclose(state.density_kgpm3, 6.958e-6, rtol=1e-3)
    np.testing.assert_allclose(state.speed_of_sound_mps, 274.10, rtol=1e-4)
    # Kinetic T = molecular-scale T_M x (USSA76: M/M0 = 0.9995788 at 86 km),
    # printed to 0.01 K.
    np.testing.assert_allclose(state.temperature_K * 0.9995788, 186.87, rtol=0.0, atol=0.005)


def test_temperature_gradient_equals_layer_lapse_rate():
    # dT/dZ = L_b dH/dZ = L_b (r0 / (r0 + Z))^2 inside each layer (USSA76 eqs. 19, 23).
    mids = [0.5 * (a[0] + b[0]) for a, b in zip(LAYER_BASES[:-1], LAYER_BASES[1:])]
    z_mid = atm.geometric_altitude_m(jnp.asarray(mids))
    slope = jax.vmap(jax.grad(atm.temperature_K))(z_mid)
    lapse_per_m = np.array([row[1] for row in LAYER_BASES[:-1]]) * 1e-3
    expected = lapse_per_m * (R0 / (R0 + np.asarray(z_mid))) ** 2
    np.testing.assert_allclose(slope, expected, rtol=1e-12, atol=1e-15)


def test_quantities_continuous_across_layer_boundaries():
    h_b = np.array([row[0] for row in LAYER_BASES[1:]] + [84852.0])
    below = _state_jit(atm.geometric_altitude_m(jnp.asarray(h_b - 1e-6)))
    above = _state_jit(atm.geometric_altitude_m(jnp.asarray(h_b + 1e-6)))
    for field in atm.Atmosphere._fields:
        np.testing.assert_allclose(
            getattr(below, field), getattr(above, field), rtol=1e-9, err_msg=field
        )


def test_hydrostatic_equilibrium_dp_dz_equals_minus_rho_g_by_autodiff():
    # Hydrostatic equation dp/dZ = -rho g(Z), with inverse-square gravity, which the
    # Standard's layer formulas integrate exactly.
    z = jnp.concatenate(
        [
            jnp.linspace(-1000.0, 85000.0, 173),
            atm.geometric_altitude_m(jnp.array([11000.0, 20000.0])),
        ]
    )
    dp_dz = jax.jit(jax.vmap(jax.grad(atm.pressure_Pa)))(z)
    expected = -atm.density_kgpm3(z) * gravity_inverse_square(z)
    np.testing.assert_allclose(dp_dz, expected, rtol=1e-10)


def test_density_gradient_matches_central_finite_differences():
    # Points well inside the layers (a 1 m step never crosses a boundary).
    z = jnp.array([-800.0, 500.0, 5500.0, 10500.0, 15000.0, 25000.0, 40000.0, 49000.0, 60000.0])
    grad = jax.vmap(jax.grad(atm.density_kgpm3))(z)
    step = 1.0
    fd = (atm.density_kgpm3(z + step) - atm.density_kgpm3(z - step)) / (2.0 * step)
    np.testing.assert_allclose(grad, fd, rtol=1e-7)


def test_pressure_altitude_inverts_pressure():
    z = jnp.linspace(-1000.0, 84000.0, 400)
    z_back = jax.jit(lambda z: atm.pressure_altitude_m(atm.pressure_Pa(z)))(z)
    np.testing.assert_allclose(z_back, z, rtol=0.0, atol=1e-6)
    p = jnp.geomspace(1.0, 110000.0, 300)
    np.testing.assert_allclose(atm.pressure_Pa(atm.pressure_altitude_m(p)), p, rtol=1e-11)


def test_pressure_altitude_of_table_i_pressures_gives_table_altitudes():
    # Inverting the Standard's printed pressures lands on its altitudes within
    # what their 5-6 printed digits allow (about 1 m).
    z = np.array([row[0] for row in TABLE_I])
    p = jnp.asarray([row[2] for row in TABLE_I])
    np.testing.assert_allclose(atm.pressure_altitude_m(p), z, rtol=0.0, atol=1.0)


def test_pressure_altitude_gradient_is_reciprocal_of_dp_dz():
    z = jnp.array([100.0, 9000.0, 15000.0, 22000.0, 35000.0, 48000.0, 60000.0, 80000.0])
    p = atm.pressure_Pa(z)
    dz_dp = jax.vmap(jax.grad(atm.pressure_altitude_m))(p)
    dp_dz = jax.vmap(jax.grad(atm.pressure_Pa))(z)
    np.testing.assert_allclose(dz_dp * dp_dz, 1.0, rtol=1e-9)


def test_gradients_finite_everywhere_including_boundaries_and_extensions():
    h_b = np.array([row[0] for row in LAYER_BASES] + [84852.0])
    z = jnp.concatenate(
        [atm.geometric_altitude_m(jnp.asarray(h_b)), jnp.array([-5000.0, 120e3, 500e3])]
    )
    for fun in (atm.temperature_K, atm.pressure_Pa, atm.density_kgpm3, atm.speed_of_sound_mps):
        g = jax.vmap(jax.grad(fun))(z)
        assert np.all(np.isfinite(g)), fun.__name__
    p = atm.pressure_Pa(z)
    g = jax.vmap(jax.grad(atm.pressure_altitude_m))(p)
    assert np.all(np.isfinite(g))


def test_above_86_km_isothermal_continuation_is_finite_and_decreasing():
    z = jnp.array([86000.0, 90000.0, 120000.0, 300000.0])
    state = atm.standard_atmosphere(z)
    np.testing.assert_allclose(state.temperature_K, 186.946, rtol=1e-12)
    assert np.all(np.diff(np.asarray(state.pressure_Pa)) < 0.0)
    assert np.all(np.asarray(state.density_kgpm3) > 0.0)
    # Isothermal: p(Z2)/p(Z1) = exp(-g0 M0 (H2 - H1) / (R* T)).
    h = atm.geopotential_altitude_m(z)
    ratio = np.exp(-G0 * 0.0289644 * (h[1] - h[0]) / (8.31432 * 186.946))
    np.testing.assert_allclose(state.pressure_Pa[1] / state.pressure_Pa[0], ratio, rtol=1e-12)


def test_standard_atmosphere_fields_equal_single_quantity_functions():
    z = jnp.array([[-300.0, 7000.0], [18000.0, 42000.0]])
    state = atm.standard_atmosphere(z)
    assert state.pressure_Pa.shape == (2, 2)
    np.testing.assert_array_equal(state.temperature_K, atm.temperature_K(z))
    np.testing.assert_array_equal(state.pressure_Pa, atm.pressure_Pa(z))
    np.testing.assert_allclose(state.density_kgpm3, atm.density_kgpm3(z), rtol=1e-15)
    np.testing.assert_allclose(state.speed_of_sound_mps, atm.speed_of_sound_mps(z), rtol=1e-15)


def test_vmap_and_jit_equal_elementwise_eager_calls():
    z = np.array([-900.0, 3000.0, 11000.0, 19000.0, 33000.0, 47500.0])
    batched = jax.vmap(atm.standard_atmosphere)(jnp.asarray(z))
    jitted = _state_jit(jnp.asarray(z))
    for k, zk in enumerate(z):
        single = atm.standard_atmosphere(float(zk))
        for field in atm.Atmosphere._fields:
            want = getattr(single, field)
            np.testing.assert_allclose(getattr(batched, field)[k], want, rtol=1e-14)
            np.testing.assert_allclose(getattr(jitted, field)[k], want, rtol=1e-14)


def test_dtype_follows_input_float32_and_integers_give_float64():
    state32 = atm.standard_atmosphere(jnp.array([1000.0, 15000.0], dtype=jnp.float32))
    for field in atm.Atmosphere._fields:
        assert getattr(state32, field).dtype == jnp.float32, field
    np.testing.assert_allclose(state32.pressure_Pa, [89876.3, 12111.8], rtol=1e-4)
    assert atm.pressure_Pa(0).dtype == jnp.float64
    assert float(atm.pressure_Pa(0)) == 101325.0
    assert atm.pressure_altitude_m(jnp.array([101325.0])).dtype == jnp.float64
