import json
from dataclasses import asdict
from pathlib import Path

import pytest
import torch
from same_runs import EARLIER_FRANKA, run_differences

from bench import cache, probes, report, run, stats
from bench import settings as bench_settings
from common.task import Episode, load_task
from franka_pick.dagger_franka import Config as FrankaConfig
from path2d.dagger_path2d import Config as Path2DConfig


def _settings(cfg):
    return {k: v for k, v in asdict(cfg).items() if k not in cache.NOT_SETTINGS}


@pytest.mark.parametrize(("name", "config"), [("path2d", Path2DConfig), ("franka_pick", FrankaConfig)])
def test_runs_start_from_the_task_scripts_defaults(name, config):
    base = bench_settings.base_config(load_task(name), bench_settings.Config())
    assert _settings(base) == _settings(config())
    quick = bench_settings.base_config(load_task(name), bench_settings.Config(quick=True))
    assert quick.iterations == bench_settings.QUICK_TRAINING["iterations"] and quick.lr == config().lr


def _episode(success, ever, at_end):
    return Episode(
        0, success, 0.0, 10, "success" if success else "timeout", ever={"grasp": ever}, at_end={"grasp": at_end}
    )


def test_early_release_is_a_failed_episode_that_let_go_of_a_grasped_cube():
    assert probes.early_release(_episode(False, True, False))
    assert not probes.early_release(_episode(False, True, True))  # still held when the time ran out
    assert not probes.early_release(_episode(True, True, False))  # released on the goal
    assert not probes.early_release(_episode(False, False, False))  # never grasped
    stats = probes.describe([_episode(False, True, False), _episode(True, True, False), _episode(False, False, False)])
    assert (stats["successes"], stats["grasps"], stats["early_releases"], stats["mean_time_to_goal"]) == (1, 2, 1, 10)


def test_a_resumed_runs_wall_time_says_it_covers_only_the_later_iterations():
    assert report._wall_time({"wall_seconds": 648.4, "resumed_after_iteration": 0}) == "648 s"
    assert report._wall_time({"wall_seconds": 648.4, "resumed_after_iteration": None}) == "648 s"  # not recorded
    assert report._wall_time({"wall_seconds": 433.2, "resumed_after_iteration": 7}) == (
        "433 s (resumed: iterations after 7 only)"
    )


def test_dagger_versus_bc_is_inside_the_noise_unless_it_exceeds_both_spreads():
    bc = stats.across_seeds(
        [{"success_rate": r, "successes": 0, "episodes": 10, "mean_final_error": 0.0} for r in (0.5, 0.6, 0.7)]
    )
    close = stats.across_seeds([{**s, "success_rate": s["success_rate"] + 0.1} for s in bc["seeds"]])
    far = stats.across_seeds([{**s, "success_rate": s["success_rate"] + 0.3} for s in bc["seeds"]])
    assert stats.versus(close, bc)["inside_noise"] is True
    assert stats.versus(far, bc)["inside_noise"] is False and stats.versus(far, bc)["seed_spread"] == pytest.approx(0.2)
    one = stats.across_seeds(bc["seeds"][:1])
    assert stats.versus(one, one)["inside_noise"] is None


def _check_rate(r):
    assert 0 <= r["successes"] <= r["episodes"] and r["success_rate"] == r["successes"] / r["episodes"]
    low, high = r["wilson95"]
    assert 0.0 <= low <= r["success_rate"] <= high <= 1.0 and low < high


def _quick(tmp_path):
    run.main(["--quick", "--tasks", "path2d", "--out", str(tmp_path / "out"), "--work-dir", str(tmp_path / "work")])
    return json.loads((tmp_path / "out" / "results.json").read_text())


@pytest.mark.slow
@pytest.mark.xdist_group("quick_bench")  # one worker trains the session's quick benchmark
def test_quick_benchmark_writes_every_result_and_figure_and_reuses_its_runs(capsys, quick_bench):
    folder, results = quick_bench.folder, quick_bench.results
    # An earlier call measured franka_pick into the same file: this call keeps that entry.
    assert results == {"tasks": {"franka_pick": EARLIER_FRANKA, "path2d": quick_bench.entry}}
    t = quick_bench.entry
    assert (
        t["command"] == f"python -m bench.run --quick --tasks path2d --out {folder / 'out'} "
        f"--work-dir {folder / 'work'} --jobs 2"
    )
    assert t["machine"]["cpu_count"] >= 1 and t["config"]["test_episodes"] == 6
    assert t["default_method"] == "dagger_blend"
    assert set(t) == {
        "date",
        "command",
        "machine",
        "config",
        "training_config",
        "default_method",
        "test_seeds",
        "methods",
        "dagger_vs_bc",
        "curves",
        "beta_sweep",
        "costs",
        "figures",
    }
    assert t["test_seeds"] == [0, 5]
    methods = t["methods"]
    _check_rate(methods["expert"])
    assert methods["expert"]["successes"] == 6  # the APF expert reaches the goal from every test start
    prefixes = {"bc": "constant1-", "dagger_blend": "exponential0.9-blend-", "dagger_switch": "exponential0.9-switch-"}
    prefixes["dagger_gated"] = "exponential0.9-blend-"
    for method, prefix in prefixes.items():
        assert [s["seed"] for s in methods[method]["seeds"]] == [0, 1]
        for s in methods[method]["seeds"]:
            _check_rate(s)
            assert s["run"].startswith(prefix) and s["wall_seconds"] > 0
        assert 0.0 <= methods[method]["success_rate_mean"] <= 1.0
        assert methods[method]["pooled_episodes"] == 12
    assert set(t["dagger_vs_bc"]) == {"dagger_blend", "dagger_switch", "dagger_gated"}
    assert all(isinstance(v["inside_noise"], bool) for v in t["dagger_vs_bc"].values())
    for method in bench_settings.CURVE_METHODS:
        rows = t["curves"][method]
        assert [r["iteration"] for r in rows] == [1, 2] and [r["expert_labels"] for r in rows] == [30, 60]
        for r in rows:
            _check_rate(r)
            assert r["mse_expert_states"] > 0 and r["mse_own_states"] > 0
    assert [s["beta_base"] for s in t["beta_sweep"]] == [0.0, 0.9]
    costs = t["costs"]
    assert [r["dataset_samples"] for r in costs["train_seconds_retrain"]] == [30, 60]
    assert 0 < costs["bytes_per_sample"] < costs["report_bytes_per_sample"] == 2 * 32 * 32 * 3
    expected = {f"path2d_{n}.png" for n in ("labels", "beta_sweep", "covariate_shift", "train_cost", "visits")}
    assert set(t["figures"]) == expected
    for name in expected:
        assert (folder / "out" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = quick_bench.printed
    assert "dagger_blend - bc" in printed and "expert         6/6" in printed
    assert "franka_pick" not in printed  # the summary shows only the tasks this call measured
    # 4 methods x 2 seeds, the sweep's b = 0 (its b = 0.9 is DAgger blend's seed 0), the retrain run.
    assert printed.count(": training ") == 10

    # A second run trains nothing and, evaluating the same weights on the same seeds, finds the same numbers.
    weights = {p: p.stat().st_mtime_ns for p in (folder / "work").rglob("*.pth")}
    again = _quick(folder)
    assert ": training " not in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (folder / "work").rglob("*.pth")} == weights
    assert again["tasks"]["path2d"]["methods"] == methods and again["tasks"]["path2d"]["curves"] == t["curves"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"{not json", "is not valid JSON"),
        (b"\xff\xfe", "is not valid JSON"),
        (b'{"date": "x"}', "is not a results file"),
        (b'{"tasks": {"path2d": 5}}', "is not a results file"),
        (b"[1]", "is not a results file"),
        # An older layout, with one date, command, machine and config for all its tasks.
        (b'{"date": "2026-12-13", "tasks": {"path2d": {"methods": {}}}}', "is not a results file"),
    ],
)
def test_a_results_file_it_cannot_read_stops_the_run_and_is_left_unchanged(tmp_path, text, message):
    (tmp_path / "results.json").write_bytes(text)
    with pytest.raises(ValueError, match=message) as error:
        run.main(["--quick", "--tasks", "path2d", "--out", str(tmp_path), "--work-dir", str(tmp_path / "work")])
    assert "\n" not in str(error.value)  # the script's guard prints it as one line
    assert (tmp_path / "results.json").read_bytes() == text
    assert not (tmp_path / "work").exists()  # it stopped before training anything


def test_without_a_results_file_there_are_no_tasks_yet(tmp_path):
    assert report.read_results(tmp_path / "results.json") == {"tasks": {}}


def test_each_task_is_named_once():
    assert bench_settings.Config(tasks="path2d,franka_pick").task_names == ["path2d", "franka_pick"]
    with pytest.raises(ValueError, match="--tasks names path2d more than once"):
        bench_settings.Config(tasks="path2d,franka_pick,path2d")


@pytest.mark.parametrize("text", ["{not json", '{"config": [], "completed_iterations": "2"}'])
def test_a_malformed_cache_manifest_is_refused_naming_it(tmp_path, text):
    cfg = cache.place("path2d", Path2DConfig(), tmp_path)
    manifest = Path(cfg.models_dir) / "run.json"
    manifest.parent.mkdir(parents=True)
    manifest.write_text(text)
    with pytest.raises(ValueError, match="run.json: (unreadable|malformed run manifest)"):
        cache.progress(cfg)
    assert manifest.read_text() == text


def test_two_caches_differ_by_every_weight_shard_and_file_that_one_holds_alone(tmp_path):
    def cache_with(folder, weight, shard, run="run"):
        (folder / "path2d" / run / "models").mkdir(parents=True)
        (folder / "path2d" / run / "data").mkdir()
        torch.save(
            {"state_dict": {"w": torch.tensor([1.0, weight])}}, folder / "path2d" / run / "models" / "model_1.pth"
        )
        (folder / "path2d" / run / "data" / "iter_001.pkl").write_bytes(shard)
        return folder

    a = cache_with(tmp_path / "a", 2.0, b"shard")
    assert run_differences(a, cache_with(tmp_path / "b", 2.0, b"shard")) == []
    assert run_differences(a, cache_with(tmp_path / "c", 2.5, b"shard")) == [
        "path2d/run/models/model_1.pth: other weights"
    ]
    assert run_differences(a, cache_with(tmp_path / "d", 2.0, b"shart")) == [
        "path2d/run/data/iter_001.pkl: other bytes"
    ]
    (tmp_path / "d" / "path2d" / "run" / "models" / "best.pth").write_bytes(b"")
    assert "path2d/run/models/best.pth: in one cache only" in run_differences(a, tmp_path / "d")
    # Only the other's runs: a run that the first cache alone holds is no difference, the benchmark's own files none.
    cache_with(a, 3.0, b"more", run="another")
    (a / "path2d" / "expert_states" / "1a46").mkdir(parents=True)
    (a / "path2d" / "expert_states" / "1a46" / "iter_001.pkl").write_bytes(b"states")
    assert run_differences(a, tmp_path / "b", others_only=True) == []
    assert run_differences(a, tmp_path / "b") == [
        f"path2d/another/{f}: in one cache only" for f in ("data/iter_001.pkl", "models/model_1.pth")
    ]


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (["--compare", "--num-envs 2"], "--compare changes no setting of path2d that the data or the weights"),
        (["--compare", "--seed 3"], "--compare is for training settings"),
        (["--methods", "bc", "--push", "0.1"], "--push 0.1: path2d's env cannot push"),
        (["--methods", "bc", "--training", "--mixing switch"], "--training sets mixing, which the benchmark varies"),
    ],
)
def test_a_comparison_refuses_what_it_cannot_compare_before_training(tmp_path, argv, error):
    with pytest.raises(ValueError, match=error):
        run.main(["--quick", "--tasks", "path2d", "--work-dir", str(tmp_path), *argv])
    assert not (tmp_path / "path2d").exists()


def test_a_comparison_has_methods_it_knows_and_the_benchmark_has_no_comparison_options():
    with pytest.raises(ValueError, match="--methods: 'dagger' is none of bc, dagger_blend"):
        bench_settings.Config(tasks="path2d", methods="bc,dagger")
    with pytest.raises(ValueError, match="--push, --curves and --json are for a comparison"):
        bench_settings.Config(tasks="path2d", push=0.1)
    with pytest.raises(ValueError, match="--training runs are not the committed results"):
        bench_settings.Config(tasks="path2d", training="--lr 0.001")
    assert bench_settings.Config(tasks="path2d", training="--lr 0.001", out="elsewhere").training
    with pytest.raises(ValueError, match="--json /: is a folder"):
        bench_settings.Config(tasks="path2d", methods="bc", json="/")
    assert bench_settings.Config(tasks="path2d").method_names == []
    assert bench_settings.default_method(load_task("path2d").config()()) == "dagger_blend"
    assert bench_settings.default_method(load_task("franka_pick").config()()) == "dagger_gated"
    franka = load_task("franka_pick")
    assert franka.config()().num_envs == 1  # the Franka validates beside training, a benchmark run in itself
    assert bench_settings.base_config(franka, bench_settings.Config(tasks="franka_pick")).num_envs == 0
    assert bench_settings.Config(tasks="path2d", methods="bc,dagger_gated").method_names == ["bc", "dagger_gated"]
