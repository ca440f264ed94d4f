"""Byte-pair encoding of action sequences: the paper's discrete stand-in for LOVE (an MDL
skill learner; BPE is one formulation of MDL, Galle 2019).

``learn_bpe`` starts from single actions and repeatedly merges the most frequent adjacent pair
of tokens (never across trajectories) into a new token, until the vocabulary has
``vocab_size`` tokens or no pair occurs twice. ``encode`` applies the merges, in the order they
were learned, to new sequences; each token is a skill, and a skill terminates where its token
ends. Pair counting and merging are vectorised over all sequences at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass
class BPE:
    n_base: int
    merges: list[tuple[int, int]]  # token n_base + i = merges[i][0] followed by merges[i][1]

    @property
    def vocab_size(self) -> int:
        return self.n_base + len(self.merges)

    def token_lengths(self) -> np.ndarray:
        lengths = np.ones(self.vocab_size, dtype=np.int64)
        for i, (a, b) in enumerate(self.merges):
            lengths[self.n_base + i] = lengths[a] + lengths[b]
        return lengths

    def expand(self, token: int) -> list[int]:
        if token < self.n_base:
            return [token]
        a, b = self.merges[token - self.n_base]
        return self.expand(a) + self.expand(b)

    def encode(self, sequence: Sequence[int]) -> list[int]:
        tokens, seq_ids = _flat([sequence])
        for i, pair in enumerate(self.merges):
            tokens, seq_ids = _merge(tokens, seq_ids, pair, self.n_base + i)
        return tokens.tolist()

    def boundaries(self, sequence: Sequence[int]) -> np.ndarray:
        """Step indices ``t`` (``0 < t < len``) where a token ends, i.e. a new skill starts."""
        ends = np.cumsum(self.token_lengths()[self.encode(sequence)])
        return ends[:-1]


def _flat(sequences) -> tuple[np.ndarray, np.ndarray]:
    tokens = np.concatenate([np.asarray(s, dtype=np.int64) for s in sequences]) if sequences else np.zeros(0, np.int64)
    seq_ids = (np.concatenate([np.full(len(s), i) for i, s in enumerate(sequences)]) if sequences
               else np.zeros(0, np.int64))
    return tokens, seq_ids


def _merge(tokens: np.ndarray, seq_ids: np.ndarray, pair: tuple[int, int], new: int):
    """Replace non-overlapping occurrences of ``pair`` (left to right) by ``new``."""
    if len(tokens) < 2:
        return tokens, seq_ids
    match = (tokens[:-1] == pair[0]) & (tokens[1:] == pair[1]) & (seq_ids[:-1] == seq_ids[1:])
    pos = np.flatnonzero(match)
    if len(pos) == 0:
        return tokens, seq_ids
    if pair[0] == pair[1]:
        # overlapping matches come in runs of consecutive positions: keep every other one
        run_start = np.concatenate([[True], np.diff(pos) != 1])
        run_id = np.cumsum(run_start) - 1
        first = pos[run_start][run_id]
        pos = pos[(pos - first) % 2 == 0]
    keep = np.ones(len(tokens), dtype=bool)
    keep[pos + 1] = False
    tokens = tokens.copy()
    tokens[pos] = new
    return tokens[keep], seq_ids[keep]


def learn_bpe(sequences: Sequence[Sequence[int]], n_base: int, vocab_size: int) -> BPE:
    tokens, seq_ids = _flat([s for s in sequences if len(s)])
    merges: list[tuple[int, int]] = []
    while n_base + len(merges) < vocab_size and len(tokens) >= 2:
        v = n_base + len(merges)
        same = seq_ids[:-1] == seq_ids[1:]
        codes = tokens[:-1][same] * v + tokens[1:][same]
        if len(codes) == 0:
            break
        counts = np.bincount(codes, minlength=v * v)
        if counts.max() < 2:  # no pair repeats: merging would only memorise
            break
        best = int(np.argmax(counts))  # ties: the smallest code, for determinism
        pair = (best // v, best % v)
        merges.append(pair)
        tokens, seq_ids = _merge(tokens, seq_ids, pair, v)
    return BPE(n_base, merges)
