"""A run's payoff table on disk: the members of every pool and the expected returns of every profile played.

Fictitious play scores its profiles (Eq. 3) from the expected returns of members against members: a best response
against the opponent's average ``pi^-i_k`` is ``sum_j w_j f_i(BR_i, m_j)`` and the average profile is
``sum_ij w_i w_j f_i(m_i, m_j)``. :class:`StoredPayoffs` keeps ``f_i`` of every pair ``(m_i, m_j)`` of the two pools'
members, each pair played once on ``n_episodes`` games seeded for that pair
(:func:`~sb3_difffp.fictitious_play.seeding.pair_seed`), so that an iteration plays one new row and one new column
and never the pairs before. Playing the pairs and the Nash meta-solver's weights
from them are :class:`~sb3_difffp.fictitious_play.payoffs.PayoffTable`'s.

The file, ``<run>/payoffs.json``, is inert JSON (replaced atomically)::

    {"format": "sb3_difffp.PayoffTable", "version": 1, "agents": ["player_0", "player_1"],
     "episodes": 100, "seed": 0, "deterministic": false,
     "members": {"player_0": ["uniform:0", "<param hash of iteration 1>", ...], "player_1": [...]},
     "pairs": [[i, j, mean_0, mean_1, variance_0, variance_1], ...]}

``members[agent][k]`` is the member of iteration k (the uniform initial member is ``"uniform:<seed>"``, a best
response is its :func:`~sb3_difffp.store.manifest.parameter_hash`); a pair ``[i, j, ...]`` holds the mean
return of each player over the pair's games, and its variance over episodes (``ddof=1``), for player 0's member
``i`` against player 1's member ``j``.

Each player's own return is kept, never one number per pair, so one format serves a game of either sum: a zero-sum
game's pairs sum to one constant (``mean_0 + mean_1``), a general-sum game's (a Cournot market, racing's default
reward) need not, and a general-sum game's meta-game is the two players' returns themselves
(:meth:`~sb3_difffp.fictitious_play.payoffs.PayoffTable.meta_game`). Both are read and checked alike, entry by entry.

A game of n >= 3 players keeps a profile of members, one per player, where two players keep a pair: its
``"pairs"`` entries are ``[i_0, ..., i_{n-1}, mean_0, ..., mean_{n-1}, variance_0, ..., variance_{n-1}]`` (3n numbers),
and its ``"version"`` is :data:`PROFILES_VERSION`, so that a reader of two-player tables refuses it by name. A
two-player table is version 1 whatever release writes it. An iteration plays only the profiles that involve a new
member (as PSRO does): ``(k + 2)^n - (k + 1)^n`` after iteration k, ``(K + 1)^n`` in all after K iterations, each on
``episodes`` games; :data:`MAX_PROFILES` bounds the total a run of n >= 3 players may ask for.
"""

import itertools
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_difffp.common.io import DamagedFileError, quote, read_json, write_atomically

PAYOFFS_FORMAT = "sb3_difffp.PayoffTable"
PAYOFFS_VERSION = 1
PROFILES_VERSION = 2
"""The version of a table of n >= 3 players (profiles of n members); a two-player table stays version 1."""
MAX_PROFILES = 200_000
"""
The most profiles a run of n >= 3 players may play in all, ``(n_iterations + 1)^n``: some 57 iterations of three
players, 20 of four, each profile about 50 bytes a player in the file (within :data:`MAX_PAYOFFS_BYTES`).
"""
MAX_PAYOFFS_BYTES = 64 * 2**20
"""
The largest payoff table read: it grows as the square of the iterations, about 100 bytes a pair, so it holds some
800 iterations (the other JSON files have :data:`~sb3_difffp.common.io.MAX_JSON_BYTES`). At this limit it is the one
file whose parse takes a few seconds, and its values up to about 40 times its size.
"""


class PayoffTableError(ValueError):
    """A payoff table that cannot be read, or that disagrees with the pools or the run."""


class StoredPayoffs:
    """
    The expected returns of every pair of members of two pools, kept in ``path`` (see the module docstring): the
    file and its entries. :class:`~sb3_difffp.fictitious_play.payoffs.PayoffTable` plays the pairs and solves the
    meta-game from them.

    :param path: the table's file (written when the first pair is played, or a member registered)
    :param agents: the players (two or more), in order: player 0's members are the rows (a profile's first index)
    :param n_episodes: the games played per pair
    :param seed: the run's seed, which the pairs' seeds derive from
    :param deterministic: the members play their deterministic actions (a run's ``deterministic_members``)
    """

    def __init__(self, path: str | os.PathLike, agents: list[str], n_episodes: int, seed: int, deterministic: bool = False):
        if len(agents) < 2 or len(set(agents)) != len(agents):
            raise ValueError(f"A payoff table needs two or more distinct players, got {agents!r}.")
        self.path = Path(path)
        self.agents = list(agents)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.deterministic = bool(deterministic)
        self.members: dict[str, list[str]] = {agent: [] for agent in self.agents}
        # profile (one member index per player) -> (the players' means..., their variances...)
        self._pairs: dict[tuple[int, ...], tuple[float, ...]] = {}

    @property
    def n_players(self) -> int:
        """The number of players."""
        return len(self.agents)

    @property
    def version(self) -> int:
        """The file's version: :data:`PAYOFFS_VERSION` for two players, :data:`PROFILES_VERSION` for more."""
        return PAYOFFS_VERSION if self.n_players == 2 else PROFILES_VERSION

    # ----------------------------------------------------------------------------------------------- files

    @classmethod
    def open(cls, path: str | os.PathLike, agents: list[str], n_episodes: int, seed: int, deterministic: bool = False) -> Any:
        """The table at ``path`` if there is one (refused if it was made for other players, games, seed or actions),
        else a new one."""
        path = Path(path)
        if not path.exists():
            return cls(path, agents, n_episodes, seed, deterministic)
        table = cls.load(path)
        found = (table.agents, table.n_episodes, table.seed, table.deterministic)
        if found != (list(agents), int(n_episodes), int(seed), bool(deterministic)):
            raise PayoffTableError(
                f"The payoff table {path} was made for the players {table.agents}, {table.n_episodes} episodes per pair, "
                f"seed {table.seed} and deterministic={table.deterministic}; this run has {list(agents)}, {n_episodes}, "
                f"{seed} and {bool(deterministic)}: resume with the same settings or choose another save_dir."
            )
        return table

    @classmethod
    def load(cls, path: str | os.PathLike) -> Any:
        """
        Read a table, checking every entry.

        :raises FileNotFoundError: if there is no file
        :raises PayoffTableError: naming the file, if it is not a regular file or not a valid table
        """
        path = Path(path)
        try:
            data = read_json(path, limit=MAX_PAYOFFS_BYTES)
        except FileNotFoundError:
            raise FileNotFoundError(f"No payoff table at {path}.") from None
        except DamagedFileError as error:
            raise PayoffTableError(f"The payoff table {error}") from error
        try:
            return cls._decode(path, data)
        except PayoffTableError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError, MemoryError) as error:
            what = f"missing entry {error}" if isinstance(error, KeyError) else str(error)
            raise PayoffTableError(f"The payoff table {path} is invalid: {what}.") from error

    @classmethod
    def _decode(cls, path: Path, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("format") != PAYOFFS_FORMAT:
            raise PayoffTableError(f"{path} is not a payoff table (its format is not {PAYOFFS_FORMAT!r}).")
        if data.get("version") not in (PAYOFFS_VERSION, PROFILES_VERSION):
            raise PayoffTableError(
                f"The payoff table {path} has version {quote(data.get('version'))}; this release reads "
                f"{PAYOFFS_VERSION} (two players) and {PROFILES_VERSION} (three or more)."
            )
        agents = data["agents"]
        episodes, seed = data["episodes"], data["seed"]
        if not (isinstance(agents, list) and all(isinstance(a, str) for a in agents)) or len(agents) < 2:
            raise ValueError("agents must be a list of two or more names")
        if (len(agents) == 2) != (data["version"] == PAYOFFS_VERSION):
            raise ValueError(
                f"a table of {len(agents)} players has version {PAYOFFS_VERSION if len(agents) == 2 else PROFILES_VERSION}, "
                f"not {data['version']}"
            )
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (episodes, seed)) or episodes < 1 or seed < 0:
            raise ValueError("episodes must be an integer >= 1 and seed an integer >= 0")
        deterministic = data.get("deterministic", False)
        if not isinstance(deterministic, bool):
            raise ValueError("deterministic must be true or false")
        table = cls(path, agents, episodes, seed, deterministic)
        members = data["members"]
        if not isinstance(members, dict) or sorted(members) != sorted(agents):
            raise ValueError(f"members must list the members of each of {agents}")
        for agent in agents:
            ids = members[agent]
            if not (isinstance(ids, list) and all(isinstance(i, str) and i for i in ids)):
                raise ValueError(f"members of {quote(agent)} must be a list of names")
            table.members[agent] = list(ids)
        sizes, n = [len(table.members[agent]) for agent in agents], len(agents)
        for pair in data["pairs"]:
            if not (isinstance(pair, list) and len(pair) == 3 * n):
                form = "[i, j, mean_0, mean_1, variance_0, variance_1]" if n == 2 else f"{n} indices, {n} means, {n} variances"
                raise ValueError(f"a {'pair' if n == 2 else 'profile'} must be {form}, got {quote(pair)}")
            indices, values = pair[:n], pair[n:]
            valid_index = all(isinstance(v, int) and not isinstance(v, bool) for v in indices)
            if not valid_index or not all(0 <= i < size for i, size in zip(indices, sizes)):
                raise ValueError(f"the pair {quote(pair)} names no {'pair' if n == 2 else 'profile'} of listed members")
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
                raise ValueError(f"the pair {quote(pair)} holds a value that is not a finite number")
            if any(v < 0 for v in values[n:]):
                raise ValueError(f"the pair {quote(pair)} holds a negative variance")
            table._pairs[tuple(indices)] = tuple(float(v) for v in values)
        return table

    def save(self) -> None:
        """Write the table (to a temporary name, then renamed)."""
        data = {
            "format": PAYOFFS_FORMAT,
            "version": self.version,
            "agents": self.agents,
            "episodes": self.n_episodes,
            "seed": self.seed,
            "deterministic": self.deterministic,
            "members": self.members,
            "pairs": [[*profile, *values] for profile, values in sorted(self._pairs.items())],
        }
        write_atomically(self.path, (json.dumps(data) + "\n").encode("utf-8"))

    def _changed(self) -> None:
        """The members or the pairs changed (a subclass drops what it derived from them)."""

    # ----------------------------------------------------------------------------------------------- members

    def register(self, agent: str, iteration: int, identity: str) -> bool:
        """
        List ``identity`` as ``agent``'s member of ``iteration`` (the next one, or one listed already).

        :return: whether the table changed (then :meth:`save` it, or :meth:`play` its new pairs, which saves)
        :raises PayoffTableError: if another member is listed for that iteration, or an earlier one is missing
        """
        ids = self.members[agent]
        if iteration < len(ids):
            if ids[iteration] != identity:
                raise PayoffTableError(
                    f"The payoff table {self.path} lists another member of {agent!r} for iteration {iteration} "
                    f"({ids[iteration][:16]}..., not {identity[:16]}...): the pools and the table disagree. Restore the "
                    "run folder's files, or delete the table to have every pair played again."
                )
            return False
        if iteration > len(ids):
            raise PayoffTableError(
                f"Cannot list {agent!r}'s member of iteration {iteration} in {self.path}: it lists {len(ids)} members "
                f"of that player, so the next is iteration {len(ids)}."
            )
        ids.append(identity)
        self._changed()
        return True

    def truncate(self, agent: str, n_members: int) -> bool:
        """
        Forget ``agent``'s members after its first ``n_members`` and their pairs (a best response listed before its
        pool took it, by a run that was stopped): they are listed and played again, on the same seeds, when needed.

        :return: whether the table changed
        """
        ids = self.members[agent]
        if len(ids) <= n_members:
            return False
        index = self.agents.index(agent)
        del ids[n_members:]
        self._pairs = {pair: values for pair, values in self._pairs.items() if pair[index] < n_members}
        self._changed()
        return True

    def check_pool(self, agent: str, identities: list[str]) -> None:
        """
        Refuse a table that does not list a pool's members in order (it may list one more: a best response that was
        played before its pool took it).
        """
        ids = self.members[agent]
        if ids[: len(identities)] != identities[: len(ids)] or len(ids) > len(identities) + 1:
            raise PayoffTableError(
                f"The payoff table {self.path} lists {len(ids)} members of {agent!r} that are not the {len(identities)} "
                "members of its pool, in order (the table may list one more): one of the files was changed or replaced. "
                "Restore the run folder's files, or delete the table to have every pair played again."
            )

    # ----------------------------------------------------------------------------------------------- playing

    def missing(self) -> list[tuple[int, ...]]:
        """The pairs (profiles) of listed members not played yet, in order: those that involve a new member."""
        ranges = [range(len(self.members[agent])) for agent in self.agents]
        return [profile for profile in itertools.product(*ranges) if profile not in self._pairs]

    def record(self, profile: tuple[int, ...], means: list[float], variances: list[float]) -> None:
        """Keep a played profile's means and variances, one per player, in player order."""
        self._pairs[tuple(int(i) for i in profile)] = (*map(float, means), *map(float, variances))

    # ----------------------------------------------------------------------------------------------- reading

    def tensor(self, agent: str, sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """
        ``agent``'s mean returns and their variances over episodes in every profile of each player's first ``sizes``
        members (player order), as arrays of shape ``sizes``.

        :raises PayoffTableError: if a profile of the block was not played
        """
        index = self.agents.index(agent)
        means, variances = np.empty(sizes), np.empty(sizes)
        for profile in itertools.product(*(range(size) for size in sizes)):
            if profile not in self._pairs:
                raise PayoffTableError(
                    f"The payoff table {self.path} has not played the profile {list(profile)} of members of "
                    f"{self.agents}: play its profiles first."
                )
            values = self._pairs[profile]
            means[profile], variances[profile] = values[index], values[self.n_players + index]
        return means, variances

    def block(self, agent: str, rows: int, columns: int) -> tuple[np.ndarray, np.ndarray]:
        """
        ``agent``'s mean returns and their variances over episodes, its first ``rows`` members (rows) against the
        other player's first ``columns`` members.

        :raises PayoffTableError: if a pair of the block was not played
        """
        index = self.agents.index(agent)
        means, variances = np.empty((rows, columns)), np.empty((rows, columns))
        for r in range(rows):
            for c in range(columns):
                pair = (r, c) if index == 0 else (c, r)
                if pair not in self._pairs:
                    raise PayoffTableError(
                        f"The payoff table {self.path} has not played {self.agents[0]}'s member {pair[0]} against "
                        f"{self.agents[1]}'s member {pair[1]}: play its pairs first."
                    )
                values = self._pairs[pair]
                means[r, c], variances[r, c] = values[index], values[2 + index]
        return means, variances

    def _played_against(self, agent: str, rows: int) -> int:
        """How many of the other player's members (a prefix) have played all of ``agent``'s first ``rows``."""
        index = self.agents.index(agent)
        other = self.agents[1 - index]
        count = 0
        for c in range(len(self.members[other])):
            if all(((r, c) if index == 0 else (c, r)) in self._pairs for r in range(rows)):
                count += 1
            else:
                break
        return count
