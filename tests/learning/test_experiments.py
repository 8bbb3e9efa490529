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
    assert set(out["success_given_reached"]) == {"reached", "not_reached"}  # no check on the way: no such bucket
    # with the check on the way: instances it stopped are neither σ's stops nor the ones that ran out
    res.verified = torch.tensor([False, False, True, False])
    out = _imagination_summary([True, False, True, False], ["A", "A", "B", "B"], res, verdicts, None)
    given = out["success_given_reached"]
    assert (given["reached"], given["verified"], given["not_reached"]) == (
        Rate(1, 2).to_dict(), Rate(1, 1).to_dict(), Rate(0, 1).to_dict())
    assert out["verified"] == 0.25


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


def _asymmetry(images: torch.Tensor) -> torch.Tensor:
    """(N, C, S, S) -> (N,): the mean of the left half minus that of the right half."""
    half = images.shape[-1] // 2
    return images[..., :half].mean(dim=(1, 2, 3)) - images[..., half:].mean(dim=(1, 2, 3))


class _Asymmetric:
    """σ whose success logit is (task image asymmetry) x (tool view asymmetry): mirroring both the
    task and the view leaves it as it is, mirroring one of them negates it."""

    faces = torch.zeros(1)

    def eval(self):
        return self

    def to(self, device):
        return self

    def encode_tool(self, rgb, sil):
        return _asymmetry(rgb)[:, None]

    def encode_task(self, task):
        return _asymmetry(task)[:, None]

    def logits(self, z_task, z_tool):
        return torch.cat([torch.zeros_like(z_tool), z_task * z_tool], dim=1)


def _lit_left(value: float, channels: int = 3, size: int = 4) -> torch.Tensor:
    """An image whose left half is ``value`` and right half 0: its asymmetry is ``value``."""
    image = torch.zeros(channels, size, size)
    image[..., : size // 2] = value
    return image


def _selection_item(task_asymmetry: float, first_views: list[float], second_views: list[float], label: list[int],
                    scenario: int) -> dict:
    views = [torch.stack([_lit_left(a), _lit_left(b)]) for a, b in zip(first_views, second_views)]  # (2, 3, S, S)
    return {"view_rgb": torch.stack(views), "view_sil": torch.stack(views)[:, :, :1],
            "task_image": _lit_left(task_asymmetry), "label": torch.tensor(label), "scenario": torch.tensor(scenario)}


def test_selection_picks_the_tool_sigma_rates_highest_from_its_first_view():
    from learning.selection import select_tools

    first, second = [0.2, 0.9, -0.5], [0.9, -0.5, 0.2]  # the second views would rank the tools otherwise
    # task asymmetry +1: logits 0.2, 0.9, -0.5, tool 1 best; -1: logits -0.2, -0.9, 0.5, tool 2 best
    data = [_selection_item(1.0, first, second, [0, 1, 0], 0), _selection_item(-1.0, first, second, [0, 1, 0], 1)]
    out = select_tools(_Asymmetric(), data)
    assert out["chosen"] == [1, 2]
    assert out["correct"] == [True, False]  # only tool 1 succeeds on either task
    assert out["types"] == ["A", "B"]
    want = torch.sigmoid(torch.tensor([[0.2, 0.9, -0.5], [-0.2, -0.9, 0.5]], dtype=torch.float64))
    torch.testing.assert_close(torch.tensor(out["probs"], dtype=torch.float64), want)
    # the mirrored pair (task and view both flipped) has the same answer, so the mean is unchanged
    mirrored = select_tools(_Asymmetric(), data, mirror=True)
    assert mirrored["chosen"] == out["chosen"]
    torch.testing.assert_close(torch.tensor(mirrored["probs"], dtype=torch.float64), want)


def test_n_zero_takes_every_instance():
    from learning.experiments import balanced_subset

    sel = _Reader([0, 1, 0, 1, 0, 1], [1, 0, 1, 0, 0, 0])  # infeasible: 1, 3, 4, 5
    assert balanced_subset(sel.scenario, 0) == list(range(6))
    assert imagination_instances(sel, 0) == [1, 3, 4, 5]


def test_summary_counts_the_check_s_reasons_without_their_details():
    n = 3
    res = ImagineResult(z=torch.zeros(n, 2), prob=torch.zeros(n), steps=torch.zeros(n, dtype=torch.long),
                        reached=torch.zeros(n, dtype=torch.bool), trajectory=torch.zeros(1, n))
    said = ["collision (obstacle 0, 3.1 mm)", "collision (obstacle 1, 0.4 mm)", "ok"]
    verdicts = [(SimpleNamespace(reason=r), None) for r in said]
    out = _imagination_summary([False, False, True], ["A", "A", "A"], res, verdicts, None)
    assert out["reasons"] == {"collision": 2, "ok": 1}


def test_a_stopped_run_is_resumed_only_by_its_own_key(tmp_path):
    from learning.checkpoint import write_json
    from learning.experiments import PARTIAL, earlier_partial

    assert earlier_partial(tmp_path, "k1") is None  # nothing stopped here
    write_json(tmp_path / PARTIAL, {"resume_key": "k1", "results": {}, "outcomes": {"oracle": [True]}, "timings": {}})
    assert earlier_partial(tmp_path, "k1")["outcomes"] == {"oracle": [True]}
    assert earlier_partial(tmp_path, "k2") is None  # other settings, files, data or code
    (tmp_path / PARTIAL).write_text("{not json")
    assert earlier_partial(tmp_path, "k1") is None


def test_clearing_an_earlier_run_keeps_the_finished_methods_only(tmp_path):
    from learning.experiments import PARTIAL, clear_earlier_run

    for method in ("task-driven", "random-walk"):
        (tmp_path / "meshes" / method).mkdir(parents=True)
        for name in (f"meshes/{method}/0003_A.obj", f"meshes/{method}/0003_A.json", f"sigma_{method}.png"):
            (tmp_path / name).write_text("x")
    for name in ("table1.json", PARTIAL, "notes.txt"):
        (tmp_path / name).write_text("x")
    clear_earlier_run(tmp_path, keep=frozenset({"task-driven"}), keep_partial=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == ["meshes/task-driven/0003_A.json", "meshes/task-driven/0003_A.obj", "notes.txt", PARTIAL,
                    "sigma_task-driven.png"]
    clear_earlier_run(tmp_path)  # a fresh run: nothing of the earlier one but other files
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == ["notes.txt"]


def test_table1_pairs_methods_and_splits_success_by_whether_sigma_reached_gamma():
    from learning.stats import PairedDifference, paired_by_type

    td, tu, types = [True, True, False, True], [False, False, True, True], ["A", "A", "B", "B"]
    rates = {"A": Rate(2, 2).to_dict(), "B": Rate(1, 2).to_dict(), "total": Rate(3, 4).to_dict()}
    summary = rates | {"sigma_reached": 0.5, "median_steps": 7.0,
                       "success_given_reached": {"reached": Rate(2, 2).to_dict(), "not_reached": Rate(1, 2).to_dict()}}
    paired = {"a": "task-driven", "b": "task-unaware", **{k: v.to_dict() for k, v in paired_by_type(td, tu, types).items()}}
    md = table1_markdown({"selection": {}, "imagination": {"task-driven": summary, "task-unaware": rates},
                          "paired": [paired]})
    # task-driven alone succeeds on instances 0 and 1 (both A), task-unaware alone on instance 2 (B)
    row = next(line for line in md.splitlines() if line.startswith("| task-driven − task-unaware |"))
    total = PairedDifference(2, 1, 4)
    assert row == (f"| task-driven − task-unaware | {PairedDifference(2, 0, 2).percent()} | "
                   f"{PairedDifference(0, 1, 2).percent()} | {total.percent()} | 2 / 1 | {total.p_value:.2g} |")
    assert (f"success {Rate(2, 2).percent()} of those that reached γ (N 2), {Rate(1, 2).percent()} of the rest (N 2)"
            in md)


def test_a_type_without_instances_is_not_an_extreme_rate():
    rate = Rate(3, 4).to_dict()
    results = {"selection": {"task-driven": {"A": rate, "E": Rate(0, 0).to_dict(), "total": rate}}, "imagination": {}}
    assert "± 0.0 marks" not in table1_markdown(results)  # 0 of 0 is no rate, not a rate of 0%
