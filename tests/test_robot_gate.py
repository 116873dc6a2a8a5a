"""The robot asks for help: its novelty from the CNN's heads, the running threshold, and the hand-back."""

import numpy as np
import pytest
import torch
from tiny_run import tiny_config

from common.dagger import run_dagger
from common.gates import RequestRate, RobotGate
from common.human import TeachingWindow
from common.model import ImagePolicy, novelty
from path2d.dagger_path2d import Config
from path2d.env import Path2DEnv
from path2d.task import TASK, TEACHING

BOUND = np.array([1.0, 1.0])
EXPERT = np.array([1.0, 0.0])


@pytest.mark.parametrize("rate", [0.05, 0.2])
def test_the_running_threshold_asks_at_the_target_rate_whatever_the_scale_of_the_scores(rate):
    scores = np.random.default_rng(0).lognormal(size=4000)
    for scale in (1e-4, 1.0):
        novel = RequestRate(rate)
        asked = [novel(s * scale) for s in scores]
        assert abs(np.mean(asked) - rate) < 0.01
    # A state more novel than every one before is asked about, once enough have been seen to have a top share;
    # states all alike never are.
    rising, alike = RequestRate(0.1), RequestRate(0.1)
    assert [rising(s) for s in range(1, 21)] == [False] * 9 + [True] * 11
    assert not any(alike(0.0) for _ in range(50))


def _turns(gate, steps):
    """The gate's turns over `steps` of (novelty or None, the student's proposed action)."""
    turns = []
    for score, proposed in steps:
        if score is not None:
            gate.observe(score)
        turns.append(gate(np.array(proposed), EXPERT))
    return turns


def test_the_expert_hands_back_only_after_the_student_agrees_for_hold_steps_in_a_row():
    gate = RobotGate(rate=0.25, hold=3, bound=BOUND)
    gate.start()
    gate.reset(0)
    agree, stray = [0.95, 0.0], [0.0, 0.0]
    steps = [(0.1, stray)] * 4 + [(2.0, stray)]  # states alike, then a novel one: the robot asks
    steps += [(0.1, agree), (0.1, agree), (0.1, stray), (0.1, agree), (0.1, agree), (0.1, agree)]
    steps += [(0.1, stray)]  # handed back: the student drives, and this state is not novel
    turns = _turns(gate, steps)
    assert [t.expert_acts for t in turns] == [False] * 4 + [True] * 7 + [False]
    assert [t.takes_over for t in turns] == [False] * 4 + [True] + [False] * 7
    assert all(t.labelled for t in turns) and gate.requests == 1
    gate.start()  # a new collection starts its threshold and its count afresh
    assert gate.requests == 0 and _turns(gate, [(None, stray)])[0].expert_acts is False


def test_heads_act_with_their_mean_and_disagree_where_their_weights_differ():
    torch.manual_seed(0)
    one = ImagePolicy(1, 16, 2)
    torch.manual_seed(0)
    three = ImagePolicy(1, 16, 2, heads=3)
    assert one.heads == 1 and not any(k.startswith("extra_heads") for k in one.state_dict())
    # The first head and the trunk are initialised as a one-head policy's: extra heads come after them.
    assert all(torch.equal(v, three.state_dict()[k]) for k, v in one.state_dict().items())
    images = torch.randint(0, 256, (4, 1, 16, 16), dtype=torch.uint8)
    heads = three.forward_heads(images)
    assert heads.shape == (3, 4, 2) and torch.allclose(three(images), heads.mean(dim=0))
    assert (novelty(heads, 1.0) > 0).all()
    for head in three.extra_heads:
        head.load_state_dict(three.head.state_dict())
    assert torch.allclose(novelty(three.forward_heads(images), 1.0), torch.zeros(4))


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"ask_rate": 0.1}, "give --policy-heads 2 or more"),
        ({"ask_rate": 0.1, "policy_heads": 3, "gate_threshold": 0.3}, "--ask-rate is the robot's gate"),
        ({"policy_heads": 3, "policy": "field"}, "a field policy has one head"),
        ({"ask_rate": 1.5, "policy_heads": 3}, "--ask-rate"),
    ],
)
def test_robot_settings_that_cannot_work_are_refused_naming_their_flag(settings, message):
    with pytest.raises(ValueError, match=message):
        Config(**settings)


@pytest.mark.slow  # whole runs
def test_a_run_that_asks_for_help_counts_each_request_as_a_takeover_and_labels_only_them(tmp_path):
    asks = {"ask_rate": 0.2, "policy_heads": 3, "labels": "expert", "beta_schedule": "constant", "beta_base": 0.0}
    rows = run_dagger(TASK, tiny_config(tmp_path, **asks))
    assert all(r["help_requests"] == r["takeovers"] > 0 for r in rows)
    assert all(r["expert_labels"] == r["expert_steps"] == r["samples_added"] for r in rows)
    assert rows[1]["env_steps"] > rows[1]["samples_added"]  # the student drove the rest, unlabelled


def test_where_the_robot_asks_a_persons_window_waits_for_the_takeover_and_says_why(monkeypatch):
    window = TeachingWindow(Path2DEnv(image_size=32, render_mode="rgb_array"), TEACHING, fps=0)
    window.robot = RobotGate(rate=0.5, hold=3, bound=BOUND)
    shown, waits = [], []
    pg = window.pygame

    def wait(seconds):  # the person, who looks up and holds space once the window has waited a little
        waits.append(seconds)
        if len(waits) == 3:
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_SPACE))

    def draw():
        shown.append(window.asked)

    monkeypatch.setattr(window, "_wait", wait)
    monkeypatch.setattr(window, "_draw", draw)
    try:
        _, info = window.reset(seed=0)
        window.robot.start()
        window.robot.asking = True  # as RobotGate.observe says where the student's heads disagree
        window.label(info)
        assert len(waits) == 3 and shown[:3] == [True] * 3 and shown[-1] is False
        assert window.driver == "person"
    finally:
        window.close()


@pytest.mark.slow  # whole runs
def test_a_scripted_person_answers_each_request_and_labels_only_what_they_drive(tmp_path):
    person = {"expert": "scripted", "beta_schedule": "constant", "beta_base": 0.0, "fps": 0.0}
    rows = run_dagger(TASK, tiny_config(tmp_path, **person, ask_rate=0.2, policy_heads=3))
    assert all(0 < r["help_requests"] <= r["takeovers"] for r in rows)
    assert all(r["expert_labels"] == r["expert_steps"] == r["samples_added"] for r in rows)


def test_with_a_risk_head_the_robot_also_asks_where_it_predicts_failure_each_cause_at_half_the_rate():
    gate = RobotGate(rate=0.5, hold=1, bound=BOUND, risk=True)
    gate.reset(0)
    asked = []
    for disagreement, failure in [(0.1, 0.2)] * 4 + [(0.1, 0.9), (0.1, 0.2), (3.0, 0.2)]:
        gate.observe(disagreement, failure)
        asked.append(gate.asking)
        gate(np.array(EXPERT), EXPERT)  # the student agrees: each takeover is handed back at once
    assert asked == [False] * 4 + [True, False, True]
    assert (gate.requests, gate.risky_requests) == (2, 1)


@pytest.mark.slow  # whole runs
def test_a_run_with_a_risk_head_trains_it_on_its_outcomes_and_counts_the_requests_it_makes(tmp_path):
    asks = {"ask_rate": 0.2, "policy_heads": 3, "risk_head": True, "beta_schedule": "constant", "beta_base": 0.0}
    rows = run_dagger(TASK, tiny_config(tmp_path, **asks, iterations=3))
    assert all(0 <= r["help_requests_risky"] <= r["help_requests"] for r in rows)
    assert sum(r["help_requests_risky"] for r in rows) > 0
    weights = torch.load(tmp_path / "models" / "model_3.pth", weights_only=True)
    assert any(k.startswith("risk_head.") for k in weights["state_dict"])


def test_a_request_counts_once_it_is_answered_not_where_a_rollin_already_drives():
    gate = RobotGate(rate=0.5, hold=1, bound=BOUND)
    for _ in range(3):  # ties: not novel
        gate.observe(0.1)
        gate(np.array(EXPERT), EXPERT)
    gate.observe(5.0)  # novel: it asks, but the step is played by a roll-in, which never calls the gate
    assert gate.asking and gate.requests == 0
    gate.observe(6.0)
    gate.answered(person_drives=False)  # a person's window, the person not driving: no request answered
    assert gate.requests == 0
    gate.observe(7.0)
    gate.answered(person_drives=True)
    assert gate.requests == 1 and not gate.asking
