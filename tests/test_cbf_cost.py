"""The training cost on the vehicle's own breach of the robust CBF row."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from ppo_common import tiny_settings, wrapper_stack

import auv_gym  # noqa: F401  (registers AUVObstacle-v0)

WALL = {
    "start": [0.0, 0.0, 0.0, 0.0],
    "goal": [6.0, 0.0, 0.0],
    "obstacles": [{"center": [2.0, 0.0, 0.0], "radius": 0.8}],
}


def _sphere(margin):
    from safety.cbf import RobustObstacle

    return RobustObstacle(np.array([2.0, 0.0, 0.0]), 0.8, margin, 0.0)


def test_the_breach_is_the_robust_row_on_the_true_rate_and_zero_where_it_holds():
    """0.1 m short of the sphere (h = 0.17): at rest, or moving away, the row holds; at 1 m/s
    straight at it the row is 2 (p - c) . v + kappa(h - m) = -1.8 + kappa(0.1), and the
    breach is minus that; a sideways rate meets grad h at right angles and costs nothing."""
    from agents.cbf_cost import cbf_breach

    x = np.zeros(8)
    x[0] = 2.0 - 0.9  # 0.1 m outside the surface
    h, m = 0.9**2 - 0.8**2, 0.07
    assert cbf_breach(x, [_sphere(m)]) == 0.0
    x[4] = -0.3  # moving away
    assert cbf_breach(x, [_sphere(m)]) == 0.0
    x[4] = 1.0  # straight at it
    s = h - m
    assert cbf_breach(x, [_sphere(m)]) == pytest.approx(2 * 0.9 - (s + s**3), rel=1e-9)
    x[4], x[5] = 0.0, 1.0  # across it
    assert cbf_breach(x, [_sphere(m)]) == 0.0
    x[5] = 0.0
    x[0] = 2.0 - 0.82  # h = 0.0324 below the margin: holding still there costs kappa(m - h)
    s = 0.82**2 - 0.64 - m
    assert cbf_breach(x, [_sphere(m)]) == pytest.approx(-(s + s**3), rel=1e-9)
    assert cbf_breach(x, [_sphere(m), _sphere(m)]) == pytest.approx(-2 * (s + s**3), rel=1e-9)


def test_the_wrapper_takes_the_weighted_breach_off_the_env_reward():
    """Full ahead at a sphere without the filter, beside the same env unwrapped: the wrapped
    reward is the env's minus weight times the breach at every step; the breach is 0 at the
    start, at rest 1.2 m from the surface, and > 0 before contact."""
    from agents.cbf_cost import CBFCost

    full_ahead = np.array([1.0, 0.0, 0.0, 0.0], np.float32)
    plain = gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none")
    wrapped = CBFCost(gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none"), weight=2.5)
    plain.reset(seed=0)
    wrapped.reset(seed=0)
    breaches, clearances = [], []
    for _ in range(120):
        _, env_reward, *_ = plain.step(full_ahead)
        _, reward, terminated, truncated, info = wrapped.step(full_ahead)
        assert reward == pytest.approx(env_reward - 2.5 * info["cbf_breach"], abs=1e-12)
        breaches.append(info["cbf_breach"])
        clearances.append(info["min_clearance"])
        if terminated or truncated:
            break
    breaches = np.array(breaches)
    assert breaches[0] == 0.0
    first = int(np.argmax(breaches > 0))
    assert breaches.max() > 0.1 and clearances[first] > 0.0  # it costs before contact


def test_bad_settings_and_a_step_before_reset_raise():
    from agents.cbf_cost import CBFCost

    env = gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none")
    with pytest.raises(ValueError, match="weight must be >= 0"):
        CBFCost(env, weight=-1.0)
    with pytest.raises(ValueError, match="margin must be"):
        CBFCost(env, weight=1.0, margin=float("nan"))
    with pytest.raises(RuntimeError, match="before reset"):
        CBFCost(env, weight=1.0).step(np.zeros(4, np.float32))


def test_every_training_env_carries_the_cost_and_the_evaluation_form_does_not(tmp_path):
    """cbf_cost wraps the pre-training's env, the filtered phase's env behind the filter and
    its unfiltered share alike, with the settings' weight and margin; the run name says so."""
    from agents.cbf_cost import CBFCost
    from agents.ppo.envs import EnvRole, make_env
    from agents.ppo.settings import TrainSettings

    def cost(env):
        return next((w for w in wrapper_stack(env) if isinstance(w, CBFCost)), None)

    settings = tiny_settings(tmp_path, use_filter=True)
    assert cost(make_env(settings, role=EnvRole(use_filter=False))()) is None  # off in PLAIN
    settings.cbf_cost, settings.cbf_cost_margin = 2.0, 0.1
    for role in (EnvRole(use_filter=False), EnvRole(use_filter=True)):
        wrapper = cost(make_env(settings, role=role)())
        assert (wrapper.weight, wrapper.margin) == (2.0, 0.1)
    assert cost(make_env(settings, role=EnvRole(evaluation=True))()) is None
    assert "_cbf2-m0.1_" in settings.run_name(10)
    settings.cbf_cost_margin = 0.07
    assert "_cbf2_" in settings.run_name(10)
    assert "_cbf0_" in TrainSettings(cbf_cost=0.0).run_name(10)  # the recipe's is 3
    assert "_cbf" not in TrainSettings().run_name(10)
    settings.cbf_cost = -1.0
    with pytest.raises(ValueError, match="cbf_cost must be a finite number >= 0"):
        settings.validate()


def test_a_held_decision_reports_the_sum_of_its_steps_breaches():
    """ActionRepeat around the cost: ``info["repeat"]["cbf_breach"]`` is the sum of the
    breaches of the control steps it held the decision for (what the training logs read)."""
    from agents.cbf_cost import CBFCost
    from agents.wrappers import ActionRepeat

    def wrapped():
        return CBFCost(gym.make("AUVObstacle-v0", scenario=WALL, disturbance="none"), weight=1.0)

    full_ahead = np.array([1.0, 0.0, 0.0, 0.0], np.float32)
    single, held = wrapped(), ActionRepeat(wrapped(), 4)
    single.reset(seed=0)
    held.reset(seed=0)
    sums = []
    for _ in range(30):
        breaches = [single.step(full_ahead)[4]["cbf_breach"] for _ in range(4)]
        sums.append(held.step(full_ahead)[4]["repeat"]["cbf_breach"])
        assert sums[-1] == pytest.approx(sum(breaches), abs=1e-12)
    assert sums[0] == 0.0 and max(sums) > 0.0  # at rest, then closing on the sphere
