"""Hardening σ on imagined tools: which latents get judged, that σ learns their labels, resume."""

import json
import shutil

import pytest
import torch

from learning.checkpoint import load_checkpoint, save_checkpoint
from learning.errors import LearningError
from learning.harden_config import HardenConfig
from learning.hardening import _fine_tune, _Pairs, accuracy, imagined_latents
from learning.imagination import ImagineResult, PrincipalCoordinates
from learning.networks import Classifier


def test_judged_latents_are_the_snapshots_an_instance_was_still_moving_at_and_its_final():
    z = {s: torch.full((3, 2), float(s)) for s in (0, 10, 30)}
    steps = torch.tensor([5, 30, 20])  # row 0 stopped before 10, row 2 between 10 and 30
    z[30] = torch.tensor([[5.0, 5.0], [30.0, 30.0], [20.0, 20.0]])  # final latents
    res = ImagineResult(z[30], torch.zeros(3), steps, torch.ones(3, dtype=torch.bool), torch.zeros(1, 3), z)
    rows, latents = imagined_latents(res, max_steps=30)
    assert rows.tolist() == [1, 2, 0, 1, 2]  # step 10 for the rows still moving, then every final
    assert latents[:, 0].tolist() == [10.0, 10.0, 5.0, 30.0, 20.0]


def test_fine_tuning_teaches_sigma_the_labels_of_imagined_latents():
    torch.manual_seed(0)
    sigma = Classifier(8 + 8)
    model = type("M", (), {"classifier": sigma})()
    zg = torch.randn(512, 8)
    real = _Pairs(zg, torch.randn(512, 8), (zg[:, 0] > 0).long())  # real pairs: the task decides
    zt = torch.randn(512, 8)
    pool = _Pairs(zg, zt, ((zg[:, 0] > 0) & (zt[:, 1] > 0)).long())  # imagined: the tool matters too
    before = accuracy(model, pool)[1]
    cfg = HardenConfig("x.pt", "data", "out", steps=400, lr=1e-3, batch_size=64)
    _fine_tune(sigma, torch.optim.Adam(sigma.parameters(), lr=cfg.lr), real, pool, cfg, 0)
    assert accuracy(model, pool)[1] > max(0.9, before + 0.1)
    assert accuracy(model, real)[1] > 0.9  # the replayed real pairs are kept


def test_harden_config_rejects_bad_values():
    with pytest.raises(LearningError, match="--real-share"):
        HardenConfig("x.pt", "data", "out", real_share=1.0)
    with pytest.raises(LearningError, match="--rounds"):
        HardenConfig("x.pt", "data", "out", rounds=0)
    with pytest.raises(LearningError, match="--workers"):
        HardenConfig("x.pt", "data", "out", workers=0)


def test_harden_changes_only_sigma_and_resumes(small_dataset, tiny_run, tmp_path, capsys):
    from toolsynth.cli import main

    base = tiny_run / "task-driven" / "best.pt"
    args = ["harden", "--checkpoint", str(base), "--data", str(small_dataset[0]), "--out", str(tmp_path),
            "--items", "1", "--max-steps", "12", "--snapshots", "4", "8", "--steps", "5", "--real-items", "8",
            "--val-items", "10", "--latent-space", "principal", "--latent-region", "1", "--imagine-lr", "0.1"]
    assert main([*args, "--rounds", "1"]) == 0
    first = (tmp_path / "round1.pt").read_bytes()
    state = load_checkpoint(tmp_path / "state.pt")  # as a run from before real_share and the digest existed
    del state.config["real_share"], state.config["checkpoint_digest"], state.config["val_fingerprint"]
    save_checkpoint(tmp_path / "state.pt", state)
    assert main([*args, "--rounds", "2"]) == 0  # resumes (the missing field at its default): round 1 is not run again
    assert (tmp_path / "round1.pt").read_bytes() == first
    history = json.loads((tmp_path / "history.json").read_text())
    assert [h["round"] for h in history] == [0, 1, 2] and history[2]["pool"] > history[1]["pool"] > 0
    old, last = load_checkpoint(base).model, load_checkpoint(tmp_path / "round2.pt").model
    changed = {k.split(".")[0] for k in old if not torch.equal(old[k], last[k])}
    assert changed == {"classifier"}
    new = load_checkpoint(tmp_path / "hardened.pt")  # the last round in float16, for shipping
    assert new.config["hardening"]["round"] == 2 and new.stage == "task-driven"
    assert PrincipalCoordinates.from_state(new.extras).dims >= 1  # stored for use without a dataset
    assert all(torch.equal(new.model[k], v.half() if v.is_floating_point() else v) for k, v in last.items())
    ev = tmp_path.parent / f"{tmp_path.name}-eval"  # evaluated alone, it imagines as it was hardened to
    assert main(["eval", "--checkpoints", str(tmp_path / "hardened.pt"), "--data", str(small_dataset[0]), "--out",
                 str(ev), "--n", "5", "--max-steps", "5", "--strips", "0", "--no-selection", "--methods",
                 "task-driven", "--imagination-split", "val"]) == 0
    table = json.loads((ev / "table1.json").read_text())
    assert (table["config"]["lr"], table["config"]["latent_space"], table["config"]["latent_region"]) == \
        (0.1, "principal", 1.0)
    assert "lr 0.1" in (ev / "table1.md").read_text() and set(table["checkpoints"]) == {"task-driven"}
    tests_only = tmp_path.parent / f"{tmp_path.name}-tests-only"  # no train split to fit that region to
    tests_only.mkdir()
    (tests_only / "val").symlink_to(small_dataset[0] / "val")
    capsys.readouterr()
    assert main(["eval", "--checkpoints", str(tmp_path / "hardened.pt"), "--data", str(tests_only), "--out",
                 str(ev), "--n", "5", "--max-steps", "5", "--no-selection", "--methods", "task-driven",
                 "--imagination-split", "val"]) == 2
    assert "holds no finished train split; give a dataset root with one, or --latent-region 0" in \
        capsys.readouterr().err
    assert main([*args, "--rounds", "99"]) == 2  # more items than the split has infeasible ones
    other = tmp_path.parent / f"{tmp_path.name}-other-data"  # the same files, said to be another build
    shutil.copytree(small_dataset[0], other, symlinks=True)
    for split, said in (("train", "was trained on data"), ("val", "val_fingerprint")):
        manifest = other / split / "manifest.json"
        manifest.write_text(json.dumps(json.loads(manifest.read_text()) | {"fingerprint": "f" * 64}))
        capsys.readouterr()
        assert main([*[a if a != str(small_dataset[0]) else str(other) for a in args], "--rounds", "3"]) == 2
        assert said in capsys.readouterr().err
        manifest.write_text(json.dumps(json.loads((small_dataset[0] / split / "manifest.json").read_text())))
    capsys.readouterr()
    assert main([*args, "--rounds", "1"]) == 2  # fewer rounds than done would ship an older round
    assert "has finished 2 rounds" in capsys.readouterr().err
    assert main([*args[:-2], "--imagine-lr", "0.2", "--rounds", "3"]) == 2  # resuming with other settings
    assert "imagine_lr: 0.1 there, 0.2 now" in capsys.readouterr().err
    moved = tmp_path.parent / f"{tmp_path.name}-moved"
    shutil.copytree(tmp_path, moved)  # a run folder moved elsewhere still resumes
    moved_args = [a if a != str(tmp_path) else str(moved) for a in args]
    assert main([*moved_args, "--rounds", "3"]) == 0
    assert json.loads((moved / "history.json").read_text())[2] == history[2]
    other = [a if a != str(base) else str(tiny_run / "task-unaware" / "best.pt") for a in moved_args]
    assert main([*other, "--rounds", "4"]) == 2  # but not from another checkpoint
    assert "checkpoint stage: 'task-driven' there, 'task-unaware' now" in capsys.readouterr().err
    twin = load_checkpoint(base)  # the same stage, step and data, other weights
    key = next(k for k, v in twin.model.items() if k.startswith("decoder.") and v.is_floating_point())
    twin.model[key] = twin.model[key] + 0.01
    save_checkpoint(tmp_path.parent / "twin.pt", twin)
    assert main([*[a if a != str(base) else str(tmp_path.parent / "twin.pt") for a in moved_args], "--rounds", "4"]) == 2
    assert "checkpoint_digest" in capsys.readouterr().err
    again = [a if a != str(moved) else str(tmp_path.parent / f"{tmp_path.name}-again") for a in moved_args]
    again = [a if a != str(base) else str(moved / "hardened.pt") for a in again]
    assert main([*again, "--rounds", "1"]) == 0  # a hardened checkpoint hardens on, its rounds on record
    chained = load_checkpoint(tmp_path.parent / f"{tmp_path.name}-again" / "hardened.pt").config["hardening"]
    assert chained["round"] == 1 and chained["previous_hardening"]["round"] == 3
    assert chained["previous_hardening"]["previous_hardening"] is None
    elsewhere = shutil.copy(moved / "hardened.pt", tmp_path.parent / "hardened-elsewhere.pt")
    resumed = [a if a != str(base) else str(elsewhere) for a in moved_args]
    assert main([*resumed, "--rounds", "4"]) == 2  # the plain checkpoint's run is not resumed with it
    assert "previous_hardening" in capsys.readouterr().err
    inside = [a if a != str(base) else str(moved / "hardened.pt") for a in moved_args]
    assert main([*inside, "--rounds", "4"]) == 2  # nor is a checkpoint taken from the folder it would write
    assert "lies in --out" in capsys.readouterr().err and load_checkpoint(moved / "hardened.pt").step >= 0



def test_a_checkpoint_imagines_with_the_step_size_it_was_hardened_for():
    from learning.checkpoint import Checkpoint
    from learning.latent import stored_imagination

    def ck(config):
        return Checkpoint(1, "task-driven", config, {}, 0, "sha256:x", "0", {})

    assert stored_imagination(ck({})) == (None, 0.01)  # the paper's step size
    # hardened on z_T (no principal coordinates stored): its step size still holds
    assert stored_imagination(ck({"hardening": {"imagine_lr": 0.05, "latent_space": "z"}})) == (None, 0.05)


def test_harden_config_rejects_a_bad_seed_device_or_snapshot():
    with pytest.raises(LearningError, match="--seed"):
        HardenConfig("x.pt", "data", "out", seed=-1)
    with pytest.raises(LearningError, match="--device"):
        HardenConfig("x.pt", "data", "out", device="gpu")
    with pytest.raises(LearningError, match="--snapshots"):  # step 0 is never imagined, 5000 never reached
        HardenConfig("x.pt", "data", "out", snapshots=(0, 5000))
    assert HardenConfig("x.pt", "data", "out", max_steps=500).snapshots == (30, 100, 300)  # the default schedule, cut


def test_an_instance_that_stopped_at_a_snapshot_step_is_judged_once():
    # row 0 took exactly 10 steps: its snapshot at step 10 is its final latent, which comes last anyway
    z = {10: torch.tensor([[10.0], [10.0]]), 30: torch.tensor([[10.0], [30.0]])}
    res = ImagineResult(z[30], torch.zeros(2), torch.tensor([10, 30]), torch.ones(2, dtype=torch.bool),
                        torch.zeros(1, 2), z)
    rows, latents = imagined_latents(res, max_steps=30)
    assert rows.tolist() == [1, 0, 1]  # row 1 still moving at step 10; then both finals
    assert latents[:, 0].tolist() == [10.0, 10.0, 30.0]


def test_accuracy_is_the_mean_over_all_pairs_whatever_the_batch():
    torch.manual_seed(1)
    sigma = Classifier(4 + 4)
    model = type("M", (), {"classifier": sigma})()
    zg, zt = torch.randn(10, 4), torch.randn(10, 4)
    y = torch.tensor([0, 1] * 5)
    pairs = _Pairs(zg, zt, y)
    with torch.no_grad():
        logits = sigma(torch.cat([zg, zt], 1))
    loss, acc = accuracy(model, pairs, batch=3)  # batches of 3, 3, 3 and 1 pairs
    assert loss == pytest.approx(float(torch.nn.functional.cross_entropy(logits, y)), rel=1e-5)
    assert acc == pytest.approx(float((logits.argmax(1) == y).float().mean()))


def test_fine_tuning_stops_at_a_loss_that_is_not_finite():
    sigma = Classifier(4 + 4)
    real = _Pairs(torch.randn(8, 4), torch.randn(8, 4), torch.zeros(8, dtype=torch.long))
    pool = _Pairs(torch.full((8, 4), float("nan")), torch.randn(8, 4), torch.ones(8, dtype=torch.long))  # a NaN latent
    cfg = HardenConfig("x.pt", "data", "out", steps=3, batch_size=8)
    with pytest.raises(LearningError, match="loss is not finite"):
        _fine_tune(sigma, torch.optim.Adam(sigma.parameters(), lr=1e-3), real, pool, cfg, 0)


def test_a_round_records_its_final_latents_and_a_finished_run_runs_again_as_done(small_dataset, tiny_run, tmp_path,
                                                                                monkeypatch):
    from types import SimpleNamespace

    from learning import hardening
    from toolsynth.cli import main

    def finals_feasible(reader, indices, vertices, faces, template, executor=None):
        # with one item a round's judged latents end with that instance's final one
        return [(SimpleNamespace(feasible=k == len(indices) - 1), None) for k in range(len(indices))]

    monkeypatch.setattr(hardening, "judge_all", finals_feasible)
    args = ["harden", "--checkpoint", str(tiny_run / "task-driven" / "best.pt"), "--data", str(small_dataset[0]),
            "--out", str(tmp_path), "--items", "1", "--max-steps", "12", "--snapshots", "4", "8", "--steps", "2",
            "--real-items", "8", "--val-items", "10", "--rounds", "1"]
    assert main(args) == 0
    record = json.loads((tmp_path / "history.json").read_text())[1]
    assert record["judged"] > 1  # snapshots it was still moving at, then its final latent
    assert record["final_feasible_share"] == 1.0 and record["feasible_share"] == pytest.approx(1 / record["judged"])
    first = (tmp_path / "round1.pt").read_bytes()
    assert main(args) == 0  # the same command again: nothing left to run, the same rounds shipped
    assert (tmp_path / "round1.pt").read_bytes() == first
