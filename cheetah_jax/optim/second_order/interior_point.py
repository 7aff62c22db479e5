"""A primal-dual interior-point method (Ipopt's algorithm, simplified) on stage-structured NLPs.

Solves ``min f(x)  s.t.  h(x) = 0,  g(x) <= 0,  lower <= x <= upper`` (infinite bounds allowed, equal bounds
fix a variable) through the barrier problems

    min  f(x) - mu sum ln(x - l) - mu sum ln(u - x) - mu sum ln s    s.t.  h(x) = 0,  g(x) + s = 0,

with multipliers ``y`` (of h), ``lam`` (of g + s = 0, equal to the slacks' bound multipliers) and ``z_l``,
``z_u``. Bounds and the rows of g are relaxed by ``bound_relax`` (Ipopt's ``bound_relax_factor``), so pairs
of rows that pin a quantity (``F <= 0`` and ``-F <= 0``) keep an interior.

**Newton step.** With ``Sigma_x = Z_l / (x - l) + Z_u / (u - x)`` and ``Sigma_s = Lam / S`` the slack and bound
multiplier steps are eliminated, and the equality multipliers too, through a regularisation ``-delta_c I``
of their block (``dy = (J_h dx + h) / delta_c``)::

    [W + Sigma_x + delta_w I + J_g^T Sigma_s J_g + J_h^T J_h / delta_c] dx = -(grad f + J_h^T (y + h / delta_c)
        + J_g^T (mu / s + Sigma_s (g + s)) - mu / (x - l) + mu / (u - x))

with W the Hessian of the Lagrangian (exact, by autodiff). This matrix is block tridiagonal with a border in
stage order (:mod:`~cheetah_jax.optim.second_order.stages`) and is factorised by :func:`~cheetah_jax.optim.second_order.kkt_banded.factor`.
By Sylvester's law it is positive definite exactly when the regularised KKT matrix has the inertia
``(n, m_e, 0)``, so **inertia correction** is: raise ``delta_w`` (Ipopt's rule: 1e-4 or a third of the last
value, then x100 / x8) until the block Cholesky succeeds.

**Step length.** Fraction to the boundary ``tau = max(0.99, 1 - mu)`` for the primal (x, s) and the dual
(z, lam) steps separately, then Ipopt's filter line search on ``(theta, phi)`` = (l1 constraint violation,
barrier objective) with its switching condition and Armijo rule, and a small fixed-size filter. When every
trial is rejected, Ipopt's soft restoration step: the full primal-dual step is taken if it reduces the
barrier problem's primal-dual error. There is no feasibility restoration phase beyond that: a line search that
cannot go on while the constraints are violated ends with ``OptimStatus.INFEASIBLE``.

**Local infeasibility, detected early.** With a window ``w = stall_window > 0`` the least constraint violation
met so far, ``theta*_k = min_{j <= k} theta_j`` (``theta``: infinity norm of the slack form), is sampled every
``w`` iterations; at a sample ``k`` the solve ends with ``OptimStatus.LOCALLY_INFEASIBLE`` when

    theta*_k > stall_violation   and   theta*_k > stall_decrease * theta*_{k-w},

i.e. no iterate has come near feasibility and the best violation fell by less than the factor
``stall_decrease`` over the last window (the first sample only records, so no solve stops before ``2 w``
iterations). The running minimum, not the current value, is tested: a feasible solve typically reaches a small
violation within a few Newton steps and may then leave it for a few iterations when the barrier parameter falls
(measured on the fixed-contact programs of configs/translate.toml: 1e-4 within 8 iterations, later spikes to
0.03-0.09 before converging), while an infeasible one creeps down slowly or stalls well above ``stall_violation``
(there: never below 4e-3). ``w = 0`` turns the test off. The window is traced (as ``max_iter`` may be), so one
compiled solver serves it on and off.

**Barrier update.** Monotone (Fiacco-McCormick): when the barrier problem's error is below
``kappa_eps mu``, ``mu <- max(tol / 10, min(kappa_mu mu, mu^theta_mu))`` and the filter is reset.

**Convergence.** Ipopt's scaled optimality error ``E_0 <= tol`` (dual infeasibility and complementarity
scaled by the multipliers' size) and the constraint violation of the slack form below ``constr_viol_tol``.

Everything is ``lax.while_loop`` on fixed shapes, so :func:`solve` jits and vmaps over starts and parameters;
``Solution.state`` holds an :class:`IpState` that warm-starts a later solve.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cheetah_jax.compilation import kept
from cheetah_jax.optim.second_order import kkt_banded, stages
from cheetah_jax.optim.second_order.kkt_banded import BandedMatrix
from cheetah_jax.optim.solution import Solution, Stats, OptimStatus

_RUNNING = -1


@dataclasses.dataclass(frozen=True, eq=False)
class StagedNlp:
    """An NLP on stage-ordered variables; functions take ``(x, params)``. Hashed by identity (a static arg)."""

    objective: Callable[[Any, Any], Any]
    equalities: Callable[[Any, Any], Any]  # h(x, p) = 0, (m_e,)
    inequalities: Callable[[Any, Any], Any]  # g(x, p) <= 0, (m_i,)
    lower: np.ndarray  # (n,) may hold -inf
    upper: np.ndarray  # (n,) may hold +inf
    n_equalities: int
    structure: stages.StageStructure

    def constraints(self, x, params):
        return jnp.concatenate([jnp.atleast_1d(self.equalities(x, params)),
                                jnp.atleast_1d(self.inequalities(x, params))])


def staged_nlp(objective, equalities, inequalities, lower, upper, x_example, params_example, *,
               n_stages: int = 1, stage_size: int | None = None, n_globals: int = 0, key=None) -> StagedNlp:
    """Build a :class:`StagedNlp`, analysing its row structure at ``x_example`` (host side, once).

    The defaults (one stage holding every variable) make a small dense problem a valid staged one. With a
    ``key`` that names the functions' structure the analysis (seconds of op-by-op JAX) is kept across processes
    (:func:`cheetah_jax.compilation.kept`).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    stage_size = lower.size - n_globals if stage_size is None else stage_size
    if n_stages * stage_size + n_globals != lower.size:
        raise ValueError(f"{n_stages} stages x {stage_size} + {n_globals} globals != {lower.size} variables")

    def analyse():
        n_eq = int(np.size(equalities(jnp.asarray(x_example), params_example)))
        return n_eq, stages.analyse(
            lambda x: objective(x, params_example),
            lambda x: jnp.concatenate([jnp.atleast_1d(equalities(x, params_example)),
                                       jnp.atleast_1d(inequalities(x, params_example))]),
            np.asarray(x_example, float), n_stages, stage_size, n_globals)

    shapes = (n_stages, stage_size, n_globals)
    n_eq, structure = analyse() if key is None else kept(("staged_nlp", key, shapes), analyse, "stage structure")
    return StagedNlp(objective, equalities, inequalities, lower, upper, n_eq, structure)


class IpOptions(NamedTuple):
    tol: Any = 1e-8
    constr_viol_tol: Any = 1e-8
    max_iter: int = 500
    mu_init: Any = 0.1
    kappa_eps: float = 10.0
    kappa_mu: float = 0.2
    theta_mu: float = 1.5
    tau_min: float = 0.99
    bound_push: float = 1e-2
    bound_frac: float = 1e-2
    bound_relax: float = 1e-8
    kappa_sigma: float = 1e10
    delta_c: float = 1e-8  # regularisation of the equality block (always on: it condenses the KKT system)
    delta_w_init: float = 1e-4
    delta_w_max: float = 1e40
    max_backtracks: int = 40
    filter_size: int = 32  # static
    refinement_steps: int = 1  # static: refinement steps towards the unregularised Newton system
    stall_window: Any = 0  # may be traced; > 0: stop as LOCALLY_INFEASIBLE when, at the end of a window of this
    # many iterations, the least constraint violation so far is above stall_violation and above stall_decrease x
    # its value a window earlier (see the module docstring); 0: off
    stall_decrease: Any = 0.5
    stall_violation: Any = 1e-3


class IpState(NamedTuple):
    """Slacks, multipliers and barrier parameter: what a warm start needs besides the point."""

    slack: Any  # (m_i,)
    y: Any  # (m_e,) multipliers of h
    lam: Any  # (m_i,) multipliers of g (>= 0)
    z_lower: Any  # (n,)
    z_upper: Any  # (n,)
    mu: Any


class _Loop(NamedTuple):
    x: Any
    state: IpState
    filter_theta: Any
    filter_phi: Any
    filter_next: Any
    theta_max: Any
    theta_min: Any
    delta_last: Any
    iteration: Any
    evaluations: Any
    status: Any
    dual_inf: Any
    violation: Any
    least_violation: Any  # the least constraint violation of the iterates so far
    window_violation: Any  # least_violation at the start of the current stall window


class _Bounds(NamedTuple):
    lower: Any
    upper: Any
    has_lower: Any  # float masks
    has_upper: Any
    free: Any  # 0 for fixed variables


def _array_module(*arrays):
    """NumPy for host arrays (a start prepared outside ``jit`` compiles nothing), else ``jax.numpy``."""
    return np if all(isinstance(a, np.ndarray) for a in arrays) else jnp


def _bounds(lower, upper, options: IpOptions) -> _Bounds:
    """Relaxed bounds and masks; equal bounds fix a variable (traceable: bounds may vary over a batch)."""
    xp = _array_module(lower, upper)
    lo, hi = xp.asarray(lower), xp.asarray(upper)
    fixed = xp.isfinite(lo) & xp.isfinite(hi) & (hi - lo <= 1e-14 * xp.maximum(1.0, xp.abs(lo)))
    has_lo, has_hi = xp.isfinite(lo) & ~fixed, xp.isfinite(hi) & ~fixed
    lo_val, hi_val = xp.where(has_lo, lo, 0.0), xp.where(has_hi, hi, 0.0)
    relax_lo = lo_val - options.bound_relax * xp.maximum(1.0, xp.abs(lo_val))
    relax_hi = hi_val + options.bound_relax * xp.maximum(1.0, xp.abs(hi_val))
    fixed_val = xp.where(fixed, lo, 0.0)
    return _Bounds(xp.where(has_lo, relax_lo, fixed_val), xp.where(has_hi, relax_hi, fixed_val),
                   has_lo.astype(float), has_hi.astype(float), (~fixed).astype(float))


def _gaps(x, b: _Bounds):
    """Distances to the (relaxed) bounds; 1 where a bound is absent, so logs and quotients stay finite."""
    return (jnp.where(b.has_lower > 0, x - b.lower, 1.0), jnp.where(b.has_upper > 0, b.upper - x, 1.0))


def _push_inside(b: _Bounds, x, options: IpOptions):
    """``x`` moved strictly inside its bounds (Ipopt's bound push); fixed variables set to their value."""
    width = jnp.where((b.has_lower > 0) & (b.has_upper > 0), b.upper - b.lower, jnp.inf)
    push_lo = jnp.minimum(options.bound_push * jnp.maximum(1.0, jnp.abs(b.lower)), options.bound_frac * width)
    push_hi = jnp.minimum(options.bound_push * jnp.maximum(1.0, jnp.abs(b.upper)), options.bound_frac * width)
    x = jnp.where(b.has_lower > 0, jnp.maximum(x, b.lower + push_lo), x)
    x = jnp.where(b.has_upper > 0, jnp.minimum(x, b.upper - push_hi), x)
    return jnp.where(b.free > 0, x, b.lower)


def _merit(nlp: StagedNlp, b: _Bounds, params, x, s, mu, relax):
    """(theta, phi): l1 violation of h = 0, g + s = 0 and the barrier objective."""
    return _merit_of(b, x, s, mu, relax, nlp.objective(x, params), nlp.constraints(x, params), nlp.n_equalities)


def _merit_of(b: _Bounds, x, s, mu, relax, f, c, me: int):
    """:func:`_merit` from the objective ``f`` and constraints ``c`` already evaluated at ``x``."""
    theta = jnp.sum(jnp.abs(c[:me])) + jnp.sum(jnp.abs(c[me:] - relax + s))
    gl, gu = _gaps(x, b)
    barrier = (jnp.sum(b.has_lower * jnp.log(gl)) + jnp.sum(b.has_upper * jnp.log(gu)) + jnp.sum(jnp.log(s)))
    return theta, f - mu * barrier


def _fraction_to_boundary(tau, values, steps, mask):
    """Largest alpha in (0, 1] with values + alpha steps >= (1 - tau) values where mask (values > 0)."""
    ratio = jnp.where((mask > 0) & (steps < 0), -tau * values / jnp.where(steps < 0, steps, -1.0), 1.0)
    return jnp.minimum(1.0, jnp.min(ratio, initial=1.0))


def cold_start(nlp: StagedNlp, options: IpOptions = IpOptions(), bounds: tuple[Any, Any] | None = None) -> IpState:
    """Ipopt's default start: y = 0, lam = 1, bound multipliers 1, mu = mu_init (slacks are set by solve); host
    arrays for host bounds."""
    bounds = (nlp.lower, nlp.upper) if bounds is None else bounds
    b = _bounds(*bounds, options)
    xp = _array_module(*bounds)
    dtype = jnp.result_type(float)
    n_ineq = nlp.structure.n_rows - nlp.n_equalities
    return IpState(slack=xp.ones(n_ineq, dtype), y=xp.zeros(nlp.n_equalities, dtype), lam=xp.ones(n_ineq, dtype),
                   z_lower=b.has_lower, z_upper=b.has_upper, mu=xp.asarray(options.mu_init, dtype))


def solve(nlp: StagedNlp, x0, params=None, options: IpOptions = IpOptions(), start: IpState | None = None,
          bounds: tuple[Any, Any] | None = None) -> Solution:
    """Run the interior point from ``x0`` and ``start``'s multipliers and mu (default :func:`cold_start`; a
    ``Solution.state`` warm-starts, best with a small mu). Pure: jit- and vmap-able.

    ``bounds`` = (lower, upper) replaces the NLP's bounds (e.g. per batch member); equal bounds fix a variable.
    """
    st = nlp.structure
    me = nlp.n_equalities
    mi = st.n_rows - me
    n = st.n_vars
    b = _bounds(*((nlp.lower, nlp.upper) if bounds is None else bounds), options)
    dtype = jnp.result_type(float)
    relax = options.bound_relax  # rows g <= 0 relaxed to g <= relax
    x0 = _push_inside(b, jnp.asarray(x0, dtype), options)
    start = cold_start(nlp, options, bounds) if start is None else start
    # slacks always from the start point: s = -g(x0) pushed to at least min(bound_push, mu)
    slack = jnp.maximum(relax - nlp.inequalities(x0, params), jnp.minimum(options.bound_push, start.mu))
    start = start._replace(slack=slack)
    mu_min = options.tol / 10.0

    def lagrangian_gradient(x, y, lam):
        def lagrangian(x):
            c = nlp.constraints(x, params)
            return nlp.objective(x, params) + jnp.dot(c[:me], y) + jnp.dot(c[me:], lam)
        return jax.grad(lagrangian)(x)

    def errors(x, s, c, grad_f, jt_mult, state: IpState, mu):
        """(E_mu, dual infeasibility, constraint violation of the slack form)."""
        gl, gu = _gaps(x, b)
        dual = b.free * (grad_f + jt_mult - state.z_lower + state.z_upper)
        dual_inf = jnp.max(jnp.abs(dual), initial=0.0)
        viol = jnp.maximum(jnp.max(jnp.abs(c[:me]), initial=0.0), jnp.max(jnp.abs(c[me:] - relax + s), initial=0.0))
        compl = jnp.maximum(jnp.max(jnp.abs(b.has_lower * (gl * state.z_lower - mu)), initial=0.0),
                            jnp.max(jnp.abs(b.has_upper * (gu * state.z_upper - mu)), initial=0.0))
        compl = jnp.maximum(compl, jnp.max(jnp.abs(s * state.lam - mu), initial=0.0))
        z_sum = jnp.sum(jnp.abs(state.z_lower)) + jnp.sum(jnp.abs(state.z_upper)) + jnp.sum(state.lam)
        n_z = jnp.sum(b.has_lower) + jnp.sum(b.has_upper) + mi
        s_max = 100.0
        s_d = jnp.maximum(s_max, (z_sum + jnp.sum(jnp.abs(state.y))) / jnp.maximum(1.0, n_z + me)) / s_max
        s_c = jnp.maximum(s_max, z_sum / jnp.maximum(1.0, n_z)) / s_max
        return jnp.maximum(jnp.maximum(dual_inf / s_d, viol), compl / s_c), dual_inf, viol

    def mask_matrix(m: BandedMatrix) -> BandedMatrix:
        f = b.free
        fs, fg = f[:st.n_stages * st.stage_size].reshape(st.n_stages, st.stage_size), f[st.n_stages * st.stage_size:]
        fs_next = jnp.concatenate([fs[1:], jnp.zeros_like(fs[:1])])
        eye = jnp.eye(st.stage_size)
        return BandedMatrix(m.diag * fs[:, :, None] * fs[:, None, :] + eye * (1.0 - fs)[:, None, :],
                            m.off * fs[:, :, None] * fs_next[:, None, :],
                            m.border * fs[:, :, None] * fg[None, None, :],
                            m.corner * fg[:, None] * fg[None, :] + jnp.diag(1.0 - fg))

    def split(v):
        k = st.n_stages * st.stage_size
        return v[:k].reshape(st.n_stages, st.stage_size), v[k:]

    def add_diagonal(m: BandedMatrix, d):
        ds, dg = split(d)
        return m._replace(diag=m.diag + jax.vmap(jnp.diag)(ds), corner=m.corner + jnp.diag(dg))

    def newton_matrix(state: IpState, x, jac):
        """M0 = W + Sigma_x + J_g^T Sigma_s J_g + J_h^T J_h / delta_c (without delta_w)."""
        gl, gu = _gaps(x, b)
        sigma_x = b.has_lower * state.z_lower / gl + b.has_upper * state.z_upper / gu
        hess = stages.hessian_blocks(st, lambda z: lagrangian_gradient(z, state.y, state.lam), x)
        weights = jnp.concatenate([jnp.full(me, 1.0 / options.delta_c, dtype), state.lam / state.slack])
        return hess, add_diagonal(stages.add_normal_matrix(hess, st, jac, weights), sigma_x)

    def regularised_factor(m0: BandedMatrix, delta_last):
        """Inertia correction: the smallest delta_w of Ipopt's sequence for which the Cholesky succeeds."""
        def attempt(delta):
            return kkt_banded.factor(mask_matrix(add_diagonal(m0, jnp.full(n, delta, dtype))))

        first = jnp.where(delta_last == 0.0, options.delta_w_init, jnp.maximum(1e-20, delta_last / 3.0))
        growth = jnp.where(delta_last == 0.0, 100.0, 8.0)

        def cond(carry):
            _, ok, delta, _ = carry
            return ~ok & (delta <= options.delta_w_max)

        def body(carry):
            _, _, delta, tries = carry
            delta = jnp.where(tries == 0, 0.0, jnp.where(tries == 1, first, delta * growth))
            fac, ok = attempt(delta)
            return fac, ok, delta, tries + 1

        empty = kkt_banded.BandedFactor(jnp.zeros_like(m0.diag), jnp.zeros_like(m0.diag),
                                        jnp.zeros_like(jnp.swapaxes(m0.border, 1, 2)), jnp.zeros_like(m0.corner))
        fac, ok, delta, _ = jax.lax.while_loop(
            cond, body, (empty, jnp.asarray(False), jnp.asarray(0.0, dtype), jnp.asarray(0)))
        return fac, ok, delta

    def iterate(loop: _Loop) -> _Loop:
        x, state = loop.x, loop.state
        cons = lambda z: nlp.constraints(z, params)  # noqa: E731
        f, grad_f = jax.value_and_grad(nlp.objective)(x, params)
        c, jac = stages.jacobian_blocks(st, cons, x)
        jt_mult = stages.jacobian_transpose_times(st, jac, jnp.concatenate([state.y, state.lam]))
        s = state.slack

        # ---- barrier update (monotone), possibly several times, then convergence of the original problem
        def mu_cond(carry):
            mu, _ = carry
            e_mu, _, _ = errors(x, s, c, grad_f, jt_mult, state, mu)
            return (e_mu <= options.kappa_eps * mu) & (mu > mu_min)

        def mu_body(carry):
            mu, _ = carry
            return jnp.maximum(mu_min, jnp.minimum(options.kappa_mu * mu, mu ** options.theta_mu)), jnp.asarray(True)

        mu, mu_changed = jax.lax.while_loop(mu_cond, mu_body, (state.mu, jnp.asarray(False)))
        state = state._replace(mu=mu)
        e0, dual_inf, viol = errors(x, s, c, grad_f, jt_mult, state, 0.0)
        converged = (e0 <= options.tol) & (viol <= options.constr_viol_tol)
        finite_now = jnp.isfinite(f) & jnp.all(jnp.isfinite(c)) & jnp.all(jnp.isfinite(grad_f))
        filter_next = jnp.where(mu_changed, 0, loop.filter_next)
        filter_theta = jnp.where(mu_changed, jnp.inf, loop.filter_theta)
        filter_phi = jnp.where(mu_changed, jnp.inf, loop.filter_phi)

        # ---- Newton direction
        h, r_g = c[:me], c[me:] - relax + s
        gl, gu = _gaps(x, b)
        sigma_s = state.lam / s
        row_mult = jnp.concatenate([state.y, mu / s + sigma_s * r_g])
        jt_row = stages.jacobian_transpose_times(st, jac, row_mult)
        rhs = -b.free * (grad_f + jt_row - b.has_lower * mu / gl + b.has_upper * mu / gu)
        hess, m0 = newton_matrix(state, x, jac)
        fac, fac_ok, delta_w = regularised_factor(m0, loop.delta_last)
        sigma_x = b.has_lower * state.z_lower / gl + b.has_upper * state.z_upper / gu
        flat = lambda parts: jnp.concatenate([v.ravel() for v in parts])  # noqa: E731
        pad = jnp.zeros(mi, dtype)

        j_times = lambda v: stages.jacobian_times(st, jac, v)  # noqa: E731
        jt_times = lambda u: stages.jacobian_transpose_times(st, jac, u)  # noqa: E731

        def regularised_solve(q_x, q_y):
            """[K J_h^T; J_h -delta_c I] (a, b) = (q_x, q_y) through the condensed factor; also J a."""
            jt_q = jt_times(jnp.concatenate([q_y, pad]))
            a = b.free * flat(kkt_banded.solve(fac, *split(b.free * (q_x + jt_q / options.delta_c))))
            j_a = j_times(a)
            return a, (j_a[:me] - q_y) / options.delta_c, j_a

        # iterative refinement towards the unregularised system [K J_h^T; J_h 0] (dx, dy) = (rhs, -h), with
        # K = W + Sigma_x + delta_w I + J_g^T Sigma_s J_g applied from the blocks (no cancellation against
        # 1/delta_c); J dx is carried along (J is linear), so every solve costs one product with J and one with J^T
        dx, dy, j_dx = regularised_solve(rhs, -h)
        for _ in range(options.refinement_steps):
            k_dx_jt = b.free * (flat(kkt_banded.matvec(hess, *split(dx))) + (sigma_x + delta_w) * dx
                                + jt_times(jnp.concatenate([dy, sigma_s * j_dx[me:]])))
            ax, ay, j_ax = regularised_solve(rhs - k_dx_jt, -h - j_dx[:me])
            dx, dy, j_dx = dx + ax, dy + ay, j_dx + j_ax
        ds = -r_g - j_dx[me:]
        dlam = mu / s - state.lam - sigma_s * ds
        dzl = b.has_lower * (mu / gl - state.z_lower - state.z_lower / gl * dx)
        dzu = b.has_upper * (mu / gu - state.z_upper + state.z_upper / gu * dx)

        tau = jnp.maximum(options.tau_min, 1.0 - mu)
        alpha_primal = jnp.minimum(_fraction_to_boundary(tau, gl, dx, b.has_lower),
                                   _fraction_to_boundary(tau, gu, -dx, b.has_upper))
        alpha_primal = jnp.minimum(alpha_primal, _fraction_to_boundary(tau, s, ds, jnp.ones_like(s)))
        alpha_dual = jnp.minimum(_fraction_to_boundary(tau, state.z_lower, dzl, b.has_lower),
                                 _fraction_to_boundary(tau, state.z_upper, dzu, b.has_upper))
        alpha_dual = jnp.minimum(alpha_dual, _fraction_to_boundary(tau, state.lam, dlam, jnp.ones_like(s)))

        # ---- filter line search
        theta, phi = _merit_of(b, x, s, mu, relax, f, c, me)
        grad_phi_d = (jnp.dot(grad_f, dx) - mu * jnp.sum(b.has_lower * dx / gl) + mu * jnp.sum(b.has_upper * dx / gu)
                      - mu * jnp.sum(ds / s))
        gamma_theta, gamma_phi, gamma_alpha, eta, delta, s_theta, s_phi = 1e-5, 1e-8, 0.05, 1e-4, 1.0, 1.1, 2.3
        descent = grad_phi_d < 0
        neg = jnp.where(descent, -grad_phi_d, 1.0)
        alpha_min = gamma_alpha * jnp.where(
            descent,
            jnp.where(theta <= loop.theta_min,
                      jnp.minimum(jnp.minimum(gamma_theta, gamma_phi * theta / neg),
                                  delta * theta ** s_theta / neg ** s_phi),
                      jnp.minimum(gamma_theta, gamma_phi * theta / neg)),
            gamma_theta)
        tiny_step = jnp.max(jnp.abs(dx) / (1.0 + jnp.abs(x)), initial=0.0) < 10 * jnp.finfo(dtype).eps

        def trial(alpha):
            theta_t, phi_t = _merit(nlp, b, params, x + alpha * dx, s + alpha * ds, mu, relax)
            switching = descent & (alpha * neg ** s_phi > delta * theta ** s_theta) & (theta <= loop.theta_min)
            armijo = phi_t <= phi + eta * alpha * grad_phi_d
            sufficient = (theta_t <= (1 - gamma_theta) * theta) | (phi_t <= phi - gamma_phi * theta)
            blocked = jnp.any((theta_t >= filter_theta) & (phi_t >= filter_phi))
            ok = (jnp.isfinite(theta_t) & jnp.isfinite(phi_t) & (theta_t <= loop.theta_max) & ~blocked
                  & jnp.where(switching, armijo, sufficient))
            return ok, switching & armijo

        def ls_cond(carry):
            alpha, ok, _, count = carry
            return ~ok & (alpha >= alpha_min) & (count < options.max_backtracks)

        def ls_body(carry):
            alpha, _, _, count = carry
            alpha = jnp.where(count == 0, alpha, 0.5 * alpha)
            ok, f_type = trial(alpha)
            return alpha, ok, f_type, count + 1

        alpha, accepted, f_type, trials = jax.lax.while_loop(
            ls_cond, ls_body, (alpha_primal, tiny_step, jnp.asarray(True), jnp.asarray(0)))

        # ---- soft restoration (Ipopt's): when the filter rejects every trial, take the primal-dual step anyway
        # if it reduces the barrier problem's primal-dual error E_mu
        alpha_soft = jnp.minimum(alpha_primal, alpha_dual)

        def soft_step_reduces_error(_):
            x_t, s_t = x + alpha_soft * dx, s + alpha_soft * ds
            state_t = IpState(s_t, state.y + alpha_soft * dy, state.lam + alpha_soft * dlam,
                              state.z_lower + alpha_soft * dzl, state.z_upper + alpha_soft * dzu, mu)
            grad_t = jax.grad(nlp.objective)(x_t, params)
            c_t, vjp_t = jax.vjp(cons, x_t)
            (jt_t,) = vjp_t(jnp.concatenate([state_t.y, state_t.lam]))
            e_t = errors(x_t, s_t, c_t, grad_t, jt_t, state_t, mu)[0]
            return jnp.isfinite(e_t) & (e_t <= 0.9999 * errors(x, s, c, grad_f, jt_mult, state, mu)[0])

        soft = jax.lax.cond(accepted, lambda _: jnp.asarray(False), soft_step_reduces_error, None)
        alpha = jnp.where(soft, alpha_soft, alpha)
        alpha_dual = jnp.where(soft, alpha_soft, alpha_dual)
        accepted = accepted | soft
        augment = accepted & ~f_type & ~tiny_step & ~soft
        slot = filter_next % options.filter_size
        filter_theta = jnp.where(augment, filter_theta.at[slot].set((1 - gamma_theta) * theta), filter_theta)
        filter_phi = jnp.where(augment, filter_phi.at[slot].set(phi - gamma_phi * theta), filter_phi)
        filter_next = filter_next + augment.astype(filter_next.dtype)

        # ---- take the step (dual step length for the bound multipliers, primal for y)
        x_new = x + alpha * dx
        s_new = s + alpha * ds
        gl_new, gu_new = _gaps(x_new, b)
        kappa = options.kappa_sigma
        zl = b.has_lower * jnp.clip(state.z_lower + alpha_dual * dzl, mu / (kappa * gl_new), kappa * mu / gl_new)
        zu = b.has_upper * jnp.clip(state.z_upper + alpha_dual * dzu, mu / (kappa * gu_new), kappa * mu / gu_new)
        lam = jnp.clip(state.lam + alpha_dual * dlam, mu / (kappa * s_new), kappa * mu / s_new)
        stepped = IpState(s_new, state.y + alpha * dy, lam, zl, zu, mu)

        status = jnp.where(converged, OptimStatus.CONVERGED,
                           jnp.where(~finite_now, OptimStatus.NONFINITE,
                                     jnp.where(~fac_ok, OptimStatus.REGULARISATION_FAILED,
                                               jnp.where(~accepted,
                                                         jnp.where(viol > options.constr_viol_tol,
                                                                   OptimStatus.INFEASIBLE, OptimStatus.LINE_SEARCH_FAILED),
                                                         _RUNNING)))).astype(jnp.int32)
        # local infeasibility: at the end of each window, the least violation far from zero and hardly lower
        least = jnp.minimum(loop.least_violation, viol)
        window = jnp.asarray(options.stall_window)
        edge = (window > 0) & ((loop.iteration + 1) % jnp.maximum(window, 1) == 0)
        stalled = edge & (least > options.stall_violation) & (least > options.stall_decrease * loop.window_violation)
        status = jnp.where((status == _RUNNING) & stalled, OptimStatus.LOCALLY_INFEASIBLE, status).astype(jnp.int32)
        window_violation = jnp.where(edge, least, loop.window_violation)
        go = status == _RUNNING
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, o: jnp.where(go, a, o), new, old)  # noqa: E731
        return _Loop(
            x=keep(x_new, x), state=keep(stepped, state), filter_theta=filter_theta, filter_phi=filter_phi,
            filter_next=filter_next, theta_max=loop.theta_max, theta_min=loop.theta_min,
            delta_last=jnp.where(delta_w > 0, delta_w, loop.delta_last), iteration=loop.iteration + go,
            evaluations=loop.evaluations + 1 + trials, status=status, dual_inf=dual_inf, violation=viol,
            least_violation=least, window_violation=window_violation)

    theta0, _ = _merit(nlp, b, params, x0, start.slack, start.mu, relax)
    size = options.filter_size
    init = _Loop(
        x=x0, state=start, filter_theta=jnp.full(size, jnp.inf, dtype), filter_phi=jnp.full(size, jnp.inf, dtype),
        filter_next=jnp.asarray(0), theta_max=1e4 * jnp.maximum(1.0, theta0),
        theta_min=1e-4 * jnp.maximum(1.0, theta0), delta_last=jnp.asarray(0.0, dtype), iteration=jnp.asarray(0),
        evaluations=jnp.asarray(0), status=jnp.asarray(_RUNNING, jnp.int32), dual_inf=jnp.asarray(jnp.inf, dtype),
        violation=jnp.asarray(jnp.inf, dtype), least_violation=jnp.asarray(jnp.inf, dtype),
        window_violation=jnp.asarray(jnp.inf, dtype))
    out = jax.lax.while_loop(lambda lp: (lp.status == _RUNNING) & (lp.iteration < options.max_iter), iterate, init)
    status = jnp.where(out.status == _RUNNING, OptimStatus.MAX_ITERATIONS, out.status).astype(jnp.int32)
    c = nlp.constraints(out.x, params)
    violation = jnp.maximum(jnp.max(jnp.abs(c[:me]), initial=0.0), jnp.max(jnp.maximum(c[me:], 0.0), initial=0.0))
    return Solution(value=out.x, objective=nlp.objective(out.x, params), state=out.state,
                    stats=Stats(out.iteration, out.evaluations, out.dual_inf, violation), status=status)
