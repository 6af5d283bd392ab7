"""Tests of jaxnav.math.interp against numpy.interp, scipy's RegularGridInterpolator,
exact reproduction of (bi)linear functions, and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.interpolate import RegularGridInterpolator

from jaxnav.math.interp import interp1d, interp2d, segment


def _axis(rng, n, lo=-3.0, hi=5.0):
    """Strictly increasing, deliberately non-uniform breakpoints."""
    steps = rng.uniform(0.2, 2.0, size=n - 1)
    return lo + np.concatenate([[0.0], np.cumsum(steps)]) * (hi - lo) / steps.sum()


def _queries(rng, xp, n_random=200):
    """Random inside points, every breakpoint, the ends, and points outside."""
    span = xp[-1] - xp[0]
    inside = rng.uniform(xp[0], xp[-1], size=n_random)
    outside = np.concatenate(
        [rng.uniform(xp[0] - span, xp[0], size=20), rng.uniform(xp[-1], xp[-1] + span, size=20)]
    )
    return np.concatenate([inside, xp, [xp[0], xp[-1]], outside])


def _scipy_extrapolating(*axes, fp):
    """scipy's linear interpolator with linear extrapolation outside the grid."""
    return RegularGridInterpolator(axes, fp, method="linear", bounds_error=False, fill_value=None)


@pytest.fixture
def rng():
    return np.random.default_rng(19990601)


_interp1d_jit = jax.jit(interp1d, static_argnames="edge")
_interp2d_jit = jax.jit(interp2d, static_argnames="edge")


# --- values ------------------------------------------------------------------------


def test_interp1d_clamp_equals_numpy_interp(rng):
    xp = _axis(rng, 9)
    fp = rng.normal(size=9)
    x = _queries(rng, xp)
    got = _interp1d_jit(jnp.asarray(x), jnp.asarray(xp), jnp.asarray(fp))
    np.testing.assert_allclose(got, np.interp(x, xp, fp), rtol=1e-13, atol=1e-13)
    # At the breakpoints the table values come back exactly.
    at_breakpoints = _interp1d_jit(jnp.asarray(xp), jnp.asarray(xp), jnp.asarray(fp))
    np.testing.assert_array_equal(at_breakpoints, fp)


def test_interp1d_extrapolate_equals_scipy_linear_extrapolation(rng):
    xp = _axis(rng, 7)
    fp = rng.normal(size=7)
    x = _queries(rng, xp)
    ref = _scipy_extrapolating(xp, fp=fp)
    got = _interp1d_jit(jnp.asarray(x), jnp.asarray(xp), jnp.asarray(fp), edge="extrapolate")
    np.testing.assert_allclose(got, ref(x[:, None]), rtol=1e-12, atol=1e-12)


def test_interp1d_extrapolate_reproduces_a_straight_line_everywhere(rng):
    xp = _axis(rng, 6)
    x = _queries(rng, xp)
    got = interp1d(x, xp, 0.7 - 2.5 * xp, edge="extrapolate")
    np.testing.assert_allclose(got, 0.7 - 2.5 * x, rtol=1e-12, atol=1e-12)


def test_interp2d_extrapolate_equals_scipy_regular_grid_interpolator(rng):
    xp, yp = _axis(rng, 7), _axis(rng, 5, lo=0.0, hi=30.0)
    fp = rng.normal(size=(7, 5))
    qx, qy = _queries(rng, xp), _queries(rng, yp)
    # Every x query with a shuffled y query, plus the full breakpoint grid.
    gx, gy = np.meshgrid(xp, yp, indexing="ij")
    x = np.concatenate([qx, gx.ravel()])
    y = np.concatenate([rng.permutation(np.resize(qy, qx.size)), gy.ravel()])
    ref = _scipy_extrapolating(xp, yp, fp=fp)
    got = _interp2d_jit(*(jnp.asarray(a) for a in (x, y, xp, yp, fp)), edge="extrapolate")
    np.testing.assert_allclose(got, ref(np.stack([x, y], axis=-1)), rtol=1e-12, atol=1e-12)


def test_interp2d_clamp_equals_scipy_on_clipped_inputs(rng):
    xp, yp = _axis(rng, 6), _axis(rng, 8, lo=-1.0, hi=1.0)
    fp = rng.normal(size=(6, 8))
    x = _queries(rng, xp)
    y = rng.permutation(np.resize(_queries(rng, yp), x.size))
    ref = RegularGridInterpolator((xp, yp), fp, method="linear")
    clipped = np.stack([np.clip(x, xp[0], xp[-1]), np.clip(y, yp[0], yp[-1])], axis=-1)
    got = _interp2d_jit(*(jnp.asarray(a) for a in (x, y, xp, yp, fp)))
    np.testing.assert_allclose(got, ref(clipped), rtol=1e-12, atol=1e-12)


def test_interp2d_per_axis_edge_tuple_clamps_only_the_named_axis(rng):
    xp, yp = _axis(rng, 5), _axis(rng, 4)
    fp = rng.normal(size=(5, 4))
    x = _queries(rng, xp)
    y = rng.permutation(np.resize(_queries(rng, yp), x.size))
    ref = _scipy_extrapolating(xp, yp, fp=fp)
    got = interp2d(x, y, xp, yp, fp, edge=("clamp", "extrapolate"))
    expected = ref(np.stack([np.clip(x, xp[0], xp[-1]), y], axis=-1))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    got = interp2d(x, y, xp, yp, fp, edge=("extrapolate", "clamp"))
    expected = ref(np.stack([x, np.clip(y, yp[0], yp[-1])], axis=-1))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_interp2d_extrapolate_reproduces_a_bilinear_function_everywhere(rng):
    xp, yp = _axis(rng, 5), _axis(rng, 6)
    gx, gy = np.meshgrid(xp, yp, indexing="ij")

    def f(x, y):
        return 1.5 - 0.5 * x + 2.0 * y + 0.25 * x * y

    x = _queries(rng, xp)
    y = rng.permutation(np.resize(_queries(rng, yp), x.size))
    got = interp2d(x, y, xp, yp, f(gx, gy), edge="extrapolate")
    np.testing.assert_allclose(got, f(x, y), rtol=1e-11, atol=1e-11)


@given(
    steps=st.lists(st.floats(0.05, 10.0), min_size=5, max_size=5),
    values=st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6),
    where=st.floats(-0.5, 1.5),
)
def test_interp1d_clamp_equals_numpy_interp_property(steps, values, where):
    xp = np.concatenate([[0.0], np.cumsum(steps)])
    fp = np.asarray(values)
    x = xp[0] + where * (xp[-1] - xp[0])
    got = _interp1d_jit(jnp.asarray(x), jnp.asarray(xp), jnp.asarray(fp))
    np.testing.assert_allclose(got, np.interp(x, xp, fp), rtol=1e-12, atol=1e-9)


# --- gradients ---------------------------------------------------------------------


def test_interp2d_gradient_wrt_table_equals_bilinear_weights_and_finite_differences(rng):
    xp = np.array([0.0, 1.0, 3.0, 4.0])
    yp = np.array([-2.0, 0.0, 5.0])
    fp = rng.normal(size=(4, 3))
    x, y = 1.5, 1.0  # cell [1, 3] x [0, 5]: t = 0.25, u = 0.2
    grad = jax.grad(lambda table: interp2d(x, y, xp, yp, table))(jnp.asarray(fp))
    weights = np.zeros((4, 3))
    weights[1, 1], weights[2, 1] = 0.75 * 0.8, 0.25 * 0.8
    weights[1, 2], weights[2, 2] = 0.75 * 0.2, 0.25 * 0.2
    np.testing.assert_allclose(grad, weights, rtol=1e-14, atol=1e-15)
    step = 1e-3
    fd = np.zeros_like(fp)
    for k in range(4):
        for m in range(3):
            e = np.zeros_like(fp)
            e[k, m] = step
            plus, minus = interp2d(x, y, xp, yp, fp + e), interp2d(x, y, xp, yp, fp - e)
            fd[k, m] = (plus - minus) / (2 * step)
    np.testing.assert_allclose(grad, fd, rtol=1e-9, atol=1e-12)


def test_interp1d_gradient_wrt_table_matches_finite_differences_outside_axis(rng):
    xp = _axis(rng, 5)
    fp = rng.normal(size=5)
    for edge in ("clamp", "extrapolate"):
        for x in (xp[0] - 1.3, 0.5 * (xp[1] + xp[2]), xp[-1] + 0.8):
            grad = jax.grad(lambda table: interp1d(x, xp, table, edge=edge))(jnp.asarray(fp))
            fd = np.array(
                [
                    (
                        interp1d(x, xp, fp + 1e-3 * e, edge=edge)
                        - interp1d(x, xp, fp - 1e-3 * e, edge=edge)
                    )
                    / 2e-3
                    for e in np.eye(5)
                ]
            )
            np.testing.assert_allclose(grad, fd, rtol=1e-9, atol=1e-12)


def test_interp1d_gradient_wrt_x_inside_segments_matches_finite_differences(rng):
    xp = _axis(rng, 8)
    fp = rng.normal(size=8)
    # Segment midpoints, so a small step never crosses a breakpoint.
    x = jnp.asarray(0.5 * (xp[:-1] + xp[1:]))
    for edge in ("clamp", "extrapolate"):
        grad = jax.vmap(jax.grad(lambda x: interp1d(x, xp, fp, edge=edge)))(x)
        h = 1e-5
        fd = (interp1d(x + h, xp, fp, edge=edge) - interp1d(x - h, xp, fp, edge=edge)) / (2 * h)
        np.testing.assert_allclose(grad, fd, rtol=1e-7)


def test_interp1d_gradient_wrt_x_at_breakpoints_is_right_hand_slope():
    xp = np.array([0.0, 1.0, 3.0, 4.0])
    fp = np.array([0.0, 2.0, 1.0, 5.0])
    slopes = np.diff(fp) / np.diff(xp)  # 2, -0.5, 4
    dfdx = jax.vmap(jax.grad(lambda x: interp1d(x, xp, fp)))
    # xp[0..2]: slope of the segment to the right; xp[3] (last): the last segment.
    np.testing.assert_allclose(dfdx(jnp.asarray(xp)), [2.0, -0.5, 4.0, 4.0], rtol=1e-14)
    np.testing.assert_allclose(dfdx(jnp.asarray(xp))[:3], slopes, rtol=1e-14)
    # Clamped: flat (zero derivative) outside the axis.
    np.testing.assert_array_equal(dfdx(jnp.array([-1.0, 4.5])), [0.0, 0.0])
    dfdx_ex = jax.vmap(jax.grad(lambda x: interp1d(x, xp, fp, edge="extrapolate")))
    np.testing.assert_allclose(dfdx_ex(jnp.array([-1.0, 4.5])), [2.0, 4.0], rtol=1e-14)


def test_interp2d_gradient_wrt_query_and_breakpoints_match_finite_differences(rng):
    xp, yp = _axis(rng, 5), _axis(rng, 4)
    fp = rng.normal(size=(5, 4))
    x, y = 0.37 * xp[1] + 0.63 * xp[2], 0.81 * yp[2] + 0.19 * yp[3]

    def f(args):
        x, y, xp, yp = args
        return interp2d(x, y, xp, yp, fp)

    args = (jnp.asarray(x), jnp.asarray(y), jnp.asarray(xp), jnp.asarray(yp))
    grads = jax.grad(f)(args)
    h = 1e-6
    for k, (arg, grad) in enumerate(zip(args, grads)):
        flat = np.asarray(arg, dtype=float).ravel()
        fd = []
        for m in range(flat.size):
            e = np.zeros_like(flat)
            e[m] = h
            plus = list(args)
            minus = list(args)
            plus[k] = jnp.asarray((flat + e).reshape(np.shape(arg)))
            minus[k] = jnp.asarray((flat - e).reshape(np.shape(arg)))
            fd.append((f(plus) - f(minus)) / (2 * h))
        np.testing.assert_allclose(np.ravel(grad), fd, rtol=1e-6, atol=1e-9)


# --- transformations, compilation, dtypes, shapes ----------------------------------


def test_vmap_equals_python_loop_and_jit_equals_eager(rng):
    xp, yp = _axis(rng, 6), _axis(rng, 5)
    fp = jnp.asarray(rng.normal(size=(6, 5)))
    x = rng.uniform(-4.0, 6.0, size=12)
    y = rng.uniform(-4.0, 6.0, size=12)
    batched = jax.vmap(lambda a, b: interp2d(a, b, xp, yp, fp, edge="extrapolate"))(x, y)
    loop = np.array(
        [interp2d(float(a), float(b), xp, yp, fp, edge="extrapolate") for a, b in zip(x, y)]
    )
    np.testing.assert_allclose(batched, loop, rtol=1e-14)
    jitted = _interp2d_jit(jnp.asarray(x), jnp.asarray(y), xp, yp, fp, edge="extrapolate")
    np.testing.assert_allclose(jitted, loop, rtol=1e-14)
    # vmap over tables as well (one table per batch member).
    tables = jnp.asarray(rng.normal(size=(3, 6, 5)))
    per_table = jax.vmap(lambda t: interp2d(x[0], y[0], xp, yp, t))(tables)
    one_by_one = [interp2d(x[0], y[0], xp, yp, t) for t in tables]
    np.testing.assert_allclose(per_table, one_by_one, rtol=1e-14)
    batched_1d = jax.vmap(lambda a: interp1d(a, xp, fp[:, 0]))(x)
    np.testing.assert_allclose(batched_1d, [interp1d(a, xp, fp[:, 0]) for a in x], rtol=1e-14)


def test_new_table_of_same_shape_does_not_recompile(rng):
    traces = []

    @jax.jit
    def lookup(x, y, xp, yp, fp):
        traces.append(1)  # runs once per trace
        return interp2d(x, y, xp, yp, fp) + interp1d(x, xp, fp[:, 0], edge="extrapolate")

    xp, yp = jnp.asarray(_axis(rng, 6)), jnp.asarray(_axis(rng, 4))
    first = lookup(0.3, 1.1, xp, yp, jnp.asarray(rng.normal(size=(6, 4))))
    second = lookup(0.3, 1.1, xp + 0.5, yp * 2.0, jnp.asarray(rng.normal(size=(6, 4))))
    assert len(traces) == 1
    assert float(first) != float(second)
    if hasattr(lookup, "_cache_size"):
        assert lookup._cache_size() == 1


def test_output_shape_follows_query_shape():
    xp = np.array([0.0, 1.0, 2.0])
    fp2 = np.arange(6.0).reshape(3, 2)
    assert interp1d(0.5, xp, xp).shape == ()
    assert interp1d(np.zeros((2, 3)), xp, xp).shape == (2, 3)
    assert interp2d(np.zeros((4, 1)), np.zeros(5), xp, np.array([0.0, 1.0]), fp2).shape == (4, 5)


def test_dtype_float64_by_default_and_float32_tables_stay_float32():
    xp = jnp.array([0.0, 1.0, 2.0], dtype=jnp.float32)
    fp = jnp.array([1.0, 3.0, 2.0], dtype=jnp.float32)
    out = interp1d(0.25, xp, fp)  # a Python float query does not promote
    assert out.dtype == jnp.float32
    np.testing.assert_allclose(out, 1.5, rtol=1e-7)
    assert interp1d(1, [0, 1, 2], [1.0, 3.0, 2.0]).dtype == jnp.float64  # integers become float64
    assert float(interp1d(1, [0, 1, 2], [1.0, 3.0, 2.0])) == 3.0


def test_nan_query_gives_nan_not_a_silent_end_value():
    xp = np.array([0.0, 1.0, 2.0])
    for edge in ("clamp", "extrapolate"):
        assert np.isnan(interp1d(np.nan, xp, xp, edge=edge))
        assert np.isnan(interp2d(np.nan, 0.5, xp, xp, np.ones((3, 3)), edge=edge))


# --- errors ------------------------------------------------------------------------


def test_bad_edge_option_raises_value_error_naming_argument_value_and_choices():
    xp = np.array([0.0, 1.0])
    message = r"interp1d: edge must be one of \('clamp', 'extrapolate'\), got 'hold'"
    with pytest.raises(ValueError, match=message):
        interp1d(0.5, xp, xp, edge="hold")
    with pytest.raises(ValueError, match=r"edge\[1\] \(edge_y\) must be one of .*got 'nearest'"):
        interp2d(0.5, 0.5, xp, xp, np.eye(2), edge=("clamp", "nearest"))
    with pytest.raises(ValueError, match=r"interp2d: edge must be one of .*got \('clamp',\)"):
        interp2d(0.5, 0.5, xp, xp, np.eye(2), edge=("clamp",))
    with pytest.raises(ValueError, match=r"interp2d: edge must be one of .*got None"):
        interp2d(0.5, 0.5, xp, xp, np.eye(2), edge=None)


def test_bad_shapes_raise_value_errors_naming_the_argument():
    xp = np.array([0.0, 1.0, 2.0])
    message = r"interp1d: fp must have shape \(len\(xp\),\) = \(3,\), got \(4,\)"
    with pytest.raises(ValueError, match=message):
        interp1d(0.5, xp, np.zeros(4))
    message = (
        r"interp1d: xp must be a 1-D breakpoint axis with at least 2 entries, got shape \(1,\)"
    )
    with pytest.raises(ValueError, match=message):
        interp1d(0.5, np.array([0.0]), np.array([1.0]))
    with pytest.raises(ValueError, match=r"xp must be a 1-D .*got shape \(2, 2\)"):
        interp1d(0.5, np.eye(2), np.zeros(2))
    message = r"interp2d: fp must have shape \(len\(xp\), len\(yp\)\) = \(3, 2\), got \(2, 3\)"
    with pytest.raises(ValueError, match=message):
        interp2d(0.5, 0.5, xp, np.array([0.0, 1.0]), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"interp2d: yp must be a 1-D"):
        interp2d(0.5, 0.5, xp, np.array([1.0]), np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"x and y must have the same .*\(3,\) and \(2,\)"):
        interp2d(np.zeros(3), np.zeros(2), xp, xp, np.zeros((3, 3)))


def test_non_increasing_host_breakpoints_raise_value_error():
    message = r"interp1d: xp must be strictly increasing, but xp\[1\] = 2\.0 and xp\[2\] = 2\.0"
    with pytest.raises(ValueError, match=message):
        interp1d(0.5, np.array([0.0, 2.0, 2.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"yp must be strictly increasing"):
        interp2d(0.5, 0.5, [0.0, 1.0], [1.0, 0.0], np.zeros((2, 2)))


def test_concrete_device_breakpoints_and_tables_are_checked_too():
    # JAX arrays outside jit are concrete: decreasing, repeated or non-finite axes and tables raise
    with pytest.raises(ValueError, match=r"interp1d: xp must be strictly increasing, but xp\[0\] = 3\.0 and xp\[1\] = 1\.0"):
        interp1d(0.5, jnp.array([3.0, 1.0, 0.0]), jnp.zeros(3))
    with pytest.raises(ValueError, match=r"segment: xp must be strictly increasing, but xp\[1\] = 1\.0 and xp\[2\] = 1\.0"):
        segment(0.5, jnp.array([0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"interp2d: xp must be finite, but xp\[1\] = nan"):
        interp2d(0.5, 0.5, jnp.array([0.0, jnp.nan]), jnp.array([0.0, 1.0]), jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"interp1d: fp must be finite, but fp\[2\] = inf"):
        interp1d(0.5, jnp.array([0.0, 1.0, 2.0]), jnp.array([0.0, 1.0, jnp.inf]))
    with pytest.raises(ValueError, match=r"interp2d: fp must be finite, but fp\[1, 0\] = nan"):
        interp2d(0.5, 0.5, [0.0, 1.0], [0.0, 1.0], np.array([[0.0, 1.0], [np.nan, 1.0]]))
    # a constant closed over inside jit is concrete when traced: checked once, at tracing
    bad = jnp.array([0.0, 2.0, 1.0])
    with pytest.raises(ValueError, match="xp must be strictly increasing"):
        jax.jit(lambda x: interp1d(x, bad, jnp.zeros(3)))(0.5)


def test_traced_breakpoints_are_not_checked_and_jit_gives_the_eager_numbers(rng):
    xp = jnp.asarray(np.cumsum(rng.uniform(0.1, 1.0, 7)))
    fp = jnp.asarray(rng.normal(size=7))
    x = jnp.asarray(rng.uniform(-1.0, 6.0, 40))
    eager = interp1d(x, xp, fp)
    jitted = jax.jit(lambda a, b, c: interp1d(a, b, c))(x, xp, fp)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=1e-15, atol=1e-15)
    # a decreasing traced axis raises nothing (it cannot be inspected); the result is the caller's problem
    jax.jit(lambda b: interp1d(0.5, b, jnp.zeros(3)))(jnp.array([3.0, 1.0, 0.0]))


def test_segment_reproduces_interp1d_and_interp2d_on_stacked_tables(rng):
    """segment() + a weighted sum of a slice equals interp1d/interp2d (the F-16 model's shared lookups)."""
    from jaxnav.math.interp import segment

    xp, yp = _axis(rng, 9), _axis(rng, 6, lo=-1.0, hi=2.0)
    tables = rng.normal(size=(3, 9, 6))
    for edge in ("clamp", "extrapolate"):
        for x, y in zip(_queries(rng, xp)[:60], _queries(rng, yp)[:60]):
            i, t = segment(x, xp, edge=edge)
            j, u = segment(y, yp, edge=edge)
            assert i.dtype == jnp.int32 and 0 <= int(i) <= len(xp) - 2
            one_d = (1.0 - t) * tables[0, int(i), 0] + t * tables[0, int(i) + 1, 0]
            np.testing.assert_allclose(one_d, interp1d(x, xp, tables[0, :, 0], edge=edge), rtol=0, atol=1e-13)
            c = tables[:, int(i) : int(i) + 2, int(j) : int(j) + 2]
            two_d = (1 - u) * ((1 - t) * c[:, 0, 0] + t * c[:, 1, 0]) + u * ((1 - t) * c[:, 0, 1] + t * c[:, 1, 1])
            want = [interp2d(x, y, xp, yp, tables[m], edge=edge) for m in range(3)]
            np.testing.assert_allclose(two_d, want, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="edge"):
        segment(0.0, xp, edge="nearest")
