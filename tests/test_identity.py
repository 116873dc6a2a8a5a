"""The identity rule (common/identity.py): a setting is left out while it holds its baseline, which never moves."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from common.cli import new_default, parse_config
from common.identity import baselines, differing_setting, identifying_settings, run_identity
from common.task import load_task, task_names

BASELINES = Path(__file__).with_name("identity_baselines.json")


def test_every_setting_keeps_the_baseline_it_was_added_with() -> None:
    recorded = json.loads(BASELINES.read_text())
    assert sorted(recorded) == task_names()
    for task, expected in recorded.items():
        now = baselines(load_task(task).config())
        moved = {k: (v, now[k]) for k, v in expected.items() if k in now and now[k] != v}
        assert not moved, (
            f"{task}: baselines moved {moved}: a default that changes keeps its old value as the baseline, "
            "arg(new, ..., added=old)"
        )
        assert sorted(now) == sorted(expected), f"{task}: add each new setting, at its default, to {BASELINES.name}"


def test_a_changed_default_gives_its_runs_an_identity_of_their_own_and_keeps_the_old_ones() -> None:
    config = load_task("path2d").config()

    @dataclass
    class LaterWithBaseline(config):
        kp1: float = new_default(config, "kp1", 3.0, added=config().kp1)

    @dataclass
    class LaterWithout(config):  # the old rule: left out at the current default
        kp1: float = new_default(config, "kp1", 3.0)

    old_default, new_default_run = config(), LaterWithBaseline()
    assert identifying_settings(new_default_run) == identifying_settings(old_default) | {"kp1": 3.0}
    assert run_identity(new_default_run) != run_identity(old_default)
    assert run_identity(LaterWithBaseline(kp1=config().kp1)) == run_identity(old_default), "old runs keep theirs"
    assert run_identity(LaterWithout()) == run_identity(old_default), "without a baseline the two would collide"
    assert run_identity(replace(old_default, seed=1)) != run_identity(old_default)


def test_the_report_recipe_is_the_run_of_the_settings_it_names_and_flags_given_override_it() -> None:
    for task in task_names():
        config = load_task(task).config()
        report = parse_config(config, "", ["--recipe", "report"])
        assert (report.lr, report.lr_schedule, report.train_steps) == (1e-4, "constant", 600)
        assert identifying_settings(report) == {}, f"{task}: the report's recipe is the runs saved before it"
        saved = {k: v for k, v in asdict(report).items() if k not in ("recipe", "lr_schedule", "lr_warmup")}
        assert differing_setting(saved, report) is None, "a run saved before the schedule existed is that run"
        assert parse_config(config, "", ["--recipe", "report", "--train-steps", "50"]).train_steps == 50
