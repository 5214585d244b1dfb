"""A training run's config: TrainConfig (one field per command-line flag, its help text beside it) and the
named recipes (PRESETS) a run may start from."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..data.episode import CAMERAS
from ..data.pointcloud import PointCloudConfig


class TrainError(Exception):
    """Bad input to training or to the policy; ``main`` prints it as one ``error:`` line."""


# Named CPU recipes, sized by wall budget at ~4.5 s per step on 2 cores (width 64, 8 episodes per step).
PRESETS = {"cpu2h": dict(num_steps=1800, warmup_steps=100, save_every=100, log_every=10),   # one task
           "cpu4h": dict(num_steps=3000, warmup_steps=100, save_every=100, log_every=10),   # several tasks
           # several tasks, starting from a single-task checkpoint (--init): RESULTS.md, multitask3
           "cpu4h-warm": dict(num_steps=1000, warmup_steps=100, save_every=100, log_every=10),
           # the 18 tasks, from multitask3.pt (--init), in stages of at most 2.4 h each (RESULTS.md, multitask18):
           # stage 1 --init checkpoints/multitask3.pt; stage k+1 --resume, or --init <stage k's export> --init-continue
           # max_window 4: <= 32 keysteps per step (the 18 tasks' episodes have up to 14; with the default 12 a
           # step took ~44 s on a 2-core AVX2 CPU); 3,300 steps: ~13 s each there, ~14 h with validation
           # (2,400 until step 900 of the shipped run: RESULTS.md says why it was lengthened);
           # the head reads the rotation locally, in 5-degree Euler bins (RESULTS.md: turn_tap learns its
           # rotation in 400 steps with it, not with the paper's pooled quaternion), and the heatmap loss
           # supervises where the position heatmap looks (turn_tap: 36 % -> 68 % with it); the position MSE
           # x 100 (from step 1,300 of the shipped run): at 1 its trunk gradient was ~1/50 of the heatmap KL.s and the
           # rotation's, so the offsets from the heatmap's points went unlearnt (RESULTS.md)
           "mt18": dict(num_steps=3300, warmup_steps=100, save_every=100, log_every=10, val_every=300,
                        rotation_local=True, rotation_bins=72, heatmap_loss=1.0, position_loss=100.0,
                        max_window=4, stop_after_hours=2.4)}

# A stage continued from an exported checkpoint (--init-continue) has no optimiser state: its learning rate
# ramps from 0 back to the schedule's over this many steps, as Adam's moments are rebuilt.
REWARM_STEPS = 20

# Fields a resumed run may take from the command line: where and how fast it runs, where it stops, what it
# logs, and where its schedule ends (--num-steps, one the run has not reached: the learning rate follows the
# new end from the next step on). Everything else (data, model, warm-up, seed, validation) is the run's own.
RESUME_MAY_CHANGE = ("out", "resume", "stop_after", "stop_after_hours", "device", "precision", "num_workers",
                     "precompute_geometry", "cache_root", "log_every", "num_steps")
# ... of which these are taken only when the command line gives them (else the run's own: its preset's)
RESUME_KEEPS_UNLESS_GIVEN = ("stop_after_hours", "num_steps")


def flag(name: str) -> str:
    """A TrainConfig field's command-line flag: ``stop_after`` -> ``--stop-after``."""
    return "--" + name.replace("_", "-")


def option(default, help: str):
    """A TrainConfig field: its default and its ``--help`` text (``metadata["help"]``)."""
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class TrainConfig:
    datasets: list[str] = option([], "dataset directories (DIR/<task> from demo_gen) or point-cloud cache "
                                     "directories, one per task")
    out: str = option("runs/polarnet", "run directory: last.pt, step_<N>.pt, tb/ (TensorBoard), val.jsonl")
    cache_root: str = option("", "where point-cloud caches are built ('' = inside each dataset directory)")
    # point cloud (ablation switches of PointCloudConfig)
    cameras: list[str] = option(list(CAMERAS), "cameras merged into the point cloud")
    use_rgb: bool = option(True, "colour features")
    use_normal: bool = option(True, "normal features")
    use_height: bool = option(True, "height-above-table feature")
    origin: str = option("gripper", "point-cloud origin: gripper | center")
    remove_table: bool = option(True, "drop table points (except table tasks)")
    remove_background: bool = option(True, "crop to the workspace box")
    npoints: int = option(2048, "points sampled per keystep")
    # model
    width: int = option(64, "PointNeXt width (64 = the paper's PointNeXt-S c64)")
    num_layers: int = option(2, "fusion transformer layers")
    text_encoder: str = option("minilm", "minilm (offline default) | clip")
    text_encoder_path: str = option("", "local directory or cached hub name")  # "" = the encoder's default
    # the paper's head has no collision output
    collision_head: bool = option(True, "also predict the ignore-collisions flag, trained like the open state")
    rotation_bins: int = option(0, "0 = regress a quaternion (the paper's head); n = classify each Euler angle into "
                                   "n bins (72 = 5 degrees, as PerAct and the reference code's discrete option)")
    rotation_local: bool = option(False, "the rotation/open head also reads the decoder features under the "
                                         "position heatmap (not in the paper, which reads the max-pooled ones only)")
    heatmap_loss: float = option(0.0, "weight of a loss on the position heatmap itself: KL from a Gaussian about the "
                                      "target position over the cloud's points (0 = the paper's configs: "
                                      "position MSE only)")
    heatmap_sigma: float = option(0.02, "that Gaussian's standard deviation (m)")
    position_loss: float = option(1.0, "weight of the position MSE (m^2; 1 = the paper's), e.g. 100 = the MSE in "
                                       "decimetres^2, beside the heatmap and rotation-bin terms whose scale is ~1")
    # optimisation
    num_steps: int = option(100_000, "training steps (the schedule decays to zero at this step)")
    batch_episodes: int = option(8, "episodes per step and rank; each gives a window of <= max-window keysteps")
    max_window: int = option(12, "keysteps per episode window")
    lr: float = option(5e-4, "peak learning rate (AdamW)")
    warmup_steps: int = option(2000, "linear warm-up steps")
    weight_decay: float = option(0.001, "AdamW weight decay (not on biases)")
    grad_clip: float = option(5.0, "gradient-norm clip")
    seed: int = option(2023, "seed of the data order and of the initialisation")
    # validation
    val_datasets: list[str] = option([], "held-out dataset or cache directories, validated every --val-every steps")
    val_fraction: float = option(0.0, "hold out this fraction of each dataset's episodes (its last ones) for "
                                      "validation instead")
    val_every: int = option(0, "steps between validations (0 = at every checkpoint)")
    # running
    device: str = option("auto", "auto | cpu | cuda")
    precision: str = option("auto", "auto = bf16 autocast on CUDA and on CPUs with native bf16")  # | fp32 | bf16
    num_workers: int = option(1, "data-loader worker processes")  # they also compute the geometry
    # FPS / ball query / 3-NN in the loader instead of the forward
    precompute_geometry: bool = option(True, "sampling/grouping indices in the loader")
    save_every: int = option(2000, "steps between checkpoints (last.pt and step_<N>.pt)")
    log_every: int = option(50, "steps between TensorBoard logs")
    stop_after: int = option(0, "end this run after this step (checkpoint saved; the schedule is still num-steps "
                                "long; --resume goes on); 0 = at num-steps")
    init: str = option("", "start from this checkpoint's weights (a run's or an exported one; same model config); "
                           "the optimizer, schedule and step start afresh; a resumed run keeps its own")
    init_continue: bool = option(
        False, "with --init: start at the checkpoint's step and wall time and continue its schedule (the same "
               "--num-steps, or another one it has not reached, given by --num-steps or --preset), the next "
               "stage of a staged recipe where the run directory is gone; the optimizer starts afresh, its "
               f"learning rate ramped back over {REWARM_STEPS} steps")
    stop_after_hours: float = option(0.0, "end this run (checkpoint saved) once it has trained this many hours "
                                          "(pauses left out); a stage of a long recipe; 0 = no limit")
    resume: bool = option(
        False, "continue the run in OUT from OUT/last.pt with its own data, model and schedule (leave those flags "
               "out; one that contradicts the run is an error); only " + ", ".join(
                   flag(n) for n in RESUME_MAY_CHANGE if n not in ("out", "resume")) + " may change")
    preset: str = option("", "named recipe: " + "; ".join(f"{k} = {v}" for k, v in PRESETS.items()))

    def pointcloud(self) -> PointCloudConfig:
        return PointCloudConfig(tuple(self.cameras), self.use_rgb, self.use_normal, self.use_height,
                                self.origin, self.remove_table, self.remove_background, npoints=self.npoints)
