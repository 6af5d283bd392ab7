"""The truth flown once (jaxnav.sim.fly_truth + simulate_sensors) against every draw flying the whole loop.

In a sensor-error study flying on the true navigation states no draw can
change the truth, so a study flies it once and runs only the draws' sensor
chains along it. The reference is the full per-draw closed loop
(jaxnav.sim.simulate): the same operations in another compiled program, so
the two agree to rounding — checked over a 600 s flight — and give the
same failed-draw report.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav import scenario as S
from jaxnav import sim
from jaxnav.studies import montecarlo as mc
from jaxnav.studies.setup import closed_loop_setup


def _scenario(**subsystems):
    d = S.scenario_to_dict(S.load_example("simple_ins"))
    d["name"] = "shared_truth"
    d["sensors"]["imu"] = {"preset": "tactical"}
    d["initial_ins_errors"] = {
        "position_m": {"mean": [0.0, 0.0, 0.0], "std": [5.0, 5.0, 2.0]},
        "velocity_mps": {"mean": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.05]},
        "attitude_deg": {"mean": [0.0, 0.0, 0.0], "std": [0.01, 0.01, 0.05]},
    }
    d["montecarlo"]["seed"] = 5
    d["simulation"]["subsystems"].update(subsystems)
    return S.scenario_from_dict(d)


SCENARIO = _scenario()


@pytest.mark.slow
def test_a_600_s_study_with_the_truth_shared_equals_every_draw_flying_it(tmp_path):
    """RMS, mean, std, finals and flags of a 600 s study: shared truth vs per-draw loop to rounding.

    The two truths are the same steps compiled in two programs (one
    trajectory, and a batch of draws), which round differently in the last
    bits; the INS errors (≈ 1.5 km after 600 s with this tactical IMU) then
    differ by a few 1e-12 of their size (measured: 1.7e-9 m on an RMS of 1537 m,
    6.9e-9 m on a draw's final error of 2.3 km); the bound is 1e-11 of each
    variable's largest RMS.
    """
    kw = dict(max_time_s=600.0, decimate=100, lanes=4, progress=False)
    shared = mc.run_study(SCENARIO, 4, str(tmp_path / "shared"), truth="shared", **kw)
    full = mc.run_study(SCENARIO, 4, str(tmp_path / "full"), truth="per_draw", **kw)
    assert shared.truth_note.startswith("shared") and full.truth_note.startswith("per draw")
    np.testing.assert_array_equal(shared.time_s, full.time_s)
    assert shared.time_s[-1] == 600.0 and shared.n_used == full.n_used == 4
    for flag in mc.FAILURE_FLAGS + mc.NOTED_FLAGS:
        np.testing.assert_array_equal(shared.flags[flag], full.flags[flag])
    # the errors grow to tens of metres: the agreement is not that of two zeros
    assert float(np.max(shared.rms["ins_pos_err_ned_m"][-1])) > 10.0
    for name in shared.variables:
        scale = float(np.max(full.rms[name]))  # the variable's size over the flight
        for stat in ("rms", "mean", "std", "max_abs", "final"):
            a, b = getattr(shared, stat)[name], getattr(full, stat)[name]
            assert np.max(np.abs(a - b)) <= 1e-11 * scale, (stat, name, np.max(np.abs(a - b)), scale)


def test_a_short_study_gives_the_same_statistics_with_either_truth(tmp_path):
    """The default run's version of the 600 s check: 0.5 s flown in a program allocated for 0.8 s (rows skipped)."""
    kw = dict(max_time_s=0.5, decimate=10, lanes=4, progress=False, devices=jax.devices()[:1])
    assert mc.rows_bound(5) == 8  # 5 intervals flown, 3 skipped
    shared = mc.run_study(SCENARIO, 4, str(tmp_path / "shared"), truth="shared", **kw)
    full = mc.run_study(SCENARIO, 4, str(tmp_path / "full"), truth="per_draw", **kw)
    np.testing.assert_allclose(shared.time_s, np.arange(6) * 0.1, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(shared.time_s, full.time_s)
    for flag in mc.FAILURE_FLAGS + mc.NOTED_FLAGS:
        np.testing.assert_array_equal(shared.flags[flag], full.flags[flag])
    for name in shared.variables:
        scale = float(np.max(full.rms[name]))
        assert scale > 0.0
        for stat in ("rms", "mean", "std", "max_abs", "final"):
            a, b = getattr(shared, stat)[name], getattr(full, stat)[name]
            assert np.max(np.abs(a - b)) <= 1e-12 * scale, (stat, name, np.max(np.abs(a - b)), scale)


SETUP = closed_loop_setup(SCENARIO)
N_LOG, DECIMATE, N_DRAWS = 4, 50, 16  # one shape for the programs below (compiled once, reused with other numbers)


def _both(init, key):
    """(full loop of draws 0 … N−1, the truth flown once, the sensor chains along it) for ``init``."""
    cfg, params, idx = SETUP.config, SETUP.params, jnp.arange(N_DRAWS, dtype=jnp.int32)
    full = _FULL(params, init, key, idx)
    truth = sim.fly_truth_jit(cfg, params, init, n_log=N_LOG, decimate=DECIMATE)
    return full, truth, _CHAIN(params, init, truth, key, idx)


_FULL = jax.jit(jax.vmap(lambda p, i0, key, i: sim.simulate(SETUP.config, p, i0, key, i, n_log=N_LOG, decimate=DECIMATE),
                         in_axes=(None, None, None, 0)))  # fmt: skip
_CHAIN = jax.jit(jax.vmap(lambda p, i0, tr, key, i: sim.simulate_sensors(SETUP.config, p, i0, tr, key, i, n_log=N_LOG,
                                                                          decimate=DECIMATE),
                          in_axes=(None, None, None, None, 0)))  # fmt: skip


def _assert_same_flags(shared, full):
    """The flags equal; the minimum clearance (a height, computed along the truth) to rounding."""
    for f in sim.HealthFlags._fields:
        a, b = np.asarray(getattr(shared, f)), np.broadcast_to(np.asarray(getattr(full, f)), np.shape(getattr(full, f)))
        if f == "min_clearance_m":
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=f)
        else:
            np.testing.assert_array_equal(a, b, err_msg=f)


def test_every_logged_variable_of_a_draw_equals_the_full_loops():
    """Truth fields broadcast from the one flight, error fields per draw: each equals simulate's draw."""
    full, truth, run = _both(SETUP.init, jax.random.key(3))
    for name in sim.SimLog._fields:
        a = np.asarray(getattr(full.log, name), np.float64)
        b = np.broadcast_to(np.asarray(getattr(run.log, name), np.float64), a.shape)
        scale = max(1.0, float(np.max(np.abs(a))))
        assert np.max(np.abs(a - b)) <= 1e-12 * scale, (name, np.max(np.abs(a - b)))
    # the draws differ from each other (their own errors)
    assert np.all(np.ptp(np.asarray(run.log.ins_pos_err_ned_m[:, -1]), axis=0) > 0.0)
    assert truth.steps.f_b_mps2.shape == (N_LOG * DECIMATE, 3) and bool(np.all(truth.steps.active))
    _assert_same_flags(run.flags, sim.health_flags(full.health))


def test_draws_whose_external_ins_fails_are_flagged_as_in_the_full_loop():
    """An absurd accelerometer bias (σ = 1e8 m/s²) makes some draws' external INS go non-finite, not all."""
    sp = SETUP.init.imu_spec
    bias = sp.accel_bias_mps2._replace(std=jnp.array([1.0e8, 0.0, 0.0]))
    init = SETUP.init._replace(imu_spec=sp._replace(accel_bias_mps2=bias))
    full, _, run = _both(init, jax.random.key(1))
    bad = np.asarray(full.health.nonfinite)
    assert 0 < bad.sum() < N_DRAWS, bad
    _assert_same_flags(run.flags, sim.health_flags(full.health))
    np.testing.assert_array_equal(np.asarray(run.log.active), np.asarray(full.log.active))
    # the draws that stayed finite agree with the full loop
    good = ~bad
    np.testing.assert_allclose(np.asarray(run.log.ins_pos_err_ned_m)[good], np.asarray(full.log.ins_pos_err_ned_m)[good],
                               rtol=1e-12, atol=1e-12)  # fmt: skip


def test_auto_flies_the_truth_per_draw_when_a_draw_can_steer_it():
    plan = mc.study_plan(SCENARIO, 8, max_time_s=2.0)
    assert plan.truth == "shared"
    on_estimate = _scenario(fly_on_estimated_nav=True)
    plan = mc.study_plan(on_estimate, 8, max_time_s=2.0)
    assert plan.truth == "per_draw" and "fly_on_estimated_nav" in plan.truth_note
    assert mc.study_plan(SCENARIO, 8, max_time_s=2.0, truth="per_draw").truth == "per_draw"
    with pytest.raises(ValueError, match="truth = 'shared' is not possible because .*fly_on_estimated_nav"):
        mc.study_plan(on_estimate, 8, max_time_s=2.0, truth="shared")
    with pytest.raises(ValueError, match="truth must be one of auto, shared, per_draw; got 'once'"):
        mc.study_plan(SCENARIO, 8, max_time_s=2.0, truth="once")
    with pytest.raises(ValueError, match="fly_on_estimated_nav"):
        sim.truth_config(closed_loop_setup(on_estimate).config)


def test_a_folder_made_with_the_other_truth_is_refused(tmp_path):
    """The manifest records how the truth was flown: a resume with the other mode is an error, not a mix."""
    kw = dict(max_time_s=0.5, decimate=10, lanes=4, progress=False, devices=jax.devices()[:1])
    mc.run_study(SCENARIO, 4, str(tmp_path / "s"), truth="shared", **kw)
    with pytest.raises(ValueError, match="truth: 'shared' there, 'per_draw' now"):
        mc.run_study(SCENARIO, 4, str(tmp_path / "s"), truth="per_draw", **kw)


_COMPILES: list = []
_COUNTING = [False]


def _count_compiles(name, secs, **kwargs):
    if _COUNTING[0] and name == "/jax/core/compile/backend_compile_duration":
        _COMPILES.append(secs)


jax.monitoring.register_event_duration_secs_listener(_count_compiles)


def _relief(folder, offset_m):
    """A copy of the Jacksboro grid with its heights shifted by offset_m, as ``folder/relief.npz`` (same shape, same name)."""
    from jaxnav.math import terrain

    g = terrain.load_terrain("jacksboro")
    folder.mkdir()
    path = folder / "relief.npz"
    np.savez(path, elevation_m=np.asarray(g.elevation_m) + offset_m, lat0_deg=np.degrees(float(g.lat0_rad)),
             lon0_deg=np.degrees(float(g.lon0_rad)), dlat_deg=np.degrees(float(g.dlat_rad)),
             dlon_deg=np.degrees(float(g.dlon_rad)), terrain_type=np.asarray(g.terrain_type))  # fmt: skip
    return str(path)


def test_a_study_with_other_numbers_reuses_the_compiled_programs(tmp_path):
    """Numbers are arguments: no new compilation for other values of them.

    Changed between the two studies: the seed, the IMU σ's (another preset),
    a waypoint, the initial state, the initial INS error σ's, GCAS gains,
    the terrain heights (same grid shape) and the flight time (0.5 s → 0.8 s:
    5 → 8 logged intervals, inside one allocation of :func:`mc.rows_bound`).
    """
    kw = dict(decimate=10, lanes=4, progress=False, devices=jax.devices()[:1])
    d = S.scenario_to_dict(SCENARIO)
    d["terrain"] = {"name": _relief(tmp_path / "ta", 0.0)}
    first = mc.run_study(S.scenario_from_dict(d), 4, str(tmp_path / "a"), max_time_s=0.5, **kw)
    d["montecarlo"]["seed"] = 99
    d["sensors"]["imu"] = {"preset": "navigation"}
    d["route"][0]["lat_deg"] += 0.01
    d["initial"]["alt_m"] += 100.0
    d["initial_ins_errors"]["position_m"]["std"] = [1.0, 2.0, 3.0]
    d["gcas"]["threshold_m"] = 35.0
    d["gcas"]["nz_g"] = 7.5
    d["terrain"] = {"name": _relief(tmp_path / "tb", -30.0)}
    other = S.scenario_from_dict(d)
    assert mc.rows_bound(5) == mc.rows_bound(8)
    _COMPILES.clear()
    _COUNTING[0] = True
    try:
        second = mc.run_study(other, 4, str(tmp_path / "b"), max_time_s=0.8, **kw)
    finally:
        _COUNTING[0] = False
    assert _COMPILES == [], f"{len(_COMPILES)} programs compiled again for new numbers"
    # and the numbers did act
    assert not np.array_equal(first.final["ins_pos_err_ned_m"], second.final["ins_pos_err_ned_m"])
    np.testing.assert_allclose(first.time_s, np.arange(6) * 0.1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(second.time_s, np.arange(9) * 0.1, rtol=0, atol=1e-12)
    # the count sees a compilation when there is one
    _COUNTING[0] = True
    try:
        jax.jit(lambda x: x * 1.2345 + 0.5)(jnp.ones(3))
    finally:
        _COUNTING[0] = False
    assert len(_COMPILES) >= 1

