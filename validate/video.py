"""Offline rollout videos: frames from the scene's fixed camera, the verdict drawn on, MP4 via imageio-ffmpeg."""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.dataset.store import atomic_path
from validate.errors import ConfigError
from validate.scene import VIDEO_CAMERA, Scene

#: Banner colours (RGB): green for success, red for a failure, grey while running.
_OK, _FAIL, _RUN = (20, 140, 40), (180, 30, 30), (60, 60, 60)


@dataclass(frozen=True)
class VideoConfig:
    """Video settings.

    Attributes:
      fps: frames per second of simulated time (the video plays in real time).
      hold_seconds: how long the last frame, with the verdict, is shown [s].
      show_hulls: draw the tool's collision hulls (geom group 3) over the mesh.
    """

    fps: int = 25
    hold_seconds: float = 1.0
    show_hulls: bool = False

    def __post_init__(self) -> None:
        if not 1 <= self.fps <= 120:
            raise ConfigError(f"VideoConfig.fps must be in [1, 120], got {self.fps}")
        if self.hold_seconds < 0:
            raise ConfigError(f"VideoConfig.hold_seconds must be >= 0 s, got {self.hold_seconds}")


class VideoRecorder:
    """Collects frames during a rollout (pass it as ``on_step``) and writes them as an MP4."""

    def __init__(self, scene: Scene, size: int, cfg: VideoConfig = VideoConfig()) -> None:
        from sim.render import ModelRenderer

        self.cfg = cfg
        self._renderer = ModelRenderer(scene.model, size)
        self._renderer._option.geomgroup[3] = 1 if cfg.show_hulls else 0
        self._next = 0.0
        self.frames: list[np.ndarray] = []

    def __call__(self, data: mujoco.MjData, reason: str | None) -> None:
        if data.time + 1e-9 < self._next and reason is None:
            return
        self._next += 1.0 / self.cfg.fps
        r = self._renderer
        r.data.qpos[:] = data.qpos
        r.data.time = data.time
        mujoco.mj_kinematics(r.model, r.data)
        self.frames.append(r.rgb(VIDEO_CAMERA))

    def still(self, qpos: np.ndarray) -> None:
        """Records one frame of the scene at ``qpos`` (full qpos), e.g. the pose a failed plan needed."""
        r = self._renderer
        r.data.qpos[:] = qpos
        mujoco.mj_kinematics(r.model, r.data)
        self.frames.append(r.rgb(VIDEO_CAMERA))

    def write(self, path: str, verdict: str, success: bool) -> str:
        """Writes the frames with ``verdict`` on a banner to ``path`` (.mp4); returns the path."""
        import imageio.v2 as imageio

        if not self.frames:
            raise ConfigError("no frames were recorded; pass the recorder as rollout(..., on_step=recorder)")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        n = len(self.frames)
        with atomic_path(path) as tmp:
            writer = imageio.get_writer(tmp, fps=self.cfg.fps, codec="libx264", quality=7, macro_block_size=16)
            try:
                for i, frame in enumerate(self.frames):
                    last = i == n - 1
                    text = verdict if last else f"t = {i / self.cfg.fps:.2f} s"
                    writer.append_data(overlay(frame, text, (_OK if success else _FAIL) if last else _RUN))
                final = overlay(self.frames[-1], verdict, _OK if success else _FAIL)
                for _ in range(round(self.cfg.hold_seconds * self.cfg.fps)):
                    writer.append_data(final)
            finally:
                writer.close()
        return path

    def close(self) -> None:
        self._renderer.close()


def overlay(frame: np.ndarray, text: str, colour: tuple[int, int, int], max_lines: int = 3) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``text`` wrapped on a coloured banner along its top."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    size = max(10, frame.shape[0] // 24)
    lines: list[str] = []
    for word in text.split():  # as many words a line as fit the frame's width
        if lines and draw.textlength(f"{lines[-1]} {word}", font_size=size) <= frame.shape[1] - 12:
            lines[-1] += f" {word}"
        else:
            lines.append(word)
    lines = lines[:max_lines]
    draw.rectangle((0, 0, frame.shape[1], len(lines) * (size + 3) + 6), fill=colour)
    for i, line in enumerate(lines):
        draw.text((6, 3 + i * (size + 3)), line, fill=(255, 255, 255), font_size=size)
    return np.asarray(img)


def first_last_png(video: str) -> None:
    """Writes a video's first and last frames next to it as ``<stem>_first.png`` and ``<stem>_last.png``."""
    import imageio.v2 as imageio

    frames = imageio.mimread(video, memtest=False)
    stem = os.path.splitext(video)[0]
    for suffix, frame in (("_first.png", frames[0]), ("_last.png", frames[-1])):
        with atomic_path(stem + suffix) as tmp:
            imageio.imwrite(tmp, frame)


def last_frame_sheet(videos: list[str], labels: list[str], path: str, height: int = 320, gap: int = 6) -> None:
    """Writes the last frames of ``videos`` (each a rollout's end, its verdict on the banner) side by
    side as one PNG at ``path``, each scaled to ``height`` px with its label in the lower left."""
    import imageio.v3 as iio
    from PIL import Image, ImageDraw

    if not videos:
        raise ConfigError("last_frame_sheet: no videos given")
    if len(videos) != len(labels):
        raise ConfigError(f"last_frame_sheet: {len(videos)} videos for {len(labels)} labels; give one label each")
    panels = []
    for video, label in zip(videos, labels):
        frame = None
        for frame in iio.imiter(video):  # the last one is kept
            pass
        if frame is None:
            raise ConfigError(f"last_frame_sheet: {video} has no frames")
        img = Image.fromarray(frame).resize((round(frame.shape[1] * height / frame.shape[0]), height), Image.LANCZOS)
        size, draw = height // 14, ImageDraw.Draw(img)
        at = (8, height - size - 10)
        box = draw.textbbox(at, label, font_size=size)
        draw.rectangle((box[0] - 4, box[1] - 4, box[2] + 4, box[3] + 4), fill=(255, 255, 255))
        draw.text(at, label, fill=(0, 0, 0), font_size=size)
        panels.append(img)
    sheet = Image.new("RGB", (sum(p.width for p in panels) + gap * (len(panels) - 1), height), "white")
    x = 0
    for p in panels:
        sheet.paste(p, (x, 0))
        x += p.width + gap
    with atomic_path(path) as tmp:
        sheet.save(tmp, optimize=True)
