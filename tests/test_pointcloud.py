"""Point-cloud pipeline and cache on synthetic scenes (polarnet_ms/data/synthetic.py)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from polarnet_ms.data import cache as cache_mod
from polarnet_ms.data.cache import CacheError, build_cache, load_episode, read_meta, text_cache
from polarnet_ms.data.episode import TABLE_TOP_Z
from polarnet_ms.data.pointcloud import (
    TABLE_REMOVAL_Z,
    X_BBOX,
    PointCloudConfig,
    crop_mask,
    merge_cameras,
    process_keystep,
    sample_points,
)
from polarnet_ms.data.synthetic import make_episode


@pytest.fixture(scope="module")
def episode():
    return make_episode(3, res=64)


def world(cloud):
    return cloud.fts[:, :3] * cloud.radius + cloud.center


def test_crop_removes_table_and_background(episode):
    ks, cfg = episode.keysteps[1], PointCloudConfig()
    xyz, _ = merge_cameras(ks, cfg.cameras)
    assert (np.abs(xyz[:, 2] - TABLE_TOP_Z) < 1e-3).sum() > 1000      # the scene has a table ...
    assert (xyz[:, 0] > X_BBOX[1]).sum() > 100                         # ... and a background wall
    keep = crop_mask(xyz, False, cfg)
    assert 0 < keep.sum() < 0.2 * len(xyz)
    assert (xyz[keep, 2] > TABLE_REMOVAL_Z).all() and (xyz[keep, 0] < X_BBOX[1]).all()
    kept_table = crop_mask(xyz, True, cfg)                   # a task that keeps the table
    assert (np.abs(xyz[kept_table, 2] - TABLE_TOP_Z) < 1e-3).sum() > 1000
    assert (xyz[kept_table, 0] < X_BBOX[1]).all()                      # bbox still applied
    no_bg = crop_mask(xyz, False, replace(cfg, remove_background=False, remove_table=False))
    assert no_bg.all()


def test_features_normalisation_round_trip(episode):
    ks = episode.keysteps[2]
    cloud = process_keystep(ks, False, PointCloudConfig())
    assert cloud.fts.shape[1] == 10 and cloud.fts.dtype == np.float32
    np.testing.assert_allclose(cloud.center, ks.tcp_pose[:3], atol=1e-6)
    p = world(cloud)
    np.testing.assert_allclose(cloud.fts[:, 9], p[:, 2] - TABLE_TOP_Z, atol=1e-5)   # height channel
    assert (p[:, 2] > TABLE_REMOVAL_Z - 1e-6).all()
    assert np.linalg.norm(cloud.fts[:, :3], axis=1).max() <= 1.0 + 1e-5          # unit ball
    assert cloud.fts[:, 3:6].min() >= -1 and cloud.fts[:, 3:6].max() <= 1
    red = (cloud.fts[:, 3] > 0.5) & (cloud.fts[:, 4] < -0.5)
    assert red.sum() > 5                                                          # the target box survives
    np.testing.assert_allclose(np.linalg.norm(cloud.fts[:, 6:9], axis=1), 1.0, atol=1e-4)
    # 1 cm voxels: no two points share a voxel-sized neighbourhood much closer than the grid
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p))
    assert d.min() > 0.002


def test_ablation_switches(episode):
    ks = episode.keysteps[0]
    base = PointCloudConfig()
    for cfg, c in [(replace(base, use_rgb=False), 7), (replace(base, use_normal=False), 7),
                   (replace(base, use_height=False), 9),
                   (replace(base, use_rgb=False, use_normal=False, use_height=False), 3)]:
        assert cfg.in_channels == c and process_keystep(ks, False, cfg).fts.shape[1] == c
        assert cfg.key() != base.key()
    centre = process_keystep(ks, False, replace(base, origin="center"))
    xyz, _ = merge_cameras(ks, base.cameras)
    np.testing.assert_allclose(centre.center, xyz[crop_mask(xyz, False, base)].mean(0), atol=1e-5)
    one_cam = process_keystep(ks, False, replace(base, cameras=("front",)))
    assert len(one_cam.fts) < len(process_keystep(ks, False, base).fts)


def test_sample_points():
    fts = np.arange(30, dtype=np.float32).reshape(10, 3)
    few = sample_points(fts, 25, np.random.default_rng(0))
    assert few.shape == (25, 3)
    counts = np.bincount(few[:, 0].astype(int) // 3, minlength=10)
    assert counts.min() == 2 and counts.max() == 3                     # tiled permutation
    many = np.arange(5000, dtype=np.float32)[:, None]
    s = sample_points(many, 2048, np.random.default_rng(1))
    assert len(np.unique(s)) == 2048
    np.testing.assert_array_equal(s, sample_points(many, 2048, np.random.default_rng(1)))


def test_cache_build_resume_and_version(tmp_path, monkeypatch):
    eps = [make_episode(s, res=32) for s in range(2)]
    cfg = PointCloudConfig()
    out = build_cache(eps, "pick_red_block", tmp_path / "c", cfg)
    assert sorted(p.name for p in out.iterdir()) == ["ep_000000.npz", "ep_000001.npz", "meta.json"]
    ep = load_episode(out, 1)
    assert len(ep["offsets"]) == len(eps[1].keysteps) + 1 and ep["fts"].shape[1] == 10
    np.testing.assert_allclose(ep["states"][1:], eps[1].actions(), atol=1e-6)
    assert ep["info"]["instructions"] == eps[1].instructions
    # resumable: an existing episode file is not recomputed
    (out / "ep_000001.npz").unlink()
    calls = []
    real = cache_mod.process_keystep
    monkeypatch.setattr(cache_mod, "process_keystep", lambda *a: calls.append(1) or real(*a))
    build_cache(eps, "pick_red_block", out, cfg)
    assert len(calls) == len(eps[1].keysteps)
    assert read_meta(out)["num_episodes"] == 2
    meta = json.loads((out / "meta.json").read_text())
    (out / "meta.json").write_text(json.dumps(dict(meta, version=99)))
    with pytest.raises(CacheError, match="version 99"):
        read_meta(out)
    with pytest.raises(CacheError, match="missing"):
        read_meta(tmp_path)


def test_minilm_text_cache(tmp_path):
    from polarnet_ms.model.text_encoder import TextEncoder
    enc = TextEncoder("minilm")
    table = text_cache(tmp_path, enc, ["open the drawer", "close the jar"])
    feats = table["open the drawer"]
    assert feats.shape[1] == 384 and feats.shape[0] == 5             # [CLS] open the drawer [SEP]
    assert not np.allclose(feats[1].numpy(), table["close the jar"][1].numpy())
    enc.one = None                                                    # a second call must not encode again
    again = text_cache(tmp_path, enc, ["close the jar"])
    assert np.array_equal(again["close the jar"].numpy(), table["close the jar"].numpy())


def test_table_rule_as_recorded_else_from_the_task():
    import task_defs
    from polarnet_ms.task_facts import keeps_table_points

    keeping = {name for name in task_defs.TASKS if task_defs.task_class(name).keeps_table_points}
    assert keeping == {"slide_block_to_color_target", "reach_and_drag", "stack_blocks"}   # PolarNet's list
    assert keeps_table_points("open_drawer", True) and not keeps_table_points("stack_blocks", False)  # recorded
    assert keeps_table_points("stack_blocks", None) and not keeps_table_points("open_drawer", None)  # older data
