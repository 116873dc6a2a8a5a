"""Command lines from dataclasses, and one-line errors instead of tracebacks."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import signal
import sys
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

from tqdm import tqdm

C = TypeVar("C")


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints the whole usage before the error
        fail(message, self.prog)


def fail(message: str, prog: str | None = None) -> None:
    """Print `prog: error: message` on one line to stderr and exit with status 2."""
    prog = prog or sys.argv[0]
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def parse_config(cls: type[C], description: str, argv: list[str] | None = None, prog: str | None = None) -> C:
    """Build `cls` from the command line: every field is a flag showing its help and default.

    A field's type is its default's; a field whose metadata has positional=True is a positional
    argument (positional="optional": one that may be left out, at its default); "choices"
    restricts its values; "presets" ({value: {field: value}}) makes a field a preset, whose value
    sets the fields it names that the command line leaves out and `cls` has (two presets that set one of them
    apart end the program). Bad values, including those that `cls.__post_init__` rejects with
    ValueError, end the program with one line on stderr and exit code 2. So do settings that the
    command line sets away from their defaults where, under the other settings, they would change
    nothing (the dataclass's `ineffective_settings()`, if it has one:
    {field: why}); a default that has no effect stays silent.
    """
    parser = _OneLineParser(prog=prog, description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    groups = _flag_groups(cls, parser)
    for f in dataclasses.fields(cls):
        meta, group = f.metadata, groups[f.name]
        kwargs: dict[str, Any] = {"help": meta.get("help", "")}
        if meta.get("positional"):
            optional = {"nargs": "?", "default": f.default} if meta["positional"] == "optional" else {}
            group.add_argument(f.name, type=type(f.default), **optional, **kwargs)
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(f.default, bool):
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default, **kwargs)
        else:
            choices = meta.get("choices")
            group.add_argument(flag, type=type(f.default), default=f.default, choices=choices, **kwargs)
    args, given = vars(parser.parse_args(argv)), _given(parser, argv)
    set_by: dict[str, str] = {}  # a setting a preset set -> that preset, as flag and value
    for f in dataclasses.fields(cls):
        preset = f"{_flag(f.name)} {args[f.name]}"
        for name, value in f.metadata.get("presets", {}).get(args[f.name], {}).items():
            if name in given or name not in args:  # a config that borrows the preset's flag may lack the field
                continue
            if name in set_by and args[name] != value:
                fail(f"{set_by[name]} and {preset} set {_flag(name)} apart: give it", parser.prog)
            args[name], set_by[name] = value, preset
    try:
        cfg = cls(**args)
    except ValueError as e:
        fail(str(e), parser.prog)
    ineffective = getattr(cfg, "ineffective_settings", dict)()
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for name in given:
        if name in ineffective and args[name] != defaults[name]:
            fail(f"{_flag(name)} {ineffective[name]}", parser.prog)
    return cfg


def _given(parser: argparse.ArgumentParser, argv: list[str] | None) -> set[str]:
    """The fields that the command line sets itself, whatever their value, rather than leaving at their defaults."""
    actions = [a for a in parser._actions if a.dest != "help"]
    defaults = [a.default for a in actions]
    for action in actions:
        action.default = argparse.SUPPRESS
    try:
        return set(vars(parser.parse_args(argv)))
    finally:
        for action, default in zip(actions, defaults, strict=True):
            action.default = default


def declared_by(cls: type, name: str) -> type:
    """The dataclass among `cls` and its bases that first declared the field `name` (a subclass may redeclare it)."""
    return next(c for c in reversed(cls.__mro__) if name in vars(c).get("__annotations__", {}))


def _flag_groups(cls: type, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """Where --help lists each field: in the group of the class that declared it first (declared_by).

    A group is titled by its class's docstring, up to the first ";". The groups follow the classes
    from `cls` to its bases, so that a task's script shows its own settings, then the DAgger run's,
    then the collection schemes'. A class alone is no group.
    """
    declared = {f.name: declared_by(cls, f.name) for f in dataclasses.fields(cls)}
    classes = [c for c in cls.__mro__ if c in declared.values()]
    if len(classes) == 1:
        return dict.fromkeys(declared, parser)
    titles = {c: c.__doc__.strip().splitlines()[0].split(";")[0].rstrip(".") for c in classes}
    groups = {c: parser.add_argument_group(titles[c]) for c in classes}
    return {name: groups[c] for name, c in declared.items()}


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP: the run stops as it does on Ctrl-C."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _stop(signum: int, frame: Any) -> None:
    """Stop the program, once: a second signal while it winds down (a runner's and a person's) is ignored,
    so that it cannot interrupt the clean-up with a traceback."""
    for other in STOP_SIGNALS:
        signal.signal(other, signal.SIG_IGN)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Stopped(signal.Signals(signum).name)


def quiet_interrupt(module: str) -> None:
    """In an entry script run as the program (`module` is its __name__), let Ctrl-C end it quietly until
    `guarded` takes over: its imports take seconds, and a traceback from inside them helps nobody."""
    if module == "__main__":
        signal.signal(signal.SIGINT, signal.SIG_DFL)


def guarded(main: Callable[[], None], errors: tuple[type[BaseException], ...], prog: str | None = None) -> None:
    """Run `main`; an expected error becomes one line on stderr, `prog: error: ...`, and exit code 2.

    Ctrl-C, SIGTERM and SIGHUP stop it the same way, with one line. An OSError names its file.
    """
    for signum in STOP_SIGNALS:
        signal.signal(signum, _stop)
    try:
        main()
    except Stopped as e:
        fail(f"stopped by {e}", prog)
    except KeyboardInterrupt:
        fail("interrupted", prog)
    except OSError as e:
        if OSError not in errors:
            raise
        fail(describe_os_error(e), prog)
    except errors as e:
        fail(str(e), prog)


def describe_os_error(e: OSError) -> str:
    """`path: reason`, the way a shell reports a failed file operation."""
    if e.filename is None:
        return e.strerror or str(e)
    return f"{e.filename}: {e.strerror or e}"


def as_flags(settings: dict[str, Any]) -> str:
    """Settings as the command line gives them: --name value, or --name / --no-name for a boolean."""
    flags = []
    for name, value in settings.items():
        if isinstance(value, bool):
            flags.append(_flag(name) if value else "--no-" + _flag(name)[2:])
        else:
            flags.append(f"{_flag(name)} {value}")
    return " ".join(flags)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def run_script(
    config: type[C],
    description: str,
    prog: str,
    body: Callable[[C], object],
    errors: tuple[type[BaseException], ...],
) -> None:
    """A whole entry script: parse `config` from the command line, run `body` on it, each expected error one line.

    Args:
        config: the script's Config dataclass.
        description: its --help line.
        prog: its name in messages.
        body: what it does with the parsed Config.
        errors: the exceptions that end it with one line and exit code 2 (see guarded).
    """
    guarded(lambda: body(parse_config(config, description, prog=prog)), errors, prog)


def check_minimum(cfg: Any, minimum: float, *names: str) -> None:
    """Raise ValueError naming the flag when one of the fields `names` of `cfg` is below `minimum`."""
    for name in names:
        if getattr(cfg, name) < minimum:
            raise ValueError(f"{_flag(name)} must be >= {minimum}, got {getattr(cfg, name)}")


def check_range(cfg: Any, low: float, high: float, *names: str) -> None:
    """Raise ValueError naming the flag when one of the fields `names` of `cfg` is outside [low, high]."""
    for name in names:
        if not low <= getattr(cfg, name) <= high:
            raise ValueError(f"{_flag(name)} must be in [{low:g}, {high:g}], got {getattr(cfg, name)}")


def check_names(
    flag: str,
    value: str,
    *,
    choices: Iterable[str] | None = None,
    check: Callable[[str], object] | None = None,
    allow_empty: bool = False,
) -> None:
    """Raise ValueError naming `flag` unless `value` is a comma-separated list of distinct names.

    Args:
        flag: the flag, for the message.
        value: what the command line gave, e.g. "bc,dagger_blend".
        choices: the names allowed, if they are known in advance.
        check: called on each name (a Python identifier); its ValueError is reported under `flag`.
        allow_empty: whether "" (nothing named: the command's default) is allowed.
    """
    if not value and allow_empty:
        return
    names = value.split(",")
    if not all(names):
        raise ValueError(f"{flag} must be names separated by single commas, got {value!r}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"{flag} names {', '.join(repeated)} more than once")
    for name in names:
        if choices is not None and name not in choices:
            raise ValueError(f"{flag}: {name!r} is none of {', '.join(choices)}")
        if not name.isidentifier():
            raise ValueError(f"{flag}: {name!r} is not a name (letters, digits and _, not starting with a digit)")
        if check is not None:
            try:
                check(name)
            except ValueError as e:
                raise ValueError(f"{flag}: {e}") from None


def check_finite(cfg: Any) -> None:
    """Raise ValueError naming the flag when a float field of dataclass `cfg` is NaN or infinite."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{_flag(f.name)} must be a finite number, got {value}")


SEED_LIMIT = 2**32  # seeds are below this: numpy and torch take them, and seed * 1_000_003 + i still fits torch


def show_log(verbose: bool, packages: Iterable[str]) -> None:
    """With --verbose, print the debug log of these packages to stderr (not that of matplotlib, PIL and the like)."""
    if not verbose:
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    for name in packages:
        logger = logging.getLogger(name)
        logger.setLevel(logging.DEBUG)
        logger.addHandler(handler)


def check_choices(cfg: Any) -> None:
    """Raise ValueError naming the flag when a field of dataclass `cfg` with "choices" holds another value.

    argparse checks them on the command line; this catches a Config built in code.
    """
    for f in dataclasses.fields(cfg):
        choices = f.metadata.get("choices")
        if choices is not None and getattr(cfg, f.name) not in choices:
            raise ValueError(
                f"{_flag(f.name)} must be one of {', '.join(map(str, choices))}, got {getattr(cfg, f.name)!r}"
            )


def progress_bar(iterable: Iterable[Any], enabled: bool = True, **kwargs: Any) -> Iterable[Any]:
    """A tqdm bar on stderr, drawn only when stderr is a terminal: redirected to a file, every redraw would stay."""
    if not (enabled and sys.stderr.isatty()):
        return iterable
    return tqdm(iterable, **kwargs)


def arg(default: Any, help: str, **metadata: Any) -> Any:
    """A Config field that becomes a command-line flag; metadata may set choices, positional=True, or added=
    the value the setting had when it was added, where its default has changed since (common/identity.py)."""
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


def new_default(parent: type, name: str, default: Any, **added: Any) -> Any:
    """Field `name` of dataclass `parent`, with its help and choices, under a new default; `added=` as for arg."""
    return dataclasses.field(default=default, metadata={**parent.__dataclass_fields__[name].metadata, **added})
