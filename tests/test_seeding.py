import numpy as np
import pytest

from sb3_difffp.fictitious_play import seeding


def sequence_seed(*entries: int) -> int:
    return int(np.random.SeedSequence(list(entries)).generate_state(1)[0])


@pytest.mark.parametrize(("seed", "iteration", "player"), [(0, 0, 0), (0, 0, 1), (7, 2, 1), (123, 9, 0)])
def test_streams_are_the_run_seed_sequences(seed, iteration, player):
    # The entries each stream has always used: (k, i) for the players, (k, 2) for the evaluation, (k, i + 3) for
    # the reference learners, (10_000 + i, member) for the exact samples.
    assert seeding.best_response_seed(seed, iteration, player) == sequence_seed(seed, iteration, player)
    assert seeding.evaluation_seed(seed, iteration) == sequence_seed(seed, iteration, 2)
    assert seeding.reference_best_response_seed(seed, iteration, player) == sequence_seed(seed, iteration, player + 3)
    assert seeding.exact_sample_seed(seed, player, iteration) == sequence_seed(seed, 10_000 + player, iteration)


def test_stream_values():
    assert seeding.best_response_seed(0, 0, 0) == 2968811710
    assert seeding.best_response_seed(7, 2, 1) == 1060258595
    assert seeding.evaluation_seed(0, 3) == 3170341645
    assert seeding.reference_best_response_seed(5, 1, 1) == 1766933311
    assert seeding.exact_sample_seed(0, 1, 2) == 262527307
    assert seeding.episode_seed(10, 3) == 13


def test_streams_are_distinct():
    seeds = [seeding.best_response_seed(0, 4, i) for i in range(2)]
    seeds += [seeding.evaluation_seed(0, 4)]
    seeds += [seeding.reference_best_response_seed(0, 4, i) for i in range(2)]
    seeds += [seeding.exact_sample_seed(0, i, 4) for i in range(2)]
    assert len(set(seeds)) == len(seeds)


def test_seeds_drawn_from_a_generator():
    rng = np.random.default_rng(3)
    assert seeding.draw_seed(rng) == 789974133212406139
    assert seeding.game_seed(rng) == 385346042
    again = np.random.default_rng(3)
    assert seeding.draw_seed(again) == int(np.random.default_rng(3).integers(seeding.SEED_BOUND))
    assert seeding.SEED_BOUND == 2**63 - 1 and seeding.GAME_SEED_BOUND == 2**31 - 1
