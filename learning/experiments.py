"""The paper's two experiments (§4) from trained checkpoints: tool selection and tool imagination.

``run_eval`` reproduces Table 1: selection accuracy per type for both variants; imagination
success per type for the task-driven and task-unaware models, the random walk (in the
task-driven latent space, as in the paper) and the oracle that searches the parametric
family with the same 2D check (the ceiling). Every learned method starts from the same
infeasible tool of each instance, encoded from the same input view.

A stopped evaluation (a kill, Ctrl-C) leaves what it finished in ``partial.json``: selection and
each finished method's outcomes, with their meshes and figures. The same command (same settings,
files, data and code: ``resume_key``) runs only the rest; ``table1.json`` names the parts it took
from the stopped run under ``resumed``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from concurrent.futures import Executor
from dataclasses import asdict
from pathlib import Path

import numpy as np
from torch import Tensor, nn
from torch.utils.data import Subset

from learning.checkpoint import MODEL_VARIANTS, code_version, write_json
from learning.data import item_labels
from learning.errors import LearningError
from learning.eval_config import IMAGINATION_METHOD_TABLE, IMAGINATION_METHODS, PAPER_SETTINGS, EvalConfig
from learning.imagination import ImagineResult
from learning.judge import judge_meshes, judge_workers, parallel_map
from learning.latent import (
    DecodedCheck,
    Region,
    decode,
    encode_instances,
    fit_region,
    imagine_in_region,
    task_bound_logits,
)
from learning.stats import Rate, paired_by_type, rates_by_type
from learning.train_config import resolve_device
from sim.dataset.store import atomic_path
from sim.errors import DatasetError
from sim.specs import SCENARIO_TYPES

log = logging.getLogger(__name__)
#: Method pairs compared instance by instance (``learning.stats.paired_difference``): the paper's
#: ordering random walk < task-unaware < task-driven, each pair as (higher, lower).
PAIRED = (("task-driven", "task-unaware"), ("task-unaware", "random-walk"), ("task-driven", "random-walk"))
PARTIAL = "partial.json"  # what a stopped evaluation has finished (``earlier_partial``)


def balanced_subset(scenarios: np.ndarray, n: int) -> list[int]:
    """The first n / types indices of every type (all when n = 0)."""
    if n <= 0:
        return list(range(len(scenarios)))
    types = sorted({int(s) for s in scenarios})
    per = max(1, n // len(types))
    out = []
    for t in types:
        out += [int(i) for i in np.nonzero(scenarios == t)[0][:per]]
    return sorted(out)


def infeasible_items(reader) -> np.ndarray:
    """Indices of the split's infeasible (task, tool) items, which imagination starts from. Every
    test-imagination item is one; in val they are the items labelled infeasible."""
    return np.nonzero(item_labels(reader) == 0)[0]


def imagination_instances(reader, n: int) -> list[int]:
    """Indices of the split's ``infeasible_items``, n spread evenly over the types (0 = all)."""
    infeasible = infeasible_items(reader)
    if len(infeasible) == 0:
        raise LearningError(f"{reader.split}: no infeasible (task, tool) items to imagine from")
    return [int(infeasible[k]) for k in balanced_subset(np.asarray(reader.scenario)[infeasible], n)]


def judge_all(reader, indices: list[int], vertices: np.ndarray, faces: np.ndarray, template: np.ndarray,
              executor: Executor | None = None) -> list:
    """Verdicts (and silhouette polygons) of every decoded mesh on its task (``judge_meshes``)."""
    return judge_meshes([reader.task(i) for i in indices], vertices, faces, template, executor)


def export_meshes(out: Path, reader, indices: list[int], vertices: np.ndarray, faces: np.ndarray, verdicts,
                  res: ImagineResult) -> None:
    """OBJ per imagined tool with a JSON sidecar holding its task, verdict, final σ and steps, and
    whether the 2D check stopped it on the way when it ran (no OBJ for a non-finite mesh)."""
    import trimesh

    out.mkdir(parents=True, exist_ok=True)
    for k, (i, v, (verdict, _)) in enumerate(zip(indices, vertices, verdicts)):
        stem = out / f"{i:04d}_{SCENARIO_TYPES[int(reader.scenario[i])]}"
        if np.isfinite(v).all():
            with atomic_path(stem.with_suffix(".obj")) as tmp:
                trimesh.Trimesh(v, faces, process=False).export(tmp)
        write_json(stem.with_suffix(".json"), {
            "task": reader.task(i).to_dict(), "index": i, "verdict": verdict.to_dict(), "sigma": float(res.prob[k]),
            "steps": int(res.steps[k]), "sigma_reached": bool(res.reached[k])}
            | ({} if res.verified is None else {"verified_on_the_way": bool(res.verified[k])}))


def clear_earlier_run(out: Path, keep: frozenset[str] = frozenset(), keep_partial: bool = False) -> None:
    """Removes what an earlier evaluation wrote into ``out``: Table 1, its ``partial.json`` (unless
    ``keep_partial``), every method's figures and imagined tools, except those of the methods in
    ``keep`` (finished by the stopped run this one resumes). The folder then holds this run's
    results only, whichever methods it runs, and ``toolsynth validate --imagined`` (which reads
    every sidecar under ``meshes/``) sees no tool of another run. Other files are left alone."""
    for name in ("table1.json", "table1.md", "table1.png", *(() if keep_partial else (PARTIAL,))):
        (out / name).unlink(missing_ok=True)
    for method in set(IMAGINATION_METHODS) - keep:
        (out / f"evolution_{method}.png").unlink(missing_ok=True)
        (out / f"sigma_{method}.png").unlink(missing_ok=True)
        meshes = out / "meshes" / method
        for old in [*meshes.glob("[0-9]*_[A-Z].obj"), *meshes.glob("[0-9]*_[A-Z].json")]:
            old.unlink()


def resume_key(cfg: EvalConfig, device, readers) -> str:
    """What an evaluation's results depend on: its settings (not ``--out`` or ``--workers``, which
    change none, nor the order of ``--methods``), the device, the checkpoint and σ files' contents,
    the fingerprints of the splits it reads (train's too, for a latent region), the source code
    (``toolsynth.version.source_digest``) and the libraries' versions. A stopped run is resumed only
    by a run of the same key."""
    from sim.dataset.reader import SplitReader
    from toolsynth.version import library_versions, source_digest

    settings = json.loads(json.dumps(asdict(cfg), default=str))
    for name in ("out", "workers"):
        settings.pop(name)
    settings["methods"] = sorted(settings["methods"])
    files = []
    for path in (*cfg.checkpoints, *cfg.sigmas):
        with open(path, "rb") as f:
            files.append(hashlib.file_digest(f, "sha256").hexdigest())
    data = [r.manifest["fingerprint"] for r in readers if r is not None]
    if cfg.latent_region and cfg.imagination:  # the region is fitted to training latents
        with SplitReader(Path(cfg.data) / "train") as train:
            data.append(train.manifest["fingerprint"])
    text = json.dumps([settings, str(device), files, data, source_digest(), library_versions()], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def earlier_partial(out: Path, key: str) -> dict | None:
    """The results a stopped run of the same ``resume_key`` left in ``out/partial.json``, or None."""
    path = out / PARTIAL
    if not path.is_file():
        return None
    try:
        old = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        log.warning("%s is unreadable (%s): evaluating anew", path, exc)
        return None
    if not isinstance(old, dict) or old.get("resume_key") != key:
        log.info("%s is of a run with other settings, files, data or code: evaluating anew", path)
        return None
    return old


def run_eval(cfg: EvalConfig) -> dict:
    """Runs both experiments and writes Table 1, the figures and the meshes into ``cfg.out``."""
    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    with (judge_workers(cfg.workers) as executor, _open_split(cfg, "test-selection", cfg.selection) as sel,
          _open_split(cfg, cfg.imagination_split, cfg.imagination) as img):
        if sel is not None:
            _check_n(cfg.n, sel.split, np.asarray(sel.scenario), "tasks")
        if img is not None:
            _check_n(cfg.n, img.split, np.asarray(img.scenario)[infeasible_items(img)], "infeasible items")
        out.mkdir(parents=True, exist_ok=True)
        return _run_eval(cfg, device, out, executor, sel, img)


def _check_n(n: int, split: str, scenario: np.ndarray, what: str) -> None:
    """``--n`` spreads evenly over the types of the ``what`` (their scenario indices) an experiment
    draws from ``split``, or the per-type rates would weigh them unevenly, and each type must have
    its share."""
    counts = {SCENARIO_TYPES[t]: int(c) for t, c in zip(*np.unique(scenario, return_counts=True))}
    if not counts:
        raise LearningError(f"{split} holds no {what} to evaluate on")
    if n % len(counts):
        raise LearningError(f"--n must be 0 (every instance) or a multiple of {len(counts)} (the same number of each "
                            f"type {', '.join(counts)} of {split}), got {n}")
    short = {t: c for t, c in counts.items() if c < n // len(counts)}
    if short:
        raise LearningError(f"--n {n} takes {n // len(counts)} {what} of each type, but {split} holds only "
                            + ", ".join(f"{c} of {t}" for t, c in short.items())
                            + f"; give at most --n {len(counts) * min(counts.values())} (or 0 for all)")


def _open_split(cfg: EvalConfig, split: str, needed: bool):
    """The reader of a split an experiment draws its instances from (closed on leaving), or nothing
    when the experiment is off: ``--no-imagination`` needs no imagination split."""
    from sim.dataset.reader import SplitReader

    return SplitReader(Path(cfg.data) / split) if needed else contextlib.nullcontext()


def _load_models(cfg: EvalConfig, device) -> tuple[dict[str, nn.Module], dict[str, dict], dict[str, dict]]:
    """The models of ``cfg.checkpoints``, frozen, by variant (one of each at most, and one of each
    variant an imagination method of ``cfg`` uses), what Table 1 records of each checkpoint, and
    each one's config."""
    from learning.checkpoint import load_variant

    models, meta, configs = {}, {}, {}
    for path in cfg.checkpoints:
        model, ck = load_variant(path, device)
        if ck.stage in models:
            raise LearningError(f"--checkpoints: {meta[ck.stage]['path']} and {path} are both {ck.stage} "
                                f"checkpoints; give one of each of {list(MODEL_VARIANTS)}")
        models[ck.stage], configs[ck.stage] = model, ck.config
        meta[ck.stage] = {"path": str(path), "step": ck.step, "data_fingerprint": ck.data_fingerprint,
                          "code_version": ck.code_version}
    for spec in IMAGINATION_METHOD_TABLE:
        if spec.name in cfg.methods and spec.variant and spec.variant not in models:
            raise LearningError(f"--methods {spec.name} needs a {spec.variant} checkpoint; --checkpoints holds "
                                + ", ".join(f"{v} ({m['path']})" for v, m in meta.items()))
    return models, meta, configs


def _warn_of_other_data(cfg: EvalConfig, meta: dict[str, dict]) -> None:
    """Warns of a checkpoint trained on another build than ``cfg.data``'s: its test splits may be
    of another build too."""
    try:
        from sim.dataset.store import read_manifest

        train = read_manifest(Path(cfg.data) / "train")["fingerprint"]
    except DatasetError:  # no finished train split: nothing to compare with (selection needs none)
        return
    for m in meta.values():
        if m["data_fingerprint"] != train:
            log.warning("%s was trained on data %s, not on %s/train (%s): its test splits may be of another "
                        "build", m["path"], m["data_fingerprint"][:12], cfg.data, train[:12])


def _selection(cfg: EvalConfig, sel, models: dict, device, idx: list[int], table: dict, timings: dict) -> None:
    """Tool selection on the tasks ``idx`` of the test-selection split ``sel`` by every model into
    ``table``."""
    from learning.selection import select_tools
    from sim.dataset.torch_data import ToolTaskDataset

    t0 = time.perf_counter()
    for variant, model in models.items():  # each model's tool views at the size its ψ reads
        dataset = Subset(ToolTaskDataset(sel, tool_size=model.cfg.view_size, seed=cfg.seed), idx)
        r = select_tools(model, dataset, device=device, mirror=cfg.selection_mirror)
        table[variant] = {k: v.to_dict() for k, v in rates_by_type(r["correct"], r["types"]).items()}
    timings["selection_s"] = time.perf_counter() - t0


def _imagination_summary(success: list[bool], types: list[str], res: ImagineResult, verdicts: list,
                         region: Region) -> dict:
    """One method's Table 1 entry: success per type and total, how often and how fast σ reached γ,
    success given how each instance stopped (σ reached γ, the 2D check on the way stopped it if it
    ran, or neither), and the 2D check's reasons."""
    checked = res.verified is not None
    verified = res.verified.tolist() if checked else [False] * len(success)
    stop = ["reached" if r else "verified" if v else "not_reached" for r, v in zip(res.reached.tolist(), verified)]
    out: dict = {k: v.to_dict() for k, v in rates_by_type(success, types).items()}
    out |= res.stop_summary()
    out["success_given_reached"] = {
        key: Rate(sum(ok for ok, s in zip(success, stop) if s == key), stop.count(key)).to_dict()
        for key in ("reached", *(("verified",) if checked else ()), "not_reached")}
    out["reasons"] = _reason_counts(verdicts)
    if region is not None:
        out["latent_region_dims"] = region.dims
    return out


def _draw_method(cfg: EvalConfig, method: str, model, img, idx: list[int], types: list[str], res: ImagineResult,
                 out: Path) -> None:
    """``sigma_<method>.png`` (every instance's σ) and ``evolution_<method>.png`` (the strips of
    ``cfg.strips`` instances, balanced over the types)."""
    from learning.figures import draw_evolution, draw_trajectories

    draw_trajectories(res, types, out / f"sigma_{method}.png", cfg.threshold, title=f"σ during imagination: {method}")
    keep = balanced_subset(np.array([img.scenario[i] for i in idx]), cfg.strips) if cfg.strips else []
    picks = [idx[k] for k in keep]
    sub = ImagineResult(res.z[keep], res.prob[keep], res.steps[keep], res.reached[keep], res.trajectory[:, keep],
                        {s: z[keep] for s, z in res.snapshots.items()})
    draw_evolution(model, [img.task(i) for i in picks], [img.task_image(i) for i in picks], sub,
                   out / f"evolution_{method}.png", n=cfg.strips, title=method,
                   names=[f"#{i} {SCENARIO_TYPES[int(img.scenario[i])]}" for i in picks])


def _run_eval(cfg: EvalConfig, device, out: Path, executor: Executor | None, sel, img) -> dict:
    from learning.tables import draw_table1, write_table1
    from sim.dataset.torch_data import ToolTaskDataset

    models, meta, configs = _load_models(cfg, device)
    _warn_of_other_data(cfg, meta)
    given = cfg
    cfg = cfg.with_checkpoint_settings(configs)
    taken = [f"--{name.replace('_', '-')} {getattr(cfg, name)}" for name in ("lr", "latent_region", "latent_space")
             if getattr(given, name) is None and getattr(cfg, name) != PAPER_SETTINGS[name]]
    if taken and cfg.imagination:
        log.info("imagination steps as the checkpoints were hardened for: %s (give the flags to choose)",
                 " ".join(taken))
        if cfg.latent_region and not (Path(cfg.data) / "train" / "manifest.json").is_file():
            raise LearningError(f"the latent region the hardened checkpoints imagine in is fitted to the training "
                                f"tools' latents, and {cfg.data} holds no finished train split; give a dataset "
                                f"root with one, or --latent-region 0 --latent-space z to imagine without it")
    sigmas = ensembles_for(models, cfg.sigmas)
    for variant, (path, _) in sigmas.items():
        meta[variant]["sigmas"] = str(path)
    key = resume_key(cfg, device, (sel, img))
    earlier = earlier_partial(out, key)
    outcomes: dict[str, list[bool]] = earlier["outcomes"] if earlier else {}
    # only now that the splits, checkpoints and σ files are known good
    clear_earlier_run(out, keep=frozenset(outcomes), keep_partial=earlier is not None)
    results: dict = earlier["results"] if earlier else {"selection": {}, "imagination": {}}
    results |= {"config": json.loads(json.dumps(asdict(cfg), default=str)),  # plain types only
                "code_version": code_version(), "checkpoints": meta}
    timings: dict[str, float] = earlier["timings"] if earlier else {}
    resumed = [*(["selection"] if "selection_s" in timings else []), *outcomes]
    if resumed:
        log.info("resuming the stopped run in %s: %s done", out, ", ".join(resumed))

    def save_partial() -> None:  # what a stopped run has finished, for a run with the same key
        write_json(out / PARTIAL, {"resume_key": key, "results": results, "outcomes": outcomes, "timings": timings})

    t0 = time.perf_counter()
    sel_idx = balanced_subset(sel.scenario, cfg.n) if cfg.selection else []
    if cfg.selection and "selection" not in resumed:
        log.info("selection: %d tasks of %s, 3 tools each, by %s", len(sel_idx), sel.split, " and ".join(models))
        _selection(cfg, sel, models, device, sel_idx, results["selection"], timings)
        save_partial()

    idx = imagination_instances(img, cfg.n) if img is not None else []
    types = [SCENARIO_TYPES[int(img.scenario[i])] for i in idx]
    tasks = [img.task(i) for i in idx] if cfg.verify_every else []  # for the check on the way
    encoded: dict[str, tuple[Tensor, Tensor, Region]] = {}
    for spec in IMAGINATION_METHOD_TABLE:
        method, variant = spec.name, spec.variant
        if method not in cfg.methods or variant is None or method in outcomes:  # the oracle: below
            continue
        log.info("%s: imagining %d instances of %s (up to %d steps)", method, len(idx), img.split, cfg.max_steps)
        t1 = time.perf_counter()
        model = models[variant]
        if variant not in encoded:  # the random walk reuses the task-driven encodings and region
            region = fit_region(model, Path(cfg.data), cfg.latent_region, cfg.latent_space, device, cfg.seed)
            img_ds = Subset(ToolTaskDataset(img, tool_size=model.cfg.view_size, seed=cfg.seed), idx)
            encoded[variant] = (*encode_instances(model, img_ds, device), region)
        z0, zg, region = encoded[variant]
        icfg = cfg.imagine_config(spec.step)
        members = sigmas[variant][1] if spec.steered_by_sigmas and variant in sigmas else None
        verify = DecodedCheck(model, tasks, executor, cfg.verify_margin) if icfg.verify_every else None
        res = imagine_in_region(task_bound_logits(model, zg, members), z0, icfg, region, verify)
        timings[f"{method}_imagine_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        faces = model.faces.cpu().numpy()
        template = model.decoder.template_vertices.cpu().numpy()
        verts = decode(model, res.z.to(device))
        verdicts = judge_all(img, idx, verts, faces, template, executor)
        timings[f"{method}_judge_s"] = time.perf_counter() - t2
        outcomes[method] = [v.feasible for v, _ in verdicts]
        log.info("%s: %d of %d imagined tools pass the 2D check (imagined in %.0f s, judged in %.0f s)", method,
                 sum(outcomes[method]), len(idx), timings[f"{method}_imagine_s"], timings[f"{method}_judge_s"])
        results["imagination"][method] = _imagination_summary(outcomes[method], types, res, verdicts, region)
        export_meshes(out / "meshes" / method, img, idx, verts, faces, verdicts, res)
        _draw_method(cfg, method, model, img, idx, types, res, out)
        save_partial()
    if "oracle" in cfg.methods:
        from learning.oracle import oracle

        log.info("oracle: searching the tool family for %d tasks", len(idx))
        t3 = time.perf_counter()
        found = [tool is not None for tool, _, _ in parallel_map(oracle, [(img.task(i),) for i in idx], executor)]
        results["imagination"]["oracle"] = {k: v.to_dict() for k, v in rates_by_type(found, types).items()}
        timings["oracle_s"] = time.perf_counter() - t3
    results["paired"] = []
    for a, b in PAIRED:
        if a in outcomes and b in outcomes:
            diffs = paired_by_type(outcomes[a], outcomes[b], types)
            results["paired"].append({"a": a, "b": b, **{k: v.to_dict() for k, v in diffs.items()}})
    timings["total_s"] = time.perf_counter() - t0  # this run's; a resumed part's timings are the stopped run's
    results["timings"] = timings
    if resumed:
        results["resumed"] = resumed
    results["peak_memory_gb"] = peak_memory_gb()
    results["n_selection"], results["n_imagination"] = len(sel_idx), len(idx)
    write_json(out / "table1.json", results)
    write_table1(results, out / "table1.md")
    draw_table1(results, out / "table1.png")
    (out / PARTIAL).unlink(missing_ok=True)  # last: a run stopped before here resumes with its results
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
                errors.append(f"{variant}: {exc}")
                continue
            if variant in out:
                raise LearningError(f"--sigmas: two files for the {variant} checkpoint (the second is {path})")
            out[variant] = (path, found)
            break
        else:
            raise LearningError(f"--sigmas {path} fits no checkpoint given ({'; '.join(errors)})")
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
