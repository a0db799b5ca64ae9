"""Converting the pools of an old run folder (manifest version 1, SB3 zip checkpoints) to the inert format.

A version-1 checkpoint is an SB3 zip, whose ``data`` only unpickling reads: loading one runs whatever its pickle
says. :func:`convert` does load them, with SB3's ``load``, so it must only be run on folders you trust (ones you
made, or got from someone you trust). It checks each model's parameter hash against the old manifest, writes the
policy as inert files (:mod:`~sb3_difffp.fictitious_play.policy_files`), replaces the manifest with a version-2 one
and removes the zips. Files of ``staging/`` without a record, and replay-buffer pickles, are never read by this
version: they are left alone (a resumed run trains the staged best responses again).
"""

import contextlib
import json
import os
from pathlib import Path

from sb3_difffp.common.io import write_atomically
from sb3_difffp.fictitious_play.manifest import (
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MANIFEST_VERSION,
    decode_manifest,
    import_class,
    parameter_hash,
)
from sb3_difffp.fictitious_play.policy_files import CheckpointIntegrityError, StoredPolicy, global_rngs_preserved
from sb3_difffp.fictitious_play.run_directory import RunDirectory


def pool_directories(folder: str | os.PathLike) -> list[Path]:
    """The pool directories under ``folder``: a pool, a run folder (``pools/*``) or an experiment (``seed*/pools/*``)."""
    folder = Path(folder)
    if (folder / MANIFEST_NAME).is_file():
        return [folder]
    return sorted(path.parent for path in folder.glob(f"**/pools/*/{MANIFEST_NAME}"))


def convert_pool(directory: Path) -> bool:
    """
    Rewrite one version-1 pool in the inert format. Returns False for a pool of the current version (left as it is).

    :raises CheckpointIntegrityError: if an old checkpoint does not hold the parameters its manifest recorded
    """
    manifest_path = directory / MANIFEST_NAME
    data = json.loads(manifest_path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"{manifest_path} is not a {MANIFEST_FORMAT} manifest.")
    if data.get("version") == MANIFEST_VERSION:
        return False
    if data.get("version") != 1:
        raise ValueError(f"{manifest_path} has version {data.get('version')!r}: only version 1 is converted.")
    old_files = []
    for record in data["members"]:
        if record.get("kind") != "checkpoint":
            continue
        path = directory / record["path"]
        algorithm_class = import_class(record["algorithm"])
        with global_rngs_preserved():
            model = algorithm_class.load(path, device="cpu")
        if parameter_hash(model) != record["param_hash"]:
            raise CheckpointIntegrityError(
                f"{path} does not hold the parameters recorded in {manifest_path}: it is not converted."
            )
        files = StoredPolicy.of(model).save(directory, Path(record["path"]).stem)
        del record["path"]
        record.update(files)
        old_files.append(path)
    data["version"] = MANIFEST_VERSION
    decode_manifest(data, manifest_path)  # the new manifest is valid before it replaces the old one
    write_atomically(manifest_path, (json.dumps(data, indent=2) + "\n").encode("utf-8"))
    for path in old_files:
        path.unlink()
    return True


def convert(folder: str | os.PathLike) -> list[Path]:
    """
    Convert every version-1 pool under ``folder`` (a pool, a run folder or an experiment folder). Loads the old
    checkpoints with SB3's ``load``, which unpickles them: run it only on folders you trust.

    :return: the pool directories converted
    :raises FileNotFoundError: if ``folder`` holds no pool
    :raises RunFolderInUseError: if a run writes one of the run folders
    """
    directories = pool_directories(folder)
    if not directories:
        raise FileNotFoundError(f"No pool under {folder} (looked for {MANIFEST_NAME} and pools/*/{MANIFEST_NAME}).")
    with contextlib.ExitStack() as locks:  # a run folder's pools are written under its lock (refused while it runs)
        for run in sorted({directory.parent.parent for directory in directories if directory.parent.name == "pools"}):
            locks.enter_context(RunDirectory(run).lock())
        return [directory for directory in directories if convert_pool(directory)]
