"""A run's identity: which settings tell one run apart from another, and whether a saved run is this one.

Two runs are the same run when their data and weights come out the same. A run's identity is the
digest of its settings that do so, which every shard it writes carries and its manifest records;
resuming compares both the identity and the saved config. Left out of it: the settings a resume
may change (they alter neither data nor weights), the run's folders (a run moved as a whole is
the same run), the presets (--recipe: the settings they set count for themselves), and each
setting at its baseline.

The one rule: a setting is left out while it holds its baseline, the value it was added with.
A setting's baseline is the default it is declared with (common.cli.arg, or new_default for a
task's own default of a shared setting), so adding a setting whose default behaves as the code
did before changes no run's identity. When a default changes later, the declaration keeps the
old value as the baseline (`arg(new, ..., added=old)`): the runs of the new default then get an
identity and a cache folder of their own, and the runs saved before keep theirs.
tests/test_identity.py holds every task's baselines and fails when one moves.

Code that changes what an env renders or an expert labels is no setting and changes no identity;
such a change is recorded in CHANGELOG.md, and a run saved before it is started anew.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from common.cli import declared_by
from common.dataset import digest

# Settings a resumed run may change: they alter neither the data nor the weights.
RESUME_MAY_CHANGE = ("iterations", "resume", "overwrite", "device", "verbose", "num_envs", "tensorboard", "fps")
# Where the run is, not what it is: a run moved as a whole is the same run.
PATH_SETTINGS = ("models_dir", "data_dir")
# Presets (--recipe) only set other settings, which count for themselves.
PRESET_SETTINGS = ("recipe",)
NOT_IDENTIFYING = RESUME_MAY_CHANGE + PATH_SETTINGS + PRESET_SETTINGS


def identifying_settings(cfg: Any) -> dict[str, Any]:
    """The settings of a run's config (a DaggerConfig) away from their baselines (the module's rule).

    Settings a resume may change, and the run's folders, are left out. A demonstrations shard
    (--demos) counts by its content: its SHA-256 stands for its path.
    """
    base = baselines(type(cfg))
    kept = {k: v for k, v in asdict(cfg).items() if k not in NOT_IDENTIFYING and v != base[k]}
    if kept.get("demos"):
        kept["demos"] = demos_digest(cfg.demos)
    return kept


def demos_digest(demos: str) -> str:
    """What stands for --demos in the identity: a shard's file digest, a Minari dataset's decoded arrays' digest
    (its files' bytes vary from one writing to the next)."""
    if Path(demos).is_file():
        return "sha256:" + digest(Path(demos).read_bytes())
    from common.minari_io import decoded_digest, read_dataset  # Minari is an optional extra

    return "minari-sha256:" + decoded_digest(read_dataset(demos), demos)


def baselines(config: type) -> dict[str, Any]:
    """Each setting of the Config class `config` and its baseline: the value it was added with."""
    return {f.name: f.metadata.get("added", f.default) for f in fields(config)}


def run_identity(cfg: Any) -> str:
    """The digest of the settings that a run's data and weights depend on, whatever its length and place.

    The task is not in it: the manifest, every checkpoint and every shard name their task apart.
    """
    return hashlib.sha256(json.dumps(identifying_settings(cfg), sort_keys=True).encode()).hexdigest()


def differing_setting(saved: dict[str, Any], cfg: Any) -> str | None:
    """The first setting of `cfg` that a saved run's config holds with another value, or None.

    A setting the saved config lacks, added since, is taken at the default it was added with
    (added_default). The identity leaves defaults out, so a run saved before a default changed has
    the identity of a run with the new default: its config, which holds every setting, tells them
    apart. --demos counts by content, in the identity, not by its path.
    """
    for name, value in asdict(cfg).items():
        if name in NOT_IDENTIFYING:
            continue
        used = saved.get(name, added_default(type(cfg), name))
        if name == "demos":  # whether there are any here; which ones, the identity compares
            used, value = bool(used), bool(value)
        if used != value:
            return name
    return None


def added_default(config: type, name: str) -> Any:
    """A setting's baseline in the Config class that declares it: the value a run saved before it existed had.

    A task's Config may give an inherited setting another default (franka_pick's gate), which a run
    saved before the setting was added did not have.
    """
    declared = declared_by(config, name).__dataclass_fields__[name]
    return declared.metadata.get("added", declared.default)


def same_run(manifest: dict[str, Any], cfg: Any) -> bool:
    """Whether a saved run (its manifest) is the run of `cfg`, whatever its length and place."""
    return manifest["run_id"] == run_identity(cfg) and differing_setting(manifest["config"], cfg) is None
