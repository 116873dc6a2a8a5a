"""The benchmark's results.json ({"tasks": {name: entry}}, read and updated per task) and its text summary."""

from __future__ import annotations

import json
import os
import platform
import statistics
from pathlib import Path
from typing import Any

import torch

from bench.jobs import usable_cores
from common.fileio import atomic_write_bytes


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "usable_cpus": usable_cores(),
        "torch_threads": torch.get_num_threads(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
    }


def read_results(path: Path) -> dict[str, Any]:
    """The results file at `path`, {"tasks": {name: entry}}; {"tasks": {}} when there is no file.

    Raises:
        ValueError: the file exists but has not exactly that layout (a foreign file, or an older one).
    """
    if not path.exists():
        return {"tasks": {}}
    try:
        results = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} is not valid JSON ({e}); move it away or pick another --out") from None
    tasks = results.get("tasks") if isinstance(results, dict) else None
    if not isinstance(tasks, dict) or set(results) != {"tasks"} or not all(isinstance(e, dict) for e in tasks.values()):
        raise ValueError(
            f"{path} is not a results file of this benchmark (only a 'tasks' object, an entry per task); "
            "move it away or pick another --out"
        )
    return results


def update_results(path: Path, name: str, entry: dict[str, Any]) -> dict[str, Any]:
    """Write task `name`'s entry into the results file at `path`, keeping the other tasks' entries.

    The file is read again just before the write, so that a call measuring other tasks into the
    same folder meanwhile keeps its entries too.

    Args:
        path: the results file; created if absent.
        name: the task.
        entry: its results.

    Returns:
        The file's new contents.
    """
    results = read_results(path)
    results["tasks"][name] = entry
    atomic_write_bytes(path, (json.dumps(results, indent=2) + "\n").encode())
    return results


def _wall_time(default_run: dict[str, Any]) -> str:
    """A default run's wall time, saying when it covers only the iterations after a resume."""
    resumed = default_run["resumed_after_iteration"]
    return f"{default_run['wall_seconds']:.0f} s" + (f" (resumed: iterations after {resumed} only)" if resumed else "")


def _rate(r: dict[str, Any]) -> str:
    """A success rate, with its spread across seeds where it has one."""
    if "success_rate_mean" not in r:
        return f"{r['success_rate']:.3f}"
    std = r["success_rate_std"]
    return f"{r['success_rate_mean']:.3f}" + ("" if std is None else f" +- {std:.3f}")


def summary(results: dict[str, Any]) -> str:
    """The results as a readable table, one block per task.

    Args:
        results: the contents of results.json, or some of its tasks.
    """
    lines = []
    for name, t in results["tasks"].items():
        lines += _method_lines(name, t)
        for method, v in t["dagger_vs_bc"].items():
            verdict = {None: "one seed: spread unknown", True: "inside the noise", False: "exceeds the seed spread"}
            spread = "-" if v["seed_spread"] is None else f"{v['seed_spread']:.3f}"
            lines.append(f"{method} - bc: {v['difference']:+.3f} (seed spread {spread}): {verdict[v['inside_noise']]}")
        lines.append("beta sweep, best.pth: " + ", ".join(f"b={s['beta_base']:g} {_rate(s)}" for s in t["beta_sweep"]))
        for method in (method for method in t["methods"] if method in t["curves"]):
            points = (
                f"{r['expert_labels']}: {r['success_rate']:.2f}, {r['mse_expert_states']:.3g}/{r['mse_own_states']:.3g}"
                for r in t["curves"][method]
            )
            lines.append(f"{method} by iteration (labels: success, MSE expert's / own states): " + ", ".join(points))
        lines += _cost_lines(t["costs"])
    return "\n".join(lines)


def _method_lines(name: str, t: dict[str, Any]) -> list[str]:
    """A task's table of test successes per driver, with the task's own counts (grasps, or collisions)."""
    m, grasps = t["methods"], "grasps" in t["methods"]["expert"]
    extra = "grasps  early rel." if grasps else "collisions  time to goal"
    lines = [
        f"\n{name}: {t['test_seeds'][1] + 1} test episodes (seeds {t['test_seeds'][0]}-{t['test_seeds'][1]})",
        f"{'driver':<14} {'successes per seed':<24} {'rate mean +- std':<18} {'pooled Wilson 95%':<18} "
        f"{'final err':>9}  {extra}",
    ]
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
    return lines


def _cost_lines(c: dict[str, Any]) -> list[str]:
    """A task's costs: training time per iteration, bytes per sample, wall times, env speed."""
    warm, scratch = c["train_seconds_warm_start"], c["train_seconds_retrain"]
    walls = [_wall_time(r) for r in c["default_runs"] if r["wall_seconds"] is not None]
    lines = [
        f"training s/iteration, warm start: {warm[0]['train_seconds']:.1f} -> {warm[-1]['train_seconds']:.1f}; "
        f"retrain {c['retrain_epochs']} epochs: {scratch[0]['train_seconds']:.1f} -> "
        f"{scratch[-1]['train_seconds']:.1f} (D: {warm[0]['dataset_samples']} -> {warm[-1]['dataset_samples']})",
        f"bytes per sample: {c['bytes_per_sample']:,.0f} "
        f"(the report's two RGB frames: {c['report_bytes_per_sample']:,})",
        "wall time of the default runs: " + (", ".join(walls) or "not recorded"),
    ]
    if "steps_per_second" in c:
        s = c["steps_per_second"]
        lines.append(
            f"env steps/s with an image every step: stock {s['stock']:.1f}, ours {s['ours']:.1f} "
            f"({s['ours'] / s['stock']:.1f}x)"
        )
    return lines


def readme_table(name: str, entry: dict[str, Any]) -> str:
    """A task's short results table for the README: each method's successes per training seed."""
    rows = [
        f"| {name}, {entry['test_seeds'][1] + 1} test episodes | successes per seed | rate | pooled Wilson 95% |",
        "| --- | --- | --- | --- |",
    ]
    for method, r in entry["methods"].items():
        counts = " ".join(f"{s['successes']}/{s['episodes']}" for s in r.get("seeds", [r]))
        low, high = r.get("pooled_wilson95", r.get("wilson95"))
        rows.append(f"| {method} | {counts} | {_rate(r)} | [{low:.3f}, {high:.3f}] |")
    return "\n".join(rows)


def generated_parts(results: dict[str, Any]) -> dict[str, str]:
    """What bench.run writes into the docs from results.json, by marker: per task a README table, a RESULTS summary."""
    parts = {}
    for name, entry in results["tasks"].items():
        parts[f"results table {name}"] = readme_table(name, entry)
        parts[f"results summary {name}"] = "```\n" + summary({"tasks": {name: entry}}).strip("\n") + "\n```"
    return parts


def _marked(key: str) -> tuple[str, str]:
    return f"<!-- bench.run: {key} -->", f"<!-- end of {key} -->"


def write_generated(path: Path, parts: dict[str, str]) -> None:
    """Replace, atomically, the lines between each pair of markers in `path` that `parts` has a key for."""
    text = old = path.read_text()
    for key, part in parts.items():
        begin, end = _marked(key)
        if begin in text and end in text.split(begin, 1)[1]:
            head, rest = text.split(begin, 1)
            text = f"{head}{begin}\n{part}\n{end}{rest.split(end, 1)[1]}"
    if text != old:
        atomic_write_bytes(path, text.encode())


def generated_in(path: Path, key: str) -> str | None:
    """The lines between `key`'s markers in `path`, or None where it has none."""
    begin, end = _marked(key)
    text = path.read_text()
    if begin not in text or end not in text.split(begin, 1)[1]:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")
