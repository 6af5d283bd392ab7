"""Tests of the barometric altimeter error model (jaxnav.nav.baro)."""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxnav import scenario
from jaxnav.nav import baro
from jaxnav.nav.imu import MeanStd

M = 4000


def test_zero_errors_reproduce_true_altitude():
    e = baro.draw_baro_errors(jax.random.key(0), baro.BaroErrorSpec.zeros())
    h = jnp.array([-400.0, 0.0, 1234.5, 11000.0, 15000.0, 19500.0])
    meas = jax.vmap(lambda x: baro.baro_measure(x, e, jax.random.key(1), 7))(h)
    np.testing.assert_allclose(np.asarray(meas), np.asarray(h), rtol=0, atol=1e-8)


def test_pressure_bias_matches_hydrostatic_altitude_sensitivity():
    # dh/dp = −1/(ρ g) near sea level (USSA76: ρ0 = 1.225 kg/m³, g0 = 9.80665):
    # +1 hPa of pressure reads ≈ 8.32 m lower
    spec = baro.BaroErrorSpec(MeanStd(100.0, 0.0), MeanStd(0.0, 0.0), MeanStd(0.0, 0.0), 0.0)
    e = baro.draw_baro_errors(jax.random.key(0), spec)
    dh = float(baro.baro_measure(0.0, e, jax.random.key(1), 0))
    assert dh == pytest.approx(-100.0 / (1.225 * 9.80665), rel=2e-3)


def test_scale_and_bias_and_noise_statistics():
    spec = baro.BaroErrorSpec(MeanStd(0.0, 0.0), MeanStd(1e-3, 2e-3), MeanStd(5.0, 3.0), 1.5)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(8), i))(jnp.arange(M))
    draws = jax.vmap(lambda k: baro.draw_baro_errors(k, spec))(keys)
    lo, hi = scipy.stats.chi2.ppf([1e-4, 1 - 1e-4], M - 1) / (M - 1)
    for name, mean, std in (("scale_factor", 1e-3, 2e-3), ("alt_bias_m", 5.0, 3.0)):
        x = np.asarray(getattr(draws, name))
        assert abs(x.mean() - mean) < 4.5 * std / np.sqrt(M)
        assert lo < x.var(ddof=1) / std**2 < hi
    # with a fixed draw, the spread over samples k is the white noise σ_n
    e = baro.draw_baro_errors(jax.random.key(0), spec)
    h_true = 3000.0
    meas = np.asarray(jax.jit(jax.vmap(lambda k: baro.baro_measure(h_true, e, jax.random.key(2), k)))(jnp.arange(M)))
    expected_mean = (1.0 + float(e.scale_factor)) * h_true + float(e.alt_bias_m)
    assert abs(meas.mean() - expected_mean) < 4.5 * 1.5 / np.sqrt(M)
    assert lo < meas.var(ddof=1) / 1.5**2 < hi


def test_noise_is_independent_of_batch_and_order():
    spec = baro.BaroErrorSpec(MeanStd(0.0, 0.0), MeanStd(0.0, 0.0), MeanStd(0.0, 0.0), 2.0)
    e = baro.draw_baro_errors(jax.random.key(0), spec)

    def traj(i, ks):
        key = jax.random.fold_in(jax.random.key(99), i)
        return jax.vmap(lambda k: baro.baro_measure(1000.0, e, key, k))(ks)

    f = jax.jit(jax.vmap(traj, in_axes=(0, None)))
    ks = jnp.arange(6)
    full = np.asarray(f(jnp.arange(64), ks))
    np.testing.assert_array_equal(np.asarray(f(jnp.arange(7) + 30, ks)), full[30:37])
    np.testing.assert_array_equal(np.asarray(f(jnp.array([5]), ks[::-1])), full[5:6, ::-1])


def test_gradient_wrt_bias_std_is_the_draw():
    key = jax.random.key(4)

    def meas(std):
        spec = baro.BaroErrorSpec(MeanStd(0.0, 0.0), MeanStd(0.0, 0.0), MeanStd(1.0, std), 0.0)
        return baro.baro_measure(500.0, baro.draw_baro_errors(key, spec), jax.random.key(0), 0)

    z = baro.draw_baro_errors(key, baro.BaroErrorSpec(MeanStd(0.0, 0.0), MeanStd(0.0, 0.0), MeanStd(0.0, 1.0), 0.0)).alt_bias_m
    assert float(jax.grad(meas)(2.0)) == pytest.approx(float(z), rel=1e-12)


def test_non_scalar_altitude_raises():
    e = baro.draw_baro_errors(jax.random.key(0), baro.BaroErrorSpec.zeros())
    with pytest.raises(ValueError, match="alt_true_m"):
        baro.baro_measure(jnp.zeros(2), e, jax.random.key(0), 0)


# (kernel name, file name, file unit, SI per file unit, drawn, limit) as jaxnav has always read them
BARO_SCHEMA = (
    ("pressure_bias_Pa", "pressure_bias_Pa", "Pa", 1.0, True, 5000.0),
    ("scale_factor", "scale_factor_ppm", "ppm", 1e-6, True, 2e5),
    ("alt_bias_m", "alt_bias_m", "m", 1.0, True, 1000.0),
    ("noise_std_m", "noise_std_m", "m", 1.0, False, 1000.0),
)


def test_baro_spec_and_config_fields_are_the_table_in_the_published_order():
    assert tuple(f.name for f in baro.BARO_ERROR_FIELDS) == tuple(r[0] for r in BARO_SCHEMA) == baro.BaroErrorSpec._fields
    assert tuple(f.name for f in dataclasses.fields(scenario.BaroConfig)) == tuple(r[1] for r in BARO_SCHEMA)
    assert set(baro.BaroErrors._fields) == set(baro.BaroErrorSpec._fields)
    for (_, _, unit, to_si, drawn, hi), f in zip(BARO_SCHEMA, baro.BARO_ERROR_FIELDS):
        assert (f.file_unit, f.to_si, f.drawn, f.hi) == (unit, to_si, drawn, hi)
        assert f"{f.name}: " in baro.BaroErrorSpec.__doc__ and f"{f.file_name}: " in scenario.BaroConfig.__doc__
    assert scenario.BaroConfig() == scenario.BaroConfig(scenario.MeanStd1(), scenario.MeanStd1(), scenario.MeanStd1(), 0.0)


@pytest.mark.parametrize("row", BARO_SCHEMA, ids=[r[1] for r in BARO_SCHEMA])
def test_scenario_baro_field_converts_and_names_field_value_and_range_outside(row):
    name, file_name, unit, to_si, drawn, hi = row
    base = scenario.scenario_to_dict(scenario.load_example("simple_ins"))

    def load(value):
        d = copy.deepcopy(base)
        d["sensors"]["baro"] = {file_name: value}
        return scenario.scenario_from_dict(d)

    spec = load({"mean": -hi, "std": hi} if drawn else hi).baro_spec()
    got = getattr(spec, name)
    if drawn:
        assert (float(got.mean), float(got.std)) == (-hi * to_si, hi * to_si)
    else:
        assert float(got) == hi * to_si
    with pytest.raises(scenario.ScenarioError) as info:
        load({"mean": hi * 1.01} if drawn else hi * 1.01)
    text = str(info.value)
    assert (f"sensors.baro.{file_name}.mean" if drawn else f"sensors.baro.{file_name}") in text
    assert f"{hi:g}] {unit}" in text, text
