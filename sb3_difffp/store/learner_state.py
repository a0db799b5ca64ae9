"""
A learner's training state besides its policy, as inert files: what a warm-started best response continues from.

SB3 saves an algorithm's optimizers, its other torch variables (SAC's ``log_ent_coef``) and its replay buffer inside
pickles. Here they are two files, written beside a best response's policy files:

- ``<stem>.state.safetensors``: every tensor (each optimizer's per-parameter state, the variables) and, with the
  replay buffer, the buffer's filled rows, each array under its own name;
- ``<stem>.state.json``: the rest as JSON (each optimizer's ``param_groups``, which state entries it has, the buffer's
  class name, size, position and the arrays' shapes and dtypes).

Reading them imports nothing and unpickles nothing: the digests of both files are checked first (they are recorded
where the files are listed), the JSON holds only numbers, strings, booleans and lists, and every tensor and array
must match the shape and dtype that the receiving learner already has. Class names are compared, never imported.
HER buffers are not stored (their episode bookkeeping is more than arrays).
"""

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from safetensors.numpy import load as load_arrays
from safetensors.numpy import save as save_arrays
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.save_util import recursive_getattr
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_difffp.common.imports import class_path
from sb3_difffp.common.io import (
    MAX_JSON_BYTES,
    DamagedFileError,
    make_folders,
    one_line,
    parse_json,
    quote,
    read_json,
    write_atomically,
)
from sb3_difffp.store.inert import MAX_STATE_BYTES, CheckpointIntegrityError, file_digest, read_verified
from sb3_difffp.store.layout import RECORD_SUFFIX

STATE_FORMAT = "sb3_difffp.LearnerState"
STATE_VERSION = 1
STATE_KEYS = ("state", "state_sha256", "state_arguments", "state_arguments_sha256")
"""How a record lists the two files: names and sha256 digests."""

# The arrays of SB3's replay buffers (and of this package's refined-action store) that make up their content.
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "refined_actions")


def _buffer_arrays(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    """The buffer's content arrays by name (a Dict buffer's observations as ``observations.<key>``), whole."""
    arrays: dict[str, np.ndarray] = {}
    for name in _BUFFER_ARRAYS:
        value = getattr(buffer, name, None)
        if isinstance(value, dict):
            arrays.update({f"{name}.{key}": array for key, array in value.items()})
        elif isinstance(value, np.ndarray):
            arrays[name] = value
    return arrays


def _check_storable(buffer: Any) -> None:
    if isinstance(buffer, HerReplayBuffer) or not isinstance(buffer, (ReplayBuffer, DictReplayBuffer)):
        raise ValueError(
            f"keep_replay_buffer stores a ReplayBuffer or DictReplayBuffer (and this package's refined subclasses) as "
            f"arrays, not a {type(buffer).__name__}."
        )


def save_learner_state(model: BaseAlgorithm, directory: Path, stem: str, replay_buffer: bool) -> dict[str, str]:
    """
    Write ``model``'s optimizers, torch variables and (with ``replay_buffer``) the filled rows of its replay buffer as
    ``<stem>.state.safetensors`` and ``<stem>.state.json`` in ``directory``, each atomically.

    :return: the files' names and digests, under :data:`STATE_KEYS`
    :raises ValueError: for a buffer that is not stored as arrays (HER)
    """
    names, variables = model._get_torch_save_params()
    tensors: dict[str, np.ndarray] = {}
    optimizers: dict[str, Any] = {}
    for name in names:
        if name == "policy":  # the policy's weights are the pool member's own files
            continue
        optimizer = model
        for part in name.split("."):
            optimizer = getattr(optimizer, part)
        state_dict = optimizer.state_dict()  # type: ignore[attr-defined]
        entries = {}
        for index, state in state_dict["state"].items():
            entries[str(index)] = sorted(state)
            for key, value in state.items():
                tensors[f"optimizer/{name}/{index}/{key}"] = th.as_tensor(value).detach().cpu().numpy()
        optimizers[name] = {"param_groups": state_dict["param_groups"], "state": entries}
    for name in variables:
        tensors[f"variable/{name}"] = recursive_getattr(model, name).detach().cpu().numpy()
    buffer_record = None
    if replay_buffer:
        buffer = model.replay_buffer
        _check_storable(buffer)
        rows = buffer.buffer_size if buffer.full else buffer.pos
        arrays = _buffer_arrays(buffer)  # type: ignore[arg-type]
        for key, array in arrays.items():
            tensors[f"buffer/{key}"] = np.ascontiguousarray(array[:rows])
        buffer_record = {
            "class": class_path(type(buffer)),
            "buffer_size": int(buffer.buffer_size),
            "n_envs": int(buffer.n_envs),
            "pos": int(buffer.pos),
            "full": bool(buffer.full),
            "arrays": sorted(arrays),
        }
    arguments = {
        "format": STATE_FORMAT,
        "version": STATE_VERSION,
        "algorithm": class_path(type(model)),
        "optimizers": optimizers,
        "variables": list(variables),
        "replay_buffer": buffer_record,
    }
    # np.array, not np.ascontiguousarray, which makes a 0-d array (Adam's step) 1-d.
    weights = save_arrays({key: np.array(value, order="C") for key, value in tensors.items()})
    document = json.dumps(arguments, sort_keys=True).encode()
    make_folders(directory)
    write_atomically(directory / f"{stem}.state.safetensors", weights)
    write_atomically(directory / f"{stem}.state.json", document)
    return {
        "state": f"{stem}.state.safetensors",
        "state_sha256": file_digest(weights),
        "state_arguments": f"{stem}.state.json",
        "state_arguments_sha256": file_digest(document),
    }


def _read_verified(directory: Path, name: Any, digest: Any, where: str, limit: int) -> bytes:
    """:func:`~sb3_difffp.store.inert.read_verified` of a file that a record names in ``directory``."""
    if not isinstance(name, str) or Path(name).name != name:
        raise CheckpointIntegrityError(f"{where} lists the learner-state file {quote(name)}, not a file name.")
    try:
        return read_verified(directory / name, digest, where, limit)
    except FileNotFoundError as error:  # its message names the file and the record; a state's refusal is this error
        raise CheckpointIntegrityError(f"{error} Restore the run folder, or start the run in another save_dir.") from None


def _read_state(directory: Path, files: dict[str, Any], where: str) -> tuple[bytes, bytes]:
    """The verified bytes of a learner state's two files (its tensors, at most :data:`MAX_STATE_BYTES`, and its JSON)."""
    weights = _read_verified(directory, files.get("state"), files.get("state_sha256"), where, MAX_STATE_BYTES)
    document = _read_verified(
        directory, files.get("state_arguments"), files.get("state_arguments_sha256"), where, MAX_JSON_BYTES
    )
    return weights, document


class _Source:
    """
    The two files of a learner state being loaded, and the record that lists them: every message names the file whose
    content it refuses (``state.json`` for the structure, ``state.safetensors`` for an array), and the record.
    """

    def __init__(self, directory: Path, files: dict[str, Any], record: str):
        self.tensors = directory / files["state"]
        self.arguments = directory / files["state_arguments"]
        self.record = record

    def error(self, path: Path, what: str) -> CheckpointIntegrityError:
        """The refusal of ``path`` (one of the two files) for ``what``, as one line that says what to do."""
        return CheckpointIntegrityError(
            f"{path} {what}: it is a learner state that {self.record} lists. Restore the run folder, or start the run "
            "in another save_dir."
        )


class _Tensors(dict):
    """The arrays of a state's tensors file: a missing one is refused naming that file."""

    def __init__(self, arrays: dict[str, np.ndarray], source: _Source):
        super().__init__(arrays)
        self.source = source

    def __missing__(self, key: str) -> np.ndarray:
        raise self.source.error(self.source.tensors, f"holds no array {quote(key)}, which {self.source.arguments.name} lists")


def _fitting(array: np.ndarray, like: np.ndarray, what: str, source: _Source) -> np.ndarray:
    if array.shape != like.shape or array.dtype != like.dtype:
        raise source.error(
            source.tensors,
            f"does not fit the learner: {what} has shape {array.shape} and dtype {array.dtype}, the learner's "
            f"{like.shape} and {like.dtype} (another architecture or buffer)",
        )
    return array


def load_learner_state(model: BaseAlgorithm, directory: Path, files: dict[str, str], where: str) -> None:
    """
    Give ``model`` the optimizers, variables and (if stored) the replay buffer of the files ``files`` lists (as
    :func:`save_learner_state` returned them), after checking each file's digest, then each value against what
    ``model`` has: the same algorithm class, optimizers with the same parameters, arrays of the same shapes and dtypes.

    Allocates about twice the tensors file's size (its bytes, then its arrays), besides the learner's own arrays.

    :param where: the record that lists the files, for messages (each also names the file it refuses)
    :raises CheckpointIntegrityError: naming the file, for a file that is missing, too large or not the recorded
        bytes, or a state that cannot be decoded or does not fit
    """
    weights, document = _read_state(directory, files, where)
    source = _Source(directory, files, where)  # the names are checked by _read_state
    try:
        arguments = parse_json(document, source.arguments)
    except DamagedFileError as error:  # it names state.json: the bytes are the recorded ones, but not a state's JSON
        raise source.error(source.arguments, f"cannot be decoded ({quote(one_line(error))})") from error
    try:
        tensors = _Tensors(load_arrays(weights), source)
    except Exception as error:  # safetensors' own errors: the bytes are not a state this code wrote
        raise source.error(source.tensors, f"cannot be decoded as safetensors ({quote(one_line(error))})") from error
    if not isinstance(arguments, dict) or arguments.get("format") != STATE_FORMAT or arguments.get("version") != STATE_VERSION:
        raise source.error(source.arguments, f"is not a {STATE_FORMAT} of version {STATE_VERSION}")
    if arguments.get("algorithm") != class_path(type(model)):
        raise source.error(
            source.arguments, f"is the state of {quote(arguments.get('algorithm'))}, not of {class_path(type(model))!r}"
        )
    names, variables = model._get_torch_save_params()
    try:
        _load_optimizers(model, [name for name in names if name != "policy"], arguments["optimizers"], tensors, source)
        if list(arguments["variables"]) != list(variables):
            raise source.error(source.arguments, f"holds the variables {quote(arguments['variables'])}, not {variables}")
        for name in variables:
            variable = recursive_getattr(model, name)
            value = _fitting(tensors[f"variable/{name}"], variable.detach().cpu().numpy(), name, source)
            with th.no_grad():
                variable.copy_(th.as_tensor(value))
        if arguments["replay_buffer"] is not None:
            _load_buffer(model.replay_buffer, arguments["replay_buffer"], tensors, source)  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, MemoryError) as error:
        if isinstance(error, CheckpointIntegrityError):
            raise
        # A missing array is refused by _Tensors: what is left is the structure that state.json holds.
        raise source.error(source.arguments, f"is incomplete or invalid ({quote(one_line(repr(error)))})") from error


def _load_optimizers(
    model: BaseAlgorithm, names: list[str], stored: dict[str, Any], tensors: dict[str, np.ndarray], source: _Source
) -> None:
    if sorted(stored) != sorted(names):
        raise source.error(source.arguments, f"holds the optimizers {quote(sorted(stored))}, not {names}")
    for name in names:
        optimizer = model
        for part in name.split("."):
            optimizer = getattr(optimizer, part)
        own = optimizer.state_dict()  # type: ignore[attr-defined]
        groups = stored[name]["param_groups"]
        if [group["params"] for group in groups] != [group["params"] for group in own["param_groups"]]:
            raise source.error(source.arguments, f"gives the optimizer {name} other parameter groups than the learner's")
        for group, own_group in zip(groups, own["param_groups"], strict=True):
            for key, value in group.items():
                if not isinstance(value, (int, float, bool, str, list, type(None))):
                    raise source.error(source.arguments, f"gives the optimizer {name} {key}={quote(value)}")
                if isinstance(own_group.get(key), tuple):
                    group[key] = tuple(value)  # JSON has no tuples (Adam's betas)
        parameters = [p for group in optimizer.param_groups for p in group["params"]]  # type: ignore[attr-defined]
        state = {}
        for index, keys in stored[name]["state"].items():
            parameter = parameters[int(index)]
            entry = {}
            for key in keys:
                value = tensors[f"optimizer/{name}/{index}/{key}"]
                like = parameter.detach().cpu().numpy() if value.ndim else value  # "step" is a scalar
                entry[key] = th.as_tensor(_fitting(value, like, f"{name} state {index}/{key}", source))
            state[int(index)] = entry
        optimizer.load_state_dict({"state": state, "param_groups": groups})  # type: ignore[attr-defined]


def _load_buffer(buffer: ReplayBuffer, stored: dict[str, Any], tensors: dict[str, np.ndarray], source: _Source) -> None:
    _check_storable(buffer)
    expected = {"class": class_path(type(buffer)), "buffer_size": int(buffer.buffer_size), "n_envs": int(buffer.n_envs)}
    found = {key: stored.get(key) for key in expected}
    if found != expected:
        raise source.error(source.arguments, f"records the replay buffer {quote(found)}, the learner's {expected}")
    pos, full = stored["pos"], stored["full"]
    if not (isinstance(pos, int) and 0 <= pos < buffer.buffer_size and isinstance(full, bool)):
        raise source.error(source.arguments, f"records the replay buffer's position {quote(pos)} (full: {quote(full)})")
    arrays = _buffer_arrays(buffer)
    if sorted(stored["arrays"]) != sorted(arrays):
        raise source.error(
            source.arguments, f"records the replay buffer's arrays {quote(stored['arrays'])}, not {sorted(arrays)}"
        )
    rows = buffer.buffer_size if full else pos
    for key, array in arrays.items():
        array[:rows] = _fitting(tensors[f"buffer/{key}"], array[:rows], f"the buffer's {key}", source)
    buffer.pos, buffer.full = pos, full


# -- the state a run keeps for its next warm start ------------------------------------------------------------------

KEPT_STATE_FORMAT = "sb3_difffp.KeptLearnerState"
KEPT_STATE_RECORD = "state.record.json"


def keep_learner_state(source: Path, files: dict[str, str], target: Path, iteration: int, param_hash: str) -> None:
    """
    Copy a staged learner state (its files as ``files`` lists them, in ``source``) to ``target`` as ``state.safetensors``
    and ``state.json``, then write ``state.record.json``: their digests, and the pool member they belong to (its
    iteration and parameter hash). Each file is verified before it is copied and written atomically, the record last;
    doing it again gives the same files.

    :raises CheckpointIntegrityError: if a staged file is not the bytes ``files`` records
    """
    # The staged record beside the files (<stem>.record.json), which every message names with the file it refuses.
    name = files.get("state")
    stem = name[: -len(".state.safetensors")] if isinstance(name, str) and name.endswith(".state.safetensors") else None
    where = str(source / f"{stem}{RECORD_SUFFIX}") if stem else f"the staged record of iteration {iteration}"
    weights, document = _read_state(source, files, where)
    make_folders(target)
    write_atomically(target / "state.safetensors", weights)
    write_atomically(target / "state.json", document)
    record = {
        "format": KEPT_STATE_FORMAT,
        "version": STATE_VERSION,
        "iteration": int(iteration),
        "param_hash": param_hash,
        "state": "state.safetensors",
        "state_sha256": files["state_sha256"],
        "state_arguments": "state.json",
        "state_arguments_sha256": files["state_arguments_sha256"],
    }
    write_atomically(target / KEPT_STATE_RECORD, json.dumps(record, indent=2).encode())


def kept_learner_state(target: Path, iteration: int, param_hash: str) -> dict[str, str]:
    """
    The files (names and digests) of the learner state kept in ``target`` for the pool member of ``iteration`` with
    ``param_hash``, from its record (the files themselves are verified when they are loaded).

    :raises CheckpointIntegrityError: if there is no record, or it is another member's
    """
    path = target / KEPT_STATE_RECORD
    try:
        record = read_json(path)
    except FileNotFoundError:
        raise CheckpointIntegrityError(
            f"{path} is missing: a warm start continues the learner state of the previous best response (iteration "
            f"{iteration}), which this run keeps there. Restore the folder, or start the run in another save_dir."
        ) from None
    except (OSError, DamagedFileError) as error:
        raise CheckpointIntegrityError(f"{path} cannot be read ({error}).") from error
    valid = isinstance(record, dict) and record.get("format") == KEPT_STATE_FORMAT and record.get("version") == STATE_VERSION
    if not valid or (record.get("iteration"), record.get("param_hash")) != (iteration, param_hash):
        found = (record.get("iteration"), record.get("param_hash")) if isinstance(record, dict) else record
        raise CheckpointIntegrityError(
            f"{path} is not the learner state of the pool member of iteration {iteration} ({param_hash[:12]}...): it "
            f"records {found!r}."
        )
    missing = [key for key in STATE_KEYS if not isinstance(record.get(key), str)]
    if missing:
        raise CheckpointIntegrityError(f"{path} lists no file name for {missing}: it is damaged. Restore the folder.")
    return {key: record[key] for key in STATE_KEYS}
