"""
A learner's whole training state kept at each checkpoint, so that a killed job resumes to the bit: the policy's
tensors, the optimizers, the variables and the replay buffer as inert, digest-checked files (the package's learner
state), and every stretch of training between checkpoints started from a boundary that a resumed job reproduces (the
generators reseeded from the seed and the step, the training env reset). The price is one episode cut short per
checkpoint, as a time limit would cut it (its last transition still bootstraps).

A job (``benchmarks/learning.py``'s) trains a stretch after :func:`start_stretch`, then :func:`save_state`, writes its
record with the entry returned, then :func:`drop_older_states`; a resumed one first calls :func:`load_state`. Like
``harness``, nothing here imports torch or the package when it is imported.
"""

from pathlib import Path
from typing import Any

import harness


def stretch_seed(seed: int, step: int) -> int:
    """The seed of the training stretch of a job of ``seed`` that starts at ``step``: every generator is reseeded from it."""
    return seed * 1_000_003 + step


def start_stretch(model: Any, seed: int, step: int) -> None:
    """
    Put ``model`` at the start of a training stretch as a resumed job would find it: Python's, NumPy's and torch's
    generators, the action space's and the training env's reseeded from :func:`stretch_seed`, and the env reset at the
    next ``learn`` (its open episode ends there, as at a time limit: its last transition was stored as not done).
    """
    model.set_random_seed(stretch_seed(seed, step))
    model._last_obs = None


def save_state(model: Any, directory: Path, step: int) -> dict[str, Any]:
    """
    An off-policy learner's training state at ``step`` as inert files in ``directory`` (the policy's tensors, then the
    optimizers, variables and replay buffer), and what a record keeps of it for :func:`load_state`.
    """
    from safetensors.torch import save

    from sb3_difffp.store.inert import file_digest
    from sb3_difffp.store.learner_state import save_learner_state

    stem = f"step{step}"
    weights = save({key: value.detach().contiguous() for key, value in model.policy.state_dict().items()})
    harness.write_atomically(directory / f"{stem}.policy.safetensors", weights)
    files = save_learner_state(model, directory, stem, replay_buffer=True)
    return {
        "step": step,
        "policy": f"{stem}.policy.safetensors",
        "policy_sha256": file_digest(weights),
        **files,
        "counters": {"num_timesteps": model.num_timesteps, "_n_updates": model._n_updates, "_episode_num": model._episode_num},
    }


def load_state(model: Any, directory: Path, state: dict[str, Any], where: str) -> None:
    """Give ``model`` the training state of :func:`save_state` that ``state`` lists, every file checked against its digest."""
    from safetensors.torch import load

    from sb3_difffp.store.inert import read_verified
    from sb3_difffp.store.learner_state import load_learner_state

    weights = load(read_verified(directory / state["policy"], state["policy_sha256"], where))
    model.policy.load_state_dict(weights, strict=True)
    load_learner_state(model, directory, state, where)
    counters = state["counters"]
    if sorted(counters) != ["_episode_num", "_n_updates", "num_timesteps"] or not all(
        isinstance(value, int) for value in counters.values()
    ):
        raise ValueError(f"{where}: the training state's counters {counters} are not the three integers it keeps.")
    for name, value in counters.items():
        setattr(model, name, value)


def drop_older_states(directory: Path, keep: int) -> None:
    """Remove the files of :func:`save_state` in ``directory`` of every step but ``keep`` (once its record is written)."""
    for path in directory.glob("step*.*"):
        step = path.name.split(".")[0][4:]
        if step.isdigit() and int(step) != keep:
            path.unlink()
