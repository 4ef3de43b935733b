"""Streaming stitcher: patch predictions arrive chunk by chunk, memory stays O(N)."""

from __future__ import annotations

from typing import Any

import torch

from normalstitch.stitching._checks import check_candidates
from normalstitch.stitching.mean import check_mean_scores, mean_result, outer_terms
from normalstitch.stitching.result import StitchResult

STRATEGIES = ("select", "mean")
# Marks "no candidate yet"; larger than any real slot, so it loses every 'amin'.
_NO_SLOT = torch.iinfo(torch.int64).max


class Stitcher:
    """Accumulates patch predictions of one cloud and stitches them on :meth:`result`.

    ``select`` keeps, per point, the best score, its slot and its normal (5 numbers and an
    int64); ``mean`` keeps the packed ``sum w n n^T``, ``sum w n`` and ``sum w`` (10 numbers).
    The result equals :func:`stitch_select` / :func:`stitch_mean` on the concatenation of
    all chunks, whatever the chunking, provided every slot index is used once (ties in
    ``select`` go to the lowest slot, across chunks too).

    Args:
        num_points: size ``N`` of the cloud.
        strategy: ``"select"`` (the paper's best candidate) or ``"mean"``.
        device: where the accumulators live; chunks are moved there.
    """

    def __init__(
        self, num_points: int, strategy: str = "select", device: torch.device | str = "cpu"
    ) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
        if isinstance(num_points, bool) or not isinstance(num_points, int) or num_points < 0:
            raise ValueError(f"num_points must be a non-negative int, got {num_points!r}")
        self.num_points = num_points
        self.strategy = strategy
        self.device = torch.device(device)
        self.reset()

    def reset(self) -> None:
        """Forgets every candidate seen so far."""
        n, dev = self.num_points, self.device
        self.num_slots = 0  # next automatic slot offset
        if self.strategy == "select":
            self._score = torch.full((n,), -torch.inf, device=dev)
            self._slot = torch.full((n,), _NO_SLOT, dtype=torch.int64, device=dev)
            self._normal = torch.full((n, 3), torch.nan, device=dev)
        else:
            self._sums6 = torch.zeros(n, 6, device=dev)
            self._oriented = torch.zeros(n, 3, device=dev)
            self._weight = torch.zeros(n, device=dev)

    def update(
        self, patch_idx: Any, normals: Any, scores: Any, slot_offset: int | None = None
    ) -> None:
        """Adds one chunk of patches.

        Args:
            patch_idx: (C, K) int64 indices into the cloud.
            normals: (C, K, 3) predicted normals.
            scores: (C, K) candidate scores (``mean``: finite and non-negative).
            slot_offset: flat slot index of this chunk's first candidate, i.e. ``K`` times
                the index of its first patch in the whole patch set. ``None`` continues
                after the last chunk, which is right when chunks arrive in order.

        Raises:
            ValueError: on bad shapes, out-of-range indices, bad scores or a negative offset.
        """
        idx, nrm, sc = check_candidates(patch_idx, normals, scores, self.num_points, self.device)
        offset = self.num_slots if slot_offset is None else int(slot_offset)
        if offset < 0:
            raise ValueError(f"slot_offset must be >= 0, got {offset}")
        self.num_slots = max(self.num_slots, offset + idx.numel())
        if idx.numel() == 0:
            return
        if self.strategy == "select":
            self._update_select(idx, nrm, sc, offset)
        else:
            check_mean_scores(sc)
            terms6, terms3 = outer_terms(nrm, sc)
            self._sums6.index_add_(0, idx, terms6)
            self._oriented.index_add_(0, idx, terms3)
            self._weight.index_add_(0, idx, sc)

    def _update_select(
        self, idx: torch.Tensor, nrm: torch.Tensor, sc: torch.Tensor, offset: int
    ) -> None:
        # Everything below is in place and touches only the chunk's points: O(C*K) per
        # update, no O(N) temporaries, so many small chunks on a huge cloud stay cheap.
        old = self._score[idx]
        self._score.scatter_reduce_(0, idx, sc, reduce="amax", include_self=True)
        new = self._score[idx]
        # A strictly better score invalidates the stored slot; an equal one competes with it.
        self._slot[idx[new > old]] = _NO_SLOT
        slots = torch.arange(offset, offset + idx.numel(), device=self.device)
        cand = sc == new
        self._slot.scatter_reduce_(0, idx[cand], slots[cand], reduce="amin", include_self=True)
        win = cand & (self._slot[idx] == slots)
        self._normal[idx[win]] = nrm[win]

    def state(self) -> dict[str, torch.Tensor]:
        """The accumulators, e.g. to all-gather them across processes.

        Returns:
            ``{"score" (N,), "slot" (N,), "normal" (N, 3)}`` for ``select``, ``{"sums6"
            (N, 6), "oriented" (N, 3), "weight" (N,)}`` for ``mean`` (live tensors, no copy).
        """
        if self.strategy == "select":
            return {"score": self._score, "slot": self._slot, "normal": self._normal}
        return {"sums6": self._sums6, "oriented": self._oriented, "weight": self._weight}

    def merge_state(self, other: dict[str, torch.Tensor]) -> None:
        """Folds in another stitcher's :meth:`state` for the same cloud and strategy.

        The result is that of one stitcher that saw both candidate sets, provided the two
        used disjoint slot indices (equal slots on equal scores keep this stitcher's).

        Args:
            other: the other stitcher's :meth:`state`.

        Raises:
            ValueError: if the keys or shapes do not match this stitcher.
        """
        mine = self.state()
        if set(other) != set(mine):
            raise ValueError(
                f"cannot merge a state with keys {sorted(other)} into a {self.strategy!r} "
                f"stitcher (keys {sorted(mine)})"
            )
        for key, value in mine.items():
            if tuple(other[key].shape) != tuple(value.shape):
                raise ValueError(
                    f"state {key!r} has shape {tuple(other[key].shape)}, expected "
                    f"{tuple(value.shape)} (num_points={self.num_points})"
                )
        other = {k: v.to(self.device) for k, v in other.items()}
        if self.strategy == "mean":
            for key, value in mine.items():
                value += other[key]
            return
        score, slot = other["score"], other["slot"]
        take = (score > self._score) | ((score == self._score) & (slot < self._slot))
        self._score[take] = score[take]
        self._slot[take] = slot[take]
        self._normal[take] = other["normal"][take]

    def result(self) -> StitchResult:
        """Stitches what has been seen so far (the accumulators are left untouched).

        Returns:
            :class:`StitchResult` on the stitcher's device.
        """
        if self.strategy == "mean":
            return mean_result(self._sums6, self._oriented, self._weight)
        covered = self._slot != _NO_SLOT
        normals = self._normal.clone()
        normals[~covered] = torch.nan
        best_slot = torch.where(covered, self._slot, -1)
        return StitchResult(normals=normals, covered=covered, best_slot=best_slot)
