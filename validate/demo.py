"""The demo's robot check: validate a handful of tools in this process and write one rollout video.

    verdicts = demo_validate([(task, mesh, pose), ...], "out/validate", video_index=0)

Runs in this process (no worker start-up) with the hull cache on, so a few extruded tools take
about a second each on two CPU cores (``docs/benchmarks/validate.json``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from sim.dataset.store import write_json
from sim.specs import Pose, TaskSpec
from validate.api import ValidateConfig, run_tool
from validate.errors import ConfigError, ValidateError
from validate.poses import PoseSearchConfig
from validate.verdict import ERROR, SimVerdict

#: Name of the rollout video and the verdict file in ``out_dir``.
VIDEO_NAME = "rollout.mp4"
VERDICTS_NAME = "verdicts.json"


def demo_validate(tasks_and_tools: Sequence[tuple[TaskSpec, Any, Pose | None]], out_dir: str, video_index: int = 0,
                  cfg: ValidateConfig | None = None, footprints: Sequence[Any] | None = None) -> list[SimVerdict]:
    """Validates each (task, mesh, pose) and writes ``rollout.mp4`` of item ``video_index`` and ``verdicts.json``.

    Args:
      tasks_and_tools: (task, mesh, pose) triples: mesh as for ``run_tool`` (a trimesh, a file or
        (vertices, faces), tool frame [m]); pose the 2D check's proving pose or None to search.
      out_dir: folder for the video and the verdicts.
      video_index: which item's rollout to record (-1: none).
      cfg: the validation config (default: the proving pose, then two ranked poses).
      footprints: optional exact top-down polygons of the tools, for the pose search.

    Returns:
      One verdict per item, in order; a bad mesh gives an ``error`` verdict instead of raising.
    """
    items = list(tasks_and_tools)
    if not -1 <= video_index < len(items):
        raise ConfigError(f"video_index must be -1 (no video) or in 0..{len(items) - 1}, got {video_index}")
    if footprints is not None and len(footprints) != len(items):
        raise ConfigError(f"footprints has {len(footprints)} entries for {len(items)} items")
    cfg = cfg or ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    os.makedirs(out_dir, exist_ok=True)
    verdicts = []
    for k, (task, mesh, pose) in enumerate(items):
        video = os.path.join(out_dir, VIDEO_NAME) if k == video_index else None
        try:
            v = run_tool(task, mesh, pose, cfg, video=video, footprint=None if footprints is None else footprints[k])
        except ValidateError as exc:
            v = SimVerdict(False, ERROR, f"{type(exc).__name__}: {exc}", pose)
        verdicts.append(v)
    write_json(os.path.join(out_dir, VERDICTS_NAME),
               [{"task": t.to_dict(), **v.to_dict()} for (t, _, _), v in zip(items, verdicts)])
    return verdicts
