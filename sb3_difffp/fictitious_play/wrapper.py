"""A game of n >= 2 players as a single-agent Gymnasium environment: the learner's view, with the others inside.

Fictitious play trains each best response against the other players' average strategies (Algorithm 1, line 4).
:class:`FPOpponentWrapper` puts those opponents inside the environment (one per other seat: in a two-player game the
one opponent), so any SB3 off-policy algorithm (SAC, TD3,
DiffusionQL, QSM) learns a best response without knowing that it plays a game: the game and the opponent's
average strategy are its environment, the learner is SB3's own:

- the opponent (a :class:`~sb3_difffp.fictitious_play.pool.CheckpointPool`, a
  :class:`~sb3_difffp.fictitious_play.mixture.MixturePolicy`, an SB3 model, or any object with SB3's
  ``predict``, all taken as a MixturePolicy by :func:`as_opponent`) plays ONE member PER EPISODE (or, with
  ``opponent_sampling="step"``, one member per step, drawn again before each of its actions), drawn with
  probability equal to its mixture weight from the wrapper's ``np_random``; its own sampling is seeded from
  ``np_random`` too, with torch's global RNG left untouched, so the environment is deterministic given its seed
  (gymnasium's step-determinism check, run by SB3's ``check_env``, fails otherwise);
- terminal transitions are reported as terminal (``terminated``), truncations as truncations, so the learner's
  critic stops bootstrapping where the game ends;
- ``info["opponent_id"]`` names the member played this episode (with ``"step"``: at this step); in a game of more
  than two players it is the first other player's, and ``info["opponent_ids"]`` names every other player's.

In a game of n players every other seat is filled from its own player's average: each draws its member per episode
(or per step) independently, with its own weights, in player order, so that the profile the learner meets is the
product of the others' mixtures (the learner's opponent ``pi^-i`` of Eq. 3). A two-player game draws exactly as it
always has: one opponent, one draw.

Drawing per episode plays the average strategy as a behaviour strategy of the mixture (Eq. 2's sampling); drawing
per step mixes the members' actions state by state instead, which is another strategy in a sequential game (the
paper's public code draws that way).

:class:`FPOpponentVecEnv` runs n such environments and batches the opponent's inference across them: at each
step the rows are grouped by the member they drew, and each member runs one forward pass for its rows, instead
of one forward pass per environment.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_difffp.common.validation import is_bounded
from sb3_difffp.fictitious_play.evaluation import finite_rewards
from sb3_difffp.fictitious_play.mixture import MixturePolicy
from sb3_difffp.fictitious_play.pool import CheckpointPool
from sb3_difffp.fictitious_play.seeding import draw_seed, game_seed
from sb3_difffp.fictitious_play.sharing import as_rows, check_parameter_sharing, from_rows, shared_slots

OPPONENT_SAMPLINGS = ("episode", "step")
"""When the opponent draws the member it plays: at each episode's start (the default) or before each of its actions."""


def check_opponent_sampling(opponent_sampling: Any) -> str:
    """Refuse an opponent sampling other than those of :data:`OPPONENT_SAMPLINGS`, naming them."""
    if opponent_sampling not in OPPONENT_SAMPLINGS:
        raise ValueError(
            f"Unknown opponent_sampling {opponent_sampling!r}: choose one of {', '.join(map(repr, OPPONENT_SAMPLINGS))}."
        )
    return opponent_sampling


def as_opponent(opponent: Any) -> MixturePolicy:
    """
    The average strategy an opponent plays: a CheckpointPool's current mixture, a MixturePolicy as it is, or one
    policy with ``predict`` as the pure strategy of weight 1.
    """
    if isinstance(opponent, CheckpointPool):
        opponent = opponent.mixture()
    if not callable(getattr(opponent, "predict", None)):
        raise TypeError(
            f"The opponent must be a CheckpointPool, a MixturePolicy, an SB3 model or any object with SB3's "
            f"predict(observation, state, episode_start, deterministic), got {type(opponent).__name__}."
        )
    return MixturePolicy.of(opponent)


def check_game_env(env: ParallelEnv, learner: str) -> list[str]:
    """
    Refuse what the protocol does not cover (at least two players, Box spaces, bounded actions); return the other
    players' agent names, in player order.

    :param env: a PettingZoo ParallelEnv
    :param learner: the agent the wrapped environment is for
    """
    agents = list(getattr(env, "possible_agents", []))
    if len(agents) < 2 or len(set(agents)) != len(agents):
        raise ValueError(
            f"FPOpponentWrapper needs a ParallelEnv of two or more distinct possible_agents, got {len(agents)}: {agents}. "
            "For teams, expose each team as one agent with a joint observation and action."
        )
    if learner not in agents:
        names = " and ".join(", ".join(map(repr, agents)).rsplit(", ", 1))
        raise ValueError(f"Unknown learner {learner!r}: this environment's players are {names}.")
    for agent in agents:
        for kind, space in (("observation", env.observation_space(agent)), ("action", env.action_space(agent))):
            if not isinstance(space, spaces.Box):
                raise ValueError(
                    f"Player {agent!r} has a {type(space).__name__} {kind} space: the two-player protocol needs Box spaces."
                )
        action_space = env.action_space(agent)
        if not is_bounded(action_space):
            raise ValueError(
                f"Player {agent!r} has an unbounded action space {action_space}: the learners sample actions in a "
                "bounded box; give the game finite action bounds (gymnasium's RescaleAction does it for an env)."
            )
    check_parameter_sharing(env)
    return [agent for agent in agents if agent != learner]


def check_two_player_env(env: ParallelEnv, learner: str) -> str:
    """:func:`check_game_env` for a game of exactly two players; return the opponent's agent name."""
    agents = list(getattr(env, "possible_agents", []))
    if len(agents) != 2:
        raise ValueError(
            f"This needs a two-player ParallelEnv (exactly two possible_agents), got {len(agents)}: {agents}. "
            "For teams, expose each team as one agent with a joint observation and action."
        )
    (opponent,) = check_game_env(env, learner)
    return opponent


def as_opponents(opponent: Any, others: list[str]) -> dict[str, MixturePolicy]:
    """
    Each other player's average strategy (:func:`as_opponent`): ``opponent`` is one opponent (a two-player game) or a
    mapping from each other player to its own (any number of players).
    """
    if isinstance(opponent, Mapping):
        if set(opponent) != set(others):
            raise ValueError(f"The opponents name the players {sorted(opponent)}; give one for each of {others}.")
        return {agent: as_opponent(opponent[agent]) for agent in others}
    if len(others) != 1:
        raise ValueError(
            f"A game of {len(others) + 1} players needs one opponent for each other player: give a dict over {others}."
        )
    return {others[0]: as_opponent(opponent)}


class FPOpponentWrapper(gym.Env):
    """
    The single-agent environment of ``learner`` in a ParallelEnv of n >= 2 players, every other seat played by its
    player's opponent.

    :param env: a PettingZoo ParallelEnv with Box spaces
    :param learner: the learner's agent name (one of ``env.possible_agents``)
    :param opponent: in a two-player game, a CheckpointPool, a MixturePolicy, an SB3 model, or any object with SB3's
        ``predict``; in any game, a dict from each other player to one of those. Each is queried only through
        ``predict``, in its own action space
    :param deterministic_opponent: passed to the opponents' ``predict``
    :param opponent_sampling: ``"episode"`` (one member per episode) or ``"step"`` (one drawn before each action)
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        env: ParallelEnv,
        learner: str,
        opponent: Any,
        deterministic_opponent: bool = False,
        opponent_sampling: str = "episode",
    ):
        self.env = env
        self.learner = learner
        self.opponent_agents = check_game_env(env, learner)
        self.opponents = as_opponents(opponent, self.opponent_agents)
        self.deterministic_opponent = deterministic_opponent
        self.opponent_sampling = check_opponent_sampling(opponent_sampling)
        # None: that player is one agent; else the agents of its team that share its policy.
        self.slots = {agent: shared_slots(env, agent) for agent in self.opponent_agents}
        self.observation_space = env.observation_space(learner)
        self.action_space = env.action_space(learner)
        self.render_mode = getattr(env, "render_mode", None)
        self._member_ids = {agent: int(self.opponents[agent].member_ids[0]) for agent in self.opponent_agents}
        self._observations: dict[str, np.ndarray] = {}
        self._pending: dict[str, np.ndarray] = {}
        self._steps = 0  # of the current episode, for the error that names a NaN reward's step

    @property
    def opponent_agent(self) -> str:
        """The first other player (in a two-player game, the opponent)."""
        return self.opponent_agents[0]

    @property
    def opponent(self) -> MixturePolicy:
        """The first other player's average strategy (in a two-player game, the opponent's)."""
        return self.opponents[self.opponent_agent]

    @property
    def opponent_slots(self) -> int | None:
        """The first other player's team size where it shares one policy (None: it is one agent)."""
        return self.slots[self.opponent_agent]

    @property
    def opponent_id(self) -> int:
        """The id of the member the (first) opponent plays in the current episode (with ``"step"``: at this step)."""
        return self._member_ids[self.opponent_agent]

    @property
    def opponent_ids(self) -> dict[str, int]:
        """Every other player's member of the current episode (with ``"step"``: of the current step)."""
        return dict(self._member_ids)

    def member_id(self, agent: str) -> int:
        """The member that other player ``agent`` plays now."""
        return self._member_ids[agent]

    def draw_step_member(self, agent: str | None = None) -> None:
        """With ``opponent_sampling="step"``: draw the member of an opponent's next action (else keep the episode's)."""
        agent = self.opponent_agent if agent is None else agent
        if self.opponent_sampling == "step":
            self._member_ids[agent] = int(self.opponents[agent].draw(1, self.np_random)[0])

    def opponent_observation(self, agent: str | None = None) -> np.ndarray:
        """What an opponent (default: the first) sees now."""
        return self._observations[self.opponent_agent if agent is None else agent]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # The game and the opponents' draws all come from np_random: one seed fixes the whole sequence of episodes.
        self._observations, infos = self.env.reset(seed=game_seed(self.np_random), options=options)
        self._steps = 0
        for agent in self.opponent_agents:
            self._member_ids[agent] = int(self.opponents[agent].draw(1, self.np_random)[0])
        return self._observation(self.learner), self._info(infos)

    def _info(self, infos: dict[str, Any]) -> dict[str, Any]:
        info = dict(infos.get(self.learner, {}))
        info["opponent_id"] = self.opponent_id
        if len(self.opponent_agents) > 1:
            info["opponent_ids"] = self.opponent_ids
        return info

    def set_opponent_action(self, action: np.ndarray, agent: str | None = None) -> None:
        """An opponent's action for the next step, computed outside (batched by :class:`FPOpponentVecEnv`)."""
        self._pending[self.opponent_agent if agent is None else agent] = action

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        actions = {self.learner: np.asarray(action, dtype=self.action_space.dtype)}
        for agent in self.opponent_agents:
            if agent not in self.env.agents:
                continue
            if agent not in self._pending:
                self.draw_step_member(agent)
                # A team sharing one policy acts from its agents' rows, all with the member of the episode.
                observation = as_rows(self.opponent_observation(agent)[None], self.slots[agent])
                seed = draw_seed(self.np_random)
                member = self._member_ids[agent]
                action = self.opponents[agent].predict_member(member, observation, seed, self.deterministic_opponent)
                actions[agent] = from_rows(action, 1, self.slots[agent])[0]
            else:
                actions[agent] = self._pending[agent]
        self._pending = {}
        self._observations, rewards, terminations, truncations, infos = self.env.step(actions)
        self._steps += 1
        finite_rewards(rewards, self._steps)
        info = self._info(infos)
        terminated = bool(terminations.get(self.learner, False))
        truncated = bool(truncations.get(self.learner, False)) and not terminated
        if self.learner not in self.env.agents and not (terminated or truncated):
            terminated = True  # the learner left the game without a flag: the episode is over for it
        return self._observation(self.learner), float(rewards.get(self.learner, 0.0)), terminated, truncated, info

    def _observation(self, agent: str) -> np.ndarray:
        space = self.observation_space if agent == self.learner else self.env.observation_space(agent)
        observation = self._observations.get(agent)
        if observation is None:  # the agent has left: PettingZoo returns no observation for it
            return np.zeros(space.shape, dtype=space.dtype)
        return np.asarray(observation, dtype=space.dtype)

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


class FPOpponentVecEnv(DummyVecEnv):
    """
    n copies of a game for one learner, with the opponents' inference batched across them.

    Each copy is an :class:`FPOpponentWrapper` (wrapped in SB3's ``Monitor`` unless ``monitor=False``) that draws
    its members once per episode. At each step, for each other player in turn, the rows that play the same member go
    through one ``predict`` call, seeded from the first of those rows' ``np_random``; everything else is SB3's
    ``DummyVecEnv`` (auto-reset, ``terminal_observation``, seeding by ``seed()``).

    :param env_fns: functions that each build one ParallelEnv
    :param learner: the learner's agent name
    :param opponent: as for :class:`FPOpponentWrapper`, shared by every copy
    :param deterministic_opponent: passed to the opponent's ``predict``
    :param monitor: wrap each copy in SB3's ``Monitor`` (episode returns for the logger)
    :param opponent_sampling: ``"episode"`` or ``"step"``, as for :class:`FPOpponentWrapper`
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], ParallelEnv]],
        learner: str,
        opponent: Any,
        deterministic_opponent: bool = False,
        monitor: bool = True,
        opponent_sampling: str = "episode",
    ):
        # One strategy object per other player, shared by every copy (built once from the first copy's players).
        first = FPOpponentWrapper(env_fns[0](), learner, opponent, deterministic_opponent, opponent_sampling)
        self.opponents = first.opponents
        shared: Any = self.opponents if isinstance(opponent, Mapping) else first.opponent
        self.fp_envs = [first] + [
            FPOpponentWrapper(make(), learner, shared, deterministic_opponent, opponent_sampling) for make in env_fns[1:]
        ]
        # DummyVecEnv refuses a repeated env instance, but each copy here is a new wrapper: check the games themselves.
        if len({id(env.env) for env in self.fp_envs}) != len(self.fp_envs):
            raise ValueError(
                "env_fns returned the same ParallelEnv instance more than once, so the copies would share one game. "
                "Pass functions that build a new game at every call, e.g. [hide_and_seek] * n_envs, "
                "not [lambda: game] * n_envs."
            )
        self.deterministic_opponent = deterministic_opponent
        envs = [Monitor(env) if monitor else env for env in self.fp_envs]
        super().__init__([lambda env=env: env for env in envs])

    @property
    def opponent(self) -> MixturePolicy:
        """The first other player's average strategy (in a two-player game, the opponent's)."""
        return self.opponents[self.fp_envs[0].opponent_agent]

    def step_wait(self) -> Any:
        self.compute_opponent_actions()
        return super().step_wait()

    def compute_opponent_actions(self) -> None:
        """
        The opponents' actions of the next step in every copy where they still play, for each other player in turn
        batched by member, handed to each copy (:meth:`FPOpponentWrapper.set_opponent_action`); with
        ``opponent_sampling="step"``, each copy first draws that player's member of this step.
        """
        for agent in self.fp_envs[0].opponent_agents:
            self._compute_actions_of(agent)

    def _compute_actions_of(self, agent: str) -> None:
        live = [i for i, env in enumerate(self.fp_envs) if agent in env.env.agents]
        for i in live:
            self.fp_envs[i].draw_step_member(agent)
        if live:
            observations = np.stack([self.fp_envs[i].opponent_observation(agent) for i in live])
            members = np.array([self.fp_envs[i].member_id(agent) for i in live])
            groups = [np.flatnonzero(members == member) for member in np.unique(members)]
            seeds = [draw_seed(self.fp_envs[live[rows[0]]].np_random) for rows in groups]
            slots = self.fp_envs[0].slots[agent]
            batches = [as_rows(observations[rows], slots) for rows in groups]
            # One call for all the members (stacked where they are diffusion policies of one kind).
            outputs = self.opponents[agent].predict_members(
                [members[rows[0]] for rows in groups], batches, seeds, self.deterministic_opponent
            )
            for rows, actions in zip(groups, outputs):
                for row, action in zip(rows, from_rows(actions, len(rows), slots)):
                    self.fp_envs[live[row]].set_opponent_action(action, agent)
