"""The training objective: masked MSE of the normalised targets, plus an optional forward-kinematics position
loss computed in torch (differentiable rotation decoding and FK). Used by generator/train.py only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from generator.bvh import Motion
from generator.checkpoint import Normaliser
from generator.presets import REPRESENTATION_WIDTH, Preset
from generator.targets import euler_to_matrices


def _axis_matrix(angle_rad: torch.Tensor, axis: str) -> torch.Tensor:
    c, s = torch.cos(angle_rad), torch.sin(angle_rad)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    rows = {
        "X": ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        "Y": ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        "Z": ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)  # (..., 3, 3)


def torch_matrices(y: torch.Tensor, orders: Sequence[str], representation: str) -> torch.Tensor:
    """De-normalised output (B, T, J * width) -> (B, T, J, 3, 3); intrinsic Euler as in BVH."""
    B, T, _ = y.shape
    r = y.reshape(B, T, len(orders), REPRESENTATION_WIDTH[representation])
    if representation == "sixd":
        a = torch.nn.functional.normalize(r[..., :3], dim=-1)  # the two columns, as rotations.matrix_to_sixd
        b = r[..., 3:]
        b = torch.nn.functional.normalize(b - (a * b).sum(-1, keepdim=True) * a, dim=-1)
        return torch.stack([a, b, torch.linalg.cross(a, b)], dim=-1)
    if representation == "quat":
        w, x, yy, z = torch.nn.functional.normalize(r, dim=-1).unbind(-1)
        return torch.stack(
            [
                torch.stack([1 - 2 * (yy * yy + z * z), 2 * (x * yy - w * z), 2 * (x * z + w * yy)], -1),
                torch.stack([2 * (x * yy + w * z), 1 - 2 * (x * x + z * z), 2 * (yy * z - w * x)], -1),
                torch.stack([2 * (x * z - w * yy), 2 * (yy * z + w * x), 1 - 2 * (x * x + yy * yy)], -1),
            ],
            -2,
        )
    out = r.new_empty(B, T, len(orders), 3, 3)
    rad = torch.deg2rad(r)
    groups: dict[str, list[int]] = {}
    for j, order in enumerate(orders):
        groups.setdefault(order, []).append(j)
    for order, idx in groups.items():
        t = torch.as_tensor(idx, device=y.device)
        a = rad[:, :, t]
        out[:, :, t] = (
            _axis_matrix(a[..., 0], order[0])
            @ _axis_matrix(a[..., 1], order[1])
            @ _axis_matrix(a[..., 2], order[2])
        )
    return out


def torch_fk(local: torch.Tensor, translations: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    """Local rotations (B, T, J, 3, 3) + per-joint translations (J, 3) -> positions (B, T, J, 3), root at 0.

    Joints are in file order, so every parent comes before its children; the loop is over joints only.
    """
    world_r: list[torch.Tensor] = []
    world_p: list[torch.Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            world_r.append(local[:, :, j])
            world_p.append(local.new_zeros(local.shape[:2] + (3,)))
        else:
            world_r.append(world_r[p] @ local[:, :, j])
            world_p.append(world_p[p] + world_r[p] @ translations[j])
    return torch.stack(world_p, dim=2)


@dataclass(frozen=True)
class FKPose:
    """What the position loss poses predictions on: the template's local rotations, per-joint translations
    and parents, and which joints the network predicts (their rotations replace the template's)."""

    template: torch.Tensor  # (J, 3, 3)
    translations: torch.Tensor  # (J, 3): offsets or the joints' position channels
    parents: list[int]
    joints: torch.Tensor  # (Jp,) indices of the predicted joints

    @classmethod
    def of(cls, template: Motion, joints: Sequence[int], device: torch.device) -> FKPose:
        """From the one-frame template pose of training."""
        skeleton = template.skeleton
        local = euler_to_matrices(template.rotations_deg(), list(skeleton.rotation_orders))
        return cls(
            template=torch.as_tensor(local[0], dtype=torch.float32, device=device),
            translations=torch.as_tensor(template.positions()[0], dtype=torch.float32, device=device),
            parents=[int(p) for p in skeleton.parents],
            joints=torch.as_tensor(joints, device=device),
        )


class Objective:
    """Masked MSE of normalised targets, plus the weighted FK position loss when asked for."""

    def __init__(self, preset: Preset, norm: Normaliser, orders: Sequence[str], fk: FKPose | None):
        self.rep, self.weight, self.norm, self.orders, self.fk = (
            preset.target.representation, preset.target.fk_loss_weight, norm, orders, fk
        )  # fmt: skip

    def positions(self, y_norm: torch.Tensor) -> torch.Tensor:
        """Normalised outputs (B, T, n_out) -> FK joint positions (B, T, J, 3) on the template pose."""
        if self.fk is None:
            raise RuntimeError("positions() needs the FK pose: this objective has no position loss")
        y = y_norm * self.norm.output_std + self.norm.output_mean
        local = self.fk.template.expand(y.shape[0], y.shape[1], -1, -1, -1).clone()  # (B, T, J, 3, 3)
        local[:, :, self.fk.joints] = torch_matrices(y, self.orders, self.rep)
        return torch_fk(local, self.fk.translations, self.fk.parents)  # (B, T, J, 3)

    def __call__(
        self, pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, int]:
        """-> (sum of per-frame losses over real frames, number of real frames)."""
        m = mask[..., None].to(pred.dtype)
        per_frame = (((pred - target) ** 2) * m).mean(dim=-1)  # (B, T)
        if self.weight > 0:
            with torch.no_grad():
                true_pos = self.positions(target)
            d = (self.positions(pred) - true_pos) / self.norm.position_scale
            per_frame = per_frame + self.weight * (d * d).sum(-1).mean(-1) / 3.0
        return (per_frame * mask).sum(), int(mask.sum())
