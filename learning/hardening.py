"""Hardening σ on its own imagined tools: an extension the paper does not have.

σ is trained only on latents of real tools. Activation maximisation leaves that manifold, and
off it σ is confidently wrong: it reaches γ = 0.997 on latents whose decoded tool fails the 2D
check (a knob grown on a stick where a hook is needed). Each round here imagines tools for
infeasible *training* items with the current σ, decodes the latents the imagination passed
through, labels them with the paper's judge on their training task, and fine-tunes σ alone on
these labelled latents mixed with the dataset's own (task, tool) pairs. This is hard-negative
mining in the manner of adversarial training (Goodfellow et al. 2015), with the 2D check as the
labeller. ψ, ψ' and φ stay fixed, so the encodings and decoded meshes of every tool are those
of the checkpoint. Only training tasks are imagined here; settings are chosen on validation.
"""

from __future__ import annotations

import json
import logging
import time
from concurrent.futures import Executor
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.utils.data import Subset

from learning.checkpoint import (
    Checkpoint,
    code_version,
    load_checkpoint,
    load_variant,
    load_weights,
    save_checkpoint,
    weights_digest,
    write_json,
)
from learning.config import field_defaults, to_dict
from learning.data import data_fingerprint, item_groups, item_labels, stratified
from learning.errors import LearningError
from learning.experiments import judge_all
from learning.harden_config import MOVABLE, HardenConfig
from learning.imagination import ImagineConfig, PrincipalCoordinates
from learning.judge import judge_workers
from learning.latent import decode, encode_instances, fit_region, imagine_in_region, task_bound_logits
from learning.networks import TASK_LATENT
from learning.train_config import resolve_device

log = logging.getLogger(__name__)
STATE = "state.pt"  # resume state: the last finished round's σ, optimiser and labelled latents
def imagined_latents(res, max_steps: int) -> tuple[np.ndarray, Tensor]:
    """(instance row, latent) pairs the imagination passed through: every snapshot an instance
    was still moving at, and its final latent (each once)."""
    rows, zs = [], []
    for s, z in sorted(res.snapshots.items()):
        moving = torch.nonzero(res.steps > s).squeeze(1) if s < max_steps else torch.empty(0, dtype=torch.long)
        if s == 0 or not len(moving):
            continue
        rows.append(moving.numpy())
        zs.append(z[moving])
    rows.append(np.arange(len(res.z)))
    zs.append(res.z.cpu())
    return np.concatenate(rows), torch.cat(zs)


class _Pairs:
    """Labelled (z_G, z_T) pairs on one device, sampled with replacement."""

    def __init__(self, zg: Tensor, zt: Tensor, y: Tensor) -> None:
        self.zg, self.zt, self.y = zg, zt, y

    def sample(self, n: int, gen: torch.Generator) -> tuple[Tensor, Tensor]:
        k = torch.randint(len(self.y), (n,), generator=gen).to(self.y.device)
        return torch.cat([self.zg[k], self.zt[k]], 1), self.y[k]


@torch.no_grad()
def accuracy(model, pairs: _Pairs, batch: int = 1024) -> tuple[float, float]:
    """(mean cross-entropy, accuracy) of σ on all pairs."""
    loss, hit = 0.0, 0
    for i in range(0, len(pairs.y), batch):
        logits = model.classifier(torch.cat([pairs.zg[i:i + batch], pairs.zt[i:i + batch]], 1))
        y = pairs.y[i:i + batch]
        loss += float(F.cross_entropy(logits, y, reduction="sum"))
        hit += int((logits.argmax(1) == y).sum())
    return loss / len(pairs.y), hit / len(pairs.y)


def _encoded_pairs(model, dataset, items: list[int], device) -> _Pairs:
    zt, zg = encode_instances(model, Subset(dataset, items), device)
    return _Pairs(zg, zt, torch.as_tensor(item_labels(dataset.reader)[items], device=device))


def harden(cfg: HardenConfig) -> dict:
    """Runs (or resumes) the rounds; returns the per-round history (also in ``out/history.json``)."""
    with judge_workers(cfg.workers) as executor:
        return _harden(cfg, executor)


def _harden(cfg: HardenConfig, executor: Executor | None) -> dict:
    from sim.dataset.torch_data import ToolTaskDataset

    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    if Path(cfg.checkpoint).resolve().parent == out.resolve():  # harden writes round<k>.pt and hardened.pt there
        raise LearningError(f"--checkpoint {cfg.checkpoint} lies in --out {out}, whose checkpoints hardening "
                            f"writes; give another --out")
    model, base = load_variant(cfg.checkpoint, device)
    sigma = model.classifier
    opt = torch.optim.Adam(sigma.parameters(), lr=cfg.lr)
    size = model.cfg.view_size
    train = ToolTaskDataset(Path(cfg.data) / "train", tool_size=size, seed=cfg.seed)
    val = ToolTaskDataset(Path(cfg.data) / "val", tool_size=size, seed=cfg.seed)
    if data_fingerprint(train) != base.data_fingerprint:  # σ learns from imagining on the tasks it was trained on
        raise LearningError(f"{cfg.checkpoint} was trained on data {base.data_fingerprint}; {cfg.data}/train is "
                            f"{data_fingerprint(train)}: harden it on the dataset it was trained on")
    infeasible = np.nonzero(item_labels(train.reader) == 0)[0]
    order = np.random.default_rng(cfg.seed).permutation(infeasible)
    if cfg.rounds * cfg.items > len(order):
        raise LearningError(f"--rounds x --items = {cfg.rounds * cfg.items} exceeds the {len(order)} infeasible "
                            f"training items")
    out.mkdir(parents=True, exist_ok=True)  # once the inputs are known good: a refused run leaves no folder
    region = fit_region(model, Path(cfg.data), cfg.latent_region, cfg.latent_space, device, cfg.seed)
    faces, template = model.faces.cpu().numpy(), model.decoder.template_vertices.cpu().numpy()

    settings = json.loads(json.dumps(to_dict(cfg), default=str))  # plain types only
    # the 2D check judges decoded meshes, so a refined ψ' (learning.decoder_refine) makes another run
    settings["decoder_refine"] = base.config.get("decoder_refine")
    # an already hardened checkpoint hardens on: its rounds stay on record, and a run of the
    # checkpoint it came from is not resumed with it
    settings["previous_hardening"] = base.config.get("hardening")
    # two checkpoints of one stage, step and data (task-driven.pt and task-driven-sharp.pt) differ here
    settings["checkpoint_digest"] = weights_digest(model)
    settings["val_fingerprint"] = data_fingerprint(val)  # the rounds' validation, the same in every round
    start, history, pool = 0, [], _Pairs(*(torch.empty(0, d, device=device)
                                           for d in (TASK_LATENT, model.cfg.tool_encoder.latent)),
                                         torch.empty(0, dtype=torch.long, device=device))
    if (out / STATE).is_file():
        start, history, pool = _resume(out / STATE, cfg, settings, base, sigma, opt, device)
    t0 = time.perf_counter()
    real = _encoded_pairs(model, train, stratified(item_groups(train), cfg.real_items), device)
    held = _encoded_pairs(model, val, stratified(item_groups(val), cfg.val_items), device)
    if start == 0:
        history.append(_report(model, 0, held, {}))
    log.info("encoded %d training and %d validation pairs in %.0f s", len(real.y), len(held.y),
             time.perf_counter() - t0)
    for r in range(start, cfg.rounds):
        t1 = time.perf_counter()
        pool, mine = _mine(cfg, model, train, [int(i) for i in order[r * cfg.items:(r + 1) * cfg.items]], region,
                           pool, faces, template, executor, device)
        _fine_tune(sigma, opt, real, pool, cfg, r)
        history.append(_report(model, r + 1, held, mine | {"pool": len(pool.y), "round_s": time.perf_counter() - t1}))
        log.info("round %d: %s", r + 1, json.dumps(history[-1]))
        ck = Checkpoint(base.step, base.stage, base.config | {"hardening": settings | {"round": r + 1}},
                        base.model_config, base.seed, base.data_fingerprint, code_version(),
                        model.state_dict(), metrics=base.metrics | {f"hardened_{k}": v for k, v in history[-1].items()
                                                                   if isinstance(v, (int, float))},
                        extras=region.state() if isinstance(region, PrincipalCoordinates) else {})
        save_checkpoint(out / f"round{r + 1}.pt", ck)
        state = Checkpoint(base.step, base.stage, settings, base.model_config, base.seed, base.data_fingerprint,
                           code_version(), {f"classifier.{k}": v for k, v in sigma.state_dict().items()},
                           optimizer=opt.state_dict(),
                           trainer={"round": r + 1, "pool_zg": pool.zg.cpu(), "pool_zt": pool.zt.cpu(),
                                    "pool_y": pool.y.cpu(), "history": json.dumps(history)})
        save_checkpoint(out / STATE, state)
        write_json(out / "history.json", history)
    last = out / f"round{cfg.rounds}.pt"
    save_checkpoint(out / "hardened.pt", load_checkpoint(last), half=True)
    return {"rounds": history, "checkpoint": str(out / "hardened.pt")}


def _resume(path: Path, cfg: HardenConfig, settings: dict, base: Checkpoint, sigma, opt, device
            ) -> tuple[int, list[dict], _Pairs]:
    """(rounds done, history, labelled pool) of a stopped run, its σ and optimiser loaded; refused
    when the run had other settings or another checkpoint."""
    state = load_checkpoint(path, device)
    # fields added since the run started take their defaults; a run from before the digest and the
    # validation data were recorded is matched by the checkpoint's stage, step and data alone
    old = (field_defaults(HardenConfig) | {k: settings[k] for k in ("checkpoint_digest", "val_fingerprint")}
           | state.config)
    differ = {k: (old.get(k), v) for k, v in settings.items() if k not in MOVABLE and old.get(k) != v}
    differ |= {f"checkpoint {k}": (getattr(state, k), getattr(base, k)) for k in ("stage", "step", "data_fingerprint")
               if getattr(state, k) != getattr(base, k)}
    if differ:
        said = "; ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in differ.items())
        if "val_fingerprint" in differ:
            said += f"; {cfg.data}/val is another build than the stopped run's"
        raise LearningError(f"{path}: this run was started with other settings or another checkpoint ({said}); "
                            f"resume with the same flags and checkpoint (only {', '.join(MOVABLE)} may change), "
                            f"or give a new --out")
    load_weights(sigma, {k[len("classifier."):]: v for k, v in state.model.items()}, str(path))
    opt.load_state_dict(state.optimizer)
    t = state.trainer
    start, history = int(t["round"]), json.loads(t["history"])
    if cfg.rounds < start:
        raise LearningError(f"{path}: this run has finished {start} rounds; --rounds {cfg.rounds} would "
                            f"ship an older one (its round<k>.pt are in {path.parent}); give --rounds {start} or more")
    log.info("resuming after round %d with %d labelled latents", start, len(t["pool_y"]))
    return start, history, _Pairs(t["pool_zg"].to(device), t["pool_zt"].to(device), t["pool_y"].to(device))


def _mine(cfg: HardenConfig, model, train, items: list[int], region, pool: _Pairs, faces, template,
          executor: Executor | None, device) -> tuple[_Pairs, dict]:
    """One round's new labels: σ imagines on the infeasible training ``items``, and every latent it
    passed through, decoded and judged by the 2D check, joins ``pool``. Returns the pool and the
    round's record."""
    t0 = time.perf_counter()
    mined = _encoded_pairs(model, train, items, device)
    icfg = ImagineConfig("gradient", cfg.imagine_lr, cfg.max_steps, snapshots=cfg.snapshots, seed=cfg.seed)
    model.classifier.requires_grad_(False)
    res = imagine_in_region(task_bound_logits(model, mined.zg), mined.zt, icfg, region)
    model.classifier.requires_grad_(True)
    rows, z = imagined_latents(res, cfg.max_steps)
    verdicts = judge_all(train.reader, [items[k] for k in rows], decode(model, z.to(device)), faces, template,
                         executor)
    y = torch.tensor([int(v.feasible) for v, _ in verdicts], device=device)
    pool = _Pairs(torch.cat([pool.zg, mined.zg[torch.as_tensor(rows, device=device)]]),
                  torch.cat([pool.zt, z.to(device)]), torch.cat([pool.y, y]))
    final = slice(len(rows) - len(items), len(rows))  # each instance's final latent comes last
    return pool, {**res.stop_summary(), "judged": len(rows), "feasible_share": float(y.float().mean()),
                  "final_feasible_share": float(y[final].float().mean()), "imagine_judge_s": time.perf_counter() - t0}


def _fine_tune(sigma, opt, real: _Pairs, pool: _Pairs, cfg: HardenConfig, round_: int) -> None:
    sigma.train()
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + round_)
    n_real = round(cfg.batch_size * cfg.real_share)
    for _ in range(cfg.steps):
        parts = [real.sample(n_real, gen), pool.sample(cfg.batch_size - n_real, gen)]
        h, y = torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
        loss = F.cross_entropy(sigma(h), y)
        if not torch.isfinite(loss):
            raise LearningError(f"hardening round {round_}: σ's loss is not finite ({loss.item()})")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    sigma.eval()


def _report(model, round_: int, held: _Pairs, extra: dict) -> dict:
    loss, acc = accuracy(model, held)
    return {"round": round_, "val_task_loss": loss, "val_acc": acc} | extra
