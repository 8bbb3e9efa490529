"""The demo's robot check: validate a handful of tools in this process and write their rollout videos.

    verdicts = demo_validate([(task, mesh, pose), ...], "out/validate", videos={0: "rollout.mp4"})

Runs in this process (no worker start-up) with the hull cache on, so a few extruded tools take
about a second each on two CPU cores (``docs/benchmarks/validate.json``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from sim.dataset.store import write_json
from sim.specs import Pose, TaskSpec
from validate.api import ValidateConfig, run_tool
from validate.batch import error_verdict
from validate.errors import ConfigError
from validate.poses import PoseSearchConfig
from validate.verdict import SimVerdict

#: Name of the rollout video and the verdict file in ``out_dir``.
VIDEO_NAME = "rollout.mp4"
VERDICTS_NAME = "verdicts.json"


def demo_validate(tasks_and_tools: Sequence[tuple[TaskSpec, Any, Pose | None]], out_dir: str,
                  videos: Mapping[int, str] | None = None, cfg: ValidateConfig | None = None,
                  footprints: Sequence[Any] | None = None) -> list[SimVerdict]:
    """Validates each (task, mesh, pose), writes the rollout videos asked for and ``verdicts.json``.

    Args:
      tasks_and_tools: (task, mesh, pose) triples: mesh as for ``run_tool`` (a trimesh, a file or
        (vertices, faces), tool frame [m]); pose the 2D check's proving pose or None to search.
      out_dir: folder for the videos and the verdicts.
      videos: item index -> MP4 file name in ``out_dir`` of the items whose rollout to record
        (default: the first item's, as ``rollout.mp4``; {}: none).
      cfg: the validation config (default: the proving pose, then two ranked poses).
      footprints: optional exact top-down polygons of the tools, for the pose search.

    Returns:
      One verdict per item, in order; a bad mesh gives an ``error`` verdict instead of raising.
    """
    items = list(tasks_and_tools)
    videos = {0: VIDEO_NAME} if videos is None else dict(videos)
    outside = sorted(k for k in videos if not 0 <= k < len(items))
    if outside:
        raise ConfigError(f"videos: items {outside} do not exist; there are {len(items)} (0..{len(items) - 1})")
    if footprints is not None and len(footprints) != len(items):
        raise ConfigError(f"footprints has {len(footprints)} entries for {len(items)} items")
    cfg = cfg or ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    os.makedirs(out_dir, exist_ok=True)
    verdicts = []
    for k, (task, mesh, pose) in enumerate(items):
        video = os.path.join(out_dir, videos[k]) if k in videos else None
        try:
            v = run_tool(task, mesh, pose, cfg, video=video, footprint=None if footprints is None else footprints[k])
        except Exception as exc:  # noqa: BLE001 - one tool's failure must not lose the others' verdicts
            v = error_verdict(exc, pose)
        verdicts.append(v)
    write_json(os.path.join(out_dir, VERDICTS_NAME),
               [{"task": t.to_dict(), **v.to_dict()} for (t, _, _), v in zip(items, verdicts)])
    return verdicts
