"""F-16 trim, modes, singular-value plots and input/output coupling (thesis §4.1).

Run:  python notebooks/f16_trim_linearize.py --out DIR [--n-freq 400] [--xcg 0.35]

1. Trims the public F-16 model (jaxnav.aircraft) in level flight at the book's
   point (502 ft/s = 153.0 m/s, sea level; Stevens, Lewis & Johnson 3rd ed.
   Table 3.6-2 / §3.7) and at the thesis' two equilibrium points (§4.1):
   1000 m / 300 m/s and 15 000 m / 200 m/s (the latter needs afterburner,
   throttle ≈ 0.88, with the public engine model; should a point not trim,
   e.g. with other parameters, the slowest airspeed on a 5 m/s grid above it
   that trims is used instead, and the script says so).
2. Prints the modes of the full linear model (V_T, α, β, φ, θ, ψ, P, Q, R,
   altitude, power) at each point.
3. Linearises as the thesis does — state (U, V, W, P, Q, R) ≡ (V_T, α, β, P,
   Q, R) with attitude held, inputs (throttle, elevator, aileron, rudder)
   scaled by their full ranges, outputs the error-free accelerometers and
   rate gyros — saves the singular-value plots (thesis Figs. 4.1–4.2) as PNG
   and prints the normalised peak-gain coupling table next to the thesis'
   table.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import jaxnav  # noqa: F401  (float64)
import jax
import jax.numpy as jnp

from jaxnav.aircraft import default_params
from jaxnav.aircraft.linearize import (
    DEFAULT_F16_STATES,
    THESIS_OUTPUTS,
    THESIS_STATES,
    coupling_table,
    f16_input_scales,
    linearize_f16,
    modes,
    scale_inputs,
    sigma,
)
from jaxnav.aircraft.trim import trim_level
from jaxnav.plots import plot_sigma

FT = 0.3048

# Thesis §4.1 table ("a cross means the input-output transfer function cannot
# be neglected"). The extracted text keeps only the number of crosses per row
# (Acc X 2, Acc Y 2, Acc Z 1, Gyro P 2, Gyro Q 1, Gyro R 2) and the remark that
# aileron and rudder are cross-coupled; the columns below are the placement
# consistent with both (thrust/elevator longitudinal, aileron/rudder lateral).
THESIS_TABLE = {
    "accel_x": ("throttle", "elevator"),
    "accel_y": ("aileron", "rudder"),
    "accel_z": ("elevator",),
    "gyro_p": ("aileron", "rudder"),
    "gyro_q": ("elevator",),
    "gyro_r": ("aileron", "rudder"),
}

_linearize = jax.jit(linearize_f16, static_argnames=("states", "inputs", "outputs", "config"))


def _trim_point(vt_mps, alt_m, params, log):
    try:
        return trim_level(vt_mps, alt_m, params), vt_mps
    except ValueError as err:
        log(f"  {err}")
    for vt in np.arange(vt_mps + 5.0, vt_mps + 200.0, 5.0):
        try:
            res = trim_level(float(vt), alt_m, params)
        except ValueError:
            continue
        log(f"  using {vt:.0f} m/s at {alt_m:.0f} m instead (the slowest trimmable speed on a 5 m/s grid)")
        return res, float(vt)
    raise RuntimeError(f"no level trim found at {alt_m} m")


def _mode_table(res, params) -> str:
    ss = _linearize(res, params, states=DEFAULT_F16_STATES)
    lines = [f"  {'mode':<14s}{'eigenvalue':>24s}{'wn rad/s':>10s}{'zeta':>9s}{'tau s':>10s}{'period s':>10s}"]
    for m in modes(ss.A, ss.state_names):
        lam = f"{m.eigenvalue.real:.4g}{m.eigenvalue.imag:+.4g}j"
        lines.append(
            f"  {m.name:<14s}{lam:>24s}{m.wn_radps:10.4g}{m.zeta:9.3f}{m.time_constant_s:10.4g}{m.period_s:10.4g}"
        )
    return "\n".join(lines)


def main(argv=None) -> dict:
    """Run the study; returns the trims, coupling tables and figure paths."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="directory for the PNG files")
    parser.add_argument("--n-freq", type=int, default=400, help="points of the log frequency grid 0.01-100 rad/s")
    parser.add_argument("--xcg", type=float, default=0.35, help="c.g. position, fraction of the mean chord")
    opts = parser.parse_args(argv)
    if opts.n_freq < 2:
        parser.error(f"--n-freq must be at least 2, got {opts.n_freq}")
    os.makedirs(opts.out, exist_ok=True)

    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    log = print
    params = default_params(opts.xcg)
    omega = jnp.logspace(-2.0, 2.0, opts.n_freq)
    results = {"figures": [], "tables": {}, "trims": {}}

    points = [("book 502 ft/s, sea level", 502.0 * FT, 0.0, False), ("thesis point 1", 300.0, 1000.0, True),
              ("thesis point 2", 200.0, 15000.0, True)]  # fmt: skip
    for k, (label, vt, alt, thesis) in enumerate(points):
        log(f"\n=== {label}: {vt:.1f} m/s, {alt:.0f} m, x_cg = {opts.xcg} ===")
        res, vt_used = _trim_point(vt, alt, params, log)
        c = res.controls
        log(
            f"  trim: throttle {float(c.throttle):.4f}, elevator {np.degrees(float(c.elevator_cmd_rad)):.3f} deg, "
            f"alpha = theta {np.degrees(float(res.state.euler_rad[1])):.3f} deg, residual {float(res.residual_norm):.1e}"
        )
        results["trims"][label] = (vt_used, alt, res)
        log("  modes (state VT, alpha, beta, phi, theta, psi, P, Q, R, alt, power):")
        log(_mode_table(res, params))
        if not thesis:
            continue
        ss = _linearize(res, params, states=THESIS_STATES, outputs=THESIS_OUTPUTS)
        ss = scale_inputs(ss, f16_input_scales(params, ss.input_names))
        sv = sigma(ss.A, ss.B, ss.C, ss.D, omega)
        fig = plot_sigma(omega, sv, title=f"Singular values, {vt_used:.0f} m/s, {alt:.0f} m (inputs at full range)")
        path = os.path.join(opts.out, f"sigma_point{k}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        results["figures"].append(path)
        log(f"  sigma plot: {path}  (max {20 * np.log10(float(jnp.max(sv))):.1f} dB)")
        table = coupling_table(ss, omega)
        results["tables"][label] = table
        log("  coupling: peak |G_ij(jw)| over the grid, normalised per output ('*': >= 0.05)")
        log("\n".join("    " + line for line in table.format().splitlines()))
        agree = all(
            bool(table.coupled[i, j]) == (inp in THESIS_TABLE[out])
            for i, out in enumerate(table.output_names)
            for j, inp in enumerate(table.input_names)
        )
        log(f"  same crosses as the thesis' table: {agree}")
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
