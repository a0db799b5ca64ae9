"""
``python -m sb3_difffp.zoo {train,enjoy} [rl-zoo3 arguments]``: rl-zoo3's own scripts, with DiffusionQL, QSM and
the game ids registered, and this package's hyperparameter files the default of ``train``.
"""

import sys
from collections.abc import Sequence

from sb3_difffp import zoo

USAGE = """usage: python -m sb3_difffp.zoo {train,enjoy} [rl-zoo3 arguments]

commands:
  train   rl-zoo3's train script (rl_zoo3.train), e.g.
            python -m sb3_difffp.zoo train --algo diffusion_ql --env Pendulum-v1
            python -m sb3_difffp.zoo train --algo qsm --env sb3_difffp/Saddle-v0 -optimize --n-trials 10
  enjoy   rl-zoo3's enjoy script (rl_zoo3.enjoy), e.g.
            python -m sb3_difffp.zoo enjoy --algo diffusion_ql --env Pendulum-v1 -f logs

algorithms: diffusion_ql and qsm added to rl-zoo3's own (sac, td3, ...); the hyperparameters default to
sb3_difffp/zoo_configs/<algo>.yml. `python -m sb3_difffp.zoo train -h` lists rl-zoo3's flags."""


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run the command named by the first argument on the others.

    :param argv: the arguments (default: the command line's)
    :return: the exit status: 0, or 2 for a missing or unknown command or a hyperparameter file refused (one line)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    if not argv or argv[0] not in ("train", "enjoy"):
        problem = "no command given" if not argv else f"unknown command {argv[0]!r}"
        print(f"{USAGE}\n\nerror: {problem}: choose one of 'train', 'enjoy'.", file=sys.stderr)
        return 2
    from sb3_difffp.experiments.hyperparams import ConfigError

    command = {"train": zoo.train, "enjoy": zoo.enjoy}[argv[0]]
    try:
        command(argv[1:])
    except ConfigError as error:  # a string that is not data: nothing has been written yet
        print(f"python -m sb3_difffp.zoo {argv[0]}: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
