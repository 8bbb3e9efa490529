"""The optimisation loop shared by the curriculum's stages (``learning.train``) and the decoder
refinement (``learning.decoder_refine``): one Adam step per batch, a finite-loss check, and on a
schedule of global steps progress lines, validations and resumable checkpoints.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import torch

from learning.errors import LearningError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Schedule:
    """When a loop that ends at global step ``end`` logs, validates and saves its resumable state
    (after every validation too, so that a resume starts from the state a selection was made in).
    ``begin``: the loop's first global step (a predictor stage's follows the reconstruction's), which
    the progress lines count the stage's own steps from."""

    end: int
    log_every: int
    val_every: int
    checkpoint_every: int
    begin: int = 0


def run_steps(name: str, batches: Iterable[Any], step: int, schedule: Schedule, opt: torch.optim.Optimizer,
              lr: Callable[[int], float], losses: Callable[[Any], dict[str, torch.Tensor]], loss_key: str,
              state: dict[str, Any], *, scalars: Callable[[dict[str, torch.Tensor], int], None],
              validate: Callable[[int], None], save: Callable[[int], None],
              after: Callable[[int], None] | None = None) -> int:
    """Steps from ``step`` over ``batches`` (one per step, up to ``schedule.end``); returns the last step.

    Args:
      name: what the progress lines and errors call the loop (a stage's name).
      lr: the learning rate of a step, from the 0-based global step before it.
      losses: the losses of one batch (the model's train/eval modes set inside); ``loss_key`` is
        minimised.
      state: the trainer state a checkpoint keeps; ``state["seconds"]`` sums the wall time of the
        steps and everything between them (validations, saves, loading).
      scalars: called with the detached losses at every logged step (TensorBoard).
      validate, save: called at validation and checkpoint steps (``save`` after ``validate``).
      after: called after every step (progress, tests).
    """
    t_last = t_log = time.perf_counter()
    logged = step
    for batch in batches:
        for group in opt.param_groups:
            group["lr"] = lr(step)
        out = losses(batch)
        opt.zero_grad(set_to_none=True)
        out[loss_key].backward()
        opt.step()
        step += 1
        now = time.perf_counter()
        state["seconds"] += now - t_last
        t_last = now
        out = {k: v.detach() for k, v in out.items()}
        if not math.isfinite(float(out[loss_key])):
            raise LearningError(f"{name} step {step}: the loss is not finite; losses "
                                f"{ {k: float(v) for k, v in out.items()} }")
        validating = step % schedule.val_every == 0 or step == schedule.end
        if step % schedule.log_every == 0 or step == schedule.end:
            scalars(out, step)
            per_step = (now - t_log) / (step - logged)
            own = (f"; the stage's step {step - schedule.begin} of {schedule.end - schedule.begin}"
                   if schedule.begin else "")
            log.info("%s step %d/%d (%.3f s/step, about %.0f min left in the stage%s): %s", name, step, schedule.end,
                     per_step, per_step * (schedule.end - step) / 60, own,
                     {k: round(float(v), 4) for k, v in out.items()})
            t_log, logged = now, step
        if validating:
            validate(step)
        if validating or step % schedule.checkpoint_every == 0:
            # a kill between the two saves replays that step; its resume takes the selection's
            # file as the best so far, as a replay's loss may differ in its last bits where steps
            # are not deterministic (CUDA's atomic reductions in the rasterizer)
            save(step)
        if after is not None:
            after(step)
    return step
