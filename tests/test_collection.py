"""The collection schemes: the gated expert fires exactly past its threshold, the roll-in follows the seed."""

import json
from dataclasses import asdict, dataclass

import numpy as np
import pytest
import torch
from tiny_run import tiny_config

from common.cli import new_default
from common.collection import COLLECTION_SEED, PLAY_LIMIT, collect
from common.dagger import run_dagger
from common.dataset import load_shard
from common.gates import DistanceGate, ExpertStepsOnly, NoGate, RollIn, Turn, action_distance, make_gate
from common.identity import differing_setting
from common.run_files import RunFiles
from common.story import ACTORS, takeover_samples
from path2d.dagger_path2d import Config
from path2d.env import Path2DEnv
from path2d.task import TASK

BOUND = np.array([1.0, 2.0])


def test_the_distance_is_the_largest_component_difference_in_units_of_its_bound():
    assert action_distance(np.array([0.5, 0.0]), np.array([0.0, 0.0]), BOUND) == pytest.approx(0.5)
    assert action_distance(np.array([0.0, -1.5]), np.array([0.0, 0.5]), BOUND) == pytest.approx(1.0)


def test_the_gate_fires_only_past_the_threshold_and_holds_the_expert_for_its_steps():
    gate = DistanceGate(threshold=0.5, hold=3, bound=BOUND)
    gate.reset(0)
    expert = np.zeros(2)
    at, past = np.array([0.5, 0.0]), np.array([0.0, 1.01])  # distances 0.5 and 0.505
    assert gate(at, expert) == Turn(expert_acts=False, labelled=True)
    assert [gate(past, expert).expert_acts for _ in range(3)] == [True, True, True]
    assert gate(at, expert).expert_acts is False, "it hands back after its hold"
    assert gate(past, expert).expert_acts is True
    gate.reset(1)
    assert gate(expert, expert).expert_acts is False, "a new episode starts with the mixture"


def test_the_drift_limit_fires_on_small_errors_that_add_up_the_same_way_and_not_on_errors_that_cancel():
    expert = np.zeros(2)
    small, back = np.array([0.3, 0.0]), np.array([-0.3, 0.0])  # each well under the threshold of 0.5
    gate = DistanceGate(threshold=0.5, hold=2, bound=BOUND, drift=1.0, window=4)
    gate.reset(0)
    assert [gate(small, expert).expert_acts for _ in range(3)] == [False] * 3, "0.9 over the first 3 steps"
    assert gate(small, expert) == Turn(expert_acts=True, labelled=True, takes_over=True), "1.2 over 4 steps"
    assert gate(small, expert).expert_acts is True, "held for its 2 steps"
    assert [gate(small, expert).expert_acts for _ in range(3)] == [False] * 3, "a takeover starts a new window"
    gate.reset(1)
    assert not any(gate(step, expert).expert_acts for step in [small, back] * 20), "errors that cancel never drift"
    undrifted = DistanceGate(threshold=0.5, hold=2, bound=BOUND)
    undrifted.reset(0)
    assert not any(undrifted(small, expert).expert_acts for _ in range(40)), "without a drift limit, as before"


def test_the_drift_limit_needs_the_distance_gate():
    from franka_pick.dagger_franka import Config as FrankaConfig

    bound = np.ones(4)
    gate = make_gate(FrankaConfig(gate_drift=1.0, gate_window=8), bound)
    assert isinstance(gate, DistanceGate) and (gate.drift, gate.window) == (1.0, 8)
    for settings in ({"gate_threshold": 0}, {"ask_rate": 0.1, "policy_heads": 2}):
        with pytest.raises(ValueError, match="--gate-drift adds to the privileged expert's distance gate"):
            FrankaConfig(gate_drift=1.0, **settings)
    assert "gate_window" in FrankaConfig().ineffective_settings()
    assert "gate_window" not in FrankaConfig(gate_drift=1.0).ineffective_settings()


@pytest.mark.parametrize("threshold, fires", [(0.3, True), (0.5, False)])
def test_under_blend_the_gate_sees_the_executed_actions_distance(threshold, fires):
    # The student is off by 0.8 bounds; blended with beta = 0.5, the executed action is off by 0.4.
    env = Path2DEnv(image_size=32)
    expert = TASK.make_expert(env)
    offset = 0.8 * env.action_space.high * np.array([1.0, 0.0])

    def student(obs, info):
        return expert(info) + offset

    gate = DistanceGate(threshold, hold=1, bound=env.action_space.high)
    run = collect(env, expert, student, beta=0.5, mixing="blend", steps=30, rng=np.random.default_rng(0), gate=gate)
    if fires:  # hold = 1: the expert acts at every step, each step a takeover of its own
        assert run.expert_share == 1.0 and run.takeovers == run.env_steps == 30
    else:
        assert run.expert_share == 0.5 and run.takeovers == 0


def test_the_rollin_length_follows_the_episode_seed():
    lengths = {}
    for seed in range(40):
        rollin = RollIn(NoGate(), max_steps=10, labelled=True)
        rollin.reset(seed)
        turns = [rollin(np.zeros(2), np.zeros(2)) for _ in range(12)]
        lengths[seed] = sum(t.expert_acts for t in turns)
        assert [t.expert_acts for t in turns] == [True] * lengths[seed] + [False] * (12 - lengths[seed])
        rollin.reset(seed)
        assert sum(rollin(np.zeros(2), np.zeros(2)).expert_acts for _ in range(12)) == lengths[seed]
    assert set(lengths.values()) <= set(range(11)) and len(set(lengths.values())) > 5


def test_an_unlabelled_rollin_stores_only_the_mixtures_steps_and_still_fills_the_iteration():
    env = Path2DEnv(image_size=32)
    expert = TASK.make_expert(env)
    student_calls = []

    def student(obs, info):
        student_calls.append(obs)
        return np.zeros(2, np.float32)

    def run(labelled):
        gate = RollIn(NoGate(), max_steps=15, labelled=labelled)
        return collect(
            env, expert, student, beta=0.0, mixing="blend", steps=40, rng=np.random.default_rng(2), gate=gate
        )

    labelled, unlabelled = run(True), run(False)
    assert len(labelled.images) == len(unlabelled.images) == 40
    assert labelled.env_steps == 40 and unlabelled.env_steps > 40
    assert unlabelled.takeovers >= 1 and 0 < unlabelled.expert_share < 1
    # Both runs play the same episodes: the unlabelled one stores the first from the roll-in's end on.
    first = RollIn(NoGate(), max_steps=15, labelled=False)
    first.reset(int(np.random.default_rng(2).integers(COLLECTION_SEED, 2**31 - 1)))
    assert first.length > 0
    np.testing.assert_array_equal(unlabelled.images[0], labelled.images[first.length])


def test_settings_at_their_defaults_collect_exactly_as_without_a_gate():
    env = Path2DEnv(image_size=32)
    expert = TASK.make_expert(env)
    gate = make_gate(Config(), env.action_space.high)
    assert isinstance(gate, NoGate)

    def student(obs, info):
        return np.array([1.0, -1.0], np.float32)

    plain = collect(env, expert, student, beta=0.5, mixing="switch", steps=50, rng=np.random.default_rng(5))
    gated = collect(env, expert, student, beta=0.5, mixing="switch", steps=50, rng=np.random.default_rng(5), gate=gate)
    np.testing.assert_array_equal(plain.images, gated.images)
    np.testing.assert_array_equal(plain.labels, gated.labels)


def test_labels_expert_stores_only_the_steps_the_expert_drives_alone_and_plays_on_for_them():
    env = Path2DEnv(image_size=32)
    expert = TASK.make_expert(env)

    def student(obs, info):
        return np.array([1.0, -1.0], np.float32)

    def run(gate):
        rng = np.random.default_rng(5)
        return collect(env, expert, student, beta=0.5, mixing="switch", steps=50, rng=rng, gate=gate)

    every, own = run(NoGate()), run(make_gate(Config(labels="expert", mixing="switch"), env.action_space.high))
    assert isinstance(make_gate(Config(labels="expert", mixing="switch"), BOUND), ExpertStepsOnly)
    assert len(own.images) == 50 and own.env_steps > every.env_steps == 50
    assert set(own.story["columns"]["actor"]) == {ACTORS.index("expert")}
    # The same episodes, coins and actions: the expert's steps of the labelling-all collection come first.
    drove = every.story["columns"]["actor"] == ACTORS.index("expert")
    assert 0 < drove.sum() < 50
    np.testing.assert_array_equal(own.images[: drove.sum()], every.images[drove])
    np.testing.assert_array_equal(own.labels[: drove.sum()], every.labels[drove])


def test_a_gated_collection_that_labels_only_takeovers_ends_at_its_play_limit():
    env = Path2DEnv(image_size=32)
    gate = make_gate(Config(labels="expert", gate_threshold=2.0), env.action_space.high)  # it never fires
    collected = collect(
        env,
        TASK.make_expert(env),
        lambda obs, info: np.zeros(2, np.float32),
        beta=0.5,
        mixing="blend",
        steps=20,
        rng=np.random.default_rng(1),
        gate=gate,
        play_limit=PLAY_LIMIT * 20,
    )
    assert len(collected.images) == 0 and collected.env_steps == PLAY_LIMIT * 20 and not collected.stopped
    assert collected.story["columns"]["actor"].shape == (0,)


def test_labels_expert_is_refused_where_the_expert_never_drives_alone():
    with pytest.raises(ValueError, match="--labels expert: under --mixing blend the expert never drives alone"):
        Config(labels="expert")  # path2d's default: blend, no gate
    for alone in ({"gate_threshold": 0.3}, {"rollin_steps": 5}, {"mixing": "switch"}, {"beta_base": 1.0}):
        assert Config(labels="expert", **alone).labels == "expert"
    assert "labels" in Config(beta_base=1.0).ineffective_settings()  # behaviour cloning: every step is the expert's


@pytest.mark.slow  # whole runs
def test_an_iteration_that_labels_nothing_stores_an_empty_shard_and_the_run_goes_on(tmp_path):
    cfg = tiny_config(tmp_path, labels="expert", gate_threshold=2.0)  # iteration 1 (beta 1) only
    rows = run_dagger(TASK, cfg)
    assert [r["samples_added"] for r in rows] == [40, 0] and rows[1]["env_steps"] == PLAY_LIMIT * 40
    assert rows[1]["dataset_samples"] == 40 and rows[1]["expert_labels"] == 0
    empty = load_shard(tmp_path / "data" / "iter_002.pkl", "path2d", (1, 32, 32), 2)
    assert empty["images"].shape == (0, 1, 32, 32) and empty["actions"].shape == (0, 2)
    assert json.loads((tmp_path / "models" / "run.json").read_text())["completed_iterations"] == 2


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"gate_threshold": -0.1}, "--gate-threshold"),
        ({"gate_hold": 0}, "--gate-hold"),
        ({"gate_threshold": 0.5, "gate_drift": -1}, "--gate-drift"),
        ({"gate_threshold": 0.5, "gate_drift": 1, "gate_window": 0}, "--gate-window"),
        ({"rollin_steps": -1}, "--rollin-steps"),
    ],
)
def test_bad_collection_settings_name_their_flag(settings, message):
    with pytest.raises(ValueError, match=message):
        Config(**settings)


@pytest.mark.slow  # whole runs
def test_demonstrations_are_iteration_ones_data_and_join_the_identity_by_content(tmp_path):
    demos = run_dagger(TASK, tiny_config(tmp_path / "demos", iterations=1, beta_schedule="constant", beta_base=1.0))
    shard = tmp_path / "demos" / "data" / "iter_001.pkl"
    taught = tiny_config(tmp_path / "taught", demos=str(shard))
    rows = run_dagger(TASK, taught)
    given, stored = (load_shard(p, "path2d", (1, 32, 32), 2) for p in (shard, tmp_path / "taught/data/iter_001.pkl"))
    np.testing.assert_array_equal(given["images"], stored["images"])
    np.testing.assert_array_equal(given["actions"], stored["actions"])
    assert rows[0]["samples_added"] == demos[0]["samples_added"] and rows[0]["env_steps"] == 0

    def identity(folder, **settings):
        return RunFiles("path2d", tiny_config(tmp_path / folder, **settings)).run_id

    moved = tmp_path / "elsewhere.pkl"
    moved.write_bytes(shard.read_bytes())
    assert identity("taught", demos=str(shard)) != identity("plain")
    assert identity("taught", demos=str(moved)) == identity("taught", demos=str(shard)), "by content, not path"
    moved.write_bytes(shard.read_bytes()[:-1] + b"\0")
    assert identity("taught", demos=str(moved)) != identity("taught", demos=str(shard))


def test_the_franka_default_is_the_gated_expert_and_a_person_takes_the_place_of_its_gate():
    from franka_pick.dagger_franka import Config as FrankaConfig

    bound = np.ones(4)
    assert isinstance(make_gate(FrankaConfig(), bound), DistanceGate) and FrankaConfig().gate_threshold == 0.5
    assert isinstance(make_gate(FrankaConfig(gate_threshold=0), bound), NoGate)  # the report's DAgger
    assert isinstance(make_gate(Config(), BOUND), NoGate)  # path2d keeps the report's
    person = {"expert": "scripted", "beta_schedule": "constant", "beta_base": 0.0}
    FrankaConfig(**person)  # the default gate gives way to the person's
    for config in (FrankaConfig, Config):
        with pytest.raises(ValueError, match="--expert scripted is its own gate"):
            config(**person, gate_threshold=0.3)
    # A run saved before the gate existed collected as the report's DAgger, not as today's default.
    saved = {k: v for k, v in asdict(FrankaConfig(gate_threshold=0)).items() if k != "gate_threshold"}
    assert differing_setting(saved, FrankaConfig()) == "gate_threshold"
    assert differing_setting(saved, FrankaConfig(gate_threshold=0)) is None


@pytest.mark.slow  # whole runs
def test_a_run_saved_before_its_setting_became_the_default_resumes_as_that_run(tmp_path):
    @dataclass
    class Later(Config):  # the same settings, once the gate at 0.5 is the default: its baseline stays 0
        gate_threshold: float = new_default(Config, "gate_threshold", 0.5, added=0.0)

    first = tiny_config(tmp_path / "a", gate_threshold=0.5, iterations=1)
    run_dagger(TASK, first)
    resumed = Later(**{**asdict(first), "iterations": 2, "resume": True})
    assert RunFiles("path2d", resumed).run_id == RunFiles("path2d", first).run_id
    run_dagger(TASK, resumed)
    run_dagger(TASK, tiny_config(tmp_path / "b", gate_threshold=0.5))  # the same run, uninterrupted
    manifest = json.loads((tmp_path / "a" / "models" / "run.json").read_text())
    assert manifest["completed_iterations"] == 2 and manifest["run_id"] == RunFiles("path2d", first).run_id
    a, b = (torch.load(tmp_path / r / "models" / "model_2.pth", weights_only=True)["state_dict"] for r in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow  # whole runs
def test_a_gated_run_weighted_toward_its_takeovers_trains_on_the_same_data_to_other_weights(tmp_path):
    # The untrained student drives, and the expert takes over now and then.
    student_drives = {"beta_schedule": "constant", "beta_base": 0.0, "gate_threshold": 0.9, "iterations": 1}
    runs = {share: tiny_config(tmp_path / str(share), **student_drives, takeover_share=share) for share in (0.0, 0.5)}
    for cfg in runs.values():
        run_dagger(TASK, cfg)
    shards = [load_shard(tmp_path / str(share) / "data" / "iter_001.pkl", "path2d", (1, 32, 32), 2) for share in runs]
    np.testing.assert_array_equal(shards[0]["images"], shards[1]["images"])  # collected alike before it trains
    assert 0 < takeover_samples(shards[0]["story"], 40).sum() < 40
    plain, weighted = (torch.load(tmp_path / str(s) / "models" / "model_1.pth", weights_only=True) for s in runs)
    assert not all(torch.equal(plain["state_dict"][k], weighted["state_dict"][k]) for k in plain["state_dict"])


@pytest.mark.slow  # whole runs
def test_bench_effort_counts_a_runs_labels_drives_and_takeovers_by_phase_as_its_rows_do(tmp_path, capsys):
    from bench import effort

    cfg = tiny_config(tmp_path, gate_threshold=0.9, beta_schedule="constant", beta_base=0.0)
    rows = run_dagger(TASK, cfg)
    effort.report(effort.Config(data_dir=cfg.data_dir))
    printed = capsys.readouterr().out.splitlines()
    total = printed[-1].split()
    assert total == ["all", "80", str(sum(r["expert_steps"] for r in rows)), str(sum(r["takeovers"] for r in rows))]
    assert 0 < int(total[3]) < int(total[2]) < 80


def test_the_effort_figure_draws_each_compared_scheme_once_from_the_label_curves(tmp_path, capsys):
    from bench import effort

    def comparison(name, curves):
        path = tmp_path / name
        path.write_text(json.dumps({"franka_pick": {"curves": curves}}))
        return str(path)

    def row(labels, rate):
        return {"expert_labels": labels, "success_rate": rate, "wilson95": [rate - 0.1, rate + 0.1]}

    first = comparison("a.json", {"gated": [row(600, 0.2), row(1200, 0.9)], "takeovers": [row(200, 0.5)]})
    second = comparison("b.json", {"gated": [row(600, 0.0)], "robot": [row(200, 0.4), row(400, 0.7)]})
    figure = tmp_path / "effort.png"
    effort.report(effort.Config(curves=f"{first},{second}", figure=str(figure)))
    printed = capsys.readouterr().out.splitlines()
    assert printed[:3] == ["gated: 600:0.20 1200:0.90", "takeovers: 200:0.50", "robot: 200:0.40 400:0.70"]
    assert figure.stat().st_size > 0
    with pytest.raises(ValueError, match="--names: 2 names for 3 schemes"):
        effort.report(effort.Config(curves=f"{first},{second}", figure=str(figure), names="a,b"))
    (tmp_path / "c.json").write_text(json.dumps({"franka_pick": {"runs": {}}}))
    with pytest.raises(ValueError, match="no label curves"):
        effort.report(effort.Config(curves=str(tmp_path / "c.json"), figure=str(figure)))
