"""Video of a twin run, rendered headless: PyBullet's TinyRenderer (CPU, works in DIRECT mode) frames written
with imageio (MP4 through the ffmpeg binary imageio-ffmpeg ships; GIF without it).

The camera looks at the object from the side of the walk, following it. Rendering costs tens of ms a frame, so
frames are taken at `fps` of simulation time (default 20), not every step.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p

SUFFIXES = (".mp4", ".gif")


class VideoRecorder:
    def __init__(self, scene, path: str | Path, *, fps: float = 20.0, size: tuple[int, int] = (480, 360),
                 distance: float = 3.0, yaw_deg: float = 205.0, pitch_deg: float = -20.0):
        import imageio.v2 as imageio

        self.scene = scene
        self.path = Path(path)
        if self.path.suffix.lower() not in SUFFIXES:
            raise ValueError(f"--video {self.path}: the file must end in .mp4 or .gif")
        if not self.path.parent.exists():
            raise ValueError(f"--video {self.path}: the folder {self.path.parent} does not exist")
        self.fps = float(fps)
        self.size = (int(size[0]), int(size[1]))
        self.distance, self.yaw, self.pitch = distance, yaw_deg, pitch_deg
        if self.path.suffix.lower() == ".mp4":
            self._writer = imageio.get_writer(str(self.path), fps=self.fps, codec="libx264", quality=7,
                                              macro_block_size=8, ffmpeg_log_level="error")
        else:
            self._writer = imageio.get_writer(str(self.path), mode="I", duration=1.0 / self.fps, loop=0)
        self._next = 0.0
        self.frames = 0
        self._target = None

    def maybe_capture(self) -> None:
        """Take a frame if one is due at the scene's time."""
        if self.scene.time + 1e-9 < self._next:
            return
        self._next += 1.0 / self.fps
        self.capture()

    def capture(self) -> None:
        s = self.scene
        c = s.client
        pos, _ = p.getBasePositionAndOrientation(s.object, physicsClientId=c)
        target = np.array([pos[0], pos[1] - 0.3, 0.7])
        # follow smoothly (a camera that jumps with every rock is hard to watch)
        self._target = target if self._target is None else 0.9 * self._target + 0.1 * target
        view = p.computeViewMatrixFromYawPitchRoll(self._target.tolist(), self.distance, self.yaw, self.pitch, 0.0,
                                                   2, physicsClientId=c)
        w, h = self.size
        proj = p.computeProjectionMatrixFOV(50.0, w / h, 0.05, 20.0, physicsClientId=c)
        _, _, rgba, _, _ = p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER,
                                            shadow=0, physicsClientId=c)
        img = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        self._writer.append_data(img)
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


__all__ = ["SUFFIXES", "VideoRecorder"]
