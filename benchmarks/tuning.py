"""Noise tuning of the 22-state INS/DGPS filter with optax: wall time and what the tuned filters reach.

Setup: the shipped ``ins_dgps_fusion`` scenario (thesis App. B §6.4) flown
once for 600 s; 256 training draws and 128 held-out draws of its INS, 1 Hz
DGPS and barometer; the filter's noise parameters (Q densities, R σ, P₀ σ)
started wrong by ×10 or ×0.1 per field; 100 Adam iterations on mini-batches
of 16 draws for (a) the truth-based loss and (b) the innovation NLL. The
baseline is the filter with the true noise parameters on the same held-out
draws. Prints one JSON line per measurement.

Then the same two losses by full-batch L-BFGS (``--lbfgs-iters`` iterations
over all training draws), and the NLL fit of L-BFGS polished by BHHH scoring
(``--bhhh-iters`` iterations). For the NLL runs the training NLL of the fit is
printed beside that of the true noise parameters: a fit whose NLL is above the
truth's has not converged.

With ``--linearisation common`` the L-BFGS and BHHH runs linearise every
draw's filter alike, on the draws' mean models, so that one Riccati recursion
serves all draws (``jaxnav.studies.tuning.tune(..., linearisation="common")``)
and the held-out RMS and training NLL of the fits are still those of the
per-draw filter; the cost of one full-batch gradient is printed for both.

    python benchmarks/tuning.py [--iters 100] [--batch 16] [--lbfgs-iters 25] [--bhhh-iters 20] [--checkpoint 24] [--train 256] [--test 128] [--time 600] [--only nll_lbfgs] [--linearisation common]
"""

import argparse
import json
import time

import jax
import numpy as np

import jaxnav  # noqa: F401  (x64)
from jaxnav import scenario
from jaxnav.studies import tuning
from jaxnav.estimation import ins_gps as ig
from jaxnav.studies import fusion

FIELDS = ("accel_noise_mps2_rthz", "gyro_noise_radps_rthz", "accel_bias_walk_mps3_rthz", "gyro_bias_walk_radps2_rthz",
          "gps_sigma_ned_m", "baro_sigma_m", "p0_sigma")
FACTORS = (10.0, 0.1, 10.0, 0.1, 10.0, 0.1, 10.0)


def emit(**kw):
    print(json.dumps(kw), flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=100)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lbfgs-iters", type=int, default=25)
    ap.add_argument("--bhhh-iters", type=int, default=20)
    ap.add_argument("--only", choices=("all", "nll_lbfgs"), default="all",
                    help="nll_lbfgs: only the NLL L-BFGS fit and its BHHH polish")
    ap.add_argument("--linearisation", choices=("per_draw", "common"), default="per_draw",
                    help="common: the L-BFGS and BHHH runs with all draws on their mean models, one Riccati "
                         "recursion (jaxnav.studies.tuning, linearisation='common'); Adam is skipped")
    ap.add_argument("--checkpoint", type=int, default=24, help="remat block (epochs) of the L-BFGS runs")
    ap.add_argument("--train", type=int, default=256)
    ap.add_argument("--test", type=int, default=128)
    ap.add_argument("--time", type=float, default=600.0)
    a = ap.parse_args()

    t0 = time.perf_counter()
    fs = fusion.setup_from_scenario(scenario.load_example("ins_dgps_fusion"), max_time_s=a.time)
    train = ig.simulate_fusion_draws(fs.trajectory, fs.spec, jax.random.key(1), a.train, fs.samples_per_epoch)
    test = ig.simulate_fusion_draws(fs.trajectory, fs.spec, jax.random.key(2), a.test, fs.samples_per_epoch)
    p_train, p_test = tuning.prepare(train), tuning.prepare(test)
    jax.block_until_ready((p_train, p_test))
    emit(what="data", seconds=round(time.perf_counter() - t0, 1), train_draws=a.train, test_draws=a.test,
         epochs=int(train.z.shape[1]), gps_rate_hz=1.0)

    true = fs.noise
    wrong = tuning.scale_noise(true, dict(zip(FIELDS, FACTORS)))
    rms_true = float(np.linalg.norm(tuning.corrected_rms(true, p_test)))
    rms_wrong = float(np.linalg.norm(tuning.corrected_rms(wrong, p_test)))
    emit(what="baseline", heldout_rms_true_m=rms_true, heldout_rms_wrong_start_m=rms_wrong)
    nll_jit = jax.jit(tuning.nll_loss, static_argnums=3)  # the data as an argument, not a baked-in constant

    def nll_train(th, base):
        return nll_jit(th, base, p_train, a.checkpoint)

    nll_true = float(nll_train(tuning.to_unconstrained(true, FIELDS), true))
    emit(what="baseline_nll", train_nll_true=nll_true)

    def report(name, r, iters, batch, wall_s, compile_s, loss):
        rms = float(np.linalg.norm(tuning.corrected_rms(r.noise, p_test)))
        extra = {}
        if loss == "nll":
            extra = dict(train_nll_fit=float(nll_train(tuning.to_unconstrained(r.noise, FIELDS), r.noise)),
                         train_nll_true=nll_true)
        emit(what=name, iterations=iters, batch=batch or a.train, wall_s=round(wall_s, 2),
             compile_s=round(compile_s, 2), heldout_rms_m=rms, ratio_to_true=rms / rms_true,
             gps_sigma_ratio=(np.asarray(r.noise.gps_sigma_ned_m) / np.asarray(true.gps_sigma_ned_m)).round(4).tolist(),
             baro_sigma_ratio=round(float(r.noise.baro_sigma_m / true.baro_sigma_m), 4),
             loss_first=float(r.loss_history[0]), loss_last=float(r.loss_history[-1]), **extra)

    common = a.linearisation == "common"
    runs = [] if a.only != "all" or common else [(loss, "adam", a.iters, a.batch) for loss in ("truth", "nll")]
    runs += [(loss, "lbfgs", a.lbfgs_iters, None) for loss in (("truth", "nll") if a.only == "all" else ("nll",))]
    for loss, method, iters, batch in runs:
        # the line search keeps several full-batch evaluations alive: rematerialise the scan in blocks
        # (the common-model filter keeps only the (D, 22) states per epoch: no remat needed)
        ck = a.checkpoint if method == "lbfgs" and not common else None
        r = tuning.tune(loss, wrong, p_train, fields=FIELDS, n_iter=iters, batch_size=batch, method=method,
                        checkpoint_every=ck, linearisation=a.linearisation)
        tag = "_common" if common else ""
        report(f"tune_{loss}_{method}{tag}", r, len(r.loss_history), batch, r.wall_s, r.compile_s, loss)
        if loss == "nll" and method == "lbfgs" and a.bhhh_iters > 0:
            # polish the L-BFGS fit with BHHH scoring (started from where L-BFGS stopped)
            rb = tuning.tune("nll", r.noise, p_train, fields=FIELDS, n_iter=a.bhhh_iters, method="bhhh",
                             checkpoint_every=None if common else a.checkpoint, linearisation=a.linearisation)
            report(f"tune_nll_lbfgs_then_bhhh{tag}", rb, f"{len(r.loss_history)}+{len(rb.loss_history)}", None,
                   r.wall_s + rb.wall_s, r.compile_s + rb.compile_s, "nll")
            std = {k: np.round(np.asarray(v), 3).tolist() for k, v in rb.theta_std.items()}
            ratio = {k: np.round(np.asarray(getattr(rb.noise, k)) / np.asarray(getattr(true, k)), 3).tolist()
                     for k in FIELDS if k != "p0_sigma"}
            emit(what="bhhh_fit", fitted_over_true=ratio, theta_std=std)
    # cost of one full-batch gradient (all training draws), for reference
    theta = tuning.to_unconstrained(wrong, FIELDS)
    for lin in ("per_draw", "common") if common else ("per_draw",):
        g = jax.jit(jax.value_and_grad(tuning.nll_loss), static_argnums=(3, 4))
        jax.block_until_ready(g(theta, wrong, p_train, None, lin))
        times = []
        for _ in range(3):
            t = time.perf_counter()
            jax.block_until_ready(g(theta, wrong, p_train, None, lin))
            times.append(time.perf_counter() - t)
        emit(what="full_batch_gradient", linearisation=lin, draws=a.train, median_s=round(float(np.median(times)), 3))


if __name__ == "__main__":
    main()
