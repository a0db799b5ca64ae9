"""Replay buffers whose samples carry their indices and a second, rewritable store of actions.

DIPO's action-gradient improvement (Yang et al., arXiv 2305.13122) keeps two action stores: the
actions actually taken, from which the critic learns, and refined actions, initialised with the
taken ones, from which the diffusion actor learns. Writing refined actions back needs the rows a
batch came from, which SB3's ``sample()`` does not return. :class:`RefinedActionsMixin` adds both
to any SB3 replay buffer that samples through ``_get_samples``: :class:`DiffusionReplayBuffer`
(over ``ReplayBuffer``), :class:`DiffusionNStepReplayBuffer` (over ``NStepReplayBuffer``) and
:class:`DiffusionDictReplayBuffer` (over ``DictReplayBuffer``, for Dict observations).
:class:`DiffusionHerReplayBuffer` (over ``HerReplayBuffer``) samples its own way: its virtual transitions
are real rows with another goal, refined from that goal but never written back (see its docstring).
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer


class DiffusionReplayBufferSamples(NamedTuple):
    """
    SB3's ``ReplayBufferSamples`` fields (observations are a dict of tensors for Dict observations), plus the refined
    actions of the same rows and where the rows are. ``writable`` marks the rows whose refined action may be written
    back (None: all of them); a HER buffer's virtual rows are not.
    """

    observations: th.Tensor | dict[str, th.Tensor]
    actions: th.Tensor
    next_observations: th.Tensor | dict[str, th.Tensor]
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    refined_actions: th.Tensor
    batch_indices: np.ndarray
    env_indices: np.ndarray
    writable: np.ndarray | None = None


class RefinedActionsMixin:
    """
    Adds a refined-action store and sample indices to an SB3 replay buffer.

    Put it first in the bases, before the SB3 buffer class. ``refined_actions`` has the shape of
    ``actions`` and receives a copy of every action added; only :meth:`set_refined_actions` changes
    it afterwards, and nothing here ever writes ``actions``.
    """

    actions: np.ndarray
    n_envs: int
    pos: int
    action_dim: int

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[call-arg]
        self.refined_actions = np.zeros_like(self.actions)

    def add(self, obs: Any, next_obs: Any, action: np.ndarray, reward: np.ndarray, done: np.ndarray, infos: Any) -> None:
        pos = self.pos  # the parent advances (and wraps) pos
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]
        self.refined_actions[pos] = np.array(action).reshape((self.n_envs, self.action_dim))

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> DiffusionReplayBufferSamples:
        # SB3 draws the env index of each row inside _get_samples, from the global NumPy RNG, as its first draw.
        # Replaying that draw from the saved state recovers exactly the indices it used, without copying its
        # (n-step) sampling code, and leaves the RNG where the parent left it: batches match SAC's for a seed.
        # With one env every index is 0, and the replay is skipped: its four copies of the RNG's state take about
        # 0.2 ms, 3 % of an update of 2 x 64 networks.
        if self.n_envs == 1:
            samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
            return self._with_refined(samples, batch_inds, np.zeros(len(batch_inds), dtype=np.int64))
        rng_state = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)  # type: ignore[misc]
        rng_after = np.random.get_state()
        np.random.set_state(rng_state)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        np.random.set_state(rng_after)
        return self._with_refined(samples, batch_inds, env_indices)

    def _with_refined(
        self, samples: Any, batch_indices: np.ndarray, env_indices: np.ndarray, writable: np.ndarray | None = None
    ) -> DiffusionReplayBufferSamples:
        """SB3's samples of the rows ``(batch_indices, env_indices)``, with their refined actions and indices."""
        return DiffusionReplayBufferSamples(
            observations=samples.observations,
            actions=samples.actions,
            next_observations=samples.next_observations,
            dones=samples.dones,
            rewards=samples.rewards,
            discounts=samples.discounts,
            refined_actions=self.to_torch(self.refined_actions[batch_indices, env_indices]),  # type: ignore[attr-defined]
            batch_indices=batch_indices,
            env_indices=env_indices,
            writable=writable,
        )

    def set_refined_actions(self, batch_indices: np.ndarray, env_indices: np.ndarray, actions: np.ndarray) -> None:
        """
        Write refined actions back into the second store, row by row.

        The assignment goes through the fancy index itself (``a[i, j] = v``): DIPO's released write-back
        assigned into ``a[i][j]``-style copies and so changed nothing.
        """
        self.refined_actions[batch_indices, env_indices] = actions

    def next_refined_actions(self, samples: DiffusionReplayBufferSamples) -> tuple[np.ndarray, np.ndarray]:
        """
        The refined actions stored for the observations the sampled transitions lead to, and where there is one.

        A transition of row ``i`` (env ``j``) leads to ``next_observations``, which row ``i + n`` of the same env
        observed, ``n`` the buffer's ``n_steps`` (1 but for an n-step buffer): that row's refined action is the action
        the policy is being fitted to at ``s'``. There is none where the episode ended within the ``n`` rows (a
        terminal or a truncated ``s'``, never stepped from), where row ``i + n`` is not yet written (or, in a full
        buffer, already overwritten), or where the sample is a relabelled HER row (its goal is not the one the next row
        was refined for).

        :return: ``(actions, found)``: the refined actions, of shape (batch, action_dim), and a boolean mask of the rows
            that have one (``actions`` is arbitrary elsewhere)
        """
        n_steps = int(getattr(self, "n_steps", 1))
        size = self.buffer_size  # type: ignore[attr-defined]
        batch_indices, env_indices = samples.batch_indices, samples.env_indices
        # Rows written after row i, oldest first: i + 1, ..., pos - 1 (modulo the size); row pos is the oldest of a full
        # buffer, or not yet written.
        newer = (self.pos - batch_indices - 1) % size
        found = n_steps <= newer
        steps = (batch_indices[:, None] + np.arange(n_steps)[None, :]) % size
        found &= ~self.dones[steps, env_indices[:, None]].astype(bool).any(axis=1)  # type: ignore[attr-defined]
        if samples.writable is not None:
            found &= samples.writable
        next_rows = (batch_indices + n_steps) % size
        return self.refined_actions[next_rows, env_indices], found

    def write_back(self, samples: DiffusionReplayBufferSamples, actions: np.ndarray) -> None:
        """Write the refined ``actions`` of a batch back into the store, for the rows ``samples.writable`` allows."""
        if samples.writable is None:
            self.set_refined_actions(samples.batch_indices, samples.env_indices, actions)
        else:
            rows = samples.writable
            self.set_refined_actions(samples.batch_indices[rows], samples.env_indices[rows], actions[rows])


class DiffusionReplayBuffer(RefinedActionsMixin, ReplayBuffer):
    """SB3's ``ReplayBuffer`` with refined actions and sample indices (see :class:`RefinedActionsMixin`)."""


class DiffusionNStepReplayBuffer(RefinedActionsMixin, NStepReplayBuffer):
    """SB3's ``NStepReplayBuffer`` (n-step returns) with refined actions and sample indices."""


class DiffusionDictReplayBuffer(RefinedActionsMixin, DictReplayBuffer):
    """SB3's ``DictReplayBuffer`` (Dict observations) with refined actions and sample indices."""


class DiffusionHerReplayBuffer(RefinedActionsMixin, HerReplayBuffer):
    """
    SB3's ``HerReplayBuffer`` with refined actions and sample indices.

    SB3 samples HER batches in its own ``sample()``: real rows first, then virtual ones, a virtual row being a real
    row's transition with a relabelled goal. The rows of each part are recorded as SB3 draws them, so a batch is SB3's
    batch for the same random state. Every row carries the refined action of the real row it came from, and the
    refinement of a virtual row uses its relabelled goal (it is refined from the observations of the batch), but
    only real rows are ``writable``: a virtual row's refinement is for another goal and must not replace the action
    refined for the goal the row was collected with.
    """

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DiffusionReplayBufferSamples:  # type: ignore[override]
        self._sampled_rows: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        samples = super().sample(batch_size, env)
        # SB3 concatenates the real rows, then the virtual ones.
        real_batch, real_env = self._sampled_rows.pop("real")
        virtual_batch, virtual_env = self._sampled_rows.pop("virtual")
        batch_indices = np.concatenate((real_batch, virtual_batch))
        env_indices = np.concatenate((real_env, virtual_env))
        writable = np.zeros(len(batch_indices), dtype=bool)
        writable[: len(real_batch)] = True
        return self._with_refined(samples, batch_indices, env_indices, writable)

    def _get_real_samples(
        self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        self._sampled_rows["real"] = (batch_indices, env_indices)
        return super()._get_real_samples(batch_indices, env_indices, env)

    def _get_virtual_samples(
        self, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        self._sampled_rows["virtual"] = (batch_indices, env_indices)
        return super()._get_virtual_samples(batch_indices, env_indices, env)
