"""Tiles the demo's evolution videos (one per scenario type) into one looping GIF.

    toolsynth demo --out toolsynth-demo
    python scripts/evolution_gif.py toolsynth-demo --out docs/figures/demo_evolution.gif

Each video (``toolsynth.evolution.write_evolution_video``) is read frame by frame, scaled, and
placed on a grid of three columns; a video that ends early holds its last frame until the
longest has ended, so every panel shows its tool at the stop when the loop restarts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from PIL import Image

from sim.dataset.store import atomic_path
from sim.specs import SCENARIO_TYPES


def read_frames(path: Path, scale: float) -> list[np.ndarray]:
    frames = []
    with imageio.get_reader(path) as reader:  # closes its ffmpeg process
        for frame in reader:
            h, w = frame.shape[:2]
            small = Image.fromarray(frame).resize((round(w * scale), round(h * scale)), Image.LANCZOS)
            frames.append(np.asarray(small))
    if not frames:
        raise SystemExit(f"{path}: no frames")
    return frames


def tile(videos: list[list[np.ndarray]], columns: int) -> list[Image.Image]:
    """One image per time step: the videos on a grid, each holding its last frame once it ends."""
    h, w = videos[0][0].shape[:2]
    rows = -(-len(videos) // columns)
    out = []
    for t in range(max(len(v) for v in videos)):
        canvas = np.full((rows * h, columns * w, 3), 255, np.uint8)
        for k, v in enumerate(videos):
            r, c = divmod(k, columns)
            canvas[r * h:(r + 1) * h, c * w:(c + 1) * w] = v[min(t, len(v) - 1)][:h, :w, :3]
        out.append(Image.fromarray(canvas))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("demo", type=Path, help="a toolsynth demo --out folder (evolution_<type>.mp4)")
    p.add_argument("--out", type=Path, required=True, help="the GIF to write")
    p.add_argument("--scale", type=float, default=0.5, help="panel size relative to the videos' 608 x 512")
    p.add_argument("--columns", type=int, default=3)
    p.add_argument("--fps", type=float, default=10.0, help="the videos' frame rate")
    args = p.parse_args()
    paths = [args.demo / f"evolution_{t}.mp4" for t in SCENARIO_TYPES]
    missing = [str(q) for q in paths if not q.is_file()]
    if missing:
        raise SystemExit(f"no evolution video at {missing}; run `toolsynth demo --out {args.demo}` first")
    frames = tile([read_frames(q, args.scale) for q in paths], args.columns)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000 / args.fps),
                       loop=0, optimize=True)
    print(f"wrote {args.out}: {len(frames)} frames, {args.out.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
