"""σ ensembles: the least convinced σ steers, files fit only their checkpoint, eval and imagine use them."""

import json

import pytest
import torch

from learning.checkpoint import CheckpointError, load_checkpoint, load_model, save_checkpoint
from learning.ensemble import SigmaEnsemble, build_ensemble, encoder_digest, load_sigmas
from learning.errors import LearningError
from learning.imagination import ImagineConfig, imagine


class _Linear:
    """σ = sigmoid(w·z + b) with its closed-form ∂(-log σ)/∂z."""

    def __init__(self, w: torch.Tensor, b: float) -> None:
        self.w, self.b = w, b

    def success_and_grad(self, z, idx):
        p = torch.sigmoid(z @ self.w + self.b)
        return p, (p - 1)[:, None] * self.w


def test_the_least_convinced_sigma_gives_probability_and_gradient():
    a, b = _Linear(torch.tensor([1.0, 0.0]), 0.0), _Linear(torch.tensor([0.0, 2.0]), 0.0)
    z = torch.tensor([[3.0, -1.0], [-1.0, 3.0]])  # row 0: b is less convinced, row 1: a
    p, g = SigmaEnsemble([a, b]).success_and_grad(z, torch.arange(2))
    pa, ga = a.success_and_grad(z, None)
    pb, gb = b.success_and_grad(z, None)
    torch.testing.assert_close(p, torch.stack([pb[0], pa[1]]))
    torch.testing.assert_close(g, torch.stack([gb[0], ga[1]]))


def test_imagination_stops_only_when_every_sigma_reaches_gamma():
    a, b = _Linear(torch.tensor([1.0, 0.0]), 0.0), _Linear(torch.tensor([0.0, 1.0]), -4.0)
    cfg = ImagineConfig(lr=0.1, max_steps=2000, threshold=0.99)
    alone = imagine(a, torch.zeros(1, 2), cfg)
    both = imagine(SigmaEnsemble([a, b]), torch.zeros(1, 2), cfg)
    assert alone.reached.all() and both.reached.all()
    z = both.z
    assert float(a.success_and_grad(z, None)[0]) >= 0.99 and float(b.success_and_grad(z, None)[0]) >= 0.99
    assert float(b.success_and_grad(alone.z, None)[0]) < 0.5  # a alone never had to move along b's axis
    assert int(both.steps[0]) > int(alone.steps[0])
    same = imagine(SigmaEnsemble([a, a]), torch.zeros(1, 2), cfg)  # one σ twice is that σ
    assert torch.equal(same.z, alone.z) and torch.equal(same.steps, alone.steps)


def _member(base, out, seed: int):
    """A copy of checkpoint ``base`` with σ's weights perturbed, as ``toolsynth harden`` leaves it."""
    ck = load_checkpoint(base)
    gen = torch.Generator().manual_seed(seed)
    ck.model = {k: v + 0.1 * torch.randn(v.shape, generator=gen) if k.startswith("classifier.") else v
                for k, v in ck.model.items()}
    return save_checkpoint(out, ck)


def test_ensemble_file_round_trip_and_refusals(tiny_run, tmp_path):
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    members = [_member(td, tmp_path / f"m{i}.pt", i) for i in (1, 2)]
    path = build_ensemble(td, members, tmp_path / "sigmas.pt")
    model, _ = load_model(td)
    sigmas = load_sigmas(path, model)
    assert len(sigmas) == 3 and sigmas[0] is model.classifier
    for sigma, member in zip(sigmas[1:], members):
        want = {k[len("classifier."):]: v for k, v in load_checkpoint(member).model.items()
                if k.startswith("classifier.")}
        for k, v in sigma.state_dict().items():
            torch.testing.assert_close(v, want[k].half().float())  # stored in float16
    assert load_checkpoint(path).stage == "sigma-ensemble"
    with pytest.raises(CheckpointError, match="give it with --sigmas next to .*best.pt"):
        load_model(path)  # not a model of its own
    other, _ = load_model(tu)
    assert encoder_digest(other) != encoder_digest(model)
    with pytest.raises(CheckpointError, match="was built for .*best.pt"):
        load_sigmas(path, other)
    with pytest.raises(CheckpointError, match="not a σ ensemble"):
        load_sigmas(td, model)
    with pytest.raises(LearningError, match="differ from"):
        build_ensemble(td, [tu], tmp_path / "bad.pt")
    half = save_checkpoint(tmp_path / "half.pt", load_checkpoint(members[0]), half=True)  # as harden ships it
    build_ensemble(td, [half], tmp_path / "from_half.pt")  # a float16 copy of ψ, ψ', φ is the same encoder
    with pytest.raises(LearningError, match="at least one"):
        build_ensemble(td, [], tmp_path / "bad.pt")
    copy = save_checkpoint(tmp_path / "copy.pt", load_checkpoint(td), half=True)  # the base's σ, another file
    for twice, first in (([copy], td), ([members[0], half], members[0])):
        with pytest.raises(LearningError, match=f"its σ is the one of {first}"):
            build_ensemble(td, twice, tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()
    for own in (td, members[1]):  # the ensemble file in place of one of its inputs
        with pytest.raises(LearningError, match="is one of its own inputs"):
            build_ensemble(td, members, own)
    assert load_checkpoint(td).stage == "task-driven" and load_checkpoint(members[1]).stage == "task-driven"


def test_eval_and_imagine_use_an_ensemble(tiny_run, small_dataset, tmp_path, capsys):
    from toolsynth.cli import main

    root = small_dataset[0]
    td, tu = tiny_run / "task-driven" / "best.pt", tiny_run / "task-unaware" / "best.pt"
    member = _member(tu, tmp_path / "m.pt", 3)
    sigmas = tmp_path / "tu-sigmas.pt"
    capsys.readouterr()
    assert main(["ensemble", "--checkpoint", str(tu), "--members", str(tu), "--out", str(sigmas)]) == 2  # σ twice
    assert f"{tu}: its σ is the one of {tu}" in capsys.readouterr().err and not sigmas.exists()
    for out, said in ((tmp_path / "manifest.json", "give a path ending in .pt"), (member, "the ensemble's own inputs")):
        assert main(["ensemble", "--checkpoint", str(tu), "--members", str(member), "--out", str(out)]) == 2
        assert said in capsys.readouterr().err and not (tmp_path / "manifest.json").exists()
    assert main(["ensemble", "--checkpoint", str(tu), "--members", str(member), "--out", str(sigmas)]) == 0
    run = ["eval", "--checkpoints", str(td), str(tu), "--data", str(root), "--n", "5", "--max-steps", "20",
           "--strips", "0", "--imagination-split", "val", "--no-selection", "--methods", "task-unaware"]
    assert main([*run, "--out", str(tmp_path / "one")]) == 0
    assert main([*run, "--out", str(tmp_path / "two"), "--sigmas", str(sigmas)]) == 0
    one, two = (json.loads((tmp_path / d / "table1.json").read_text()) for d in ("one", "two"))
    assert two["checkpoints"]["task-unaware"]["sigmas"] == str(sigmas)
    assert f"with the σ ensemble {sigmas}" in (tmp_path / "two" / "table1.md").read_text()
    assert "sigmas" not in two["checkpoints"]["task-driven"] and "sigmas" not in one["checkpoints"]["task-unaware"]
    objs = [sorted((tmp_path / d / "meshes" / "task-unaware").glob("*.obj")) for d in ("one", "two")]
    assert len(objs[0]) == 5 and any(a.read_bytes() != b.read_bytes() for a, b in zip(*objs))  # steered elsewhere
    capsys.readouterr()
    assert main([*run, "--out", str(tmp_path / "x"), "--sigmas", str(sigmas), str(sigmas)]) == 2
    assert "two files for the task-unaware" in capsys.readouterr().err
    assert main([*run, "--out", str(tmp_path / "x"), "--sigmas", str(td)]) == 2
    assert "fits no checkpoint given" in capsys.readouterr().err
    im = ["imagine", "--checkpoint", str(tu), "--data", str(root / "val"), "--index", "0", "--max-steps", "10",
          "--sigmas", str(sigmas), "--out", str(tmp_path / "im")]
    assert main(im) == 0
    assert json.loads((tmp_path / "im" / "verdict.json").read_text())["sigmas"] == 2
    assert main([*im, "--method", "random-walk"]) == 2
    assert main(["imagine", "--checkpoint", str(td), *im[3:]]) == 2  # the file belongs to the task-unaware one
