"""The one program definition: shapes, gradients, closed-form cases, backends that agree."""

from __future__ import annotations

import casadi
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cheetah_jax.program import (
    CONSTRAINT_GROUPS,
    JAX,
    NUMPY,
    Kind,
    Layout,
    Variables,
    body_rates,
    equality_residuals,
    inequality_residuals,
    initial_guess,
    object_backend,
    objective,
    torque,
    variable_bounds,
)
from cheetah_jax.program.constraints import body_dynamics

VARIANTS = [
    dict(task="translate", phases=2, knots=3, contact_per="phase", scheme="euler"),
    dict(task="periodic", phases=3, knots=2, contact_per="knot", scheme="trapezoidal"),
    dict(task="stand", phases=1, knots=4, contact_per="phase", scheme="trapezoidal", terrain="slope", angle_deg=8.0),
    dict(task="translate", phases=2, knots=2, contact_per="knot", scheme="euler", terrain="slope", angle_deg=-6.0),
    dict(task="translate", phases=2, knots=3, contact_per="phase", scheme="euler", terrain="regions",
         regions=((-1.0, 0.05, 0.0), (0.15, 0.4, 0.05), (0.5, 2.0, 0.02)), swing_clearance=0.05),
    dict(task="periodic", phases=2, knots=2, contact_per="knot", scheme="trapezoidal", terrain="regions",
         regions=((-1.0, 0.2, 0.0), (0.35, 2.0, 0.04)), stance="position"),
    dict(task="translate", phases=2, knots=3, contact_per="phase", scheme="euler", stance="position"),
]


def expected_rows(problem) -> dict[str, tuple[int, int]]:
    """(feet, rows) of every group at each of its locations."""
    regions, velocity = problem.n_regions, problem.stance == "velocity"
    return {"body_dynamics": (1, 6), "foot_dynamics": (2, 2 if velocity else 0), "contact": (2, 9 if velocity else 5),
            "stance_hold": (2, 0 if velocity else 4), "terrain": (2, 1),
            "swing_clearance": (2, 1 if problem.swing_clearance else 0), "foothold": (2, 2 * regions),
            "foothold_choice": (2, regions + 1 if regions else 0), "kinematics": (2, 4), "friction": (2, 3),
            "timing": (1, 2)}


def random_point(problem, seed=0) -> Variables:
    """A random point inside the variable bounds (contacts fractional)."""
    rng = np.random.default_rng(seed)
    lower, upper = variable_bounds(problem)
    return Variables(*(lo + (hi - lo) * rng.uniform(size=lo.shape) for lo, hi in zip(lower, upper)))


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v['task']}-{v['contact_per']}-{v['scheme']}")
def test_every_block_has_its_documented_dimensions(problem_factory, variant):
    problem = problem_factory(**variant)
    n, p = problem.n_knots, problem.n_phases
    v = initial_guess(problem)
    assert v.body.shape == (n, 6) and v.foot_pos.shape == v.force.shape == (n, 2, 2)
    assert v.foot_vel.shape == (n, 2, 2 if problem.stance == "velocity" else 0)
    assert v.contact.shape == ((p, 2) if variant["contact_per"] == "phase" else (n, 2))
    assert v.durations.shape == (p,)
    locations = {"body_dynamics": n - 1, "foot_dynamics": n - 1, "timing": p, "swing_clearance": p,
                 "foothold_choice": v.contact.shape[0],
                 "stance_hold": n if problem.task_kind == "periodic" and problem.stance == "position" else n - 1}
    assert v.region.shape == v.contact.shape + (problem.n_regions,)
    for group in CONSTRAINT_GROUPS:
        r = group.residual(problem, v, NUMPY)
        if group.name == "boundary":
            foot_velocities = 4 if problem.stance == "velocity" else 0
            rows = 13 if problem.task_kind != "periodic" else 1 + 5 + 4 + 4 + foot_velocities + 1 + 1
            assert r.shape == (1, 1, rows)
        else:
            assert r.shape == (locations.get(group.name, n), *expected_rows(problem)[group.name]), group.name
    layout = Layout(problem)
    z = layout.flatten(v, NUMPY)
    assert z.shape == (layout.size,) == (sum(np.size(part) for part in v),)
    back = layout.unflatten(z)
    assert all(np.array_equal(a, b) for a, b in zip(back, v))
    assert len(layout.names()) == layout.size


@pytest.mark.parametrize("variant", VARIANTS[:2] + VARIANTS[4:6], ids=["euler-phase", "trapezoidal-knot", "regions",
                                                                       "regions-position"])
def test_residual_jacobians_match_finite_differences(problem_factory, variant):
    problem = problem_factory(**variant)
    layout = Layout(problem)
    z0 = layout.flatten(random_point(problem, seed=1), NUMPY)
    rng = np.random.default_rng(2)
    directions = rng.normal(size=(3, layout.size))
    for group in CONSTRAINT_GROUPS:
        def residual(z, group=group):
            return group.residual(problem, layout.unflatten(z), JAX).reshape(-1)

        jac = np.asarray(jax.jit(jax.jacfwd(residual))(jnp.asarray(z0)))
        for d in directions:
            eps = 1e-6
            fd = (np.asarray(group.residual(problem, layout.unflatten(z0 + eps * d), NUMPY)).reshape(-1)
                  - np.asarray(group.residual(problem, layout.unflatten(z0 - eps * d), NUMPY)).reshape(-1)) / (2 * eps)
            np.testing.assert_allclose(jac @ d, fd, rtol=1e-6, atol=1e-7, err_msg=group.name)
    grad = np.asarray(jax.grad(lambda z: objective(problem, layout.unflatten(z), JAX))(jnp.asarray(z0)))
    for d in directions:
        fd = (objective(problem, layout.unflatten(z0 + 1e-6 * d), NUMPY)
              - objective(problem, layout.unflatten(z0 - 1e-6 * d), NUMPY)) / 2e-6
        np.testing.assert_allclose(grad @ d, fd, rtol=1e-6)


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v['task']}-{v['scheme']}-{v.get('terrain', 'flat')}")
def test_numpy_jax_and_symbolic_backends_agree(problem_factory, variant):
    problem = problem_factory(**variant)
    layout = Layout(problem)
    z = layout.flatten(random_point(problem, seed=3), NUMPY)

    def everything(v, xp):
        return [equality_residuals(problem, v, xp), inequality_residuals(problem, v, xp), objective(problem, v, xp)]

    reference = np.concatenate([np.ravel(a) for a in everything(layout.unflatten(z), NUMPY)])
    with_jax = np.concatenate([np.ravel(a) for a in jax.jit(lambda z: everything(layout.unflatten(z), JAX))(z)])
    symbols = casadi.SX.sym("z", layout.size)
    v_sym = layout.unflatten(np.array([symbols[i] for i in range(layout.size)], dtype=object))
    rows = everything(v_sym, object_backend(casadi.sin, casadi.cos))
    fun = casadi.Function("f", [symbols], [casadi.vertcat(*rows[0], *rows[1], rows[2])])
    with_casadi = np.asarray(fun(z)).ravel()
    np.testing.assert_allclose(with_jax, reference, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(with_casadi, reference, rtol=1e-12, atol=1e-12)


def ballistic(problem, times):
    """Exact flight with no contact: a parabola, constant spin."""
    v0 = np.array([1.0, 0.5, 0.3])
    n = len(times)
    body = np.zeros((n, 6))
    body[:, 0] = 0.1 + v0[0] * times
    body[:, 1] = 0.6 + v0[1] * times - 0.5 * problem.gravity * times ** 2
    body[:, 2] = 0.05 + v0[2] * times
    body[:, 3] = v0[0]
    body[:, 4] = v0[1] - problem.gravity * times
    body[:, 5] = v0[2]
    return body


def test_ballistic_flight_is_the_parabola(problem_factory):
    for scheme in ("euler", "trapezoidal"):
        problem = problem_factory(phases=2, knots=5, scheme=scheme)
        v = initial_guess(problem)
        times = np.linspace(0, problem.duration, problem.n_knots)
        v = v._replace(body=ballistic(problem, times), force=np.zeros_like(v.force),
                       contact=np.zeros_like(v.contact))
        r = body_dynamics(problem, v, NUMPY)[:, 0, :]
        h = problem.duration / problem.n_intervals
        if scheme == "trapezoidal":  # exact for constant acceleration
            np.testing.assert_allclose(r, 0.0, atol=1e-12)
        else:  # Euler's local error on y is exactly -g h^2 / 2 ... with sign: y_{k+1} - y_k - h vy_k = -g h^2 / 2
            np.testing.assert_allclose(r[:, 1], -0.5 * problem.gravity * h ** 2, rtol=1e-10)
            np.testing.assert_allclose(np.delete(r, 1, axis=1), 0.0, atol=1e-12)


def smooth_arc(problem, times):
    """Body pushed by a smooth force through its CoM (no torque): x'' = A sin(w t) / m, y'' = B cos(w t) / m."""
    a, b, w, m = 30.0, 20.0, 6.0, problem.mass
    body = np.zeros((len(times), 6))
    body[:, 0] = a / m * (times / w - np.sin(w * times) / w ** 2)
    body[:, 3] = a / m * (1 - np.cos(w * times)) / w
    body[:, 1] = 0.5 + b / m * (1 - np.cos(w * times)) / w ** 2 - 0.5 * problem.gravity * times ** 2
    body[:, 4] = b / m * np.sin(w * times) / w - problem.gravity * times
    force = np.zeros((len(times), 2, 2))
    force[:, 0, 0] = a * np.sin(w * times)
    force[:, 0, 1] = b * np.cos(w * times)
    return body, force


def test_trapezoidal_beats_euler_with_the_expected_order(problem_factory):
    errors = {"euler": [], "trapezoidal": []}
    knots = (4, 8, 16)
    for scheme in errors:
        for k in knots:
            problem = problem_factory(phases=2, knots=k, scheme=scheme)
            v = initial_guess(problem)
            times = np.linspace(0, problem.duration, problem.n_knots)
            body, force = smooth_arc(problem, times)
            v = v._replace(body=body, force=force, foot_pos=np.repeat(body[:, None, :2], 2, axis=1))
            errors[scheme].append(np.abs(body_dynamics(problem, v, NUMPY)).max())
    local_order = {s: np.log2(np.array(e[:-1]) / np.array(e[1:])) for s, e in errors.items()}
    # local truncation error O(h^2) for Euler, O(h^3) for trapezoidal (global orders 1 and 2)
    assert np.all(np.abs(local_order["euler"] - 2.0) < 0.15), local_order
    assert np.all(np.abs(local_order["trapezoidal"] - 3.0) < 0.15), local_order
    assert all(t < e for t, e in zip(errors["trapezoidal"], errors["euler"]))


def test_torque_is_the_planar_cross_product():
    body = np.array([[0.2, 0.5, 0.0, 0, 0, 0]])
    foot = np.array([[[0.7, 0.0], [-0.3, 0.1]]])
    force = np.array([[[1.0, 2.0], [-3.0, 4.0]]])
    expected = (0.5 * 2.0 - (-0.5) * 1.0) + ((-0.5) * 4.0 - (-0.4) * (-3.0))
    assert torque(body, foot, force)[0] == pytest.approx(expected)


def test_physical_big_m_values_follow_from_the_robot(problem_factory):
    problem = problem_factory()
    assert problem.big_m_force == pytest.approx(2.0 * problem.mass * problem.gravity)
    assert problem.big_m_velocity == pytest.approx(5.0)
    assert problem.big_m_height > problem.nominal_height
    rates = body_rates(problem, initial_guess(problem), NUMPY)
    assert rates.shape == (problem.n_knots, 6)
    for group in CONSTRAINT_GROUPS:
        assert group.doc, f"{group.name} documents what it approximates"
        assert group.kind in (Kind.EQUALITY, Kind.INEQUALITY)
