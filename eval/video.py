"""Optional episode videos: the front camera every few control steps, written as mp4."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from polarnet_ms.atomic import atomic_path


class FrameRecorder(gym.Wrapper):
    def __init__(self, env, camera: str = "front", every: int = 2):
        super().__init__(env)
        self.camera, self.every, self.frames, self._count = camera, every, [], 0

    def _grab(self):
        base = self.env.unwrapped
        base.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensor = base.scene.sensors[self.camera]
        sensor.capture()
        rgb = sensor.get_obs(rgb=True, depth=False, position=False, segmentation=False)["rgb"]
        self.frames.append(rgb[0].cpu().numpy())

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self.frames, self._count = [], 0
        self._grab()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._count += 1
        if self._count % self.every == 0:
            self._grab()
        return out

    def write(self, path: Path, fps: int = 10) -> None:
        import imageio.v3 as iio

        frames = [np.kron(f, np.ones((2, 2, 1), dtype=np.uint8)) for f in self.frames]  # 256 x 256
        with atomic_path(path) as tmp:  # ffmpeg is told the container: the temporary name ends in .tmp
            iio.imwrite(tmp, frames, extension=".mp4", plugin="FFMPEG", fps=fps, macro_block_size=16,
                        output_params=["-f", "mp4"])
