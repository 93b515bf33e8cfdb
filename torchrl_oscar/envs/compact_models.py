"""Imagined transitions whose models are stored as compact deviations from the ball centre.

OSCAR's networks read ``s ‖ vec(W)``, so an imagined replay buffer that feeds them keeps the
model with every transition, twice (``"W"`` and ``("next", "W")``, the same model: the one
that stepped it). On Acrobot that is 2 × 336 float32, 2688 bytes a row, 5.4 GB for 10 seeds ×
200 000 rows. :class:`CompactModels` keeps one float16 (or bfloat16) deviation ``W − Ŵ`` and
the index of the centre ``Ŵ`` it was drawn around: 676 bytes a row. It is exact when the
sampler rounds its draws' deviations to that dtype (``ModelSampler(deviation_dtype=...)``):
then ``W − Ŵ`` is a float16 number, recovered from the stored row, and ``W = Ŵ + δ`` is
re-created as the networks saw it when the transition was imagined.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from torchrl_oscar.modules.sampler import ModelSampler

__all__ = ["CENTER_INDEX_KEY", "DEVIATION_KEY", "CompactModels"]

#: a stored row's model deviation ``W − Ŵ`` (``deviation_dtype``, ``[p_S, d]``)
DEVIATION_KEY = "W_deviation"
#: a stored row's centre: an index into the transform's table of centres (int32)
CENTER_INDEX_KEY = "W_center_index"
_MODEL_KEYS = ("W", ("next", "W"))


class CompactModels(Transform):
    """A replay-buffer transform: on ``extend`` each transition's model is stored as its
    deviation from the ball centre of the sampler that drew it; on ``sample`` ``"W"`` and
    ``("next", "W")`` are re-created from it.

    A buffer extended with it must receive transitions drawn around ``sampler``'s current
    centre (as :class:`~torchrl_oscar.envs.Imagination` does: it stores each imagined step
    right after making it, and the ball is refit between Dyna phases only). The centres of
    past phases stay in a table (one ``[p_S, d]`` per centre, saved in the transform's state)
    so rows of older phases re-create their own models.

    Args:
        sampler: the model sampler whose draws are stored; its ``deviation_dtype`` is the
            storage dtype and must be set (otherwise the store would round what the
            networks saw).

    Raises:
        ValueError: ``sampler`` has no ``deviation_dtype``; on ``extend``, a transition
            whose ``"W"`` and ``("next", "W")`` differ (one model per transition is stored),
            or a model the stored row would not re-create exactly (not drawn around the
            sampler's current centre with a rounded deviation).

    Examples:
        >>> from torchrl_oscar import ConfidenceBall, ModelSampler
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from tensordict import TensorDict
        >>> ball = ConfidenceBall(n_features=4, n_states=2)
        >>> ball.update(torch.randn(50, 4), torch.randn(50, 2))
        >>> sampler = ModelSampler(ball, scale=0.1, deviation_dtype="float16", seed=0)
        >>> w = sampler.sample(3)
        >>> rows = TensorDict({"W": w, ("next", "W"): w.clone()}, batch_size=[3])
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=3)
        >>> buffer = buffer.append_transform(CompactModels(sampler))
        >>> _ = buffer.extend(rows)
        >>> buffer.storage[:3]["W_deviation"].dtype
        torch.float16
        >>> bool(torch.equal(buffer[:3]["W"], w))  # indexing, as sampling, re-creates W
        True
    """

    def __init__(self, sampler: ModelSampler) -> None:
        if sampler.deviation_dtype is None:
            raise ValueError(
                "CompactModels needs a sampler whose draws are rounded to the storage dtype "
                "(ModelSampler(deviation_dtype='float16' or 'bfloat16')); this one has "
                "deviation_dtype=None, so storing its models compactly would round them"
            )
        super().__init__(in_keys=[], out_keys=[])
        self._current_center = sampler.current_center  # a bound method: no submodule
        self.deviation_dtype = sampler.deviation_dtype
        self._table: torch.Tensor | None = None  # [n_centres, p_S, d], oldest first

    # ------------------------------------------------------------------ extend
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        model = tensordict.get("W")
        if not torch.equal(model, tensordict.get(("next", "W"))):
            raise ValueError(
                "CompactModels stores one model per transition, but this batch's 'W' and "
                "('next', 'W') differ"
            )
        center = self._current_center().to(model.device)
        table = self._table
        if table is not None:
            table = table.to(center.device)  # e.g. restored on the CPU, run on a GPU
        if table is None or not torch.equal(center, table[-1]):
            new = center.detach().unsqueeze(0)  # a refit: a new phase's centre
            table = new.clone() if table is None else torch.cat([table, new])
        self._table = table
        index = len(table) - 1
        deviation = (model - center).to(self.deviation_dtype)
        if not torch.equal(center + deviation.to(center.dtype), model):
            raise ValueError(
                "CompactModels cannot re-create these models exactly from the current ball "
                f"centre and a {self.deviation_dtype} deviation: they were not drawn around it "
                "by a sampler that rounds its deviations (ModelSampler(deviation_dtype=...))"
            )
        out = tensordict.exclude(*_MODEL_KEYS)
        out.set(DEVIATION_KEY, deviation)
        out.set(
            CENTER_INDEX_KEY,
            torch.full(tensordict.batch_size, index, dtype=torch.int32, device=model.device),
        )
        return out

    # ------------------------------------------------------------------ sample
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        deviation = tensordict.get(DEVIATION_KEY)
        table = self._table = self.centers.to(deviation.device)
        model = table[tensordict.get(CENTER_INDEX_KEY).long()] + deviation.to(table.dtype)
        out = tensordict.exclude(DEVIATION_KEY, CENTER_INDEX_KEY)
        out.set("W", model)
        out.set(("next", "W"), model.clone())
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("CompactModels is a replay-buffer transform, not an env transform")

    @property
    def centers(self) -> torch.Tensor:
        """The table of centres, ``[n_phases, p_S, d]`` (one per centre stored)."""
        if self._table is None:
            raise RuntimeError("CompactModels has stored no rows yet; nothing to re-create")
        return self._table

    # ---------------------------------------------------------- checkpointing
    def get_extra_state(self) -> dict[str, Any]:
        return {"centers": None if self._table is None else self._table.cpu()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        centers = state["centers"]
        self._table = None if centers is None else torch.as_tensor(centers)

    def extra_repr(self) -> str:
        n = 0 if self._table is None else len(self._table)
        return f"deviation_dtype={self.deviation_dtype}, centers={n}"
