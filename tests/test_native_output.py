"""redirected_output: what Python and C code write meanwhile goes to the end of a file, and nothing else does."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# In a process of its own, with C's stdio buffered as under a log: pytest replaces sys.stdout.
PROBE = """
import ctypes, os, sys
from common.native_output import redirected_output
print("before")
ctypes.CDLL(None).puts(b"C before")
with redirected_output(*sys.argv[1:]):
    print("from Python")
    os.write(2, b"to descriptor 2\\n")
    ctypes.CDLL(None).puts(b"from C")
print("after")
"""


def _probe(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return done


def test_python_and_c_output_are_appended_to_the_file_and_the_streams_come_back(tmp_path):
    log = tmp_path / "log"
    log.write_text("earlier\n")
    done = _probe(str(log))
    assert (sorted(done.stdout.splitlines()), done.stderr) == (["C before", "after", "before"], "")
    lines = log.read_text().splitlines()
    assert lines[0] == "earlier" and sorted(lines[1:]) == ["from C", "from Python", "to descriptor 2"]


def test_by_default_the_output_is_dropped():
    done = _probe()
    assert (sorted(done.stdout.splitlines()), done.stderr) == (["C before", "after", "before"], "")
