"""Test configuration: float64, strict dtype promotion, two virtual CPU devices, one compilation cache.

The device count must be set before JAX creates its CPU backend, so it is set
here at import time, before any test module touches ``jax.numpy``.
"""

import atexit
import os
import shutil
import tempfile

import jax

jax.config.update("jax_num_cpu_devices", 2)

# One persistent compilation cache for the whole test session, shared by the xdist workers and the
# subprocesses the tests start (CLI, notebooks): a program that one module compiles and
# ``_release_compiled_programs`` drops is loaded, not compiled, by the next module that needs it.
# A fresh folder per session (made by the first process, inherited through the environment), removed at exit.
if "JAXNAV_TEST_XLA_CACHE" not in os.environ:
    os.environ["JAXNAV_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="jaxnav-test-xla-")
    atexit.register(shutil.rmtree, os.environ["JAXNAV_TEST_XLA_CACHE"], ignore_errors=True)
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.environ["JAXNAV_TEST_XLA_CACHE"])
# the folder ``jaxnav montecarlo`` (and montecarlo.enable_compilation_cache) uses by default: the same one, so a
# study run from the command line in a test neither compiles again what the suite has compiled nor writes to ~/.cache
os.environ.setdefault("JAXNAV_CACHE_DIR", os.environ["JAXNAV_TEST_XLA_CACHE"])
jax.config.update("jax_compilation_cache_dir", os.environ["JAXNAV_TEST_XLA_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

import jaxnav  # noqa: E402,F401  (checks that the package import keeps x64 on)

import hypothesis  # noqa: E402

hypothesis.settings.register_profile("jaxnav", deadline=None, max_examples=60, derandomize=True)
hypothesis.settings.load_profile("jaxnav")


import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every test module's compiled XLA programs when the module is done.

    One process runs the whole suite and compiles many hundreds of programs;
    each keeps its JIT-compiled code mapped, and a long suite otherwise
    approaches the kernel's per-process memory-map limit (vm.max_map_count),
    where the CPU compiler fails. Programs a later module needs are simply
    compiled again.
    """
    yield
    jax.clear_caches()
    gc.collect()


if os.environ.get("JAXNAV_TEST_COMPILE_LOG"):
    # Where the suite's time goes: one line per XLA compilation (test id, function, seconds) appended to the
    # file the variable names, e.g. JAXNAV_TEST_COMPILE_LOG=/tmp/compiles.tsv python -m pytest; off by default.
    import jax.monitoring  # noqa: E402

    def _log_compile(event, duration, **kw):
        if event not in ("/jax/core/compile/backend_compile_duration", "/jax/core/compile/jaxpr_trace_duration",
                         "/jax/compilation_cache/cache_retrieval_time_sec"):
            return
        test = os.environ.get("PYTEST_CURRENT_TEST", "-").split(" ")[0]
        with open(os.environ["JAXNAV_TEST_COMPILE_LOG"], "a", encoding="utf-8") as fh:
            fh.write(f"{test}\t{event.rsplit('/', 1)[-1]}\t{kw.get('fun_name', '-')}\t{duration:.3f}\n")

    jax.monitoring.register_event_duration_secs_listener(_log_compile)
