import contextlib
import io
import json
import os

# Headless: pygame must never try to open a window or an audio device in the tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
# One torch thread, read by torch when it loads, with or without a worker per core (-n): the tests
# that compare runs need one thread count for all of them (the weights depend on it, and a run
# beside env processes trains with one), and workers with torch's default of a thread per core
# each would contend for the cores (the quick subset took 76 s so, 23 s with one thread each).
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402  (after the settings above: these load torch)
from same_runs import EARLIER_FRANKA, QuickBench  # noqa: E402


@pytest.fixture(scope="session")
def quick_bench(tmp_path_factory) -> QuickBench:
    """The quick benchmark's path2d runs, two at a time, once per session: the runners' tests' reference."""
    from bench import run

    folder = tmp_path_factory.mktemp("quick_bench")
    (folder / "out").mkdir()
    (folder / "out" / "results.json").write_text(json.dumps({"tasks": {"franka_pick": EARLIER_FRANKA}}))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        run.main(
            ["--quick", "--tasks", "path2d", "--out", str(folder / "out"), "--work-dir", str(folder / "work")]
            + ["--jobs", "2"]
        )
    return QuickBench(folder, printed.getvalue(), json.loads((folder / "out" / "results.json").read_text()))
