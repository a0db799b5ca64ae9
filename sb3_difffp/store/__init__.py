"""
The run folder of fictitious play: its layout and lock, the refusal of foreign folders and links, the pools on disk with
their manifests and digests, the payoff table's file, the inert policy files, the learners' kept state, the history, and
the checks a resume makes. It imports only :mod:`sb3_difffp.common` and libraries: it knows no learner, no weighting rule.
"""

from sb3_difffp.store.experiment_directory import ExperimentDirectory
from sb3_difffp.store.folder_guard import ForeignFolderError, RunFolderLinkError
from sb3_difffp.store.inert import CheckpointIntegrityError
from sb3_difffp.store.manifest import ManifestError, PoolMember, parameter_hash
from sb3_difffp.store.payoff_file import PayoffTableError, StoredPayoffs
from sb3_difffp.store.policy_files import StoredPolicy, UntrustedClassError
from sb3_difffp.store.pool import StoredPool
from sb3_difffp.store.run_directory import RunDirectory, RunFolderInUseError

__all__ = [
    "CheckpointIntegrityError",
    "ExperimentDirectory",
    "ForeignFolderError",
    "ManifestError",
    "PayoffTableError",
    "PoolMember",
    "RunDirectory",
    "RunFolderInUseError",
    "RunFolderLinkError",
    "StoredPayoffs",
    "StoredPolicy",
    "StoredPool",
    "UntrustedClassError",
    "parameter_hash",
]
