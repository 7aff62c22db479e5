"""The interior point reaches known optima; its banded linear algebra matches dense references (x64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from cheetah_jax.optim.second_order import interior_point as ip  # noqa: E402
from cheetah_jax.optim.second_order import kkt_banded, stages  # noqa: E402
from cheetah_jax.optim.solution import OptimStatus  # noqa: E402

INF = np.inf


def status(sol) -> OptimStatus:
    return OptimStatus(int(sol.status))


# ------------------------------------------------------------------------------------------ closed forms
# One compiled solver for every closed-form QP: min 1/2 x^T Q x + q^T x  s.t.  A x = c,  G x <= h,  lo <= x <= hi
# (Q, q, A, c, G, h are parameters, the bounds a per-call argument; zero rows of A or G switch rows off).
def qp_objective(x, p):
    return 0.5 * x @ p["Q"] @ x + p["q"] @ x


@pytest.fixture(scope="module")
def qp_solver():
    rng = np.random.default_rng(0)
    example = {name: jnp.asarray(rng.standard_normal(shape)) for name, shape in
               {"Q": (4, 4), "q": (4,), "A": (2, 4), "c": (2,), "G": (2, 4), "h": (2,)}.items()}
    nlp = ip.staged_nlp(qp_objective, lambda x, p: p["A"] @ x - p["c"], lambda x, p: p["G"] @ x - p["h"],
                        [-INF] * 4, [INF] * 4, np.zeros(4), example)

    def solve(x0, lower=(-INF,) * 4, upper=(INF,) * 4, **given):
        p = {"Q": np.eye(4), "q": np.zeros(4), "A": np.zeros((2, 4)), "c": np.zeros(2), "G": np.zeros((2, 4)),
             "h": np.ones(2)} | given
        return run(jnp.asarray(x0, float), {k: jnp.asarray(v, float) for k, v in p.items()},
                   jnp.asarray(lower, float), jnp.asarray(upper, float))

    run = jax.jit(lambda x0, p, lo, hi: ip.solve(nlp, x0, p, bounds=(lo, hi)))
    return solve


def test_equality_qp_closed_form(qp_solver):
    # min 1/2 |x - a|^2  s.t.  A x = c:  x* = a - A^T y,  y = (A A^T)^{-1} (A a - c)
    a = np.array([1.0, -2.0, 0.5, 3.0])
    mat = np.array([[1.0, 1.0, 0.0, 1.0], [0.0, 1.0, -1.0, 2.0]])
    c = np.array([1.0, -1.0])
    sol = qp_solver(np.zeros(4), q=-a, A=mat, c=c)
    y = np.linalg.solve(mat @ mat.T, mat @ a - c)
    assert status(sol) is OptimStatus.CONVERGED
    np.testing.assert_allclose(sol.value, a - mat.T @ y, atol=1e-8)
    np.testing.assert_allclose(sol.state.y, y, atol=1e-6)


def test_inequality_from_infeasible_start(qp_solver):
    # min |x|^2 / 2  s.t.  x0 + x1 >= 1, from a point that violates it: (1/2, 1/2, 0, 0), multiplier 1/2
    sol = qp_solver([3.0, -3.0, 1.0, 1.0], G=[[-1.0, -1.0, 0, 0], [0, 0, 0, 0]], h=[-1.0, 1.0])
    assert status(sol) is OptimStatus.CONVERGED
    np.testing.assert_allclose(sol.value, [0.5, 0.5, 0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(sol.state.lam, [0.5, 0.0], atol=1e-6)


def test_bounds_one_sided_and_fixed(qp_solver):
    # min |x - t|^2, t = (2, -1, 5, 0), with x0 <= 1, x1 >= 0, x2 fixed at 3, x3 free: (1, 0, 3, 0)
    t = np.array([2.0, -1.0, 5.0, 0.0])
    sol = qp_solver([0.0, 4.0, 0.0, 7.0], lower=[-INF, 0.0, 3.0, -INF], upper=[1.0, INF, 3.0, INF],
                    Q=2 * np.eye(4), q=-2 * t)
    assert status(sol) is OptimStatus.CONVERGED
    np.testing.assert_allclose(sol.value, [1.0, 0.0, 3.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(sol.state.z_upper[0], 2.0, atol=1e-6)  # the cost's slope at each active bound
    np.testing.assert_allclose(sol.state.z_lower[1], 2.0, atol=1e-6)


def test_infeasible_problem_has_a_clear_status(qp_solver):
    # x0 + x1 = 1 and x0 + x1 <= -1 cannot both hold
    sol = qp_solver([3.0, -3.0, 0.0, 0.0], A=[[1.0, 1.0, 0, 0], [0, 0, 0, 0]], c=[1.0, 0.0],
                    G=[[1.0, 1.0, 0, 0], [0, 0, 0, 0]], h=[-1.0, 1.0])
    assert status(sol) is OptimStatus.INFEASIBLE
    assert "infeasible" in status(sol).message
    assert float(sol.stats.violation) > 0.5


def hs071(x, p):
    return x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]


def test_hs071_known_optimum():
    x0 = np.array([1.0, 5.0, 5.0, 1.0])  # infeasible for the equality
    nlp = ip.staged_nlp(hs071, lambda x, p: jnp.array([jnp.sum(x ** 2) - 40.0]),
                        lambda x, p: jnp.array([25.0 - jnp.prod(x)]), [1.0] * 4, [5.0] * 4, x0, None)
    sol = jax.jit(lambda x: ip.solve(nlp, x))(jnp.asarray(x0))
    assert status(sol) is OptimStatus.CONVERGED
    np.testing.assert_allclose(float(sol.objective), 17.0140173, rtol=1e-7)
    np.testing.assert_allclose(sol.value, [1.0, 4.74299963, 3.82114999, 1.37940829], atol=1e-6)
    assert int(sol.stats.iterations) <= 15  # Ipopt: 8


# ------------------------------------------------------------------------------------------ banded algebra
def random_banded(rng, n_stages=6, b=3, g=2, shift=0.0):
    n = n_stages * b + g
    dense = np.zeros((n, n))
    for k in range(n_stages):
        for j in (k, k + 1):
            if j < n_stages:
                dense[k * b:(k + 1) * b, j * b:(j + 1) * b] = rng.standard_normal((b, b))
    dense[:, n_stages * b:] = rng.standard_normal((n, g))
    dense = dense + dense.T + (2 * n + shift) * np.eye(n)
    blocks = kkt_banded.BandedMatrix(
        jnp.asarray(np.stack([dense[k * b:(k + 1) * b, k * b:(k + 1) * b] for k in range(n_stages)])),
        jnp.asarray(np.stack([dense[k * b:(k + 1) * b, (k + 1) * b:(k + 2) * b] if k + 1 < n_stages
                              else np.zeros((b, b)) for k in range(n_stages)])),
        jnp.asarray(np.stack([dense[k * b:(k + 1) * b, n_stages * b:] for k in range(n_stages)])),
        jnp.asarray(dense[n_stages * b:, n_stages * b:]))
    return dense, blocks


def test_banded_cholesky_matches_dense_solve():
    rng = np.random.default_rng(0)
    dense, blocks = random_banded(rng)
    np.testing.assert_array_equal(kkt_banded.to_dense(blocks), dense)
    factor, ok = kkt_banded.factor(blocks)
    rhs = rng.standard_normal(dense.shape[0])
    x_stages, x_glob = kkt_banded.solve(factor, jnp.asarray(rhs[:18].reshape(6, 3)), jnp.asarray(rhs[18:]))
    assert bool(ok)
    np.testing.assert_allclose(np.concatenate([np.ravel(x_stages), x_glob]), np.linalg.solve(dense, rhs),
                               rtol=1e-12, atol=1e-12)
    y_stages, y_glob = kkt_banded.matvec(blocks, x_stages, x_glob)
    np.testing.assert_allclose(np.concatenate([np.ravel(y_stages), y_glob]), rhs, atol=1e-12)


def test_banded_cholesky_flags_indefinite_matrix():
    rng = np.random.default_rng(1)
    dense, blocks = random_banded(rng, shift=-60.0)
    assert np.linalg.eigvalsh(dense).min() < 0
    assert not bool(kkt_banded.factor(blocks)[1])


# ------------------------------------------------------------------------------------------ a staged toy OCP
# A double integrator over S knots, w_k = (position, velocity, force), one global: the step dt. Dynamics
# p_{k+1} = p_k + dt v_k, v_{k+1} = v_k + dt u_k; start at rest at 0, end at rest at `target` (the parameter);
# |u| <= 1 as inequality rows u^2 <= 1; cost sum u^2 dt + 0.1 dt (a free-time trade-off).
S, B = 8, 3


def toy_objective(x, target):
    w, dt = x[:S * B].reshape(S, B), x[S * B]
    return jnp.sum(w[:, 2] ** 2) * dt + 0.1 * dt * S


def toy_equalities(x, target):
    w, dt = x[:S * B].reshape(S, B), x[S * B]
    dyn = jnp.stack([w[1:, 0] - w[:-1, 0] - dt * w[:-1, 1], w[1:, 1] - w[:-1, 1] - dt * w[:-1, 2]], axis=1)
    ends = jnp.array([w[0, 0], w[0, 1], w[-1, 0] - target, w[-1, 1]])
    return jnp.concatenate([dyn.ravel(), ends])


def toy_inequalities(x, target):
    return x[:S * B].reshape(S, B)[:, 2] ** 2 - 1.0


TOY_LOWER = np.concatenate([np.tile([-10.0, -10.0, -INF], S), [0.05]])
TOY_UPPER = np.concatenate([np.tile([10.0, 10.0, INF], S), [2.0]])
TOY_X0 = np.concatenate([np.zeros(S * B), [0.5]])


@pytest.fixture(scope="module")
def toy_banded():
    return ip.staged_nlp(toy_objective, toy_equalities, toy_inequalities, TOY_LOWER, TOY_UPPER, TOY_X0, 1.0,
                         n_stages=S, stage_size=B, n_globals=1)


@pytest.fixture(scope="module")
def toy_solver(toy_banded):
    """One compiled solve with an explicit start (cold or warm), shared by the tests below."""
    run = jax.jit(lambda x0, target, start: ip.solve(toy_banded, x0, target, start=start))
    cold = ip.cold_start(toy_banded)
    return lambda x0, target, start=None: run(x0, target, cold if start is None else start)


def test_stage_blocks_match_dense_derivatives(toy_banded):
    st = toy_banded.structure
    rng = np.random.default_rng(2)
    x = jnp.asarray(TOY_X0 + 0.3 * rng.standard_normal(TOY_X0.size))
    cons = lambda z: toy_banded.constraints(z, 1.0)  # noqa: E731
    weights = jnp.asarray(rng.uniform(0.5, 2.0, st.n_rows))
    mult = jnp.asarray(rng.standard_normal(st.n_rows))
    lagrangian = lambda z: toy_objective(z, 1.0) + jnp.dot(mult, cons(z))  # noqa: E731
    v, u = jnp.asarray(rng.standard_normal(x.size)), jnp.asarray(rng.standard_normal(st.n_rows))

    @jax.jit
    def banded(x, weights, v, u):
        _, jac = stages.jacobian_blocks(st, cons, x)
        hess = stages.hessian_blocks(st, jax.grad(lagrangian), x)
        return (kkt_banded.to_dense(stages.add_normal_matrix(hess, st, jac, weights)),
                stages.jacobian_times(st, jac, v), stages.jacobian_transpose_times(st, jac, u))

    @jax.jit
    def dense(x, weights):
        jac = jax.jacfwd(cons)(x)
        return jax.hessian(lagrangian)(x) + jac.T @ (weights[:, None] * jac), jac

    normal, j_v, jt_u = banded(x, weights, v, u)
    expected, dense_j = dense(x, weights)
    np.testing.assert_allclose(normal, expected, atol=1e-12)
    np.testing.assert_allclose(j_v, dense_j @ v, atol=1e-12)
    np.testing.assert_allclose(jt_u, dense_j.T @ u, atol=1e-12)


@pytest.mark.slow
def test_banded_solve_equals_dense_solve(toy_solver):
    dense_nlp = ip.staged_nlp(toy_objective, toy_equalities, toy_inequalities, TOY_LOWER, TOY_UPPER, TOY_X0, 1.0)
    assert dense_nlp.structure.n_stages == 1
    dense = ip.solve(dense_nlp, jnp.asarray(TOY_X0), 1.0)
    banded = toy_solver(jnp.asarray(TOY_X0), 1.0)
    assert status(banded) is OptimStatus.CONVERGED and status(dense) is OptimStatus.CONVERGED
    np.testing.assert_allclose(banded.value, dense.value, atol=1e-7)
    np.testing.assert_allclose(float(banded.objective), float(dense.objective), rtol=1e-9)
    assert float(banded.stats.violation) <= 1e-8


def test_vmap_equals_a_loop_and_is_deterministic(toy_banded, toy_solver):
    targets = jnp.array([0.5, 1.0, 2.0])
    x0 = jnp.tile(jnp.asarray(TOY_X0), (3, 1))
    batched = jax.jit(jax.vmap(lambda x, t: ip.solve(toy_banded, x, t)))(x0, targets)  # the default cold start
    for i, target in enumerate(targets):
        single = toy_solver(x0[i], target)
        assert status(single) is OptimStatus.CONVERGED
        np.testing.assert_allclose(batched.value[i], single.value, atol=1e-10)
        assert int(batched.stats.iterations[i]) == int(single.stats.iterations)
    again = toy_solver(x0[1], targets[1])
    np.testing.assert_array_equal(np.asarray(again.value), np.asarray(toy_solver(x0[1], targets[1]).value))


def test_warm_start_from_solution_is_quick(toy_banded, toy_solver):
    cold = toy_solver(jnp.asarray(TOY_X0), 1.2)
    warm = toy_solver(cold.value, 1.2, cold.state._replace(mu=jnp.asarray(1e-6)))
    assert status(warm) is OptimStatus.CONVERGED
    assert int(warm.stats.iterations) < int(cold.stats.iterations) / 2
    np.testing.assert_allclose(float(warm.objective), float(cold.objective), rtol=1e-7)


def test_rows_reaching_past_the_next_stage_are_refused():
    def wrap(x, p):
        return jnp.array([x[0] - x[-2]])  # first stage tied to the last one
    with pytest.raises(ValueError, match="periodic"):
        ip.staged_nlp(lambda x, p: jnp.sum(x ** 2), wrap, lambda x, p: jnp.zeros(0), -np.ones(6), np.ones(6),
                      np.zeros(6), None,
                      n_stages=3, stage_size=2)


def test_a_stalled_constraint_violation_stops_the_solve_when_asked():
    # x0 + x1 = 1 and x0 + x1 = -1: the violation stays at 1; without a stall window the solve runs to its limit
    nlp = ip.staged_nlp(lambda x, p: jnp.sum((x - 1.0) ** 2), lambda x, p: jnp.stack([x[0] + x[1] - 1.0,
                                                                                      x[0] + x[1] + 1.0]),
                        lambda x, p: jnp.zeros(0), [-INF] * 2, [INF] * 2, np.array([1.0, 2.0]), None)
    solver = jax.jit(lambda x0, window: ip.solve(nlp, x0, None, ip.IpOptions(max_iter=60, stall_window=window)))
    solved = {window: solver(jnp.array([1.0, 2.0]), window) for window in (0, 5)}  # the window traced: one program
    assert solver._cache_size() == 1
    assert status(solved[0]) is not OptimStatus.LOCALLY_INFEASIBLE and int(solved[0].stats.iterations) == 60
    assert status(solved[5]) is OptimStatus.LOCALLY_INFEASIBLE and int(solved[5].stats.iterations) < 2 * 5
    assert "infeasible" in status(solved[5]).message and float(solved[5].stats.violation) > 0.5
