"""bench.compounding reads bench.run comparisons, one per number of cubes, and pools each method's seeds."""

from __future__ import annotations

import json

from entry import run_main


def comparison(path, training: str, runs: dict[str, list[int]], expert: int) -> str:
    entry = {
        "training": training,
        "test_episodes": 10,
        "expert": {m: {"unpushed": expert} for m in runs},
        "runs": {m: {"unpushed": [{"successes": k, "episodes": 10} for k in won]} for m, won in runs.items()},
    }
    path.write_text(json.dumps({"franka_pick": entry}))
    return str(path)


def test_success_against_the_cubes_pools_the_seeds_and_draws_the_figure(tmp_path):
    one = comparison(tmp_path / "a.json", "--variant stack --cubes 1", {"bc": [8, 9], "dagger_gated": [10, 10]}, 10)
    three = comparison(tmp_path / "b.json", "--variant stack", {"bc": [1, 0], "dagger_gated": [6, 7]}, 9)
    result = run_main("bench.compounding", f"{three},{one}", "--figure", tmp_path / "f.png")
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()[1:3]]
    assert [r[0] for r in rows] == ["1", "3"]
    assert rows[0][1::3] == ["10/10", "17/20", "20/20"] and rows[1][1::3] == ["9/10", "1/20", "13/20"]
    assert (tmp_path / "f.png").stat().st_size > 0
    assert run_main("bench.compounding", tmp_path / "none.json").returncode == 2
