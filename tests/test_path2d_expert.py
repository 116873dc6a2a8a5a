import numpy as np
import pytest

from path2d.env import Path2DEnv
from path2d.expert import APFExpert
from path2d.layout import Layout, closest_point


def _drive(env, expert, seed):
    _, info = env.reset(seed=seed)
    while True:
        _, _, terminated, truncated, info = env.step(expert(info))
        if terminated or truncated:
            return info


def test_robust_expert_reaches_the_goal_from_seeded_starts():
    env = Path2DEnv()
    expert = APFExpert(env.layout, max_speed=env.max_speed, robot_radius=env.robot_radius)
    results = [_drive(env, expert, seed) for seed in range(60)]
    assert all(r["success"] for r in results)
    assert all(r["distance"] <= 10.0 for r in results)


def test_report_formula_is_exactly_the_reports():
    layout = Layout()
    expert = APFExpert(layout, formula="report", max_speed=1e9)
    robot, goal = np.array([60.0, 100.0]), np.array(layout.goal)
    expected = 1.0 * (goal - robot)
    obst = np.zeros(2)
    for rect in layout.solids():
        offset = robot - closest_point(rect, robot)
        if np.linalg.norm(offset) < 20.0:
            obst += 2.0 * offset
    n = np.linalg.norm(obst)
    expected += obst * min(1.0, 150.0 / n) if n else 0
    got = expert({"robot": robot, "goal": goal})
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    assert np.linalg.norm(obst) > 0  # the state was chosen near an obstacle


def test_robust_expert_pushes_away_from_a_face_and_respects_max_speed():
    env = Path2DEnv()
    expert = APFExpert(env.layout, max_speed=env.max_speed, robot_radius=env.robot_radius)
    # Just below the top wall, goal far below: the command must point down, at top speed.
    v = expert({"robot": np.array([100.0, 15.0]), "goal": np.array(env.layout.goal)})
    assert v[1] > 0 and np.linalg.norm(v) == pytest.approx(env.max_speed, rel=1e-5)


def test_unknown_formula_is_refused():
    with pytest.raises(ValueError, match="formula"):
        APFExpert(Layout(), formula="magic")


def test_goal_straight_behind_an_obstacle_report_fails_robust_goes_round():
    env = Path2DEnv()
    start = {"start": (50.0, 80.0)}  # the middle square stands between this start and the goal
    outcomes = {}
    for formula in ("report", "robust"):
        expert = APFExpert(env.layout, max_speed=env.max_speed, robot_radius=env.robot_radius, formula=formula)
        _, info = env.reset(seed=0, options=start)
        while True:
            _, _, terminated, truncated, info = env.step(expert(info))
            if terminated or truncated:
                break
        outcomes[formula] = "success" if info["success"] else "collision" if info["collision"] else "timeout"
    assert outcomes == {"report": "collision", "robust": "success"}


def test_geodesic_distance_is_the_straight_line_where_the_goal_is_in_sight():
    layout = Layout()
    expert = APFExpert(layout)
    p = np.array([140.0, 60.0])  # nothing between here and the goal at (162, 80)
    dist, grad = expert._geodesic(p)
    straight = np.linalg.norm(p - np.array(layout.goal))
    assert abs(dist - straight) < 0.05 * straight
    direction = -grad / np.linalg.norm(grad)
    assert direction @ ((np.array(layout.goal) - p) / straight) > 0.99
