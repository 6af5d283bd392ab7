"""Monte Carlo studies (jaxnav.studies.montecarlo): determinism, resume, failed draws, statistics.

A short flight (the start of the shipped simple_ins route, tactical-grade IMU
errors and random initial INS errors, 3 s logged every 0.1 s) keeps every
study small; what is checked does not depend on the length.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from jaxnav.studies import montecarlo as mc
from jaxnav import scenario as S
from jaxnav import sim
from jaxnav.studies.setup import closed_loop_setup

N_DRAWS = 12
T_S = 3.0
DECIMATE = 10
LANES = 4  # draws per compiled call in these small studies


def _random_errors_scenario():
    d = S.scenario_to_dict(S.load_example("simple_ins"))
    d["name"] = "mc_short"
    d["sensors"]["imu"] = {"preset": "tactical"}
    d["initial_ins_errors"] = {
        "position_m": {"mean": [0.0, 0.0, 0.0], "std": [5.0, 5.0, 2.0]},
        "velocity_mps": {"mean": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.05]},
        "attitude_deg": {"mean": [0.0, 0.0, 0.0], "std": [0.01, 0.01, 0.05]},
    }
    d["montecarlo"]["seed"] = 11
    return S.scenario_from_dict(d)


SCENARIO = _random_errors_scenario()


def _study(tmp_path, name, **kw):
    kw.setdefault("max_time_s", T_S)
    kw.setdefault("decimate", DECIMATE)
    kw.setdefault("progress", False)
    kw.setdefault("lanes", LANES)
    return mc.run_study(SCENARIO, kw.pop("n_draws", N_DRAWS), str(tmp_path / name), **kw)


def _assert_identical(a: mc.StudyResult, b: mc.StudyResult):
    assert a.variables == b.variables
    np.testing.assert_array_equal(a.time_s, b.time_s)
    np.testing.assert_array_equal(a.used, b.used)
    for stat in ("rms", "mean", "std", "max_abs", "pct", "final"):
        for k in a.variables:
            x, y = getattr(a, stat)[k], getattr(b, stat)[k]
            assert np.array_equal(x, y, equal_nan=True), (stat, k, np.max(np.abs(x - y)))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """1 device, chunks of 4 draws."""
    return mc.run_study(SCENARIO, N_DRAWS, str(tmp_path_factory.mktemp("mc") / "ref"), max_time_s=T_S,
                        decimate=DECIMATE, chunk_size=4, lanes=LANES, devices=jax.devices()[:1], progress=False)  # fmt: skip


def test_statistics_equal_numpy_over_single_runs(reference):
    """RMS, mean, std, max and percentiles equal NumPy over N independent single-trajectory runs."""
    setup = closed_loop_setup(SCENARIO)
    key = jax.random.key(11)
    runs = [sim.run(setup, max_time_s=T_S, decimate=DECIMATE, key=key, draw_index=i) for i in range(N_DRAWS)]
    pos = np.stack([np.asarray(r.log.ins_pos_err_ned_m) for r in runs])
    psi = np.stack([np.asarray(r.log.ins_psi_rad) for r in runs])
    assert reference.n_used == N_DRAWS and not reference.failed
    np.testing.assert_allclose(reference.time_s, np.asarray(runs[0].log.time_s))
    for name, x in (("ins_pos_err_ned_m", pos), ("ins_psi_rad", psi)):
        scale = np.max(np.abs(x))
        np.testing.assert_allclose(reference.final[name], x[:, -1], rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(reference.mean[name], x.mean(axis=0), rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(reference.std[name], x.std(axis=0, ddof=1), rtol=1e-7, atol=1e-12 * scale)
        np.testing.assert_allclose(reference.rms[name], np.sqrt((x**2).mean(axis=0)), rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(reference.max_abs[name], np.abs(x).max(axis=0), rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(reference.pct[name], np.percentile(x, [5.0, 50.0, 95.0], axis=0), rtol=1e-9,
                                   atol=1e-12 * scale)  # fmt: skip
    h = np.hypot(pos[..., 0], pos[..., 1])
    np.testing.assert_allclose(reference.rms[mc.HORIZONTAL], np.sqrt((h**2).mean(axis=0)), rtol=1e-9)
    # the draws really are random: position errors differ from draw to draw
    assert np.std(reference.final["ins_pos_err_ned_m"][:, 0]) > 0.5


def test_bit_identical_whatever_the_device_count_and_chunk_size(tmp_path, reference):
    two = _study(tmp_path, "two_devices", chunk_size=8, devices=jax.devices()[:2])
    _assert_identical(reference, two)
    # the per-device programs are plain XLA code: no LAPACK custom call, whose batched kernels wait on
    # XLA's shared CPU thread pool and stalled two devices running 8192 lanes each (benchmarks/RESULTS.md)
    texts = [prog.as_text() for prog in mc._PROGRAMS.values()]
    assert texts and all("ENTRY" in t and 'custom_call_target="lapack' not in t for t in texts)
    # resume with the stored result file
    _assert_identical(reference, mc.load_result(str(tmp_path / "two_devices")))


def _cli(args, env_extra=None, **popen):
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.Popen([sys.executable, "-m", "jaxnav", "montecarlo", *args], env=env, **popen)


def _write_scenario(tmp_path):
    path = tmp_path / "mc_short.toml"
    S.save_scenario(SCENARIO, str(path))
    return str(path)


@pytest.fixture(scope="module")
def cache_dir():
    """The suite's persistent compilation cache (tests/conftest.py): the subprocesses load the 1-device program
    that the ``reference`` study compiled in this process instead of compiling it again."""
    return os.environ["JAXNAV_TEST_XLA_CACHE"]


def test_four_devices_and_two_processes_give_the_same_bits(tmp_path, reference, cache_dir):
    scen = _write_scenario(tmp_path)
    common = [scen, "-n", str(N_DRAWS), "--max-time", str(T_S), "--decimate", str(DECIMATE), "--quiet", "--lanes", "4",
              "--cache-dir", cache_dir]  # fmt: skip
    # 4 virtual CPU devices, chunks of 16 (it fills the persistent compilation cache the next two reuse)
    p4 = _cli(common + ["--out", str(tmp_path / "four"), "--devices", "4", "--chunk", "16"],
              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    out, err = p4.communicate(timeout=600)
    assert p4.returncode == 0, err[-3000:]
    # two processes under jax.distributed sharing one study folder, 1 device each, chunks of 4: each takes
    # its share from jax.process_index() / jax.process_count()
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    procs = [_cli(common + ["--out", str(tmp_path / "shared"), "--devices", "1", "--chunk", "4",
                            "--process-index", str(i), "--process-count", "2", "--coordinator", f"localhost:{port}"],
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]  # fmt: skip
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    _assert_identical(reference, mc.load_result(str(tmp_path / "four")))
    # the last process to finish wrote the result; the other reported its share done
    _assert_identical(reference, mc.load_result(str(tmp_path / "shared")))
    with open(tmp_path / "shared" / "manifest.json") as fh:
        assert json.load(fh)["chunk_size"] == 4


def test_interrupted_study_resumes_to_the_same_statistics(tmp_path, reference, cache_dir):
    """SIGINT, then kill -9, then a restart with the same command: equal to the uninterrupted study."""
    scen = _write_scenario(tmp_path)
    out_dir = tmp_path / "resumed"
    cmd = [scen, "-n", str(N_DRAWS), "--max-time", str(T_S), "--decimate", str(DECIMATE), "--chunk", "4", "--lanes", "4",
           "--devices", "1", "--out", str(out_dir), "--progress", "--cache-dir", cache_dir]  # fmt: skip
    chunks = out_dir / "chunks"

    def wait_for_chunks(p, n, timeout=300):
        t0 = time.time()
        while time.time() - t0 < timeout:
            if chunks.exists() and len([f for f in os.listdir(chunks) if f.startswith("chunk_")]) >= n:
                return
            if p.poll() is not None:
                return
            time.sleep(0.05)
        raise AssertionError("no chunk written in time")

    # 1. Ctrl-C after the first chunk: a clean exit (130) that says how to resume
    p = _cli(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_chunks(p, 1)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    done = sorted(f for f in os.listdir(chunks) if f.startswith("chunk_"))
    if len(done) < 3:  # interrupted before the end
        assert p.returncode == 130 and "resume" in err, (p.returncode, err[-2000:])
    # 2. kill -9 while it continues
    p = _cli(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_chunks(p, len(done) + 1)
    if p.poll() is None:
        p.kill()
    p.wait(timeout=60)
    # a killed writer can leave a temporary file behind, never a partial chunk: every chunk file loads
    for f in os.listdir(chunks):
        if f.startswith("chunk_"):
            np.load(chunks / f)["draw"]
    # 3. finish in this process (same arguments) and compare with the uninterrupted study
    res = mc.run_study(SCENARIO, N_DRAWS, str(out_dir), max_time_s=T_S, decimate=DECIMATE, chunk_size=4, lanes=LANES,
                       devices=jax.devices()[:1], progress=False)  # fmt: skip
    _assert_identical(reference, res)


def test_max_chunks_and_a_mismatched_folder(tmp_path, reference):
    out = tmp_path / "budget"
    r1 = mc.run_study(SCENARIO, N_DRAWS, str(out), max_time_s=T_S, decimate=DECIMATE, chunk_size=4, lanes=LANES,
                      devices=jax.devices()[:1], progress=False, max_chunks=2)  # fmt: skip
    assert r1 is None and len(os.listdir(out / "chunks")) == 2
    with pytest.raises(ValueError, match="other arguments.*n_draws"):
        mc.run_study(SCENARIO, N_DRAWS + 1, str(out), max_time_s=T_S, decimate=DECIMATE, chunk_size=4, lanes=LANES,
                     devices=jax.devices()[:1], progress=False)  # fmt: skip
    r2 = mc.run_study(SCENARIO, N_DRAWS, str(out), max_time_s=T_S, decimate=DECIMATE, lanes=LANES,
                      devices=jax.devices()[:1], progress=False)  # chunk size taken from the folder  # fmt: skip
    _assert_identical(reference, r2)


def test_manifest_is_written_by_exactly_one_of_several_racing_processes(tmp_path):
    """Processes starting one shared study at once: one writes the manifest, the rest read it whole."""
    import concurrent.futures as cf

    path = str(tmp_path / "manifest.json")
    texts = [json.dumps({"writer": i, "pad": "x" * 100_000}) for i in range(16)]
    with cf.ThreadPoolExecutor(8) as pool:
        wrote = list(pool.map(lambda t: mc._create_text_exclusive(path, t), texts))
    assert sum(wrote) == 1
    assert mc._read_manifest(path) == json.loads(texts[wrote.index(True)])
    assert sorted(os.listdir(tmp_path)) == ["manifest.json"]  # no temporary files left behind


def test_failed_draws_are_counted_listed_and_kept_out_of_the_statistics(tmp_path):
    """Flying on the estimate with large initial altitude errors: the draws that think they are too high crash."""
    d = S.scenario_to_dict(SCENARIO)
    d["name"] = "mc_crash"
    d["terrain"] = {"name": "flat", "flat_height_m": 0.0, "flat_bounds_deg": [35.0, 38.0, -86.0, -83.0]}
    d["initial"]["alt_m"] = 60.0
    d["route"] = [dict(name="near", lat_deg=36.2321, lon_deg=-84.3462, alt_m=60.0, airspeed_mps=200.0),
                  dict(name="far", lat_deg=36.5, lon_deg=-84.3462, alt_m=60.0, airspeed_mps=200.0)]  # fmt: skip
    # initial altitude errors of 150 m (1σ): a draw whose estimate is more than 60 m too high descends into the ground
    d["initial_ins_errors"]["position_m"] = {"mean": [0.0, 0.0, 0.0], "std": [0.0, 0.0, 150.0]}
    d["simulation"]["subsystems"]["fly_on_estimated_nav"] = True
    d["simulation"]["subsystems"]["gcas"] = False
    d["gcas"]["enabled"] = False
    sc = S.scenario_from_dict(d)
    n = 8
    res = mc.run_study(sc, n, str(tmp_path / "crash"), max_time_s=25.0, decimate=DECIMATE, chunk_size=8, lanes=8,
                       progress=False)  # fmt: skip
    crashed = res.flags["crashed"]
    assert 0 < crashed.sum() < n  # some, not all (2 of 8 with this seed)
    # exactly the draws that started with the estimate more than 60 m too high (δp_D < −60 m)
    too_high = res.final["ins_pos_err_ned_m"][:, 2] < -60.0
    np.testing.assert_array_equal(crashed, too_high)
    assert res.n_used == n - int((crashed | res.flags["nonfinite"] | res.flags["supervisor_warning"]).sum())
    assert sorted(f["draw"] for f in res.failed) == sorted(np.flatnonzero(~res.used).tolist())
    assert all(f["seed"] == [sc.montecarlo.seed, f["draw"]] and "crashed" in f["reasons"] for f in res.failed)
    # the statistics are those of the used draws only
    x = res.final["ins_pos_err_ned_m"][res.used]
    np.testing.assert_allclose(res.rms["ins_pos_err_ned_m"][-1], np.sqrt((x**2).mean(axis=0)), rtol=1e-9)
    text = res.summary()
    assert "excluded from the statistics" in text and f"crashed: {int(crashed.sum())}" in text


def test_bad_arguments_raise_value_errors(tmp_path):
    with pytest.raises(ValueError, match="n_draws"):
        mc.run_study(SCENARIO, 0, str(tmp_path / "x"))
    with pytest.raises(ValueError, match="unknown variables"):
        mc.run_study(SCENARIO, 2, str(tmp_path / "x"), variables=("position",))
    with pytest.raises(ValueError, match="multiple of lanes"):
        mc.run_study(SCENARIO, 4, str(tmp_path / "x"), chunk_size=6, lanes=4, max_time_s=1.0)
    with pytest.raises(ValueError, match="process_index"):
        mc.run_study(SCENARIO, 4, str(tmp_path / "x"), process_index=2, process_count=2)
    with pytest.raises(ValueError, match="scenario"):
        mc.run_study("simple_ins", 4, str(tmp_path / "x"))


# --- Monte Carlo RMS vs the linear-model covariance ---------------------------------------

COV_DRAWS = 256
COV_T_S = 90.0


@pytest.mark.slow  # long physical validation: python -m pytest -m slow (CI runs it)
def test_monte_carlo_rms_agrees_with_the_linear_covariance_within_sampling_error(tmp_path):
    """simple_ins route, 90 s, random sensor errors: RMS over 256 draws vs sqrt(m² + P) of the linear model.

    The shipped scenario's 'thesis' IMU preset is deterministic (every draw the
    same), so the study swaps in the tactical preset (random biases, scale
    factors, misalignments, noise and drifts) and random initial errors.
    Sampling error: for a zero-mean Gaussian component the RMS over N draws
    has a relative standard deviation ≈ 1/√(2N) = 4.4 % for N = 256 (less
    when the mean is not zero); the bound is 4 of those, 17.7 %, at every
    logged time after the first 10 s, and the average ratio over time and
    components must be within 3 %. Measured (90 s): largest deviations
    4.6 % (position), 5.6 % (velocity), 9.2 % (attitude); mean ratios
    0.995, 0.989, 1.037.
    """
    sc = _random_errors_scenario()
    pred = mc.linear_prediction(sc, max_time_s=COV_T_S, decimate=100, stride=10)
    res = mc.run_study(sc, COV_DRAWS, str(tmp_path / "cov"), max_time_s=COV_T_S, decimate=100, lanes=64,
                       progress=False)  # fmt: skip
    assert res.n_used == COV_DRAWS
    np.testing.assert_allclose(res.time_s, np.asarray(pred.t_s), rtol=0, atol=1e-9)
    bound = 4.0 / np.sqrt(2.0 * COV_DRAWS)
    late = res.time_s > 10.0
    ratios = []
    for name, lin in (("ins_pos_err_ned_m", pred.rms.pos_ned_m), ("ins_vel_err_ned_mps", pred.rms.vel_ned_mps),
                      ("ins_psi_rad", pred.rms.psi_rad)):  # fmt: skip
        ratio = res.rms[name][late] / np.asarray(lin)[late]
        assert np.all(np.abs(ratio - 1.0) <= bound), (name, float(np.abs(ratio - 1.0).max()))
        ratios.append(ratio)
    mean_ratio = float(np.mean(ratios))
    assert abs(mean_ratio - 1.0) <= 0.03, mean_ratio


# --- robust study folders --------------------------------------------------------------------


def test_a_corrupt_chunk_is_named_and_computed_again(tmp_path, reference):
    out = tmp_path / "corrupt"
    _study(tmp_path, "corrupt", chunk_size=4, devices=jax.devices()[:1])
    victim = out / "chunks" / "chunk_000001.npz"
    victim.write_bytes(victim.read_bytes()[:200])  # truncated, as by a full disk outside jaxnav
    with pytest.warns(RuntimeWarning, match="chunk_000001.npz.*computed again"):
        res = _study(tmp_path, "corrupt", chunk_size=4, devices=jax.devices()[:1])
    _assert_identical(reference, res)


def test_chunks_claimed_by_a_live_process_are_left_to_it_and_stale_claims_are_taken_over(tmp_path, reference):
    out = tmp_path / "claims"
    os.makedirs(out / "claims")
    live = dict(pid=os.getppid(), host=socket.gethostname(), time=time.time())  # the parent process is alive
    (out / "claims" / "claim_000001.json").write_text(json.dumps(live))
    res = _study(tmp_path, "claims", chunk_size=4, devices=jax.devices()[:1])
    assert res is None  # chunk 1 is another live process' work
    assert sorted(os.listdir(out / "chunks")) == ["chunk_000000.npz", "chunk_000002.npz"]
    # the owner is gone: a pid that does not exist on this host
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / "claims" / "claim_000001.json").write_text(json.dumps(dict(live, pid=dead.pid)))
    res = _study(tmp_path, "claims", chunk_size=4, devices=jax.devices()[:1])
    _assert_identical(reference, res)
    assert os.listdir(out / "claims") == []  # released after the chunk
    # a claim older than the timeout is stale whoever holds it; a fresh live one is not
    path = str(tmp_path / "claim.json")
    with open(path, "w") as fh:
        fh.write(json.dumps(live))
    assert not mc._try_claim(path, 3600.0)
    os.utime(path, (time.time() - 7200.0, time.time() - 7200.0))
    assert mc._try_claim(path, 3600.0)
    assert json.loads(open(path).read())["pid"] == os.getpid()


def test_racing_claims_give_each_chunk_to_exactly_one_claimant(tmp_path):
    import concurrent.futures as cf

    # 16 claimants of one free chunk at once (O_CREAT | O_EXCL): exactly one gets it
    path = str(tmp_path / "claim_000000.json")
    barrier = __import__("threading").Barrier(16)

    def claim(_):
        barrier.wait()
        fd_free = mc._try_claim(path, 3600.0)
        return fd_free

    with cf.ThreadPoolExecutor(16) as pool:
        # this process' own claims count as its leftovers, so the threads pose as one live other process
        # once the file exists: patch the staleness check to "live" for the race
        orig = mc._claim_is_stale
        mc._claim_is_stale = lambda p, t: (False, "")
        try:
            got = list(pool.map(claim, range(16)))
        finally:
            mc._claim_is_stale = orig
    assert sum(got) == 1
    # a claim held by another live pid is never taken
    other = json.dumps(dict(pid=os.getppid(), host=socket.gethostname(), time=time.time()))
    with open(path, "w") as fh:
        fh.write(other)
    with cf.ThreadPoolExecutor(8) as pool:
        assert not any(pool.map(lambda _: mc._try_claim(path, 3600.0), range(16)))


def test_default_chunk_checkpoints_about_every_minute_in_several_chunks():
    # 256 draws of 600 s at T = 0.01 s (60 000 steps), 64 lanes on 1 device: 100 draws a minute at 1e5 steps/s
    c = mc.default_chunk_size(256, 60_000, 64)
    assert c == 64 and -(-256 // c) == 4
    # short flights: the time rule allows the whole study, the several-chunks rule cuts it in four
    assert mc.default_chunk_size(256, 100, 64) == 64
    assert mc.default_chunk_size(4096, 1000, 64) == 1024
    # the time rule: 10 000 draws of 30 000 steps on 2 devices of 64 lanes: 400 a minute → 384 (a multiple of 128)
    assert mc.default_chunk_size(10_000, 30_000, 128, n_devices=2) == 384
    # never below one quantum, never more than the draws rounded up to one
    assert mc.default_chunk_size(3, 10**7, 4) == 4


def test_scenario_chunk_size_and_decimation_act(tmp_path, reference):
    d = S.scenario_to_dict(SCENARIO)
    d["montecarlo"]["chunk_size"] = 8
    sc = S.scenario_from_dict(d)
    res = mc.run_study(sc, N_DRAWS, str(tmp_path / "chunk8"), max_time_s=T_S, decimate=DECIMATE, lanes=LANES,
                       devices=jax.devices()[:1], progress=False)  # fmt: skip
    with open(tmp_path / "chunk8" / "manifest.json") as fh:
        assert json.load(fh)["chunk_size"] == 8
    assert sorted(os.listdir(tmp_path / "chunk8" / "chunks")) == ["chunk_000000.npz", "chunk_000001.npz"]
    _assert_identical(reference, res)
    d["montecarlo"]["chunk_size"] = 6
    with pytest.raises(ValueError, match="montecarlo.chunk_size = 6 must be a multiple of lanes = 4"):
        mc.run_study(S.scenario_from_dict(d), N_DRAWS, str(tmp_path / "chunk6"), max_time_s=T_S, decimate=DECIMATE,
                     lanes=LANES, progress=False)  # fmt: skip
    assert not (tmp_path / "chunk6").exists()
    # decimation 3: statistics every 3rd logged sample of the reference (same draws, same times)
    d["montecarlo"].pop("chunk_size")
    d["montecarlo"]["decimation"] = 3
    dec = mc.run_study(S.scenario_from_dict(d), N_DRAWS, str(tmp_path / "dec3"), max_time_s=T_S, decimate=DECIMATE,
                       lanes=LANES, devices=jax.devices()[:1], progress=False)  # fmt: skip
    keep = [int(np.argmin(np.abs(reference.time_s - t))) for t in dec.time_s]
    assert len(dec.time_s) == (len(reference.time_s) - 1) // 3 + 1  # t = 0 and every 3rd logged time after it
    np.testing.assert_allclose(dec.time_s, reference.time_s[keep], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(dec.time_s), 3 * DECIMATE * 0.01, rtol=1e-9)
    for k in reference.variables:
        np.testing.assert_allclose(dec.rms[k], reference.rms[k][keep], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(dec.final[k], reference.final[k], rtol=1e-9, atol=1e-12)


def test_identical_draws_are_refused_unless_forced(tmp_path):
    shipped = S.load_example("simple_ins")  # thesis IMU preset: fixed errors, no noise, zero initial errors
    assert "std is zero" in mc.identical_draws_reason(shipped)
    assert mc.identical_draws_reason(SCENARIO) is None
    d = S.scenario_to_dict(SCENARIO)
    d["simulation"]["subsystems"]["external_ins"] = False
    assert "external INS is off" in mc.identical_draws_reason(S.scenario_from_dict(d))
    with pytest.raises(ValueError, match="identical because .*force=True"):
        mc.run_study(shipped, 4, str(tmp_path / "same"), max_time_s=T_S, decimate=DECIMATE, lanes=LANES)
    assert not (tmp_path / "same").exists()
    res = mc.run_study(shipped, 4, str(tmp_path / "same"), max_time_s=T_S, decimate=DECIMATE, lanes=LANES,
                       devices=jax.devices()[:1], progress=False, force=True)  # fmt: skip
    assert np.all(res.std["ins_pos_err_ned_m"] == 0.0)  # what the refusal protects against
    assert "all draws are identical because" in res.summary()
    assert "flight time 3 s: given" in res.summary()
    assert mc.load_result(str(tmp_path / "same")).identical_reason == res.identical_reason


def test_bad_time_and_folder_arguments_raise_before_anything_is_created(tmp_path):
    for bad in (float("inf"), -5.0, float("nan")):
        with pytest.raises(ValueError, match="max_time_s"):
            _study(tmp_path, "t", max_time_s=bad)
    with pytest.raises(ValueError, match="multiple of lanes"):
        _study(tmp_path, "c", chunk_size=10)
    assert not (tmp_path / "t").exists() and not (tmp_path / "c").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        _study(tmp_path, "file")
