"""Many copies of one network evaluated as one set of batched matmuls (one copy per seed).

K seeds of a run train K actors and 2K critics of the same architecture. Evaluating them one
after the other costs K small matmuls per layer; stacking their weights into ``[M, out, in]``
tensors turns every layer into one ``baddbmm``, which keeps the CPU's matrix units (AMX) and a
GPU busy. The per-copy modules stay usable: their parameters are re-pointed at views of the
stacked storage, so an optimiser step on the stack is what every copy then computes with (the
real-environment collectors act with them).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_oscar.agents.networks import FlatConcatMLP, concat_flat

__all__ = ["StackedMLP"]


class StackedMLP(nn.Module):
    """``M`` :class:`FlatConcatMLP` of one architecture as one module with ``[M, ...]`` weights.

    ``forward(*inputs)`` takes inputs with a leading member dim ``M`` (``[M, *batch, *event]``)
    and returns ``[M, *batch, out]``: member ``m`` computes exactly what ``members[m]`` would.

    Args:
        members: the networks to stack; their current values become the stack's, and their
            parameters become views of it (tied: training the stack trains them).
    """

    def __init__(self, members: Sequence[FlatConcatMLP]) -> None:
        super().__init__()
        if not members:
            raise ValueError("StackedMLP needs at least one member network")
        template = members[0]
        shapes = [tuple(p.shape) for p in template.parameters()]
        for i, member in enumerate(members):
            if [tuple(p.shape) for p in member.parameters()] != shapes or (
                member.event_dims != template.event_dims
            ):
                raise ValueError(f"member {i} does not have the architecture of member 0")
        self.n_members = len(members)
        self.event_dims = list(template.event_dims)
        # layer plan: ("linear", index) / ("norm", index, eps) / ("module", module)
        self._plan: list[tuple] = []
        weights, biases = [], []
        n_linear = n_norm = 0
        for layer in template.net:
            if isinstance(layer, nn.Linear):
                self._plan.append(("linear", n_linear))
                n_linear += 1
            elif isinstance(layer, nn.LayerNorm):
                self._plan.append(("norm", n_norm, float(layer.eps)))
                n_norm += 1
            elif any(True for _ in layer.parameters()):
                raise TypeError(f"StackedMLP cannot stack a {type(layer).__name__} with parameters")
            else:
                self._plan.append(("module", layer))
        linears = [[m for m in member.net if isinstance(m, nn.Linear)] for member in members]
        norms = [[m for m in member.net if isinstance(m, nn.LayerNorm)] for member in members]
        with torch.no_grad():
            for j in range(n_linear):
                # weights stored transposed, [M, in, out], so baddbmm reads them contiguously
                weights.append(torch.stack([ls[j].weight.T for ls in linears]).contiguous())
                biases.append(torch.stack([ls[j].bias for ls in linears]).unsqueeze(1))
            self.weights = nn.ParameterList(weights)
            self.biases = nn.ParameterList(biases)
            self.norm_weights = nn.ParameterList(
                [torch.stack([ns[j].weight for ns in norms]).unsqueeze(1) for j in range(n_norm)]
            )
            self.norm_biases = nn.ParameterList(
                [torch.stack([ns[j].bias for ns in norms]).unsqueeze(1) for j in range(n_norm)]
            )
        for m, member in enumerate(members):
            self._tie(m, member)

    def _tie(self, m: int, member: FlatConcatMLP) -> None:
        """Point ``member``'s parameters at member ``m`` of the stack (shared storage)."""
        linears = [layer for layer in member.net if isinstance(layer, nn.Linear)]
        norms = [layer for layer in member.net if isinstance(layer, nn.LayerNorm)]
        for j, layer in enumerate(linears):
            layer.weight.data = self.weights[j].data[m].T
            layer.bias.data = self.biases[j].data[m, 0]
        for j, layer in enumerate(norms):
            layer.weight.data = self.norm_weights[j].data[m, 0]
            layer.bias.data = self.norm_biases[j].data[m, 0]

    def forward(
        self, *inputs: torch.Tensor, detach: bool = False, dtype: torch.dtype | None = None
    ) -> torch.Tensor:
        """Every member on its slice of ``inputs``.

        Args:
            inputs: ``[M, *batch, *event]`` each.
            detach: use the parameters' values only (no gradient reaches them; it still
                reaches the inputs), as a loss does for the critics in the actor's loss.
            dtype: compute dtype (e.g. ``torch.bfloat16``): parameters and activations are
                cast to it for the whole network, gradients flow back to the parameters in
                their own dtype (master weights), and the output comes back in it too.
        """
        compute = dtype or self.weights[0].dtype

        def value(p: torch.Tensor) -> torch.Tensor:
            return (p.detach() if detach else p).to(compute)

        x = concat_flat(inputs, self.event_dims).to(compute)
        if x.shape[0] != self.n_members:
            raise ValueError(
                f"inputs lead with {x.shape[0]} members, the stack holds {self.n_members}"
            )
        batch = x.shape[1:-1]
        h = x.reshape(self.n_members, -1, x.shape[-1])
        for step in self._plan:
            if step[0] == "linear":
                j = step[1]
                h = torch.baddbmm(value(self.biases[j]), h, value(self.weights[j]))
            elif step[0] == "norm":
                j, eps = step[1], step[2]
                h = F.layer_norm(h, h.shape[-1:], eps=eps)
                h = torch.addcmul(value(self.norm_biases[j]), h, value(self.norm_weights[j]))
            else:
                h = step[1](h)
        return h.to(self.weights[0].dtype).reshape(self.n_members, *batch, h.shape[-1])
