"""Validation metrics that select checkpoints: worked out by hand on a model with a known σ."""

import math

import pytest
import torch

from learning.evaluate import EVAL_SIGMA, evaluate
from learning.networks import ToolSynthModel
from learning.train import TrainConfig


def test_metrics_read_the_held_out_view_and_only_the_selected_types():
    torch.manual_seed(0)
    model = ToolSynthModel(TrainConfig.tiny("unused", view_size=32).model).eval()
    n, rgb, views = 6, torch.rand(6, 2, 3, 32, 32), torch.tensor([[0, 5]] * 6)
    with torch.no_grad():
        vertices, _ = model.decode(model.encode_tool(rgb[:, 0], torch.ones(n, 1, 32, 32)))
        held_out = (model.silhouettes(vertices, views[:, 1:], sigma=EVAL_SIGMA) > 0.5).float()
        model.classifier.net[-1].weight.zero_()  # σ says "feasible" by logits (0, 1) whatever the input
        model.classifier.net[-1].bias.copy_(torch.tensor([0.0, 1.0]))
    # the target of view i is empty, that of view j the decoded mesh itself
    sil = torch.stack([torch.zeros_like(held_out), held_out], 1)
    batch = {"task_image": torch.rand(n, 3, 128, 128), "view_rgb": rgb, "view_sil": sil, "view_index": views,
             "label": torch.tensor([1.0, 0, 1, 1, 0, 0]), "scenario": torch.tensor([0, 0, 1, 1, 4, 4])}
    m, images = evaluate(model, [batch], torch.device("cpu"))
    assert m["iou_heldout"] == 1 and m["iou_input"] == 0
    # σ calls every item feasible: right for labels 1; A-D (the default selection) hold 3 of 4 such
    assert (m["acc"], m["acc_A"], m["acc_B"], m["acc_E"]) == (0.75, 0.5, 1.0, 0.0) and m["n_E"] == 2
    right, wrong = math.log1p(math.exp(-1)), math.log1p(math.e)  # cross entropy of logits (0, 1)
    assert m["task_loss"] == pytest.approx((3 * right + wrong) / 4)
    assert m["task_loss_all"] == pytest.approx((3 * right + 3 * wrong) / 6)
    m_e, _ = evaluate(model, [batch], torch.device("cpu"), select_scenarios=("E",))
    assert m_e["acc"] == 0.0 and m_e["task_loss"] == pytest.approx(wrong)
    assert images["pred"].shape == (n, 1, 32, 32) and torch.equal(images["target"], held_out)
    assert not model.training
