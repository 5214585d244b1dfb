"""The dataset: ManiSkill's trajectory layout plus keystep observations (docs/DATASET.md).

``DIR/<task>/trajectory.h5`` + ``trajectory.json`` hold every kept demo. While a run is in progress
(or was interrupted) each finished demo is a shard in ``DIR/<task>/parts/`` (one ManiSkill-format
file per episode, written atomically); :func:`merge_parts` folds them into the trajectory file.
This module is the only code that knows the schema; it never imports the simulator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..atomic import atomic_path
from ..jsonlog import write_json
from .episode import CameraFrame, Episode, Keystep

SCHEMA_VERSION = 3
SCHEMA = f"polarnet-ms/dataset/{SCHEMA_VERSION}"
TRAJECTORY = "trajectory"


class DatasetError(RuntimeError):
    """Missing, corrupt or incompatible dataset; the message says what to do."""


@dataclass
class EpisodeRecord:
    """Everything demo_gen keeps of one successful demo."""
    episode: Episode
    actions: np.ndarray                 # (T, 8) float32 pd_joint_pos actions (7 joint targets, gripper [-1, 1])
    env_states: dict                    # nested dict of (T+1, D) float32 arrays, ManiSkill get_state_dict layout
    success: np.ndarray                 # (T,) bool, env success after each step
    waypoint_frames: list[int]          # frame at which each expert waypoint was reached (after its gripper action)
    waypoint_names: list[str]
    # Per keystep (K): the waypoint it reached ("" at keystep 0), the entity that waypoint is rigid in
    # ("" if not declared) and that entity's world pose (7,) xyzw at the *previous* keystep, when the
    # policy observes the scene it acts on (NaN at keystep 0 or without an anchor).
    keystep_waypoints: list[str] = field(default_factory=list)
    keystep_anchors: list[str] = field(default_factory=list)
    anchor_poses: np.ndarray | None = None
    info: dict = field(default_factory=dict)  # extra per-episode facts (timings, keystep check, ...)


# ----- writing --------------------------------------------------------------------------------
def _write_tree(group: h5py.Group, tree: dict) -> None:
    for key, value in tree.items():
        if isinstance(value, dict):
            _write_tree(group.create_group(key), value)
        else:
            group.create_dataset(key, data=np.asarray(value))


def _write_keysteps(group: h5py.Group, keysteps: list[Keystep]) -> None:
    group.create_dataset("frame", data=np.array([k.frame for k in keysteps], dtype=np.int64))
    group.create_dataset("tcp_pose", data=np.stack([k.tcp_pose for k in keysteps]))
    group.create_dataset("gripper_open", data=np.array([k.gripper_open for k in keysteps], dtype=np.float32))
    group.create_dataset("qpos", data=np.stack([k.qpos for k in keysteps]))
    group.create_dataset("ignore_collisions", data=np.array([k.ignore_collisions for k in keysteps], dtype=np.uint8))
    for name in keysteps[0].cameras:
        cam = group.create_group(f"cameras/{name}")
        frames = [k.cameras[name] for k in keysteps]
        cam.create_dataset("rgb", data=np.stack([f.rgb for f in frames]), compression="gzip", compression_opts=4)
        depth_mm = np.stack([np.round(f.depth * 1000.0) for f in frames]).astype(np.uint16)
        cam.create_dataset("depth_mm", data=depth_mm, compression="gzip", compression_opts=4)
        cam.create_dataset("intrinsic", data=np.stack([f.intrinsic for f in frames]))
        cam.create_dataset("cam2world", data=np.stack([f.cam2world for f in frames]))


def _episode_json(record: EpisodeRecord, episode_id: int, control_mode: str) -> dict:
    ep = record.episode
    return dict(
        episode_id=episode_id, episode_seed=ep.seed, control_mode=control_mode,
        elapsed_steps=int(len(record.actions)),
        reset_kwargs=dict(seed=ep.seed, options=dict(variation=ep.variation)),
        success=bool(record.success[-1]) if len(record.success) else False,
        variation=ep.variation, instructions=ep.instructions,
        keystep_frames=[k.frame for k in ep.keysteps],
        keystep_waypoints=list(record.keystep_waypoints), keystep_anchors=list(record.keystep_anchors),
        waypoint_frames=list(record.waypoint_frames), waypoint_names=list(record.waypoint_names),
        info=record.info,
    )


def write_part(path: Path, record: EpisodeRecord, env_info: dict) -> None:
    """One episode as a standalone ManiSkill-format trajectory (``path`` + same-stem .json), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:  # the .h5 lands last: a part counts as written once its .h5 exists
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            g = f.create_group("traj_0")
            g.create_dataset("actions", data=record.actions.astype(np.float32))
            g.create_dataset("success", data=record.success.astype(bool))
            g.create_dataset("terminated", data=record.success.astype(bool))
            g.create_dataset("truncated", data=np.zeros(len(record.actions), dtype=bool))
            _write_tree(g.create_group("env_states"), record.env_states)
            _write_keysteps(g.create_group("keysteps"), record.episode.keysteps)
            if record.anchor_poses is not None:
                g.create_dataset("keysteps/anchor_pose", data=np.asarray(record.anchor_poses, dtype=np.float64))
            g.attrs["task"] = record.episode.task
            g.attrs["variation"] = record.episode.variation
            g.attrs["seed"] = record.episode.seed
            g.attrs["instructions"] = json.dumps(record.episode.instructions)
        meta = dict(env_info=env_info, schema=SCHEMA,
                    episodes=[_episode_json(record, 0, env_info["env_kwargs"]["control_mode"])])
        write_json(path.with_suffix(".json"), meta)


def merge_parts(task_dir: Path, part_paths: list[Path], env_info: dict, extra: dict | None = None) -> int:
    """Write ``trajectory.h5/.json`` = existing episodes + ``part_paths`` (sorted by seed), atomically;
    then delete the merged parts. Returns the number of episodes."""
    task_dir = Path(task_dir)
    h5_path = task_dir / f"{TRAJECTORY}.h5"
    sources: list[tuple[Path, str, dict]] = []  # (file, group, episode json)
    if h5_path.exists():
        old = json.loads(h5_path.with_suffix(".json").read_text())
        sources += [(h5_path, f"traj_{e['episode_id']}", e) for e in old["episodes"]]
    for part in part_paths:
        meta = json.loads(Path(part).with_suffix(".json").read_text())
        sources.append((Path(part), "traj_0", meta["episodes"][0]))
    sources.sort(key=lambda s: s[2]["episode_seed"])
    episodes = []
    handles: dict[Path, h5py.File] = {}
    with atomic_path(h5_path) as tmp:  # renamed once every source is closed
        try:
            with h5py.File(tmp, "w") as out:
                out.attrs["schema"] = SCHEMA
                for k, (src, group, ep) in enumerate(sources):
                    if src not in handles:
                        handles[src] = h5py.File(src, "r")
                    handles[src].copy(handles[src][group], out, name=f"traj_{k}")
                    episodes.append({**ep, "episode_id": k})
        finally:
            for h in handles.values():
                h.close()
    write_json(h5_path.with_suffix(".json"), dict(env_info=env_info, schema=SCHEMA, episodes=episodes, **(extra or {})))
    for part in part_paths:
        Path(part).unlink(missing_ok=True)
        Path(part).with_suffix(".json").unlink(missing_ok=True)
    return len(episodes)


# ----- reading --------------------------------------------------------------------------------
def _read_keysteps(group: h5py.Group) -> list[Keystep]:
    frames = group["frame"][()]
    cams = {name: {key: group[f"cameras/{name}/{key}"][()] for key in ("rgb", "depth_mm", "intrinsic", "cam2world")}
            for name in group["cameras"]}
    out = []
    for i, frame in enumerate(frames):
        cameras = {name: CameraFrame(rgb=c["rgb"][i], depth=c["depth_mm"][i].astype(np.float32) / 1000.0,
                                     intrinsic=c["intrinsic"][i], cam2world=c["cam2world"][i])
                   for name, c in cams.items()}
        out.append(Keystep(cameras=cameras, tcp_pose=group["tcp_pose"][i], gripper_open=float(group["gripper_open"][i]),
                           qpos=group["qpos"][i], frame=int(frame),
                           ignore_collisions=float(group["ignore_collisions"][i])))
    return out


class DemoDataset:
    """Read-only view of ``DIR/<task>``: ``len(ds)``, ``ds[i] -> Episode``, ``ds.meta[i]`` (json)."""

    def __init__(self, path):
        self.path = Path(path)
        h5_path = self.path / f"{TRAJECTORY}.h5"
        json_path = h5_path.with_suffix(".json")
        if not h5_path.exists():
            parts = list((self.path / "parts").glob("*.h5")) if (self.path / "parts").exists() else []
            hint = ("an interrupted demo_gen run: run the same command again to finish it" if parts
                    else "generate one with `python -m demo_gen --task <name> --out <dir>`")
            raise DatasetError(f"no dataset at {self.path} ({hint})")
        try:
            meta = json.loads(json_path.read_text())
            self._file = h5py.File(h5_path, "r")
        except (OSError, ValueError) as exc:
            raise DatasetError(f"corrupt dataset at {self.path} ({exc}); delete it and regenerate") from exc
        schema = meta.get("schema")
        if schema != SCHEMA:
            raise DatasetError(f"{self.path} has schema {schema!r}, this code reads {SCHEMA!r}; regenerate the dataset")
        self.meta = meta["episodes"]
        self.env_info = meta["env_info"]
        self.summary = {k: v for k, v in meta.items() if k not in ("episodes", "env_info", "schema")}
        self.task = meta.get("task") or (self.meta[0]["info"].get("task") if self.meta else self.path.name)
        self.keeps_table_points: bool | None = meta.get("keeps_table_points")  # None: written before it was recorded

    def __len__(self) -> int:
        return len(self.meta)

    def __getitem__(self, i: int) -> Episode:
        if not 0 <= i < len(self):
            raise IndexError(i)
        ep = self.meta[i]
        try:
            group = self._file[f"traj_{ep['episode_id']}"]
            keysteps = _read_keysteps(group["keysteps"])
        except KeyError as exc:
            raise DatasetError(f"corrupt episode {i} in {self.path} ({exc}); regenerate the dataset") from exc
        return Episode(task=self.task, variation=int(ep["variation"]), seed=int(ep["episode_seed"]),
                       instructions=list(ep["instructions"]), keysteps=keysteps)

    def keystep_array(self, i: int, name: str) -> np.ndarray:
        """Episode ``i``'s ``keysteps/<name>`` array without decoding its images, e.g. ``tcp_pose`` or
        ``anchor_pose``: (K, 7) world pose [x, y, z, qx, qy, qz, qw] of the entity each keystep's target is
        rigid in, observed at the previous keystep (NaN rows where none; names in
        ``meta[i]["keystep_anchors"]``)."""
        ep = self.meta[i]
        try:
            return self._file[f"traj_{ep['episode_id']}/keysteps/{name}"][()]
        except KeyError as exc:
            raise DatasetError(f"corrupt episode {i} in {self.path} ({exc}); regenerate the dataset") from exc

    def close(self) -> None:
        self._file.close()
