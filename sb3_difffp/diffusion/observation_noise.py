"""Gaussian noise that is a function of the observation: the start of a diffusion policy's deterministic action."""

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_ODD = np.uint64(0xD6E8FEB86659FD93)  # an odd 64-bit multiplier (a bijection mod 2**64)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The finaliser of SplitMix64 (Steele et al. 2014): a bijection of uint64 that mixes every bit into every other."""
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def observation_noise(observations: np.ndarray, seed: int, dim: int) -> np.ndarray:
    """
    Standard Gaussian noise of shape (batch, dim) that is a function of each row's observation and ``seed``.

    Each row's float32 bytes are hashed (SplitMix64: each 32-bit word mixed with its position, then the row folded
    pairwise, a binary tree of mixes), and the hash drives a counter-based Box-Muller draw: the same observation gets
    the same noise in any batch and at any call, two observations get independent-looking noise, and no generator
    state is touched. ``-0.0`` and ``0.0`` hash alike. The tree takes log2(n) vectorised passes over a row of n words
    where a sequential fold takes n (an 84x84x3 image: 15, not 21,168).

    :param observations: array of shape (batch, ...), any real dtype
    :param seed: mixed into every hash, so that two seeds give two noise functions
    :param dim: the noise's size per row
    :return: float32 array of shape (batch, dim)
    """
    rows = np.ascontiguousarray(np.asarray(observations, dtype=np.float32).reshape(len(observations), -1) + np.float32(0.0))
    words = rows.view(np.uint32).astype(np.uint64) if rows.shape[1] else np.zeros((len(rows), 1), dtype=np.uint64)
    with np.errstate(over="ignore"):
        # The position enters each word's mix, and the pairwise combine is not symmetric (an odd multiplier on the right
        # half): rows that hold the same values in another order hash apart.
        state = _splitmix64(words ^ (np.arange(words.shape[1], dtype=np.uint64) * _GOLDEN))
        while state.shape[1] > 1:
            if state.shape[1] % 2:
                state = np.concatenate([state, np.zeros((len(rows), 1), dtype=np.uint64)], axis=1)
            state = _splitmix64(state[:, 0::2] ^ (state[:, 1::2] * _ODD))
        state = _splitmix64(state[:, 0] ^ np.uint64(seed % 2**64))
        counters = state[:, None] + np.arange(1, dim + 1, dtype=np.uint64) * _GOLDEN
        first, second = _splitmix64(counters), _splitmix64(counters ^ np.uint64(0xD1B54A32D192ED03))
    # 53 random bits -> uniforms in (0, 1], then Box-Muller.
    u1 = ((first >> np.uint64(11)).astype(np.float64) + 1.0) / 2.0**53
    u2 = (second >> np.uint64(11)).astype(np.float64) / 2.0**53
    return (np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)).astype(np.float32)
