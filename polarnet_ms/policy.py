"""A trained PolarNet as a policy: keystep observation + instruction -> absolute world-frame action.

    policy = PolarNetPolicy.from_checkpoint("runs/x/last.pt")          # CPU by default
    action = policy.act(keystep, instruction, step_id, task="close_jar")
    # (9,) [x, y, z, qx, qy, qz, qw, open, ignore_collisions]; (8,) from a checkpoint without the
    # collision head (pose and open state only, as the paper's model)

Preprocessing is ``polarnet_ms.data.pointcloud`` with the checkpoint's config, as in training. ``task``
selects the table rule (the task's ``keeps_table_points``, as the checkpoint recorded it); it defaults to
the checkpoint's task when it was trained on one. The 2048-point sample is drawn from a generator seeded per
call with ``(seed, step_id)``.

``precision="auto"`` runs the network's matrix multiplies in bfloat16 (autocast) where the hardware
has native bf16 (CUDA, or CPUs with AVX512-BF16/AMX): ~1.6x faster on this CPU, predictions within
~0.2 mm and ~0.005 (quaternion components) of float32. ``"fp32"`` turns it off.
"""

from __future__ import annotations

import numpy as np
import torch

from .checkpoint import CheckpointError, load_checkpoint
from .data.episode import Keystep
from .data.pointcloud import PointCloudConfig, process_keystep, sample_points
from .model.polarnet import PolarNet, PolarNetConfig
from .model.text_encoder import TextEncoder
from .precision import use_bf16
from .task_facts import keeps_table_points


class PolarNetPolicy:
    def __init__(self, model: PolarNet, pc: PointCloudConfig, text_encoder: dict, tasks: list[str],
                 device: str = "cpu", seed: int = 0, precision: str = "auto",
                 keeps_table: dict[str, bool] | None = None):
        self.model = model.to(device).eval()
        self.pc, self.text_spec, self.tasks = pc, text_encoder, tasks
        self.keeps_table = dict(keeps_table or {})  # task -> keeps_table_points; absent: the task's class says
        self.device, self.seed = torch.device(device), seed
        self.bf16 = use_bf16(precision, self.device)
        self._encoder: TextEncoder | None = None
        self._text: dict[str, torch.Tensor] = {}

    @classmethod
    def from_checkpoint(cls, path: str, device: str = "cpu", seed: int = 0,
                        precision: str = "auto") -> "PolarNetPolicy":
        ck = load_checkpoint(path)
        try:
            model = PolarNet(PolarNetConfig.from_dict(ck["model_config"]))
            model.load_state_dict(ck["model"])
        except (TypeError, KeyError, RuntimeError) as e:
            raise CheckpointError(f"checkpoint {path} does not match this model code: "
                                  f"{str(e).splitlines()[0]}") from None
        pc = dict(ck["pointcloud"], cameras=tuple(ck["pointcloud"]["cameras"]))
        return cls(model, PointCloudConfig(**pc), ck["text_encoder"], ck["tasks"], device, seed, precision,
                   ck.get("keeps_table_points"))

    def tokens(self, instruction: str) -> torch.Tensor:
        """(L, D) token features, encoded once per string."""
        if instruction not in self._text:
            if self._encoder is None:
                self._encoder = TextEncoder(self.text_spec["name"], self.text_spec["path"] or None)
            self._text[instruction] = self._encoder.one(instruction)
        return self._text[instruction]

    @torch.inference_mode()
    def act(self, keystep: Keystep, instruction: str, step_id: int, task: str | None = None) -> np.ndarray:
        if task is None:
            if len(set(self.tasks)) != 1:
                raise ValueError(f"checkpoint was trained on {sorted(set(self.tasks))}: pass task=")
            task = self.tasks[0]
        cloud = process_keystep(keystep, keeps_table_points(task, self.keeps_table.get(task)), self.pc)
        rng = np.random.default_rng([self.seed, step_id])
        fts = torch.from_numpy(sample_points(cloud.fts, self.pc.npoints, rng))[None]   # (1, N, C)
        state = torch.tensor([[*keystep.tcp_pose, keystep.gripper_open]], dtype=torch.float32)  # (1, 8)
        txt = self.tokens(instruction)[None]                                            # (1, L, D)
        d = self.device
        with torch.autocast(d.type, dtype=torch.bfloat16, enabled=self.bf16):
            out = self.model(fts.to(d), torch.from_numpy(cloud.center)[None].to(d),
                             torch.tensor([cloud.radius], dtype=torch.float32, device=d),
                             torch.tensor([step_id], device=d), state.to(d), txt.to(d),
                             torch.ones(txt.shape[:2], dtype=torch.bool, device=d))
        out = {k: v.float() for k, v in out.items()}
        flags = [float(out["open_logit"][0] > 0)]
        if "collision_logit" in out:
            flags.append(float(out["collision_logit"][0] > 0))
        quat = out["quat"][0].double().cpu().numpy()
        return np.concatenate([out["pos"][0].cpu().numpy(), quat / np.linalg.norm(quat), flags]).astype(np.float64)
