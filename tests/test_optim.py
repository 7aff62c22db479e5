"""Our optimisers reach known optima: Rosenbrock and a constrained quadratic (x64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax.optim import AdamOptions, AlOptions, LbfgsOptions, OptimStatus  # noqa: E402
from cheetah_jax.optim.first_order import adam, augmented_lagrangian, lbfgs  # noqa: E402


def rosenbrock(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


@pytest.fixture(scope="module")
def lbfgs_rosenbrock():
    return jax.jit(lambda x0: lbfgs.minimize(rosenbrock, x0, LbfgsOptions(max_iters=500, gtol=1e-9)))


def test_lbfgs_rosenbrock(lbfgs_rosenbrock):
    sol = lbfgs_rosenbrock(jnp.array([-1.2, 1.0, -1.2, 1.0, 0.5]))
    assert OptimStatus(int(sol.status)) is OptimStatus.CONVERGED
    np.testing.assert_allclose(sol.value, np.ones(5), atol=1e-7)
    assert float(sol.stats.grad_norm) <= 1e-9


def test_lbfgs_vmap_equals_one_at_a_time(lbfgs_rosenbrock):
    starts = jnp.array([[-1.2, 1.0, 0.0, 0.3, 2.0], [2.0, -1.0, 1.5, 0.0, 0.1]])
    batched = jax.vmap(lbfgs_rosenbrock)(starts)
    for i in range(2):
        single = lbfgs_rosenbrock(starts[i])
        np.testing.assert_allclose(batched.value[i], single.value, rtol=0, atol=1e-12)
        assert int(batched.stats.iterations[i]) == int(single.stats.iterations)


def test_lbfgs_box_bound_is_active_and_kkt():
    # min Rosenbrock with x0 <= 0.5: the optimum is (0.5, 0.25) with the bound active.
    sol = lbfgs.minimize(rosenbrock, jnp.array([-1.2, 1.0]), LbfgsOptions(gtol=1e-10), upper=jnp.array([0.5, jnp.inf]))
    assert OptimStatus(int(sol.status)) is OptimStatus.CONVERGED
    np.testing.assert_allclose(sol.value, [0.5, 0.25], atol=1e-8)


def test_lbfgs_iteration_limit_is_reported():
    sol = lbfgs.minimize(rosenbrock, jnp.array([-1.2, 1.0]), LbfgsOptions(max_iters=3))
    assert OptimStatus(int(sol.status)) is OptimStatus.MAX_ITERATIONS
    assert int(sol.stats.iterations) == 3


def test_nonfinite_is_reported():
    sol = lbfgs.minimize(lambda x: jnp.sum(jnp.log(x)), jnp.array([-1.0, 2.0]))
    assert OptimStatus(int(sol.status)) is OptimStatus.NONFINITE
    assert "NaN" in OptimStatus.NONFINITE.message


def test_adam_rosenbrock():
    options = AdamOptions(max_iters=30000, learning_rate=2e-2, decay_steps=2000.0, gtol=1e-6)
    sol = jax.jit(lambda x0: adam.minimize(rosenbrock, x0, options))(jnp.array([-1.2, 1.0]))
    np.testing.assert_allclose(sol.value, [1.0, 1.0], atol=1e-3)


# min ||x - a||^2  s.t.  sum(x) = 3,  x2 <= 1.5,  x1 <= 1 (box).
# KKT by hand: x* = (0.5, 1, 1.5), f* = 3.5, lambda = 1 (equality), mu = 2 (inequality).
A = jnp.array([1.0, 2.0, 3.0])
X_STAR, F_STAR, LAM_STAR, MU_STAR = np.array([0.5, 1.0, 1.5]), 3.5, 1.0, 2.0


def constrained_quadratic(options):
    return augmented_lagrangian.minimize(
        lambda x: jnp.sum((x - A) ** 2),
        lambda x: jnp.array([jnp.sum(x) - 3.0]),
        lambda x: jnp.array([x[2] - 1.5]),
        jnp.zeros(3),
        options,
        upper=jnp.array([jnp.inf, 1.0, jnp.inf]),
    )


@pytest.mark.parametrize("inner", ["lbfgs", "adam"])
def test_augmented_lagrangian_constrained_quadratic(inner):
    options = AlOptions(
        inner=inner, ctol=1e-8, gtol=1e-8, max_outer=40,
        adam=AdamOptions(max_iters=20000, learning_rate=5e-2, decay_steps=500.0),
    )
    sol = jax.jit(constrained_quadratic, static_argnums=0)(options)
    atol = 1e-6 if inner == "lbfgs" else 1e-4
    np.testing.assert_allclose(sol.value, X_STAR, atol=atol)
    np.testing.assert_allclose(sol.objective, F_STAR, atol=10 * atol)
    np.testing.assert_allclose(sol.state.equality, [LAM_STAR], atol=100 * atol)
    np.testing.assert_allclose(sol.state.inequality, [MU_STAR], atol=100 * atol)
    if inner == "lbfgs":
        assert OptimStatus(int(sol.status)) is OptimStatus.CONVERGED
        assert float(sol.stats.violation) <= 1e-8


def test_augmented_lagrangian_reports_infeasible():
    # x0 = 1 and x0 = 2 cannot both hold.
    sol = augmented_lagrangian.minimize(
        lambda x: jnp.sum(x**2),
        lambda x: jnp.array([x[0] - 1.0, x[0] - 2.0]),
        lambda x: jnp.zeros((0,)),
        jnp.zeros(2),
        AlOptions(max_outer=8),
    )
    assert OptimStatus(int(sol.status)) is OptimStatus.CONSTRAINTS_VIOLATED
    assert float(sol.stats.violation) > 0.4
