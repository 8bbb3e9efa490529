"""The paper's two experiments (§4) from trained checkpoints: tool selection and tool imagination.

``run_eval`` reproduces Table 1: selection accuracy per type for both variants; imagination
success per type for the task-driven and task-unaware models, the random walk (in the
task-driven latent space, as in the paper) and the oracle that searches the parametric
family with the same 2D check (the ceiling). Every learned method starts from the same
infeasible tool of each instance, encoded from the same input view.
"""

from __future__ import annotations

import json
import logging
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import DataLoader, Subset

from learning.checkpoint import write_json
from learning.data import evenly_spaced, item_labels
from learning.errors import LearningError
from learning.imagination import (ImagineConfig, ImagineResult, LatentRegion, PrincipalCoordinates, imagine,
                                  imagine_in_coordinates)
from learning.judge import judge_meshes, judge_workers, parallel_map
from learning.stats import Rate, paired_by_type, rates_by_type
from sim.specs import SCENARIO_TYPES

log = logging.getLogger(__name__)
VARIANTS = ("task-driven", "task-unaware")
IMAGINATION_METHODS = ("task-driven", "task-unaware", "random-walk", "oracle")
IMAGINATION_SPLITS = ("test-imagination", "val")
#: Method pairs compared instance by instance (``learning.stats.paired_difference``): the paper's
#: ordering random walk < task-unaware < task-driven, each pair as (higher, lower).
PAIRED = (("task-driven", "task-unaware"), ("task-unaware", "random-walk"), ("task-driven", "random-walk"))
LATENT_SPACES = ("z", "principal")
REGION_ITEMS = 2_000  # training items whose tool latents define the latent region


@dataclass(frozen=True)
class EvalConfig:
    """``toolsynth eval`` options.

    Attributes:
      checkpoints: the task-driven and the task-unaware checkpoint (each file names its variant).
      data: dataset root holding ``test-selection`` and ``test-imagination``.
      out: directory for table1.md, table1.json, figures and the imagined meshes.
      n: instances per experiment, spread evenly over the types (0 = the whole split).
      max_steps: imagination step budget S (paper §4: 10,000).
      lr: imagination step size η (paper §4: 0.01).
      threshold: success threshold γ (paper §4: 0.997).
      device: auto (CUDA when present), cpu or cuda.
      strips: tool-evolution strips drawn per method.
      seed: seed of the input views and the random walk.
      optimizer: ``adam`` (appendix B: all experiments use Adam) or ``sgd`` for the gradient methods.
      imagination_split: split whose infeasible (task, tool) items are the imagination instances:
        ``test-imagination`` for Table 1, ``val`` to study settings without touching the test set.
      methods: imagination methods to run: task-driven, task-unaware, random-walk, oracle.
      selection: run the tool-selection experiment (on test-selection).
      latent_region: an extension, 0 = off (the paper). v in (0, 1]: after every step, project
        z_T onto the principal axes holding a share v of the variance of 2,000 training tools'
        latents and clip it to their range there (1 = the plain per-dimension box;
        ``learning.imagination.LatentRegion``).
      latent_space: an extension: ``z`` steps z_T itself (the paper); ``principal`` steps the
        whitened principal coordinates of the training latents on the axes that ``latent_region``
        selects, clipped to their range (``learning.imagination.PrincipalCoordinates``).
      workers: processes that judge the imagined meshes and run the oracle (1 = this one); the
        results are the same for any number.
      sigmas: an extension: σ ensemble files (``toolsynth ensemble``), each matched to the
        checkpoint it was built for; that variant's imagination then follows the least convinced
        of its σ (``learning.ensemble``). Selection and the random walk keep the checkpoint's σ.
    """

    checkpoints: tuple[Path, ...]
    data: Path
    out: Path
    n: int = 0
    max_steps: int = 10_000
    lr: float = 0.01
    threshold: float = 0.997
    device: str = "auto"
    strips: int = 10
    seed: int = 0
    optimizer: str = "adam"
    imagination_split: str = "test-imagination"
    methods: tuple[str, ...] = IMAGINATION_METHODS
    selection: bool = True
    latent_region: float = 0.0
    latent_space: str = "z"
    workers: int = 1
    sigmas: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise LearningError(f"--workers must be >= 1, got {self.workers}")
        if len(self.checkpoints) != 2:
            raise LearningError(f"--checkpoints needs the two variants' files, got {len(self.checkpoints)}")
        if self.n < 0 or self.strips < 0:
            raise LearningError(f"--n and --strips must be >= 0, got {self.n}, {self.strips}")
        check_region(self.latent_region, self.latent_space)
        if self.imagination_split not in IMAGINATION_SPLITS:
            raise LearningError(f"--imagination-split must be one of {list(IMAGINATION_SPLITS)}, "
                                f"got {self.imagination_split!r}")
        bad = [m for m in self.methods if m not in IMAGINATION_METHODS]
        if bad or not self.methods:
            raise LearningError(f"--methods must be some of {list(IMAGINATION_METHODS)}, got {list(self.methods)}")
        object.__setattr__(self, "methods", tuple(self.methods))


def check_region(latent_region: float, latent_space: str) -> None:
    """Raises unless (``--latent-region``, ``--latent-space``) name a region (see ``EvalConfig``)."""
    if not 0 <= latent_region <= 1:
        raise LearningError(f"--latent-region must be 0 (off) or in (0, 1], got {latent_region}")
    if latent_space not in LATENT_SPACES:
        raise LearningError(f"--latent-space must be one of {list(LATENT_SPACES)}, got {latent_space!r}")
    if latent_space == "principal" and not latent_region:
        raise LearningError("--latent-space principal needs --latent-region in (0, 1]: the share of the "
                            "training latents' variance whose axes are stepped (1 = all)")


def balanced_subset(scenarios: np.ndarray, n: int) -> list[int]:
    """The first n / types indices of every type (all when n = 0)."""
    if n <= 0:
        return list(range(len(scenarios)))
    types = sorted(set(int(s) for s in scenarios))
    per = max(1, n // len(types))
    out = []
    for t in types:
        out += [int(i) for i in np.nonzero(scenarios == t)[0][:per]]
    return sorted(out)


def imagination_instances(reader, n: int) -> list[int]:
    """Indices of the split's infeasible (task, tool) items, n spread evenly over the types (0 = all).
    Every test-imagination item is one; in val they are the items labelled infeasible."""
    infeasible = np.nonzero(item_labels(reader) == 0)[0]
    if len(infeasible) == 0:
        raise LearningError(f"{reader.split}: no infeasible (task, tool) items to imagine from")
    return [int(infeasible[k]) for k in balanced_subset(np.asarray(reader.scenario)[infeasible], n)]


class TaskBoundSigma:
    """σ's logits as a function of z_T alone, the task's share of the first layer computed once.

    h_cat = [z_G, z_T] enters a Linear layer, so W h_cat + b = W_G z_G + b + W_T z_T. Called as
    ``fn(z, idx)`` it gives differentiable logits. ``success_and_grad`` gives σ's success
    probability p and ∂L/∂z_T of L = -log p in closed form for appendix B's MLP (Linear, ELU,
    Linear, ELU, Linear), which ``imagine`` uses in place of autograd: the same four matrix
    products, with the elementwise work done in place (on the 2 CPU cores, 77 against 81 ms
    per random-walk step of 1,250 instances, of which the products take 62).
    """

    def __init__(self, sigma: nn.Module, z_task: Tensor) -> None:
        net = sigma.net
        first, d_task = net[0], z_task.shape[1]
        self.const = (z_task @ first.weight[:, :d_task].T + first.bias).detach()  # (N, H1)
        self.w_tool = first.weight[:, d_task:].detach()  # (H1, D)
        self._every = torch.arange(len(z_task), device=z_task.device)
        self.rest = net[1:]
        kinds = [type(m) for m in net]
        if kinds != [nn.Linear, nn.ELU, nn.Linear, nn.ELU, nn.Linear] or any(m.alpha != 1 for m in net[1::2]):
            raise LearningError(f"σ must be appendix B's Linear-ELU-Linear-ELU-Linear MLP, got {kinds}")
        self.w2, self.b2 = net[2].weight.detach(), net[2].bias.detach()
        w3, b3 = net[4].weight.detach(), net[4].bias.detach()
        self.w3 = w3[1] - w3[0]  # success minus failure logit, (H2,)
        self.b3 = b3[1] - b3[0]

    def _const(self, idx: Tensor) -> Tensor:
        every = len(idx) == len(self.const) and torch.equal(idx, self._every)
        return self.const if every else self.const[idx]  # no copy while every instance is active

    def __call__(self, z: Tensor, idx: Tensor) -> Tensor:
        return self.rest(z @ self.w_tool.T + self._const(idx))

    @torch.no_grad()
    def success_and_grad(self, z: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        """(p (B,), ∂L/∂z (B, D)) for L = -log p, summed over rows (each row's gradient is its own).

        With d = logit_success - logit_failure, p = sigmoid(d) and ∂L/∂d = p - 1; an ELU's
        derivative is min(h + 1, 1) of its output h (exp(a) below 0, 1 above).
        """
        h1 = F.elu_(torch.addmm(self._const(idx), z, self.w_tool.T))
        h2 = F.elu_(torch.addmm(self.b2, h1, self.w2.T))
        p = torch.sigmoid(h2 @ self.w3 + self.b3)
        g = h2.add_(1).clamp_(max=1).mul_(self.w3).mul_((p - 1)[:, None])  # ∂L/∂a2
        g = torch.mm(g, self.w2).mul_(h1.add_(1).clamp_(max=1))  # ∂L/∂a1
        return p, g @ self.w_tool


def task_bound_logits(model, z_task: Tensor, sigmas: list[nn.Module] | None = None):
    """σ of ``model`` bound to the task latents ``z_task`` (N, 256), see ``TaskBoundSigma``; with
    ``sigmas`` (``learning.ensemble.load_sigmas``), their ``SigmaEnsemble`` instead."""
    from learning.ensemble import SigmaEnsemble

    if sigmas is None:
        return TaskBoundSigma(model.classifier, z_task)
    return SigmaEnsemble([TaskBoundSigma(s, z_task) for s in sigmas])


Region = LatentRegion | PrincipalCoordinates | None


def fit_region(model, data: Path, variance: float, space: str, device, seed: int = 0) -> Region:
    """The latent region of ``EvalConfig.latent_region`` / ``latent_space`` for a model, fitted to the
    latents of ``REGION_ITEMS`` evenly spaced training tools (None when ``variance`` is 0)."""
    from sim.dataset.torch_data import ToolTaskDataset

    if not variance:
        return None
    train = ToolTaskDataset(Path(data) / "train", seed=seed)
    z_train, _ = encode_instances(model, Subset(train, evenly_spaced(len(train), REGION_ITEMS)), device, tasks=False)
    return (PrincipalCoordinates.fit if space == "principal" else LatentRegion.fit)(z_train, variance)


def imagine_in_region(logits_fn, z0: Tensor, cfg: ImagineConfig, region: Region) -> ImagineResult:
    """Imagination on z_T (clipped to a ``LatentRegion``, if any) or on ``PrincipalCoordinates``."""
    if isinstance(region, PrincipalCoordinates):
        return imagine_in_coordinates(logits_fn, z0, cfg, region)
    return imagine(logits_fn, z0, cfg, region)


@torch.no_grad()
def encode_instances(model, dataset, device, batch_size: int = 64, tasks: bool = True) -> tuple[Tensor, Tensor | None]:
    """(z_T of each instance's input view, z_G of its task, or None without ``tasks``)."""
    zt, zg = [], []
    for b in DataLoader(dataset, batch_size=batch_size):
        zt.append(model.encode_tool(b["view_rgb"][:, 0].to(device), b["view_sil"][:, 0].to(device)))
        if tasks:
            zg.append(model.encode_task(b["task_image"].to(device)))
    return torch.cat(zt), torch.cat(zg) if tasks else None


@torch.no_grad()
def decode(model, z: Tensor, batch_size: int = 256) -> np.ndarray:
    """(B, V, 3) vertices [m] of decoded latents."""
    out = [model.decode(z[i:i + batch_size])[0].cpu().numpy() for i in range(0, len(z), batch_size)]
    return np.concatenate(out)


@dataclass(frozen=True)
class ImaginedFromImages:
    """``imagine_from_images``'s outcome for B instances.

    Attributes:
      result: the imagination run (σ, steps, snapshots).
      config: the settings it ran with.
      start, final: (B, V, 3) vertices [m] of the decoded warm starts and imagined tools.
      faces, template: the decoder's faces and template vertices (for ``judge_mesh``).
      space: ``z_T`` or ``principal coordinates`` (a hardened checkpoint's stored region).
      sigmas: how many σ imagination had to convince.
    """

    result: ImagineResult
    config: ImagineConfig
    start: np.ndarray
    final: np.ndarray
    faces: np.ndarray
    template: np.ndarray
    space: str
    sigmas: int


def imagine_from_images(model, ck, rgb: np.ndarray, sil: np.ndarray, task_images: np.ndarray,
                        sigmas: Path | None = None, **settings) -> ImaginedFromImages:
    """Imagines a tool for each (tool view, task image) pair, as ``toolsynth imagine`` and the demo do.

    ``rgb`` (B, H, W, 3) uint8 views, ``sil`` (B, H, W) their silhouettes, ``task_images`` (B, 128,
    128, 3) uint8. A hardened checkpoint (``ck``) steps the principal coordinates and the step size
    it was hardened with (``learning.hardening.stored_imagination``); ``sigmas`` names a σ ensemble
    file (``toolsynth ensemble``); ``settings`` override ``ImagineConfig`` fields (snapshots past
    ``max_steps`` are dropped).
    """
    from learning.ensemble import load_sigmas
    from learning.hardening import stored_imagination
    from sim.dataset.torch_data import task_tensor, tool_tensors

    device = model.faces.device
    region, lr = stored_imagination(ck)
    if region is not None:
        region = region.to(device)
    rgb_t, sil_t = tool_tensors(rgb, sil, model.cfg.view_size)
    with torch.no_grad():
        z0 = model.encode_tool(rgb_t.to(device), sil_t.to(device))
        zg = model.encode_task(task_tensor(task_images).to(device))
    settings = {"lr": lr} | {k: v for k, v in settings.items() if v is not None}
    max_steps = settings.get("max_steps", ImagineConfig.max_steps)
    cfg = ImagineConfig(snapshots=tuple(s for s in ImagineConfig.snapshots if s <= max_steps), **settings)
    members = load_sigmas(sigmas, model) if sigmas is not None else None
    res = imagine_in_region(task_bound_logits(model, zg, members), z0, cfg, region)
    return ImaginedFromImages(res, cfg, decode(model, z0), decode(model, res.z.to(device)), model.faces.cpu().numpy(),
                              model.decoder.template_vertices.cpu().numpy(),
                              "z_T" if region is None else "principal coordinates",
                              1 if members is None else len(members))


def judge_all(reader, indices: list[int], vertices: np.ndarray, faces: np.ndarray, template: np.ndarray,
              executor: Executor | None = None) -> list:
    """Verdicts (and silhouette polygons) of every decoded mesh on its task (``judge_meshes``)."""
    return judge_meshes([reader.task(i) for i in indices], vertices, faces, template, executor)


def export_meshes(out: Path, reader, indices: list[int], vertices: np.ndarray, faces: np.ndarray, verdicts,
                  res: ImagineResult) -> None:
    """OBJ per imagined tool with a JSON sidecar holding its task, verdict, final σ and steps."""
    import trimesh

    out.mkdir(parents=True, exist_ok=True)
    for k, (i, v, (verdict, _)) in enumerate(zip(indices, vertices, verdicts)):
        stem = out / f"{i:04d}_{SCENARIO_TYPES[int(reader.scenario[i])]}"
        if np.isfinite(v).all():
            trimesh.Trimesh(v, faces, process=False).export(stem.with_suffix(".obj"))
        stem.with_suffix(".json").write_text(json.dumps(
            {"task": reader.task(i).to_dict(), "index": i, "verdict": verdict.to_dict(), "sigma": float(res.prob[k]),
             "steps": int(res.steps[k]), "sigma_reached": bool(res.reached[k])}, indent=2))


def run_eval(cfg: EvalConfig) -> dict:
    """Runs both experiments and writes Table 1, the figures and the meshes into ``cfg.out``."""
    from learning.train_config import resolve_device

    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    with judge_workers(cfg.workers) as executor:
        return _run_eval(cfg, device, out, executor)


def _run_eval(cfg: EvalConfig, device, out: Path, executor: Executor | None) -> dict:
    from learning.checkpoint import load_model
    from learning.figures import draw_evolution, draw_trajectories
    from learning.oracle import oracle
    from learning.selection import select_tools
    from learning.tables import write_table1
    from sim.dataset.reader import SplitReader
    from sim.dataset.torch_data import ToolTaskDataset

    timings: dict[str, float] = {}
    models = {}
    meta = {}
    for path in cfg.checkpoints:
        model, ck = load_model(path, device)
        if ck.stage not in VARIANTS:
            raise LearningError(f"{path}: a {ck.stage!r} checkpoint; expected one of {list(VARIANTS)}")
        model.requires_grad_(False)
        models[ck.stage] = model
        meta[ck.stage] = {"path": str(path), "step": ck.step, "data_fingerprint": ck.data_fingerprint,
                          "code_version": ck.code_version}
    if set(models) != set(VARIANTS):
        raise LearningError(f"--checkpoints must hold one task-driven and one task-unaware model, got {list(models)}")
    sigmas = ensembles_for(models, cfg.sigmas)
    for variant, (path, _) in sigmas.items():
        meta[variant]["sigmas"] = str(path)
    results: dict = {"config": json.loads(json.dumps(asdict(cfg), default=str)),  # plain types only
                     "checkpoints": meta, "selection": {}, "imagination": {}}

    t0 = time.perf_counter()
    sel_idx: list[int] = []
    if cfg.selection:
        sel = SplitReader(Path(cfg.data) / "test-selection")
        sel_idx = balanced_subset(sel.scenario, cfg.n)
        sel_ds = Subset(ToolTaskDataset(sel, seed=cfg.seed), sel_idx)
        for variant, model in models.items():
            r = select_tools(model, sel_ds, device=device)
            results["selection"][variant] = {k: v.to_dict() for k, v in rates_by_type(r["correct"], r["types"]).items()}
        timings["selection_s"] = time.perf_counter() - t0

    img = SplitReader(Path(cfg.data) / cfg.imagination_split)
    idx = imagination_instances(img, cfg.n)
    types = [SCENARIO_TYPES[int(img.scenario[i])] for i in idx]
    img_ds = Subset(ToolTaskDataset(img, seed=cfg.seed), idx)
    runs: dict[str, tuple[object, ImagineResult]] = {}
    outcomes: dict[str, list[bool]] = {}
    encoded: dict[str, tuple[Tensor, Tensor, Region]] = {}
    for method, variant, kind in (("task-driven", "task-driven", "gradient"),
                                  ("task-unaware", "task-unaware", "gradient"),
                                  ("random-walk", "task-driven", "random-walk")):
        if method not in cfg.methods:
            continue
        t1 = time.perf_counter()
        model = models[variant]
        if variant not in encoded:  # the random walk reuses the task-driven encodings and region
            region = fit_region(model, Path(cfg.data), cfg.latent_region, cfg.latent_space, device, cfg.seed)
            encoded[variant] = (*encode_instances(model, img_ds, device), region)
        z0, zg, region = encoded[variant]
        icfg = ImagineConfig(kind, cfg.lr, cfg.max_steps, cfg.threshold, seed=cfg.seed, optimizer=cfg.optimizer,
                             snapshots=tuple(s for s in ImagineConfig().snapshots if s <= cfg.max_steps))
        members = sigmas[variant][1] if kind == "gradient" and variant in sigmas else None
        res = imagine_in_region(task_bound_logits(model, zg, members), z0, icfg, region)
        timings[f"{method}_imagine_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        faces = model.faces.cpu().numpy()
        template = model.decoder.template_vertices.cpu().numpy()
        verts = decode(model, res.z.to(device))
        verdicts = judge_all(img, idx, verts, faces, template, executor)
        timings[f"{method}_judge_s"] = time.perf_counter() - t2
        success = outcomes[method] = [v.feasible for v, _ in verdicts]
        results["imagination"][method] = {k: v.to_dict() for k, v in rates_by_type(success, types).items()}
        results["imagination"][method]["sigma_reached"] = float(res.reached.float().mean())
        results["imagination"][method]["median_steps"] = float(res.steps.float().median())
        reached = res.reached.tolist()
        results["imagination"][method]["success_given_reached"] = {
            key: Rate(sum(ok for ok, r in zip(success, reached) if r == want), reached.count(want)).to_dict()
            for key, want in (("reached", True), ("not_reached", False))}
        results["imagination"][method]["reasons"] = _reason_counts(verdicts)
        if region is not None:
            results["imagination"][method]["latent_region_dims"] = region.dims
        export_meshes(out / "meshes" / method, img, idx, verts, faces, verdicts, res)
        runs[method] = (model, res)
        write_json(out / "partial.json", results)  # survives a stopped run
        draw_trajectories(res, types, out / f"sigma_{method}.png", title=f"σ during imagination: {method}")
        keep = balanced_subset(np.array([img.scenario[i] for i in idx]), cfg.strips) if cfg.strips else []
        picks = [idx[k] for k in keep]
        sub = ImagineResult(res.z[keep], res.prob[keep], res.steps[keep], res.reached[keep], res.trajectory[:, keep],
                            {s: z[keep] for s, z in res.snapshots.items()})
        draw_evolution(model, [img.task(i) for i in picks], [img.task_image(i) for i in picks], sub,
                       out / f"evolution_{method}.png", n=cfg.strips, title=method,
                       names=[f"#{i} {SCENARIO_TYPES[int(img.scenario[i])]}" for i in picks])
    if "oracle" in cfg.methods:
        t3 = time.perf_counter()
        found = [tool is not None for tool, _, _ in parallel_map(oracle, [(img.task(i),) for i in idx], executor)]
        results["imagination"]["oracle"] = {k: v.to_dict() for k, v in rates_by_type(found, types).items()}
        timings["oracle_s"] = time.perf_counter() - t3
    results["paired"] = []
    for a, b in PAIRED:
        if a in outcomes and b in outcomes:
            diffs = paired_by_type(outcomes[a], outcomes[b], types)
            results["paired"].append({"a": a, "b": b, **{k: v.to_dict() for k, v in diffs.items()}})
    timings["total_s"] = time.perf_counter() - t0
    results["timings"] = timings
    results["peak_memory_gb"] = peak_memory_gb()
    results["n_selection"], results["n_imagination"] = len(sel_idx), len(idx)
    write_json(out / "table1.json", results)
    (out / "partial.json").unlink(missing_ok=True)
    write_table1(results, out / "table1.md")
    return results


def ensembles_for(models: dict[str, nn.Module], paths: tuple[Path, ...]) -> dict[str, tuple[Path, list[nn.Module]]]:
    """{variant: (file, its σ)} for σ ensemble files, each given to the model it was built for;
    raises for a file that fits neither or a variant given two."""
    from learning.checkpoint import CheckpointError
    from learning.ensemble import load_sigmas

    out: dict[str, tuple[Path, list[nn.Module]]] = {}
    for path in paths:
        errors = []
        for variant, model in models.items():
            try:
                found = load_sigmas(path, model)
            except CheckpointError as exc:
                errors.append(str(exc))
                continue
            if variant in out:
                raise LearningError(f"--sigmas: two files for the {variant} checkpoint (the second is {path})")
            out[variant] = (path, found)
            break
        else:
            raise LearningError(f"--sigmas {path} fits neither checkpoint: {errors[0]}")
    return out


def peak_memory_gb() -> float | None:
    """This process's peak resident memory [GiB], judging workers not included (None where the
    platform does not say)."""
    try:
        import resource
    except ImportError:
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # Linux: KiB


def _reason_counts(verdicts) -> dict[str, int]:
    out: dict[str, int] = {}
    for v, _ in verdicts:
        key = v.reason.split(" (")[0]
        out[key] = out.get(key, 0) + 1
    return out
