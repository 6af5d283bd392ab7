"""Consistency of the 22-state INS/DGPS filter on the fusion scenario: NEES and NIS over many draws.

Setup: the shipped ``ins_dgps_fusion`` scenario (thesis App. B §6.4) flown
once for ``--time`` seconds; ``--draws`` Monte Carlo draws of its INS errors,
1 Hz DGPS and barometer (:func:`jaxnav.estimation.ins_gps.simulate_fusion_draws`),
each filtered by the square-root filter with the true noise parameters.

Consistency test (Bar-Shalom, Li & Kirubarajan 2001, §5.4.2): at every epoch
the NEES averaged over N draws, N ε̄ ~ χ²_{22 N}, should lie in its two-sided
95 % interval, and the NIS averaged over the draws likewise with 4 N dof
(3 DGPS rows and the barometer). Reported for all draws together and for
consecutive groups of ``--group`` draws (independent samples of the same
test), with the per-state ratio mean((x − x̂)_i²) / mean(P_ii) that shows
which states a deviation comes from. One JSON line per result.

Why the groups: most of the 22 states are constants of a draw (biases,
scale factors), so the draw-averaged NEES of one group of draws drifts up or
down with that group's sample of those constants over long stretches of
time; its epochs are not independent trials, and the fraction of epochs
inside the bounds scatters from group to group far more than a binomial
count about 95 % would. The last line gives the correlation of the
draw-averaged NEES of groups of 16 draws between epochs 10 s and 100 s apart.

    python benchmarks/fusion_consistency.py [--draws 1024] [--group 256] [--time 600] [--seed 5]
"""

import argparse
import json
import time

import jax
import numpy as np

import jaxnav  # noqa: F401  (x64)
from jaxnav import scenario
from jaxnav.estimation import ins_gps as ig
from jaxnav.studies import fusion


def emit(**kw):
    print(json.dumps(kw), flush=True)


def _inside(mean, lo, hi):
    return float(np.mean((mean >= lo) & (mean <= hi)))


def _report(what, ne, nis, dof, err2, pdiag):
    n = ne.shape[0]
    lo, hi = ig.chi2_bounds(22.0 * n, n)
    has = dof[0] > 0
    nis_lo, nis_hi = np.full(dof.shape[1], np.nan), np.full(dof.shape[1], np.nan)
    for m in np.unique(dof[0][has]):
        sel = dof[0] == m
        nis_lo[sel], nis_hi[sel] = ig.chi2_bounds(float(m * n), n)
    nis_mean = nis.mean(0)
    emit(what=what, draws=n, nees_time_average=float(ne.mean()), nees_bounds=[lo, hi],
         nees_epochs_inside=_inside(ne.mean(0), lo, hi),
         nis_per_row_time_average=float(nis.sum() / dof.sum()),
         nis_epochs_inside=_inside(nis_mean[has], nis_lo[has], nis_hi[has]),
         state_ratio=dict(zip(ig.STATE_NAMES, np.round(err2[:n].mean((0, 1)) / pdiag[:n].mean((0, 1)), 4).tolist())))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=1024)
    ap.add_argument("--group", type=int, default=256)
    ap.add_argument("--time", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    t0 = time.perf_counter()
    fs = fusion.setup_from_scenario(scenario.load_example("ins_dgps_fusion"), max_time_s=a.time)
    data = ig.simulate_fusion_draws(fs.trajectory, fs.spec, jax.random.key(a.seed), a.draws, fs.samples_per_epoch)
    t_s = data.t_s
    run = jax.jit(jax.vmap(lambda d, noise: ig.run_ins_gps_filter(d._replace(t_s=t_s), noise), in_axes=(0, None)))
    res = jax.block_until_ready(run(data._replace(t_s=None), fs.noise))
    wall = time.perf_counter() - t0
    ne = np.asarray(ig.nees(data.truth_state, res.x, res.P))
    nis, dof = np.asarray(res.nis), np.asarray(res.dof)
    err2 = (np.asarray(data.truth_state) - np.asarray(res.x)) ** 2
    pdiag = np.diagonal(np.asarray(res.P), axis1=2, axis2=3)
    emit(what="setup", scenario="ins_dgps_fusion", draws=a.draws, epochs=int(ne.shape[1]), seed=a.seed,
         seconds_simulate_and_filter=round(wall, 1))
    _report("all", ne, nis, dof, err2, pdiag)
    for g in range(a.draws // a.group):
        s = slice(g * a.group, (g + 1) * a.group)
        _report(f"group_{g}", ne[s], nis[s], dof[s], err2[s], pdiag[s])
    # how strongly the per-epoch averages are tied together in time: correlation over groups of 16 draws
    # of the draw-averaged NEES at t = 100 s with that at t = 110 s and at t = 200 s
    t = np.asarray(t_s)
    g16 = ne[: a.draws // 16 * 16].reshape(-1, 16, ne.shape[1]).mean(1)
    k = [int(np.argmin(np.abs(t - min(x, a.time)))) for x in (100.0, 110.0, 200.0)]
    emit(what="time_correlation", groups_of=16, groups=int(g16.shape[0]),
         corr_100s_110s=float(np.corrcoef(g16[:, k[0]], g16[:, k[1]])[0, 1]),
         corr_100s_200s=float(np.corrcoef(g16[:, k[0]], g16[:, k[2]])[0, 1]))

if __name__ == "__main__":
    main()
