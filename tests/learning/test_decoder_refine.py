"""ψ' refinement: only the decoder changes, the selected step is the best on validation, runs resume."""

import dataclasses
import itertools
import json
import math
import shutil

import pytest
import torch

from learning.checkpoint import ENSEMBLE_STAGE, Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from learning.decoder_refine import KEY, DecoderRefineConfig, refine_decoder
from learning.errors import LearningError
from learning.train import cosine_lr
from sim.dataset.torch_data import ToolTaskDataset


def test_cosine_learning_rate_falls_from_lr_to_zero():
    assert cosine_lr(1e-4, 0, 100) == pytest.approx(1e-4)
    assert cosine_lr(1e-4, 50, 100) == pytest.approx(5e-5)
    assert cosine_lr(1e-4, 100, 100) == pytest.approx(0.0, abs=1e-20)
    lrs = [cosine_lr(1.0, s, 10) for s in range(11)]
    assert all(a > b for a, b in itertools.pairwise(lrs))


def test_config_rejects_bad_values(tmp_path):
    for bad in ({"steps": 0}, {"sigma_px2": 0.0}, {"lr": -1.0}, {"also": (tmp_path / "model.pt",)},
                {"also": (tmp_path / "a" / "x.pt", tmp_path / "b" / "x.pt")}):
        with pytest.raises(LearningError):
            DecoderRefineConfig(tmp_path, tmp_path, tmp_path, **bad)


def _args(ckpt, data, out, *extra):
    return ["refine-decoder", "--checkpoint", str(ckpt), "--data", str(data), "--out", str(out), "--steps", "6",
            "--val-every", "2", "--checkpoint-every", "2", "--val-items", "10", *extra]


def test_refine_changes_only_the_decoder_and_copies_it(small_dataset, tiny_run, tmp_path, capsys):
    from toolsynth.cli import main

    base = tiny_run / "task-driven" / "model.pt"
    ck = load_checkpoint(base)
    sibling = tmp_path / "hardened.pt"  # the same ψ with another σ, as a hardened checkpoint has
    other_sigma = {k: (v + 1 if k.startswith("classifier.") else v) for k, v in ck.model.items()}
    save_checkpoint(sibling, Checkpoint(ck.step, ck.stage, ck.config, ck.model_config, ck.seed, ck.data_fingerprint,
                                        ck.code_version, other_sigma), half=True)
    out = tmp_path / "run"
    assert main(_args(base, small_dataset[0], out, "--also", str(sibling), "--lr", "1e-3")) == 0
    result = json.loads((out / "refine.json").read_text())
    history = result["history"]
    assert [h["step"] for h in history] == [0, 2, 4, 6]
    assert result["best_step"] == max(history, key=lambda h: h["iou_heldout"])["step"]
    new, copy = load_checkpoint(out / "model.pt"), load_checkpoint(out / "hardened.pt")
    assert new.config[KEY]["step"] == result["best_step"] and new.stage == ck.stage and new.step == ck.step
    for name, old, refined in (("model", ck.model, new.model), ("copy", other_sigma, copy.model)):
        changed = {k.split(".")[0] for k in old if not torch.equal(old[k].half(), refined[k])}
        assert changed <= {"decoder"}, name
    assert all(torch.equal(new.model[k], copy.model[k]) for k in new.model if k.startswith("decoder."))
    trained = load_checkpoint(out / "latest.pt").model  # step 6: the decoder was trained
    assert any(not torch.equal(ck.model[k].float(), trained[k].float()) for k in ck.model if k.startswith("decoder."))
    if result["best_step"]:  # a trained step won: its decoder is in the files
        assert any(not torch.equal(ck.model[k], new.model[k]) for k in ck.model if k.startswith("decoder."))
    assert main(_args(out / "model.pt", small_dataset[0], tmp_path / "again")) == 2  # refined already
    assert "refined already" in capsys.readouterr().err
    harden = ["harden", "--data", str(small_dataset[0]), "--out", str(tmp_path / "harden"), "--items", "1",
              "--max-steps", "4", "--snapshots", "2", "--steps", "2", "--real-items", "8", "--val-items", "10"]
    assert main([*harden, "--checkpoint", str(base), "--rounds", "1"]) == 0
    capsys.readouterr()  # the 2D check judges decoded meshes: a refined ψ' is another hardening run
    assert main([*harden, "--checkpoint", str(out / "model.pt"), "--rounds", "2"]) == 2
    assert "decoder_refine: None there" in capsys.readouterr().err
    unaware = tmp_path / "unaware.pt"  # ψ frozen at recon there, trained on in task-driven
    shutil.copy(tiny_run / "task-unaware" / "model.pt", unaware)
    assert main(_args(base, small_dataset[0], tmp_path / "other", "--also", str(unaware))) == 2
    assert "ψ differs" in capsys.readouterr().err
    ensemble = save_checkpoint(tmp_path / "sigmas.pt", dataclasses.replace(load_checkpoint(base), stage=ENSEMBLE_STAGE))
    assert main(_args(base, small_dataset[0], tmp_path / "other", "--also", str(ensemble))) == 2
    assert "is a σ ensemble file (toolsynth ensemble), not a model" in capsys.readouterr().err
    assert main(_args(base, small_dataset[0], base.parent)) == 2  # out/model.pt would be the checkpoint itself
    assert "overwrite their own inputs" in capsys.readouterr().err


def test_refine_resumes_where_it_stopped(small_dataset, tiny_run, tmp_path):
    root = small_dataset[0]
    base = load_checkpoint(tiny_run / "task-unaware" / "model.pt")
    cfg = DecoderRefineConfig(tiny_run / "task-unaware" / "model.pt", root, tmp_path / "whole", steps=6, val_every=2,
                              checkpoint_every=4, val_items=10, lr=1e-3)
    train, val = ToolTaskDataset(root / "train"), ToolTaskDataset(root / "val")
    whole = refine_decoder(cfg, train, val)

    class Killed(Exception):
        pass

    def kill(step):
        if step == 3:
            raise Killed

    cut = DecoderRefineConfig(**{**cfg.__dict__, "out": tmp_path / "cut"})
    with pytest.raises(Killed):
        refine_decoder(cut, train, val, callback=kill)
    latest = load_checkpoint(tmp_path / "cut" / "latest.pt")
    assert latest.config[KEY]["step"] == 2
    del latest.config[KEY]["lambda_flatten"]  # as a run from before the field existed: resumed at its default
    save_checkpoint(tmp_path / "cut" / "latest.pt", latest)
    assert not (tmp_path / "cut" / "model.pt").exists()
    resumed = refine_decoder(cut, train, val)
    assert [h["step"] for h in resumed["history"]] == [0, 2, 4, 6]  # step 2 validated once, before the kill
    assert resumed["history"] == whole["history"] and resumed["best_step"] == whole["best_step"]
    for name in ("model.pt", "latest.pt"):  # the selected and the last weights are those of the whole run
        a, b = (load_checkpoint(tmp_path / run / name).model for run in ("whole", "cut"))
        assert all(torch.equal(a[k], b[k]) for k in a), name
    last = load_checkpoint(tmp_path / "cut" / "latest.pt").model
    assert any(not torch.equal(last[k].half(), base.model[k]) for k in base.model if k.startswith("decoder."))
    with pytest.raises(LearningError, match="sigma_px2"):
        refine_decoder(DecoderRefineConfig(**{**cut.__dict__, "sigma_px2": 0.5}), train, val)
    assert math.isfinite(resumed["val"]["iou_heldout"])


class _Killed(Exception):
    pass


def _killed_at(step: int, root, tiny_run, out, steps: int):
    """(cfg, train, val) of a refinement of the tiny task-unaware model, killed as step ``step`` begins."""
    cfg = DecoderRefineConfig(tiny_run / "task-unaware" / "model.pt", root, out, steps=steps, val_every=2,
                              checkpoint_every=2, val_items=10, lr=1e-3)
    train, val = ToolTaskDataset(root / "train"), ToolTaskDataset(root / "val")

    def kill(at):
        if at == step:
            raise _Killed

    with pytest.raises(_Killed):
        refine_decoder(cfg, train, val, callback=kill)
    return cfg, train, val


def test_a_resume_takes_a_best_pt_newer_than_its_state_as_the_best_so_far(small_dataset, tiny_run, tmp_path):
    # as in training (tests/learning/test_train.py): a kill between a validation's best.pt and
    # the latest.pt after it
    cfg, train, val = _killed_at(3, small_dataset[0], tiny_run, tmp_path / "run", steps=6)
    best = tmp_path / "run" / "best.pt"
    ahead = load_checkpoint(best)
    ahead.config[KEY]["step"], ahead.metrics = 3, {**ahead.metrics, "iou_heldout": 0.999}
    save_checkpoint(best, ahead)
    resumed = refine_decoder(cfg, train, val)
    assert resumed["best_step"] == 3  # no replayed validation beat it
    assert load_checkpoint(tmp_path / "run" / "latest.pt").trainer["best_step"] == 3


def test_a_resume_refuses_the_state_of_a_refinement_of_another_seeds_checkpoint(small_dataset, tiny_run, tmp_path):
    cfg, train, val = _killed_at(3, small_dataset[0], tiny_run, tmp_path / "run", steps=4)
    latest = tmp_path / "run" / "latest.pt"  # step 2's state; as if it refined a checkpoint trained with seed + 1
    state = load_checkpoint(latest)
    save_checkpoint(latest, dataclasses.replace(state, seed=state.seed + 1))
    with pytest.raises(CheckpointError, match="refines another checkpoint"):
        refine_decoder(cfg, train, val)
