"""PolarNet's training loss and the errors of a prediction against the next keystep (validation, reports)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..model.rotation import euler_bins


def heatmap_target(points: torch.Tensor, goal: torch.Tensor, sigma: float) -> torch.Tensor:
    """points (B, N, 3) m, goal (B, 3) m -> (B, N) log-probabilities of a Gaussian of ``sigma`` metres about the
    goal, normalised over the cloud's points (its mass on the points nearest the goal wherever that is)."""
    d2 = (points - goal.unsqueeze(1)).square().sum(-1)                  # (B, N) m^2
    return F.log_softmax(-d2 / (2 * sigma * sigma), dim=-1)


def loss_terms(out: dict, target: torch.Tensor, heatmap_weight: float = 0.0, heatmap_sigma: float = 0.02,
               position_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """target (B, 9) [xyz m, quat xyzw, open, ignore_collisions] -> the loss's terms, weighted: ``pos``
    (``position_weight`` x position MSE, m^2), ``rot`` (sign-symmetric quaternion MSE, or the Euler bins'
    cross-entropy), ``open`` (BCE), ``collision`` (BCE, with the collision head: weighted as the open state)
    and, with ``heatmap_weight`` > 0, ``heatmap``: that times KL(goal || heatmap), the goal a
    ``heatmap_target`` about the target position (not in the paper's configs)."""
    pos = position_weight * F.mse_loss(out["pos"], target[:, :3])
    q, q_gt = out["quat"], target[:, 3:7]
    if "rot_logits" in out:   # Euler bins: cross-entropy per angle, averaged over the three
        logits = out["rot_logits"]                                          # (B, 3, bins)
        rot = F.cross_entropy(logits.flatten(0, 1), euler_bins(q_gt, logits.shape[-1]).flatten())
    else:
        rot = torch.minimum(((q - q_gt) ** 2).mean(-1), ((q + q_gt) ** 2).mean(-1)).mean()
    opn = F.binary_cross_entropy_with_logits(out["open_logit"], target[:, 7])
    terms = {"pos": pos, "rot": rot, "open": opn}
    if heatmap_weight:
        goal = heatmap_target(out["points"], target[:, :3], heatmap_sigma)
        terms["heatmap"] = heatmap_weight * F.kl_div(out["heatmap_log"], goal, log_target=True, reduction="batchmean")
    if "collision_logit" in out:
        terms["collision"] = F.binary_cross_entropy_with_logits(out["collision_logit"], target[:, 8])
    return terms


def polarnet_loss(out: dict, target: torch.Tensor, heatmap_weight: float = 0.0,
                  heatmap_sigma: float = 0.02, position_weight: float = 1.0) -> tuple[torch.Tensor, dict]:
    """The sum of :func:`loss_terms` and each term's value."""
    terms = loss_terms(out, target, heatmap_weight, heatmap_sigma, position_weight)
    return sum(terms.values()), {k: v.item() for k, v in terms.items()}


def action_errors(pos: torch.Tensor, quat: torch.Tensor, opened: torch.Tensor, target: torch.Tensor,
                  ignore: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """pos (B, 3) m, quat (B, 4) xyzw, opened (B,) 0/1, target (B, 9) [xyz, quat, open, ignore_collisions],
    ignore (B,) 0/1 or None -> per keystep: position error (cm), rotation error (degrees, geodesic,
    sign-symmetric), open state correct (0/1), collision flag correct (0/1, with ``ignore``)."""
    err = (pos.float() - target[:, :3]).norm(dim=-1) * 100
    dot = (F.normalize(quat.float(), dim=-1) * F.normalize(target[:, 3:7], dim=-1)).sum(-1).abs().clamp(max=1.0)
    errors = {"pos_cm": err, "rot_deg": torch.rad2deg(2 * torch.acos(dot)),
              "open_acc": (opened.float() == target[:, 7]).float()}
    if ignore is not None:
        errors["collision_acc"] = (ignore.float() == target[:, 8]).float()
    return errors


def prediction_errors(out: dict, target: torch.Tensor) -> dict[str, torch.Tensor]:
    """:func:`action_errors` of the network's output (open, ignore collisions = positive logit), and
    ``heatmap_cm``: the error (cm) of the heatmap's mean point, the position without the per-point offsets."""
    ignore = out["collision_logit"] > 0 if "collision_logit" in out else None
    errors = action_errors(out["pos"], out["quat"], out["open_logit"] > 0, target, ignore)
    centroid = (out["heatmap"].float().unsqueeze(-1) * out["points"].float()).sum(1)     # (B, 3) m
    return {**errors, "heatmap_cm": (centroid - target[:, :3]).norm(dim=-1) * 100}


def error_summary(errs: dict[str, torch.Tensor]) -> dict[str, float]:
    """Per-keystep errors (:func:`action_errors`) -> their means and medians, and the number of keysteps."""
    summary = {"pos_cm_mean": float(errs["pos_cm"].mean()), "pos_cm_median": float(errs["pos_cm"].median()),
               "rot_deg_mean": float(errs["rot_deg"].mean()), "rot_deg_median": float(errs["rot_deg"].median()),
               "open_acc": float(errs["open_acc"].mean()), "keysteps": int(len(errs["pos_cm"]))}
    if "collision_acc" in errs:
        summary["collision_acc"] = float(errs["collision_acc"].mean())
    if "heatmap_cm" in errs:
        summary["heatmap_cm_median"] = float(errs["heatmap_cm"].median())
    return summary
