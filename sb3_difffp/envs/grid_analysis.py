"""
What the one-shot games' exact analysis shares: the grid of candidate actions, weighted action samples as
distributions, and expected payoffs over products of such distributions.

A one-shot game's payoff to one player is a vectorised function of the players' actions,
``payoff(x_0, ..., x_{n-1})`` with each ``x_j`` of shape (m, d), returning shape (m,). Its expectation over a product
of distributions (each player's weighted points) is a tensor contraction: :func:`expected_payoffs` lays the payoffs of
the joint points out in player order (player 0's axis first) and contracts one player's axis at a time, in blocks,
so that memory stays bounded whatever the number of joint points.
"""

from collections.abc import Callable, Sequence
from functools import reduce
from typing import Any

import numpy as np

from sb3_difffp.common.validation import is_int

# The grid analysis builds payoff tables over the grid, so G = grid_size ** action_dim must stay in the thousands.
MAX_GRID_ACTION_DIM = 2
DEFAULT_GRID_SIZE = {1: 401, 2: 41}

# Payoff evaluations are done in blocks of about this many joint points, to bound memory on large samples.
PAIRS_PER_BLOCK = 1 << 20

Payoffs = Callable[..., np.ndarray]
"""A player's payoff, vectorised over rows: ``payoff(x_0, ..., x_{n-1})``, each ``x_j`` of shape (m, d), returns (m,)."""


def check_grid_size(grid_size: Any) -> None:
    """Refuse a ``grid_size`` that is neither None nor an integer >= 2."""
    if grid_size is not None and not is_int(grid_size, 2):
        raise ValueError(f"grid_size must be an integer >= 2 (points per action dimension) or None, got {grid_size!r}.")


def action_grid(grid_size: int, action_dim: int) -> np.ndarray:
    """
    The grid of candidate actions, shape (G, d): ``grid_size`` evenly spaced points of ``[-1, 1]`` for ``d = 1``,
    their product (coordinate 0 varying slowest) for ``d = 2``. Read-only.
    """
    if action_dim > MAX_GRID_ACTION_DIM:
        raise ValueError(
            f"The exact analysis works on a grid of grid_size ** action_dim points and a (G, G) payoff matrix: it "
            f"supports action_dim 1 or 2, this game has action_dim {action_dim}. The environment itself works "
            f"for any action_dim."
        )
    axis = np.linspace(-1.0, 1.0, grid_size)
    mesh = np.meshgrid(*([axis] * action_dim), indexing="ij")
    grid = np.stack(mesh, axis=-1).reshape(-1, action_dim)
    grid.setflags(write=False)
    return grid


def as_distribution(actions: Any, weights: Any, action_dim: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """
    Clipped action samples (n, d) and their normalised weights (n,), repeated rows merged.

    :param actions: the samples, shape (n, d) (or (n,) when d = 1)
    :param weights: non-negative weights of the samples, shape (n,), or None for uniform ones
    :param action_dim: the dimension d of an action
    :param what: the samples' name in the error messages (``"actions_1"``: their weights are ``"weights_1"``)
    """
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim == 1 and action_dim == 1:
        actions = actions[:, None]
    if actions.ndim != 2 or actions.shape[1] != action_dim or len(actions) == 0:
        raise ValueError(
            f"{what} must be action samples of shape (n, {action_dim}) with n >= 1"
            f"{' (or (n,))' if action_dim == 1 else ''}, got shape {actions.shape}."
        )
    if not np.all(np.isfinite(actions)):
        raise ValueError(f"{what} must be finite.")
    # The environment clips actions, so the analysis scores what the environment would pay.
    actions = np.clip(actions, -1.0, 1.0)
    if weights is None:
        weights = np.ones(len(actions))
    else:
        weights = np.asarray(weights, dtype=np.float64)
        weights_name = what.replace("actions", "weights")
        if weights.shape != (len(actions),):
            raise ValueError(
                f"{weights_name} must hold one weight per sample, shape ({len(actions)},), got shape {weights.shape}."
            )
        if not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0:
            raise ValueError(
                f"{weights_name} must be finite and non-negative with a positive sum (they are normalised), got {weights}."
            )
    # Mixtures of a few members hold many equal rows: merging them makes every analysis cost O(unique rows).
    unique, inverse = np.unique(actions, axis=0, return_inverse=True)
    merged = np.bincount(inverse.reshape(-1), weights=weights, minlength=len(unique))
    return unique, merged / merged.sum()


def expected_payoffs(payoff: Payoffs, points: Sequence[np.ndarray], weights: Sequence[np.ndarray | None]) -> np.ndarray:
    """
    ``payoff``'s expectation over the players whose ``weights`` are given, for each joint point of those whose weights
    are None (the free players): shape ``(len(points[j]) for each free j)``, a scalar array when none is free.

    The payoffs of the joint points form a tensor with one axis per player, in player order; it is evaluated in
    blocks of about :data:`PAIRS_PER_BLOCK` entries over its leading axes, each block contracted over its trailing
    axes one player at a time (from the last), then over its leading ones. Cost: ``prod_j len(points[j])`` payoff
    evaluations, memory ``O(PAIRS_PER_BLOCK)`` plus the free axes' result (times the leading axes, where a free
    axis is among them). For two players this is, operation for operation, the zero-sum games' computation:
    ``values[rows] = U[rows] @ w_1`` for player 0's free axis, ``values += w_0[rows] @ U[rows]`` for player 1's.

    :param payoff: the vectorised payoff (:data:`Payoffs`)
    :param points: each player's points, shape (A_j, d)
    :param weights: each player's normalised weights, shape (A_j,), or None for a free player
    """
    sizes = [len(p) for p in points]
    n = len(points)
    # The fewest leading axes whose trailing rest fits one block (at least one leading axis, the rows of a block).
    split = next((k for k in range(1, n) if np.prod(sizes[k:], dtype=float) <= PAIRS_PER_BLOCK), n - 1)
    leading, trailing = sizes[:split], sizes[split:]
    n_trailing = int(np.prod(trailing))
    trailing_index = [index.reshape(-1) for index in np.indices(trailing)]
    free_leading = [j for j in range(split) if weights[j] is None]
    free_trailing_shape = [sizes[j] for j in range(split, n) if weights[j] is None]
    rows_per_block = max(1, PAIRS_PER_BLOCK // n_trailing)
    n_leading = int(np.prod(leading))
    # With a free leading axis, every leading row's contraction is kept, and the leading axes contracted at the end;
    # with none, each block's rows are contracted as they come (memory of the free trailing axes alone).
    kept = np.empty((n_leading, *free_trailing_shape)) if free_leading else np.zeros(free_trailing_shape)
    for start in range(0, n_leading, rows_per_block):
        stop = min(start + rows_per_block, n_leading)
        leading_index = np.unravel_index(np.arange(start, stop), leading)
        arguments = [np.repeat(points[j][leading_index[j]], n_trailing, axis=0) for j in range(split)]
        arguments += [np.tile(points[j][trailing_index[j - split]], (stop - start, 1)) for j in range(split, n)]
        block = np.asarray(payoff(*arguments), dtype=np.float64).reshape(stop - start, *trailing)
        for axis in reversed(range(split, n)):
            if weights[axis] is not None:
                block = np.moveaxis(block, 1 + axis - split, -1) @ weights[axis]
        if free_leading:
            kept[start:stop] = block
        else:
            row_weights = reduce(np.multiply, (weights[j][leading_index[j]] for j in range(split)))
            kept += (row_weights @ block.reshape(stop - start, -1)).reshape(free_trailing_shape)
    if not free_leading:
        return kept
    kept = kept.reshape(*leading, *free_trailing_shape)
    for axis in reversed(range(split)):
        if weights[axis] is not None:
            kept = np.moveaxis(kept, axis, -1) @ weights[axis]
    return kept
