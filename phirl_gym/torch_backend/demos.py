"""Annotated demos packed once into flat tensors, from which each shaping step gathers its demos.

A demo's states ``s_0..s_T`` carry progress ``p_k`` at boundaries ``b_0 < ... < b_K``. Packing (once per
demo, when it is added) keeps, demo after demo: the states of every annotated step
(``s_{b_0} .. s_{b_K - 1}``, the rows fed to ``g``), the boundary states (fed to ``h``), and the targets of
the losses, which depend only on the annotations: ``σ(κΔp̂_k)`` per segment, ``σ(κ(Δp̂_i − Δp̂_j))`` per
segment pair ``i < j`` and ``σ(κ(p̂_j − p̂_i))`` per boundary pair ``i < j`` of one demo (``p̂ = p/100``).
:meth:`DemoBank.select` then gathers any list of demos (repeats allowed) with a few index operations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from phirl_gym import _core


def ragged_arange(starts: torch.Tensor, counts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The ranges ``starts[i] .. starts[i] + counts[i]`` one after the other, and the range of each element.

    Args:
        starts: ``(n,)`` int64 first element of each range.
        counts: ``(n,)`` int64 lengths.

    Returns:
        ``(flat, owner)``: the concatenated ranges and, for each of their elements, its ``i``.
    """
    owner = torch.repeat_interleave(torch.arange(counts.numel()), counts)
    first = torch.cumsum(counts, 0) - counts
    flat = starts[owner] + torch.arange(owner.numel()) - first[owner]
    return flat, owner


def _offsets(counts: torch.Tensor) -> torch.Tensor:
    """Exclusive cumulative sum: where each of consecutive blocks of ``counts`` elements starts."""
    return torch.cumsum(counts, 0) - counts


@dataclass(frozen=True)
class StepDemos:
    """The demos of one shaping step, on the device; every index is local to the step.

    ``S`` segments, ``P`` segment pairs and ``Q`` boundary pairs over ``n_demos`` demos.
    """

    g_states: torch.Tensor
    """``(R, D)`` raw states of every annotated step, demo after demo."""
    row_segment: torch.Tensor
    """``(R,)`` segment of each row."""
    segment_demo: torch.Tensor
    """``(S,)`` demo of each segment."""
    r_target: torch.Tensor
    """``(S,)`` eq. 5 target of each segment."""
    segment_gains: torch.Tensor
    """``(S,)`` ``Δp̂`` of each segment (eq. 5, ``shape_form`` "corr")."""
    seg_pairs: tuple[torch.Tensor, torch.Tensor]
    """``(P,)`` and ``(P,)``: segments ``i < j`` of one demo."""
    rr_target: torch.Tensor
    """``(P,)`` eq. 6 target of each segment pair."""
    boundary_states: torch.Tensor
    """``(B, D)`` raw state at every boundary, demo after demo."""
    boundary_pairs: tuple[torch.Tensor, torch.Tensor]
    """``(Q,)`` and ``(Q,)``: boundaries ``i < j`` of one demo."""
    phi_target: torch.Tensor
    """``(Q,)`` eq. 7 target of each boundary pair."""
    boundary_levels: torch.Tensor
    """``(B,)`` ``p̂`` at every boundary (eq. 7 over every pair of the step, ``phi_pairs`` "all")."""
    span_states: torch.Tensor
    """``(R + n_demos, D)`` raw states of every annotated span, its last state included (demo ``d``'s
    row ``r`` of ``g_states`` is row ``r + d`` here; ``shape_target`` "f")."""
    successful: torch.Tensor
    """Indices of the step's successful demos (final progress >= the success threshold)."""
    failed: torch.Tensor
    """Indices of the step's other demos."""

    @property
    def n_segments(self) -> int:
        """``S``."""
        return int(self.segment_demo.shape[0])

    @property
    def n_demos(self) -> int:
        """Demos in the step."""
        return int(self.successful.shape[0] + self.failed.shape[0])


@dataclass
class _Packed:
    """Per-demo blocks of a packing: counts per demo, and the flat arrays those counts partition."""

    rows: list[np.ndarray]
    span_rows: list[np.ndarray]
    seg_len: list[np.ndarray]
    dp: list[np.ndarray]
    seg_pairs: list[tuple[np.ndarray, np.ndarray]]
    boundary_rows: list[np.ndarray]
    p_hat: list[np.ndarray]
    boundary_pairs: list[tuple[np.ndarray, np.ndarray]]
    final_progress: list[np.float32]


def _pack(demos: Sequence[_core.AnnotatedDemo]) -> _Packed:
    """One pass over new demos: their arrays in the blocks the bank keeps (progress maths in float32)."""
    packed = _Packed([], [], [], [], [], [], [], [], [])
    for demo in demos:
        states, b, progress = demo.arrays()
        p_hat = progress / np.float32(100.0)
        k = b.shape[0] - 1
        packed.rows.append(states[b[0] : b[-1]])
        packed.span_rows.append(states[b[0] : b[-1] + 1])
        packed.seg_len.append(np.diff(b))
        packed.dp.append(p_hat[1:] - p_hat[:-1])
        packed.seg_pairs.append(np.triu_indices(k, 1))
        packed.boundary_rows.append(states[b])
        packed.p_hat.append(p_hat)
        packed.boundary_pairs.append(np.triu_indices(k + 1, 1))
        packed.final_progress.append(progress[-1])
    return packed


class DemoBank:
    """Every annotated demo of a trainer, packed: the dataset's and the online ones, in the core's order.

    Global demo indices are the core's: the dataset's demos first, then the online ones, each kind in the
    order added (adding dataset demos after online ones shifts the online indices, as in the core).

    Args:
        obs_dim: Width of one state.
        progress_scale: ``κ`` of the targets.
        success_threshold: Final progress from which a demo counts as successful (eq. 8).
        device: Where states and targets live (index bookkeeping stays on the CPU).
        dtype: Dtype of states and targets.
    """

    def __init__(
        self,
        obs_dim: int,
        progress_scale: float,
        success_threshold: float,
        device: torch.device,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        # float32, as the core compares and multiplies them.
        self.kappa = np.float32(progress_scale)
        self.success_threshold = np.float32(success_threshold)
        self.device, self.dtype = device, dtype
        zeros = torch.zeros(0, dtype=torch.int64)
        self._data, self._online = zeros, zeros  # bank position of each dataset / online demo
        # Per demo (bank position): first and count of rows, segments, boundaries, segment pairs, pairs.
        self._start = {key: zeros for key in ("rows", "span", "segs", "bnds", "spairs", "bpairs")}
        self._count = dict(self._start)
        self._seg_len = zeros
        self._pairs = {key: (zeros, zeros) for key in ("spairs", "bpairs")}  # local to their demo
        self._success = torch.zeros(0, dtype=torch.bool)
        empty = torch.zeros(0, dtype=dtype, device=device)
        self._g_states = torch.zeros((0, obs_dim), dtype=dtype, device=device)
        self._boundary_states = self._g_states
        self._span_states = self._g_states
        self._targets = {key: empty for key in ("r", "rr", "phi")}
        self._levels = empty  # p̂ at every boundary
        self._gains = empty  # Δp̂ of every segment

    def __len__(self) -> int:
        return int(self._data.numel() + self._online.numel())

    @property
    def counts(self) -> tuple[int, int]:
        """How many dataset demos and how many online ones it holds (the sampler's ``n_data, n_online``)."""
        return int(self._data.numel()), int(self._online.numel())

    def add(self, demos: Sequence[_core.AnnotatedDemo], online: bool) -> None:
        """Pack validated demos and append them (``online``: annotated policy rollouts)."""
        if not demos:
            return
        packed = _pack(demos)
        positions = torch.arange(self.n_packed, self.n_packed + len(demos))
        if online:
            self._online = torch.cat([self._online, positions])
        else:
            self._data = torch.cat([self._data, positions])
        self._append_index(packed)
        self._append_tensors(packed)

    @property
    def n_packed(self) -> int:
        """Demos packed so far."""
        return int(self._success.numel())

    def _append_index(self, packed: _Packed) -> None:
        counts = {
            "rows": [len(r) for r in packed.rows],
            "span": [len(r) for r in packed.span_rows],
            "segs": [len(s) for s in packed.seg_len],
            "bnds": [len(p) for p in packed.p_hat],
            "spairs": [len(i) for i, _ in packed.seg_pairs],
            "bpairs": [len(i) for i, _ in packed.boundary_pairs],
        }
        for key, new in counts.items():
            new_counts = torch.tensor(new, dtype=torch.int64)
            total = int(self._count[key].sum())
            self._start[key] = torch.cat([self._start[key], total + _offsets(new_counts)])
            self._count[key] = torch.cat([self._count[key], new_counts])
        self._seg_len = torch.cat([self._seg_len, torch.from_numpy(np.concatenate(packed.seg_len))])
        for key, pairs in (("spairs", packed.seg_pairs), ("bpairs", packed.boundary_pairs)):
            old_i, old_j = self._pairs[key]
            new_i = torch.from_numpy(np.concatenate([i for i, _ in pairs]).astype(np.int64))
            new_j = torch.from_numpy(np.concatenate([j for _, j in pairs]).astype(np.int64))
            self._pairs[key] = (torch.cat([old_i, new_i]), torch.cat([old_j, new_j]))
        success = torch.from_numpy(np.array(packed.final_progress) >= self.success_threshold)
        self._success = torch.cat([self._success, success])

    def _append_tensors(self, packed: _Packed) -> None:
        kappa = self.kappa
        r = [kappa * dp for dp in packed.dp]
        rr = [kappa * (dp[i] - dp[j]) for dp, (i, j) in zip(packed.dp, packed.seg_pairs, strict=True)]
        phi = [kappa * (p[j] - p[i]) for p, (i, j) in zip(packed.p_hat, packed.boundary_pairs, strict=True)]
        for key, logits in (("r", r), ("rr", rr), ("phi", phi)):
            new = torch.sigmoid(torch.from_numpy(np.concatenate(logits))).to(self.device, self.dtype)
            self._targets[key] = torch.cat([self._targets[key], new])
        self._g_states = torch.cat([self._g_states, self._to_device(packed.rows)])
        self._span_states = torch.cat([self._span_states, self._to_device(packed.span_rows)])
        self._boundary_states = torch.cat([self._boundary_states, self._to_device(packed.boundary_rows)])
        self._levels = torch.cat([self._levels, self._to_device(packed.p_hat)])
        self._gains = torch.cat([self._gains, self._to_device(packed.dp)])

    @property
    def all_span_states(self) -> torch.Tensor:
        """Raw states of every demo's annotated span: dataset demos first, then online ones.

        The order in which the core's warm-up feeds its normaliser.
        """
        position = torch.cat([self._data, self._online])
        rows, _ = ragged_arange(self._start["span"][position], self._count["span"][position])
        return self._span_states[self._dev(rows)]

    def _to_device(self, arrays: list[np.ndarray]) -> torch.Tensor:
        return torch.from_numpy(np.concatenate(arrays)).to(self.device, self.dtype)

    def select(self, indices: Sequence[int]) -> StepDemos:
        """Gather the demos at global ``indices`` (valid, non-empty; repeats count twice) for one step."""
        position = torch.cat([self._data, self._online])[torch.as_tensor(indices, dtype=torch.int64)]
        part = {
            key: ragged_arange(start[position], self._count[key][position])
            for key, start in self._start.items()
        }
        segs, segment_demo = part["segs"]
        row_segment = torch.repeat_interleave(torch.arange(segs.numel()), self._seg_len[segs])
        pairs = {}
        for key, block in (("spairs", "segs"), ("bpairs", "bnds")):
            flat, owner = part[key]
            offset = _offsets(self._count[block][position])[owner]
            i, j = self._pairs[key]
            pairs[key] = (self._dev(i[flat] + offset), self._dev(j[flat] + offset))
        success = self._success[position]
        return StepDemos(
            g_states=self._g_states[self._dev(part["rows"][0])],
            row_segment=self._dev(row_segment),
            segment_demo=self._dev(segment_demo),
            r_target=self._targets["r"][self._dev(segs)],
            segment_gains=self._gains[self._dev(segs)],
            seg_pairs=pairs["spairs"],
            rr_target=self._targets["rr"][self._dev(part["spairs"][0])],
            boundary_states=self._boundary_states[self._dev(part["bnds"][0])],
            boundary_pairs=pairs["bpairs"],
            phi_target=self._targets["phi"][self._dev(part["bpairs"][0])],
            boundary_levels=self._levels[self._dev(part["bnds"][0])],
            span_states=self._span_states[self._dev(part["span"][0])],
            successful=self._dev(torch.nonzero(success).squeeze(1)),
            failed=self._dev(torch.nonzero(~success).squeeze(1)),
        )

    def _dev(self, index: torch.Tensor) -> torch.Tensor:
        return index.to(self.device)


__all__ = ["DemoBank", "StepDemos", "ragged_arange"]
