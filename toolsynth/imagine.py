"""``toolsynth imagine``: imagine a tool for one task from one warm-start tool.

The task and tool come from a dataset (``--data DIR/SPLIT --index I``: the task and its first
tool, or another with ``--slot``), or each from a spec (``--task``, ``--tool``: JSON text or files; rendered like the
dataset's) or from images (``--task-image``: a top-down task image, whose geometry the 2D check
reads off it with ``sim.task_image``; ``--tool-image`` with ``--tool-silhouette``: one tool view
and its mask). Writes into ``--out`` the evolution figure and video, the σ trajectory, the imagined mesh
(OBJ), ``verdict.json``, the task (``task.json``) and, when the 2D check accepts the tool, its
proving pose (``pose.json``) for ``toolsynth validate``, and the model's input images
(``inputs/``, in the form ``--task-image`` and ``--tool-image`` read). With ``--robot`` a tool the
2D check accepts is also tried by the JACO arm in MuJoCo (``robot.json``, ``robot.mp4``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from learning.errors import LearningError
from models.cameras import N_TOOL_VIEWS as N_VIEWS
from sim.dataset.store import atomic_path
from sim.errors import SpecError
from sim.specs import WORKSPACE_DEPTH, TaskSpec, ToolSpec
from sim.specs import WORKSPACE_HALF_WIDTH as XW
from toolsynth.cliutil import spec_from_json

#: What ``imagine`` writes about the run once its outputs are in place: removed when a run starts.
SUMMARY_FILES = ("verdict.json", "task.json", "tool.json", "pose.json", "robot.json", "robot.mp4")


@dataclass(frozen=True)
class ImagineArgs:
    """``toolsynth imagine`` options.

    Attributes:
      checkpoint: a trained checkpoint (task-driven for the paper's method).
      out: directory for the evolution figure and video, the meshes and the verdict.
      data: a split directory (e.g. data/test-imagination) to take the task and tool from.
      index: task index in --data.
      slot: which of that task's tools is the warm start (test-selection's tasks have 3; the other
        splits' one, slot 0).
      task: TaskSpec as JSON text or a .json file (instead of --data), as an earlier run's task.json:
        e.g. {"scenario": "B", "target": [0.05, 0.35], "obstacles": [{"cx": -0.23, "cy": 0.25, "hx": 0.22,
        "hy": 0.03}, {"cx": 0.28, "cy": 0.25, "hx": 0.17, "hy": 0.03}]} (metres, the world frame: the
        boundary at y = 0, the workspace |x| <= 0.45, y <= 0.6; boxes by centre and half sizes).
      tool: ToolSpec as JSON text or a .json file (instead of --data), as an earlier run's tool.json:
        e.g. {"kind": "hook", "handle_length": 0.3, "handle_width": 0.03, "thickness": 0.02,
        "hook_length": 0.1, "hook_side": "left", "texture": 0} (metres; stick or hook, left or right).
      task_image: a top-down task image (PNG, square, a multiple of 128 px, the dataset's camera)
        instead of --task; the 2D check judges the geometry read off it.
      tool_image: one tool view (PNG, square RGB, a multiple of 128 px, the dataset's tool camera)
        instead of --tool; needs --tool-silhouette.
      tool_silhouette: the tool view's mask (PNG, same size, nonzero = tool).
      view: which of the 12 tool views is the input view (default 0; not with --tool-image, which is
        the view).
      max_steps: imagination step budget (paper §4: 10,000).
      lr: step size; default: the paper's 0.01, or, for a hardened checkpoint (``toolsynth
        harden``), the step size it was hardened with (in the principal coordinates it stores, if any).
      threshold: stop at σ >= threshold (paper §4: 0.997).
      method: gradient or random-walk.
      device: auto (CUDA when present), cpu, cuda or cuda:N.
      seed: random-walk seed.
      random_walk_scale: the random walk's per-dimension step scale: gradient (η |∂L/∂z_T|, the
        paper's words) or matched (an extension: the magnitude of the optimizer's step).
      optimizer: adam (appendix B) or sgd, for the gradient method.
      sigmas: a σ ensemble file built for the checkpoint (``toolsynth ensemble``): the gradient
        method then follows the least convinced of its σ and stops when all reach the threshold.
      robot: when the 2D check accepts the imagined tool, try it with the JACO arm in MuJoCo too
        (coacd hulls, mink IK, a physics rollout from the proving pose, then from two more ranked
        poses if that fails), as toolsynth validate does; a few seconds; writes robot.json and
        robot.mp4.
      verify_every: an extension, 0 = off (the paper): every this many steps, judge the tool
        imagination has reached with the 2D check and stop once it passes, even while σ is unsure.
      verify_margin: with --verify-every: grow every obstacle by this much [m] for the check on the
        way, so the tool it stops has a pose that clears them by that much (verdict.json and
        pose.json judge the task as it is); 0.005 is the robot's IK position tolerance.
    """

    checkpoint: Path
    out: Path
    data: Path | None = None
    index: int = 0
    slot: int = 0
    task: str | None = None
    tool: str | None = None
    task_image: Path | None = None
    tool_image: Path | None = None
    tool_silhouette: Path | None = None
    view: int | None = None
    max_steps: int = 10_000
    lr: float | None = None
    threshold: float = 0.997
    method: str = "gradient"
    device: str = "auto"
    seed: int = 0
    random_walk_scale: str = "gradient"
    optimizer: str = "adam"
    sigmas: Path | None = None
    robot: bool = False
    verify_every: int = 0
    verify_margin: float = 0.0

    def __post_init__(self) -> None:
        task_given = self.task is not None or self.task_image is not None
        tool_given = self.tool is not None or self.tool_image is not None
        if self.data is not None and (task_given or tool_given):
            raise SpecError("give either --data (with --index) or the task and the tool, not both")
        if self.data is None and (self.index or self.slot):
            raise SpecError("--index and --slot pick a task and tool of --data; give --data, or drop them")
        if self.data is None and not (task_given and tool_given):
            raise SpecError("give --data (with --index), or a task (--task or --task-image) and a tool "
                            "(--tool or --tool-image with --tool-silhouette)")
        if self.task is not None and self.task_image is not None:
            raise SpecError("give --task or --task-image, not both")
        if self.tool is not None and self.tool_image is not None:
            raise SpecError("give --tool or --tool-image, not both")
        if (self.tool_image is None) != (self.tool_silhouette is None):
            raise SpecError("--tool-image and --tool-silhouette go together: ψ reads a view and its mask")
        if self.sigmas is not None and self.method != "gradient":
            raise SpecError(f"--sigmas steers the gradient method only, not --method {self.method}")
        if self.view is not None and self.tool_image is not None:
            raise SpecError("--view picks one of the rendered views of --data's or --tool's tool; "
                            "--tool-image is the view itself")
        if not 0 <= self.view_index < N_VIEWS:
            raise SpecError(f"--view must be in [0, {N_VIEWS}), got {self.view}")
        _ = self.task_spec, self.tool_spec  # read and checked here, before torch and MuJoCo load
        from learning.config import as_flags
        from learning.imagine_config import ImagineConfig, check_verify_margin

        check_verify_margin(self.verify_margin, self.verify_every)
        try:  # checked before the model is loaded, and said with the flags' names
            lr = ImagineConfig.lr if self.lr is None else self.lr
            ImagineConfig(self.method, lr, self.max_steps, self.threshold, seed=self.seed, optimizer=self.optimizer,
                          random_walk_scale=self.random_walk_scale, verify_every=self.verify_every)
        except LearningError as exc:
            raise as_flags(exc) from None

    @property
    def view_index(self) -> int:
        return 0 if self.view is None else self.view

    @cached_property
    def task_spec(self) -> TaskSpec | None:
        """``--task`` read and checked (None when not given): its obstacles, as its button, must lie
        in the workspace, where the task image shows them and the dataset's tasks have them."""
        if self.task is None:
            return None
        task = spec_from_json(TaskSpec, self.task, "--task", SpecError)
        depth = task.boundary_y + WORKSPACE_DEPTH
        for i, o in enumerate(task.obstacles):
            xmin, ymin, xmax, ymax = o.bounds
            if xmin < -XW - 1e-6 or xmax > XW + 1e-6 or ymin < task.boundary_y - 1e-6 or ymax > depth + 1e-6:
                source = self.task if os.path.isfile(self.task) else "inline JSON"
                raise SpecError(f"--task {source}: obstacles[{i}] spans x [{xmin:g}, {xmax:g}], y [{ymin:g}, {ymax:g}] m; an "
                                f"obstacle must lie in the workspace, between the side lines at x = ±{XW:g} and "
                                f"between the boundary y_b = {task.boundary_y:g} and y = {depth:g}")
        return task

    @cached_property
    def tool_spec(self) -> ToolSpec | None:
        """``--tool`` read and checked (None when not given)."""
        return None if self.tool is None else spec_from_json(ToolSpec, self.tool, "--tool", SpecError)


def check_out_folder(args: ImagineArgs) -> None:
    """Refuses an ``--out`` holding files of the names a run removes and writes (a user's own
    task.json, pose.json, ...) that no earlier ``imagine`` run left there (it leaves verdict.json):
    the run would lose them. A --task or --tool file there is read first and written back as is."""
    out = Path(args.out)
    if not out.is_dir() or (out / "verdict.json").is_file():
        return
    inputs = {Path(v).resolve() for v in (args.task, args.tool) if v is not None and os.path.isfile(v)}
    found = [name for name in SUMMARY_FILES if (out / name).exists() and (out / name).resolve() not in inputs]
    if found:
        raise SpecError(f"--out {out}: holds {', '.join(found)} but no verdict.json, so not from an earlier "
                        f"toolsynth imagine run; a run replaces files of these names: give a new or empty folder")


def read_image(path: Path, what: str) -> np.ndarray:
    """A square 8-bit PNG, a multiple of the dataset's 128 px wide, as (S, S, 3) uint8 RGB."""
    import imageio.v3 as iio

    from models.cameras import IMAGE_SIZE

    try:
        img = np.asarray(iio.imread(path))
    except Exception as exc:  # image plugins raise what they like on files they cannot parse
        first = str(exc).splitlines()[0] if str(exc) else ""  # not imageio's advice to install more plugins
        raise SpecError(f"{what} {path}: cannot read it as an image ({type(exc).__name__}: {first})") from exc
    given = f"shape {img.shape} {img.dtype}"  # as the file holds it, before grey becomes RGB
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim == 3 and img.shape[-1] in (1, 2):  # grey, grey + alpha
        img = np.repeat(img[..., :1], 3, axis=-1)
    if (img.ndim != 3 or img.shape[-1] not in (3, 4) or img.shape[0] != img.shape[1] or img.shape[0] % IMAGE_SIZE
            or img.dtype != np.uint8):
        raise SpecError(f"{what} {path}: expected a square 8-bit grey, RGB or RGBA image {IMAGE_SIZE} px wide (or a "
                        f"multiple), got {given}")
    return img[..., :3]


def dataset_size(img: np.ndarray) -> np.ndarray:
    """An (S, S, 3) uint8 or (S, S) bool image average-pooled to the dataset's 128 px (a mask
    keeps the pixels at least half covered)."""
    from models.cameras import IMAGE_SIZE
    from sim.dataset.torch_data import pool

    if img.dtype == bool:
        return pool(img, IMAGE_SIZE) >= 0.5
    return np.round(pool(img, IMAGE_SIZE)).astype(np.uint8)


def load_inputs(args: ImagineArgs) -> tuple[TaskSpec, np.ndarray, np.ndarray, np.ndarray, ToolSpec | None]:
    """(task, task image (128,128,3) uint8, tool view RGB (128,128,3) uint8, silhouette (128,128) bool,
    the warm-start tool's spec: None when it came as images)."""
    if args.data is not None:
        from sim.dataset.reader import SplitReader

        r = SplitReader(args.data)
        if not 0 <= args.index < len(r):
            raise SpecError(f"--index {args.index} out of range for {args.data} ({len(r)} tasks)")
        slots = len(r.tool_ids[args.index])
        if not 0 <= args.slot < slots:
            raise SpecError(f"--slot {args.slot} out of range: task {args.index} of {args.data} has {slots} tool(s)")
        tool_id = int(r.tool_ids[args.index][args.slot])
        rgb, sil = r.tool_views(tool_id, [args.view_index])
        return r.task(args.index), r.task_image(args.index), rgb[0], sil[0], r.tool_spec(tool_id)
    if args.task_image is not None:
        from sim.task_image import task_from_image

        full = read_image(args.task_image, "--task-image")
        try:
            task = task_from_image(full)  # the geometry at full resolution
        except SpecError as exc:
            raise SpecError(f"--task-image {args.task_image}: {exc}") from None
        image = dataset_size(full)
    else:
        from sim.errors import RenderError
        from sim.render import TaskRenderer

        task = args.task_spec
        renderer = TaskRenderer()
        try:
            image = renderer.render(task)
        except RenderError as exc:  # a task the camera cannot show whole
            raise SpecError(f"--task: {exc}") from None
        finally:
            renderer.close()
    if args.tool_image is not None:
        view, mask = read_image(args.tool_image, "--tool-image"), read_image(args.tool_silhouette, "--tool-silhouette")
        if view.shape != mask.shape:
            raise SpecError(f"--tool-silhouette {args.tool_silhouette}: {mask.shape[0]} px wide, --tool-image "
                            f"{args.tool_image} {view.shape[0]} px; the mask must be the view's size")
        rgb, sil = dataset_size(view), dataset_size(mask.max(axis=-1) > 0)
        if not sil.any():
            raise SpecError(f"--tool-silhouette {args.tool_silhouette}: the mask is empty")
        return task, image, rgb, sil, None
    from models.tools import tool_mesh
    from sim.render import render_tool_views

    tool = args.tool_spec
    rgb, sil = render_tool_views(tool_mesh(tool), tool.texture)
    return task, image, rgb[args.view_index], sil[args.view_index], tool


def write_inputs(out: Path, image: np.ndarray, rgb: np.ndarray, sil: np.ndarray) -> None:
    """The model's inputs as PNG files that ``--task-image``, ``--tool-image`` and
    ``--tool-silhouette`` read back unchanged."""
    import imageio.v3 as iio

    (out / "inputs").mkdir(parents=True, exist_ok=True)
    for name, picture in (("task.png", image), ("tool_view.png", rgb), ("tool_silhouette.png", sil.astype(np.uint8) * 255)):
        with atomic_path(out / "inputs" / name) as tmp:
            iio.imwrite(tmp, picture)


def imagine_one(args: ImagineArgs) -> dict:
    """Runs imagination for one instance; returns the verdict summary (also written to verdict.json,
    with the robot's verdict under ``robot`` when it was tried)."""
    import trimesh

    from learning.checkpoint import load_variant, write_json
    from learning.ensemble import load_sigmas
    from learning.figures import draw_evolution, draw_trajectories, video_steps
    from learning.judge import judge_mesh
    from learning.latent import imagine_from_images
    from learning.train_config import resolve_device
    from toolsynth.evolution import write_evolution_video

    check_out_folder(args)
    task, image, rgb, sil, tool = load_inputs(args)  # a bad image or --index is named before the model loads
    model, ck = load_variant(args.checkpoint, resolve_device(args.device))
    sigmas = None if args.sigmas is None else load_sigmas(args.sigmas, model)
    run = imagine_from_images(model, ck, rgb[None], sil[None], image[None], sigmas, [task], method=args.method,
                              lr=args.lr, max_steps=args.max_steps, threshold=args.threshold, seed=args.seed,
                              optimizer=args.optimizer, random_walk_scale=args.random_walk_scale,
                              snapshots=video_steps(args.max_steps), verify_every=args.verify_every,
                              verify_margin=args.verify_margin)
    res, cfg, faces, template = run.result, run.config, run.faces, run.template
    start, final = run.start[0], run.final[0]
    before, _ = judge_mesh(task, start, faces, template)
    after, _ = judge_mesh(task, final, faces, template)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in SUMMARY_FILES:  # an earlier run's: until this run's verdict.json, the folder holds none
        (out / name).unlink(missing_ok=True)
    write_inputs(out, image, rgb, sil)
    for name, vertices in (("imagined.obj", final), ("warm_start.obj", start)):
        with atomic_path(out / name) as tmp:
            trimesh.Trimesh(vertices, faces, process=False).export(tmp)
    draw_evolution(model, [task], [image], res, out / "evolution.png", n=1, title=f"{task.scenario} ({args.method})")
    write_evolution_video(model, task, image, res, out / "evolution.mp4")
    draw_trajectories(res, [task.scenario], out / "sigma.png", cfg.threshold, title="σ during imagination")
    source = "data" if args.data is not None else "image" if args.task_image is not None else "spec"
    summary = {"task": task.to_dict(), "task_source": source, "steps": int(res.steps[0]), "sigma": float(res.prob[0]),
               "sigma_reached": bool(res.reached[0]), "warm_start_verdict": before.to_dict(),
               "verified_on_the_way": None if res.verified is None else bool(res.verified[0]),
               "verdict": after.to_dict(), "method": args.method, "lr": cfg.lr,
               "space": run.space, "sigmas": run.sigmas}
    write_json(out / "verdict.json", summary)  # first (check_out_folder), and before the robot check
    write_json(out / "task.json", task.to_dict())  # for ``toolsynth validate --task``
    if tool is not None:
        write_json(out / "tool.json", tool.to_dict())  # the warm start, for ``--tool``: the run repeats from its files
    if after.pose is not None:
        write_json(out / "pose.json", after.pose.to_dict())  # the proving pose, in the mesh's frame
        if args.robot:
            summary["robot"] = robot_check(task, out / "imagined.obj", after.pose, out)
            write_json(out / "verdict.json", summary)
    return summary


def robot_check(task: TaskSpec, mesh: Path, pose, out: Path) -> dict:
    """The JACO arm's verdict on ``mesh`` as ``toolsynth validate`` gives it: from the 2D check's
    proving ``pose``, then from two more ranked poses if that fails (``validate.run_tool``);
    written to ``out/robot.json``, its rollout to ``out/robot.mp4`` (the record's ``video``,
    relative to ``out``). A check that cannot run on the mesh (CoACD failed, say) is a verdict
    with the reason, not a crash."""
    from learning.checkpoint import write_json
    from validate import ValidateConfig
    from validate.batch import BatchItem, validate_item
    from validate.poses import PoseSearchConfig

    cfg = ValidateConfig(search=PoseSearchConfig(retry_given_pose=True))
    verdict = validate_item(BatchItem("robot", task, str(mesh), pose), cfg, video_dir=str(out)).verdict  # robot.mp4
    record = verdict.to_dict() | {"video": "robot.mp4" if verdict.video else None}
    write_json(out / "robot.json", record)
    return record
