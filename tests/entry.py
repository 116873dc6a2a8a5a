"""The entry scripts' main(), run in the test's own process as `python -m MODULE ARGS` would run it.

A new interpreter spends about 2.5 s importing torch, its compiler front end (which Adam loads)
and matplotlib, most of what a tiny training run costs. What a script does with its flags and
files does not depend on that, so the tests of it call main() here. How a script starts and stops
(as a module or a file, Ctrl-C, SIGTERM, SIGKILL, a second process on the same run, its log) is
tested in processes of its own: test_entry_points.py, test_resume.py and some of test_failures.py.
What is captured is what Python writes to sys.stdout and sys.stderr: Python's warnings go to
pytest's summary instead, and what C code writes to the descriptors is not seen.
"""

import contextlib
import importlib
import io
import os
import signal
import subprocess
import sys

import torch

from common.task import ROOT

# common.cli.guarded sets these for the script; the test's process gets its own back.
HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def run_main(module: str, *args: object) -> subprocess.CompletedProcess:
    """main() of `module` with sys.argv set to `args`, from the repository root: its exit status and what it printed.

    sys.argv, the working directory and the signal handlers are restored afterwards, and denormal
    floats are kept again, torch's default, which a training run turns off for its process.
    """
    argv = [module, *map(str, args)]
    out, err = io.StringIO(), io.StringIO()
    saved_argv, saved_cwd = sys.argv, os.getcwd()
    handlers = {signum: signal.getsignal(signum) for signum in HANDLED}
    status = 0
    try:
        sys.argv = argv
        os.chdir(ROOT)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                importlib.import_module(module).main()
            except SystemExit as e:  # as the interpreter ends on it
                if isinstance(e.code, int) or e.code is None:
                    status = e.code or 0
                else:
                    print(e.code, file=sys.stderr)
                    status = 1
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
        torch.set_flush_denormal(False)
    return subprocess.CompletedProcess(argv, status, out.getvalue(), err.getvalue())
