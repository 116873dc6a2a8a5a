"""redirected_output: what Python and C code write meanwhile goes to the end of a file, and nothing else does."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# In a process of its own: pytest replaces sys.stdout, which would not write to descriptor 1 here.
PROBE = """
import ctypes, os, sys
from common.native_output import redirected_output
print("before")
with redirected_output(*sys.argv[1:]):
    print("from Python")
    os.write(2, b"to descriptor 2\\n")
    ctypes.CDLL(None).puts(b"from C")
print("after")
"""


def _probe(*args: str) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-c", PROBE, *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done


def test_python_and_c_output_are_appended_to_the_file_and_the_streams_come_back(tmp_path):
    log = tmp_path / "log"
    log.write_text("earlier\n")
    done = _probe(str(log))
    assert (done.stdout, done.stderr) == ("before\nafter\n", "")
    lines = log.read_text().splitlines()
    assert lines[0] == "earlier" and sorted(lines[1:]) == ["from C", "from Python", "to descriptor 2"]


def test_by_default_the_output_is_dropped():
    done = _probe()
    assert (done.stdout, done.stderr) == ("before\nafter\n", "")
