"""Environment steps per second of the learner's env, with the opponent's inference inside: per env or batched.

A best response trains against the other player's average strategy, played inside the environment
(``FPOpponentWrapper``), so every learner step costs an opponent forward pass. ``FPOpponentVecEnv`` groups the
rows of its n envs by the member they drew and runs one forward pass per member. Measured here, side by side and
interleaved over rounds (the machine is shared and noisy), with a DiffusionQL opponent (untrained, 2 x 256 hidden
layers, 5 diffusion steps):

- ``bare env``: the PettingZoo ParallelEnv stepped with fixed actions, no opponent inference (the floor);
- ``wrapper``: one ``FPOpponentWrapper`` (1 env);
- ``per-env``: SB3's ``DummyVecEnv`` of n ``FPOpponentWrapper`` (one opponent forward pass per env per step);
- ``batched``: ``FPOpponentVecEnv`` with n envs (one forward pass per member drawn, per step; the members of a
  mixture of DiffusionQL models in one stacked chain);

against a one-member opponent, against mixtures of distinct DiffusionQL models of equal weights (``--members``: 8 by
default, the envs' number), and against a distilled average (``average="distilled"``): one diffusion policy of the
members' denoiser, with the distilled policy's v-prediction and widened steps. Games:
hide-and-seek (one step per episode, so every step includes a reset) and a 25-step pursuit game, a cheap
stand-in for a multi-step game such as MPE. Both vectorised envs wrap each copy in SB3's ``Monitor``.

    python benchmarks/opponent_inference.py --rounds 5 --seconds 1.0 --out benchmarks/logs/opponent_inference.json
    python benchmarks/opponent_inference.py --rounds 5 --seconds 1.0 --members 8 32 --distilled
"""

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import harness
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_difffp import DiffusionQL
from sb3_difffp.common.imports import class_path
from sb3_difffp.common.uniform import UniformRandomPolicy
from sb3_difffp.diffusion.policies import DiffusionPolicy
from sb3_difffp.envs import hide_and_seek
from sb3_difffp.fictitious_play import FPOpponentVecEnv, FPOpponentWrapper, MixturePolicy
from sb3_difffp.fictitious_play.distillation import DISTILLER, POLICY_DEFAULTS, DistilledAverage
from sb3_difffp.store.policy_files import PolicyArguments, StoredPolicy

DEFAULT_OUT = harness.LOGS / "opponent_inference.json"
LEARNER, OPPONENT = "player_0", "player_1"
SETUPS = ("bare env", "wrapper", "per-env", "batched")
KEYS = {"wrapper": "wrapper_steps_per_s", "per-env": "per_env_steps_per_s", "batched": "batched_steps_per_s"}


class PursuitGame(ParallelEnv):
    """
    Two points on a plane for ``length`` steps (truncated there): player_0 flees, player_1 chases. Each observes both
    positions (4 values) and moves by ``0.1 * action`` (2 values); player_0's reward is the distance, player_1's its
    negative. Cheap numpy dynamics, so the opponent's inference dominates the cost of a step.
    """

    metadata: dict[str, Any] = {"name": "pursuit", "render_modes": []}  # noqa: RUF012

    def __init__(self, length: int = 25):
        self.length = length
        self.possible_agents = [LEARNER, OPPONENT]
        self.agents: list[str] = []
        self._observation_space = spaces.Box(-2.0, 2.0, shape=(4,), dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self.positions = np.zeros((2, 2))
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def _observations(self) -> dict[str, np.ndarray]:
        own_first = self.positions.reshape(-1).astype(np.float32)
        return {LEARNER: own_first, OPPONENT: self.positions[::-1].reshape(-1).astype(np.float32)}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.positions = self._rng.uniform(-1.0, 1.0, size=(2, 2))
        self.t = 0
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        moves = np.stack([np.clip(np.asarray(actions[agent], dtype=np.float64), -1.0, 1.0) for agent in self.possible_agents])
        self.positions = np.clip(self.positions + 0.1 * moves, -2.0, 2.0)
        self.t += 1
        distance = float(np.linalg.norm(self.positions[0] - self.positions[1]))
        done = self.t >= self.length
        agents = self.agents
        if done:
            self.agents = []
        return (
            self._observations(),
            {LEARNER: distance, OPPONENT: -distance},
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, done),
            {agent: {} for agent in agents},
        )


GAMES: dict[str, Callable[[], ParallelEnv]] = {"hide_and_seek": hide_and_seek, "pursuit (25 steps)": PursuitGame}


def diffusion_ql_opponent(make_game: Callable[[], ParallelEnv], seed: int) -> DiffusionQL:
    """An untrained DiffusionQL in the opponent's seat of the game (its spaces), with a distinct seed."""
    game = make_game()
    view = FPOpponentWrapper(game, OPPONENT, UniformRandomPolicy(game.action_space(LEARNER), seed=0))
    return DiffusionQL(
        "MlpPolicy",
        view,
        policy_kwargs=dict(net_arch=[256, 256]),
        n_diffusion_steps=5,
        buffer_size=1,
        seed=seed,
        device="cpu",
    )


def distilled_opponent(member: DiffusionQL) -> DistilledAverage:
    """
    A distilled average of ``member``'s denoiser (layers and steps) with the distilled policy's other defaults:
    v-prediction and ancestral steps widened by ``x0_variances`` (unfitted weights: the cost is what is measured).
    """
    actor = member.policy.actor
    kwargs = {
        **POLICY_DEFAULTS["diffusion"],
        "net_arch": {"pi": list(actor.net_arch), "qf": [16]},
        "n_diffusion_steps": actor.n_diffusion_steps,
    }
    space = member.observation_space, member.action_space
    policy = DiffusionPolicy(*space, lambda _: 1e-3, **kwargs)
    policy.set_x0_variances([[0.5] * int(np.prod(member.action_space.shape))] * actor.n_diffusion_steps)
    arguments = PolicyArguments(class_path(DiffusionPolicy), *space, kwargs, DISTILLER)
    return DistilledAverage(StoredPolicy(policy, arguments), iteration=1, seed=0)


class Runner:
    """One setup, ready to be stepped: ``run(seconds)`` returns the env steps per second it made."""

    def __init__(self, setup: str, make_game: Callable[[], ParallelEnv], opponent: Any, n_envs: int, seed: int = 0):
        self.setup = setup
        if setup == "bare env":
            self.env: Any = make_game()
            agents = self.env.possible_agents
            self.actions = {agent: np.zeros(self.env.action_space(agent).shape, np.float32) for agent in agents}
            self.env.reset(seed=seed)
            self.n_envs = 1
        elif setup == "wrapper":
            self.env = FPOpponentWrapper(make_game(), LEARNER, opponent)
            self.action = np.zeros(self.env.action_space.shape, dtype=np.float32)
            self.env.reset(seed=seed)
            self.n_envs = 1
        else:
            if setup == "per-env":
                wrappers = [lambda: Monitor(FPOpponentWrapper(make_game(), LEARNER, opponent)) for _ in range(n_envs)]
                self.env = DummyVecEnv(wrappers)
            else:
                self.env = FPOpponentVecEnv([make_game] * n_envs, LEARNER, opponent)
            self.action = np.zeros((n_envs, *self.env.action_space.shape), dtype=np.float32)
            self.env.seed(seed)
            self.env.reset()
            self.n_envs = n_envs

    def step(self) -> None:
        if self.setup == "bare env":
            self.env.step(self.actions)
            if not self.env.agents:
                self.env.reset()
        elif self.setup == "wrapper":
            _, _, terminated, truncated, _ = self.env.step(self.action)
            if terminated or truncated:
                self.env.reset()
        else:
            self.env.step(self.action)  # VecEnvs reset finished envs themselves

    def run(self, seconds: float) -> float:
        n_steps = 0
        start = time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds:
            for _ in range(10):
                self.step()
            n_steps += 10 * self.n_envs
        return n_steps / elapsed


def forwards_per_step(make_game: Callable[[], ParallelEnv], opponent: Any, n_envs: int, n_steps: int = 200) -> float:
    """Mean number of opponent forward passes per step of ``FPOpponentVecEnv`` (untimed): ``predict`` calls, and
    stacked chains of several members (one each)."""
    from sb3_difffp.fictitious_play import mixture

    env = FPOpponentVecEnv([make_game] * n_envs, LEARNER, opponent)
    calls = [0]
    stacked = mixture.predict_stacked

    def count_stacked(*args, **kwargs):
        calls[0] += 1
        return stacked(*args, **kwargs)

    mixture.predict_stacked = count_stacked
    for policy in env.opponent.policies:
        predict = policy.predict

        def spy(*args, predict=predict, **kwargs):
            calls[0] += 1
            return predict(*args, **kwargs)

        policy.predict = spy
    env.seed(1)
    env.reset()
    action = np.zeros((n_envs, *env.action_space.shape), dtype=np.float32)
    for _ in range(n_steps):
        env.step(action)
    for policy in env.opponent.policies:
        del policy.predict  # back to the class's method
    mixture.predict_stacked = stacked
    return calls[0] / n_steps


def main() -> None:
    parser = harness.parser(__doc__)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds; medians over rounds are reported")
    parser.add_argument("--seconds", type=float, default=1.0, help="time stepped per setup per round")
    parser.add_argument("--n-envs", type=int, default=8, help="envs of the vectorised setups, and members of the mixture")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--games", nargs="*", default=list(GAMES), choices=list(GAMES))
    parser.add_argument("--members", nargs="+", type=int, default=None, help="mixture sizes (default: --n-envs)")
    parser.add_argument("--distilled", action="store_true", help="also a distilled average of the members' denoiser")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    harness.one_thread(args.threads)

    runners: dict[tuple[str, str, str], Runner] = {}
    forwards: dict[tuple[str, str], float] = {}
    for game_name in args.games:
        make_game = GAMES[game_name]
        sizes = args.members or [args.n_envs]
        models = [diffusion_ql_opponent(make_game, seed) for seed in range(max(sizes))]
        opponents: dict[str, Any] = {"1 member": models[0]}
        for size in sizes:
            opponents[f"{size}-member mixture"] = MixturePolicy(models[:size], np.ones(size))
        if args.distilled:
            opponents["distilled average"] = distilled_opponent(models[0])
        runners[(game_name, "-", "bare env")] = Runner("bare env", make_game, None, args.n_envs)
        for opponent_name, opponent in opponents.items():
            for setup in SETUPS[1:]:
                runners[(game_name, opponent_name, setup)] = Runner(setup, make_game, opponent, args.n_envs)
            forwards[(game_name, opponent_name)] = forwards_per_step(make_game, opponent, args.n_envs)

    for runner in runners.values():  # warm-up
        runner.run(0.05)
    raw: dict[tuple[str, str, str], list[float]] = {key: [] for key in runners}
    for _ in range(args.rounds):
        for key, runner in runners.items():
            raw[key].append(runner.run(args.seconds))

    summary = []
    header = (
        f"| game | opponent | bare env | wrapper (1 env) | per-env ({args.n_envs} envs) | batched ({args.n_envs} envs) "
        "| batched / per-env | forwards / step (batched) |"
    )
    lines = [header, harness.markdown_rule(8)]
    for game_name in args.games:
        bare = statistics.median(raw[(game_name, "-", "bare env")])
        for opponent_name in (key[1] for key in runners if key[0] == game_name and key[2] == "batched"):
            rates = {setup: raw[(game_name, opponent_name, setup)] for setup in SETUPS[1:]}
            # The ratio is taken within each round, then the median over rounds: both ran under the same load.
            ratio = statistics.median(b / p for b, p in zip(rates["batched"], rates["per-env"]))
            row = {
                "game": game_name,
                "opponent": opponent_name,
                "bare_env_steps_per_s": bare,
                **{KEYS[setup]: statistics.median(r) for setup, r in rates.items()},
                "batched_over_per_env": ratio,
                "forwards_per_step_batched": forwards[(game_name, opponent_name)],
            }
            summary.append(row)
            lines.append(
                f"| {game_name} | {opponent_name} | {bare:,.0f} | {row['wrapper_steps_per_s']:,.0f} "
                f"| {row['per_env_steps_per_s']:,.0f} | {row['batched_steps_per_s']:,.0f} | {ratio:.2f}x "
                f"| {row['forwards_per_step_batched']:.2f} |"
            )
    print("Env steps per second of the learner's env (medians over rounds):\n")
    print("\n".join(lines))

    record = {
        "args": {key: str(value) if isinstance(value, Path) else value for key, value in vars(args).items()},
        "machine": harness.machine(),
        "opponent": "DiffusionQL, untrained, net_arch [256, 256], n_diffusion_steps 5",
        "summary": summary,
        "raw_steps_per_s": {" / ".join(key): values for key, values in raw.items()},
    }
    harness.write_record(args.out, record, newline=True)
    print(f"\nWritten to {args.out}")


if __name__ == "__main__":
    main()
