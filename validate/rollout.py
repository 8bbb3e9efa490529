"""Physics rollout: the JACO's own velocity actuators track the planned joint trajectory in MuJoCo.

The controller sends each actuator the planned joint speed plus a proportional correction,
``ctrl = dq_plan + kp (q_plan - q)``, clipped to the actuator's speed range (Kinova's peak
speeds, ``dm_control`` ``jaco_arm.py``); MuJoCo's velocity actuator (gain 500 N m s/rad, torque
limited to the datasheet's peak torque) turns it into torque. The button counts only when its
slide joint is pushed down past ``press_threshold`` while the tool touches its cap.

Every physics step the contacts are classified: tool or arm against an obstacle, the arm against
the table (``collision``), the arm against the boundary guard (``boundary``). The tool may touch
the table and the cap; the cap collides with the tool alone (``validate.scene``), so nothing else
can press it. A non-finite state or MuJoCo's bad-acceleration
warning ends the rollout as ``unstable``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from models.world import BUTTON_TRAVEL
from validate.errors import ConfigError
from validate.plan import Plan
from validate.scene import Scene
from validate.verdict import BOUNDARY, COLLISION, NOT_PRESSED, SUCCESS, UNSTABLE


@dataclass(frozen=True)
class RolloutConfig:
    """Tracking gains and what counts as a press.

    ``kp`` is set by hand: halved or doubled it changes none of 100 val pairs' verdicts and 1 of
    100 imagined tools' (``docs/benchmarks/robot_constants.json``).

    Attributes:
      kp: proportional gain of the joint tracking [1/s].
      blend: width of the window [s] over which the piecewise-linear plan is averaged. The wrist
        joints (armature 2 kg m^2, 6.8 N m peak, ``jaco_arm.xml`` and Kinova's datasheet)
        accelerate at most 3.4 rad/s^2, so a step to 0.5 rad/s needs about 0.15 s; without the
        blend they lagged the plan by up to 0.035 rad after each start.
      press_threshold: button displacement [m] that counts as pressed (the cap travels 9.6 mm).
      hold_time: time simulated after the last waypoint [s].
      stop_on_press: end the rollout as soon as the press is detected.
      max_speed: a joint speed above this [rad/s] is an unstable simulation (the JACO peaks at
        0.84 rad/s, Kinova datasheet).
    """

    kp: float = 10.0
    blend: float = 0.2
    press_threshold: float = 0.004
    hold_time: float = 0.4
    stop_on_press: bool = True
    max_speed: float = 20.0

    def __post_init__(self) -> None:
        if not self.kp > 0:
            raise ConfigError(f"RolloutConfig.kp must be positive [1/s], got {self.kp}")
        if not 0 < self.press_threshold < BUTTON_TRAVEL:
            raise ConfigError(f"RolloutConfig.press_threshold must be in (0, {BUTTON_TRAVEL:.4f}) m (the cap's "
                              f"travel), got {self.press_threshold}")
        if self.blend < 0:
            raise ConfigError(f"RolloutConfig.blend must be >= 0 s, got {self.blend}")
        if self.hold_time < 0:
            raise ConfigError(f"RolloutConfig.hold_time must be >= 0 s, got {self.hold_time}")


@dataclass(frozen=True)
class RolloutResult:
    """What the rollout saw.

    Attributes:
      reason: ``success``, ``collision``, ``boundary``, ``not-pressed`` or ``unstable``.
      detail: the first offending contact or the final button state.
      press_depth: deepest button displacement [m] (positive down).
      sim_time: simulated time [s].
      steps: physics steps.
      tracking_error: largest joint tracking error [rad].
    """

    reason: str
    detail: str
    press_depth: float
    sim_time: float
    steps: int
    tracking_error: float


#: Called after a physics step with the data and the current verdict so far (None while running).
FrameHook = Callable[[mujoco.MjData, "str | None"], None]


def reference(plan: Plan, t: float, blend: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The planned joint positions [rad] and speeds [rad/s] at time ``t`` [s].

    The plan is piecewise linear; with ``blend`` [s] > 0 it is averaged over a window of that
    width (parabolic blends), so the reference speed ramps instead of jumping at each waypoint.
    """
    if blend <= 0:
        return _linear(plan, t), _linear_speed(plan, t)
    half = blend / 2
    q = np.mean([_linear(plan, t + a * half) for a in (-1.0, -0.5, 0.0, 0.5, 1.0)], axis=0)
    return q, (_linear(plan, t + half) - _linear(plan, t - half)) / blend


def _linear(plan: Plan, t: float) -> np.ndarray:
    times, qpos = plan.times, plan.qpos
    if t <= times[0]:
        return qpos[0]
    if t >= times[-1]:
        return qpos[-1]
    k = int(np.searchsorted(times, t, side="right"))
    a = (t - times[k - 1]) / (times[k] - times[k - 1])
    return qpos[k - 1] + a * (qpos[k] - qpos[k - 1])


def _linear_speed(plan: Plan, t: float) -> np.ndarray:
    times, qpos = plan.times, plan.qpos
    if t <= times[0] or t >= times[-1]:
        return np.zeros(qpos.shape[1])
    k = int(np.searchsorted(times, t, side="right"))
    return (qpos[k] - qpos[k - 1]) / (times[k] - times[k - 1])


def rollout(scene: Scene, plan: Plan, cfg: RolloutConfig = RolloutConfig(), on_step: FrameHook | None = None
            ) -> RolloutResult:
    """Simulates the plan from its first waypoint; ``on_step`` sees every step (for video)."""
    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[scene.arm_qpos] = plan.qpos[0]
    mujoco.mj_forward(model, data)
    lo, hi = model.actuator_ctrlrange[scene.actuators].T
    end = float(plan.times[-1]) + cfg.hold_time
    steps = int(np.ceil(end / model.opt.timestep))
    tool, cap = scene.geoms["tool"], scene.geoms["button"]
    deepest, pressed, worst_track = 0.0, 0.0, 0.0  # pressed: the deepest while the tool touches the cap
    reason, detail = None, ""
    for step in range(steps):
        q = data.qpos[scene.arm_qpos]
        q_ref, dq_ref = reference(plan, data.time, cfg.blend)
        worst_track = max(worst_track, float(np.abs(q_ref - q).max()))
        data.ctrl[scene.actuators] = np.clip(dq_ref + cfg.kp * (q_ref - q), lo, hi)
        mujoco.mj_step(model, data)
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()) or \
                data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0 or \
                np.abs(data.qvel[scene.arm_dof]).max() > cfg.max_speed:
            reason, detail = UNSTABLE, f"simulation diverged at t = {data.time:.3f} s"
        else:
            touching_cap = False
            for i in range(data.ncon):
                g1, g2 = int(data.contact.geom1[i]), int(data.contact.geom2[i])
                event = _classify(scene, g1, g2)
                if event is not None:
                    reason, detail = event, (f"{model.geom(g1).name} touched {model.geom(g2).name} at "
                                             f"t = {data.time:.3f} s")
                    break
                touching_cap |= (g1 in cap and g2 in tool) or (g2 in cap and g1 in tool)
            depth = -float(data.qpos[scene.button_qpos])
            deepest = max(deepest, depth)
            pressed = max(pressed, depth) if touching_cap else pressed
            if reason is None and touching_cap and depth >= cfg.press_threshold and cfg.stop_on_press:
                reason, detail = SUCCESS, f"button pressed {depth * 1000:.1f} mm at t = {data.time:.3f} s"
        if on_step is not None:
            on_step(data, reason)
        if reason is not None:
            return RolloutResult(reason, detail, deepest, float(data.time), step + 1, worst_track)
    if pressed >= cfg.press_threshold:
        return RolloutResult(SUCCESS, f"button pressed {pressed * 1000:.1f} mm", deepest, float(data.time), steps,
                             worst_track)
    return RolloutResult(NOT_PRESSED, f"button moved {deepest * 1000:.1f} mm, below the "
                         f"{cfg.press_threshold * 1000:.1f} mm threshold", deepest, float(data.time), steps, worst_track)


def _classify(scene: Scene, g1: int, g2: int) -> str | None:
    """The failure a contact between geoms ``g1`` and ``g2`` means, or None if it is allowed."""
    a, b = scene.group_of(g1), scene.group_of(g2)
    pair = {a, b}
    if "obstacles" in pair and pair & {"tool", "arm"}:
        return COLLISION
    if pair == {"arm", "guard"}:
        return BOUNDARY
    if pair == {"arm", "table"}:
        return COLLISION
    return None
