"""The stage caches: a stage's artifact lives at ``<artifacts_dir>/<stage>/<key>/<stage>.mcap``, where
``key`` (:func:`cache_key`) hashes the stage's config together with its upstream digests;
:func:`cached` returns an existing valid artifact instead of recomputing it unless ``force`` is set.
Validity is :class:`trackrl_core.artifacts.Artifact`'s: a file corrupted anywhere does not open, so a
corrupted cache entry is rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable

from trackrl_core import atomic
from trackrl_core.artifacts import Artifact
from trackrl_core.errors import ArtifactError, ConfigError


def cache_key(*parts: Any) -> str:
    """A short stable hash of JSON-able parts (configs, digests, schema versions)."""
    blob = json.dumps(parts, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def artifacts_dir(cfg) -> str:
    """The stage caches' root folder of a stage config: its ``artifacts_dir`` (conf/paths/default.yaml)."""
    found = cfg.get("artifacts_dir") if hasattr(cfg, "get") else None
    if not found:
        raise ConfigError("config has no artifacts_dir: compose it with the paths group "
                          "(conf/paths/default.yaml) or give artifacts_dir=<folder>")
    return str(found)


def artifact_path(artifacts_dir: str | os.PathLike, stage: str, key: str) -> Path:
    return Path(artifacts_dir).absolute() / stage / key / f"{stage}.mcap"


def cached(stage: str, key: str, artifacts_dir: str | os.PathLike, make: Callable[[Path], Any], *,
           schema_version: int, force: bool = False, log: Callable[[str], None] = print) -> Artifact:
    """The artifact of ``stage`` under ``key``: reused if a valid one exists (and not ``force``),
    otherwise produced by ``make(path)``, which must write it with :class:`ArtifactWriter`."""
    path = artifact_path(artifacts_dir, stage, key)
    if path.exists() and not force:
        try:
            art = Artifact(path, stage=stage, schema_version=schema_version)
            log(f"[trackrl] cache hit: {stage} {key} -> {path}")
            return art
        except ArtifactError as e:
            log(f"[trackrl] cached {stage} artifact unusable, recomputing: {e}")
    atomic.prepare_folder(path.parent, f"{stage} artifact {key}", log)   # writable; dead writers' temp files gone
    make(path)
    art = Artifact(path, stage=stage, schema_version=schema_version)
    log(f"[trackrl] wrote {stage} artifact {key} -> {path}")
    return art
