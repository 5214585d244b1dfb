"""Dataset schema: write/read round trip and clear errors on bad datasets (no simulator needed)."""

import json

import h5py
import numpy as np
import pytest

from polarnet_ms.data.dataset import SCHEMA, DatasetError, DemoDataset, EpisodeRecord, merge_parts, write_part
from polarnet_ms.data.episode import CAMERAS, CameraFrame, Episode, Keystep

ENV_INFO = dict(env_id="task_defs:OpenDrawer-v1", env_kwargs=dict(control_mode="pd_joint_pos", obs_mode="state"),
                max_episode_steps=100)


def fake_record(seed: int, keysteps: int = 3, steps: int = 12) -> EpisodeRecord:
    rng = np.random.default_rng(seed)
    ks = []
    for k in range(keysteps):
        cams = {name: CameraFrame(rgb=rng.integers(0, 255, (128, 128, 3), dtype=np.uint8),
                                  depth=rng.uniform(0.3, 2.0, (128, 128)).astype(np.float32),
                                  intrinsic=np.array([[110.0, 0, 64], [0, 110.0, 64], [0, 0, 1]]),
                                  cam2world=np.eye(4)) for name in CAMERAS}
        quat = rng.normal(size=4)
        ks.append(Keystep(cameras=cams, tcp_pose=np.concatenate([rng.normal(size=3), quat / np.linalg.norm(quat)]),
                          gripper_open=float(k % 2), qpos=rng.normal(size=9), frame=4 * k))
    episode = Episode(task="open_drawer", variation=seed % 3, seed=seed,
                      instructions=["open the bottom drawer", "slide the bottom drawer open"], keysteps=ks)
    states = dict(actors=dict(table=rng.normal(size=(steps + 1, 13)).astype(np.float32)),
                  articulations=dict(chest=rng.normal(size=(steps + 1, 19)).astype(np.float32)))
    return EpisodeRecord(episode=episode, actions=rng.normal(size=(steps, 8)).astype(np.float32), env_states=states,
                         success=np.arange(steps) == steps - 1, waypoint_frames=[4, 8], waypoint_names=["a", "b"])


def test_write_merge_read_round_trip(tmp_path):
    (tmp_path / "parts").mkdir()
    records = [fake_record(s) for s in (7, 3, 5)]
    parts = []
    for r in records:
        parts.append(tmp_path / "parts" / f"seed_{r.episode.seed:07d}.h5")
        write_part(parts[-1], r, ENV_INFO)
    assert merge_parts(tmp_path, parts, ENV_INFO, dict(task="open_drawer")) == 3
    assert not list((tmp_path / "parts").glob("*.h5"))  # merged parts are removed
    ds = DemoDataset(tmp_path)
    assert len(ds) == 3 and ds.task == "open_drawer"
    by_seed = {r.episode.seed: r for r in records}
    assert [ds[i].seed for i in range(3)] == [3, 5, 7]  # sorted by seed
    for i in range(3):
        got, want = ds[i], by_seed[ds[i].seed].episode
        assert got.variation == want.variation and got.instructions == want.instructions
        for a, b in zip(got.keysteps, want.keysteps):
            np.testing.assert_array_equal(a.tcp_pose, b.tcp_pose)
            np.testing.assert_array_equal(a.qpos, b.qpos)
            assert a.frame == b.frame and a.gripper_open == b.gripper_open
            for cam in CAMERAS:
                np.testing.assert_array_equal(a.cameras[cam].rgb, b.cameras[cam].rgb)
                np.testing.assert_allclose(a.cameras[cam].depth, b.cameras[cam].depth, atol=5e-4)  # stored in mm
        np.testing.assert_array_equal(got.actions()[:, 7], [k.gripper_open for k in want.keysteps[1:]])
    # ManiSkill layout: actions, env_states, reset kwargs with the seed
    meta = json.loads((tmp_path / "trajectory.json").read_text())
    assert meta["episodes"][0]["reset_kwargs"] == dict(seed=3, options=dict(variation=0))
    with h5py.File(tmp_path / "trajectory.h5") as f:
        assert f["traj_0/actions"].shape == (12, 8)
        assert f["traj_0/env_states/articulations/chest"].shape == (13, 19)
    # merging more parts later keeps the earlier episodes
    extra = tmp_path / "parts" / "seed_0000001.h5"
    write_part(extra, fake_record(1), ENV_INFO)
    assert merge_parts(tmp_path, [extra], ENV_INFO) == 4
    assert [DemoDataset(tmp_path)[i].seed for i in range(4)] == [1, 3, 5, 7]


def test_missing_corrupt_and_foreign_datasets_are_clear_errors(tmp_path):
    with pytest.raises(DatasetError, match="no dataset"):
        DemoDataset(tmp_path / "nothing")
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "seed_0000001.h5").write_bytes(b"")
    with pytest.raises(DatasetError, match="interrupted demo_gen run"):
        DemoDataset(tmp_path)
    (tmp_path / "trajectory.h5").write_bytes(b"not hdf5")
    (tmp_path / "trajectory.json").write_text(json.dumps(dict(schema=SCHEMA, episodes=[], env_info={})))
    with pytest.raises(DatasetError, match="corrupt"):
        DemoDataset(tmp_path)
    with h5py.File(tmp_path / "trajectory.h5", "w"):
        pass
    old = dict(schema="polarnet-ms/dataset/0", episodes=[], env_info={})
    (tmp_path / "trajectory.json").write_text(json.dumps(old))
    with pytest.raises(DatasetError, match="regenerate"):
        DemoDataset(tmp_path)
