"""The JACO arm with each of the demo's imagined tools, at the end of its MuJoCo rollout, as one figure.

    toolsynth demo --out toolsynth-demo
    python scripts/robot_figure.py toolsynth-demo --out docs/figures/robot_check.png

Every imagined tool the 2D check accepts (``report.json``) is tried again by ``validate.run_tool``
from its proving pose, as the demo's robot check does, with a rollout video in a temporary
folder; the video's last frame, with the verdict on its banner, becomes the tool's panel.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from PIL import Image, ImageDraw

from sim import gl

gl.configure(strict=False)  # before MuJoCo is imported

from sim.specs import Pose, TaskSpec
from validate import ValidateConfig, run_tool


def last_frames(demo: Path, work: Path) -> list[tuple[str, np.ndarray, bool]]:
    """(type, last frame, sim success) of every 2D-feasible imagined tool of a demo report."""
    report = json.loads((demo / "report.json").read_text())
    out = []
    for task, im in zip(report["tasks"], report.get("imagined", [])):
        verdict = im["verdict"]
        if not verdict["feasible"]:
            continue
        video = work / f"{im['scenario']}.mp4"
        sim = run_tool(TaskSpec.from_dict(task), str(demo / im["mesh"]), Pose.from_dict(verdict["pose"]),
                       ValidateConfig(), video=str(video))
        print(f"{im['scenario']}: {sim.reason} ({sim.detail})", flush=True)
        out.append((im["scenario"], imageio.mimread(video, memtest=False)[-1], sim.success))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("demo", type=Path, help="a toolsynth demo --out folder")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--height", type=int, default=320, help="panel height in pixels")
    a = p.parse_args()
    if not (a.demo / "report.json").is_file():
        raise SystemExit(f"{a.demo}: no report.json; run toolsynth demo --out {a.demo} first")
    with tempfile.TemporaryDirectory() as tmp:
        panels = last_frames(a.demo, Path(tmp))
    if not panels:
        raise SystemExit(f"{a.demo}: no imagined tool passed the 2D check, so there is nothing to show")
    scaled = []
    for kind, frame, _ in panels:
        img = Image.fromarray(frame).resize((round(frame.shape[1] * a.height / frame.shape[0]), a.height),
                                            Image.LANCZOS)
        size, draw = a.height // 14, ImageDraw.Draw(img)
        label = f"type {kind}, imagined tool"
        box = draw.textbbox((8, a.height - size - 10), label, font_size=size)
        draw.rectangle((box[0] - 4, box[1] - 4, box[2] + 4, box[3] + 4), fill=(255, 255, 255))
        draw.text((8, a.height - size - 10), label, fill=(0, 0, 0), font_size=size)
        scaled.append(img)
    gap = 6
    sheet = Image.new("RGB", (sum(s.width for s in scaled) + gap * (len(scaled) - 1), a.height), "white")
    x = 0
    for s in scaled:
        sheet.paste(s, (x, 0))
        x += s.width + gap
    a.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(a.out, optimize=True)
    print(f"wrote {a.out}: {', '.join(t for t, _, _ in panels)} ({sum(ok for _, _, ok in panels)} pressed the button)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
