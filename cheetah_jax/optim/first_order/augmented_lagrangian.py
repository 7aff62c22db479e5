"""Augmented Lagrangian (Powell-Hestenes-Rockafellar) for smooth constrained problems.

Solves ``min f(z)`` s.t. ``h(z) = 0``, ``g(z) <= 0`` and ``lower <= z <= upper`` by minimising,
for fixed multipliers ``lam``, ``mu >= 0`` and penalty ``rho``, the merit

    L(z) = f(z) + lam^T h(z) + rho/2 ||h(z)||^2
           + 1/(2 rho) sum_i ( max(0, mu_i + rho g_i(z))^2 - mu_i^2 )

over the box with an inner gradient method (:mod:`lbfgs` or :mod:`adam`), then updating
``lam <- lam + rho h``, ``mu <- max(0, mu + rho g)``, and multiplying ``rho`` by ``rho_growth``
whenever the violation ``V = max(||h||_inf, ||min(-g, mu/rho)||_inf)`` did not shrink by
``progress`` (Birgin & Martinez, *Practical Augmented Lagrangian Methods*, 2014, Alg. 4.1).
The inner tolerance starts at ``gtol_start`` and shrinks tenfold per outer iteration to
``gtol``. It is converged when ``V <= ctol`` and the last inner solve met ``gtol``; at that
point ``grad L`` equals the gradient of the Lagrangian with the updated multipliers, so the
point is a KKT point to those tolerances.

Why box bounds by projection rather than as more inequalities: the bounds of the planning
problem keep the model meaningful (phase durations stay positive, so steps ``h_k > 0``;
contacts stay in ``[0, 1]``, so the homotopy penalty ``c(1 - c)`` is a non-negative measure of
non-integrality). Projection keeps every iterate, not just the limit, inside them, costs one
``clip`` per step, and leaves the penalty parameter to the real constraints.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from cheetah_jax.optim.first_order import adam, lbfgs
from cheetah_jax.optim.first_order.box import projected_gradient, resolve_box
from cheetah_jax.optim.solution import OptimStatus, Solution, Stats

INNER_METHODS: dict[str, Callable] = {"lbfgs": lbfgs.minimize, "adam": adam.minimize}


class AlOptions(NamedTuple):
    max_outer: int = 30
    ctol: Any = 1e-6  # constraint-violation tolerance (infinity norm)
    gtol: Any = 1e-6  # final inner projected-gradient tolerance
    gtol_start: Any = 1e-2  # inner tolerance of the first outer iteration
    rho0: Any = 10.0
    rho_growth: float = 10.0
    rho_max: float = 1e8
    progress: float = 0.25  # required shrink factor of V per outer iteration
    inner: str = "lbfgs"  # static: a key of INNER_METHODS
    lbfgs: lbfgs.LbfgsOptions = lbfgs.LbfgsOptions()
    adam: adam.AdamOptions = adam.AdamOptions()


class Multipliers(NamedTuple):
    equality: Any
    inequality: Any
    penalty: Any


class _State(NamedTuple):
    z: Any
    multipliers: Multipliers
    inner_gtol: Any
    violation: Any
    outer: Any
    evaluations: Any
    inner_iterations: Any
    inner_status: Any
    status: Any


def merit(f, h, g, multipliers: Multipliers):
    lam, mu, rho = multipliers
    shifted = jnp.maximum(0.0, mu + rho * g)
    return f + jnp.dot(lam, h) + 0.5 * rho * jnp.dot(h, h) + (jnp.dot(shifted, shifted) - jnp.dot(mu, mu)) / (2 * rho)


def _kkt_violation(h, g, multipliers: Multipliers):
    complementarity = jnp.minimum(-g, multipliers.inequality / multipliers.penalty)
    return jnp.maximum(_norm_inf(h), _norm_inf(complementarity))


def _norm_inf(a):
    return jnp.max(jnp.abs(a), initial=0.0)


def initial_multipliers(equalities, inequalities, z0, rho0) -> Multipliers:
    h, g = equalities(z0), inequalities(z0)
    return Multipliers(jnp.zeros_like(h), jnp.zeros_like(g), jnp.asarray(rho0, z0.dtype))


def minimize(
    objective: Callable,
    equalities: Callable,
    inequalities: Callable,
    z0,
    options: AlOptions = AlOptions(),
    lower=None,
    upper=None,
    multipliers: Multipliers | None = None,
) -> Solution:
    """Solve the constrained problem from ``z0``; ``Solution.state`` holds the multipliers.

    ``objective``, ``equalities`` and ``inequalities`` map a flat array to a scalar, a vector
    and a vector (either vector may be empty). Pass ``multipliers`` from an earlier solution to
    warm-start (e.g. the next stage of a continuation). jit- and vmap-able.
    """
    inner_minimize = INNER_METHODS[options.inner]
    inner_options = getattr(options, options.inner)
    if multipliers is None:
        multipliers = initial_multipliers(equalities, inequalities, z0, options.rho0)

    def outer_step(st: _State) -> _State:
        def inner_fun(z):
            return merit(objective(z), equalities(z), inequalities(z), st.multipliers)

        inner = inner_minimize(inner_fun, st.z, inner_options._replace(gtol=st.inner_gtol), lower, upper)
        z = inner.value
        h, g = equalities(z), inequalities(z)
        lam, mu, rho = st.multipliers
        violation = _kkt_violation(h, g, st.multipliers)
        updated = Multipliers(lam + rho * h, jnp.maximum(0.0, mu + rho * g), rho)
        stalled = violation > options.progress * st.violation
        updated = updated._replace(
            penalty=jnp.where(stalled, jnp.minimum(rho * options.rho_growth, options.rho_max), rho)
        )
        at_final_tol = st.inner_gtol <= options.gtol
        converged = (violation <= options.ctol) & (inner.status == OptimStatus.CONVERGED) & at_final_tol
        nonfinite = inner.status == OptimStatus.NONFINITE
        status = jnp.select([nonfinite, converged], [OptimStatus.NONFINITE, OptimStatus.CONVERGED],
                            OptimStatus.MAX_ITERATIONS)
        return _State(
            z,
            updated,
            jnp.maximum(st.inner_gtol * 0.1, options.gtol),
            violation,
            st.outer + 1,
            st.evaluations + inner.stats.evaluations,
            st.inner_iterations + inner.stats.iterations,
            inner.status,
            jnp.int32(status),
        )

    dtype = z0.dtype
    init = _State(
        z0,
        multipliers,
        jnp.asarray(options.gtol_start, dtype),
        jnp.asarray(jnp.inf, dtype),
        jnp.int32(0),
        jnp.int32(0),
        jnp.int32(0),
        jnp.int32(OptimStatus.MAX_ITERATIONS),
        jnp.int32(OptimStatus.MAX_ITERATIONS),
    )
    final = jax.lax.while_loop(
        lambda st: (st.status == OptimStatus.MAX_ITERATIONS) & (st.outer < options.max_outer), outer_step, init
    )
    h, g = equalities(final.z), inequalities(final.z)
    feasibility = jnp.maximum(_norm_inf(h), _norm_inf(jnp.maximum(g, 0.0)))
    status = jnp.where(
        (final.status == OptimStatus.MAX_ITERATIONS) & (final.inner_status == OptimStatus.CONVERGED)
        & (feasibility > options.ctol),
        OptimStatus.CONSTRAINTS_VIOLATED,
        final.status,
    )
    grad_norm = _lagrangian_grad_norm(objective, equalities, inequalities, final, lower, upper)
    stats = Stats(final.outer, final.evaluations, grad_norm, feasibility)
    return Solution(final.z, objective(final.z), final.multipliers, stats, jnp.int32(status))


def _lagrangian_grad_norm(objective, equalities, inequalities, st: _State, lower, upper):
    lower, upper, _ = resolve_box(st.z, lower, upper)
    lam, mu, _ = st.multipliers

    def lagrangian(z):
        return objective(z) + jnp.dot(lam, equalities(z)) + jnp.dot(mu, inequalities(z))

    return _norm_inf(projected_gradient(st.z, jax.grad(lagrangian)(st.z), lower, upper))
