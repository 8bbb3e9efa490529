"""The shared optimisation loop: its schedule, learning rates, seconds and finite-loss check."""

import time

import pytest
import torch

from learning.errors import LearningError
from learning.loop import Schedule, run_steps


def _fit(batches, step=0, end=7, lr=lambda at: 0.1):
    w = torch.nn.Parameter(torch.zeros(()))
    opt = torch.optim.SGD([w], lr=1.0)
    calls, lrs, state = [], [], {"seconds": 0.0}

    def losses(target):
        lrs.append(opt.param_groups[0]["lr"])
        return {"loss": (w - target) ** 2, "w": w}

    last = run_steps("fit", batches, step, Schedule(end, log_every=2, val_every=3, checkpoint_every=5), opt, lr,
                     losses, "loss", state, scalars=lambda v, at: calls.append(("log", at)),
                     validate=lambda at: calls.append(("val", at)), save=lambda at: calls.append(("save", at)),
                     after=lambda at: calls.append(("step", at)))
    return w, last, calls, lrs, state


def test_steps_follow_the_schedule_and_the_learning_rate():
    w, last, calls, lrs, state = _fit([torch.tensor(1.0)] * 5, step=2, lr=lambda at: 0.1 * at)
    assert last == 7 and lrs == pytest.approx([0.2, 0.3, 0.4, 0.5, 0.6])  # the rate of the step before
    w_ref = 0.0
    for lr in lrs:  # SGD on (w − 1)²: w ← w − lr · 2 (w − 1)
        w_ref -= lr * 2 * (w_ref - 1.0)
    assert float(w.detach()) == pytest.approx(w_ref)
    events = [c for c in calls if c[0] != "step"]
    # steps 3..7: log at 4, 6 and the end; validate at 3, 6 and the end; save after each validation and at 5
    assert events == [("val", 3), ("save", 3), ("log", 4), ("save", 5), ("log", 6), ("val", 6), ("save", 6),
                      ("log", 7), ("val", 7), ("save", 7)]
    assert [c[1] for c in calls if c[0] == "step"] == [3, 4, 5, 6, 7] and state["seconds"] > 0


def test_a_loss_that_is_not_finite_stops_the_loop_naming_it():
    with pytest.raises(LearningError, match=r"fit step 2: the loss is not finite"):
        _fit([torch.tensor(1.0), torch.tensor(float("nan"))])


def test_seconds_sum_each_steps_own_time_not_the_time_since_the_start():
    w = torch.nn.Parameter(torch.zeros(()))
    opt = torch.optim.SGD([w], lr=0.1)

    def losses(target):
        time.sleep(0.01)
        return {"loss": (w - target) ** 2}

    state = {"seconds": 0.0}
    t0 = time.perf_counter()
    run_steps("fit", [torch.tensor(1.0)] * 5, 0, Schedule(5, 5, 5, 5), opt, lambda at: 0.1, losses, "loss", state,
              scalars=lambda v, at: None, validate=lambda at: None, save=lambda at: None)
    wall = time.perf_counter() - t0
    # 5 steps of >= 10 ms: at least 50 ms, and at most the call's wall time; summing the time
    # since the loop began at every step would give 10 + 20 + ... + 50 = 150 ms or more
    assert 0.05 <= state["seconds"] <= wall
