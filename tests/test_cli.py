import pytest

from sb3_difffp import QSM, DiffusionQL
from sb3_difffp.cli import main


@pytest.mark.parametrize(("algo", "model_class"), [("diffusion_ql", DiffusionQL), ("qsm", QSM)])
def test_train_prints_return_and_saves(algo, model_class, tmp_path, capsys):
    path = tmp_path / "model.zip"
    code = main(["train", "--algo", algo, "--timesteps", "150", "--eval-episodes", "1", "--threads", "1", "--save", str(path)])
    assert code == 0
    out = capsys.readouterr().out
    assert f"{algo} on Pendulum-v1: 150 steps" in out
    assert "evaluation return" in out
    assert model_class.load(path).num_timesteps == 150


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "train" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--timesteps", "0"], "--timesteps must be >= 1"),
        (["train", "--algo", "ppo"], "invalid choice: 'ppo'"),
        (["train", "--threads", "0"], "--threads must be >= 1"),
    ],
)
def test_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err
