"""Table 1's bookkeeping: which instances an evaluation takes, how it summarises and ranks them."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from learning.errors import LearningError
from learning.experiments import _check_n, _imagination_summary, imagination_instances, infeasible_items
from learning.imagination import ImagineResult
from learning.selection import _scores
from learning.stats import Rate
from learning.tables import table1_markdown


class _Reader:
    """What ``infeasible_items`` and ``imagination_instances`` read of a split: types and labels."""

    def __init__(self, scenario: list[int], labels: list[int], split: str = "test-imagination") -> None:
        self.scenario, self.labels, self.split = np.asarray(scenario), np.asarray(labels)[:, None], split

    def __len__(self) -> int:
        return len(self.scenario)


def test_n_must_split_evenly_and_fit_every_type():
    sel = _Reader([0, 1, 0, 1, 0, 1], [1, 0, 1, 0, 0, 0], "test-selection")  # 3 tasks each of A and B
    tasks, infeasible = sel.scenario, sel.scenario[infeasible_items(sel)]
    _check_n(6, sel.split, tasks, "tasks")
    _check_n(0, sel.split, tasks, "tasks")
    with pytest.raises(LearningError, match="multiple of 2"):
        _check_n(3, sel.split, tasks, "tasks")
    with pytest.raises(LearningError, match=r"--n 8 takes 4 tasks of each type, but test-selection holds only "
                                            r"3 of A, 3 of B; give at most --n 6"):
        _check_n(8, sel.split, tasks, "tasks")
    # imagination starts from the infeasible items: A has one, B three
    with pytest.raises(LearningError, match="holds only 1 of A; give at most --n 2"):
        _check_n(4, sel.split, infeasible, "infeasible items")
    assert imagination_instances(sel, 2) == [1, 4]  # the first infeasible item of each type
    with pytest.raises(LearningError, match="holds no tasks"):
        _check_n(0, "test-selection", np.zeros(0, dtype=int), "tasks")


def test_summary_takes_the_median_of_an_even_count():
    n = 4
    res = ImagineResult(z=torch.zeros(n, 2), prob=torch.tensor([1.0, 1.0, 0.5, 0.5]),
                        steps=torch.tensor([0, 0, 10_000, 10_000]), reached=torch.tensor([True, True, False, False]),
                        trajectory=torch.zeros(1, n))
    verdicts = [(SimpleNamespace(reason="ok"), None)] * n
    out = _imagination_summary([True, False, False, False], ["A", "A", "B", "B"], res, verdicts, None)
    assert out["median_steps"] == 5_000  # the middle of 0 and 10,000, not the lower value
    assert out["sigma_reached"] == 0.5
    assert out["success_given_reached"]["reached"] == Rate(1, 2).to_dict()


class _Saturated:
    """σ sure of every tool; its margin grows with the tool's index: 20, 30, 40."""

    def encode_tool(self, rgb, sil):
        return torch.arange(len(rgb), dtype=torch.float32)[:, None] % 3

    def encode_task(self, task):
        return torch.zeros(len(task), 1)

    def logits(self, z_task, z_tool):
        return torch.cat([torch.zeros_like(z_tool), 20 + 10 * z_tool], dim=1)


def test_selection_ranks_tools_past_float32_saturation():
    # in float32, softmax gives all three exactly 1 and argmax the first tool
    p = _scores(_Saturated(), torch.zeros(2, 3, 4, 4), torch.zeros(2, 3, 3, 4, 4), torch.zeros(2, 3, 1, 4, 4))
    assert p.dtype == torch.float64 and p.shape == (2, 3)
    assert p.argmax(dim=1).tolist() == [2, 2]
    assert torch.softmax(torch.tensor([0.0, 20.0]), 0)[1] == 1.0  # the saturation this guards against


def test_a_type_without_instances_is_not_called_not_run():
    rate = Rate(3, 4).to_dict()
    results = {"selection": {"task-driven": {"A": rate, "E": rate, "total": rate}},
               "imagination": {"task-driven": {"A": rate, "total": rate}}}  # the imagination split lacks E
    row_e = next(line for line in table1_markdown(results).splitlines() if line.startswith("| E |"))
    cells = [c.strip() for c in row_e.strip("|").split("|")]
    assert cells[:3] == ["E", "4", "0"]
    assert "75.0 ± 42.4" in cells  # selection ran on E
    assert "–" in cells and "n/a" in cells  # imagination ran, without E; the methods that did not run


def test_eval_imagines_as_the_checkpoints_were_hardened_unless_told_otherwise():
    from pathlib import Path

    from learning.eval_config import EvalConfig

    hardened = {"hardening": {"imagine_lr": 0.1, "latent_region": 1.0, "latent_space": "principal"}}
    plain: dict = {}
    base = {"checkpoints": (Path("td.pt"), Path("tu.pt")), "data": Path("d"), "out": Path("o")}

    def settings(cfg):
        return cfg.lr, cfg.latent_region, cfg.latent_space

    cfg = EvalConfig(**base)
    assert settings(cfg.with_checkpoint_settings({"task-driven": plain, "task-unaware": plain})) == (0.01, 0.0, "z")
    both = {"task-driven": hardened, "task-unaware": hardened}
    assert settings(cfg.with_checkpoint_settings(both)) == (0.1, 1.0, "principal")
    assert settings(EvalConfig(**base, lr=0.05).with_checkpoint_settings(both)) == (0.05, 1.0, "principal")
    assert settings(EvalConfig(**base, latent_region=0.0).with_checkpoint_settings(both)) == (0.1, 0.0, "z")
    mixed = {"task-driven": hardened, "task-unaware": plain}
    with pytest.raises(LearningError, match="different imagination settings.*--lr"):
        cfg.with_checkpoint_settings(mixed)
    # only the checkpoints an imagination method of the run uses count: the random walk's is task-driven
    walk = EvalConfig(**base, methods=("random-walk", "oracle"))
    assert settings(walk.with_checkpoint_settings(mixed)) == (0.1, 1.0, "principal")
    given = EvalConfig(**base, lr=0.01, latent_region=0.0, latent_space="z")
    assert settings(given.with_checkpoint_settings(mixed)) == (0.01, 0.0, "z")
    with pytest.raises(LearningError, match="--latent-space principal needs --latent-region"):
        EvalConfig(**base, latent_space="principal").with_checkpoint_settings({"task-driven": plain})
    with pytest.raises(LearningError, match="--latent-region must be"):
        EvalConfig(**base, latent_region=2.0)  # what is given is checked at once
