"""A moving average of a module's weights, kept beside them in training and deployed in their place.

After each optimiser iteration the average moves towards the weights by ``max(1 - decay, 1 / n)``, ``n`` the
iterations averaged so far: the plain mean of the first ``1 / (1 - decay)`` iterates, exponential after that (the
start is not biased towards the initial weights). Non-float entries of the state dict (counters) are copied. The
average never acts in training; it is what is evaluated and shipped, often steadier than the last iterate when the
updates are noisy (DAgger's labels, PPO's advantages; measured in ``docs/results/README.md``). It is deployed with
the current observation normaliser, whose statistics the earlier iterates in it were trained under only in part;
late in training, when an average is taken, they move little.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["WeightAverage"]


class WeightAverage:
    """The moving average of ``module.state_dict()``, or of its entries under a name prefix.

    Attributes:
        decay: Decay per update, in [0, 1).
        prefix: Only state-dict entries whose names start with it are averaged (``""``: all).
        weights: The average, one tensor per averaged entry, by its name in the module's state dict (on its device).
        count: Updates averaged so far.
    """

    def __init__(self, module: nn.Module, decay: float, *, prefix: str = "") -> None:
        """Start the average at the module's current weights (``count`` 0: the first update replaces them)."""
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"the decay of a moving average must lie in [0, 1), got {decay}")
        self.decay = decay
        self.prefix = prefix
        self.weights = {name: value.detach().clone() for name, value in self._entries(module)}
        if not self.weights:
            raise ValueError(f"the module has no state-dict entry under {prefix!r} to average")
        self.count = 0

    def _entries(self, module: nn.Module):
        return ((name, value) for name, value in module.state_dict().items() if name.startswith(self.prefix))

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        """Fold the module's current weights into the average."""
        self.count += 1
        rate = max(1.0 - self.decay, 1.0 / self.count)
        for name, value in self._entries(module):
            average = self.weights[name]
            if average.is_floating_point() and rate < 1.0:
                average.lerp_(value, rate)
            else:
                average.copy_(value)

    def state_dict(self) -> dict[str, Any]:
        """``weights`` (cloned), ``count`` and ``decay``: the checkpoint entry."""
        return {"weights": {name: value.clone() for name, value in self.weights.items()}, "count": self.count,
                "decay": self.decay}

    def load_state_dict(self, state: Mapping[str, Any] | None, module: nn.Module) -> None:
        """Restore a :meth:`state_dict` (whatever its decay: this average keeps its own); with ``state`` ``None`` (a
        checkpoint that kept none) start over from ``module``'s weights at the next update."""
        source = state["weights"] if state is not None else dict(self._entries(module))
        if source.keys() != self.weights.keys():
            raise ValueError("the saved moving average holds other entries than this one")
        for name, value in source.items():
            self.weights[name].copy_(value)
        self.count = int(state["count"]) if state is not None else 0

    def averaged_copy(self, module: nn.Module) -> nn.Module:
        """A copy of ``module`` (frozen at the call) with the average in place of its averaged entries."""
        averaged = copy.deepcopy(module)
        averaged.load_state_dict(dict(module.state_dict(), **self.weights))
        return averaged
