"""
What a resume checks before it trusts a run folder: ``run.json``, the history and the pools agree with each other
and with the run's settings (docs/design.md, "What a resume checks"). Each check raises a ValueError that names the
file and says what to do; :class:`~sb3_difffp.fictitious_play.trainer.FictitiousPlay` runs them when it opens a
folder.
"""

from typing import Any

from sb3_difffp.common.io import quote
from sb3_difffp.common.validation import is_finite_number
from sb3_difffp.store.fingerprint import differences
from sb3_difffp.store.layout import RECORD_SUFFIX
from sb3_difffp.store.manifest import MANIFEST_NAME
from sb3_difffp.store.pool import StoredPool
from sb3_difffp.store.run_directory import RunDirectory


def check_settings(run_dir: RunDirectory, stored: dict[str, Any], settings: dict[str, Any]) -> None:
    """Refuse a resume whose identity or fingerprint differs from ``run.json``'s, naming each setting."""
    for key, value in settings.items():
        if key != "fingerprint" and stored.get(key) != value:
            raise ValueError(
                f"{run_dir.run_file} was written by a run with {key}={quote(stored.get(key))}, this one has "
                f"{key}={value!r}: resume with the same settings or choose another save_dir."
            )
    fingerprint = stored.get("fingerprint")
    if not isinstance(fingerprint, dict):
        raise ValueError(
            f"{run_dir.run_file} has no fingerprint of the run's settings (a JSON object under 'fingerprint'): the file "
            "was changed after the run wrote it. Restore it, or start the run in another save_dir."
        )
    changed = differences(fingerprint, settings["fingerprint"])
    if changed:
        raise ValueError(
            f"{run_dir.run_file} was written by a run with other settings: {'; '.join(changed)}. Resume with "
            "the same settings (n_iterations may grow), or choose another save_dir."
        )


def check_missing_pool(
    run_dir: RunDirectory, agent: str, history: list[dict[str, Any]], existing: dict[str, StoredPool]
) -> None:
    """A missing manifest is a new run's (killed before it wrote it) only if no iteration was done."""
    done = [f"{run_dir.history_file} records {len(history)} iterations"] if history else []
    done += [
        f"the pool of {other!r} holds {pool.n_best_responses} best responses"
        for other, pool in existing.items()
        if pool.n_best_responses
    ]
    if done:
        raise ValueError(
            f"The pool manifest {run_dir.pool(agent) / MANIFEST_NAME} is missing, but {' and '.join(done)}: the "
            "run folder was changed after the run wrote it. Restore the file, or start the run in another save_dir."
        )


def record_keys(agents: list[str]) -> list[str]:
    """The entries every history record holds (what a resumed run and the analysis read from it)."""
    per_player = ("best_response_return", "average_return", "exploitability")
    return [
        "iteration",
        "br_timesteps",
        *(f"{agent}/{key}{se}" for agent in agents for key in per_player for se in ("", "_se")),
        "exploitability",
        "exploitability_se",
        "seconds",
    ]


def cce_keys(agents: list[str]) -> list[str]:
    """
    The entries of the CCE gap that a record holds all of or none (a run whose rule answers with a joint
    distribution records them; its earlier records, from before they were recorded, may lack them).
    """
    per_player = ("best_response_return", "joint_return", "gap")
    terms = [f"cce/{agent}/{key}{se}" for agent in agents for key in per_player for se in ("", "_se")]
    return [*terms, "cce/gap", "cce/gap_se"]


def check_progress(
    run_dir: RunDirectory,
    agents: list[str],
    rule: str | dict[str, str] | None,
    pools: dict[str, StoredPool],
    history: list[dict[str, Any]],
    update: str = "simultaneous",
) -> None:
    """
    The history's records are iterations 1, 2, ...; every pool holds one best response per iteration of the
    history, in order, with the rule's weights (checked as it was loaded), or one more if the run was killed
    between the pools' update and the history's write: then the iteration's best responses and evaluation are
    staged, and the resume adds them again. With alternating updates the first player's pool takes its member before
    the second player trains: that pool alone may be ahead, with its own best response staged.

    :param rule: the weighting rule's label as the manifests must record it (None: not compared, for a callable
        object without a name, which a manifest records by its repr)
    """
    h = len(history)
    for position, record in enumerate(history):
        if record.get("iteration") != position + 1:
            raise ValueError(
                f"{run_dir.history_file} holds iteration {quote(record.get('iteration'))} as record {position + 1}: "
                "its records must be iterations 1, 2, ... in order. The file was changed after the run wrote it."
            )
        required = record_keys(agents) + (cce_keys(agents) if any(key.startswith("cce/") for key in record) else [])
        missing = [key for key in required if key not in record]
        if missing:
            raise ValueError(
                f"{run_dir.history_file} has no {', '.join(map(repr, missing))} in iteration {position + 1}: every record "
                "holds the iteration, its br_timesteps and seconds, the exploitability and each player's returns and "
                "exploitability (with standard errors), and one with a CCE gap all its terms. The file was changed after "
                "the run wrote it."
            )
        for key, value in record.items():
            if not (is_finite_number(value) and isinstance(key, str)):
                raise ValueError(
                    f"{run_dir.history_file} holds {quote(key)}: {quote(value)} in iteration {position + 1}: every value of a "
                    "record is a finite number. The file was changed after the run wrote it."
                )
    for pool in pools.values():
        if rule is not None and pool.rule != rule:
            raise ValueError(
                f"The pool manifest {pool.manifest_path} has the weighting {quote(pool.rule)}, this run {rule!r}: resume "
                "with the same settings or choose another save_dir."
            )
        iterations = pool.iterations
        if iterations != list(range(len(iterations))):
            raise ValueError(
                f"The pool manifest {pool.manifest_path} lists the iterations {quote(iterations)}, not 0, 1, 2, ...: a member "
                "was removed or renumbered after the run wrote it."
            )
        if pool.n_best_responses not in (h, h + 1):
            raise ValueError(
                f"The pool manifest {pool.manifest_path} holds {pool.n_best_responses} best responses, but "
                f"{run_dir.history_file} records {h} completed iterations (a pool holds as many, or one more "
                "for a run killed before it recorded the iteration): one of the files was changed or replaced."
            )
        if pool.n_best_responses == h + 1:
            second_ahead = pools[agents[1]].n_best_responses == h + 1
            if update == "alternating" and not second_ahead:
                staged = [run_dir.staged(h, agents[0], RECORD_SUFFIX)]
            else:
                staged = [run_dir.staged(h, name, RECORD_SUFFIX) for name in agents]
                staged.append(run_dir.staged_evaluation(h))
            missing = [str(path) for path in staged if not path.is_file()]
            if missing:
                raise ValueError(
                    f"The pool manifest {pool.manifest_path} holds iteration {h + 1}, which {run_dir.history_file} "
                    f"does not record, and its staged files are missing ({', '.join(missing)}): the iteration cannot "
                    "be completed as the run did it. The run folder was changed after the run wrote it."
                )
