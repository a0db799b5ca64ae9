"""
Players whose agents share one policy: a team of K agents that acts from each agent's own observation, with one
set of parameters (parameter sharing, SuperSuit's way), inside the two-player protocol.

A game declares such a player in its ``parameter_sharing`` attribute, ``{player: K}``: that player's observation
space is a Box of shape ``(K, *d)``, one row per agent, and its action space a Box of shape ``(K, *a)``, row i acting
for agent i. Fictitious play then learns, stores and plays ONE policy of the rows' spaces (:func:`policy_spaces`):

- as a learner, each agent is a slot of the learner's vectorised environment (:class:`SharedPolicyVecEnv`): a game
  copy gives K transitions per step, each with the team's reward. A best response's ``br_timesteps`` (and
  ``random_prefill``) still count game steps, as for the other player: its learner takes K times as many transitions
  (SB3's own counters, ``learning_starts`` and ``train_freq``, count transitions);
- as an opponent or in an evaluation, the policy acts for the K rows of the player's observation in one batch, all
  K rows with the member of the episode (one member per team).

A player the attribute does not name is one agent, its spaces as they are (``shared_slots`` None).

**The learner's vectorisation is SuperSuit's.** Each game copy, the opponent inside, is the team's K agents as a
PettingZoo ParallelEnv (:class:`TeamParallelEnv`), which SuperSuit's ``pettingzoo_env_to_vec_env_v1`` turns into a
vector environment of K slots (agent dicts to arrays, the terminal observation of each agent, the reset after the
episode); SuperSuit's ``ConcatVecEnv`` puts the n copies side by side (slot ``i K + k`` is agent k of copy i) and its
``SB3VecEnvWrapper`` gives SB3's VecEnv interface. Where SuperSuit 3.11 does not serve as it is, this module says so
and does that part itself:

- ``concat_vec_envs_v1(env, n, base_class="stable_baselines3")``, which builds that stack, makes its n copies by
  cloudpickling ONE environment: every copy would start from the same random state and hold its own clone of the
  opponent's pool, so the opponent's inference would no longer be batched across the copies (what ``n_envs`` is
  for, :class:`~sb3_difffp.fictitious_play.wrapper.FPOpponentVecEnv`). The same classes are built here from the n
  copies the learner's job made (each a new game, one opponent for all), and the opponent still acts for all of them
  in one batch before each step;
- its SB3 wrapper cannot be seeded (``seed()`` reaches the concatenated environment, which has no ``seed``, so SB3's
  ``Algorithm(..., seed=s)`` fails): :meth:`SharedPolicyVecEnv.seed` keeps SB3's seeds, ``s + i`` for copy i, and
  the next reset passes them to the copies;
- it reports a time limit as the end of the episode, without SB3's ``info["TimeLimit.truncated"]``, so a learner
  would stop bootstrapping at a truncation: :class:`TeamParallelEnv` puts the flag in every agent's info, as SB3's
  DummyVecEnv does;
- after an episode it merges the next episode's reset info into the last step's (the last step's ``opponent_id``
  would name the next episode's member): the slots of a finished copy get the last step's info back, and the reset
  info goes to ``reset_infos``, SB3's way.

Nothing else needs SuperSuit's other options: the K agents of a team are all present until its episode ends (no
``black_death``), and their spaces are one agent's rows (identical, as ``pettingzoo_env_to_vec_env_v1`` needs).
With these, a learner of a team sees what SB3's DummyVecEnv of the copies, one slot per agent, would give it, seed
for seed. An opponent or an evaluation of a team is no vectorisation, only a batch of rows (:func:`as_rows`,
:func:`from_rows`): SuperSuit has nothing for it.
"""

import copy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from supersuit import pettingzoo_env_to_vec_env_v1
from supersuit.vector import ConcatVecEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper


def _sharing(env: ParallelEnv) -> Any:
    return getattr(getattr(env, "unwrapped", env), "parameter_sharing", None) or {}


def shared_slots(env: ParallelEnv, agent: str) -> int | None:
    """The number of agents that ``agent``'s one policy acts for, or None for a player that is one agent."""
    sharing = _sharing(env)
    return int(sharing[agent]) if isinstance(sharing, dict) and agent in sharing else None


def check_parameter_sharing(env: ParallelEnv) -> None:
    """Refuse a ``parameter_sharing`` declaration that names no player of the game, or whose spaces have no rows."""
    sharing = _sharing(env)
    if not isinstance(sharing, dict):
        raise ValueError(f"The game's parameter_sharing must be a dict {{player: number of agents}}, got {sharing!r}.")
    for agent, slots in sharing.items():
        if agent not in env.possible_agents or not isinstance(slots, int) or isinstance(slots, bool) or slots < 1:
            raise ValueError(
                f"The game's parameter_sharing {sharing!r} must map players of {list(env.possible_agents)} to a number "
                "of agents >= 1."
            )
        for kind, space in (("observation", env.observation_space(agent)), ("action", env.action_space(agent))):
            if len(space.shape) < 2 or space.shape[0] != slots:
                raise ValueError(
                    f"Player {agent!r} shares one policy among {slots} agents, so its {kind} space needs one row per "
                    f"agent, shape ({slots}, ...), got {space.shape}."
                )


def row_space(space: spaces.Box) -> spaces.Box:
    """One row of a stacked Box: the space of one agent of a team."""
    return spaces.Box(space.low[0], space.high[0], dtype=space.dtype)  # type: ignore[arg-type]


def policy_spaces(env: ParallelEnv, agent: str) -> tuple[spaces.Box, spaces.Box]:
    """The observation and action spaces of ``agent``'s policy: one agent's rows where the team shares it."""
    observation_space, action_space = env.observation_space(agent), env.action_space(agent)
    if shared_slots(env, agent) is None:
        return observation_space, action_space  # type: ignore[return-value]
    return row_space(observation_space), row_space(action_space)  # type: ignore[arg-type]


def rows_per_observation(slots: int | None) -> int:
    """How many rows of its policy's batch one observation of the player makes: K for a team, 1 for one agent."""
    return 1 if slots is None else slots


def as_rows(observations: np.ndarray, slots: int | None) -> np.ndarray:
    """
    A batch of a player's observations, shape (n, *shape), as the batch its policy acts on: (n K, *d) for a team of
    K agents sharing it, unchanged for one agent.
    """
    return observations if slots is None else observations.reshape(len(observations) * slots, *observations.shape[2:])


def from_rows(actions: np.ndarray, n: int, slots: int | None) -> np.ndarray:
    """The policy's actions for :func:`as_rows`'s batch, back as one action of the player per observation."""
    return actions if slots is None else np.asarray(actions).reshape(n, slots, *np.shape(actions)[1:])


class TeamParallelEnv(ParallelEnv):
    """
    The K agents of a team that shares one policy, as a PettingZoo ParallelEnv: agent ``f"{team}_{k}"`` observes and
    acts in row k of the team's player in ``env``, one copy of the game seen by that player (an
    :class:`~sb3_difffp.fictitious_play.wrapper.FPOpponentWrapper`, the opponent inside, or SB3's Monitor of one).
    Every agent gets the team's reward and ends with the team's episode; its info is the team's, with SB3's
    ``"TimeLimit.truncated"`` (a time limit, not an end of the game, so that a learner bootstraps there).

    :param env: a Gymnasium environment whose observations are of shape ``(K, *d)`` and actions ``(K, *a)``
    :param slots: K, the agents of the team
    :param team: the team's player name, the prefix of its agents' names
    """

    metadata: dict[str, Any] = {"name": "team", "render_modes": []}  # noqa: RUF012
    render_mode = None

    def __init__(self, env: gym.Env, slots: int, team: str):
        self.env = env
        self.possible_agents = [f"{team}_{k}" for k in range(int(slots))]
        self.agents: list[str] = []
        if env.observation_space.shape[:1] != (len(self.possible_agents),):
            raise ValueError(
                f"A team of {slots} agents needs observations with one row per agent, shape ({slots}, ...), got "
                f"{env.observation_space.shape}."
            )
        # One space object for every agent: SuperSuit's conversion needs the agents' spaces equal.
        self._observation_space = row_space(env.observation_space)  # type: ignore[arg-type]
        self._action_space = row_space(env.action_space)  # type: ignore[arg-type]
        self.last_infos: dict[str, dict[str, Any]] = {}  # of the last step, before SuperSuit merges a reset's into them
        self.reset_infos: dict[str, dict[str, Any]] = {}

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        observation, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self.reset_infos = {agent: dict(info) for agent in self.agents}
        return self._rows(observation), {agent: dict(info) for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if set(actions) != set(self.possible_agents):
            raise ValueError(f"step() needs one action for each of {self.possible_agents}, got actions for {sorted(actions)}.")
        observation, reward, terminated, truncated, info = self.env.step(np.stack([actions[a] for a in self.possible_agents]))
        info = {**info, "TimeLimit.truncated": truncated and not terminated}
        # One dict per agent: SuperSuit writes each agent's own terminal observation into its info.
        self.last_infos = {agent: dict(info) for agent in self.possible_agents}
        if terminated or truncated:
            self.agents = []
        flags = dict.fromkeys(self.possible_agents, bool(terminated)), dict.fromkeys(self.possible_agents, bool(truncated))
        return self._rows(observation), dict.fromkeys(self.possible_agents, float(reward)), *flags, self.last_infos

    def _rows(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return dict(zip(self.possible_agents, np.asarray(observation)))

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


class SharedPolicyVecEnv(VecEnvWrapper):
    """
    The learner's view of n game copies whose learner player is a team of K agents sharing one policy: a vectorised
    environment of n K slots, slot ``i K + k`` being agent k of copy i, through SuperSuit
    (:mod:`~sb3_difffp.fictitious_play.sharing` says where SuperSuit serves as it is, and where not). Every slot of a
    copy gets the team's reward, is done when the copy is, and keeps its own row of the terminal observation; Monitor's
    episode record is the team's. Attributes and methods of the copies (``get_attr``, ``env_method``) are the copies'
    own, one per slot.

    :param venv: an :class:`~sb3_difffp.fictitious_play.wrapper.FPOpponentVecEnv` of n copies of the game for the
        learner, observations of shape ``(n, K, *d)``, actions ``(n, K, *a)``: its opponent acts for all copies in one batch
    :param slots: K, the agents of the learner's team
    """

    def __init__(self, venv: VecEnv, slots: int):
        if not callable(getattr(venv, "compute_opponent_actions", None)):
            raise TypeError(
                f"SharedPolicyVecEnv takes the FPOpponentVecEnv of the learner's game copies, got {type(venv).__name__}."
            )
        self.slots = int(slots)
        learner = venv.fp_envs[0].learner  # type: ignore[attr-defined]
        # venv.envs: the copies as the learner sees them (Monitor's, where the job asked for its records).
        self.teams = [TeamParallelEnv(env, self.slots, learner) for env in venv.envs]  # type: ignore[attr-defined]
        self.team_venv = SB3VecEnvWrapper(
            ConcatVecEnv([lambda team=team: pettingzoo_env_to_vec_env_v1(team) for team in self.teams])
        )
        super().__init__(venv, self.team_venv.observation_space, self.team_venv.action_space)
        # One slot per agent: the wrapper is K times as wide as the copies it steps.
        VecEnv.__init__(self, venv.num_envs * self.slots, self.observation_space, self.action_space)
        self._copy_seeds: list[int | None] = [None] * venv.num_envs
        self._copy_options: list[dict[str, Any]] = [{} for _ in range(venv.num_envs)]

    def seed(self, seed: int | None = None) -> list[int | None]:
        """SB3's seeds of the copies, ``seed + i`` for copy i, passed to them at the next reset."""
        self._copy_seeds = list(self.venv.seed(seed))
        return self._copy_seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """SB3's reset options of the copies (one dict for all, or one per copy), passed to them at the next reset."""
        options = {} if options is None else options
        self._copy_options = copy.deepcopy([options] * self.venv.num_envs if isinstance(options, dict) else list(options))

    def _games(self, indices: Any) -> list[int]:
        return sorted({i // self.slots for i in self._get_indices(indices)})

    def reset(self) -> np.ndarray:
        concat = self.team_venv.venv
        results = [
            game.reset(seed=seed, options=options or None)
            for game, seed, options in zip(concat.vec_envs, self._copy_seeds, self._copy_options)
        ]
        # Seeds and options serve one reset, as in SB3's vectorised environments.
        self._copy_seeds, self._copy_options = [None] * len(results), [{} for _ in results]
        self.reset_infos = [info for _, infos in results for info in infos]
        return concat.concat_obs([observations for observations, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        self.team_venv.step_async(np.asarray(actions))

    def step_wait(self) -> Any:
        self.venv.compute_opponent_actions()  # type: ignore[attr-defined]
        observations, rewards, dones, infos = self.team_venv.step_wait()
        for i, team in enumerate(self.teams):
            if dones[i * self.slots]:  # the copy was reset: its slots keep the last step's info
                for k, agent in enumerate(team.possible_agents):
                    infos[i * self.slots + k] = team.last_infos[agent]
                    self.reset_infos[i * self.slots + k] = team.reset_infos[agent]
        return observations, rewards, np.asarray(dones, dtype=bool), infos

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        values = self.venv.get_attr(attr_name, range(self.venv.num_envs))
        return [values[i // self.slots] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        self.venv.set_attr(attr_name, value, self._games(indices))

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        games = self._games(indices)
        results = dict(zip(games, self.venv.env_method(method_name, *method_args, indices=games, **method_kwargs)))
        return [results[i // self.slots] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        wrapped = self.venv.env_is_wrapped(wrapper_class, range(self.venv.num_envs))
        return [wrapped[i // self.slots] for i in self._get_indices(indices)]
