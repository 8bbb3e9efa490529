"""Training: checkpoints (round trip, corrupt / wrong files), overfitting a batch, resume, tiny run.

The data are a small synthetic set in the dataset's batch contract, with tool views rendered
by MuJoCo from real ToolSpecs; task images hold a green mark whose height encodes a required
tool length, and the label says whether the tool's handle is that long.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import shutil
import time

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset, Subset, default_collate

from learning.checkpoint import Checkpoint, CheckpointError, load_checkpoint, load_model, load_weights, save_checkpoint
from learning.config import to_dict
from learning.data import balanced_items
from learning.errors import LearningError
from learning.evaluate import evaluate
from learning.networks import TaskEncoderConfig, ToolSynthModel
from learning.train import TrainConfig, _trainable, stage_lr, stage_seconds, train, train_step
from sim.specs import ToolSpec

VIEW = 32
TOOLS = (ToolSpec("stick", 0.30, 0.04, 0.02), ToolSpec("stick", 0.60, 0.03, 0.02, texture=3),
         ToolSpec("hook", 0.40, 0.03, 0.02, 0.12, "right", 1), ToolSpec("hook", 0.55, 0.05, 0.025, 0.15, "left", 2))


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: on shared cores, OpenMP's spin-waiting threads made these tests 5-10x
    slower whenever another process was busy (measured 109 s vs 12 s for the 50-step test)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def views() -> tuple[torch.Tensor, torch.Tensor]:
    """(T, 13, 3, S, S) RGB and (T, 13, 1, S, S) silhouettes in [0, 1], rendered at 64 px, area-downsampled."""
    from models.tools import tool_mesh
    from sim.render import render_tool_views

    rgb, sil = [], []
    for t in TOOLS:
        r, s = render_tool_views(tool_mesh(t), t.texture, size=64)
        rgb.append(F.avg_pool2d(torch.tensor(r).permute(0, 3, 1, 2).float() / 255, 64 // VIEW))
        sil.append(F.avg_pool2d(torch.tensor(s).float()[:, None], 64 // VIEW))
    return torch.stack(rgb), torch.stack(sil)


class SyntheticToolData(Dataset):
    def __init__(self, n: int, views, seed: int = 0, scenarios=(0, 1, 2, 3)) -> None:
        self.n, (self.rgb, self.sil), self.seed, self.scenarios = n, views, seed, scenarios

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, i])
        t = i % len(TOOLS)
        v = rng.choice(13, 2, replace=False)
        need = rng.uniform(0.2, 0.65)  # [m]
        img = torch.zeros(3, 128, 128)
        row = int(124 - need / 0.7 * 124)
        img[1, row:row + 4, 60:68] = 1.0
        return {"task_image": img, "view_rgb": self.rgb[t, v], "view_sil": self.sil[t, v],
                "view_index": torch.tensor(v, dtype=torch.int64),
                "label": torch.tensor(float(TOOLS[t].handle_length >= need)),
                "scenario": torch.tensor(self.scenarios[i % len(self.scenarios)], dtype=torch.int64)}


@pytest.fixture(scope="module")
def data(views):
    return SyntheticToolData(48, views), SyntheticToolData(20, views, seed=1, scenarios=(0, 1, 2, 3, 4))


def _ckpt(model: ToolSynthModel, cfg: TrainConfig) -> Checkpoint:
    return Checkpoint(step=7, stage="recon", config=to_dict(cfg), model_config=to_dict(cfg.model), seed=cfg.seed,
                      data_fingerprint="sha256:test", code_version="test", model=model.state_dict())


def test_checkpoint_round_trip_full_and_half(tmp_path):
    cfg = TrainConfig.tiny(str(tmp_path), view_size=VIEW)
    model = ToolSynthModel(cfg.model)
    for half in (False, True):
        path = save_checkpoint(tmp_path / f"m{half}.pt", _ckpt(model, cfg), half=half)
        loaded, ck = load_model(path)
        assert ck.step == 7 and ck.seed == cfg.seed and ck.data_fingerprint == "sha256:test"
        assert ck.config == to_dict(cfg)
        for k, v in model.state_dict().items():
            tol = 1e-3 * (1 + v.abs().max().item()) if half and v.is_floating_point() else 0
            assert torch.allclose(loaded.state_dict()[k].float(), v.float(), atol=tol), k
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mFalse.pt", "mTrue.pt"]  # no temporary file left


def test_corrupt_or_wrong_checkpoints_fail_clearly(tmp_path):
    cfg = TrainConfig.tiny(str(tmp_path), view_size=VIEW)
    model = ToolSynthModel(cfg.model)
    good = save_checkpoint(tmp_path / "good.pt", _ckpt(model, cfg))
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(truncated)
    damaged = tmp_path / "damaged.pt"  # bytes flipped inside a weight: torch.load alone reads it as NaNs
    data = bytearray(good.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 200] = bytes(b ^ 0xFF for b in data[middle:middle + 200])
    damaged.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="is corrupt: its record .* does not match the checksum"):
        load_checkpoint(damaged)
    odd = torch.load(good, weights_only=True) | {"model_config": "tiny"}
    torch.save(odd, tmp_path / "odd.pt")
    with pytest.raises(CheckpointError, match=r"wrong type: model_config \(str, expected dict\)"):
        load_checkpoint(tmp_path / "odd.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": model.state_dict()}, foreign)
    with pytest.raises(CheckpointError, match="not a toolsynth checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="no checkpoint file"):
        load_checkpoint(tmp_path / "missing.pt")
    other = ToolSynthModel()  # the default (larger) architecture
    with pytest.raises(CheckpointError, match="does not fit this model"):
        load_weights(other, load_checkpoint(good).model, "good.pt")


def test_a_checkpoint_of_another_format_version_or_lacking_a_field_is_refused(tmp_path):
    cfg = TrainConfig.tiny(str(tmp_path), view_size=VIEW)
    good = save_checkpoint(tmp_path / "good.pt", _ckpt(ToolSynthModel(cfg.model), cfg))
    payload = torch.load(good, weights_only=True)
    torch.save(payload | {"format_version": 2}, tmp_path / "newer.pt")  # a real archive: its checksums hold
    with pytest.raises(CheckpointError, match="format version 2; this code reads version 1"):
        load_checkpoint(tmp_path / "newer.pt")
    torch.save({k: v for k, v in payload.items() if k != "seed"}, tmp_path / "no-seed.pt")
    with pytest.raises(CheckpointError, match=r"lacks the checkpoint fields \['seed'\]"):
        load_checkpoint(tmp_path / "no-seed.pt")


def test_loss_falls_on_a_fixed_batch_within_50_steps(data):
    cfg = TrainConfig.tiny("unused", view_size=VIEW)
    torch.manual_seed(0)
    model = ToolSynthModel(cfg.model)
    batch = default_collate([data[0][i] for i in range(4)])
    opt = torch.optim.Adam(_trainable(model, "task-driven"), lr=3e-4)  # 1e-3 made phi / sigma spike
    history = []
    for _ in range(50):
        losses = train_step(model, batch, "task-driven", cfg)
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    first = history[0]
    last = {k: float(np.mean([h[k] for h in history[-5:]])) for k in first}
    assert last["total"] < 0.7 * first["total"], (first, last)
    assert last["iou"] < 0.9 * first["iou"], (first, last)
    assert last["task"] < 0.5 * first["task"], (first, last)


def test_only_the_task_driven_variant_sends_the_task_loss_into_psi(data):
    """Paper §3.3: task-driven back-propagates σ's loss into ψ; task-unaware trains φ and σ on ψ's
    fixed latents. Without the reconstruction term, ψ's gradient can only be the task's."""
    cfg = TrainConfig.tiny("unused", view_size=VIEW, recon_in_predictor=False)
    torch.manual_seed(0)
    model = ToolSynthModel(cfg.model)
    batch = default_collate([data[0][i] for i in range(4)])
    for stage, psi_learns in (("task-driven", True), ("task-unaware", False)):
        model.zero_grad(set_to_none=True)
        _trainable(model, stage)
        train_step(model, batch, stage, cfg)["total"].backward()
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.tool_encoder.parameters()) == psi_learns
        assert all(p.grad is None for p in model.decoder.parameters())  # ψ' takes no part in σ's loss
        assert all(p.grad is not None for p in model.classifier.parameters())


def _weights(path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path).model


def test_resume_after_a_kill_continues_where_it_stopped(tmp_path, data):
    train_set, val_set = data
    common = {"view_size": VIEW, "variant": "task-driven", "recon_steps": 10, "predictor_steps": 8, "tensorboard": False}
    straight = TrainConfig.tiny(str(tmp_path / "straight"), **common)
    train(straight, train_set, val_set)

    killed = TrainConfig.tiny(str(tmp_path / "killed"), **common | {"tensorboard": True, "log_every": 1})

    class Kill(Exception):
        pass

    def kill(stage: str, step: int) -> None:
        if stage == "task-driven" and step == 17:  # latest.pt was written at step 15 (checkpoint_every = 5)
            raise Kill

    with pytest.raises(Kill):
        train(killed, train_set, val_set, callback=kill)
    assert load_checkpoint(tmp_path / "killed" / "task-driven" / "latest.pt").step == 15
    recorded = tmp_path / "killed" / "config.json"  # as written before select_scenarios took letters
    recorded.write_text(json.dumps({**json.loads(recorded.read_text()), "select_scenarios": [0, 1, 2, 3]}))
    seen: list[tuple[str, int]] = []
    time.sleep(1.1)  # TensorBoard orders a log's event files by the second in their names, as a resume's come later
    train(killed, train_set, val_set, callback=lambda s, k: seen.append((s, k)))
    assert seen[0] == ("task-driven", 16)  # recon was finished and is skipped; steps 16.. re-run
    with pytest.raises(LearningError, match=r"another config \(fields \['select_scenarios'\]"):
        train(dataclasses.replace(killed, select_scenarios=("A", "B")), train_set, val_set)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "killed" / "tensorboard" / "task-driven"))
    steps = [e.step for e in events.Reload().Scalars("task-driven/train/total")]
    assert steps == list(range(11, 19))  # each step once: the killed run's 16 and 17 were logged again
    for name in ("final.pt", "best.pt"):
        a, b = _weights(tmp_path / "straight" / "task-driven" / name), _weights(tmp_path / "killed" / "task-driven" / name)
        assert load_checkpoint(tmp_path / "killed" / "task-driven" / name).step == \
            load_checkpoint(tmp_path / "straight" / "task-driven" / name).step
        for k in a:
            assert torch.equal(a[k], b[k]), (name, k)


def test_a_resume_takes_a_best_pt_newer_than_its_state_as_the_best_so_far(tmp_path, data):
    # A kill between a validation's best.pt and the latest.pt after it leaves best.pt a step ahead
    # of the state the resume starts from. Where the replayed step's loss comes out a little worse
    # (CUDA), the state must not keep the older best loss while best.pt holds the newer weights.
    train_set, val_set = data
    cfg = TrainConfig.tiny(str(tmp_path / "run"), view_size=VIEW, variant="task-driven", recon_steps=10,
                           predictor_steps=8, tensorboard=False)

    class Kill(Exception):
        pass

    def kill(stage: str, step: int) -> None:
        if stage == "task-driven" and step == 17:  # latest.pt and best.pt at step 15
            raise Kill

    with pytest.raises(Kill):
        train(cfg, train_set, val_set, callback=kill)
    best = tmp_path / "run" / "task-driven" / "best.pt"
    ahead = load_checkpoint(best)
    ahead.step, ahead.metrics = 16, {**ahead.metrics, "task_loss": 1e-6}  # as if validated at 16, before the kill
    save_checkpoint(best, ahead)
    train(cfg, train_set, val_set)
    assert load_checkpoint(best).step == 16  # no replayed validation beat it
    assert load_checkpoint(tmp_path / "run" / "task-driven" / "final.pt").trainer["best_step"] == 16


def test_a_killed_start_over_keeps_nothing_of_the_run_before(tmp_path, data, views):
    train_set, val_set = data
    common = {"view_size": VIEW, "variant": "task-driven", "recon_steps": 6, "predictor_steps": 4, "tensorboard": False}
    first = TrainConfig.tiny(str(tmp_path / "run"), **common)
    train(first, train_set, val_set)
    stale = tmp_path / "first-final.pt"
    shutil.copy(tmp_path / "run" / "task-driven" / "final.pt", stale)
    again = dataclasses.replace(first, lr=3 * first.lr, resume=False)

    class Kill(Exception):
        pass

    def kill(stage: str, step: int) -> None:
        if stage == "recon" and step == 2:
            raise Kill

    with pytest.raises(Kill):
        train(again, train_set, val_set, callback=kill)
    assert not any((tmp_path / "run" / "task-driven").glob("*.pt"))  # the first run's stage files are gone
    resumed = dataclasses.replace(again, resume=True)
    train(resumed, train_set, val_set)
    for name in ("final.pt", "best.pt", "model.pt"):
        assert load_checkpoint(tmp_path / "run" / "task-driven" / name).config["lr"] == again.lr
    final = tmp_path / "run" / "task-driven" / "final.pt"
    with pytest.raises(CheckpointError, match="chose its best step on val data"):  # selection needs the same val
        train(resumed, train_set, SyntheticToolData(20, views, seed=2, scenarios=(0, 1, 2, 3, 4)))
    shutil.copy(stale, final)  # a stage file of another run in its place is refused, not skipped on
    with pytest.raises(CheckpointError, match=r"comes from a run with another config \(fields \['lr'\]"):
        train(resumed, train_set, val_set)


def test_an_empty_or_misshapen_split_is_refused_before_training(tmp_path, data):
    train_set, val_set = data
    with pytest.raises(LearningError, match="train split holds no items"):
        train(TrainConfig.tiny(str(tmp_path / "a"), view_size=VIEW), Subset(train_set, []), val_set)
    with pytest.raises(LearningError, match=rf"train split item 'view_rgb' must have shape \(2, 3, {2 * VIEW}, "):
        train(TrainConfig.tiny(str(tmp_path / "b"), view_size=2 * VIEW), train_set, val_set)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()  # nothing written


def test_best_pt_holds_the_step_of_the_lowest_validation_task_loss(tmp_path, data, monkeypatch):
    import learning.train as train_module

    seen: list[tuple[str, int, float]] = []
    real = train_module._Run.validate

    def spy(self, model, stage, step, items, tag="val"):  # records every validation, changes none
        metrics = real(self, model, stage, step, items, tag)
        seen.append((stage, step, metrics.get("task_loss", math.nan)))
        return metrics

    monkeypatch.setattr(train_module._Run, "validate", spy)
    # a rate too high for the tiny model: the task loss rises after the first validation, so the
    # lowest is not simply the last
    cfg = TrainConfig.tiny(str(tmp_path / "run"), view_size=VIEW, variant="task-driven", predictor_steps=12,
                           val_every=3, tensorboard=False, lr=3e-3)
    train(cfg, *data)
    during = [(step, loss) for stage, step, loss in seen[:-1] if stage == "task-driven"]  # the last: best.pt's
    assert len(during) >= 4 and len({loss for _, loss in during}) > 1
    best = load_checkpoint(tmp_path / "run" / "task-driven" / "best.pt")
    assert (best.step, best.metrics["task_loss"]) == min(during, key=lambda sl: sl[1]) and best.step < during[-1][0]


def test_model_pt_ships_the_best_step_not_the_last(tmp_path, data, monkeypatch):
    import learning.train as train_module

    real = train_module._Run.validate
    seen: list[int] = []

    def scripted(self, model, stage, step, items, tag="val"):  # the stage's first validation is the best
        metrics = real(self, model, stage, step, items, tag)
        if stage == "task-driven" and tag == "val":
            metrics["task_loss"] = 1.0 if seen else 0.1
            seen.append(step)
        return metrics

    monkeypatch.setattr(train_module._Run, "validate", scripted)
    cfg = TrainConfig.tiny(str(tmp_path / "run"), view_size=VIEW, variant="task-driven", recon_steps=2,
                           predictor_steps=6, val_every=3, tensorboard=False)
    metrics = train(cfg, *data)
    sdir = tmp_path / "run" / "task-driven"
    best, shipped = load_checkpoint(sdir / "best.pt"), load_checkpoint(sdir / "model.pt")
    assert len(seen) >= 2 and best.step == seen[0] < load_checkpoint(sdir / "final.pt").step == 2 + 6
    assert shipped.step == metrics["task-driven"]["best_step"] == seen[0]
    for k, v in best.model.items():
        if v.is_floating_point():
            assert torch.allclose(shipped.model[k].float(), v.float(), rtol=1e-2, atol=1e-3), k  # fp16 of best.pt


def test_validation_without_the_selected_types_is_refused(tmp_path, data):
    cfg = TrainConfig.tiny(str(tmp_path / "run"), view_size=VIEW, variant="task-driven", recon_steps=2,
                           predictor_steps=2, val_items=2, select_scenarios=("D",), tensorboard=False)
    with pytest.raises(LearningError, match=r"the 2 validation items hold no task of the types \['D'\]"):
        train(cfg, *data)  # items 0 and 19, of types A and E: best.pt would be chosen on nothing


def test_tiny_preset_trains_both_variants_end_to_end(tmp_path, data):
    train_set, val_set = data
    cfg = TrainConfig.tiny(str(tmp_path / "run"), view_size=VIEW)
    metrics = train(cfg, train_set, val_set)
    run = tmp_path / "run"
    for variant in ("task-driven", "task-unaware"):
        m = metrics[variant]
        assert {"acc_A", "acc_E", "n_E"} <= set(m)
        _, ck = load_model(run / variant / "model.pt")
        assert ck.stage == variant and ck.step == m["best_step"] and ck.data_fingerprint == metrics["data_fingerprint"]
        # the reported metrics are those of the selected checkpoint, measured again here on the same items
        best, _ = load_model(run / variant / "best.pt")
        items = Subset(val_set, balanced_items(val_set, cfg.final_val_items))
        again, _ = evaluate(best, DataLoader(items, batch_size=cfg.val_batch_size), torch.device("cpu"))
        for key in ("iou_heldout", "task_loss", "acc", "acc_A"):
            assert m[key] == pytest.approx(again[key], rel=1e-4, abs=1e-6), key
    # task-unaware froze psi and psi': its shipped encoder equals the reconstruction stage's
    recon = _weights(run / "recon" / "final.pt")
    unaware = _weights(run / "task-unaware" / "final.pt")
    driven = _weights(run / "task-driven" / "final.pt")
    assert all(torch.equal(recon[k], unaware[k]) for k in recon if k.startswith(("tool_encoder", "decoder")))
    assert not all(torch.equal(recon[k], driven[k]) for k in recon if k.startswith("tool_encoder"))
    assert json.loads((run / "metrics.json").read_text())["task-driven"]["best_step"] == metrics["task-driven"]["best_step"]
    logs = {p.parent.name for p in (run / "tensorboard").glob("*/events.out.tfevents.*")}
    assert logs == {"recon", "task-driven", "task-unaware"}  # a TensorBoard log per stage
    seconds = stage_seconds(run)
    assert list(seconds) == ["recon", "task-driven", "task-unaware"] and all(s > 0 for s in seconds.values())


def test_init_trains_a_variant_on_from_its_checkpoint(tmp_path, data):
    train_set, val_set = data
    common = {"view_size": VIEW, "variant": "task-driven", "recon_steps": 10, "predictor_steps": 6, "tensorboard": False}
    train(TrainConfig.tiny(str(tmp_path / "base"), **common), train_set, val_set)
    init = tmp_path / "base" / "task-driven" / "final.pt"
    seen: list[tuple[str, int]] = []
    metrics = train(TrainConfig.tiny(str(tmp_path / "on"), init=str(init), **common), train_set, val_set,
                    callback=lambda s, k: seen.append((s, k)))
    assert seen == [("task-driven", k) for k in range(17, 23)]  # no reconstruction stage; steps 16 + 1 .. 16 + 6
    assert not (tmp_path / "on" / "recon").exists() and metrics["init"] == {"path": str(init), "step": 16}
    assert load_checkpoint(tmp_path / "on" / "task-driven" / "final.pt").step == 22
    # zero steps keep the initial weights: the stage starts from the checkpoint, not from fresh ones
    train(TrainConfig.tiny(str(tmp_path / "zero"), init=str(init), **{**common, "predictor_steps": 0}),
          train_set, val_set)
    a, b = _weights(init), _weights(tmp_path / "zero" / "task-driven" / "best.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    # starting over in the run folder the checkpoint lies in reads it before clearing the folder
    train(TrainConfig.tiny(str(tmp_path / "base"), init=str(init), resume=False, **common), train_set, val_set)
    assert load_checkpoint(tmp_path / "base" / "task-driven" / "final.pt").step == 22
    with pytest.raises(CheckpointError, match="is a 'task-driven' checkpoint; --variant is 'task-unaware'"):
        train(TrainConfig.tiny(str(tmp_path / "tu"), init=str(init), **{**common, "variant": "task-unaware"}),
              train_set, val_set)
    with pytest.raises(CheckpointError, match="trained on data"):
        train(TrainConfig.tiny(str(tmp_path / "other"), init=str(init), **common), data[1], val_set)
    with pytest.raises(LearningError, match="not 'both'"):
        TrainConfig.tiny(str(tmp_path / "both"), init=str(init), variant="both")


def test_recon_from_starts_fresh_predictor_stages_on_another_checkpoints_psi(tmp_path, data):
    train_set, val_set = data
    common = {"view_size": VIEW, "recon_steps": 10, "predictor_steps": 6, "tensorboard": False}
    train(TrainConfig.tiny(str(tmp_path / "base"), variant="task-unaware", **common), train_set, val_set)
    source = tmp_path / "base" / "task-unaware" / "final.pt"
    cfg = TrainConfig.tiny(str(tmp_path / "gn"), variant="task-unaware", recon_from=str(source), **common)
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, task_encoder=TaskEncoderConfig(norm="group")))
    seen: list[tuple[str, int]] = []
    train(cfg, train_set, val_set, callback=lambda s, k: seen.append((s, k)))
    assert seen == [("task-unaware", k) for k in range(11, 17)]  # no reconstruction steps ran
    src, recon = _weights(source), _weights(tmp_path / "gn" / "recon" / "final.pt")
    psi = [k for k in src if k.startswith(("tool_encoder", "decoder"))]
    assert psi and all(torch.equal(src[k], recon[k]) for k in psi)
    torch.manual_seed(cfg.seed)  # φ and σ as a fresh run of the same config and seed has them
    fresh = ToolSynthModel(cfg.model).state_dict()
    assert all(torch.equal(fresh[k], recon[k]) for k in fresh if k.startswith(("task_encoder", "classifier")))
    unaware = _weights(tmp_path / "gn" / "task-unaware" / "final.pt")
    assert all(torch.equal(src[k], unaware[k]) for k in psi)  # frozen in the task-unaware stage
    other = dataclasses.replace(cfg, out=str(tmp_path / "other"), model=dataclasses.replace(
        cfg.model, tool_encoder=dataclasses.replace(cfg.model.tool_encoder, latent=16),
        decoder=dataclasses.replace(cfg.model.decoder, latent=16)))
    with pytest.raises(CheckpointError, match="another tool_encoder and decoder config"):
        train(other, train_set, val_set)
    with pytest.raises(LearningError, match="both replace the reconstruction stage"):
        TrainConfig.tiny("unused", variant="task-unaware", init=str(source), recon_from=str(source))


def test_cosine_schedule_runs_from_lr_to_zero():
    cosine = TrainConfig.tiny("unused", lr=2e-4, lr_schedule="cosine")
    rates = [stage_lr(cosine, k, 10) for k in range(11)]
    assert rates[0] == pytest.approx(2e-4) and rates[5] == pytest.approx(1e-4) and rates[10] == pytest.approx(0.0)
    assert all(a > b for a, b in itertools.pairwise(rates))
    assert rates[2] + rates[8] == pytest.approx(2e-4)  # symmetric about the midpoint
    assert stage_lr(TrainConfig.tiny("unused", lr=2e-4), 7, 10) == 2e-4
    with pytest.raises(LearningError, match="lr_schedule must be one of"):
        TrainConfig.tiny("unused", lr_schedule="linear")


def test_step_sampler_is_a_function_of_the_step_and_covers_each_epoch():
    from learning.data import EpochIndexed, StepBatchSampler

    full = list(StepBatchSampler(10, 4, seed=3, start_step=0, stop_step=5))
    resumed = list(StepBatchSampler(10, 4, seed=3, start_step=2, stop_step=5))
    assert resumed == full[2:]
    keys = [k for batch in full for k in batch]
    assert sorted(i for e, i in keys if e == 0) == list(range(10))  # positions 0..9: epoch 0, each item once
    assert {e for e, _ in keys} == {0, 1}

    class Epochs:
        epoch = 0

        def set_epoch(self, e):
            self.epoch = e

        def __len__(self):
            return 10

        def __getitem__(self, i):
            return (self.epoch, i)

    assert EpochIndexed(Epochs())[(3, 7)] == (3, 7)


def test_the_data_fingerprint_follows_tasks_and_labels_but_not_the_drawn_views(data):
    from learning.data import data_fingerprint

    train_set, _ = data

    class Altered(Dataset):  # train_set with one item's label or tool views changed
        def __init__(self, key, value):
            self.key, self.value = key, value

        def __len__(self):
            return len(train_set)

        def __getitem__(self, i):
            item = dict(train_set[i])
            if i == 0:  # item 0 is always among the hashed ones (0, n // 2, n - 1)
                item[self.key] = self.value(item[self.key])
            return item

    base = data_fingerprint(train_set)
    assert base == data_fingerprint(SyntheticToolData(48, (train_set.rgb, train_set.sil)))  # same items, same print
    assert data_fingerprint(Altered("label", lambda y: 1.0 - y)) != base  # a flipped label is other data
    assert data_fingerprint(Altered("view_rgb", lambda v: v.flip(0))) == base  # views are drawn at random
    assert data_fingerprint(Subset(train_set, range(47))) != base  # one item fewer

    class Fingerprinted(Altered):
        fingerprint = "sha256:manifest"

    assert data_fingerprint(Fingerprinted("label", lambda y: y)) == "sha256:manifest"  # the dataset's own wins


def test_validation_subsets_are_stratified_over_type_and_label():
    from learning.data import evenly_spaced, stratified

    groups = np.tile(np.arange(10), 250)  # the val split's cycle: types A-E x labels
    plain = groups[evenly_spaced(len(groups), 1000)] % 5  # what stratified replaces: type C never picked
    assert 2 not in set(plain.tolist())
    picks = stratified(groups, 1000)
    assert len(picks) == len(set(picks)) == 1000
    assert np.bincount(groups[picks]).tolist() == [100] * 10
    odd = stratified(groups, 13)  # remainders go to the first groups
    assert np.bincount(groups[odd], minlength=10).tolist() == [2, 2, 2] + [1] * 7
    few = stratified(groups, 4)  # fewer items than groups: the last groups get none, not all
    assert np.bincount(groups[few], minlength=10).tolist() == [1] * 4 + [0] * 6
    assert stratified(groups, 0) == list(range(2500))
    small = np.array([0, 0, 0, 1])  # a group smaller than its quota gives what it has
    assert sorted(stratified(small, 3)) == [0, 2, 3]


def test_a_run_folder_whose_config_is_not_one_is_refused_by_name(tmp_path):
    from learning.train import _check_run_dir

    cfg = TrainConfig.tiny(str(tmp_path), view_size=VIEW)
    (tmp_path / "recon").mkdir()
    (tmp_path / "recon" / "latest.pt").write_bytes(b"a started run")
    for text in ("[]", "{not json", "\udcff"):
        (tmp_path / "config.json").write_text(text, errors="surrogateescape")
        with pytest.raises(LearningError, match=f"{tmp_path / 'config.json'} is not a config this code can resume"):
            _check_run_dir(cfg, tmp_path)
    assert (tmp_path / "recon" / "latest.pt").read_bytes() == b"a started run"  # nothing of the run removed
