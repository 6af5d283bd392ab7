"""The tightly coupled filter chosen in a scenario (``[gps] coupling = "tight"``): on the shipped ``ins_dgps_fusion``
flight the tight and the loose filter are both consistent over 200 draws of the same INS errors, with the antenna
lever arm and the latency of the scenario modelled (and ignoring them is detected)."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxnav import scenario as S
from jaxnav.estimation import ins_gps as ig
from jaxnav.estimation import tight as tt
from jaxnav.studies import fusion

N_DRAWS = 200
FUS_AX = ig.FusionData(None, 0, 0, 0, 0, 0)
AX = tt.TightData(FUS_AX, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


@pytest.fixture(scope="module")
def tight_study():
    scn = S.load_example("ins_dgps_fusion")
    gps_cfg = dataclasses.replace(scn.gps, coupling="tight", lever_arm_b_m=(2.0, 0.5, -1.0), latency_s=0.1)
    ts = fusion.setup_from_scenario(dataclasses.replace(scn, gps=gps_cfg), max_time_s=120.0)
    d = tt.simulate_tight_draws(ts.trajectory, ts.spec, jax.random.key(7), N_DRAWS, ts.samples_per_epoch, ts.almanac,
                                ts.t0_gps_s)
    return ts, d


def _consistent(truth, res, n_states, min_inside=0.85, tol=0.05):
    ne = np.asarray(ig.nees(truth, res.x, res.P))
    lo, hi = ig.chi2_bounds(n_states * N_DRAWS, N_DRAWS)
    inside = np.mean((ne.mean(0) > lo) & (ne.mean(0) < hi))
    nis = float(np.sum(res.nis) / np.sum(res.dof))
    assert inside >= min_inside and abs(ne.mean() / n_states - 1.0) < tol and abs(nis - 1.0) < 0.02, \
        (inside, ne.mean() / n_states, nis)


def test_scenario_settings_reach_the_tight_study(tight_study):
    ts, d = tight_study
    assert isinstance(ts, fusion.TightSetup)
    assert float(ts.spec.range_sigma_m) == 2.0 and float(ts.spec.mask_rad) == pytest.approx(np.radians(10.0))
    np.testing.assert_array_equal(ts.spec.lever_arm_b_m, [2.0, 0.5, -1.0])
    assert float(ts.noise.latency_s) == 0.1 and ts.t0_gps_s == 409104.0
    # the body rates relative to L derived from the held gyro samples equal the attitude's own change over each
    # interval: C_bl(t_j)ᵀ C_bl(t_{j+1}) ≈ I + [ω dt ×]
    C = np.asarray(ts.trajectory.nav.C_bl)
    dt = float(ts.trajectory.t_s[1] - ts.trajectory.t_s[0])
    W = np.einsum("kji,kjl->kil", C[:-1], C[1:])
    w_fd = np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], -1) / (2.0 * dt)
    w = np.asarray(ts.trajectory.omega_lb_b_radps)[:-1]
    np.testing.assert_allclose(w, w_fd, atol=2e-4 * max(1.0, np.abs(w_fd).max()))
    assert np.abs(w_fd).max() > 0.02  # the flight manoeuvres


def test_tight_and_loose_both_consistent_on_the_shipped_fusion_scenario(tight_study):
    """120 s of the shipped flight (9 satellites over the 10° mask at every epoch), 200 draws: the tight filter with
    the scenario's lever arm (2, 0.5, −1) m and 100 ms latency modelled, and the loose 22-state filter on the DGPS
    fixes of the same draws, both with NEES inside the 95 % χ² band at ≥ 85 % of the epochs (measured 89 % and
    100 %), pooled NEES within 5 % and NIS within 2 % of their dof; the tight filter ignoring them leaves its band."""
    ts, d = tight_study
    assert int(np.asarray(d.tracked).sum(-1).min()) >= 5
    run = jax.jit(jax.vmap(tt.run_tight_filter, in_axes=(AX, None)))
    _consistent(d.truth_state, run(d, ts.noise), tt.N_STATES)
    loose_noise = ig.true_noise(ts.spec.fusion)
    lres = jax.jit(jax.vmap(lambda x: ig.run_ins_gps_filter(x, loose_noise), in_axes=(FUS_AX,)))(d.fusion)
    _consistent(d.fusion.truth_state, lres, 22)
    ign = run(d, ts.noise._replace(lever_arm_b_m=None, latency_s=None))
    assert float(np.mean(ig.nees(d.truth_state, ign.x, ign.P))) > 10.0 * tt.N_STATES


def test_scenario_dropouts_and_fault_reach_the_draws():
    """``dropout_probability``, ``dropout_mean_s`` and a ``fault_prn`` step: each draw has its own dropouts at the
    configured rate, the faulted satellite's pseudorange carries the step from ``fault_start_s`` on (the same draws
    without the fault differ by exactly that), an unknown PRN is refused by name, and draw i depends on (key, i)."""
    scn = S.load_example("ins_dgps_fusion")
    gps_cfg = dataclasses.replace(scn.gps, coupling="tight", dropout_probability=0.05, dropout_mean_s=4.0,
                                  fault_prn=int(np.asarray(gps_almanac().prn)[3]), fault_start_s=20.0,
                                  fault_step_m=20.0)
    ts = fusion.setup_from_scenario(dataclasses.replace(scn, gps=gps_cfg), max_time_s=40.0)
    assert ts.dropout == (0.05, 4.0) and ts.fault[0] == 3
    d = fusion.simulate_tight_study(ts, jax.random.key(1), 20)
    clean = fusion.simulate_tight_study(ts._replace(fault=None, dropout=None), jax.random.key(1), 20)
    lost = np.asarray(clean.visible) & ~np.asarray(d.tracked)
    pi = 0.05 / (0.05 + 0.25)
    assert abs(lost.sum() / np.asarray(clean.visible).sum() - pi) < 0.05
    assert len({tuple(x.sum(-1)) for x in np.asarray(d.tracked)}) == 20
    t = np.asarray(d.fusion.t_s[1:])
    diff = np.asarray(d.rho_m) - np.asarray(clean.rho_m)
    np.testing.assert_array_equal(diff[:, t >= 20.0, 3], 20.0)
    diff[:, t >= 20.0, 3] = 0.0
    np.testing.assert_array_equal(diff, 0.0)
    one = fusion.simulate_tight_study(ts, jax.random.key(1), 1, draw_offset=7)
    np.testing.assert_array_equal(np.asarray(one.tracked[0]), np.asarray(d.tracked[7]))
    missing = sorted(set(range(1, 33)) - set(np.asarray(gps_almanac().prn).tolist()))  # the shipped almanac: PRN 24
    assert missing
    bad = dataclasses.replace(gps_cfg, fault_prn=missing[0])
    with pytest.raises(ValueError, match="gps.fault_prn"):
        fusion.setup_from_scenario(dataclasses.replace(scn, gps=bad), max_time_s=40.0)


def gps_almanac():
    from jaxnav.nav import gps

    return gps.default_almanac()
