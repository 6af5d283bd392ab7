"""Test configuration: float64, strict dtype promotion, two virtual CPU devices.

The device count must be set before JAX creates its CPU backend, so it is set
here at import time, before any test module touches ``jax.numpy``.
"""

import jax

jax.config.update("jax_num_cpu_devices", 2)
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
