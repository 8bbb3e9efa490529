"""The shipped checkpoints: within the size budget, loadable, and with the provenance their card gives."""

from pathlib import Path

import pytest

from learning.checkpoint import load_checkpoint, load_model
from learning.ensemble import load_sigmas
from toolsynth.demo import CHECKPOINTS

SHIPPED = sorted(CHECKPOINTS.glob("*.pt"))
SIGMAS = "-sigmas.pt"  # σ ensemble files (toolsynth ensemble), each for the checkpoint its name starts with


def test_every_shipped_checkpoint_fits_the_budget_and_loads():
    assert {p.name for p in SHIPPED} >= {f"{v}{s}.pt" for v in ("task-driven", "task-unaware")
                                         for s in ("", "-hardened", "-long", "-hardened-sigmas", "-sharp", "-sharp-long", "-sharp-gn")}
    fingerprints = set()
    for path in SHIPPED:
        assert path.stat().st_size <= 20e6, path  # each shipped file at most 20 MB (half precision)
        if path.name.endswith(SIGMAS):
            model, ck = load_model(path.with_name(path.name[:-len(SIGMAS)] + ".pt"))
            assert len(load_sigmas(path, model)) == 1 + len(load_checkpoint(path).config["ensemble"]["members"])
        else:
            _, ck = load_model(path)
        assert ck.stage in ("task-driven", "task-unaware"), path
        fingerprints.add(ck.data_fingerprint)
    assert len(fingerprints) == 1  # all trained on the one dataset of the README's build commands


@pytest.mark.parametrize("variant", ["task-driven", "task-unaware"])
def test_long_checkpoints_train_on_from_the_protocol_ones(variant):
    _, base = load_model(CHECKPOINTS / f"{variant}.pt")
    _, long = load_model(CHECKPOINTS / f"{variant}-long.pt")
    assert long.stage == variant and Path(long.config["init"]).name == f"{variant}.pt"
    assert long.config["lr_schedule"] == "cosine"
    assert base.step < long.step <= base.step + long.config["predictor_steps"]
    assert long.metrics["acc"] > base.metrics["acc"]  # val A-D accuracy, the card's table


@pytest.mark.parametrize("variant", ["task-driven", "task-unaware"])
def test_sharp_checkpoints_are_the_curriculum_at_the_sharper_sigma(variant):
    _, sharp = load_model(CHECKPOINTS / f"{variant}-sharp.pt")
    assert sharp.stage == variant and sharp.model_config["sigma_ndc"] == 5e-5
    assert sharp.config["lr_schedule"] == "cosine" and Path(sharp.config["recon_from"]).name == "final.pt"
    assert sharp.step <= sharp.config["recon_steps"] + sharp.config["predictor_steps"]
    assert sharp.metrics["iou_heldout"] >= 0.85  # the card's claim: held-out IoU on all val, measured at the end


@pytest.mark.parametrize("variant", ["task-driven", "task-unaware"])
def test_sharp_long_checkpoints_meet_both_targets_of_the_model(variant):
    _, sharp = load_model(CHECKPOINTS / f"{variant}-sharp.pt")
    _, long = load_model(CHECKPOINTS / f"{variant}-sharp-long.pt")
    assert long.stage == variant and Path(long.config["init"]).name == f"{variant}-sharp.pt"
    assert long.config["lr_schedule"] == "cosine" and long.model_config == sharp.model_config
    assert sharp.step < long.step <= sharp.step + long.config["predictor_steps"]
    # the card's claims, measured on all val items at the end of the run: A-D accuracy and held-out IoU
    assert long.metrics["acc"] >= 0.95 and long.metrics["iou_heldout"] >= 0.85


@pytest.mark.parametrize("variant", ["task-driven", "task-unaware"])
def test_sharp_gn_checkpoints_meet_both_targets_of_the_model_in_the_protocols_steps(variant):
    _, sharp = load_model(CHECKPOINTS / f"{variant}-sharp.pt")
    _, gn = load_model(CHECKPOINTS / f"{variant}-sharp-gn.pt")
    assert gn.stage == variant and gn.model_config["task_encoder"]["norm"] == "group"
    assert gn.model_config["sigma_ndc"] == sharp.model_config["sigma_ndc"] == 5e-5
    assert gn.config["lr_schedule"] == "cosine" and Path(gn.config["recon_from"]).name == "final.pt"
    assert (gn.config["recon_steps"], gn.config["predictor_steps"], gn.config["batch_size"]) == (10_000, 5_000, 16)
    assert gn.step <= gn.config["recon_steps"] + gn.config["predictor_steps"]
    # the card's claims, measured on all val items at the end of the run: A-D accuracy and held-out IoU
    assert gn.metrics["acc"] >= 0.95 and gn.metrics["iou_heldout"] >= 0.85


@pytest.mark.parametrize("name, iou", [(f"{v}{s}.pt", 0.8 if "sharp" in s or "hardened" in s else 0.7)
                                       for v in ("task-driven", "task-unaware")
                                       for s in ("", "-long", "-sharp", "-sharp-long", "-sharp-gn", "-hardened")])
def test_shipped_models_reconstruct_and_judge_freshly_built_val_items(small_dataset, name, iou):
    """Recomputed here, not read from the file: held-out IoU and task accuracy on the small val
    split the suite builds (10 items of the same samplers; the card's numbers come from all 2,500)."""
    import torch
    from torch.utils.data import DataLoader

    from learning.evaluate import evaluate
    from sim.dataset.torch_data import ToolTaskDataset

    model, _ = load_model(CHECKPOINTS / name)
    val = ToolTaskDataset(small_dataset[0] / "val", tool_size=model.cfg.view_size)
    metrics, _ = evaluate(model, DataLoader(val, batch_size=len(val)), torch.device("cpu"),
                          select_scenarios=("A", "B", "C", "D", "E"))
    assert metrics["iou_heldout"] >= iou and metrics["acc"] >= 0.7, metrics
