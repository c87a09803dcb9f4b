"""Running observation normaliser: ``clip((x - mean) / sqrt(var + eps), -clip, clip)`` per feature.

The statistics are the mean and population variance of every sample folded in so far, merged batch by batch with
the parallel-variance formula (Chan, Golub and LeVeque): for running ``(n_a, mean_a, M2_a)`` and a batch
``(n_b, mean_b, M2_b)``, ``n = n_a + n_b``, ``delta = mean_b - mean_a``, ``mean = mean_a + delta · n_b / n``,
``M2 = M2_a + M2_b + delta² · n_a · n_b / n``, ``var = M2 / n``. They are kept in float64 (a float32 mean stops
moving once the count passes ~1e7 samples); a batch's sums accumulate in float64 from its float32 values (its
``M2`` from the float32 deviations about its mean, so relative precision ~1e-7), and the float32 copies the forward
pass reads are refreshed after each update and on load.

Only the learner calls :meth:`ObsNormalizer.update`, on rollout data; in eval mode (``.eval()``) it is frozen and
:meth:`update` does nothing. A batch is reduced on the device with no host syncs; with several processes the batch
count, sum and squared deviations are all-reduced (two passes: the global batch mean first), so every rank holds
the statistics of the union of the ranks' batches.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

__all__ = ["ObsNormalizer"]


class ObsNormalizer(nn.Module):
    """Per-feature running mean/variance normaliser with clipping.

    Attributes:
        feature_dim: Features normalised.
        clip: Bound of the normalised output (``None``: no clipping).
        epsilon: Added to the variance before the square root.
        count: Samples folded in so far, float64 scalar (persistent buffer).
        mean_running: Running mean, float64, shape [feature_dim] (persistent buffer).
        var_running: Running population variance, float64, shape [feature_dim] (persistent buffer; 1 while empty).
        mean: float32 copy of ``mean_running`` the forward pass uses (non-persistent buffer).
        std: float32 ``sqrt(var_running + epsilon)`` (non-persistent buffer).
    """

    STATISTICS = ("count", "mean_running", "var_running")
    """Names of the persistent statistics: float64, never rounded or averaged with network weights."""

    def __init__(self, feature_dim: int, *, clip: float | None = 5.0, epsilon: float = 1e-2,
                 device: torch.device | str = "cpu") -> None:
        """An empty normaliser: ``x / sqrt(1 + epsilon)``, clipped, until the first update."""
        super().__init__()
        self.feature_dim = feature_dim
        self.clip = clip
        self.epsilon = epsilon
        self.register_buffer("count", torch.zeros((), dtype=torch.float64, device=device))
        self.register_buffer("mean_running", torch.zeros(feature_dim, dtype=torch.float64, device=device))
        self.register_buffer("var_running", torch.ones(feature_dim, dtype=torch.float64, device=device))
        self.register_buffer("mean", torch.zeros(feature_dim, device=device), persistent=False)
        self.register_buffer("std", torch.ones(feature_dim, device=device), persistent=False)
        self._refresh()
        self.register_load_state_dict_post_hook(lambda module, _keys: module._refresh())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` of shape [..., feature_dim] (same shape and dtype out)."""
        y = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        return y if self.clip is None else y.clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: torch.Tensor, *, mask: torch.Tensor | None = None,
               reduce_sum: Callable[[torch.Tensor], None] | None = None) -> None:
        """Fold a batch into the statistics (no-op in eval mode).

        Args:
            x: Samples, shape [..., feature_dim]; masked-out rows may hold anything, NaN included.
            mask: Which rows count, bool, shape ``x.shape[:-1]`` (``None``: all).
            reduce_sum: In-place sum over processes (e.g. ``DistributedContext.all_reduce_sum_``); ``None``:
                this process's batch only.
        """
        if not self.training:
            return
        x = x.reshape(-1, self.feature_dim)
        keep = torch.ones(x.shape[0], 1, dtype=torch.bool, device=x.device) if mask is None else mask.reshape(-1, 1)
        # Sums accumulate in float64 without a float64 copy of the batch; torch.where (not multiplication) keeps NaN
        # in masked-out rows out of them.
        head = torch.cat([keep.sum(dtype=torch.float64).reshape(1),
                          torch.where(keep, x, 0.0).sum(0, dtype=torch.float64)])
        if reduce_sum is not None:
            reduce_sum(head)
        batch_count = head[0]
        batch_mean = head[1:] / batch_count.clamp(min=1.0)
        deviation = torch.where(keep, x - batch_mean.to(x.dtype), 0.0)
        batch_m2 = deviation.square().sum(0, dtype=torch.float64)
        if reduce_sum is not None:
            reduce_sum(batch_m2)
        total = self.count + batch_count
        delta = batch_mean - self.mean_running
        share = batch_count / total.clamp(min=1.0)
        m2 = self.var_running * self.count + batch_m2 + delta.square() * self.count * share
        has_data = total > 0.0
        self.mean_running.copy_(torch.where(has_data, self.mean_running + delta * share, self.mean_running))
        self.var_running.copy_(torch.where(has_data, m2 / total.clamp(min=1.0), self.var_running))
        self.count.copy_(total)
        self._refresh()

    def _refresh(self) -> None:
        """Recompute the float32 forward-pass buffers from the float64 statistics."""
        with torch.no_grad():
            self.mean.copy_(self.mean_running)
            self.std.copy_((self.var_running + self.epsilon).sqrt())

    def extra_repr(self) -> str:
        return f"feature_dim={self.feature_dim}, clip={self.clip}, epsilon={self.epsilon}"
