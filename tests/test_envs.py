"""The environments as a layer: what they import, their table of games, and the Gymnasium ids they register."""

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import sb3_difffp.envs
import sb3_difffp.registration
from sb3_difffp.envs import registration
from sb3_difffp.envs.games import GAMES

ENVS = Path(sb3_difffp.envs.__file__).resolve().parent
REPO = ENVS.parents[1]
OPTIONAL = {"mpe_adversary": "mpe2", "simple_tag": "mpe2", "racing": "highway_env"}


def imported_modules(path: Path) -> set[str]:
    """The absolute names of the modules a source file imports, anywhere in it (function bodies too)."""
    package = ".".join(path.relative_to(REPO).with_suffix("").parts)
    if path.name != "__init__.py":
        package = package.rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = importlib.util.resolve_name("." * node.level + (node.module or ""), package) if node.level else node.module
            # "from package import module" imports package.module: name both, so either can be refused.
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


@pytest.mark.parametrize("path", sorted(ENVS.rglob("*.py")), ids=lambda path: str(path.relative_to(ENVS)))
def test_envs_import_nothing_above_them(path):
    # The environments are the bottom layer: fictitious play, the experiments, the zoo and the CLI are built on them,
    # never the other way round. Within the package, only sb3_difffp.envs itself may be imported, and the argument
    # checks, the file readers and the registered-name imports that every layer shares (leaf modules that import
    # nothing of the package).
    own = {name for name in imported_modules(path) if name == "sb3_difffp" or name.startswith("sb3_difffp.")}
    shared = ("sb3_difffp.common.validation", "sb3_difffp.common.imports", "sb3_difffp.common.io")
    above = sorted(name for name in own if not name.startswith("sb3_difffp.envs") and not name.startswith(shared))
    assert not above, f"{path.relative_to(REPO)} imports {above}"


def test_the_import_check_sees_imports():
    # The check above must not pass by seeing nothing: the upper single-agent module imports fictitious play.
    names = imported_modules(REPO / "sb3_difffp" / "registration.py")
    assert "sb3_difffp.fictitious_play.wrapper" in names and "sb3_difffp.envs.games.GAMES" in names


@pytest.mark.parametrize("name", sorted(GAMES))
def test_games_table_names_each_games_players(name):
    if name in OPTIONAL and importlib.util.find_spec(OPTIONAL[name]) is None:
        pytest.skip(f"{OPTIONAL[name]} (the games extra) is not installed")
    env = GAMES[name].make()
    try:
        assert tuple(env.possible_agents) == GAMES[name].players
        assert bool(env.metadata.get("render_modes")) == GAMES[name].renders
    finally:
        env.close()


def test_registration_points_its_string_entry_point_at_the_single_agent_builder():
    assert registration.register_envs() == list(registration.ENV_IDS)
    for env_id, entry in registration.ENV_IDS.items():
        spec = gym.registry[env_id]
        assert entry.game in GAMES
        assert spec.entry_point == "sb3_difffp.registration:single_agent_env"
        assert spec.kwargs == {"game": entry.game, "learner": entry.learner}
        assert spec.max_episode_steps == entry.max_episode_steps
    # The old name of the builder still reaches it, and the upper module re-exports the ids.
    assert registration.single_agent_env is sb3_difffp.registration.single_agent_env
    assert sb3_difffp.registration.ENV_IDS is registration.ENV_IDS
    assert registration.GAMES is GAMES
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        registration.nothing  # noqa: B018


@pytest.mark.slow
def test_rl_zoo3_gym_package_registers_the_ids_in_a_fresh_interpreter():
    code = (
        "import importlib, gymnasium\n"
        "importlib.import_module('sb3_difffp.envs.registration')\n"
        "env = gymnasium.make('sb3_difffp/Saddle-v0')\n"
        "assert type(env.unwrapped).__name__ == 'FPOpponentWrapper', type(env.unwrapped)\n"
        "assert env.unwrapped.learner == 'player_0'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


@pytest.mark.slow
def test_importing_the_environments_needs_none_of_their_optional_dependencies():
    # highway-env and mpe2 (the games extra) are imported when a race or an MPE game is built, not before.
    code = (
        "import sys, sb3_difffp.envs, sb3_difffp.envs.racing, sb3_difffp.envs.games, sb3_difffp.registration\n"
        "loaded = [name for name in ('highway_env', 'mpe2') if name in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
