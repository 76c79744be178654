"""Per-step displacement errors and the choice of one trajectory per sample (best-of-k, most likely)."""

from dataclasses import dataclass

import torch
from torch import Tensor

from epn_lightning.metrics.names import PROTOCOLS as PROTOCOLS
from epn_lightning.metrics.names import RULES, Protocol, Rule
from epn_lightning.metrics.names import protocol_label as protocol_label


def pointwise_errors(pred: Tensor, target: Tensor) -> Tensor:
    """Euclidean distance per step, broadcasting leading dims: (..., T, 2), (..., T, 2) -> (..., T)."""
    return torch.linalg.vector_norm(pred - target, dim=-1)


def ade_upto(errors: Tensor, step: int) -> Tensor:
    """Mean error over steps 0..step inclusive: (..., T) -> (...)."""
    return errors[..., : step + 1].mean(dim=-1)


def fde_at(errors: Tensor, step: int) -> Tensor:
    """Error at one step: (..., T) -> (...)."""
    return errors[..., step]


def _check_shapes(pred: Tensor, target: Tensor) -> None:
    if target.dim() != 3 or target.shape[-1] != 2:
        raise ValueError(f"target must be (B, T, 2), got {tuple(target.shape)}")
    if pred.dim() not in (3, 4) or pred.shape[-1] != 2:
        raise ValueError(f"pred must be (B, K, T, 2) or (B, T, 2), got {tuple(pred.shape)}")
    if pred.shape[0] != target.shape[0] or pred.shape[-2] != target.shape[-2]:
        raise ValueError(
            f"pred {tuple(pred.shape)} and target {tuple(target.shape)} disagree on batch or time size"
        )


def select_trajectory(
    pred: Tensor,
    target: Tensor,
    probs: Tensor | None = None,
    protocol: Protocol = "best_of_k",
    rule: Rule = "ade",
) -> Tensor:
    """One trajectory per sample: (B, K, T, 2) or (B, T, 2) -> (B, T, 2).

    best_of_k: the mode with the lowest ADE over the full horizon (`rule="ade"`) or the lowest
    error at the last step (`rule="fde"`); ties go to the lower mode index.
    most_likely: argmax of `probs` (B, K); required when K > 1.
    A (B, T, 2) prediction is unimodal and returned unchanged.
    """
    _check_shapes(pred, target)
    if pred.dim() == 3:
        return pred
    batch, k = pred.shape[:2]
    if protocol == "best_of_k":
        if rule not in RULES:
            raise ValueError(f"unknown selection rule {rule!r}; expected one of {RULES}")
        errors = pointwise_errors(pred, target.unsqueeze(1))  # (B, K, T)
        last = errors.shape[-1] - 1
        score = ade_upto(errors, last) if rule == "ade" else fde_at(errors, last)  # (B, K)
        index = score.argmin(dim=1)  # (B,)
    elif protocol == "most_likely":
        if probs is None:
            if k > 1:
                raise ValueError(f"protocol 'most_likely' needs probs (B, K) for K = {k} modes")
            return pred[:, 0]
        if probs.shape != (batch, k):
            raise ValueError(f"probs must be (B, K) = {(batch, k)}, got {tuple(probs.shape)}")
        index = probs.argmax(dim=1)  # (B,)
    else:
        raise ValueError(f"unknown protocol {protocol!r}; expected 'best_of_k' or 'most_likely'")
    return pred[torch.arange(batch, device=pred.device), index]  # (B, T, 2)


@dataclass(frozen=True)
class Selection:
    """One batch's predictions and the trajectory the protocol chose per sample, computed once
    and read by every metric of a collection."""

    pred: Tensor  # (B, K, T, 2) every mode (K = 1 for a unimodal prediction)
    selected: Tensor  # (B, T, 2) the chosen trajectory
    target: Tensor  # (B, T, 2)
    errors: Tensor  # (B, T) Euclidean error of `selected` per step
    groups: Tensor | None = None  # (B, G) bool: membership of the breakdown groups, if given


def select_batch(
    pred: Tensor,
    target: Tensor,
    probs: Tensor | None = None,
    protocol: Protocol = "best_of_k",
    rule: Rule = "ade",
    groups: Tensor | None = None,
) -> Selection:
    """`select_trajectory` once for a batch, detached: (B, K, T, 2) | (B, T, 2) -> Selection."""
    pred, target = pred.detach(), target.detach()
    selected = select_trajectory(
        pred, target, None if probs is None else probs.detach(), protocol=protocol, rule=rule
    )  # (B, T, 2)
    modes = pred if pred.dim() == 4 else pred.unsqueeze(1)  # (B, K, T, 2)
    return Selection(modes, selected, target, pointwise_errors(selected, target), groups)
