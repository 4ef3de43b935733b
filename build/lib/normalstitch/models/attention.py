"""Adaptive local feature aggregation: multi-head self-attention over a patch's points."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ATTENTION_SCALES", "PointSelfAttention"]

ATTENTION_SCALES = ("sqrt_k", "sqrt_d", "learnable")


class PointSelfAttention(nn.Module):
    """Multi-head scaled dot-product self-attention across all K points of a patch.

    The paper's layer is ``concat_i(softmax(Q_i K_i^T / sqrt(K)) V_i) W``; the authors'
    code wraps it in a post-LayerNorm transformer-encoder layer with a 2048-wide
    feed-forward block and a learnable temperature. Both are reachable:

    - ``scale="sqrt_k"``: logits divided by ``sqrt(num points)`` (the paper's formula,
      with K read from the input at run time), ``"sqrt_d"``: by ``sqrt(head width)``
      (standard transformer), ``"learnable"``: multiplied by a learned positive
      temperature initialised at ``1 / sqrt(head width)``.
    - ``residual_norm=True``: ``x = LayerNorm(x + attn(x))`` (post-LN); ``False``: the
      paper's ``x = attn(x)``.
    - ``feedforward_dim > 0``: adds the encoder's feed-forward block (ReLU), with
      residual + LayerNorm when ``residual_norm``.

    Args:
        dim: feature width C (divisible by ``num_heads``).
        num_heads: number of heads.
        scale: ``"sqrt_k"``, ``"sqrt_d"`` or ``"learnable"``.
        feedforward_dim: hidden width of the feed-forward block; 0 disables it.
        residual_norm: residual connections with post-LayerNorm.
        dropout: dropout on the attention weights and block outputs (training only).
    """

    def __init__(
        self,
        dim: int = 192,
        num_heads: int = 8,
        scale: str = "learnable",
        feedforward_dim: int = 0,
        residual_norm: bool = True,
        dropout: float = 0.0,
    ):
        super().__init__()
        if num_heads < 1 or dim % num_heads != 0:
            raise ValueError(
                f"PointSelfAttention: dim={dim} must be divisible by num_heads={num_heads}"
            )
        if scale not in ATTENTION_SCALES:
            raise ValueError(f"PointSelfAttention: scale must be one of {ATTENTION_SCALES}, got {scale!r}")
        if feedforward_dim < 0:
            raise ValueError(f"PointSelfAttention: feedforward_dim must be >= 0, got {feedforward_dim}")
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.scale = scale
        self.dropout = dropout
        self.residual_norm = residual_norm
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)  # the paper's W
        if scale == "learnable":
            # log-parametrised so the temperature stays positive
            self.log_temperature = nn.Parameter(torch.tensor(-0.5 * math.log(self.head_dim)))
        self.norm1 = nn.LayerNorm(dim) if residual_norm else None
        self.ff: nn.Sequential | None = None
        if feedforward_dim > 0:
            self.ff = nn.Sequential(
                nn.Linear(dim, feedforward_dim),
                nn.ReLU(),
                nn.Dropout(dropout),
                nn.Linear(feedforward_dim, dim),
            )
        self.norm2 = nn.LayerNorm(dim) if residual_norm and self.ff is not None else None
        self.drop = nn.Dropout(dropout)

    def attend(self, x: Tensor) -> Tensor:
        """The multi-head attention alone (heads concatenated, projected by W).

        Args:
            x: (B, K, C) point features.

        Returns:
            (B, K, C) aggregated features.
        """
        batch, num_points, dim = x.shape
        qkv = self.qkv(x).view(batch, num_points, 3, self.num_heads, self.head_dim)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, H, K, D)
        if self.scale == "sqrt_k":
            scale = 1.0 / math.sqrt(num_points)
        elif self.scale == "sqrt_d":
            scale = 1.0 / math.sqrt(self.head_dim)
        else:
            # SDPA takes a float scale only, so a learned one is folded into q
            q = q * self.log_temperature.exp().to(q.dtype)
            scale = 1.0
        heads = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.dropout if self.training else 0.0, scale=scale
        )
        return self.proj(heads.transpose(1, 2).reshape(batch, num_points, dim))

    def forward(self, x: Tensor) -> Tensor:
        """Aggregates features over the patch.

        Args:
            x: (B, K, C) point features.

        Returns:
            (B, K, C) aggregated features.
        """
        if x.ndim != 3 or x.shape[-1] != self.num_heads * self.head_dim:
            raise ValueError(
                f"PointSelfAttention: expected (B, K, {self.num_heads * self.head_dim}) "
                f"features, got shape {tuple(x.shape)}"
            )
        attended = self.drop(self.attend(x))
        x = self.norm1(x + attended) if self.norm1 is not None else attended
        if self.ff is not None:
            fed = self.drop(self.ff(x))
            x = self.norm2(x + fed) if self.norm2 is not None else fed
        return x
