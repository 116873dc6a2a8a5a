"""Reproduce the README's results: the expert, behaviour cloning and DAgger, with error bars and costs.

    python -m bench.run                          # both tasks, every default (hours on a 2-core CPU)
    python -m bench.run --quick --tasks path2d   # a smoke check of the whole pipeline

Every training run is the task's own default command (path2d.dagger_path2d.Config,
franka_pick.dagger_franka.Config) with only what a comparison varies changed: behaviour cloning
(BC) is beta = 1 in every iteration, with the same iterations and steps and so the same number
of expert labels; DAgger mixes with blend or switch; the sweep varies b; the cost comparison
retrains from scratch. Training seed s is --seed s, so seed 0 is the committed default run.

Each run is cached under --work-dir in a folder named by a hash of its settings. A run whose
run.json says it completed with those settings is reused; an unfinished one is resumed; so a
rerun, or one after a kill, trains only what is missing. Evaluations are redone every time.

Test episodes use seeds 0..N-1, below the validation and collection seeds of training. Writes
OUT/results.json (every number, and per task the date, command line, machine and settings of
the call that evaluated it; a call updates only its own tasks) and OUT/*.png. A cached run's
training and wall times are those of the call that trained it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench import figures
from bench.franka_render_speed import OURS, STOCK, compare
from common.checkpoint import CheckpointError, load_policy
from common.cli import arg, guarded, parse_config
from common.dagger import MANIFEST_FILE, METRICS_FILE, RESUME_MAY_CHANGE, VALIDATION_SEED, DaggerConfig, run_dagger
from common.dataset import AggregatedDataset, DatasetError
from common.fileio import atomic_write_bytes
from common.rollout import Actor, Episode, evaluate, policy_actor, resolve_device, summarize
from common.stats import mean_std, wilson_interval
from common.task import Expert, Task
from common.train import mse
from franka_pick.dagger_franka import Config as FrankaConfig
from franka_pick.task import TASK as FRANKA
from path2d.dagger_path2d import Config as Path2DConfig
from path2d.env import Layout
from path2d.task import TASK as PATH2D

PROG = "python -m bench.run"
METHODS = {  # name -> what it changes in the task's default training config
    "bc": {"beta_schedule": "constant", "beta_base": 1.0},
    "dagger_blend": {"mixing": "blend"},
    "dagger_switch": {"mixing": "switch"},
}
CURVE_METHODS = ("bc", "dagger_blend")
SWEEP_BASES = (0.0, 0.3, 0.5, 0.7, 0.9)
# Training settings of --quick: enough to run every step of the pipeline, not to learn anything.
QUICK_TRAINING = {"iterations": 2, "steps_per_iter": 30, "train_steps": 10, "batch_size": 16, "val_episodes": 2,
                  "image_size": 32}
QUICK_BENCH = {"test_episodes": 6, "train_seeds": 2, "sweep_seeds": 1, "curve_every": 1, "curve_episodes": 3,
               "retrain_epochs": 2, "speed_steps": 20, "speed_rounds": 1}
# What each task's entry of results.json records about the call that measured it.
PROVENANCE = ("date", "command", "machine", "config")
# Config fields that neither the data nor the weights depend on; the cache key leaves them out.
NOT_SETTINGS = (set(RESUME_MAY_CHANGE) - {"iterations"}) | {"models_dir", "data_dir"}


@dataclass(frozen=True)
class TaskSpec:
    """How the benchmark trains and measures one task.

    Attributes:
        task: the task.
        config: its training script's Config, whose defaults are the committed run.
        flags: boolean info keys tracked per episode (Episode.ever, Episode.at_end).
        position: info key of the robot's (x, y) for the visit heatmap; "" draws none.
        world: the layout the heatmap is drawn on.
        compare_speed: also time stock panda-gym against our env (bench/franka_render_speed.py).
    """

    task: Task
    config: type[DaggerConfig]
    flags: tuple[str, ...] = ()
    position: str = ""
    world: Layout | None = None
    compare_speed: bool = False


TASKS = {
    "path2d": TaskSpec(PATH2D, Path2DConfig, position="robot", world=Layout()),
    "franka_pick": TaskSpec(FRANKA, FrankaConfig, flags=("grasp",), compare_speed=True),
}


@dataclass
class Config:
    """Reproduce the README's results."""

    tasks: str = arg(",".join(TASKS), "comma-separated tasks to measure")
    out: str = arg("", "folder of results.json and the figures (empty: docs/results, or WORK_DIR/quick with --quick)")
    work_dir: str = arg("data/bench", "cache of training runs, one folder per run")
    test_episodes: int = arg(200, "held-out test episodes per policy, seeds 0..N-1")
    train_seeds: int = arg(3, "training seeds 0..S-1 per method")
    sweep_seeds: int = arg(1, "training seeds per b of the beta sweep")
    curve_every: int = arg(3, "score every k-th iteration's model (and the last) for the curves")
    curve_episodes: int = arg(50, "test episodes per model on the curves, seeds 0..N-1")
    retrain_epochs: int = arg(20, "epochs per iteration of the retrain-from-scratch run of the cost comparison")
    speed_steps: int = arg(300, "timed steps per env and round of the Franka speed comparison")
    speed_rounds: int = arg(3, "rounds of the Franka speed comparison; the median is kept")
    device: str = arg("auto", "torch device: auto (cuda when present), cpu, cuda")
    quick: bool = arg(
        False,
        f"smoke check: runs of {QUICK_TRAINING['iterations']} iterations of {QUICK_TRAINING['steps_per_iter']} steps "
        f"on {QUICK_TRAINING['image_size']}-pixel images, few episodes; sets "
        + ", ".join("--" + k.replace("_", "-") for k in QUICK_BENCH),
    )

    def __post_init__(self) -> None:
        if self.quick:
            for name, value in QUICK_BENCH.items():
                setattr(self, name, value)
        # A smoke check's numbers mean nothing: by default they stay out of docs/.
        self.out = self.out or (str(Path(self.work_dir) / "quick") if self.quick else "docs/results")
        unknown = sorted(set(self.task_names) - set(TASKS))
        if unknown or not self.task_names:
            raise ValueError(f"--tasks must name some of {', '.join(TASKS)}, got {self.tasks!r}")
        for name in ("test_episodes", "train_seeds", "sweep_seeds", "curve_every", "curve_episodes",
                     "retrain_epochs", "speed_steps", "speed_rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if max(self.test_episodes, self.curve_episodes) > VALIDATION_SEED:
            raise ValueError(f"test episodes must stay below the validation seeds, {VALIDATION_SEED}")

    @property
    def task_names(self) -> list[str]:
        """The tasks asked for, in order."""
        return list(dict.fromkeys(name for name in self.tasks.split(",") if name))


def base_config(spec: TaskSpec, cfg: Config) -> DaggerConfig:
    """The task's default training config (shrunk with --quick) that every run of the benchmark varies."""
    return replace(spec.config(), progress=False, device=cfg.device, **(QUICK_TRAINING if cfg.quick else {}))


def settings_key(config: dict[str, Any]) -> str:
    """Hash of the settings that a run's data and weights depend on."""
    kept = {k: v for k, v in config.items() if k not in NOT_SETTINGS}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:12]


def _read_json(path: Path) -> Any:
    """The file's JSON, or None when it does not exist."""
    return json.loads(path.read_text()) if path.exists() else None


@dataclass
class Run:
    """A complete training run in the cache.

    Attributes:
        cfg: its config, pointing at its models and data folders.
        rows: its metrics, one per iteration.
        wall_seconds: wall time of the call that finished it; None if that was not recorded.
        resumed_after: iterations that an earlier, interrupted call had done (not in wall_seconds).
    """

    cfg: DaggerConfig
    rows: list[dict[str, Any]]
    wall_seconds: float | None
    resumed_after: int | None

    @property
    def models_dir(self) -> Path:
        """Where its model_N.pth, best.pth and metrics are."""
        return Path(self.cfg.models_dir)

    @property
    def name(self) -> str:
        """Its cache folder's name."""
        return self.models_dir.parent.name


def train(spec: TaskSpec, cfg: DaggerConfig, work_dir: Path) -> Run:
    """Train `cfg`'s run in its cache folder, unless a complete run with these settings is there.

    An unfinished run with these settings is resumed; anything else in the folder is replaced.
    """
    key = settings_key(asdict(cfg))
    training = f"retrain{cfg.retrain_epochs}" if cfg.retrain_epochs else f"warm{cfg.train_steps}"
    name = f"{cfg.beta_schedule}{cfg.beta_base:g}-{cfg.mixing}-{training}-seed{cfg.seed}-{key}"
    folder = work_dir / spec.task.name / name
    cfg = replace(cfg, models_dir=str(folder / "models"), data_dir=str(folder / "data"))
    manifest = _read_json(folder / "models" / MANIFEST_FILE)
    same = manifest is not None and settings_key(manifest["config"]) == key
    done = manifest["completed_iterations"] if same else 0
    timing_path = folder / "timing.json"
    if done < cfg.iterations:
        print(f"{spec.task.name}: training {folder.name}" + (f", resuming after iteration {done}" if done else ""),
              flush=True)
        start = time.perf_counter()
        run_dagger(spec.task, replace(cfg, resume=same, overwrite=not same))
        timing = {"wall_seconds": time.perf_counter() - start, "resumed_after_iteration": done}
        atomic_write_bytes(timing_path, json.dumps(timing).encode())
    timing = _read_json(timing_path) or {}
    rows = [json.loads(line) for line in (folder / "models" / METRICS_FILE).read_text().splitlines()]
    return Run(cfg, rows, timing.get("wall_seconds"), timing.get("resumed_after_iteration"))


@dataclass
class Probe:
    """An actor that also asks the expert about every state it acts in.

    It sums the squared error of its actions against the expert's labels and can keep the
    observations with their labels (a fixed set of states to score other policies on) and the
    robot's positions.

    Attributes:
        act: the actor that drives.
        expert: labels every state.
        keep_states: keep each observation and its label.
        position: info key of the robot's position to keep; "" keeps none.
    """

    act: Actor
    expert: Expert
    keep_states: bool = False
    position: str = ""
    squared_error: float = 0.0
    values: int = 0
    images: list[np.ndarray] = field(default_factory=list)
    labels: list[np.ndarray] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        action = np.asarray(self.act(obs, info))
        label = self.expert(info)
        self.squared_error += float(np.sum((action - label) ** 2))
        self.values += action.size
        if self.keep_states:
            self.images.append(obs)
            self.labels.append(label)
        if self.position:
            self.positions.append(np.asarray(info[self.position])[:2])
        return action

    @property
    def mse(self) -> float:
        """Mean squared error to the expert per action component, as common.train.mse measures it."""
        return self.squared_error / self.values


def early_release(episode: Episode) -> bool:
    """Whether the episode let the cube go before the goal.

    That is: the cube was grasped (both fingers touching it) at some step, the episode did not
    succeed, and at its last step the cube was not held. A cube held until the time ran out is
    not an early release, nor is a cube released on the goal (a success).
    """
    return episode.ever["grasp"] and not episode.success and not episode.at_end["grasp"]


def describe(episodes: list[Episode]) -> dict[str, Any]:
    """Successes with their Wilson 95% interval, mean final error, outcomes, mean time to goal; grasps if tracked."""
    n, k = len(episodes), sum(e.success for e in episodes)
    lengths = [e.length for e in episodes if e.success]
    result = {
        "episodes": n,
        "successes": k,
        "success_rate": k / n,
        "wilson95": list(wilson_interval(k, n)),
        "mean_final_error": summarize(episodes)["mean_final_error"],
        "collisions": sum(e.outcome == "collision" for e in episodes),
        "timeouts": sum(e.outcome == "timeout" for e in episodes),
        "mean_time_to_goal": float(np.mean(lengths)) if lengths else None,
    }
    if "grasp" in episodes[0].ever:
        result["grasps"] = sum(e.ever["grasp"] for e in episodes)
        result["grasp_rate"] = result["grasps"] / n
        result["early_releases"] = sum(early_release(e) for e in episodes)
    return result


def across_seeds(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and standard deviation of the per-seed success rates, and the pooled count's Wilson interval."""
    rate, std = mean_std([r["success_rate"] for r in per_seed])
    k, n = sum(r["successes"] for r in per_seed), sum(r["episodes"] for r in per_seed)
    return {
        "success_rate_mean": rate,
        "success_rate_std": std,
        "pooled_successes": k,
        "pooled_episodes": n,
        "pooled_success_rate": k / n,
        "pooled_wilson95": list(wilson_interval(k, n)),
        "mean_final_error_mean": statistics.fmean(r["mean_final_error"] for r in per_seed),
        "seeds": per_seed,
    }


def versus(dagger: dict[str, Any], bc: dict[str, Any]) -> dict[str, Any]:
    """DAgger's mean success rate minus BC's, and whether that is inside the noise of training seeds.

    The difference is inside the noise unless it exceeds the sum of the two methods' standard
    deviations across seeds (their mean +- std bands do not overlap); with one seed the spread
    is unknown and inside_noise is None.
    """
    difference = dagger["success_rate_mean"] - bc["success_rate_mean"]
    stds = (dagger["success_rate_std"], bc["success_rate_std"])
    spread = None if None in stds else sum(stds)
    return {"difference": difference, "seed_spread": spread,
            "inside_noise": None if spread is None else abs(difference) <= spread}


def pool_curves(curves: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per iteration: successes pooled over the seeds' curves, with a Wilson interval, and mean MSEs."""
    pooled = []
    for rows in zip(*curves, strict=True):
        k, n = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
        pooled.append({
            "iteration": rows[0]["iteration"],
            "expert_labels": rows[0]["expert_labels"],
            "successes": k,
            "episodes": n,
            "success_rate": k / n,
            "wilson95": list(wilson_interval(k, n)),
            "mse_expert_states": statistics.fmean(r["mse_expert_states"] for r in rows),
            "mse_own_states": statistics.fmean(r["mse_own_states"] for r in rows),
            "per_seed": list(rows),
        })
    return pooled


class TaskBench:
    """Trains (or reuses) and measures every run of one task, on one env and expert."""

    def __init__(self, spec: TaskSpec, cfg: Config) -> None:
        self.spec, self.cfg = spec, cfg
        self.base = base_config(spec, cfg)
        env_kwargs, expert_kwargs, _ = self.base.task_kwargs()
        self.env = spec.task.make_env(**env_kwargs)
        self.expert = spec.task.make_expert(self.env, **expert_kwargs)
        self.device = resolve_device(cfg.device)
        self.work_dir = Path(cfg.work_dir)
        self.positions: dict[str, np.ndarray] = {}  # "expert" or run folder -> robot positions of its test episodes
        self._tests: dict[Path, dict[str, Any]] = {}

    def run(self, seed: int, **changes: Any) -> Run:
        """The cached run of the default config with `changes` and this training seed."""
        return train(self.spec, replace(self.base, seed=seed, **changes), self.work_dir)

    def episodes(self, act: Actor, seeds: range, keep_states: bool = False) -> tuple[list[Episode], Probe]:
        """Run `act` on these seeds, asking the expert about every state."""
        probe = Probe(act, self.expert, keep_states, self.spec.position)
        return evaluate(self.env, self.spec.task, probe, seeds, flags=self.spec.flags), probe

    def expert_actor(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The expert as an actor: it reads the info, not the image."""
        return self.expert(info)

    def load(self, path: Path) -> torch.nn.Module:
        """A checkpoint's policy, on the benchmark's device."""
        return load_policy(path, self.spec.task)[0].to(self.device)

    def test_expert(self) -> dict[str, Any]:
        """The expert on the test episodes."""
        episodes, probe = self.episodes(self.expert_actor, range(self.cfg.test_episodes))
        self.positions["expert"] = np.array(probe.positions)
        return describe(episodes)

    def test(self, run: Run) -> dict[str, Any]:
        """best.pth of `run` on the test episodes (measured once per run)."""
        if run.models_dir not in self._tests:
            policy = self.load(run.models_dir / "best.pth")
            episodes, probe = self.episodes(policy_actor(policy, self.device), range(self.cfg.test_episodes))
            self.positions[run.name] = np.array(probe.positions)
            self._tests[run.models_dir] = {
                "seed": run.cfg.seed,
                **describe(episodes),
                "run": run.name,
                "wall_seconds": run.wall_seconds,
                "resumed_after_iteration": run.resumed_after,
            }
        return self._tests[run.models_dir]

    def expert_states(self) -> AggregatedDataset:
        """The states the expert visits on the curve episodes, with its labels.

        Kept as a dataset shard so that common.train.mse scores policies on it exactly as
        training scores D.
        """
        _, probe = self.episodes(self.expert_actor, range(self.cfg.curve_episodes), keep_states=True)
        dataset = AggregatedDataset(self.work_dir / self.spec.task.name / "expert_states", self.spec.task.name,
                                    self.env.observation_space.shape, self.env.action_space.shape[0])
        dataset.aggregate(1, np.stack(probe.images), np.stack(probe.labels).astype(np.float32))
        return dataset

    def curve(self, run: Run, states: AggregatedDataset) -> list[dict[str, Any]]:
        """Every --curve-every'th model of `run` (and the last) on the curve episodes and on the expert's states."""
        n = run.cfg.iterations
        rows = []
        for i in sorted({*range(1, n + 1, self.cfg.curve_every), n}):
            policy = self.load(run.models_dir / f"model_{i}.pth")
            episodes, probe = self.episodes(policy_actor(policy, self.device), range(self.cfg.curve_episodes))
            k = sum(e.success for e in episodes)
            rows.append({
                "iteration": i,
                "expert_labels": run.rows[i - 1]["dataset_samples"],
                "successes": k,
                "episodes": len(episodes),
                "mse_own_states": probe.mse,
                "mse_expert_states": mse(policy, states, np.arange(len(states)), self.device),
            })
        return rows

    def measure(self, out: Path) -> dict[str, Any]:
        """Every measurement of this task; writes its figures to `out`.

        Returns:
            The task's part of results.json.
        """
        name, cfg = self.spec.task.name, self.cfg
        seeds = range(cfg.train_seeds)
        runs = {method: [self.run(s, **changes) for s in seeds] for method, changes in METHODS.items()}
        methods = {"expert": self.test_expert()}
        methods |= {method: across_seeds([self.test(r) for r in rs]) for method, rs in runs.items()}
        states = self.expert_states()
        curves = {method: pool_curves([self.curve(r, states) for r in runs[method]]) for method in CURVE_METHODS}
        sweep = []
        for b in SWEEP_BASES:
            sweep_runs = [self.run(s, beta_schedule="exponential", beta_base=b) for s in range(cfg.sweep_seeds)]
            sweep.append({"beta_base": b, **across_seeds([self.test(r) for r in sweep_runs])})
        default, retrain = runs["dagger_blend"][0], self.run(0, retrain_epochs=cfg.retrain_epochs)
        costs = self.costs(runs["dagger_blend"], retrain)
        self.env.close()
        title = f"{name}, {cfg.train_seeds} seed(s) pooled"
        written = {
            f"{name}_labels.png": lambda p: figures.plot_label_curve(curves, p, title),
            f"{name}_beta_sweep.png": lambda p: figures.plot_beta_sweep(sweep, p, f"{name}, {cfg.sweep_seeds} seed(s)"),
            f"{name}_covariate_shift.png": lambda p: figures.plot_covariate_shift(curves, p, title),
            f"{name}_train_cost.png": lambda p: figures.plot_train_cost(
                {"warm start": default.rows, f"retrain, {cfg.retrain_epochs} epochs": retrain.rows}, p, name),
        }
        if self.spec.position:
            visits = {"expert": self.positions["expert"], "bc": self.positions[runs["bc"][0].name],
                      "dagger_blend": self.positions[default.name]}
            written[f"{name}_visits.png"] = lambda p: figures.plot_visits(visits, self.spec.world, p, name)
        for file, plot in written.items():
            plot(out / file)
        return {
            "training_config": {k: v for k, v in asdict(self.base).items() if k not in NOT_SETTINGS},
            "test_seeds": [0, cfg.test_episodes - 1],
            "methods": methods,
            "dagger_vs_bc": {m: versus(methods[m], methods["bc"]) for m in ("dagger_blend", "dagger_switch")},
            "curves": {"episodes_per_seed": cfg.curve_episodes, "expert_states": len(states), **curves},
            "beta_sweep": sweep,
            "costs": costs,
            "figures": sorted(written),
        }


    def costs(self, defaults: list[Run], retrain: Run) -> dict[str, Any]:
        """Training time against dataset size, bytes per sample, wall times and, if asked for, env speed.

        Args:
            defaults: the default DAgger runs, one per training seed.
            retrain: the default run retrained from scratch every iteration.
        """
        cfg, size, last = self.cfg, self.base.image_size, defaults[0].rows[-1]
        costs = {
            "train_seconds_warm_start": [_cost(r) for r in defaults[0].rows],
            "train_seconds_retrain": [_cost(r) for r in retrain.rows],
            "retrain_epochs": cfg.retrain_epochs,
            "bytes_per_sample": last["dataset_bytes"] / last["dataset_samples"],
            "report_bytes_per_sample": 2 * size * size * 3,
            "report_bytes_assumption": "the report's code pickled two full RGB frames per sample; taken at this "
                                       f"run's image size, 2 x {size} x {size} x 3 bytes, as the README does",
            "default_runs": [{"seed": r.cfg.seed, "wall_seconds": r.wall_seconds,
                              "resumed_after_iteration": r.resumed_after} for r in defaults],
        }
        if self.spec.compare_speed:
            rates = compare(cfg.speed_steps, cfg.speed_rounds, size)
            costs["steps_per_second"] = {
                "stock": statistics.median(rates[STOCK]), "ours": statistics.median(rates[OURS]),
                "steps": cfg.speed_steps, "rounds": cfg.speed_rounds,
            }
        return costs


def _cost(row: dict[str, Any]) -> dict[str, Any]:
    return {"iteration": row["iteration"], "dataset_samples": row["dataset_samples"],
            "train_seconds": row["train_seconds"]}


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "usable_cpus": usable,
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
    }


def _wall_time(default_run: dict[str, Any]) -> str:
    """A default run's wall time, saying when it covers only the iterations after a resume."""
    resumed = default_run["resumed_after_iteration"]
    return f"{default_run['wall_seconds']:.0f} s" + (f" (resumed: iterations after {resumed} only)" if resumed else "")


def _rate(r: dict[str, Any]) -> str:
    if "success_rate_mean" not in r:
        return f"{r['success_rate']:.3f}"
    std = r["success_rate_std"]
    return f"{r['success_rate_mean']:.3f}" + ("" if std is None else f" +- {std:.3f}")


def summary(results: dict[str, Any]) -> str:
    """The results as a readable table, one block per task."""
    lines = []
    for name, t in results["tasks"].items():
        m, grasps = t["methods"], "grasps" in t["methods"]["expert"]
        extra = "grasps  early rel." if grasps else "collisions  time to goal"
        lines += [f"\n{name}: {t['test_seeds'][1] + 1} test episodes (seeds {t['test_seeds'][0]}-{t['test_seeds'][1]})",
                  f"{'driver':<14} {'successes per seed':<24} {'rate mean +- std':<18} {'pooled Wilson 95%':<18} "
                  f"{'final err':>9}  {extra}"]
        for method, r in m.items():
            per_seed = r.get("seeds", [r])
            counts = " ".join(f"{s['successes']}/{s['episodes']}" for s in per_seed)
            low, high = r["pooled_wilson95"] if "seeds" in r else r["wilson95"]
            err = r["mean_final_error_mean"] if "seeds" in r else r["mean_final_error"]
            if grasps:
                tail = f"{sum(s['grasps'] for s in per_seed):>6}  {sum(s['early_releases'] for s in per_seed):>10}"
            else:
                times = [s["mean_time_to_goal"] for s in per_seed if s["mean_time_to_goal"] is not None]
                time_to_goal = f"{statistics.fmean(times):.1f}" if times else "-"
                tail = f"{sum(s['collisions'] for s in per_seed):>10}  {time_to_goal:>12}"
            lines.append(f"{method:<14} {counts:<24} {_rate(r):<18} [{low:.3f}, {high:.3f}]    {err:>9.3f}  {tail}")
        for method, v in t["dagger_vs_bc"].items():
            verdict = {None: "one seed: spread unknown", True: "inside the noise", False: "exceeds the seed spread"}
            spread = "-" if v["seed_spread"] is None else f"{v['seed_spread']:.3f}"
            lines.append(f"{method} - bc: {v['difference']:+.3f} (seed spread {spread}): {verdict[v['inside_noise']]}")
        lines.append("beta sweep, best.pth: " + ", ".join(f"b={s['beta_base']:g} {_rate(s)}" for s in t["beta_sweep"]))
        for method in CURVE_METHODS:
            c = t["curves"][method]
            lines.append(f"{method} by iteration (labels: success, MSE expert's / own states): " + ", ".join(
                f"{r['expert_labels']}: {r['success_rate']:.2f}, {r['mse_expert_states']:.3g}/{r['mse_own_states']:.3g}"
                for r in c))
        c = t["costs"]
        warm, scratch = c["train_seconds_warm_start"], c["train_seconds_retrain"]
        walls = [_wall_time(r) for r in c["default_runs"] if r["wall_seconds"] is not None]
        lines += [
            f"training s/iteration, warm start: {warm[0]['train_seconds']:.1f} -> {warm[-1]['train_seconds']:.1f}; "
            f"retrain {c['retrain_epochs']} epochs: {scratch[0]['train_seconds']:.1f} -> "
            f"{scratch[-1]['train_seconds']:.1f} (D: {warm[0]['dataset_samples']} -> {warm[-1]['dataset_samples']})",
            f"bytes per sample: {c['bytes_per_sample']:,.0f} (the report's two RGB frames: "
            f"{c['report_bytes_per_sample']:,})",
            "wall time of the default runs: " + (", ".join(walls) or "not recorded"),
        ]
        if "steps_per_second" in c:
            s = c["steps_per_second"]
            lines.append(f"env steps/s with an image every step: stock {s['stock']:.1f}, ours {s['ours']:.1f} "
                         f"({s['ours'] / s['stock']:.1f}x)")
    return "\n".join(lines)


def read_results(path: Path) -> dict[str, Any]:
    """The results file at `path` as {"tasks": {name: entry}}; {"tasks": {}} when there is no file.

    A file of the older layout, with one date, command, machine and config for all its tasks,
    has them copied into each task's entry.

    Raises:
        ValueError: the file exists but is not a results file of this script.
    """
    if not path.exists():
        return {"tasks": {}}
    try:
        results = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} is not valid JSON ({e}); move it away or pick another --out") from None
    tasks = results.get("tasks") if isinstance(results, dict) else None
    if not isinstance(tasks, dict) or not all(isinstance(entry, dict) for entry in tasks.values()):
        raise ValueError(f"{path} has no 'tasks' object, so it is not a results file of {PROG}; "
                         "move it away or pick another --out")
    shared = {k: results[k] for k in PROVENANCE if k in results}
    return {"tasks": {name: {**shared, **entry} for name, entry in tasks.items()}}


def benchmark(cfg: Config, command: str) -> dict[str, Any]:
    """Measure every task of `cfg`, updating OUT/results.json after each one, and write the figures.

    Each task's entry records the date, command line, machine and settings of the call that
    evaluated it (a cached run's training times come from the call that trained it). Entries
    of tasks this call does not measure are kept: the file is read again just before each write,
    so a call measuring other tasks into the same folder meanwhile keeps its entries too.

    Args:
        cfg: what to measure.
        command: the command line, recorded in results.json.

    Returns:
        The contents of results.json.
    """
    path = Path(cfg.out) / "results.json"
    results = read_results(path)  # a file that cannot be updated stops the call before any training
    for name in cfg.task_names:
        entry = {
            "date": datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": command,
            "machine": machine(),
            "config": asdict(cfg),
            **TaskBench(TASKS[name], cfg).measure(path.parent),
        }
        results = read_results(path)
        results["tasks"][name] = entry
        atomic_write_bytes(path, (json.dumps(results, indent=2) + "\n").encode())
    return results


def main(argv: list[str] | None = None) -> None:
    """Parse the command line (sys.argv when None), measure, print the summary."""
    argv = sys.argv[1:] if argv is None else argv
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    results = benchmark(cfg, " ".join([PROG, shlex.join(argv)]).strip())
    print(summary({"tasks": {name: results["tasks"][name] for name in cfg.task_names}}))
    print(f"\nwrote {Path(cfg.out) / 'results.json'}")


if __name__ == "__main__":
    guarded(main, (FileExistsError, DatasetError, CheckpointError, ValueError, OSError), PROG)
