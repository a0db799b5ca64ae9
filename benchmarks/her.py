"""Goal-conditioned learning with HER: DiffusionQL against SB3's SAC on FetchReach-v4 (gymnasium-robotics), 3 seeds.

Both learners take rl-zoo3's SAC hyperparameters of FetchReach (``MultiInputPolicy``, ``HerReplayBuffer`` with 4
``future`` goals per transition, batch 256, gamma 0.95, learning rate 1e-3, 1000 warm-up steps), without its
observation normalisation (the same for both). Every (learner, seed) is one job: it trains to each checkpoint and
there measures the success rate over ``--eval-episodes`` episodes, with deterministic and with stochastic actions, on
an evaluation env seeded alike for every learner, and writes ``<out>/<learner>__seed<k>.json`` (finished jobs are
skipped: an interrupted study resumes).

    pip install gymnasium-robotics "mujoco<3.4"        # gymnasium-robotics 1.4 does not load its models with mujoco 4
    OMP_NUM_THREADS=1 python benchmarks/her.py run --seeds 0 1 2 --timesteps 20000 --workers 2
    python benchmarks/her.py summary
"""

import json
import time
from pathlib import Path

import gymnasium as gym
import harness
import numpy as np

LOGS = harness.LOGS / "fetchreach"
ENV_ID = "FetchReach-v4"
HYPERPARAMS = {
    "batch_size": 256,
    "gamma": 0.95,
    "learning_rate": 1e-3,
    "learning_starts": 1000,
    "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"},
}
LEARNERS = ("DiffusionQL", "SAC", "DiffusionQL noise=0.1", "DiffusionQL best-of-8", "DiffusionQL one chain")
# Arguments of a learner beside the shared ones: the constant acting noise of the zoo's MuJoCo entries; the
# deterministic action as the best of 8 samples by the critics (the default since 2026-12-16) or as one chain (the
# default before); training is DiffusionQL's own, to the digit, whichever deterministic action it is scored with.
VARIANTS = {
    "DiffusionQL noise=0.1": ("DiffusionQL", {"exploration_noise_std": 0.1}),
    "DiffusionQL best-of-8": ("DiffusionQL", {"policy_kwargs": {"deterministic_candidates": 8}}),
    "DiffusionQL one chain": ("DiffusionQL", {"policy_kwargs": {"deterministic_candidates": 1}}),
}


def make_env(seed: int | None = None) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make(ENV_ID)
    env.reset(seed=seed)
    return env


def make_model(learner: str, seed: int):
    from stable_baselines3 import SAC, HerReplayBuffer

    from sb3_difffp import DiffusionQL

    name, extra = VARIANTS.get(learner, (learner, {}))
    cls = {"DiffusionQL": DiffusionQL, "SAC": SAC}[name]
    kwargs = {**HYPERPARAMS, "replay_buffer_kwargs": dict(HYPERPARAMS["replay_buffer_kwargs"]), **extra}
    return cls("MultiInputPolicy", make_env(seed), replay_buffer_class=HerReplayBuffer, seed=seed, **kwargs)


def success_rate(model, episodes: int, deterministic: bool, seed: int = 10_000) -> float:
    """The share of ``episodes`` evaluation episodes that end at the goal (the episodes' seeds are the same for all)."""
    env = make_env()
    successes = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, info = False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes += bool(info.get("is_success", 0.0))
    env.close()
    return successes / episodes


def run_job(learner: str, seed: int, checkpoints: list[int], episodes: int, out: Path) -> str:
    harness.one_thread()
    path = out / f"{learner.replace(' ', '_').replace('=', '')}__seed{seed}.json"
    if harness.done(path, "finished"):
        return f"{learner} seed {seed}: done already"
    model = make_model(learner, seed)
    record = {"learner": learner, "seed": seed, "env": ENV_ID, "hyperparams": HYPERPARAMS, "evals": {}}
    trained, start = 0, time.perf_counter()
    for checkpoint in checkpoints:
        model.learn(checkpoint - trained, reset_num_timesteps=trained == 0)
        trained = checkpoint
        record["evals"][str(checkpoint)] = {
            "deterministic": success_rate(model, episodes, deterministic=True),
            "stochastic": success_rate(model, episodes, deterministic=False),
            "train_seconds": time.perf_counter() - start,
        }
        harness.write_record(path, record)
        print(f"{learner} seed {seed}: {checkpoint} steps, success {record['evals'][str(checkpoint)]}", flush=True)
    record["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    harness.write_record(path, record)
    return f"{learner} seed {seed}: finished"


def summary(out: Path) -> None:
    rows = [json.loads(path.read_text()) for path in sorted(out.glob("*__seed*.json"))]
    checkpoints = sorted({int(c) for row in rows for c in row["evals"]})
    header = ["learner", "seeds", *(f"{c} steps (det. / stoch.)" for c in checkpoints)]
    print(harness.markdown_row(header))
    print(harness.markdown_rule(len(header)))
    for learner in LEARNERS:
        mine = [row for row in rows if row["learner"] == learner]
        if not mine:
            continue
        cells = []
        for c in checkpoints:
            det = [row["evals"][str(c)]["deterministic"] for row in mine if str(c) in row["evals"]]
            sto = [row["evals"][str(c)]["stochastic"] for row in mine if str(c) in row["evals"]]
            per_seed = ", ".join(f"{v:.2f}" for v in det)
            cells.append(f"{np.mean(det):.2f} / {np.mean(sto):.2f} ({per_seed})" if det else "-")
        print(harness.markdown_row([learner, len(mine), *cells]))


def main() -> None:
    parser = harness.parser(__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run")
    run.add_argument("--learners", nargs="*", default=list(LEARNERS[:2]), choices=list(LEARNERS))
    harness.seeds_argument(run)
    run.add_argument("--timesteps", type=int, default=20_000)
    run.add_argument("--checkpoints", nargs="*", type=int, default=[5_000, 10_000, 20_000])
    run.add_argument("--eval-episodes", type=int, default=20)
    harness.workers_argument(run)
    run.add_argument("--out", type=Path, default=LOGS)
    summarise = commands.add_parser("summary")
    summarise.add_argument("--out", type=Path, default=LOGS)
    args = parser.parse_args()
    if args.command == "summary":
        summary(args.out)
        return
    checkpoints = [c for c in args.checkpoints if c <= args.timesteps] or [args.timesteps]
    jobs = [(learner, seed, checkpoints, args.eval_episodes, args.out) for seed in args.seeds for learner in args.learners]
    for line in harness.run_jobs(run_job, jobs, args.workers):
        print(line, flush=True)


if __name__ == "__main__":
    main()
