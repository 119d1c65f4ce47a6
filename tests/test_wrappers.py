"""The wrappers of the recipe (agents/wrappers.py), alone and as a trained policy's side."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from ppo_common import TINY, tiny_env, wrapper_stack

from agents.ppo.envs import wrap_policy_side
from agents.ppo.settings import TrainSettings
from auv_gym.env import N_NEAREST, N_OWN
from auv_gym.scenario import make_scenario


def test_action_repeat_holds_the_action_and_sums_the_rewards():
    from agents.wrappers import ActionRepeat

    action = np.array([0.5, -0.2, 0.1, 0.0], dtype=np.float32)
    plain, held = tiny_env(max_episode_steps=7), ActionRepeat(tiny_env(max_episode_steps=7), 3)
    plain.reset(seed=3)
    held.reset(seed=3)
    rewards = [plain.step(action)[1] for _ in range(3)]
    obs, reward, terminated, truncated, info = held.step(action)
    assert reward == pytest.approx(sum(rewards))
    assert info["repeat"]["steps"] == 3 and held.unwrapped.step_count == 3
    np.testing.assert_allclose(info["state"], plain.unwrapped.state)
    held.step(action)
    *_, truncated, info = held.step(action)  # the time limit ends it after one more step
    assert truncated and info["repeat"]["steps"] == 1 and held.unwrapped.step_count == 7
    with pytest.raises(ValueError, match="positive integer"):
        ActionRepeat(tiny_env(), 0)


def test_current_observation_estimates_a_constant_current():
    """Own MHE (no filter): the appended entries converge to M^-1 p in the body frame."""
    from agents.wrappers import CurrentObservation

    env = CurrentObservation(tiny_env(disturbance="constant"))
    assert env.observation_space.shape == (25,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (25,) and np.all(obs[21:] == 0.0)
    for _ in range(60):
        obs, *_, info = env.step(np.zeros(4, dtype=np.float32))
    base = env.unwrapped
    psi = info["state"][3]
    c, s = np.cos(psi), np.sin(psi)
    p = np.array([5.0, 5.0, 0.0])  # ConstantCurrent's default force (N)
    body = np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]])
    want = body / base.vehicle.inertia_diag[:3]
    np.testing.assert_allclose(obs[21:24], want, rtol=0.1, atol=0.01)
    assert env.observation_space.contains(obs)
    # the true perturbation (pre-training's cheap source) is that value from the first step
    truth = CurrentObservation(tiny_env(disturbance="constant"), source="truth")
    truth.reset(seed=0)
    obs, *_, info = truth.step(np.zeros(4, dtype=np.float32))
    psi = info["state"][3]
    c, s = np.cos(psi), np.sin(psi)
    body = np.array([c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]])
    np.testing.assert_allclose(obs[21:24], body / base.vehicle.inertia_diag[:3], rtol=1e-5)
    with pytest.raises(ValueError, match="source"):
        CurrentObservation(tiny_env(), source="oracle")


def test_current_observation_reads_the_filter_estimate():
    from agents.wrappers import CurrentObservation
    from safety import SafetyFilter

    env = CurrentObservation(SafetyFilter(tiny_env(), method="rcbf"))
    env.reset(seed=0)
    for _ in range(3):
        obs, *_, info = env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_array_equal(info["current_estimate"], info["filter"]["w_f"][4:8])
    psi = info["measurement"][3]
    ax, ay = info["filter"]["w_f"][4:6]
    assert obs[21] == pytest.approx(np.cos(psi) * ax + np.sin(psi) * ay, abs=1e-6)


def test_an_obstacle_blind_policy_sees_the_same_observation_on_every_layout():
    """observe_obstacles=False: the 9 own entries and the current, no obstacle slot; two
    layouts with the same start, goal and current give the same observation."""
    from agents.wrappers import ObstacleBlind

    settings = TrainSettings(
        observe_obstacles=False, observe_current=True, observe_goal_direction=False
    )
    near = {
        "start": [0, 0, 0, 0],
        "goal": [3.0, 0, 0],
        "obstacles": [{"center": [1.5, 0.0, 0.0], "radius": 0.5}],
    }
    far = {**near, "obstacles": [{"center": [1.5, 2.0, 1.0], "radius": 0.3}]}
    seen = []
    for scenario in (near, far):
        env = wrap_policy_side(
            gym.make("AUVObstacle-v0", scenario=scenario, disturbance="constant"),
            settings,
            true_current=True,
        )
        assert env.observation_space.shape == (13,)
        full, _ = env.unwrapped.reset(seed=0)
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(obs[:9], full[:9])
        for _ in range(5):
            obs, *_ = env.step(np.full(4, 0.3, dtype=np.float32))
        assert env.observation_space.contains(obs) and np.any(obs[9:] != 0.0)
        seen.append(obs)
    np.testing.assert_array_equal(seen[0], seen[1])
    assert settings.run_name(10) == "ppo_rcbf-filter_wf_blind_no-dir_paper_s0_10"
    with pytest.raises(TypeError, match="ObstacleBlind needs"):
        ObstacleBlind(ObstacleBlind(gym.make("AUVObstacle-v0")))


def test_a_velocity_command_is_tracked_and_held_against_a_constant_current():
    """action="velocity": the loop brings the body velocities to the command (the speed
    capped at velocity_max), holds the vehicle still under a constant current on a zero
    command, and the filter inside sees the loop's thrust as the proposal."""
    from agents.scripted import VelocityLoop
    from agents.wrappers import ObstacleBlind, VelocityCommand, VelocityTracking
    from auv_gym.disturbances import ConstantCurrent

    settings = TrainSettings(action="velocity", velocity_max=0.2, observe_current=False)
    env = wrap_policy_side(gym.make("AUVObstacle-v0", disturbance="none"), settings)
    assert env.action_space.shape == (4,)
    assert env.observation_space.shape == (N_OWN + 4 * N_NEAREST + 4,)  # + the direction
    obs, _ = env.reset(seed=0)
    for _ in range(400):  # 20 s at full command on every axis
        obs, _, _, _, info = env.step(np.ones(4, dtype=np.float32))
    yaw_rate = VelocityTracking().yaw_rate_max
    expected = np.array([settings.velocity_max / np.sqrt(3)] * 3 + [yaw_rate])  # onto the ball
    np.testing.assert_allclose(info["velocity_command"], expected)
    np.testing.assert_allclose(obs[5:9], expected, atol=2e-3)

    still = VelocityCommand(gym.make("AUVObstacle-v0", disturbance="constant"))
    obs, _ = still.reset(seed=0)
    for _ in range(1200):  # a constant 7 N current: the integrators take it over
        obs, *_ = still.step(np.zeros(4, dtype=np.float32))
    assert np.abs(obs[5:8]).max() < 1e-3
    held = still.loop.integral[0, :2]  # the horizontal force the loop opposes the current with
    current = ConstantCurrent().value  # the env's "constant" disturbance
    np.testing.assert_allclose(np.hypot(*held), np.hypot(*current[:2]), rtol=0.01)

    from safety import SafetyFilter

    t = VelocityTracking()
    filtered = VelocityCommand(SafetyFilter(gym.make("AUVObstacle-v0")), t)
    obs, _ = filtered.reset(seed=0)
    velocity = obs[5:9].astype(np.float64)
    loop = VelocityLoop([t.k_v] * 3 + [t.k_r], [t.k_i] * 3 + [t.k_i_r], filtered.tau_max)
    for action in (np.array([0.5, -0.2, 0.1, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])):
        tau = loop(filtered.command(action)[None], velocity[None])[0]
        thrust = np.clip(tau / loop.tau_max, -1.0, 1.0)
        obs, _, _, _, info = filtered.step(action.astype(np.float32))
        np.testing.assert_allclose(info["filter"]["proposed"], thrust, rtol=1e-6, atol=1e-7)
        velocity = obs[5:9].astype(np.float64)

    assert settings.run_name(10) == "ppo_cmd0.2_rcbf-filter_paper_s0_10"
    residual = wrap_policy_side(gym.make("AUVObstacle-v0"), TrainSettings(residual=True))
    assert not any(isinstance(w, VelocityCommand) for w in wrapper_stack(residual))  # thrust
    assert TrainSettings(residual=True, velocity_max=0.2).run_name(1) == (
        "ppo_residual_rcbf-filter_paper_s0_1"
    )
    for bad, match in (
        (dict(action="torque"), r"action must be one of \('thrust', 'velocity'\)"),
        (dict(velocity_max=0.0), "velocity_max must be a positive speed"),
    ):
        with pytest.raises(ValueError, match=match):
            TrainSettings(**bad).validate()
    with pytest.raises(ValueError, match="VelocityTracking.speed_max must be positive"):
        VelocityTracking(speed_max=-1.0)
    with pytest.raises(TypeError, match="VelocityCommand needs AUVObstacle-v0's observation"):
        VelocityCommand(ObstacleBlind(gym.make("AUVObstacle-v0")))


def test_the_command_bound_grows_with_the_clearance_in_open_water():
    """speed_max_open: the bound on the commanded speed rises linearly from speed_max at
    contact with the nearest obstacle (the observation's first slot) to speed_max_open at
    open_clearance; off, it is speed_max everywhere."""
    from agents.wrappers import VelocityCommand, VelocityTracking

    t = VelocityTracking(speed_max=0.3, speed_max_open=0.45, open_clearance=1.0)
    assert [t.speed_bound(c) for c in (-0.1, 0.0, 0.5, 1.0, 7.0)] == pytest.approx(
        [0.3, 0.3, 0.375, 0.45, 0.45]
    )
    assert VelocityTracking(speed_max=0.3).speed_bound(7.0) == 0.3
    scenario = {  # A 1.25 m from a sphere's surface, B 4 m away in open water
        "name": "one",
        "start": [0.0, 0.0, 0.0, 0.0],
        "goal": [4.0, 0.0, 0.0],
        "obstacles": [{"center": [0.0, 2.0, 0.0], "radius": 0.75}],
        "duration": 10.0,
    }
    env = VelocityCommand(gym.make("AUVObstacle-v0", scenario=scenario, disturbance="none"), t)
    obs, _ = env.reset(seed=0)
    assert obs[N_OWN + 3] == pytest.approx(1.25)
    surge = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    obs, *_, info = env.step(surge)
    np.testing.assert_allclose(info["velocity_command"], [0.45, 0.0, 0.0, 0.0])
    # the same command at 0.5 m from the sphere: halfway between the two bounds
    near = {**scenario, "obstacles": [{"center": [0.0, 1.25, 0.0], "radius": 0.75}]}
    env = VelocityCommand(gym.make("AUVObstacle-v0", scenario=near, disturbance="none"), t)
    env.reset(seed=0)
    *_, info = env.step(surge)
    np.testing.assert_allclose(info["velocity_command"], [0.375, 0.0, 0.0, 0.0], rtol=1e-6)
    # the recipe's wrappers pass the settings on; the run name says them
    settings = TrainSettings(velocity_max_open=0.45, velocity_open_clearance=1.5)
    policy_side = wrap_policy_side(gym.make("AUVObstacle-v0"), settings)
    (command,) = [w for w in wrapper_stack(policy_side) if isinstance(w, VelocityCommand)]
    assert (command.tracking.speed_max_open, command.tracking.open_clearance) == (0.45, 1.5)
    assert settings.run_name(1) == "ppo_cmd0.3-0.45-c1.5_rcbf-filter_paper_s0_1"
    assert TrainSettings(velocity_max_open=0.45).run_name(1) == (
        "ppo_cmd0.3-0.45_rcbf-filter_paper_s0_1"
    )
    for bad, match in (
        (dict(velocity_max_open=0.2), r"velocity_max_open must be a speed \(m/s\) at least"),
        (dict(velocity_open_clearance=0.0), "velocity_open_clearance must be a positive"),
    ):
        with pytest.raises(ValueError, match=match):
            TrainSettings(**bad).validate()
    with pytest.raises(ValueError, match="speed_max_open must be at least speed_max"):
        VelocityTracking(speed_max=0.3, speed_max_open=0.2)
    with pytest.raises(ValueError, match="open_clearance must be positive"):
        VelocityTracking(open_clearance=-1.0)


def test_the_goal_direction_keeps_its_size_near_b():
    """observe_goal_direction: e / |e| and log10 |e| appended (before the current); the unit
    vector stays unit length however close B is, and is zero at B."""
    from agents.wrappers import GoalDirection

    settings = TrainSettings(observe_current=True)  # the direction is the recipe's
    env = wrap_policy_side(gym.make("AUVObstacle-v0"), settings, true_current=True)
    assert env.observation_space.shape == (N_OWN + 4 * N_NEAREST + 4 + 4,)
    obs, _ = env.reset(seed=0)
    e = obs[:3].astype(np.float64)
    np.testing.assert_allclose(obs[-8:-5], e / np.linalg.norm(e), rtol=1e-6)
    np.testing.assert_allclose(obs[-5], np.log10(np.linalg.norm(e)), rtol=1e-6)
    assert env.observation_space.contains(obs)
    wrapper = GoalDirection(gym.make("AUVObstacle-v0"))
    for e, direction, log_d in (
        ([0.003, -0.004, 0.0], [0.6, -0.8, 0.0], -2.0),  # 5 mm: held at the 1 cm floor
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], -2.0),
        ([30.0, 0.0, 40.0], [0.6, 0.0, 0.8], np.log10(50.0)),
    ):
        out = wrapper.observation(np.concatenate([e, np.zeros(N_OWN - 3 + 4 * N_NEAREST)]))
        np.testing.assert_allclose(out[-4:], [*direction, log_d], rtol=1e-6, atol=1e-7)
    assert settings.run_name(10) == "ppo_rcbf-filter_wf_paper_s0_10"
    assert TrainSettings(observe_goal_direction=False).run_name(10) == (
        "ppo_rcbf-filter_no-dir_paper_s0_10"
    )
    with pytest.raises(TypeError, match="GoalDirection needs"):
        GoalDirection(gym.make("CartPole-v1"))


def test_curriculum_ramps_the_disturbance_and_mixes_layouts():
    from agents.wrappers import Curriculum, CurriculumSchedule

    ramp = CurriculumSchedule(ramp_steps=10, start_scale=0.0)
    env = Curriculum(tiny_env(), scenario=TINY, schedule=ramp, seed=0)
    own = env.unwrapped.disturbance
    _, info = env.reset(seed=0)
    assert info["curriculum"]["disturbance_scale"] == 0.0
    assert env.unwrapped.episode_disturbance.force(20.0)[0] == 0.0
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    _, info = env.reset()
    assert info["curriculum"]["disturbance_scale"] == pytest.approx(0.5)
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    _, info = env.reset()
    assert info["curriculum"]["disturbance_scale"] == 1.0
    assert env.unwrapped.episode_disturbance.force(20.0)[0] == pytest.approx(20 * np.sin(0.08 * 20))
    assert env.unwrapped.disturbance is own  # never replaced: the ramp is a reset option
    # the ramp is a factor on the env's disturbance: gym.make's disturbance_scale holds
    half = Curriculum(tiny_env(disturbance_scale=0.5), scenario=TINY, schedule=ramp, seed=0)
    half.steps = ramp.ramp_steps
    half.reset(seed=0)
    assert half.unwrapped.episode_disturbance.force(20.0)[0] == pytest.approx(
        0.5 * 20 * np.sin(0.08 * 20)
    )
    mixed = Curriculum(
        tiny_env(), scenario=TINY, schedule=CurriculumSchedule(random_fraction=1.0), seed=0
    )
    _, info = mixed.reset(seed=0)
    assert info["curriculum"]["random_layout"] and info["scenario"].name == "random"
    with pytest.raises(ValueError, match="random_fraction"):
        CurriculumSchedule(random_fraction=1.5)


def test_curriculum_shrinks_the_success_radius_geometrically():
    from agents.wrappers import Curriculum, CurriculumSchedule

    shrink = CurriculumSchedule(
        goal_tolerance_start=1.6, goal_tolerance_end=0.2, goal_tolerance_steps=30
    )
    env = Curriculum(tiny_env(max_episode_steps=400), scenario=TINY, schedule=shrink, seed=0)
    _, info = env.reset(seed=0)
    assert info["curriculum"]["goal_tolerance"] == pytest.approx(1.6)
    assert info["scenario"].goal_tolerance == pytest.approx(1.6)
    radii = []
    for _ in range(3):  # 10 steps per episode: 1.6, 0.8, 0.4 (halving every 10 steps)
        for _ in range(10):
            *_, info = env.step(np.zeros(4, dtype=np.float32))
        assert info["goal_tolerance"] == pytest.approx(env.unwrapped.scenario.goal_tolerance)
        radii.append(info["goal_tolerance"])
        _, info = env.reset()
    assert radii == pytest.approx([1.6, 0.8, 0.4])
    assert info["curriculum"]["goal_tolerance"] is None  # the schedule is over: 0.2 m, TINY's
    assert info["scenario"].goal_tolerance == pytest.approx(0.2)
    # a later phase goes on where the earlier one stopped
    later = Curriculum(tiny_env(), scenario=TINY, schedule=shrink, start_step=20)
    assert later.reset(seed=0)[1]["curriculum"]["goal_tolerance"] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="goal tolerance must be a positive number"):
        later.set_goal_tolerance(0.0)
    for bad, match in (
        (dict(goal_tolerance_start=0.0), "goal_tolerance_start"),
        (dict(goal_tolerance_start=float("nan")), "goal_tolerance_start"),
        (dict(goal_tolerance_end=-1.0), "goal_tolerance_end"),
        (dict(goal_tolerance_steps=-1), "goal_tolerance_steps"),
        (dict(start_step=-5), "start_step"),
    ):
        with pytest.raises(ValueError, match=match):
            if "start_step" in bad:
                Curriculum(tiny_env(), **bad)
            else:
                CurriculumSchedule(**bad)


def test_random_starts_lie_on_the_way_clear_of_obstacles_at_a_shifted_current_time():
    """random_start_fraction=1: every episode starts at rest between A and B (clear of every
    sphere by the scenario's margin, not at B) and the current runs from a random time."""
    from agents.wrappers import Curriculum, CurriculumSchedule
    from auv_gym.disturbances import SinusoidalDisturbance, TimeShiftedDisturbance

    env = Curriculum(
        gym.make("AUVObstacle-v0"),
        schedule=CurriculumSchedule(scale=1.0, random_start_fraction=1.0, random_fraction=0.5),
        seed=3,
    )
    starts, shifts = [], []
    for k in range(20):
        _, info = env.reset(seed=k)
        scenario = info["scenario"]
        start = np.array(scenario.start[:3])
        assert info["curriculum"]["start"] == scenario.start
        assert np.array_equal(info["state"][:3], start) and not info["state"][4:].any()
        assert min(info["clearance"]) >= scenario.min_clearance
        assert np.linalg.norm(start - np.array(scenario.goal)) >= 2 * scenario.goal_tolerance
        shift = info["curriculum"]["current_time_shift"]
        assert 0.0 <= shift <= scenario.duration
        dist = env.unwrapped.episode_disturbance
        assert isinstance(dist, TimeShiftedDisturbance)
        expected = SinusoidalDisturbance().force(shift + 1.0)[:3]
        assert dist.force(1.0)[:3] == pytest.approx(expected)
        starts.append(start)
        shifts.append(shift)
    assert np.ptp(np.array(starts), axis=0)[:2].min() > 1.0  # spread along the way
    assert np.ptp(shifts) > 30.0
    # the default: every episode from A at t = 0 of the current
    plain = Curriculum(gym.make("AUVObstacle-v0"), schedule=CurriculumSchedule(), seed=3)
    _, info = plain.reset(seed=0)
    assert info["curriculum"]["start"] is None and info["curriculum"]["current_time_shift"] == 0
    assert info["scenario"].start == make_scenario("paper").start
    with pytest.raises(ValueError, match="random_start_fraction"):
        CurriculumSchedule(random_start_fraction=-0.1)


class _PutsItsDisturbanceIntoTheEnv(gym.Wrapper):
    """For reference, the curriculum's former way: it took the disturbance options itself and
    replaced the env's disturbance with one of its own making."""

    def __init__(self, env: gym.Env, preset: str) -> None:
        super().__init__(env)
        self.preset = preset

    def reset(self, *, seed=None, options=None):
        from auv_gym.disturbances import TimeShiftedDisturbance, make_disturbance

        options = dict(options or {})
        disturbance = make_disturbance(self.preset, options.pop("disturbance_scale"))
        shift = options.pop("current_time_shift", None)
        if shift is not None:
            disturbance = TimeShiftedDisturbance(disturbance, shift)
        self.env.unwrapped.disturbance = disturbance
        return self.env.reset(seed=seed, options=options)


def test_the_curriculum_keeps_the_envs_disturbance_and_the_rollouts_as_they_were(monkeypatch):
    """The training stack's curriculum (disturbance ramp, random layouts, random starts) hands
    what it draws to the env through reset options: the env keeps the disturbance gym.make
    built, and the same seeds give the same rollouts, step for step, as the same stack whose
    curriculum replaced the env's disturbance."""
    import agents.ppo.envs
    from agents.ppo.envs import EnvRole, make_env

    settings = TrainSettings(scenario=TINY, use_filter=False, curriculum_steps=100)
    settings.max_episode_steps = 60
    stack = make_env(settings, role=EnvRole(n_envs=1))()
    make = gym.make
    monkeypatch.setattr(
        agents.ppo.envs.gym,
        "make",
        lambda *a, **k: _PutsItsDisturbanceIntoTheEnv(make(*a, **k), settings.disturbance),
    )
    reference = make_env(settings, role=EnvRole(n_envs=1))()
    monkeypatch.undo()
    own = stack.unwrapped.disturbance
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(12, 4)).astype(np.float32)
    drawn = []
    for seed in range(8):
        runs = []
        for env in (stack, reference):
            obs, info = env.reset(seed=seed)
            drawn.append(info["curriculum"])
            run = [obs, info["state"]]
            for action in actions:
                obs, reward, terminated, truncated, info = env.step(action)
                run += [obs, reward, info["state"], info["disturbance"]]
                if terminated or truncated:
                    break
            runs.append(run)
        assert len(runs[0]) == len(runs[1])
        for ours, theirs in zip(*runs, strict=True):
            np.testing.assert_array_equal(ours, theirs)
        assert stack.unwrapped.disturbance is own
    assert drawn[0::2] == drawn[1::2]  # the two curricula drew the same
    scales = [d["disturbance_scale"] for d in drawn]
    assert scales[0] == 0.0 and any(0.0 < s < 1.0 for s in scales) and scales[-1] == 1.0
    assert any(d["start"] is not None for d in drawn) and any(d["random_layout"] for d in drawn)
