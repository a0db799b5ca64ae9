"""A player's distilled average strategies on disk: one policy per iteration, as inert files with a record.

With ``average="distilled"`` (:mod:`~sb3_difffp.fictitious_play.distillation`) each player's average strategy after
iteration k is also one policy, kept in ``distilled/<player>/`` of the run folder as a pool keeps its members
(:mod:`~sb3_difffp.store.policy_files`)::

    iteration_<k>.safetensors    the policy's tensors
    iteration_<k>.json           what rebuilds it (allowlisted classes only)
    iteration_<k>.record.json    written last: both files' sha256, the policy's parameter hash, and what the policy
                                 was fitted to (the members of both pools, by parameter hash, and the settings)

Each file is written to a temporary name and renamed (:func:`~sb3_difffp.common.io.write_atomically`), the record
last, so a policy without its record was never completed and is fitted again; a policy is read only through its
record, each file's digest checked before it is decoded, the parameters checked after.
"""

from pathlib import Path
from typing import Any

from sb3_difffp.common.io import DamagedFileError, make_folders, read_json, write_json_atomically
from sb3_difffp.store.inert import CheckpointIntegrityError, is_digest
from sb3_difffp.store.layout import RECORD_SUFFIX
from sb3_difffp.store.manifest import parameter_hash
from sb3_difffp.store.policy_files import StoredPolicy

DISTILLED_FORMAT = "sb3_difffp.DistilledAverage"
DISTILLED_VERSION = 1
_FILE_KEYS = ("weights", "weights_sha256", "arguments", "arguments_sha256")


def distilled_stem(iteration: int) -> str:
    """The name of the files of the distilled average after ``iteration`` iterations, without suffix."""
    return f"iteration_{int(iteration):04d}"


def distilled_record_path(directory: Path, iteration: int) -> Path:
    """The record of the distilled average after ``iteration`` iterations in a player's ``directory``."""
    return Path(directory) / (distilled_stem(iteration) + RECORD_SUFFIX)


def save_distilled(directory: Path, iteration: int, policy: StoredPolicy, fitted_to: dict[str, Any]) -> str:
    """
    Write the distilled average after ``iteration`` iterations: its two files, then its record.

    :param fitted_to: JSON data that names what the policy was fitted to; a read that expects other data refuses it
    :return: the policy's parameter hash
    """
    directory = Path(directory)
    make_folders(directory)
    files = policy.save(directory, distilled_stem(iteration))
    param_hash = parameter_hash(policy)
    record = {
        "format": DISTILLED_FORMAT,
        "version": DISTILLED_VERSION,
        "iteration": int(iteration),
        "param_hash": param_hash,
        "fitted_to": fitted_to,
        **files,
    }
    write_json_atomically(distilled_record_path(directory, iteration), record)
    return param_hash


def read_distilled_record(directory: Path, iteration: int) -> dict[str, Any] | None:
    """
    The record of the distilled average after ``iteration`` iterations, None if there is none (not fitted yet).

    :raises CheckpointIntegrityError: if the record is not a record of this format and iteration
    """
    path = distilled_record_path(directory, iteration)
    try:
        record = read_json(path)  # a FIFO or a folder in its place is refused, not taken for a missing record
    except FileNotFoundError:
        return None
    except DamagedFileError as error:
        raise CheckpointIntegrityError(f"The distilled record {error}") from error
    stem = distilled_stem(iteration)
    valid = isinstance(record, dict) and record.get("format") == DISTILLED_FORMAT
    valid = valid and record.get("version") == DISTILLED_VERSION and record.get("iteration") == int(iteration)
    valid = valid and is_digest(record.get("param_hash")) and all(isinstance(record.get(key), str) for key in _FILE_KEYS)
    if not valid:
        raise CheckpointIntegrityError(
            f"{path} is not a {DISTILLED_FORMAT} record of version {DISTILLED_VERSION} for iteration {iteration}."
        )
    if record["weights"] != stem + ".safetensors" or record["arguments"] != stem + ".json":
        listed = f"{record['weights']!r} and {record['arguments']!r}"
        raise CheckpointIntegrityError(f"{path} lists the files {listed}, not its own.")
    return record


def load_distilled(
    directory: Path, iteration: int, trusted: frozenset[str] | bool = frozenset(), fitted_to: dict[str, Any] | None = None
) -> StoredPolicy:
    """
    The distilled average after ``iteration`` iterations, rebuilt from its verified files.

    :param trusted: class names to accept besides the allowlists (or True: any)
    :param fitted_to: where given, the record must say the policy was fitted to exactly this
    :raises FileNotFoundError: if there is no record, or a file it lists is missing
    :raises CheckpointIntegrityError: if the record is not this policy's, a digest does not match, the policy was
        fitted to something else, or its parameters are not the recorded ones
    """
    record = read_distilled_record(directory, iteration)
    path = distilled_record_path(directory, iteration)
    if record is None:
        raise FileNotFoundError(f"No distilled average after iteration {iteration}: {path} is missing.")
    if fitted_to is not None and record.get("fitted_to") != fitted_to:
        raise CheckpointIntegrityError(f"{path} was fitted to other pools or settings than this run's.")
    policy = StoredPolicy.load(Path(directory), {key: record[key] for key in _FILE_KEYS}, str(path), trusted)
    if parameter_hash(policy) != record["param_hash"]:
        weights = Path(directory) / record["weights"]
        raise CheckpointIntegrityError(f"The distilled average of {path}, {weights}, does not hold the recorded parameters.")
    return policy


def distilled_iterations(directory: Path) -> list[int]:
    """The iterations whose distilled average has a record in a player's ``directory``, in order."""
    found = []
    for path in Path(directory).glob("iteration_*" + RECORD_SUFFIX):
        number = path.name[len("iteration_") : -len(RECORD_SUFFIX)]
        if number.isdigit():
            found.append(int(number))
    return sorted(found)
