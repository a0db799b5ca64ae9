"""The random streams of fictitious play, one function per stream, and seeded calls of a policy.

A run is fixed by one integer, its ``seed``. Every random quantity of Algorithm 1 comes from a stream of its own,
so that adding a step (an evaluation, a reference scoring, an exact NashConv) leaves the others as they were:

- :func:`best_response_seed`: the learner of player i's best response at iteration k (line 4 of Algorithm 1);
- :func:`evaluation_seed`: the games on which Eq. 3 scores the profile of iteration k;
- :func:`reference_best_response_seed`: a scoring learner's best response (``reference_learner``,
  :meth:`~sb3_difffp.fictitious_play.FictitiousPlay.score`), apart from the run's own;
- :func:`pair_seed`: the games of one pair of pool members in the run's payoff table (:func:`profile_seed`: of one
  profile of n members)
  (:mod:`~sb3_difffp.fictitious_play.payoffs`), the same whenever the pair is played;
- :func:`exact_sample_seed`: the action samples of one mixture member for the exact NashConv of a one-shot game;
- :func:`distillation_seed`: the games, the initial weights and the batches of player i's distilled average after
  iteration k (:mod:`~sb3_difffp.fictitious_play.distillation`);
- :func:`episode_seed`: the game of one evaluation episode;
- :func:`draw_seed` and :func:`game_seed`: a seed drawn from a ``numpy.random.Generator``, for one policy call and
  for one game reset.

The first four are SeedSequence streams of ``(seed, a, b)``; their second and third entries keep the values they
have always had (the evaluation after the players' best responses, the reference learners after it, the exact
samples at ``10_000 + player``), so runs made before stay reproducible.
"""

import numpy as np

# th.manual_seed takes seeds below 2**64; numpy's integers() draws int64, so stay below 2**63.
SEED_BOUND = 2**63 - 1
# PettingZoo games (and gymnasium's seeding) take 32-bit signed seeds.
GAME_SEED_BOUND = 2**31 - 1
# The number of players of the protocol: the evaluation and reference streams come after the players' own.
N_PLAYERS = 2
# The exact NashConv's sample streams start at this "iteration", far beyond any run's.
_EXACT_SAMPLE_OFFSET = 10_000
# The payoff table's pair streams start at this "iteration", beyond the exact samples'.
_PAIR_OFFSET = 20_000
# The distillations' streams start here, beyond the pairs'.
_DISTILLATION_OFFSET = 30_000


def _stream(seed: int, first: int, second: int) -> int:
    return int(np.random.SeedSequence([seed, first, second]).generate_state(1)[0])


def best_response_seed(seed: int, iteration: int, player: int) -> int:
    """The seed of player ``player``'s best response at ``iteration``: independent streams from (seed, k, i)."""
    return _stream(seed, iteration, player)


def evaluation_seed(seed: int, iteration: int, n_players: int = N_PLAYERS) -> int:
    """The evaluation seed of iteration ``iteration``'s profile: the stream after the players' best responses."""
    return _stream(seed, iteration, n_players)


def reference_best_response_seed(seed: int, iteration: int, player: int, n_players: int = N_PLAYERS) -> int:
    """The seed of a scoring learner's best response for ``player`` against ``pi^-i_k``: after the evaluation's stream."""
    return _stream(seed, iteration, player + n_players + 1)


def exact_sample_seed(seed: int, player: int, member: int) -> int:
    """The seed of the action samples of mixture member ``member`` (its position) of ``player``, for the exact NashConv."""
    return _stream(seed, _EXACT_SAMPLE_OFFSET + player, member)


def pair_seed(seed: int, row: int, column: int) -> int:
    """The seed of the games of player 0's member ``row`` against player 1's member ``column`` (their iterations)."""
    # Below 2**31: the games are reset with this seed plus the episode's index.
    return _stream(seed, _PAIR_OFFSET + row, column) % (GAME_SEED_BOUND // 2)


def profile_seed(seed: int, profile: tuple[int, ...]) -> int:
    """
    The seed of the games of one profile of members (their iterations, one per player, in player order): for two
    players :func:`pair_seed` itself; for more, a stream of its own from every index.
    """
    if len(profile) == 2:
        return pair_seed(seed, *profile)
    state = np.random.SeedSequence([seed, _PAIR_OFFSET + int(profile[0]), *map(int, profile[1:])]).generate_state(1)[0]
    return int(state) % (GAME_SEED_BOUND // 2)


def distillation_seed(seed: int, iteration: int, player: int) -> int:
    """The seed of player ``player``'s distilled average after ``iteration`` iterations (below 2**30: games add to it)."""
    return _stream(seed, _DISTILLATION_OFFSET + iteration, player) % (GAME_SEED_BOUND // 2)


def episode_seed(seed: int, episode: int) -> int:
    """The seed of evaluation episode ``episode`` of an evaluation seeded with ``seed``: a Python int whatever integer
    types it is given, as gymnasium's seeding requires (MPE refuses a numpy integer)."""
    return int(seed) + int(episode)


def draw_seed(rng: np.random.Generator) -> int:
    """A seed for one policy call (:func:`seeded_predict`) or one mixture's generator, drawn from ``rng``."""
    return int(rng.integers(SEED_BOUND))


def game_seed(rng: np.random.Generator) -> int:
    """A seed for one reset of a game, drawn from ``rng``."""
    return int(rng.integers(GAME_SEED_BOUND))
