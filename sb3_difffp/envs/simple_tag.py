"""
MPE simple_tag as a two-player game: a team of pursuers that share one policy against one evader.

Built on mpe2's simple_tag (``simple_tag_v4`` of mpe2 1.2, ``simple_tag_v3`` before it: the same world, rewards and
time limit) with continuous actions. ``K`` slow pursuers (mpe2's adversaries: radius 0.075, top speed 1.0,
acceleration 3) chase one fast evader (mpe2's good agent: radius 0.05, top speed 1.3, acceleration 4) on the plane
among ``n_obstacles`` fixed round obstacles (radius 0.2) that block everyone. Fictitious play needs exactly two
players, so the pursuers form one player whose K agents share one policy, each acting from its own observation
(``parameter_sharing = {"pursuers": K}``, vectorised through SuperSuit as a learner:
:mod:`~sb3_difffp.fictitious_play.sharing`); the evader is the other player.
"""

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_difffp.common.validation import is_int
from sb3_difffp.envs.common import StepResult, as_env_action, check_positive_int
from sb3_difffp.envs.mpe_adversary import ACTION_MODES, RAW_ACTION_DIM, RENDER_MODES

MAX_ENTITIES = 16
"""The most pursuers, and the most obstacles, a world holds (mpe2's simple_tag has 3 and 2)."""

PURSUERS, EVADER = "pursuers", "evader"
TAG_REWARD = 10.0  # mpe2's reward to each pursuer, and penalty to the evader, per pursuer touching the evader


def raw_actions(actions: np.ndarray) -> np.ndarray:
    """Force intents along x and y in [-1, 1], one row per agent, in mpe2's 5-value layout [no-op, -x, +x, -y, +y]."""
    x, y = actions[:, 0], actions[:, 1]
    zeros = np.zeros_like(x)
    return np.stack([zeros, np.maximum(-x, 0), np.maximum(x, 0), np.maximum(-y, 0), np.maximum(y, 0)], axis=1)


class SimpleTagEnv(ParallelEnv):
    """
    Two players on mpe2's simple_tag: ``"pursuers"`` (``K`` agents, one policy shared among them) and ``"evader"``.

    **Observations** (float32; mpe2's own: positions of others relative to the observer, with ``L = n_obstacles``).
    Pursuer ``k`` (mpe2's ``adversary_k``) sees ``d = 6 + 2L + 2K`` values: its velocity (2) and position (2), the L
    obstacles (2 each), the other agents (2 each: the other pursuers in order, then the evader), and the evader's
    velocity (2); 16 at K = 3, L = 2. ``"pursuers"`` observes a Box of shape ``(K, d)``, row k pursuer k's
    observation. The evader sees ``4 + 2L + 2K`` values (14 at K = 3, L = 2): its velocity and position, the
    obstacles, the pursuers; not their velocities.

    **Actions.** ``action_mode="xy"`` (default): 2 values per agent in [-1, 1], the force along x and y, so
    ``"pursuers"`` acts in Box(-1, 1, (K, 2)), row k pursuer k's action, and ``"evader"`` in Box(-1, 1, (2,)).
    ``action_mode="raw"``: mpe2's 5 values per agent in [0, 1] (``[no-op, left, right, down, up]``, the force is
    ``(right - left, up - down)``): Box(0, 1, (K, 5)) and Box(0, 1, (5,)). Both give the same force for the same intent.

    **Rewards**, mpe2's, per step: each pursuer touching the evader (their bodies overlap) pays the pursuers
    ``TAG_REWARD`` = 10, counted once for the team (mpe2 gives every pursuer the same reward), and costs the evader as
    much; the evader also pays mpe2's boundary penalty for straying from the centre, 0 inside ``|x| < 0.9`` then
    rising to 10 a coordinate (mpe2's ``bound``: ``10 (|x| - 0.9)`` up to 1, then ``min(exp(2|x| - 2), 10)``), which
    nobody receives. So the game is **general-sum** (``zero_sum = False``): the two rewards sum to minus the evader's
    boundary penalty, which the pursuers do not gain; the payoff-based rules solve its general-sum meta-game.

    **Episodes** last ``max_cycles`` steps (mpe2's 25 by default: the world has no terminal state), reported as a
    truncation. The last step's info of each player holds ``"outcome"`` from its side: the pursuers win if a pursuer
    touched the evader in any step (``reason="tag"``), the evader if none did (``"escape"``); ``"tags"`` counts the
    steps in which a pursuer touched it. Tournaments count these wins; fictitious play's weights use the rewards.

    :param n_pursuers: K, the pursuers sharing one policy (>= 1; mpe2's default 3)
    :param n_obstacles: the obstacles (>= 0; mpe2's default 2)
    :param max_cycles: the steps of an episode (>= 1)
    :param action_mode: ``"xy"`` or ``"raw"`` (see above)
    :param render_mode: ``None`` or ``"rgb_array"``
    """

    zero_sum = False  # the evader's boundary penalty goes to nobody: the rewards sum to minus it, not to a constant
    metadata: dict[str, Any] = {  # noqa: RUF012
        "name": "simple_tag_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_pursuers: int = 3,
        n_obstacles: int = 2,
        max_cycles: int = 25,
        action_mode: str = "xy",
        render_mode: str | None = None,
    ):
        # mpe2 steps every pair of entities: a world of hundreds takes seconds to build and a step far longer.
        check_positive_int("n_pursuers", n_pursuers, at_most=MAX_ENTITIES)
        check_positive_int("max_cycles", max_cycles)
        if not is_int(n_obstacles, 0) or n_obstacles > MAX_ENTITIES:
            raise ValueError(f"n_obstacles must be an integer >= 0 and <= {MAX_ENTITIES}, got {n_obstacles!r}.")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"Unknown action_mode {action_mode!r}: choose one of {', '.join(map(repr, ACTION_MODES))}.")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"Unknown render_mode {render_mode!r}: choose None or {', '.join(map(repr, RENDER_MODES))}.")
        try:
            from mpe2 import simple_tag_v4 as simple_tag
        except ImportError:
            try:  # mpe2 before 1.2 names it v3
                from mpe2 import simple_tag_v3 as simple_tag  # type: ignore[no-redef]
            except ImportError as error:  # an optional dependency: the games extra
                raise ImportError("SimpleTagEnv needs mpe2: pip install 'sb3-difffp[games]'.") from error

        self.K = int(n_pursuers)
        self.n_obstacles = int(n_obstacles)
        self.max_cycles = int(max_cycles)
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.parameter_sharing = {PURSUERS: self.K}
        self._env = simple_tag.parallel_env(
            num_good=1,
            num_adversaries=self.K,
            num_obstacles=self.n_obstacles,
            max_cycles=self.max_cycles + 1,
            continuous_actions=True,
            render_mode=render_mode,
        )
        self._scenario = self._env.unwrapped.scenario
        self._world = self._env.unwrapped.world
        self._pursuer_agents = [f"adversary_{k}" for k in range(self.K)]
        self._evader_agent = "agent_0"

        self.possible_agents = [PURSUERS, EVADER]
        self.agents: list[str] = []
        per_agent = 2 if action_mode == "xy" else RAW_ACTION_DIM
        low = -1.0 if action_mode == "xy" else 0.0
        # One space object per agent, returned as is by the space methods: PettingZoo requires the same object.
        self.observation_spaces = {
            PURSUERS: spaces.Box(-np.inf, np.inf, shape=(self.K, 6 + 2 * self.n_obstacles + 2 * self.K), dtype=np.float32),
            EVADER: spaces.Box(-np.inf, np.inf, shape=(4 + 2 * self.n_obstacles + 2 * self.K,), dtype=np.float32),
        }
        self.action_spaces = {
            PURSUERS: spaces.Box(low, 1.0, shape=(self.K, per_agent), dtype=np.float32),
            EVADER: spaces.Box(low, 1.0, shape=(per_agent,), dtype=np.float32),
        }
        self._steps = 0
        self._tags = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        # mpe2 truncates at its own max_cycles: one step more than ours, so that the episode's end is decided here (set
        # at every reset, as PettingZoo's API test changes max_cycles on the environment).
        self._env.unwrapped.max_cycles = self.max_cycles + 1
        observations, _ = self._env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._steps = self._tags = 0
        return self._observations(observations), {PURSUERS: {}, EVADER: {}}

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        if not self.agents:
            raise RuntimeError("The episode is over: call reset() before step().")
        if set(actions) != set(self.possible_agents):
            raise ValueError(f"step() needs one action for each of {self.possible_agents}, got actions for {sorted(actions)}.")
        pursuers = self._raw(self._check_action(actions[PURSUERS], PURSUERS))
        mpe_actions = {agent: pursuers[k] for k, agent in enumerate(self._pursuer_agents)}
        mpe_actions[self._evader_agent] = self._raw(self._check_action(actions[EVADER], EVADER))[0]
        observations, mpe_rewards, _, _, _ = self._env.step(mpe_actions)
        self._steps += 1
        evader = self._world.agents[self.K]
        self._tags += any(self._scenario.is_collision(evader, pursuer) for pursuer in self._world.agents[: self.K])

        truncated = self._steps >= self.max_cycles
        infos: dict[str, dict[str, Any]] = {PURSUERS: {}, EVADER: {}}
        if truncated:
            won = self._tags > 0
            reason = "tag" if won else "escape"
            infos = {
                PURSUERS: {"outcome": "win" if won else "loss", "reason": reason, "tags": self._tags},
                EVADER: {"outcome": "loss" if won else "win", "reason": reason, "tags": self._tags},
            }
            self.agents = []
        # Every pursuer gets the same reward from mpe2: the team counts it once.
        rewards = {PURSUERS: float(mpe_rewards[self._pursuer_agents[0]]), EVADER: float(mpe_rewards[self._evader_agent])}
        return (
            self._observations(observations),
            rewards,
            dict.fromkeys(self.possible_agents, False),
            dict.fromkeys(self.possible_agents, truncated),
            infos,
        )

    def _observations(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        pursuers = np.stack([observations[agent] for agent in self._pursuer_agents]).astype(np.float32)
        return {PURSUERS: pursuers, EVADER: np.asarray(observations[self._evader_agent], dtype=np.float32)}

    def _check_action(self, action: Any, agent: str) -> np.ndarray:
        space = self.action_spaces[agent]
        size = int(np.prod(space.shape))
        expected = f"{size} values (action_mode={self.action_mode!r}, action space {space})"
        flat = as_env_action(action, agent, size, expected, space.low.reshape(-1), space.high.reshape(-1), dtype=np.float32)
        return flat.reshape(-1, space.shape[-1])

    def _raw(self, actions: np.ndarray) -> np.ndarray:
        """Rows of agents' actions in mpe2's 5-value layout."""
        return actions if self.action_mode == "raw" else raw_actions(actions).astype(np.float32)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self._env.render()

    def close(self) -> None:
        self._env.close()


def parallel_env(**kwargs: Any) -> SimpleTagEnv:
    """The environment, PettingZoo's way: ``simple_tag_v0.parallel_env(n_pursuers=3, action_mode="xy", ...)``."""
    return SimpleTagEnv(**kwargs)
