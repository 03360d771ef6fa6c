"""The fast form of a reward machine: numpy tables indexed by (state, valuation id).

A valuation id packs a label set into an integer, bit ``i`` standing for
proposition ``i`` of the machine. Stepping a batch of machine states against a
batch of label sets is then one fancy-indexing lookup, which is what the env
wrappers and the counterfactual learners need.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from rmdsl.automaton.bdd import FALSE, TRUE
from rmdsl.automaton.guards import Guard, label_set, manager
from rmdsl.errors import MachineError

#: Tables have 2**k columns; beyond this many propositions they get too big.
MAX_TABLE_PROPOSITIONS = 20
IMPOSSIBLE = -1


def _evaluate_all(guard: Guard, bits: dict[str, np.ndarray], size: int) -> np.ndarray:
    m = manager()
    res: dict[int, np.ndarray] = {
        FALSE: np.zeros(size, dtype=bool),
        TRUE: np.ones(size, dtype=bool),
    }
    for n in m.postorder(guard.node):
        res[n] = np.where(bits[m.name_at(m.level(n))], res[m.high(n)], res[m.low(n)])
    return res[guard.node]


@dataclass(frozen=True, eq=False)
class MachineTables:
    """Transition and reward tables of a reward machine.

    Attributes:
        propositions: Proposition order of the valuation ids.
        next_state: ``int32 [num_states, 2**k]``; ``-1`` marks valuations
            outside the domain.
        reward_constant: ``float64 [num_states, 2**k]``.
        reward_terms: Names of the env terms, in the order of ``reward_coef``.
        reward_coef: ``float64 [num_terms, num_states, 2**k]``.
        terminal: ``bool [num_states]``.
        possible: ``bool [2**k]``: which valuation ids are in the domain.
    """

    propositions: tuple[str, ...]
    next_state: np.ndarray
    reward_constant: np.ndarray
    reward_terms: tuple[str, ...]
    reward_coef: np.ndarray
    terminal: np.ndarray
    possible: np.ndarray

    @staticmethod
    def build(machine) -> "MachineTables":
        """Tabulates ``machine`` (a :class:`~rmdsl.automaton.machine.RewardMachine`)."""
        k = len(machine.propositions)
        if k > MAX_TABLE_PROPOSITIONS:
            raise MachineError(
                f"machine has {k} propositions; tables support at most {MAX_TABLE_PROPOSITIONS} "
                f"(2**{k} columns)"
            )
        size = 1 << k
        ids = np.arange(size, dtype=np.int64)
        bits = {p: ((ids >> i) & 1).astype(bool) for i, p in enumerate(machine.propositions)}
        possible = _evaluate_all(machine.domain, bits, size)
        n = machine.num_states
        terms = machine.reward_terms
        term_index = {t: i for i, t in enumerate(terms)}
        next_state = np.full((n, size), IMPOSSIBLE, dtype=np.int32)
        const = np.zeros((n, size), dtype=np.float64)
        coef = np.zeros((len(terms), n, size), dtype=np.float64)
        for u in machine.terminal:
            next_state[u, possible] = u
        for e in machine.edges:
            mask = _evaluate_all(e.guard, bits, size) & possible
            next_state[e.source, mask] = e.target
            const[e.source, mask] = e.reward.constant
            for name, c in e.reward.terms:
                coef[term_index[name], e.source, mask] = c
        terminal = np.zeros(n, dtype=bool)
        terminal[list(machine.terminal)] = True
        return MachineTables(machine.propositions, next_state, const, terms, coef, terminal, possible)

    @property
    def num_states(self) -> int:
        """Number of machine states."""
        return self.next_state.shape[0]

    def valuation_id(self, labels: Iterable[str]) -> int:
        """The id of one label set (propositions not in the machine are ignored)."""
        true = label_set(labels)
        return sum(1 << i for i, p in enumerate(self.propositions) if p in true)

    def valuation_ids(self, truth: np.ndarray) -> np.ndarray:
        """Ids of a batch of valuations given as ``bool [batch, k]`` (columns in proposition order)."""
        truth = np.asarray(truth, dtype=bool)
        if truth.ndim != 2 or truth.shape[1] != len(self.propositions):
            raise ValueError(f"expected a [batch, {len(self.propositions)}] array, got shape {truth.shape}")
        weights = (1 << np.arange(len(self.propositions), dtype=np.int64))
        return truth.astype(np.int64) @ weights

    def labels_of(self, vid: int) -> frozenset[str]:
        """The label set of a valuation id."""
        return frozenset(p for i, p in enumerate(self.propositions) if vid >> i & 1)

    def step(
        self,
        states: np.ndarray,
        vids: np.ndarray,
        terms: Mapping[str, np.ndarray] | np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Steps a batch of machine states against a batch of valuations.

        Args:
            states: ``int [batch]`` machine states.
            vids: ``int [batch]`` valuation ids (broadcast against ``states``).
            terms: The env reward terms, as ``{name: [batch]}`` or an array
                ``[batch, num_terms]`` in the order of :attr:`reward_terms`.

        Returns:
            ``(next_states, rewards)``.

        Raises:
            ValueError: A valuation is outside the domain, or a term is missing.
        """
        states = np.asarray(states)
        vids = np.asarray(vids)
        nxt = self.next_state[states, vids]
        if nxt.size and nxt.min() < 0:
            bad = int(np.broadcast_to(vids, nxt.shape).flat[int(np.argmin(nxt))])
            raise ValueError(
                f"valuation {sorted(self.labels_of(bad))} is impossible under the machine's domain constraint"
            )
        reward = self.reward_constant[states, vids]
        if self.reward_terms:
            if terms is None:
                raise ValueError(f"reward terms {list(self.reward_terms)} are needed to compute rewards")
            for i, name in enumerate(self.reward_terms):
                if isinstance(terms, Mapping):
                    if name not in terms:
                        raise ValueError(f"reward term {name!r} missing (have {sorted(terms)})")
                    values = np.asarray(terms[name], dtype=np.float64)
                else:
                    values = np.asarray(terms, dtype=np.float64)[..., i]
                reward = reward + self.reward_coef[i, states, vids] * values
        return nxt, reward
