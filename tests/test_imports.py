"""Importing any module of the project leaves the process as it was."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in ROOT.glob("*/__init__.py") if p.parent.name != "tests")

# Runs in a fresh interpreter: this process has imported the project already.
PROBE = """
import importlib, logging, os, pkgutil, signal, sys
import torch
import gymnasium, pygame, ray  # what these do to the process on import is theirs, not the project's

def state():
    loggers = {name: (l.level, len(l.handlers)) for name, l in logging.root.manager.loggerDict.items()
               if isinstance(l, logging.Logger)}
    return {
        "signals": {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)},
        "root logger": (logging.root.level, len(logging.root.handlers)),
        "configured loggers": {n: v for n, v in loggers.items() if v != (logging.NOTSET, 0)},
        "torch threads": torch.get_num_threads(),
        "denormals kept": bool((torch.tensor([1e-39]) * 1.0).item() != 0.0),
        "environment": dict(os.environ),
    }

PACKAGES = sys.argv[1].split(",")
before = state()
modules = [m.name for p in PACKAGES for m in pkgutil.walk_packages(importlib.import_module(p).__path__, p + ".")]
for name in modules:
    importlib.import_module(name)
after = state()
changed = [key for key in before if before[key] != after[key]]
print(len(modules), "modules;", "changed:", ", ".join(changed) or "nothing")
"""


def test_importing_every_module_changes_no_process_state():
    out = subprocess.run(
        [sys.executable, "-c", PROBE, ",".join(PACKAGES)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    verdict = out.stdout.strip().splitlines()[-1]  # after pygame's greeting
    assert int(verdict.split()[0]) > 40 and verdict.endswith("changed: nothing"), verdict
