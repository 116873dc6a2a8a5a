"""The entry scripts' main(), run in the test's own process as `python -m MODULE ARGS` would run it.

A new interpreter spends about 2.5 s importing torch, its compiler front end (which Adam loads)
and matplotlib, most of what a tiny training run costs. What a script does with its flags and
files does not depend on that, so the tests of it call main() here. How a script starts and stops
(as a module or a file, Ctrl-C, SIGTERM, SIGKILL, a second process on the same run) is tested in
processes of its own: test_entry_points.py, test_resume.py and some of test_failures.py.
"""

import contextlib
import importlib
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# common.cli.guarded sets these for the script; the test's process gets its own back.
HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def run_main(module: str, *args: object, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """main() of `module` with sys.argv set to `args`, from `cwd`: its exit status and what it printed.

    sys.argv, the working directory and the signal handlers are restored afterwards.
    """
    argv = [module, *map(str, args)]
    out, err = io.StringIO(), io.StringIO()
    saved_argv, saved_cwd = sys.argv, os.getcwd()
    handlers = {signum: signal.getsignal(signum) for signum in HANDLED}
    status = 0
    try:
        sys.argv = argv
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            importlib.import_module(module).main()
    except SystemExit as e:
        status = e.code if isinstance(e.code, int) else int(e.code is not None)
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    return subprocess.CompletedProcess(argv, status, out.getvalue(), err.getvalue())
