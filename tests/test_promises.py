"""The README's promises at the edges of every feature, by class of failure:

1. every refusal at a run's start comes before anything is written, folders and parents included;
2. bad input is one line, never a traceback;
3. a resume agrees with the saved run on every setting that shaped its files;
4. every output path is checked before the work, and a failed write names its flag;
5. a refused file is one line, with no warning before it;
6. a setting that would change nothing but the run's identity is refused when the command line gives it;
7. a slow person's window still answers Ctrl-C, SIGTERM and its close button;
8. a device torch does not know is one line.
"""

import dataclasses
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from entry import run_main
from tiny_run import TINY_FLAGS

import common.replay
from common.cli import parse_config
from common.dataset import save_shard
from common.identity import NOT_IDENTIFYING
from common.rollout import resolve_device
from common.run_files import ResumeError, RunFiles
from franka_pick.dagger_franka import Config as FrankaConfig
from path2d.dagger_path2d import Config as Path2dConfig

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--train-steps", "5", *TINY_FLAGS]


def _refused(out, message):
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert message in out.stderr, out.stderr


def _tree(folder):
    """Every folder and file under `folder`, with each file's bytes: what a refused command must leave as it was."""
    return {p.relative_to(folder): None if p.is_dir() else p.read_bytes() for p in sorted(folder.rglob("*"))}


def _shard(path, labels=None, n=3, task="path2d"):
    images = np.zeros((n, 1, 32, 32), np.uint8)
    save_shard(path, task, 1, images, np.zeros((n, 2), np.float32) if labels is None else labels)
    return path


def _unsafe_shard(path, labels):
    """A shard as another program might pickle it, with labels that are no numbers."""
    payload = {
        "format": "dagger-shard/2",
        "task": "path2d",
        "iteration": 1,
        "run": "",
        "images": np.zeros((3, 1, 32, 32), np.uint8),
        "actions": labels,
    }
    path.write_bytes(pickle.dumps(payload, protocol=5))
    return path


def _existing_run(tmp_path, locked=False):
    """A run's folders under tmp_path/old, whose files stay locked as a live run's would, if `locked`."""
    files = RunFiles("path2d", Path2dConfig(models_dir=str(tmp_path / "old/m"), data_dir=str(tmp_path / "old/d")))
    files.open()
    if not locked:
        files.close()
    return ["--models-dir", tmp_path / "old/m", "--data-dir", tmp_path / "old/d"]


# -- 1. A refused start leaves nothing behind -----------------------------------------------------

# Each way a run can be refused at its start: (what the folder holds first, the flags, the message).
REFUSED_STARTS = {
    "a flag out of range": (None, ["--seed", "-1"], "--seed must be in"),
    "one sample per iteration": (None, ["--steps-per-iter", "1"], "--steps-per-iter must be in [2"),
    "tensorboard under a file": (
        lambda tmp: (tmp / "file").write_text(""),
        ["--tensorboard", "{tmp}/file/board"],
        "--tensorboard",
    ),
    "an unknown device": (None, ["--device", "cudax"], "--device must be auto, cpu, cuda or cuda:N"),
    "a flag with no effect": (None, ["--gate-hold", "3"], "--gate-hold has no effect without a gate"),
    "missing demos": (None, ["--demos", "{tmp}/none.pkl"], "is no file, no folder and no Minari dataset id"),
    "demos of another task": (
        lambda tmp: _shard(tmp / "demo.pkl", task="franka_pick"),
        ["--demos", "{tmp}/demo.pkl"],
        "shard of task 'franka_pick'",
    ),
    "one demonstration": (
        lambda tmp: _shard(tmp / "demo.pkl", n=1),
        ["--demos", "{tmp}/demo.pkl"],
        "1 demonstration(s)",
    ),
    "demos whose labels are text": (
        lambda tmp: _unsafe_shard(tmp / "demo.pkl", np.array([["a", "b"]] * 3)),
        ["--demos", "{tmp}/demo.pkl"],
        "labels of type <U1",
    ),
    "a person beside a gate": (None, ["--expert", "scripted", "--gate-threshold", "0.5"], "is its own gate"),
    "nothing to resume": (None, ["--resume"], "no run to resume"),
    "a run already there": (None, ["EXISTING"], "a run already exists"),
    "a run that another process runs": (None, ["LOCKED"], "is running this run"),
    "a models folder that is a file": (
        lambda tmp: (tmp / "mfile").write_text("a file"),
        ["--models-dir", "{tmp}/mfile"],
        "File exists",
    ),
}


@pytest.mark.parametrize("case", REFUSED_STARTS, ids=list(REFUSED_STARTS))
def test_every_refused_start_leaves_the_disk_as_it_was(tmp_path, case):
    setup, flags, message = REFUSED_STARTS[case]
    if setup:
        setup(tmp_path)
    if flags in (["EXISTING"], ["LOCKED"]):  # the flags of a run made here
        flags = _existing_run(tmp_path, locked=flags == ["LOCKED"])
    before = _tree(tmp_path)
    # Folders two levels below anything that exists, so that their parents would be created too.
    dirs = ["--models-dir", tmp_path / "new/run/m", "--data-dir", tmp_path / "new/run/d"]
    flags = [str(f).replace("{tmp}", str(tmp_path)) for f in flags]
    out = run_main("path2d.dagger_path2d", "--iterations", 1, *TINY, *dirs, *flags)
    _refused(out, message)
    assert _tree(tmp_path) == before


def test_a_refused_run_leaves_room_for_the_corrected_command(tmp_path):
    dirs = ["--models-dir", tmp_path / "m", "--data-dir", tmp_path / "d"]
    _refused(run_main("path2d.dagger_path2d", "--iterations", 1, *TINY, *dirs, "--steps-per-iter", 1), "2")
    assert run_main("path2d.dagger_path2d", "--iterations", 1, *TINY, *dirs).returncode == 0


# -- 2. No traceback ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("labels", "message"),
    [
        (np.array([["a", "b"]] * 3), "labels of type <U1"),
        (np.array([[None, None]] * 3, dtype=object), "labels of type object"),
        (np.zeros((3, 2), np.complex64), "labels of type complex64"),
        (np.zeros((3, 2), bool), "labels of type bool"),
    ],
)
def test_demos_with_labels_that_are_no_numbers_are_one_line(tmp_path, labels, message):
    demos = _unsafe_shard(tmp_path / "demo.pkl", labels)
    out = run_main("path2d.dagger_path2d", *TINY, "--models-dir", tmp_path / "m", "--demos", demos)
    _refused(out, message)


@pytest.mark.parametrize(
    ("tasks", "message"),
    [
        (".hidden", "is not a name"),
        ("path2d/..", "is not a name"),
        ("path2d,", "names separated by single commas"),
        ("", "names separated by single commas"),
        ("path2d,path2d", "names path2d more than once"),
        ("json", "no module json.task"),
        ("common", "must build TASK"),
    ],
)
def test_bench_task_names_are_checked_in_one_line(tmp_path, tasks, message):
    _refused(run_main("bench.run", "--quick", "--tasks", tasks, "--work-dir", tmp_path), message)
    assert not any(tmp_path.iterdir())


# -- 3. A resume agrees with the saved run on every setting that shaped its files ---------------------


def _other_config(config, name, demos):
    """`config` with setting `name` changed to another valid value."""
    value, choices = getattr(config, name), config.__dataclass_fields__[name].metadata.get("choices")
    if name == "demos":
        others = [str(demos)]
    elif choices:
        others = [c for c in choices if c != value]
    elif isinstance(value, bool):
        others = [not value]
    elif isinstance(value, int):
        others = [value + 1, value - 1]
    else:
        others = [value / 2 if value else 0.5]
    for other in others:
        try:
            return dataclasses.replace(config, resume=True, **{name: other})
        except ValueError:  # out of its range: the next candidate
            continue
    raise AssertionError(f"no other value for {name}")


@pytest.mark.parametrize("config", [Path2dConfig, FrankaConfig], ids=["path2d", "franka_pick"])
def test_a_resume_is_refused_naming_any_setting_that_differs_from_the_saved_run(tmp_path, config):
    # A person's collection is constant beta 0, so that --expert is a valid change too; under switch the
    # expert drives alone at times, so that --labels expert is one; with two heads, so is --ask-rate.
    base = config(beta_schedule="constant", beta_base=0.0, mixing="switch", policy_heads=2, device="cpu")
    base = dataclasses.replace(base, models_dir=str(tmp_path / "m"), data_dir=str(tmp_path / "d"))
    task = "path2d" if config is Path2dConfig else "franka_pick"
    saved = RunFiles(task, base)
    saved.open()  # a run stopped during its first iteration: 0 complete
    saved.close()
    demos = _shard(tmp_path / "demo.pkl")
    # The drift limit adds to a distance gate, which path2d's base has not: --ask-rate needs it off.
    gateless = {"gate_drift"} if not base.gate_threshold else set()
    shaping = [f.name for f in dataclasses.fields(config) if f.name not in (*NOT_IDENTIFYING, *gateless)]
    assert "demos" in shaping and "seed" in shaping and ("gate_drift" in shaping) == (task == "franka_pick")
    for name in shaping:
        files = RunFiles(task, _other_config(base, name, demos))
        with pytest.raises(ResumeError, match=f"--{name.replace('_', '-')} is "):
            files.open()
    files = RunFiles(task, dataclasses.replace(base, resume=True))
    assert files.open() == 0
    files.close()


def test_a_franka_run_of_the_report_settings_resumes_under_recipe_report_and_is_told_so_without(tmp_path):
    dirs = ["--models-dir", str(tmp_path / "m"), "--data-dir", str(tmp_path / "d"), "--device", "cpu"]
    saved = RunFiles("franka_pick", parse_config(FrankaConfig, "", [*dirs, "--recipe", "report"]))
    saved.open()
    saved.close()
    with pytest.raises(ResumeError, match=r"--lr is 0.001 but the saved run used 0.0001 \(--recipe report sets"):
        RunFiles("franka_pick", parse_config(FrankaConfig, "", [*dirs, "--resume"])).open()
    files = RunFiles("franka_pick", parse_config(FrankaConfig, "", [*dirs, "--resume", "--recipe", "report"]))
    assert files.open() == 0
    files.close()


def test_a_run_with_demos_cannot_resume_without_them_nor_with_others(tmp_path):
    demos, others = _shard(tmp_path / "demo.pkl"), _shard(tmp_path / "other.pkl", n=4)
    dirs = ["--models-dir", tmp_path / "m", "--data-dir", tmp_path / "d"]
    assert run_main("path2d.dagger_path2d", "--iterations", 1, *TINY, *dirs, "--demos", demos).returncode == 0
    before = _tree(tmp_path)
    _refused(run_main("path2d.dagger_path2d", "--iterations", 2, *TINY, *dirs, "--resume"), "--demos is ''")
    _refused(
        run_main("path2d.dagger_path2d", "--iterations", 2, *TINY, *dirs, "--resume", "--demos", others),
        "another --demos shard",
    )
    assert _tree(tmp_path) == before
    out = run_main("path2d.dagger_path2d", "--iterations", 2, *TINY, *dirs, "--resume", "--demos", demos)
    assert out.returncode == 0, out.stderr


# -- 4. Output paths are checked before the work --------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--out", "{tmp}/file"], "--out {tmp}/file: {tmp}/file is not a folder"),
        (["--work-dir", "{tmp}/file/work"], "--work-dir"),
        (["--methods", "bc", "--json", "{tmp}/file/r.json"], "--json"),
        (["--methods", "bc", "--curves", "{tmp}"], "--curves {tmp}: is a folder"),
    ],
)
def test_bench_output_paths_are_checked_before_any_training(tmp_path, flags, message):
    (tmp_path / "file").write_text("")
    flags = [f.replace("{tmp}", str(tmp_path)) for f in flags]
    if "--work-dir" not in flags:
        flags += ["--work-dir", str(tmp_path / "work")]
    _refused(run_main("bench.run", "--quick", "--tasks", "path2d", *flags), message.replace("{tmp}", str(tmp_path)))
    assert not (tmp_path / "work").exists()


@pytest.mark.parametrize("flag", ["--json", "--plot", "--video"])
def test_replay_outputs_are_checked_before_playing_and_a_failed_write_names_its_flag(tmp_path, flag, monkeypatch):
    (tmp_path / "file").write_text("")
    name = {"--json": "r.json", "--plot": "p.png", "--video": "v.gif"}[flag]
    out = run_main("path2d.demo_expert", "--episodes", 1, flag, tmp_path / "file" / name)
    _refused(out, f"{flag} {tmp_path / 'file' / name}")
    assert "episode seed" not in out.stdout

    def full_disk(path, data):
        raise OSError(28, "No space left on device", str(Path(path).parent / f".{Path(path).name}.x1y2.tmp"))

    monkeypatch.setattr(common.replay, "atomic_write_bytes", full_disk)
    monkeypatch.setattr(common.replay, "plot_error_curves", lambda *a, **k: full_disk(tmp_path / name, b""))
    out = run_main("path2d.demo_expert", "--episodes", 1, flag, tmp_path / name)
    _refused(out, f"{flag} {tmp_path / name}: cannot write it (No space left on device)")
    assert ".tmp" not in out.stderr


# -- 5. One line, no warning before it ------------------------------------------------------------


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_plain_pickle_as_a_model_is_refused_without_a_warning_and_its_payload_never_runs(tmp_path):
    marker = tmp_path / "ran"
    model = tmp_path / "model.pth"
    model.write_bytes(pickle.dumps(_Payload(marker)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = run_main("path2d.replay", model, "--episodes", 1)
    _refused(out, "not a readable checkpoint")
    assert not caught, [str(w.message) for w in caught]
    assert not marker.exists()


# -- 6. Settings that would change nothing but the identity -----------------------------------------


def _parse(config, *argv):
    return parse_config(config, "test", list(argv), prog="test")


@pytest.mark.parametrize(
    ("config", "flags", "message"),
    [
        (Path2dConfig, ["--gate-hold", "3"], "--gate-hold has no effect without a gate"),
        (Path2dConfig, ["--no-rollin-labels"], "--rollin-labels has no effect without a roll-in"),
        (Path2dConfig, ["--beta-base", "1", "--gate-threshold", "0.5"], "--gate-threshold has no effect when beta"),
        (Path2dConfig, ["--beta-base", "1", "--mixing", "switch"], "--mixing has no effect when beta"),
        (Path2dConfig, ["--beta-base", "1", "--rollin-steps", "5"], "--rollin-steps has no effect when beta"),
        (FrankaConfig, ["--gate-threshold", "0", "--gate-hold", "3"], "--gate-hold has no effect without a gate"),
        (FrankaConfig, ["--beta-base", "1", "--gate-hold", "3"], "--gate-hold has no effect when beta"),
    ],
)
def test_a_setting_without_effect_is_refused_when_given(capsys, config, flags, message):
    with pytest.raises(SystemExit) as stop:
        _parse(config, *flags)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("task", ["path2d", "franka_pick"])
def test_every_benchmark_method_trains_from_its_command_line(task):
    from bench.jobs import command_flags
    from bench.settings import METHODS
    from common.task import load_task

    config = load_task(task).config()
    for changes in METHODS.values():
        cfg = dataclasses.replace(config(), **changes)
        assert _parse(config, *command_flags(cfg)) == cfg


def test_a_benchmark_run_under_a_preset_trains_with_the_settings_given_beside_it():
    # The lr given beside --recipe report is the Franka's default; the command must not lose it to the preset.
    from bench.jobs import changed_settings, command_flags

    base = FrankaConfig()
    cfg = dataclasses.replace(base, **changed_settings(base, "--recipe report --lr 1e-3", "--training", "b", "--s"))
    assert (cfg.lr, cfg.train_steps) == (1e-3, 600)
    assert _parse(FrankaConfig, *command_flags(cfg)) == cfg


def test_the_stack_variant_trains_with_its_own_settings_unless_they_are_given():
    from franka_pick.stack import STACK_TRAINING

    stack = _parse(FrankaConfig, "--variant", "stack")
    assert {k: getattr(stack, k) for k in STACK_TRAINING} == STACK_TRAINING
    assert _parse(FrankaConfig, "--variant", "stack", "--iterations", "20").iterations == 20
    assert _parse(FrankaConfig, "--variant", "pick") == FrankaConfig()


def test_two_presets_that_set_one_setting_apart_are_refused(capsys):
    from common.cli import arg

    @dataclasses.dataclass
    class Presets:
        size: int = arg(1, "a setting")
        small: str = arg("no", "a preset", choices=("no", "yes"), presets={"yes": {"size": 2}})
        large: str = arg("no", "a preset", choices=("no", "yes"), presets={"yes": {"size": 9}})

    assert _parse(Presets, "--small", "yes").size == 2
    assert _parse(Presets, "--small", "yes", "--large", "yes", "--size", "4").size == 4
    with pytest.raises(SystemExit) as stop:
        _parse(Presets, "--small", "yes", "--large", "yes")
    assert stop.value.code == 2
    assert "--small yes and --large yes set --size apart: give it" in capsys.readouterr().err


def test_a_default_without_effect_stays_silent():
    # The Franka's default gate does nothing when the expert always acts: a BC run by hand.
    assert _parse(FrankaConfig, "--beta-base", "1").gate_threshold == 0.5
    # Given at its default, a setting leaves the identity as it is.
    assert _parse(Path2dConfig, "--gate-hold", "5").gate_hold == 5
    assert _parse(Path2dConfig, "--beta-base", "1", "--no-rollin-labels", "--rollin-steps", "5").rollin_steps == 5
    assert _parse(Path2dConfig, "--gate-threshold", "0.5", "--gate-hold", "3").gate_hold == 3
    # Behaviour cloning on the Franka as the benchmark writes it: its default gate turned off.
    assert _parse(FrankaConfig, "--beta-base", "1", "--gate-threshold", "0").gate_threshold == 0


@pytest.mark.parametrize(
    ("methods", "message"),
    [(",", "single commas"), ("bc,", "single commas"), ("bc,bc", "names bc more than once"), ("bx", "'bx' is none")],
)
def test_bench_method_lists_must_name_each_method_once(tmp_path, methods, message):
    _refused(run_main("bench.run", "--tasks", "path2d", "--methods", methods, "--work-dir", tmp_path), message)


# -- 7. A slow window answers at once ---------------------------------------------------------------


def test_sigterm_stops_a_slowly_paced_person_at_once(tmp_path):
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "OMP_NUM_THREADS": "1"}
    flags = ["--expert", "scripted", "--beta-schedule", "constant", "--beta-base", "0", "--fps", "0.01"]
    dirs = ["--models-dir", str(tmp_path / "m"), "--data-dir", str(tmp_path / "d")]
    command = [sys.executable, "-m", "path2d.dagger_path2d", *map(str, TINY), *flags, *dirs, "--verbose"]
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        for line in proc.stderr:
            if line.startswith("iteration 1: collect"):
                break
        time.sleep(1.0)  # inside the first step's wait of 100 s
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 2
        assert time.monotonic() - sent < 5
        assert proc.stderr.read().strip().endswith("error: stopped by SIGTERM")
    finally:
        proc.kill()


def test_a_second_signal_while_the_run_winds_down_adds_no_traceback(tmp_path):
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "OMP_NUM_THREADS": "1"}
    dirs = ["--models-dir", str(tmp_path / "m"), "--data-dir", str(tmp_path / "d")]
    command = [sys.executable, "-m", "path2d.dagger_path2d", *map(str, TINY), "--iterations", "3", *dirs, "--verbose"]
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        for line in proc.stderr:
            if line.startswith("iteration 2: train"):
                break
        for _ in range(5):  # a runner's SIGTERM, then a person's, while the first one is handled
            proc.send_signal(signal.SIGTERM)
            time.sleep(0.01)
        assert proc.wait(timeout=30) == 2
        rest = proc.stderr.read()
        assert "Traceback" not in rest and rest.strip().endswith("error: stopped by SIGTERM"), rest
    finally:
        proc.kill()


def test_the_close_button_ends_a_slow_wait(tmp_path):
    from common.human import open_window
    from path2d.task import TASK

    window = open_window(TASK.make_env, {"image_size": 32}, TASK.teaching, fps=0.01, headless=True)
    try:
        _, info = window.reset(seed=0)
        pygame = window.pygame
        threading.Timer(0.3, lambda: pygame.event.post(pygame.event.Event(pygame.QUIT))).start()
        start = time.monotonic()
        window.label(info)
        assert window.quit and time.monotonic() - start < 5
    finally:
        window.close()


# -- 8. A device torch does not know ---------------------------------------------------------------


@pytest.mark.parametrize("cuda", [False, True], ids=["without CUDA", "with CUDA"])
@pytest.mark.parametrize("name", ["cudax", "cuda:x", "gpu", "cuda:1"])
def test_a_device_this_machine_cannot_use_is_one_line(monkeypatch, cuda, name):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: int(cuda))
    with pytest.raises(ValueError, match="--device"):
        resolve_device(name)
    for module in ("path2d.dagger_path2d", "path2d.replay", "bench.run"):
        args = ["models/path2d/pretrained.pth"] if module == "path2d.replay" else []
        out = run_main(module, *args, "--device", name)
        _refused(out, "--device")
