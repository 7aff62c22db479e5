"""Plan -> Brax bridge: kinematics against MuJoCo, IK round trip, retargeting, real Brax transitions."""

import dataclasses
import json
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

from cheetah_jax import kinematics as kin
from cheetah_jax.brax_bridge import demos, mpc, quality, retarget, tracking
from cheetah_jax.config import ConfigError
from cheetah_jax.mjcf import brax_half_cheetah_xml

MODEL = kin.load_model()
STEPS = 60  # a short rollout: compile cost dominates
DT = 0.05
# made by: cheetah-jax plan configs/periodic.toml --solver relaxed --out <dir> (copied from results/demos/plans)
PLAN_FILE = Path(__file__).parent / "data" / "periodic_v1.2_plan.json"


def hand_made_bound(speed=1.5, period=0.5, knots=40, height=0.45, lift=0.08, duty=0.4) -> retarget.PlanTrajectory:
    """A periodic bound: each foot in stance for `duty` of the cycle, half a cycle apart, feet at their nominal
    contact points; forces carry the weight in stance. Not dynamically exact: it only needs to be a plausible
    reference to track."""
    t = np.linspace(0.0, period, knots + 1)
    body = np.zeros((knots + 1, 6))
    body[:, 0], body[:, 1], body[:, 3] = speed * t, height, speed
    foot_pos = np.zeros((knots + 1, 2, 2))
    force, contact = np.zeros_like(foot_pos), np.zeros((knots + 1, 2))
    stride = speed * duty * period
    for foot, (leg, offset) in enumerate([("front", 0.5), ("back", 0.0)]):
        nominal = kin.foot_tip(MODEL.leg(leg), np.zeros(3))[0] - MODEL.com_offset[0]
        phase = (t / period + offset) % 1.0
        stance = phase < duty
        swing = np.clip((phase - duty) / (1 - duty), 0, 1)
        rel = np.where(stance, nominal + stride / 2 - stride * phase / duty,
                       nominal - stride / 2 + stride * (swing - np.sin(2 * np.pi * swing) / (2 * np.pi)))
        foot_pos[:, foot, 0] = body[:, 0] + rel
        foot_pos[:, foot, 1] = np.where(stance, 0.0, lift * 0.5 * (1 - np.cos(2 * np.pi * swing)))
        force[:, foot, 1] = np.where(stance, MODEL.total_mass * 9.81 / (2 * duty), 0.0)
        contact[:, foot] = stance
    foot_vel = np.gradient(foot_pos, t, axis=0) * (1 - contact)[..., None]
    return retarget.PlanTrajectory(t=t, body=body, foot_pos=foot_pos, foot_vel=foot_vel, force=force,
                                   contact=contact, com_offset=MODEL.com_offset, periodic=True)


def test_leg_kinematics_match_mujoco():
    m = mujoco.MjModel.from_xml_path(str(brax_half_cheetah_xml()))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(5):
        d.qpos[:] = rng.uniform(-0.6, 0.6, m.nq)
        mujoco.mj_kinematics(m, d)
        root = np.array([d.qpos[0], d.qpos[1] + MODEL.torso_height, d.qpos[2]])
        for leg, geom in zip(MODEL.legs, ("bfoot", "ffoot")):
            g = m.geom(geom).id
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
            ends = np.array([(d.geom_xpos[g] + s * axis)[[0, 2]] for s in (1, -1)])
            tip = kin.world_from_torso(root, kin.foot_tip(leg, d.qpos[list(leg.qpos_index)]))
            assert np.min(np.linalg.norm(ends - tip, axis=1)) < 1e-12


def test_tip_jacobian_matches_finite_differences():
    leg = MODEL.leg("front")
    q = np.array([0.2, -0.3, 0.1])
    eps = 1e-6
    numeric = np.stack([(kin.foot_tip(leg, q + eps * e) - kin.foot_tip(leg, q - eps * e)) / (2 * eps)
                        for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(kin.tip_jacobian(leg, q), numeric, atol=1e-8)


@pytest.mark.parametrize("leg", MODEL.legs, ids=lambda leg: leg.name)
def test_ik_round_trip_on_random_reachable_targets(leg):
    rng = np.random.default_rng(1)
    targets = kin.foot_tip(leg, rng.uniform(leg.lower, leg.upper, (500, 3)))
    result = kin.inverse_kinematics(leg, targets)
    assert result.reachable.all()
    assert np.all((result.q >= leg.lower) & (result.q <= leg.upper))
    np.testing.assert_allclose(kin.foot_tip(leg, result.q), targets, atol=1e-9)
    assert result.error.max() < 1e-9


def test_ik_flags_targets_out_of_reach():
    leg = MODEL.leg("back")
    result = kin.inverse_kinematics(leg, leg.hip + np.array([[0.0, -1.5], [0.9, 0.0]]))
    assert not result.reachable.any()
    assert np.all(result.error > 0.3)
    assert np.all((result.q >= leg.lower) & (result.q <= leg.upper))


@pytest.fixture(scope="module")
def reference():
    return retarget.retarget(hand_made_bound(), STEPS, DT)


def test_retarget_conventions_and_periodic_repeat(reference):
    traj = hand_made_bound()
    assert reference.reachable.all() and reference.ik_error.max() < 1e-9
    np.testing.assert_allclose(reference.qpos[:, 2], -reference.body[:, 2])  # rooty = -theta
    # torso origin + R(pitch) com_offset is the body point r
    r = reference.qpos[:, [0, 1]] + [0.0, MODEL.torso_height] + kin.rotate(
        reference.qpos[:, 2], np.broadcast_to(MODEL.com_offset, (STEPS + 1, 2)))
    np.testing.assert_allclose(r, reference.body[:, :2], atol=1e-12)
    cycle = round(traj.duration / DT)  # 10 steps
    shifted = reference.qpos[cycle:] - reference.qpos[:-cycle]
    np.testing.assert_allclose(shifted[:, 0], traj.cycle_shift, atol=1e-9)
    np.testing.assert_allclose(shifted[:, 1:], 0.0, atol=1e-9)
    # stance feet stay put and the planned contact point is where FK of the joints puts it
    feet = quality.contact_points(reference.qpos, MODEL) + reference.qpos[:, None, [0, 1]] + [0.0, MODEL.torso_height]
    np.testing.assert_allclose(feet, reference.foot, atol=1e-9)
    np.testing.assert_allclose(reference.foot[:, :, 1][reference.contact == 1], 0.0, atol=1e-12)


@pytest.fixture(scope="module")
def recorder():
    return demos.DemoRecorder(STEPS, seed=0, episodes=1, start="reference")


@pytest.fixture(scope="module")
def episode(recorder, reference):
    out = recorder.record(reference, demos.ControllerOptions().gains())
    return recorder.env, jax.tree.map(lambda a: np.asarray(a)[0], out)


def test_short_demo_from_periodic_plan_moves_forward(episode, reference):
    env, out = episode
    assert out.obs.shape == (STEPS, 17) and out.actions.shape == (STEPS, 6) and out.rewards.shape == (STEPS,)
    assert np.all(np.abs(out.actions) <= 1.0)
    metrics = quality.episode_metrics(out.rewards, out.qpos, float(env.dt))
    assert metrics["mean_speed"] > 0.3
    assert not metrics["fell"]
    assert metrics["return"] > 0.0


def test_replayed_actions_reproduce_recorded_next_observations(episode, reference):
    env, out = episode
    arrays = demos.demo_arrays(jax.tree.map(lambda a: a[None], out), reference)

    def replay(q, qd, action):
        state = env.pipeline_init(q, qd)
        return env._get_obs(env.pipeline_step(state, action))

    next_obs = np.asarray(jax.jit(jax.vmap(replay))(arrays["qpos"], arrays["qvel"], arrays["actions"]))
    np.testing.assert_allclose(next_obs, arrays["next_obs"], atol=1e-4)
    np.testing.assert_allclose(arrays["obs"], np.concatenate([arrays["qpos"][:, 1:], arrays["qvel"]], axis=1))
    np.testing.assert_allclose(arrays["obs"][1:], arrays["next_obs"][:-1])


def test_demo_files_hold_concatenated_episodes(tmp_path, episode, reference):
    _, out = episode
    two = jax.tree.map(lambda a: np.stack([a, a]), out)
    path = demos.save_npz(tmp_path / "demo.npz", demos.demo_arrays(two, reference))
    loaded = np.load(path)
    assert loaded["qpos_ref"].shape == (2 * STEPS, 9) and loaded["next_obs"].shape == (2 * STEPS, 17)
    np.testing.assert_array_equal(np.flatnonzero(loaded["truncations"]), [STEPS - 1, 2 * STEPS - 1])
    np.testing.assert_array_equal(loaded["next_qpos"][STEPS - 1], out.qpos[-1])


@pytest.mark.slow  # compiles the MPC labeller (tiny sizes)
def test_the_mpc_labeller_labels_the_states_the_learner_drives_to(recorder, reference):
    """DAgger's expert: the learner's actions drive the env (an open-loop replay of them gives the recorded states),
    the labels are the MPC's own actions at those states, and with beta = 1 the labels are what is executed."""
    import jax.numpy as jnp

    options = mpc.MPCOptions(horizon=2, samples=3, replan=1)
    label = mpc.make_mpc_labeller(recorder.env, options, 5, MODEL.torso_height,
                                  lambda gain, obs: jnp.tanh(gain * obs[3:9]))
    tgt, gains = tracking.targets(reference), demos.ControllerOptions().gains()
    state0 = jax.tree.map(lambda a: a[0], recorder.initial_states(reference))
    out = jax.tree.map(np.asarray, label(gains, tgt, state0, jax.random.PRNGKey(0), 2.0, 0.0))
    np.testing.assert_allclose(out.actions, np.tanh(2.0 * out.obs[:, 3:9]), atol=1e-6)
    replay = tracking.make_open_loop(recorder.env)(jnp.asarray(out.actions), state0)
    np.testing.assert_allclose(np.asarray(replay.obs), out.obs, atol=1e-5)
    np.testing.assert_allclose(np.asarray(replay.rewards), out.rewards, atol=1e-5)
    assert np.all(np.abs(out.labels) <= 1.0) and np.abs(out.labels - out.actions).max() > 0.1
    assert np.all((out.phase >= 1) & (out.phase <= len(tgt.qpos) - options.horizon))
    expert = jax.tree.map(np.asarray, label(gains, tgt, state0, jax.random.PRNGKey(0), 2.0, 1.0))
    np.testing.assert_allclose(expert.actions, expert.labels)
    # averaged labels (several re-plans a state): the learner still drives to the same states, labelled otherwise
    averaged = mpc.make_mpc_labeller(recorder.env, options, 5, MODEL.torso_height,
                                     lambda gain, obs: jnp.tanh(gain * obs[3:9]), draws=3)
    mean = jax.tree.map(np.asarray, averaged(gains, tgt, state0, jax.random.PRNGKey(0), 2.0, 0.0))
    np.testing.assert_allclose(mean.obs, out.obs, atol=1e-5)
    assert np.all(np.abs(mean.labels) <= 1.0) and np.abs(mean.labels - out.labels).max() > 1e-3
    # labels re-planned from plain PD at every state (no plan carried): the same states, other labels
    longer = mpc.MPCOptions(horizon=4, samples=8, replan=1)
    carried, fresh = (jax.tree.map(np.asarray, mpc.make_mpc_labeller(
        recorder.env, longer, 5, MODEL.torso_height, lambda gain, obs: jnp.tanh(gain * obs[3:9]), carry_plan=carry)(
        gains, tgt, state0, jax.random.PRNGKey(0), 2.0, 0.0)) for carry in (True, False))
    np.testing.assert_allclose(fresh.obs, carried.obs, atol=1e-5)
    np.testing.assert_allclose(fresh.labels[0], carried.labels[0], atol=1e-6)  # the first step has no plan behind it
    assert np.abs(fresh.labels[1:] - carried.labels[1:]).max() > 1e-3


def test_demos_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "demos.toml"
    bad.write_text('[demos]\nstart = "sideways"\n[[plan]]\nname = "a"\nfile = "p.json"\n')
    with pytest.raises(ConfigError, match="demos.start"):
        demos.load_demos_config(bad)
    bad.write_text('[controler]\nkp = 1\n')
    with pytest.raises(ConfigError, match="controler"):
        demos.load_demos_config(bad)
    bad.write_text('[demos]\nsteps = 10\n')
    with pytest.raises(ConfigError, match="plan"):
        demos.load_demos_config(bad)


def _demos_config(tmp_path, plan_file):
    path = tmp_path / "demos.toml"
    path.write_text(f'[demos]\noutput = "{tmp_path / "out"}"\nsteps = {STEPS}\nepisodes = 1\ntune = false\n'
                    'start = "reference"\n'
                    f'[[plan]]\nname = "p"\nfile = "{plan_file}"\n')
    return demos.load_demos_config(path)


def test_demo_from_a_planner_plan_file(tmp_path, recorder):
    cfg = _demos_config(tmp_path, PLAN_FILE)
    meta = demos.make_demo(recorder, cfg.plans[0], cfg)
    assert meta["plan"]["periodic"] and meta["falls"] == 0 and meta["mean_speed"] > 0.3
    assert all(leg["unreachable_samples"] == 0 for leg in meta["reach"].values())
    out = tmp_path / "out" / "p"
    assert json.loads((out / "demo.json").read_text())["return"] == pytest.approx(meta["return"])
    assert np.load(out / "demo.npz")["obs"].shape == (STEPS, 17) and (out / "tracking.png").is_file()
    assert (out / "course.png").is_file() and len(meta["episodes"][0]["windows"]) == 1  # 60 steps: one window
    saved = json.loads((out / "demo.json").read_text())  # as a demo recorded before [[plan]] had a policy key
    saved["config"]["plans"] = [{k: v for k, v in p.items() if k != "policy"} for p in saved["config"]["plans"]]
    saved["config"]["mpc"] = {k: v for k, v in saved["config"]["mpc"].items() if not k.startswith("phase")}  # nor
    saved["config"]["plan_mpc"] = [saved["config"]["mpc"] for _ in saved["config"]["plan_mpc"]]  # [mpc] a phase
    (out / "demo.json").write_text(json.dumps(saved))
    assert demos.finished_demo(cfg, cfg.plans[0]) is not None  # kept: a rerun resumes after it
    text = (tmp_path / "demos.toml").read_text()
    for change, kept in ((f'[[plan]]\nname = "q"\nfile = "{PLAN_FILE}"\n', True),  # another plan added: kept
                         ('mpc = { w_pitch = 30.0 }\n', False),  # its own tracker changed: recorded again
                         ):
        (tmp_path / "changed.toml").write_text(text + change)
        changed = demos.load_demos_config(tmp_path / "changed.toml")
        assert (demos.finished_demo(changed, changed.plans[0]) is not None) == kept, change
    (tmp_path / "changed.toml").write_text(text.replace(f"steps = {STEPS}", f"steps = {STEPS + 1}"))
    changed = demos.load_demos_config(tmp_path / "changed.toml")
    assert demos.finished_demo(changed, changed.plans[0]) is None  # the run's options changed: recorded again


def test_demo_refuses_a_plan_that_fails_the_verifier(tmp_path, recorder):
    data = json.loads(PLAN_FILE.read_text())
    data["body"]["x"][5] += 0.3
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(data))
    cfg = _demos_config(tmp_path, broken)
    with pytest.raises(ConfigError, match="fails the verifier"):
        demos.make_demo(recorder, cfg.plans[0], cfg)


def test_the_states_of_a_rollout_are_a_reference_with_its_body_feet_and_speed(reference):
    """A plan's retargeted states read back as a reference give the plan's body point, pitch and feet: the geometry
    a policy's rollout is turned into a reference with (it plans no contacts or forces)."""
    again = retarget.reference_from_states(reference.qpos, reference.qvel, DT, MODEL)
    np.testing.assert_allclose(again.body, reference.body, atol=1e-9)
    np.testing.assert_allclose(again.foot, reference.foot, atol=1e-9)
    assert again.plan_speed == pytest.approx(hand_made_bound().mean_speed)
    assert not again.contact.any() and not again.force.any() and again.reachable.all()


def test_windows_of_an_episode_that_follows_its_reference_then_stops(reference):
    """On the reference for 40 steps, then standing still where it was: no lag in the first window; in the second
    the speed is zero and the lag is what the reference advanced meanwhile."""
    qpos, qvel = reference.qpos[:61].copy(), reference.qvel[:61].copy()
    qpos[41:], qvel[41:] = qpos[40], 0.0
    rows = quality.window_metrics(np.ones(60), qpos, qvel, reference, window=40)
    assert [r["first_step"] for r in rows] == [0, 40] and rows[0]["return"] == 40 and rows[1]["return"] == 20
    assert rows[0]["behind_m"] == pytest.approx(0.0) and rows[0]["pitch_rms"] == pytest.approx(0.0)
    assert rows[0]["mean_speed"] == pytest.approx(rows[0]["reference_speed"])
    assert rows[1]["mean_speed"] == 0.0
    assert rows[1]["behind_m"] == pytest.approx(reference.qpos[60, 0] - reference.qpos[40, 0])
    assert "phase_lead_steps" not in rows[0]
    followed = np.r_[np.arange(40), np.full(20, 38)]  # a tracker that reads the phase: in step, then held at 38
    leads = [r["phase_lead_steps"] for r in quality.window_metrics(np.ones(60), qpos, qvel, reference, 40, followed)]
    assert leads == [0, 38 - 59]


RL_POLICIES = Path(__file__).parents[1] / "results" / "warmstart" / "20261215T120015Z"  # committed best policies


def _policy_demos_config(tmp_path, policy, extra=""):
    path = tmp_path / "demos.toml"
    path.write_text(f'[demos]\noutput = "{tmp_path / "out"}"\nsteps = {STEPS}\nepisodes = 1\ntune = false\n'
                    f'start = "reference"\n{extra}[[plan]]\nname = "rl"\npolicy = "{policy}"\n')
    return demos.load_demos_config(path)


def test_a_policy_rollout_is_tracked_from_its_first_state_and_reported_beside_it(tmp_path, recorder):
    cfg = _policy_demos_config(tmp_path, RL_POLICIES / "best_ppo_scratch.zip")
    meta = demos.make_demo(recorder, cfg.plans[0], cfg)
    rollout = meta["plan"]["rollout"]
    assert rollout["steps"] == STEPS and np.isfinite(rollout["return"]) and meta["plan"]["policy"].endswith(".zip")
    assert meta["plan"]["speed"] == pytest.approx(rollout["mean_speed"])
    saved = np.load(tmp_path / "out" / "rl" / "demo.npz")
    assert saved["obs"].shape == (STEPS, 17)
    np.testing.assert_allclose(saved["qpos"][0, 1:], saved["obs"][0, :8])  # tracked from the policy's reset state
    assert demos.finished_demo(cfg, cfg.plans[0])["return"] == pytest.approx(meta["return"])


@pytest.mark.parametrize("policy, extra, message", [
    ("none.zip", "", "not an existing SB3 .zip"),
    (RL_POLICIES / "best_sac_scratch.zip", "", "is a SAC policy"),
])
def test_a_policy_reference_refuses_a_missing_or_sac_policy(tmp_path, recorder, policy, extra, message):
    cfg = _policy_demos_config(tmp_path, tmp_path / policy if policy == "none.zip" else policy, extra)
    with pytest.raises(ConfigError, match=message) as err:
        demos.make_demo(recorder, cfg.plans[0], cfg)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("text, message", [
    ('[demos]\ntune = true\n[[plan]]\nname = "a"\npolicy = "p.zip"\n', "demos.tune = false"),
    ('[demos]\ntune = false\n[controller]\nforce_ff = 1.0\n[[plan]]\nname = "a"\npolicy = "p.zip"\n', "force_ff"),
    ('[[plan]]\nname = "a"\nfile = "p.json"\npolicy = "p.zip"\n', "both a file and a policy"),
])
def test_policy_reference_config_errors_are_one_line(tmp_path, text, message):
    bad = tmp_path / "demos.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        demos.load_demos_config(bad)
    assert "\n" not in str(err.value)


def _numbered_targets(rows: int, cycle: int = 0) -> tracking.Targets:
    """Targets whose row j has every coordinate but the forward position equal to j (mod `cycle` when > 0): a
    state equal to row j is nearest to it alone (or to its repeats)."""
    value = np.arange(rows, dtype=float) % (cycle or rows)
    qpos = np.repeat(value[:, None], 9, axis=1)
    qpos[:, 0] = 7.0 * np.arange(rows)  # the forward position advances and is ignored
    zeros = np.zeros((rows, 2))
    return tracking.Targets(qpos, qpos.copy(), zeros, np.zeros((rows, 6)), np.zeros((rows, 6)))


def _phase(tgt, j, expected, behind=3, ahead=3, cycle=0, horizon=4):
    state = tgt.qpos[j] + np.r_[50.0, np.zeros(8)]  # at target j's pose and rates, elsewhere on the track
    return int(mpc.reference_phase(tgt, state, tgt.qvel[j], expected, behind, ahead, cycle, horizon, DT))


def test_the_state_sets_the_phase_within_the_search_window_of_a_reference_that_does_not_repeat():
    tgt = _numbered_targets(40)
    assert _phase(tgt, 11, expected=10) == 12  # one step ahead of the clock: the window follows the state
    assert _phase(tgt, 7, expected=10) == 8  # and behind it
    assert _phase(tgt, 30, expected=10) == 10 + 3  # a state like step 30 pulls only to the window's edge
    assert _phase(tgt, 2, expected=10) == 10 - 3
    assert _phase(tgt, 39, expected=36) == 40 - 4  # clipped: a 4-step window still fits in the targets
    assert _phase(tgt, 11, expected=10, behind=0, ahead=0) == 10  # no search: the clock


def test_the_phase_of_a_periodic_reference_wraps_around_its_cycle():
    tgt = _numbered_targets(40, cycle=6)
    assert _phase(tgt, 4, expected=1, cycle=6) == 5  # phase 4 of the cycle is 3 steps ahead of the clock's 1
    assert _phase(tgt, 5, expected=1, cycle=6) == 0  # phase 5, 3 steps behind the clock (1 - 2 mod 6): wraps to 0
    assert _phase(tgt, 2 + 6 * 5, expected=0, cycle=6) == 3  # a later cycle's phase 2 is phase 2
    assert _phase(tgt, 3, expected=0, behind=6, ahead=6, cycle=6) == 4  # a window over the cycle finds any phase


def test_a_periodic_plan_repeats_at_whole_env_steps_only():
    assert hand_made_bound(period=0.5).period_steps(DT) == 10
    assert hand_made_bound(period=0.52).period_steps(DT) == 0  # 10.4 steps: its samples do not repeat
    single = dataclasses.replace(hand_made_bound(), periodic=False)
    assert single.period_steps(DT) == 0


def test_a_cycle_of_a_whole_number_of_env_steps_has_all_of_them():
    # 0.3 // 0.05 and 0.6 // 0.05 are 5.0 and 11.0 in floating point: the fast gaits' and the gait table's periods
    for period, steps in ((0.3, 6), (0.6, 12), (0.5, 10), (0.52, 10)):
        assert hand_made_bound(period=period).cycle_steps(DT) == steps, period
    assert dataclasses.replace(hand_made_bound(), periodic=False).cycle_steps(DT) == 1


def test_the_mpc_follows_the_clock_unless_told_to_read_the_phase_off_the_state():
    assert mpc.MPCOptions().phase == "clock"
    root = Path(__file__).parents[1]
    clock = demos.load_demos_config(root / "configs" / "demos_tracker_check.toml")
    phase = demos.load_demos_config(root / "configs" / "demos_tracker_check_phase.toml")
    assert phase.mpc_for(0).phase == "state" and clock.mpc_for(0).phase == "clock"
    phase_keys = {"phase": "clock", "phase_behind": 3, "phase_ahead": 3}
    assert dataclasses.replace(phase.mpc_for(0), **phase_keys) == clock.mpc_for(0)  # the rest as in the baseline
    assert phase.plans == clock.plans and phase.controller == clock.controller
    assert phase.demos == dataclasses.replace(clock.demos, output=phase.demos.output)


# --- halfcheetah_v5 and the model-predictive tracker (tiny sizes: the mjx compile dominates) ---
MPC_STEPS = 10
MPC_OPTIONS = mpc.MPCOptions(horizon=4, samples=16, replan=2, noise=0.3)


@pytest.fixture(scope="module")
def v5_recorder():
    return demos.DemoRecorder(MPC_STEPS, seed=0, episodes=1, start="reference", env="halfcheetah_v5",
                              tracker="mpc", mpc_options=MPC_OPTIONS)


@pytest.fixture(scope="module")
def v5_plan_reference(v5_recorder):
    from cheetah_jax.plan import load_plan

    traj = retarget.trajectory_from_plan(load_plan(PLAN_FILE))
    return v5_recorder.reference(traj), v5_recorder.reference(traj, 0, v5_recorder.lookahead)


@pytest.fixture(scope="module")
def v5_episode(v5_recorder, v5_plan_reference):
    """The plan tracked by the MPC from the plan's first state."""
    ref, ahead = v5_plan_reference
    out = v5_recorder.record(ref, demos.ControllerOptions().gains(), ahead)
    return jax.tree.map(lambda a: np.asarray(a)[0], out)


def test_v5_recorder_uses_gymnasiums_model_on_mjx(v5_recorder):
    assert v5_recorder.env_name == "halfcheetah_v5" and v5_recorder.backend == "mjx"
    assert (v5_recorder.env.sys.mj_model.geom_contype > 0).all()
    assert v5_recorder.lookahead == MPC_OPTIONS.horizon + MPC_OPTIONS.replan


def test_mpc_transitions_replay_exactly_in_their_env(v5_recorder, v5_episode, v5_plan_reference):
    """One step from the recorded (qpos, qvel) with the recorded action gives the recorded next state and
    observation; the episode's actions replayed open loop from its first state give every recorded reward too
    (mjx keeps body positions one substep behind qpos and the reward differences them, so a reward needs the
    full simulator state, not only (qpos, qvel))."""
    out = v5_episode
    env = v5_recorder.env
    assert out.actions.shape == (MPC_STEPS, 6) and np.all(np.abs(out.actions) <= 1.0)
    arrays = demos.demo_arrays(jax.tree.map(lambda a: a[None], out), v5_plan_reference[0])

    def replay(q, qd, action):
        nxt = env.pipeline_step(env.pipeline_init(q, qd), action)
        return env._get_obs(nxt), nxt.q

    next_obs, next_q = jax.jit(jax.vmap(replay))(arrays["qpos"], arrays["qvel"], arrays["actions"])
    np.testing.assert_allclose(np.asarray(next_obs), arrays["next_obs"], atol=1e-6)
    np.testing.assert_allclose(np.asarray(next_q), arrays["next_qpos"], atol=1e-6)
    np.testing.assert_allclose(arrays["obs"][1:], arrays["next_obs"][:-1])
    state0 = jax.tree.map(lambda a: a[0], v5_recorder.initial_states(v5_plan_reference[0]))
    again = tracking.make_open_loop(env)(out.actions, state0)
    np.testing.assert_allclose(np.asarray(again.rewards), out.rewards, atol=1e-6)
    np.testing.assert_allclose(np.asarray(again.next_obs), out.next_obs, atol=1e-6)


@pytest.mark.slow  # compiles plain PD tracking on mjx as well (the committed demos compare them at full length)
def test_mpc_beats_plain_pd_on_a_short_horizon(v5_recorder, v5_episode, v5_plan_reference):
    ref, _ = v5_plan_reference
    gains = demos.ControllerOptions().gains()
    pd_out = v5_recorder._track_all(gains, tracking.targets(ref, v5_recorder.model), v5_recorder.initial_states(ref))
    mpc_out, pd_out = v5_episode, jax.tree.map(lambda a: np.asarray(a)[0], pd_out)
    dt = v5_recorder.dt
    mpc_metrics = quality.episode_metrics(mpc_out.rewards, mpc_out.qpos, dt, v5_recorder.model)
    pd_metrics = quality.episode_metrics(pd_out.rewards, pd_out.qpos, dt, v5_recorder.model)
    assert not mpc_metrics["fell"]
    assert pd_metrics["return"] > 0 and mpc_metrics["return"] > 1.05 * pd_metrics["return"], (mpc_metrics, pd_metrics)


def test_v5_demo_metadata_names_the_env_and_tracker(tmp_path, v5_recorder):
    path = tmp_path / "demos.toml"
    path.write_text(f'[demos]\noutput = "{tmp_path / "out"}"\nsteps = {MPC_STEPS}\nepisodes = 1\ntune = false\n'
                    'start = "reference"\nenv = "halfcheetah_v5"\ntracker = "mpc"\n'
                    f'[mpc]\nhorizon = {MPC_OPTIONS.horizon}\nsamples = {MPC_OPTIONS.samples}\n'
                    f'replan = {MPC_OPTIONS.replan}\n[[plan]]\nname = "p"\nfile = "{PLAN_FILE}"\n')
    cfg = demos.load_demos_config(path)
    assert cfg.mpc == MPC_OPTIONS
    meta = demos.make_demo(v5_recorder, cfg.plans[0], cfg)
    saved = json.loads((tmp_path / "out" / "p" / "demo.json").read_text())
    assert saved["env"]["name"] == "halfcheetah_v5" and saved["env"]["backend"] == "mjx"
    assert saved["tracker"]["kind"] == "mpc" and saved["tracker"]["mpc"]["samples"] == MPC_OPTIONS.samples
    assert saved["config"]["demos"]["env"] == "halfcheetah_v5" and meta["falls"] == 0


def test_default_demos_config_keeps_the_stock_env_and_pd(tmp_path):
    cfg = _demos_config(tmp_path, PLAN_FILE)
    assert cfg.demos.env == "halfcheetah" and cfg.demos.tracker == "pd"
    assert demos.load_demos_config(Path(__file__).parents[1] / "configs" / "demos.toml").demos.env == "halfcheetah"
    v5 = demos.load_demos_config(Path(__file__).parents[1] / "configs" / "demos_v5.toml")
    assert v5.demos.env == "halfcheetah_v5" and v5.demos.tracker == "mpc" and len(v5.plans) >= 3
    assert [o.w_speed for o in v5.plan_mpc] == [4.0, 4.0, 4.0, 0.0] and v5.mpc_for(3) == v5.mpc


def test_the_fast_demonstrations_come_from_plans_of_the_brax_facing_robot_with_feet_that_lift():
    from cheetah_jax.plan import load_plan

    root = Path(__file__).parents[1]
    fast = demos.load_demos_config(root / "configs" / "demos_v5_fast.toml")
    assert fast.demos.env == "halfcheetah_v5" and len(fast.plans) >= 3 and fast.dagger.demo in {p.name for p in fast.plans}
    for source in fast.plans:
        plan = load_plan(root / source.file)
        assert plan.config["robot"]["limits"] == "mjcf" and plan.config["task"]["speed"] >= 5.0
        assert plan.config["program"]["swing_clearance"] >= 0.05


def test_the_tracker_check_tracks_a_committed_policy_with_the_fast_demonstrations_tracker():
    root = Path(__file__).parents[1]
    check = demos.load_demos_config(root / "configs" / "demos_tracker_check.toml")
    fast = demos.load_demos_config(root / "configs" / "demos_v5_fast.toml")
    assert check.demos.env == fast.demos.env and check.controller == fast.controller
    assert [check.mpc_for(i) for i in range(len(check.plans))] == [fast.mpc_for(0)] * len(check.plans)
    assert all((root / source.policy).is_file() for source in check.plans)


def test_plan_mpc_keys_override_the_mpc_section(tmp_path):
    path = tmp_path / "demos.toml"
    path.write_text('[mpc]\nsamples = 8\nw_speed = 1.0\n[[plan]]\nname = "a"\nfile = "p.json"\nmpc = { w_speed = 3.0 }\n'
                    '[[plan]]\nname = "b"\nfile = "p.json"\n')
    cfg = demos.load_demos_config(path)
    assert cfg.mpc_for(0) == mpc.MPCOptions(samples=8, w_speed=3.0)
    assert cfg.mpc_for(1) == cfg.mpc == mpc.MPCOptions(samples=8, w_speed=1.0)
    path.write_text('[[plan]]\nname = "a"\nfile = "p.json"\nmpc = { replan = 20 }\n')
    with pytest.raises(ConfigError, match="mpc.replan"):
        demos.load_demos_config(path)


@pytest.mark.parametrize("text, key", [
    ('[demos]\nenv = "ant"\n', "demos.env"),
    ('[demos]\ntracker = "lqr"\n', "demos.tracker"),
    ('[mpc]\nhorizon = 2\nreplan = 4\n', "mpc.replan"),
    ('[mpc]\nsamples = 2\n', "mpc.samples"),
    ('[mpc]\nhorizn = 2\n', "mpc.horizn"),
    ('[mpc]\nphase = "time"\n', "mpc.phase"),
    ('[mpc]\nphase_behind = -1\n', "mpc.phase_behind"),
    ('[mpc]\nphase_ahead = 1.5\n', "phase_ahead"),
])
def test_env_tracker_and_mpc_config_errors_are_one_line(tmp_path, text, key):
    bad = tmp_path / "demos.toml"
    bad.write_text(text + '[[plan]]\nname = "a"\nfile = "p.json"\n')
    with pytest.raises(ConfigError, match=key) as err:
        demos.load_demos_config(bad)
    assert "\n" not in str(err.value)
