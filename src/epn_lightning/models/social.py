"""Target-centred social tensors and convolutional social pooling (paper eqs. 15-17)."""

from collections.abc import Sequence

import torch
from torch import Tensor, nn


def scatter_to_grid(
    features: Tensor, sample: Tensor, cell: Tensor, batch_size: int, rows: int, cols: int
) -> Tensor:
    """Place per-vehicle features into a (B, C, H, W) grid; empty cells stay zero.

    features (N, C); sample (N,) in 0..B-1; cell (N,) flat `row * W + col`, or < 0 for "outside
    the grid" (dropped). Two vehicles in one cell are summed (deterministic index_put).
    """
    inside = cell >= 0  # (N,)
    grid = features.new_zeros(batch_size, rows * cols, features.shape[-1])  # (B, H*W, C)
    values = features * inside.unsqueeze(-1).to(features.dtype)  # (N, C)
    grid = grid.index_put((sample, cell.clamp(min=0)), values, accumulate=True)  # (B, H*W, C)
    return grid.view(batch_size, rows, cols, -1).permute(0, 3, 1, 2)  # (B, C, H, W)


def _pooled_length(size: int, kernel: int, padding: int) -> int:
    return (size + 2 * padding - kernel) // kernel + 1


def _conv_length(size: int, kernel: int) -> int:
    return size - kernel + 1


class SocialConv(nn.Module):
    """ReLU(Conv2(MaxPool(ReLU(Conv1(t))))): (B, C, H, W) -> (B, conv2_channels, H', W').

    Defaults follow CS-LSTM: conv1 3x3 -> 64 channels, max-pool 2x1 with padding (1, 0),
    conv2 3x1 -> 16 channels. `output_shape` gives (H', W') for a grid, e.g. 25x5 -> 10x3 and
    13x3 -> 4x1.
    """

    def __init__(
        self,
        in_channels: int,
        conv1_channels: int = 64,
        conv2_channels: int = 16,
        conv1_kernel: Sequence[int] = (3, 3),
        conv2_kernel: Sequence[int] = (3, 1),
        pool_kernel: Sequence[int] = (2, 1),
        pool_padding: Sequence[int] = (1, 0),
    ):
        super().__init__()
        self.conv1_kernel = tuple(conv1_kernel)
        self.conv2_kernel = tuple(conv2_kernel)
        self.pool_kernel = tuple(pool_kernel)
        self.pool_padding = tuple(pool_padding)
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, conv1_channels, self.conv1_kernel),
            nn.ReLU(),
            nn.MaxPool2d(self.pool_kernel, padding=self.pool_padding),
            nn.Conv2d(conv1_channels, conv2_channels, self.conv2_kernel),
            nn.ReLU(),
        )
        self.out_channels = conv2_channels

    def output_shape(self, rows: int, cols: int) -> tuple[int, int]:
        """(H', W') of the output for an H x W grid; raises if the grid is too small."""
        shape = []
        for axis, size in enumerate((rows, cols)):
            out = _conv_length(size, self.conv1_kernel[axis])
            out = _pooled_length(out, self.pool_kernel[axis], self.pool_padding[axis]) if out > 0 else out
            out = _conv_length(out, self.conv2_kernel[axis])
            if out < 1:
                raise ValueError(
                    f"grid {rows}x{cols} is too small for conv1 {self.conv1_kernel}, "
                    f"pool {self.pool_kernel}, conv2 {self.conv2_kernel}"
                )
            shape.append(out)
        return shape[0], shape[1]

    def forward(self, grid: Tensor) -> Tensor:
        return self.net(grid)  # (B, conv2_channels, H', W')

    def forward_cells(
        self, features: Tensor, sample: Tensor, cell: Tensor, batch_size: int, rows: int, cols: int
    ) -> Tensor:
        """`self(scatter_to_grid(features, sample, cell, batch_size, rows, cols))` without the
        dense conv1 over empty cells: (N, C) -> (B, conv2_channels, H', W').

        Conv1 (no padding, stride 1) of a grid is its bias plus, for every occupied cell, the
        kernel applied to that cell's features, stamped onto the output positions whose window
        covers the cell. That costs N stamps instead of B * (H-2) * (W-2) windows; a grid
        holds a few vehicles in 125 cells (and the plan grid one). Cells < 0 are dropped, and
        two vehicles in one cell add up, as in `scatter_to_grid`.
        """
        conv1 = self.net[0]
        kh, kw = conv1.kernel_size
        out_h, out_w = rows - kh + 1, cols - kw + 1
        channels_out = conv1.out_channels
        kernel = conv1.weight.permute(1, 2, 3, 0).reshape(conv1.in_channels, kh * kw * channels_out)
        stamps = (features @ kernel).view(-1, kh * kw, channels_out)  # (N, kh*kw, O)
        offsets = torch.arange(kh * kw, device=cell.device)  # (kh*kw,)
        out_row = (cell // cols).unsqueeze(1) - (offsets // kw).unsqueeze(0)  # (N, kh*kw)
        out_col = (cell % cols).unsqueeze(1) - (offsets % kw).unsqueeze(0)  # (N, kh*kw)
        covered = (cell >= 0).unsqueeze(1) & (out_row >= 0) & (out_row < out_h)
        covered &= (out_col >= 0) & (out_col < out_w)  # (N, kh*kw)
        flat = (sample.unsqueeze(1) * out_h + out_row) * out_w + out_col  # (N, kh*kw)
        flat = torch.where(covered, flat, 0)
        stamps = stamps * covered.unsqueeze(-1).to(stamps.dtype)  # (N, kh*kw, O)
        out = stamps.new_zeros(batch_size * out_h * out_w, channels_out)  # (B*H1*W1, O)
        out = out.index_add(0, flat.reshape(-1), stamps.reshape(-1, channels_out))
        out = out.view(batch_size, out_h, out_w, channels_out).permute(0, 3, 1, 2)  # (B, O, H1, W1)
        return self.net[1:](out + conv1.bias.view(1, -1, 1, 1))  # (B, conv2_channels, H', W')


class SocialPooling(nn.Module):
    """enc_social = flatten(MP2(concat(SocialConv(t_nei), SocialConv(t_plan)))), t_plan optional."""

    def __init__(
        self,
        nei_channels: int,
        plan_channels: int | None,
        rows: int,
        cols: int,
        conv1_channels: int = 64,
        conv2_channels: int = 16,
        conv1_kernel: Sequence[int] = (3, 3),
        conv2_kernel: Sequence[int] = (3, 1),
        pool_kernel: Sequence[int] = (2, 1),
        pool_padding: Sequence[int] = (1, 0),
    ):
        super().__init__()
        sizes = {
            "conv1_channels": conv1_channels,
            "conv2_channels": conv2_channels,
            "conv1_kernel": conv1_kernel,
            "conv2_kernel": conv2_kernel,
            "pool_kernel": pool_kernel,
            "pool_padding": pool_padding,
        }
        self.nei = SocialConv(nei_channels, **sizes)
        self.plan = SocialConv(plan_channels, **sizes) if plan_channels is not None else None
        self.pool = nn.MaxPool2d(tuple(pool_kernel), padding=tuple(pool_padding))
        conv_h, conv_w = self.nei.output_shape(rows, cols)
        out_h = _pooled_length(conv_h, pool_kernel[0], pool_padding[0])
        out_w = _pooled_length(conv_w, pool_kernel[1], pool_padding[1])
        channels = conv2_channels * (2 if self.plan is not None else 1)
        self.out_features = channels * out_h * out_w

    @property
    def branch_features(self) -> int:
        """Features one branch (neighbours or plan) contributes to enc_social."""
        return self.out_features // (2 if self.plan is not None else 1)

    def pool_branch(self, conv_map: Tensor) -> Tensor:
        """MP2 and flatten of one branch's map: (B, C2, H', W') -> (B, branch_features).

        MP2 pools each channel on its own, so pooling the branches apart and concatenating
        (neighbours first) equals pooling their channel concatenation.
        """
        return self.pool(conv_map).flatten(1)

    def forward(self, t_nei: Tensor, t_plan: Tensor | None = None) -> Tensor:
        """t_nei (B, C_nei, H, W), t_plan (B, C_plan, H, W) or None -> (B, out_features)."""
        maps = [self.nei(t_nei)]  # [(B, C2, H', W')]
        if self.plan is not None:
            if t_plan is None:
                raise ValueError("this social pooling was built with a plan tensor; t_plan is missing")
            maps.append(self.plan(t_plan))
        pooled = self.pool(torch.cat(maps, dim=1))  # (B, C2 * n, H'', W'')
        return pooled.flatten(1)  # (B, out_features)
