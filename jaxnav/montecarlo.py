"""Monte Carlo studies of a closed-loop flight: the batch simulation of thesis App. B §4.2.

The thesis' ``batchsim(model, sims, dec_rate, max_time, initfile)`` flies one
scenario ``sims`` times with freshly drawn sensor errors and returns RMS
error estimates. :func:`run_study` does the same for a
:class:`jaxnav.scenario.Scenario`:

* draw i (global index i = 0 … N−1) flies with the IMU errors, IMU noise,
  barometer errors and initial external-INS error of ``fold_in(key(seed), i)``
  (:func:`jaxnav.sim.draw_inputs`) — a draw's result depends on (seed, i)
  only;
* draws run in **chunks** of ``chunk_size``, each split evenly over the
  local devices, every device running the same compiled single-device
  program (a jitted, vmapped :func:`jaxnav.sim.simulate`) on its share at
  the same time (asynchronous dispatch); a chunk's
  per-draw error histories come back to the host and are written to the
  study folder atomically (``os.replace``), so an interrupted study
  (Ctrl-C, ``kill -9``) **resumes** from its completed chunks when restarted
  with the same arguments;
* several processes can share one study folder (``process_index``,
  ``process_count``, by default those of ``jax.distributed`` — processes on
  several hosts with a shared file system): process p computes the chunks
  c with c mod P = p, and whichever process finds every chunk present
  writes the result;
* the statistics are accumulated on the host over the draws **in global
  index order** with Welford's update (one draw at a time), so they are the
  same to the last bit whatever the device count, chunk size, process count
  or interruption — as long as each draw's own numbers are, which the tests
  check;
* draws that crashed, went non-finite or raised the supervisor warning are
  counted, listed with their (seed, index) and left out of the statistics;
  the report says so (:class:`StudyResult`), nothing is dropped silently.

Per exported variable v (default the external INS' errors
``ins_pos_err_ned_m``, ``ins_vel_err_ned_mps``, ``ins_psi_rad``, plus the
horizontal position error ``ins_horiz_err_m`` = √(δN² + δE²)) the result
holds, against time: the RMS √(Σ x² / n), the mean, the sample standard
deviation, the largest |x|, chosen percentiles; and every draw's final value.

Memory: a chunk needs the vmapped closed-loop state of ``chunk_size`` draws
and their logs; the host keeps the per-draw histories of the variables
(N × n_log × 10 float64 — 480 MB for 10 000 draws of 600 logged times) to
compute the percentiles, and the running statistics.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "DEFAULT_VARIABLES",
    "FAILURE_FLAGS",
    "StudyResult",
    "enable_compilation_cache",
    "run_study",
    "linear_prediction",
    "load_result",
    "plot_rms",
    "result_arrays",
]

#: Logged error variables exported by default (fields of :class:`jaxnav.sim.SimLog`).
DEFAULT_VARIABLES = ("ins_pos_err_ned_m", "ins_vel_err_ned_mps", "ins_psi_rad")
#: Derived variable: horizontal position error √(δN² + δE²) [m].
HORIZONTAL = "ins_horiz_err_m"
#: Health flags that make a draw a failure (kept out of the statistics, reported).
FAILURE_FLAGS = ("crashed", "nonfinite", "supervisor_warning")
#: Health flags that are counted and reported but do not exclude a draw.
NOTED_FLAGS = ("envelope_exit", "circling", "finished")
_FORMAT_VERSION = 1
#: Draws per compiled vmapped call (see :func:`run_study`'s ``lanes``).
DEFAULT_LANES = 64


# ---------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """Statistics of a Monte Carlo study (host NumPy arrays).

    Attributes:
        time_s: (n_log,) logged times [s].
        variables: names of the exported variables (units in :data:`jaxnav.sim.LOG_UNITS`;
            ``ins_horiz_err_m`` in m).
        rms, mean, std, max_abs: name → (n_log, *shape) statistics over the
            used draws (std: sample standard deviation, ddof = 1).
        percentiles: the percentile levels [%].
        pct: name → (len(percentiles), n_log, *shape).
        final: name → (n_draws, *shape) every draw's value at the last logged time
            (failed draws included, see ``used``).
        used: (n_draws,) bool, draw entered the statistics.
        flags: flag name → (n_draws,) bool (:data:`FAILURE_FLAGS`, :data:`NOTED_FLAGS`).
        failed: list of dicts {"draw", "seed", "reasons"} of the excluded draws.
        n_draws, n_used: counts; seed: the master seed.
        scenario: the scenario's name.
    """

    time_s: np.ndarray
    variables: tuple[str, ...]
    rms: dict
    mean: dict
    std: dict
    max_abs: dict
    percentiles: tuple[float, ...]
    pct: dict
    final: dict
    used: np.ndarray
    flags: dict
    failed: list
    n_draws: int
    n_used: int
    seed: int
    scenario: str

    def summary(self) -> str:
        """A few lines of text: counts, failures and the final RMS errors."""
        lines = [f"Monte Carlo study of '{self.scenario}': {self.n_draws} draws (seed {self.seed}), "
                 f"{self.n_used} in the statistics, {self.n_draws - self.n_used} failed"]
        for name in FAILURE_FLAGS + NOTED_FLAGS:
            lines.append(f"  {name}: {int(self.flags[name].sum())}")
        if self.failed:
            shown = ", ".join(f"#{f['draw']} ({'+'.join(f['reasons'])})" for f in self.failed[:10])
            more = "" if len(self.failed) <= 10 else f" and {len(self.failed) - 10} more"
            lines.append(f"  excluded from the statistics: {shown}{more}")
        t = self.time_s[-1]
        for name in self.variables:
            r = np.atleast_1d(self.rms[name][-1])
            lines.append(f"  RMS {name} at t = {t:.1f} s: " + ", ".join(f"{x:.4g}" for x in r))
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache, so a repeated study skips compilation.

    Args:
        path: cache folder (default ``$JAXNAV_CACHE_DIR`` or ``~/.cache/jaxnav/xla``).

    Returns:
        The folder used.
    """
    path = path or os.environ.get("JAXNAV_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "jaxnav", "xla")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _atomic_savez(path: str, **arrays) -> None:
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".npz", dir=folder)
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _atomic_write_text(path: str, text: str) -> None:
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".txt", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def _create_text_exclusive(path: str, text: str) -> bool:
    """Write ``path`` complete and only if it does not exist yet (atomic across processes).

    The text goes to a temporary file that is then hard-linked to ``path``: the link fails
    when ``path`` exists, so of several processes starting one study exactly one writes the
    manifest and the others read a complete file. Returns whether this call wrote it.
    """
    folder = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".txt", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        except OSError:  # a file system without hard links: exclusive create, then fill
            try:
                with open(path, "x", encoding="utf-8") as fh:
                    fh.write(text)
            except FileExistsError:
                return False
        return True
    finally:
        os.unlink(tmp)


def _read_manifest(path: str) -> dict | None:
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


class _Progress:
    """Draws done, draws per second and ETA on stderr (a rewritten line on a terminal)."""

    def __init__(self, total: int, enabled: bool | None):
        self.total = total
        self.tty = sys.stderr.isatty()
        self.enabled = self.tty if enabled is None else bool(enabled)
        self.t0 = time.perf_counter()
        self.done0 = None

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        if self.done0 is None:
            self.done0, self.t0 = done, time.perf_counter()
            rate_txt, eta_txt = "—", "—"
        else:
            dt = time.perf_counter() - self.t0
            rate = (done - self.done0) / dt if dt > 0 else float("nan")
            rate_txt = f"{rate:.1f}"
            eta_txt = f"{(self.total - done) / rate:.0f} s" if rate > 0 else "—"
        msg = f"draws {done}/{self.total} ({100.0 * done / self.total:.1f} %)  {rate_txt} draws/s  ETA {eta_txt}"
        if self.tty:
            sys.stderr.write("\r" + msg.ljust(72))
            if done >= self.total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()


def _check_positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise ValueError(f"run_study: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _default_chunk(n_draws: int, n_log: int, quantum: int, memory_bytes: float) -> int:
    # per draw: the vmapped closed-loop state and step temporaries (≈ 0.2 MB measured order),
    # plus its logs on the device and on the host
    per_draw = 0.25e6 + 3 * 8 * n_log * 12
    c = int(memory_bytes // per_draw)
    c = max(quantum, min(c, 4096))
    c -= c % quantum
    return max(quantum, min(c, -(-n_draws // quantum) * quantum))


# ---------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------


_PROGRAMS: dict = {}  # (config, n_log, decimate, variables, lanes, argument signature, device) → compiled program


def _compiled_program(key, device, args):
    """The compiled ``lanes``-draw program for one device (cached in the process: a repeated study reuses it)."""
    full = key + (device,)
    if full not in _PROGRAMS:
        from jaxnav import sim

        config, n_log, decimate, variables, lanes, _ = key

        def one(params, init, rng, i):
            res = sim.simulate(config, params, init, rng, i, n_log=n_log, decimate=decimate)
            out = {name: getattr(res.log, name) for name in variables}
            h = res.health
            flags = dict(crashed=h.crashed, nonfinite=h.nonfinite, supervisor_warning=h.supervisor.warning,
                         envelope_exit=h.envelope_exit, circling=h.circling, finished=h.finished)  # fmt: skip
            return out, flags, res.log.time_s

        fn = jax.jit(jax.vmap(one, in_axes=(None, None, None, 0)))
        idx = jax.device_put(np.zeros(lanes, np.int32), device)
        _PROGRAMS[full] = fn.lower(*args, idx).compile()
    return _PROGRAMS[full]


class _ChunkRunner:
    """One compiled program of ``lanes`` draws per device; a chunk is cut into such batches, dealt to the devices.

    Every draw is computed by the same single-device program in a batch of
    exactly ``lanes`` draws, whatever the chunk size and the device count:
    XLA's compiled code for a vmapped step can round differently in the last
    bit for a different batch size (measured: batch 4 differs from 8), and an
    SPMD program over a sharded batch (``jit`` with ``NamedSharding``,
    ``shard_map``, ``pmap``) differs from the single-device one. Batches are
    dispatched asynchronously, batch b to device b mod D, so all devices
    work at once. The per-device programs are compiled in parallel threads.
    """

    def __init__(self, setup, n_log, decimate, variables, devices, lanes, seed):
        from concurrent.futures import ThreadPoolExecutor

        self.devices = devices
        self.lanes = lanes
        self.args = [jax.device_put((setup.params, setup.init, jax.random.key(seed)), d) for d in devices]
        leaves = jax.tree_util.tree_leaves(self.args[0])
        signature = (jax.tree_util.tree_structure(self.args[0]), tuple((x.shape, str(x.dtype)) for x in leaves))
        key = (setup.config, n_log, decimate, tuple(variables), lanes, signature)

        def compile_for(j):
            return _compiled_program(key, devices[j], self.args[j])

        if len(devices) == 1:
            self.compiled = [compile_for(0)]
        else:
            with ThreadPoolExecutor(max_workers=len(devices)) as pool:
                self.compiled = list(pool.map(compile_for, range(len(devices))))

    def __call__(self, idx: np.ndarray):
        p, n_dev = self.lanes, len(self.devices)
        pending = []
        for b in range(len(idx) // p):
            j = b % n_dev
            pending.append(self.compiled[j](*self.args[j], jax.device_put(idx[b * p : (b + 1) * p], self.devices[j])))
        host = jax.device_get(pending)
        out = {k: np.concatenate([h[0][k] for h in host]) for k in host[0][0]}
        flags = {k: np.concatenate([h[1][k] for h in host]) for k in host[0][1]}
        return out, flags, np.asarray(host[0][2][0])


def _manifest(scenario, n_draws, chunk_size, n_log, decimate, variables, seed, lanes) -> dict:
    from jaxnav import scenario as scenario_mod

    text = scenario_mod.dumps_toml(scenario_mod.scenario_to_dict(scenario))
    return dict(
        format=_FORMAT_VERSION,
        scenario=scenario.name,
        scenario_sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        n_draws=n_draws,
        chunk_size=chunk_size,
        lanes=lanes,
        n_log=n_log,
        decimate=decimate,
        variables=list(variables),
        seed=seed,
    )


def run_study(
    scenario,
    n_draws: int,
    out_dir: str,
    *,
    max_time_s: float | None = None,
    decimate: int = 100,
    chunk_size: int | None = None,
    lanes: int = DEFAULT_LANES,
    devices: Sequence | None = None,
    seed: int | None = None,
    variables: Sequence[str] = DEFAULT_VARIABLES,
    percentiles: Sequence[float] = (5.0, 50.0, 95.0),
    process_index: int | None = None,
    process_count: int | None = None,
    max_chunks: int | None = None,
    progress: bool | None = None,
    memory_bytes: float = 1.0e9,
) -> StudyResult | None:
    """Fly ``n_draws`` randomised draws of a scenario and collect the error statistics (thesis App. B §4.2).

    Args:
        scenario: a :class:`jaxnav.scenario.Scenario`.
        n_draws: number of draws N ≥ 1 (draw indices 0 … N−1).
        out_dir: study folder (created): ``manifest.json``, ``chunks/``, and at
            the end ``result.npz`` and ``summary.txt``. Re-running with the same
            arguments resumes from the chunks already there.
        max_time_s: flight time [s] (default: the scenario's ``max_time_s``,
            or 600 s when that is "until the end of the route").
        decimate: major steps per logged time (default 100: 1 s at T = 0.01 s).
        chunk_size: draws per chunk (one file, one step of resume), a multiple
            of ``lanes`` (default from ``memory_bytes``).
        lanes: draws per compiled vmapped call (default :data:`DEFAULT_LANES`);
            results are bit-identical across device counts, chunk sizes and
            process counts for the same ``lanes``. On several CPU devices
            256–4096 lanes are faster (``benchmarks/RESULTS.md``).
        devices: the devices to shard the draws over (default all local ones).
        seed: master seed (default the scenario's ``montecarlo.seed``).
        variables: exported :class:`jaxnav.sim.SimLog` fields.
        percentiles: percentile levels [%] of the statistics vs time.
        process_index, process_count: this process' share of the chunks
            (default ``jax.process_index()`` and ``jax.process_count()``: 0 and
            1 in a plain process; each host's own under ``jax.distributed``,
            whose processes then share the study folder).
        max_chunks: compute at most this many chunks in this call (a time
            budget; the rest on the next call).
        progress: progress line on stderr (default: only on a terminal).
        memory_bytes: memory budget for the default chunk size [bytes].

    Returns:
        :class:`StudyResult` once every chunk is done, else None (other
        processes' chunks, or ``max_chunks``, still to come).

    Raises:
        ValueError: for bad arguments, or a study folder made with other
            arguments (scenario, N, chunking, times, variables or seed).
        KeyboardInterrupt: passed on after the completed chunks are safe.
    """
    from jaxnav import sim

    if not hasattr(scenario, "initial_state_si"):
        raise ValueError(f"run_study: scenario must be a jaxnav.scenario.Scenario, got {type(scenario).__name__}")
    n_draws = _check_positive_int("n_draws", n_draws)
    decimate = _check_positive_int("decimate", decimate)
    process_count = _check_positive_int("process_count", jax.process_count() if process_count is None else process_count)
    process_index = _check_positive_int("process_index", jax.process_index() if process_index is None else process_index, 0)
    if process_index >= process_count:
        raise ValueError(f"run_study: process_index must be < process_count = {process_count}, got {process_index}")
    variables = tuple(variables)
    bad = [v for v in variables if v not in sim.SimLog._fields]
    if not variables or bad:
        raise ValueError(f"run_study: unknown variables {bad}; allowed: fields of jaxnav.sim.SimLog such as {DEFAULT_VARIABLES}")
    percentiles = tuple(float(p) for p in percentiles)
    if any(not (0.0 <= p <= 100.0) for p in percentiles):
        raise ValueError(f"run_study: percentiles must lie in [0, 100], got {percentiles}")
    seed = int(scenario.montecarlo.seed) if seed is None else _check_positive_int("seed", seed, 0)
    devices = list(jax.local_devices() if devices is None else devices)
    n_dev = len(devices)

    setup = sim.setup_from_scenario(scenario)
    T = setup.config.dt_s
    if max_time_s is None:
        mt = float(scenario.simulation.max_time_s)
        max_time_s = 600.0 if mt <= 0 else mt
    if not (isinstance(max_time_s, (int, float)) and max_time_s > 0):
        raise ValueError(f"run_study: max_time_s must be a positive number of seconds, got {max_time_s!r}")
    n_log = int(math.floor(max_time_s / (decimate * T) + 1e-9))
    if n_log < 1:
        raise ValueError(f"run_study: max_time_s = {max_time_s} s is shorter than one logged step ({decimate} x {T} s)")

    os.makedirs(os.path.join(out_dir, "chunks"), exist_ok=True)
    man_path = os.path.join(out_dir, "manifest.json")
    old = _read_manifest(man_path)
    if old is not None and chunk_size is None:
        chunk_size = int(old.get("chunk_size", 0)) or None
    if chunk_size is None:
        chunk_size = _default_chunk(n_draws, n_log, lanes * n_dev, memory_bytes)
    chunk_size = _check_positive_int("chunk_size", chunk_size)
    lanes = _check_positive_int("lanes", lanes)
    if chunk_size % lanes:
        raise ValueError(f"run_study: chunk_size = {chunk_size} must be a multiple of lanes = {lanes}")
    manifest = _manifest(scenario, n_draws, chunk_size, n_log, decimate, variables, seed, lanes)
    if old is None and not _create_text_exclusive(man_path, json.dumps(manifest, indent=1)):
        old = _read_manifest(man_path)  # another process sharing the folder wrote it first
    if old is not None:
        diff = {k: (old.get(k), v) for k, v in manifest.items() if old.get(k) != v}
        if diff:
            raise ValueError(
                f"run_study: the study folder {out_dir!r} holds a study made with other arguments "
                f"({', '.join(f'{k}: {a!r} there, {b!r} now' for k, (a, b) in diff.items())}); "
                "use a new folder or the same arguments"
            )

    n_chunks = -(-n_draws // chunk_size)
    chunk_path = lambda c: os.path.join(out_dir, "chunks", f"chunk_{c:06d}.npz")  # noqa: E731
    mine = [c for c in range(n_chunks) if c % process_count == process_index and not os.path.exists(chunk_path(c))]
    if max_chunks is not None:
        mine = mine[: _check_positive_int("max_chunks", max_chunks, 0)]

    if mine:
        run_chunk = _ChunkRunner(setup, n_log, decimate, variables, devices, lanes, seed)
        bar = _Progress(n_draws, progress)
        done = sum(min(chunk_size, n_draws - c * chunk_size) for c in range(n_chunks) if os.path.exists(chunk_path(c)))
        bar.update(done)
        for c in mine:
            lo = c * chunk_size
            hi = min(lo + chunk_size, n_draws)
            # the last chunk is padded with its last index (results dropped): one compiled shape
            idx = np.minimum(np.arange(lo, lo + chunk_size), hi - 1).astype(np.int32)
            out, flags, t_log = run_chunk(idx)
            out = {k: v[: hi - lo] for k, v in out.items()}
            flags = {k: v[: hi - lo] for k, v in flags.items()}
            _atomic_savez(
                chunk_path(c), draw=np.arange(lo, hi), time_s=t_log,
                **{f"var__{k}": v for k, v in out.items()}, **{f"flag__{k}": v for k, v in flags.items()},
            )  # fmt: skip
            done += hi - lo
            bar.update(done)

    if not all(os.path.exists(chunk_path(c)) for c in range(n_chunks)):
        return None
    result = _collect(out_dir, n_chunks, chunk_path, variables, percentiles, seed, scenario.name, n_draws)
    _save_result(out_dir, result)
    return result


def _collect(out_dir, n_chunks, chunk_path, variables, percentiles, seed, name, n_draws) -> StudyResult:
    """Statistics over the chunk files in global draw order (Welford, one draw at a time)."""
    names = tuple(variables) + ((HORIZONTAL,) if "ins_pos_err_ned_m" in variables else ())
    hist = {}
    flags = {k: np.zeros(n_draws, bool) for k in FAILURE_FLAGS + NOTED_FLAGS}
    time_s = None
    count = 0
    mean = m2 = mx = None
    for c in range(n_chunks):
        with np.load(chunk_path(c)) as z:
            draws = z["draw"]
            if time_s is None:
                time_s = z["time_s"]
            vals = {k: z[f"var__{k}"] for k in variables}
            for k in flags:
                flags[k][draws] = z[f"flag__{k}"]
        if HORIZONTAL in names:
            p = vals["ins_pos_err_ned_m"]
            vals[HORIZONTAL] = np.hypot(p[..., 0], p[..., 1])
        for k in names:
            if k not in hist:
                hist[k] = np.empty((n_draws,) + vals[k].shape[1:], np.float64)
                mean = mean or {}
                m2 = m2 or {}
                mx = mx or {}
                mean[k] = np.zeros(vals[k].shape[1:])
                m2[k] = np.zeros(vals[k].shape[1:])
                mx[k] = np.zeros(vals[k].shape[1:])
            hist[k][draws] = vals[k]
        failed_here = np.zeros(draws.size, bool)
        for f in FAILURE_FLAGS:
            failed_here |= flags[f][draws]
        for j in range(draws.size):
            if failed_here[j]:
                continue
            count += 1
            for k in names:
                x = vals[k][j]
                d = x - mean[k]
                mean[k] = mean[k] + d / count
                m2[k] = m2[k] + d * (x - mean[k])
                mx[k] = np.maximum(mx[k], np.abs(x))
    used = ~np.logical_or.reduce([flags[f] for f in FAILURE_FLAGS])
    failed = [dict(draw=int(i), seed=[seed, int(i)], reasons=[f for f in FAILURE_FLAGS if flags[f][i]])
              for i in np.flatnonzero(~used)]  # fmt: skip
    nan = lambda k: np.full(mean[k].shape, np.nan)  # noqa: E731
    std = {k: np.sqrt(m2[k] / (count - 1)) if count > 1 else nan(k) for k in names}
    rms = {k: np.sqrt(mean[k] ** 2 + m2[k] / count) if count > 0 else nan(k) for k in names}
    if count == 0:
        mean = {k: nan(k) for k in names}
        mx = {k: nan(k) for k in names}
    pct = {k: (np.percentile(hist[k][used], percentiles, axis=0) if count > 0 and percentiles
               else np.full((len(percentiles),) + mean[k].shape, np.nan)) for k in names}  # fmt: skip
    final = {k: hist[k][:, -1] for k in names}
    return StudyResult(
        time_s=np.asarray(time_s), variables=names, rms=rms, mean=mean, std=std, max_abs=mx,
        percentiles=tuple(percentiles), pct=pct, final=final, used=used, flags=flags, failed=failed,
        n_draws=n_draws, n_used=int(count), seed=seed, scenario=name,
    )  # fmt: skip


def result_arrays(r: StudyResult, extra_meta: dict | None = None) -> dict[str, np.ndarray]:
    """The arrays of a study's ``result.npz`` (the one layout :func:`load_result` reads).

    Keys: ``time_s``, ``used``, ``percentiles``, ``<stat>__<variable>`` for stat
    in rms, mean, std, max_abs, pct, final, ``flag__<name>``, and ``meta_json``
    (variables, failed draws, counts, seed, scenario, plus ``extra_meta``).
    """
    arrays = dict(time_s=np.asarray(r.time_s), used=np.asarray(r.used),
                  percentiles=np.asarray(r.percentiles, dtype=np.float64))  # fmt: skip
    for k in r.variables:
        for stat in ("rms", "mean", "std", "max_abs", "pct", "final"):
            arrays[f"{stat}__{k}"] = np.asarray(getattr(r, stat)[k])
    for k, v in r.flags.items():
        arrays[f"flag__{k}"] = np.asarray(v)
    meta = dict(variables=list(r.variables), failed=r.failed, n_draws=int(r.n_draws), n_used=int(r.n_used),
                seed=int(r.seed), scenario=r.scenario, **(extra_meta or {}))  # fmt: skip
    arrays["meta_json"] = np.asarray(json.dumps(meta))
    return arrays


def _save_result(out_dir: str, r: StudyResult) -> None:
    arrays = result_arrays(r)
    _atomic_savez(os.path.join(out_dir, "result.npz"), **arrays)
    _atomic_write_text(os.path.join(out_dir, "summary.txt"), r.summary() + "\n")


def load_result(out_dir: str) -> StudyResult:
    """Read a finished study's ``result.npz`` back into a :class:`StudyResult`."""
    path = os.path.join(out_dir, "result.npz")
    if not os.path.exists(path):
        raise ValueError(f"load_result: no result.npz in {out_dir!r} (is the study finished?)")
    with np.load(path) as z:
        meta = json.loads(str(z["meta_json"]))
        names = tuple(meta["variables"])
        stats = {s: {k: z[f"{s}__{k}"] for k in names} for s in ("rms", "mean", "std", "max_abs", "pct", "final")}
        flags = {k: z[f"flag__{k}"] for k in FAILURE_FLAGS + NOTED_FLAGS}
        return StudyResult(
            time_s=z["time_s"], variables=names, percentiles=tuple(float(p) for p in z["percentiles"]),
            used=z["used"], flags=flags, failed=meta["failed"], n_draws=meta["n_draws"], n_used=meta["n_used"],
            seed=meta["seed"], scenario=meta["scenario"], **stats,
        )  # fmt: skip


def plot_rms(result: StudyResult, path: str | None = None):
    """RMS error curves vs time (position N/E/D and horizontal, velocity, attitude), with percentile bands.

    Returns:
        the matplotlib Figure (saved to ``path`` when given).
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    panels = [(k, u) for k, u in (("ins_pos_err_ned_m", "m"), ("ins_vel_err_ned_mps", "m/s"), ("ins_psi_rad", "mrad"))
              if k in result.variables]  # fmt: skip
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels)), sharex=True, squeeze=False)
    t = result.time_s
    for ax, (k, unit) in zip(axes[:, 0], panels):
        scale = 1e3 if unit == "mrad" else 1.0
        for j, lab in enumerate(("north", "east", "down")):
            ax.plot(t, scale * result.rms[k][:, j], label=f"RMS {lab}")
        if k == "ins_pos_err_ned_m" and HORIZONTAL in result.variables:
            ax.plot(t, result.rms[HORIZONTAL], "k", lw=1.5, label="RMS horizontal")
            if len(result.percentiles) >= 2:
                ax.fill_between(t, result.pct[HORIZONTAL][0], result.pct[HORIZONTAL][-1], color="0.8",
                                label=f"horizontal {result.percentiles[0]:g}–{result.percentiles[-1]:g} %")  # fmt: skip
        ax.set_ylabel(f"{k} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{result.scenario}: {result.n_used} of {result.n_draws} draws")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def linear_prediction(scenario, *, max_time_s: float, decimate: int = 100, stride: int = 10):
    """The external INS' error statistics predicted by the linear error model along the flown truth.

    The scenario's aircraft is flown once (draw 0; the truth does not depend
    on the sensor errors when the loop flies on the true navigation states)
    and logged at every major step; the held ideal IMU samples the external
    INS receives are rebuilt from consecutive true states
    (:func:`jaxnav.sim.ideal_held_sample`, the same function the loop uses);
    then :func:`jaxnav.nav.ins_montecarlo.linear_error_statistics` propagates
    the mean and covariance of the augmented 33-state error model (thesis
    §3.5 sensor errors, :mod:`jaxnav.nav.error_model`) with the scenario's
    :meth:`jaxnav.scenario.Scenario.ins_draw_spec`. ``rms`` of the result is
    sqrt(m² + P_ii), what the RMS of a Monte Carlo study converges to.

    Args:
        scenario: a :class:`jaxnav.scenario.Scenario` with the external INS on,
            flying on the truth, without baro aiding (the linear model is the
            pure-inertial one) and with zero-mean initial INS errors.
        max_time_s: flight time [s].
        decimate: major steps per output time.
        stride: major steps per covariance propagation interval (divides ``decimate``).

    Returns:
        :class:`jaxnav.nav.ins_montecarlo.LinearErrorStatistics` at t = j · decimate · T.
    """
    from jaxnav import rotations, sim
    from jaxnav.nav import ins_montecarlo
    from jaxnav.nav.strapdown import NavState
    from jaxnav.nav.trajectory import Trajectory

    setup = sim.setup_from_scenario(scenario)
    cfg = setup.config
    if not cfg.external_ins or cfg.fly_on_estimated_nav or cfg.baro_aiding:
        raise ValueError(
            "linear_prediction: needs simulation.subsystems.external_ins = true, fly_on_estimated_nav = false and "
            f"baro_aiding = false; got external_ins={cfg.external_ins}, fly_on_estimated_nav={cfg.fly_on_estimated_nav}, "
            f"baro_aiding={cfg.baro_aiding}"
        )
    spec = scenario.ins_draw_spec()
    T = cfg.dt_s
    n = int(round(max_time_s / T))
    if n < 1 or _check_positive_int("decimate", decimate) > n or n % decimate:
        raise ValueError(f"linear_prediction: decimate = {decimate} must divide the {n} major steps of {max_time_s} s")
    log = sim.run(setup, max_time_s=n * T, decimate=1).log
    first = setup.init.nav

    def series(name, x0):
        return jnp.concatenate([jnp.asarray(x0)[None], getattr(log, name)], axis=0)

    e = log.euler_rad
    C = jax.vmap(rotations.euler_to_dcm)(e[:, 0], e[:, 1], e[:, 2])
    navs = NavState(series("lat_rad", first.lat_rad), series("lon_rad", first.lon_rad), series("alt_m", first.alt_m),
                    series("vel_ned_mps", first.vel_ned_mps), jnp.concatenate([first.C_bl[None], C], axis=0))  # fmt: skip
    nav0 = jax.tree_util.tree_map(lambda a: a[:-1], navs)
    nav1 = jax.tree_util.tree_map(lambda a: a[1:], navs)
    f_b, w_ib = jax.jit(jax.vmap(lambda a, b: sim.ideal_held_sample(a, b, T)))(nav0, nav1)
    t_s = jnp.arange(n + 1, dtype=jnp.float64) * T
    z = jnp.zeros((n + 1, 3))
    traj = Trajectory(t_s, navs, None, z, z, z, z, f_b, w_ib, z[:-1], z[:-1])
    stats = jax.jit(ins_montecarlo.linear_error_statistics, static_argnames=("decimate", "stride"))
    return stats(traj, spec, decimate=decimate, stride=stride)
