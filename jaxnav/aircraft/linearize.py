"""Linearisation, modal analysis and singular-value frequency response.

Thesis §4.1 (eqs. (4.1)–(4.3), Figs. 4.1–4.2 and its input/output coupling
table): at an equilibrium x0, u0 with f(x0, u0) = 0, the perturbations
dx = x − x0, du = u − u0, dy = y − y0 obey

    d(dx)/dt = A dx + B du,    dy = C dx + D du,
    A = ∂f/∂x,  B = ∂f/∂u,  C = ∂h/∂x,  D = ∂h/∂u    (at x0, u0)

(Stevens, Lewis & Johnson, *Aircraft Control and Simulation*, 3rd ed. 2015,
§3.7). jaxnav takes the Jacobians by forward-mode automatic differentiation
(exact to rounding, no step size).

* :func:`linearize` — any f(x, u) (and output h(x, u));
* :func:`linearize_f16` — the F-16 over a flat earth at a
  :class:`jaxnav.aircraft.trim.TrimResult`, on a named state vector (V_T, α, β, φ, θ,
  ψ, P, Q, R, north, east, altitude, power, actuator positions), named
  inputs and named outputs (accelerometers, rate gyros, any state);
* :func:`modes` — eigenvalues grouped into the classical aircraft modes
  (short period, phugoid, roll subsidence, spiral, Dutch roll) by
  participation factors, with natural frequency, damping ratio, time
  constant and period;
* :func:`sigma` — singular values σ_i(G(jω)) of G(jω) = C (jωI − A)⁻¹ B + D
  over a frequency grid (thesis Figs. 4.1–4.2); :func:`jaxnav.plots.plot_sigma` draws them;
* :func:`coupling_table` — the peak gain |G_ij(jω)| from each input to each
  output over the grid, normalised per output (thesis §4.1 table).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxnav.aircraft.f16 import (
    STANDARD_GRAVITY_MPS2,
    F16Config,
    F16Controls,
    F16Params,
    F16State,
    engine_command_pct,
)
from jaxnav.aircraft.flat_earth import (
    FlatEarthState,
    airspeed_alpha_beta,
    flat_earth_derivative,
    flat_earth_outputs,
    vel_b_from_airspeed,
)

__all__ = [
    "F16_STATE_NAMES",
    "F16_INPUT_NAMES",
    "F16_OUTPUT_NAMES",
    "DEFAULT_F16_STATES",
    "THESIS_STATES",
    "THESIS_OUTPUTS",
    "StateSpace",
    "Mode",
    "CouplingTable",
    "linearize",
    "linearize_f16",
    "f16_input_scales",
    "scale_inputs",
    "modes",
    "sigma",
    "frequency_response",
    "coupling_table",
]

#: Names accepted in ``linearize_f16(states=...)`` (units: VT m/s; angles rad;
#: P, Q, R rad/s; north, east, alt m; power %; surfaces rad).
F16_STATE_NAMES = (
    "VT", "alpha", "beta", "phi", "theta", "psi", "P", "Q", "R",
    "north", "east", "alt", "power", "elevator", "aileron", "rudder",
)  # fmt: skip
#: Names accepted in ``linearize_f16(inputs=...)`` (throttle 0…1; commands rad).
F16_INPUT_NAMES = ("throttle", "elevator", "aileron", "rudder")
#: Extra output names (beyond the state names): specific force at the c.g.
#: in body axes (accelerometers, m/s²), body rates (rate gyros, rad/s),
#: normal load factor nz = −f_z/g0 [g], Mach number, dynamic pressure [Pa].
F16_OUTPUT_NAMES = ("accel_x", "accel_y", "accel_z", "gyro_p", "gyro_q", "gyro_r", "nz", "mach", "qbar")
#: The default state vector of :func:`linearize_f16`.
DEFAULT_F16_STATES = ("VT", "alpha", "beta", "phi", "theta", "psi", "P", "Q", "R", "alt", "power")
#: The thesis' linearisation state x = (U, V, W, P, Q, R) (thesis §4.1), here
#: as the equivalent (V_T, α, β, P, Q, R); attitude, position and engine held.
THESIS_STATES = ("VT", "alpha", "beta", "P", "Q", "R")
#: The thesis' outputs (§4.1): error-free accelerometers and rate gyros.
THESIS_OUTPUTS = ("accel_x", "accel_y", "accel_z", "gyro_p", "gyro_q", "gyro_r")


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["A", "B", "C", "D", "x0", "u0", "y0", "xdot0"],
    meta_fields=["state_names", "input_names", "output_names"],
)
@dataclasses.dataclass(frozen=True)
class StateSpace:
    """A linear model d(dx)/dt = A dx + B du, dy = C dx + D du (thesis (4.3)).

    A pytree: the arrays are its leaves, the names static metadata (so a
    :class:`StateSpace` can be returned from ``jax.jit``).

    Attributes:
        A: (n, n) state matrix.
        B: (n, m) input matrix.
        C: (p, n) output matrix ((0, n) without outputs).
        D: (p, m) feed-through matrix ((0, m) without outputs).
        x0: (n,) operating-point state (flattened).
        u0: (m,) operating-point input (flattened).
        y0: (p,) operating-point output.
        xdot0: (n,) f(x0, u0) (zero at an equilibrium).
        state_names, input_names, output_names: tuples of str (empty for
            :func:`linearize`).
    """

    A: jax.Array
    B: jax.Array
    C: jax.Array
    D: jax.Array
    x0: jax.Array
    u0: jax.Array
    y0: jax.Array
    xdot0: jax.Array
    state_names: tuple = ()
    input_names: tuple = ()
    output_names: tuple = ()

    def _replace(self, **changes) -> "StateSpace":
        """A copy with the given fields replaced (as ``NamedTuple._replace``)."""
        return dataclasses.replace(self, **changes)


class Mode(NamedTuple):
    """One mode of a linear model (a real eigenvalue or a complex pair).

    Attributes:
        name: "short_period", "phugoid", "roll", "spiral", "dutch_roll", or
            "other:<state>" (named after the state with the largest
            participation).
        eigenvalue: complex, the eigenvalue (Im ≥ 0 for a pair) [1/s].
        wn_radps: natural frequency |λ| [rad/s].
        zeta: damping ratio −Re λ / |λ| (1 or −1 for real modes; 0 for λ = 0).
        time_constant_s: −1/Re λ [s] (negative: unstable, time to grow by
            e; inf for Re λ = 0).
        period_s: 2π / Im λ [s] (inf for real modes).
        participation: dict state name → participation factor (sums to 1).
    """

    name: str
    eigenvalue: complex
    wn_radps: float
    zeta: float
    time_constant_s: float
    period_s: float
    participation: dict


class CouplingTable(NamedTuple):
    """Input → output gain table (thesis §4.1).

    Attributes:
        peak_gain: (p, m) max over the frequency grid of |G_ij(jω)|
            (with the input and output scaling applied).
        normalized: (p, m) peak_gain divided by each row's maximum
            (1 for the strongest input of an output).
        coupled: (p, m) bool, normalized ≥ threshold.
        input_names, output_names: tuples of str.
        threshold: float.
    """

    peak_gain: np.ndarray
    normalized: np.ndarray
    coupled: np.ndarray
    input_names: tuple
    output_names: tuple
    threshold: float

    def format(self) -> str:
        """The table as text: normalised gains, '*' where coupled."""
        w = max(len(n) for n in self.output_names) + 2
        head = " " * w + "".join(f"{n:>12s}" for n in self.input_names)
        lines = [head]
        for i, out in enumerate(self.output_names):
            cells = "".join(
                f"{self.normalized[i, j]:11.3g}{'*' if self.coupled[i, j] else ' '}"
                for j in range(len(self.input_names))
            )
            lines.append(f"{out:<{w}s}{cells}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# Generic linearisation
# ---------------------------------------------------------------------------


def linearize(fun, x0, u0, output_fun=None) -> StateSpace:
    """A, B (and C, D) of ``fun`` at (x0, u0) by forward-mode differentiation.

    Thesis (4.3) / S&L 3rd ed. §3.7: A = ∂f/∂x, B = ∂f/∂u, C = ∂h/∂x,
    D = ∂h/∂u at (x0, u0). ``x0`` and ``u0`` may be arrays or pytrees
    (flattened with ``jax.flatten_util.ravel_pytree``, leaves in tree order);
    the outputs of ``fun`` and ``output_fun`` are flattened the same way.

    Args:
        fun: f(x, u) → ẋ (same structure as x).
        x0: operating-point state.
        u0: operating-point input.
        output_fun: optional h(x, u) → y.

    Returns:
        :class:`StateSpace` (C, D of shape (0, n), (0, m) without ``output_fun``).
    """
    x_flat, unravel_x = ravel_pytree(x0)
    u_flat, unravel_u = ravel_pytree(u0)

    def f_flat(x, u):
        return ravel_pytree(fun(unravel_x(x), unravel_u(u)))[0]

    A, B = jax.jacfwd(f_flat, argnums=(0, 1))(x_flat, u_flat)
    xdot0 = f_flat(x_flat, u_flat)
    n, m = x_flat.shape[0], u_flat.shape[0]
    if output_fun is None:
        C = jnp.zeros((0, n), dtype=jnp.float64)
        D = jnp.zeros((0, m), dtype=jnp.float64)
        y0 = jnp.zeros((0,), dtype=jnp.float64)
    else:

        def h_flat(x, u):
            return ravel_pytree(output_fun(unravel_x(x), unravel_u(u)))[0]

        C, D = jax.jacfwd(h_flat, argnums=(0, 1))(x_flat, u_flat)
        y0 = h_flat(x_flat, u_flat)
    return StateSpace(A, B, C, D, x_flat, u_flat, y0, xdot0)


# ---------------------------------------------------------------------------
# F-16 on named coordinates
# ---------------------------------------------------------------------------


def _check_names(func: str, arg: str, names, allowed) -> tuple:
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise ValueError(f"{func}: {arg} must be a tuple of names from {allowed}, got {names!r}")
    names = tuple(names)
    bad = [n for n in names if n not in allowed]
    if bad:
        raise ValueError(f"{func}: {arg} has unknown name(s) {bad}; allowed: {allowed}")
    if len(set(names)) != len(names):
        raise ValueError(f"{func}: {arg} has repeated names: {names}")
    if not names:
        raise ValueError(f"{func}: {arg} must not be empty")
    return names


def _named_state(state: FlatEarthState) -> dict:
    vt, alpha, beta = airspeed_alpha_beta(state.f16.vel_b_mps)
    e, p, w = state.euler_rad, state.pos_ned_m, state.f16.omega_b_radps
    return {
        "VT": vt, "alpha": alpha, "beta": beta, "psi": e[0], "theta": e[1], "phi": e[2],
        "P": w[0], "Q": w[1], "R": w[2], "north": p[0], "east": p[1], "alt": -p[2],
        "power": state.f16.power_pct, "elevator": state.f16.elevator_rad,
        "aileron": state.f16.aileron_rad, "rudder": state.f16.rudder_rad,
    }  # fmt: skip


def _f16_from_named(v: dict, controls: F16Controls, states: tuple, params) -> FlatEarthState:
    # surfaces and engine not in the state follow their commands instantly
    surf = {
        "elevator": controls.elevator_cmd_rad,
        "aileron": controls.aileron_cmd_rad,
        "rudder": controls.rudder_cmd_rad,
    }
    f16 = F16State(
        vel_b_mps=vel_b_from_airspeed(v["VT"], v["alpha"], v["beta"]),
        omega_b_radps=jnp.stack([v["P"], v["Q"], v["R"]]),
        elevator_rad=v["elevator"] if "elevator" in states else surf["elevator"],
        aileron_rad=v["aileron"] if "aileron" in states else surf["aileron"],
        rudder_rad=v["rudder"] if "rudder" in states else surf["rudder"],
        power_pct=v["power"] if "power" in states else engine_command_pct(controls.throttle, params),
    )
    return FlatEarthState(
        f16, jnp.stack([v["psi"], v["theta"], v["phi"]]), jnp.stack([v["north"], v["east"], -v["alt"]])
    )


def _named_derivative(state: FlatEarthState, d: FlatEarthState) -> dict:
    vel, vel_dot = state.f16.vel_b_mps, d.f16.vel_b_mps
    U, V, W = vel[0], vel[1], vel[2]
    vt = jnp.sqrt(U * U + V * V + W * W)
    vt_dot = (U * vel_dot[0] + V * vel_dot[1] + W * vel_dot[2]) / vt
    uw2 = U * U + W * W
    e, p, w = d.euler_rad, d.pos_ned_m, d.f16.omega_b_radps
    return {
        "VT": vt_dot,
        "alpha": (U * vel_dot[2] - W * vel_dot[0]) / uw2,
        "beta": (vt * vel_dot[1] - V * vt_dot) / (vt * jnp.sqrt(uw2)),
        "psi": e[0], "theta": e[1], "phi": e[2], "P": w[0], "Q": w[1], "R": w[2],
        "north": p[0], "east": p[1], "alt": -p[2], "power": d.f16.power_pct,
        "elevator": d.f16.elevator_rad, "aileron": d.f16.aileron_rad, "rudder": d.f16.rudder_rad,
    }  # fmt: skip


def linearize_f16(
    trim_result,
    params: F16Params,
    *,
    states: Sequence[str] = DEFAULT_F16_STATES,
    inputs: Sequence[str] = F16_INPUT_NAMES,
    outputs: Sequence[str] = THESIS_OUTPUTS,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
) -> StateSpace:
    """Linear model of the F-16 over a flat earth at a trim point, on named coordinates.

    The state vector is ``states`` (names from :data:`F16_STATE_NAMES`);
    every state not listed is held at its trim value, except that surfaces
    not listed equal their commands and the engine power, if not listed,
    equals its commanded level P_c(δt) (the book's 13-state model without
    actuators, S&L 3rd ed. §3.5). The derivatives are those of
    :func:`jaxnav.aircraft.flat_earth.flat_earth_derivative` transformed to
    (V̇_T, α̇, β̇) by (S&L (2.5-x))

        V̇_T = (U U̇ + V V̇ + W Ẇ)/V_T,  α̇ = (U Ẇ − W U̇)/(U² + W²),
        β̇ = (V_T V̇ − V V̇_T)/(V_T √(U² + W²)),  ḣ = −ḋ.

    Outputs (names from :data:`F16_STATE_NAMES` + :data:`F16_OUTPUT_NAMES`):
    accelerometers ``accel_x/y/z`` = (F_aero + F_thrust)/m in body axes
    [m/s²] and gyros ``gyro_p/q/r`` = (P, Q, R) [rad/s] (thesis §4.1:
    "sensor values produced by accelerometers and rate gyros, with no errors
    added"), ``nz`` = −f_z/g0 [g], ``mach``, ``qbar`` [Pa], or any state.

    Args:
        trim_result: :class:`jaxnav.aircraft.trim.TrimResult` (its state and controls).
        params: :class:`jaxnav.aircraft.F16Params` used for the trim.
        states: static tuple of state names (order of A's rows).
        inputs: static tuple of input names from :data:`F16_INPUT_NAMES`
            (throttle [-], elevator/aileron/rudder commands [rad]); inputs
            not listed are held.
        outputs: static tuple of output names.
        config: static :class:`jaxnav.aircraft.F16Config` used for the trim.
        g_mps2: () gravity used for the trim [m/s²].

    Returns:
        :class:`StateSpace` with the names filled in.

    Raises:
        ValueError: for unknown or repeated names.
    """
    func = "linearize_f16"
    states = _check_names(func, "states", states, F16_STATE_NAMES)
    inputs = _check_names(func, "inputs", inputs, F16_INPUT_NAMES)
    outputs = _check_names(func, "outputs", outputs, F16_STATE_NAMES + F16_OUTPUT_NAMES)
    base = _named_state(trim_result.state)
    c0 = trim_result.controls
    cfields = {"throttle": "throttle", "elevator": "elevator_cmd_rad", "aileron": "aileron_cmd_rad", "rudder": "rudder_cmd_rad"}
    x0 = jnp.stack([jnp.asarray(base[n], dtype=jnp.float64) for n in states])
    u0 = jnp.stack([jnp.asarray(getattr(c0, cfields[n]), dtype=jnp.float64) for n in inputs])

    def unpack(x, u):
        v = dict(base)
        v.update({n: x[k] for k, n in enumerate(states)})
        c = c0._replace(**{cfields[n]: u[k] for k, n in enumerate(inputs)})
        return _f16_from_named(v, c, states, params), c

    def f(x, u):
        s, c = unpack(x, u)
        d = _named_derivative(s, flat_earth_derivative(s, c, params, config, g_mps2))
        return jnp.stack([d[n] for n in states])

    def h(x, u):
        s, c = unpack(x, u)
        out = flat_earth_outputs(s, c, params, config, g_mps2)
        named = _named_state(s)
        fb = out.specific_force_b_mps2
        extra = {
            "accel_x": fb[0], "accel_y": fb[1], "accel_z": fb[2],
            "gyro_p": named["P"], "gyro_q": named["Q"], "gyro_r": named["R"],
            "nz": -fb[2] / STANDARD_GRAVITY_MPS2, "mach": out.mach, "qbar": out.qbar_Pa,
        }  # fmt: skip
        named.update(extra)
        return jnp.stack([named[n] for n in outputs])

    ss = linearize(f, x0, u0, h)
    return ss._replace(state_names=states, input_names=inputs, output_names=outputs)


def f16_input_scales(params: F16Params, inputs: Sequence[str] = F16_INPUT_NAMES) -> jax.Array:
    """Input scaling by the full control range (thesis §4.1: "scaling of the input signals").

    throttle: 1 (its range 0 … 1); elevator, aileron, rudder: their position
    limits 25°, 21.5°, 30° in rad (S&L App. A.4), so that a unit scaled input
    is a full deflection.

    Args:
        params: :class:`jaxnav.aircraft.F16Params`.
        inputs: names from :data:`F16_INPUT_NAMES`.

    Returns:
        (m,) scales (multiply B's and D's columns by them, :func:`scale_inputs`).
    """
    inputs = _check_names("f16_input_scales", "inputs", inputs, F16_INPUT_NAMES)
    lim = jnp.asarray(params.actuators.limit_rad, dtype=jnp.float64)
    table = {"throttle": jnp.ones(()), "elevator": lim[0], "aileron": lim[1], "rudder": lim[2]}
    return jnp.stack([table[n] for n in inputs])


def scale_inputs(ss: StateSpace, scales) -> StateSpace:
    """The model with inputs du = diag(scales) dũ: B → B diag(s), D → D diag(s).

    Args:
        ss: :class:`StateSpace`.
        scales: (m,) input scales.

    Returns:
        :class:`StateSpace` with scaled B, D and u0 divided by the scales.
    """
    s = jnp.asarray(scales, dtype=jnp.float64)
    if s.shape != (ss.B.shape[1],):
        raise ValueError(f"scale_inputs: scales must have shape ({ss.B.shape[1]},), got {s.shape}")
    return ss._replace(B=ss.B * s[None, :], D=ss.D * s[None, :], u0=ss.u0 / s)


# ---------------------------------------------------------------------------
# Modes
# ---------------------------------------------------------------------------

# Classical modes and the states whose participation identifies them
# (S&L 3rd ed. §4.2-4.3 / Etkin & Reid ch. 6: short period α/q, phugoid
# V_T/θ, roll subsidence p, spiral φ (with ψ), Dutch roll β/r).
_MODE_GROUPS = (
    ("short_period", ("alpha", "Q"), True),
    ("phugoid", ("VT", "theta"), True),
    ("dutch_roll", ("beta", "R"), True),
    ("roll", ("P",), False),
    ("spiral", ("phi",), False),
)


def modes(A, names: Sequence[str], *, imag_tol: float = 1e-9) -> list[Mode]:
    """Eigenvalues of A grouped into the classical aircraft modes.

    Participation factors p_ki = |w_ik v_ki| / Σ_k |w_ik v_ki| (v_i right,
    w_i left eigenvectors, Wᵀ V = I; Pérez-Arriaga, Verghese & Schweppe 1982)
    measure how much state k takes part in mode i, independently of the
    state units. Each classical mode takes the eigenvalue (a complex pair
    for the oscillatory ones) with the largest summed participation of its
    states among those not yet assigned: short period (α, Q), phugoid
    (V_T, θ), Dutch roll (β, R) — oscillatory; roll subsidence (P), spiral
    (φ) — real. A group whose states are missing from ``names`` is skipped;
    an oscillatory mode whose best complex pair has less than half the
    summed participation of the best real eigenvalue takes instead the (up
    to two) real eigenvalues with participation ≥ 0.3 (a short period split
    into real roots, as for the statically unstable F-16 at x_cg = 0.35 c̄).
    The rest
    are named "other:<state of largest participation>" (heading, altitude,
    engine, actuator modes).

    For each mode: ω_n = |λ|, ζ = −Re λ/|λ|, τ = −1/Re λ, period 2π/Im λ.
    Evaluated on the host with NumPy (not traced).

    Args:
        A: (n, n) state matrix.
        names: n state names (e.g. ``StateSpace.state_names``).
        imag_tol: |Im λ| below which an eigenvalue counts as real [1/s].

    Returns:
        list of :class:`Mode`, classical modes first in the order short
        period, phugoid, Dutch roll, roll, spiral, then the others by |λ|.
    """
    A = np.asarray(A, dtype=np.float64)
    names = tuple(names)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"modes: A must be square, got shape {A.shape}")
    if len(names) != A.shape[0]:
        raise ValueError(f"modes: names must have {A.shape[0]} entries, got {len(names)}")
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)  # rows: left eigenvectors with W V = I
    part = np.abs(V * W.T)  # part[k, i] = |v_ki w_ik|
    part = part / np.maximum(part.sum(axis=0, keepdims=True), 1e-300)
    # one representative per real eigenvalue or conjugate pair (Im >= 0)
    cands = [i for i in range(len(lam)) if lam[i].imag >= -imag_tol]
    # merge near-duplicate pairs: for complex, keep the one with Im > 0
    cands = [i for i in cands if abs(lam[i].imag) <= imag_tol or lam[i].imag > 0]
    is_osc = {i: abs(lam[i].imag) > imag_tol for i in cands}
    index = {n: k for k, n in enumerate(names)}
    used: set[int] = set()
    out: list[Mode] = []
    for mode_name, group, oscillatory in _MODE_GROUPS:
        rows = [index[s] for s in group if s in index]
        if len(rows) != len(group):
            continue
        free = [i for i in cands if i not in used]
        score = {i: float(part[rows, i].sum()) for i in free}
        pref = sorted((i for i in free if is_osc[i] == oscillatory), key=lambda i: -score[i])
        other = sorted((i for i in free if is_osc[i] != oscillatory), key=lambda i: -score[i])
        best_pref = score[pref[0]] if pref else 0.0
        best_other = score[other[0]] if other else 0.0
        if oscillatory and best_pref < 0.5 * best_other:
            # split into real roots (e.g. a statically unstable short period)
            chosen = [i for i in other[:2] if score[i] >= 0.3]
        else:
            chosen = pref[:1]
        for i in chosen:
            used.add(i)
            out.append(_make_mode(mode_name, lam[i], part[:, i], names))
    rest = sorted((i for i in cands if i not in used), key=lambda i: abs(lam[i]))
    for i in rest:
        k = int(np.argmax(part[:, i]))
        out.append(_make_mode(f"other:{names[k]}", lam[i], part[:, i], names))
    return out


def _make_mode(name, lam, part, names) -> Mode:
    lam = complex(lam)
    wn = abs(lam)
    zeta = -lam.real / wn if wn > 0 else 0.0
    tau = -1.0 / lam.real if lam.real != 0 else math.inf
    period = 2.0 * math.pi / abs(lam.imag) if lam.imag != 0 else math.inf
    return Mode(name, lam, wn, zeta, tau, period, {n: float(p) for n, p in zip(names, part)})


# ---------------------------------------------------------------------------
# Frequency response
# ---------------------------------------------------------------------------


def frequency_response(A, B, C, D, omega_radps) -> jax.Array:
    """Transfer matrix G(jω) = C (jωI − A)⁻¹ B + D on a frequency grid.

    Args:
        A: (n, n), B: (n, m), C: (p, n), D: (p, m) state-space matrices.
        omega_radps: (k,) frequencies ω [rad/s].

    Returns:
        (k, p, m) complex128 G(jω).
    """
    A, B, C, D = (jnp.asarray(M, dtype=jnp.float64) for M in (A, B, C, D))
    w = jnp.asarray(omega_radps, dtype=jnp.float64)
    if w.ndim != 1:
        raise ValueError(f"frequency_response: omega_radps must be 1-D, got shape {w.shape}")
    n = A.shape[0]
    Ac = A.astype(jnp.complex128)
    Bc = B.astype(jnp.complex128)
    Cc = C.astype(jnp.complex128)
    eye = jnp.eye(n, dtype=jnp.complex128)

    def one(wk):
        M = jax.lax.complex(jnp.zeros_like(wk), wk) * eye - Ac
        return Cc @ jnp.linalg.solve(M, Bc) + D.astype(jnp.complex128)

    return jax.vmap(one)(w)


def sigma(A, B, C, D, omega_radps) -> jax.Array:
    """Singular values of the frequency response, σ_i(C (jωI − A)⁻¹ B + D).

    Thesis §4.1, Figs. 4.1–4.2 ("singular values plot"): at each ω the
    singular values of the complex p×m transfer matrix, largest first.

    Args:
        A: (n, n), B: (n, m), C: (p, n), D: (p, m) state-space matrices.
        omega_radps: (k,) frequencies ω [rad/s].

    Returns:
        (k, min(p, m)) singular values (absolute, not dB).
    """
    G = frequency_response(A, B, C, D, omega_radps)
    return jnp.linalg.svd(G, compute_uv=False)


def coupling_table(
    ss: StateSpace, omega_radps, *, output_scales=None, threshold: float = 0.05
) -> CouplingTable:
    """Input → output coupling table: peak gains |G_ij(jω)| over a frequency grid.

    Thesis §4.1: the transfer function from each (scaled) input to each
    sensor output is marked as negligible or not. jaxnav quantifies it as
    the peak gain over the grid (the DC gain is unbounded with free
    integrators such as heading), divided by each output's largest peak
    gain, and marks entries at or above ``threshold`` as coupled. Scale the
    inputs first (:func:`f16_input_scales`, :func:`scale_inputs`) so the
    columns compare full deflections.

    Args:
        ss: :class:`StateSpace` with outputs.
        omega_radps: (k,) frequencies ω [rad/s].
        output_scales: optional (p,) divisors of the outputs.
        threshold: normalised gain at or above which an entry is "coupled".

    Returns:
        :class:`CouplingTable` (NumPy arrays).
    """
    G = np.abs(np.asarray(frequency_response(ss.A, ss.B, ss.C, ss.D, omega_radps)))
    peak = G.max(axis=0)
    if output_scales is not None:
        peak = peak / np.asarray(output_scales, dtype=np.float64)[:, None]
    norm = peak / np.maximum(peak.max(axis=1, keepdims=True), 1e-300)
    return CouplingTable(peak, norm, norm >= threshold, tuple(ss.input_names), tuple(ss.output_names), float(threshold))
