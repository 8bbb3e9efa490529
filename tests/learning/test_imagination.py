"""Imagination, its random-walk baseline, confidence intervals and the mesh judge."""

import math
import os

import numpy as np
import pytest
import torch

from learning.errors import LearningError
from learning.imagination import (
    ImagineConfig,
    LatentRegion,
    PrincipalCoordinates,
    imagine,
    imagine_in_coordinates,
)
from learning.imagine_config import RANDOM_WALK_SCALES
from learning.judge import judge_mesh, judge_meshes, judge_workers, mesh_defect, parallel_map
from learning.oracle import oracle
from learning.stats import Rate, paired_by_type, paired_difference, rates_by_type, wald_halfwidth
from models.tools import tool_mesh
from sim.specs import Box, TaskSpec, ToolSpec


def linear_predictor(w):
    """logits = [0, w . z]: success probability sigmoid(w . z), gradient of -log p is -(1 - p) w."""

    def fn(z, idx):
        return torch.stack([torch.zeros(len(z)), z @ w], dim=1)

    return fn


def test_imagination_moves_along_the_gradient_and_stops_at_gamma():
    torch.manual_seed(0)
    w = torch.randn(16)
    z0 = torch.randn(5, 16) * 0.1 - 0.5 * w / w.norm()  # start on the failure side
    cfg = ImagineConfig(lr=0.5, max_steps=5000, threshold=0.997, optimizer="sgd")
    res = imagine(linear_predictor(w), z0, cfg)
    assert res.reached.all()
    logit_gamma = math.log(0.997 / 0.003)
    assert ((res.z @ w) >= logit_gamma - 1e-5).all()
    # Moved only along w: the displacement is parallel to w.
    d = res.z - z0
    cos = (d @ w) / (d.norm(dim=1) * w.norm())
    assert (cos > 0.9999).all()
    # Stopped at the first step that reached gamma: one step earlier it was below.
    for b in range(5):
        s = int(res.steps[b])
        assert res.trajectory[s, b] >= 0.997 and res.trajectory[s - 1, b] < 0.997
        assert torch.all(res.trajectory[s:, b] == res.trajectory[s, b])  # held once stopped
    assert res.trajectory.shape == (int(res.steps.max()) + 1, 5)  # steps taken, not the budget


def test_adam_imagination_takes_torch_adams_steps_per_instance():
    """Each row follows torch.optim.Adam on its own loss, and rows that stop keep their z."""
    torch.manual_seed(1)
    w = torch.randn(6)
    z0 = torch.randn(3, 6) * 0.1 - 2.0 * w / w.norm()
    z0[0] = 20.0 * w / w.norm()  # row 0 already succeeds: it must not move
    res = imagine(linear_predictor(w), z0, ImagineConfig(lr=0.05, max_steps=40, threshold=0.999999))
    assert res.steps[0] == 0 and torch.equal(res.z[0], z0[0])
    for b in (1, 2):
        z = z0[b].clone().requires_grad_(True)
        opt = torch.optim.Adam([z], lr=0.05)
        for _ in range(int(res.steps[b])):
            opt.zero_grad()
            (-torch.nn.functional.logsigmoid(z @ w)).backward()
            opt.step()
        assert torch.allclose(res.z[b], z.detach(), atol=1e-5)
    # Adam's first step moves every coordinate by lr towards success, whatever the gradient's size.
    one = imagine(linear_predictor(w), z0[1:2], ImagineConfig(lr=0.05, max_steps=1, threshold=0.999999))
    assert torch.allclose(one.z[0] - z0[1], 0.05 * torch.sign(w), atol=1e-6)


def test_latent_region_keeps_training_latents_and_pulls_others_back():
    torch.manual_seed(2)
    basis = torch.linalg.qr(torch.randn(12, 3))[0].T  # 3 orthonormal directions in R^12
    z = torch.randn(500, 3) @ basis + 0.5
    box = LatentRegion.fit(z)
    assert box.dims == 12 and torch.allclose(box(z), z)  # the plain box leaves its own points
    far = z[:4] + 100.0
    assert torch.allclose(box(far), z.max(0).values.expand(4, -1))
    sub = LatentRegion.fit(z, variance=0.999)
    assert sub.dims == 3 and torch.allclose(sub(z), z, atol=1e-5)
    off = z[:4] + torch.linalg.qr(torch.randn(12, 12))[0][:, 5]  # plus a direction with an off-plane part
    inside = sub(off)
    assert torch.allclose(sub(inside), inside, atol=1e-5)  # a projection
    residual = inside - z.mean(0) - (inside - z.mean(0)) @ sub.axes @ sub.axes.T
    assert residual.abs().max() < 1e-5  # on the plane of the training latents
    with pytest.raises(LearningError, match="variance"):
        LatentRegion.fit(z, variance=0.0)


def test_imagination_stays_in_the_latent_region():
    w = torch.ones(4)
    z0 = torch.zeros(3, 4)
    region = LatentRegion.fit(torch.stack([torch.full((4,), -1.0), torch.full((4,), 0.5)]))
    res = imagine(linear_predictor(w), z0, ImagineConfig(lr=0.1, max_steps=200), region)
    assert torch.allclose(res.z, torch.full((3, 4), 0.5))  # pushed to the region's edge, no further
    assert not res.reached.any()  # sigmoid(2) < 0.997: the region caps what σ can be driven to


def test_principal_coordinates_are_whitened_and_invert_on_the_training_plane():
    torch.manual_seed(3)
    basis = torch.linalg.qr(torch.randn(12, 3))[0].T
    z = (torch.randn(800, 3) * torch.tensor([3.0, 1.0, 0.2])) @ basis + 0.5
    pc = PrincipalCoordinates.fit(z)
    assert pc.dims == 3  # no axis without spread, however much variance is asked for
    c = pc.coords(z)
    assert torch.allclose(c.std(0), torch.ones(3), atol=1e-4) and c.mean(0).abs().max() < 1e-4
    assert torch.allclose(pc.mean + c @ pc.basis.T, z, atol=1e-4)
    assert (pc.low <= c).all() and (c <= pc.high).all()
    assert PrincipalCoordinates.fit(z, variance=0.85).dims == 1  # 9 / 10.04 of the variance on the first axis


def test_imagination_in_principal_coordinates_moves_only_along_the_training_axes():
    torch.manual_seed(4)
    basis = torch.linalg.qr(torch.randn(12, 2))[0].T
    z = torch.randn(400, 2) @ basis
    pc = PrincipalCoordinates.fit(z)
    w = torch.randn(12)
    z0 = z[:5] + 0.3 * torch.linalg.qr(torch.randn(12, 12))[0][:, 7]  # warm starts a little off the plane
    res = imagine_in_coordinates(linear_predictor(w), z0, ImagineConfig(lr=0.1, max_steps=300), pc)
    d = res.z - z0
    assert (d - d @ basis.T @ basis).abs().max() < 1e-5  # the off-plane part of each start is kept
    c = pc.coords(res.z)
    assert (c >= pc.low - 1e-5).all() and (c <= pc.high + 1e-5).all()
    assert ((res.z @ w) > (z0 @ w)).all()  # towards success
    assert torch.allclose(res.snapshots[0], z0, atol=1e-5)


def _sigma_model(seed: int = 0):
    from types import SimpleNamespace

    from learning.networks import Classifier

    torch.manual_seed(seed)
    return SimpleNamespace(classifier=Classifier(24).double())


def test_closed_form_sigma_gradient_matches_autograd():
    from learning.imagination import _loss_and_grad
    from learning.latent import task_bound_logits

    model = _sigma_model()
    zg, z = torch.randn(6, 8, dtype=torch.float64), torch.randn(6, 16, dtype=torch.float64)
    fn = task_bound_logits(model, zg)

    def sigma_of_h_cat(zz, ii):  # σ on [z_G, z_T] itself, by autograd
        return model.classifier(torch.cat([zg[ii], zz], 1))

    for idx in (torch.arange(6), torch.tensor([1, 4]), torch.tensor([5, 4, 3, 2, 1, 0])):  # every row, some, permuted
        p, g = fn.success_and_grad(z[idx], idx)
        p_ref, g_ref = _loss_and_grad(sigma_of_h_cat, z[idx], idx)
        torch.testing.assert_close(fn(z[idx], idx), sigma_of_h_cat(z[idx], idx))
        assert 0.05 < float(p.min()) and float(p.max()) < 0.95
        h = fn.const[idx] + z[idx] @ fn.w_tool.T
        assert (h > 0).any() and (h < 0).any()  # both branches of the ELU
        torch.testing.assert_close(p, p_ref, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(g, g_ref, rtol=1e-10, atol=1e-12)
    latents = torch.randn(40, 16, dtype=torch.float64) @ torch.randn(16, 16, dtype=torch.float64)
    coords = PrincipalCoordinates.fit(latents, 0.9)
    cfg = ImagineConfig(lr=0.05, max_steps=30, threshold=1.0)
    fast = imagine_in_coordinates(fn, z, cfg, coords)
    slow = imagine_in_coordinates(sigma_of_h_cat, z, cfg, coords)
    torch.testing.assert_close(fast.z, slow.z, rtol=1e-9, atol=1e-10)
    torch.testing.assert_close(fast.trajectory, slow.trajectory, rtol=1e-9, atol=1e-10)


def test_closed_form_needs_appendix_b_sigma():
    from learning.latent import task_bound_logits

    model = _sigma_model()
    model.classifier.net[1] = torch.nn.ReLU()
    with pytest.raises(LearningError, match="Linear-ELU-Linear-ELU-Linear"):
        task_bound_logits(model, torch.zeros(2, 8, dtype=torch.float64))


def test_closed_form_needs_elus_of_alpha_one():
    from learning.latent import task_bound_logits

    model = _sigma_model()
    model.classifier.net[3] = torch.nn.ELU(alpha=0.5)  # the right layers, but a slope the gradient does not assume
    with pytest.raises(LearningError, match="alpha = 1"):
        task_bound_logits(model, torch.zeros(2, 8, dtype=torch.float64))


def test_instances_stop_independently():
    w = torch.ones(4)
    z0 = torch.stack([torch.full((4,), 2.0), torch.full((4,), -1.0)])  # first already at gamma
    res = imagine(linear_predictor(w), z0, ImagineConfig(lr=1.0, max_steps=1000))
    assert res.steps[0] == 0 and torch.equal(res.z[0], z0[0])
    assert res.steps[1] > 0 and res.reached[1]


def test_an_instance_exactly_at_gamma_stops_at_once():
    # w = 0: logits (0, 0) for every z, p = softmax(0, 0)[1] = 1/2 exactly, which reaches γ = 1/2
    res = imagine(linear_predictor(torch.zeros(4)), torch.randn(3, 4), ImagineConfig(threshold=0.5, max_steps=10))
    assert (res.steps == 0).all() and res.reached.all()


def test_budget_exhausted_is_not_reached():
    w = torch.ones(4) * 1e-3
    res = imagine(linear_predictor(w), torch.zeros(2, 4), ImagineConfig(lr=0.01, max_steps=20))
    assert not res.reached.any() and (res.steps == 20).all() and res.trajectory.shape == (21, 2)


@pytest.mark.parametrize("scale", RANDOM_WALK_SCALES)
def test_random_walk_step_scale_follows_the_rule(scale):
    # σ's success logit w·z: at z = 0, p = 1/2 and ∂(-log p)/∂z = -w/2 for every instance
    w = torch.tensor([0.0, 0.2, -4.0, 10.0])
    cfg = ImagineConfig(method="random-walk", lr=0.01, max_steps=1, random_walk_scale=scale)
    steps = imagine(linear_predictor(w), torch.zeros(20000, 4), cfg).z  # one step from z = 0
    # gradient: η |g|; matched: Adam's first step, η g / (|g| + ε) = η sign(g)
    expected = 0.01 * (w.abs() / 2 if scale == "gradient" else torch.sign(w.abs()))
    assert torch.allclose(steps.std(dim=0), expected, rtol=0.03, atol=1e-12)
    assert (steps.mean(dim=0).abs() <= 0.05 * expected + 1e-12).all()  # isotropic, zero mean
    assert (steps[:, 0] == 0).all()


def test_a_random_walk_does_not_depend_on_when_the_others_stop():
    w = torch.randn(8)
    cfg = ImagineConfig(method="random-walk", lr=0.1, max_steps=50, seed=3)
    far = -3 * w / w.norm()  # σ well below γ: walks all 50 steps
    sure = 100 * w / w.norm()  # σ ≥ γ at once: stops at step 0
    a = imagine(linear_predictor(w), torch.stack([torch.zeros(8), far]), cfg)
    b = imagine(linear_predictor(w), torch.stack([torch.zeros(8), sure]), cfg)
    assert b.steps[1] == 0 and a.steps[1] > 0
    assert torch.equal(a.z[0], b.z[0]) and torch.equal(a.trajectory[:, 0], b.trajectory[:, 0])


class _RecordingCheck:
    """A 2D check stand-in over latents: passes a row once its first coordinate reaches ``at``;
    records the steps' calls (the rows' instances), so the test sees when and on whom it ran."""

    def __init__(self, at: float) -> None:
        self.at, self.calls = at, []

    def __call__(self, z, idx):
        self.calls.append((z.clone(), idx.tolist()))
        return (z[:, 0] >= self.at).tolist()


def test_verification_stops_an_instance_at_the_first_check_its_tool_passes():
    # σ's logit 1e-3 z_0: far below γ for any z here, so only the check can stop a row; SGD moves
    # z_0 up by η (1 - p) 1e-3 ≈ 5e-4 per step, so row 0 (from 0.0) passes at ``at`` = 0.02 after about
    # 40 steps, row 1 (from -1) never within the budget
    w = torch.tensor([1e-3, 0.0])
    z0 = torch.tensor([[0.0, 0.0], [-1.0, 0.0]])
    cfg = ImagineConfig(lr=1.0, max_steps=200, optimizer="sgd", verify_every=25)
    check = _RecordingCheck(at=0.02)
    res = imagine(linear_predictor(w), z0, cfg, verify=check)
    first_pass = next(s for s in range(0, 200, 25) if 0.0 + s * 0.5 * 1e-3 >= 0.02 - 1e-6)
    assert res.steps.tolist() == [first_pass, 200] and res.verified.tolist() == [True, False]
    assert not res.reached.any()  # a verified stop is not σ reaching γ
    assert len(check.calls) == len(range(0, 200, 25))  # steps 0, 25, ..., 175: never at the last step
    assert [ids for _, ids in check.calls][first_pass // 25 + 1:] == [[1]] * (len(check.calls) - first_pass // 25 - 1)
    assert torch.equal(res.z[0], check.calls[first_pass // 25][0][0])  # it keeps the tool that passed
    assert res.stop_summary()["verified"] == 0.5


def test_verification_skips_instances_sigma_stops_and_is_off_by_default():
    w = torch.ones(2)
    z0 = torch.tensor([[10.0, 10.0], [-5.0, -5.0]])  # row 0 already at γ
    check = _RecordingCheck(at=-100.0)  # would accept anything
    res = imagine(linear_predictor(w), z0, ImagineConfig(max_steps=10, verify_every=5), verify=check)
    assert check.calls[0][1] == [1] and res.reached.tolist() == [True, False] and res.verified.tolist() == [False, True]
    off = imagine(linear_predictor(w), z0, ImagineConfig(max_steps=10), verify=check)
    assert len(check.calls) == 1 and off.verified is None and "verified" not in off.stop_summary()
    with pytest.raises(LearningError, match="one verdict per row"):
        imagine(linear_predictor(w), z0, ImagineConfig(max_steps=10, verify_every=5), verify=lambda z, idx: [True, True])


def test_verification_in_principal_coordinates_judges_latents():
    torch.manual_seed(5)
    z = torch.randn(300, 6) @ torch.randn(6, 10)  # latents on a 6-plane of R^10
    pc = PrincipalCoordinates.fit(z)
    check = _RecordingCheck(at=-1e9)
    res = imagine_in_coordinates(linear_predictor(torch.zeros(10)), z[:3], ImagineConfig(max_steps=5, verify_every=1),
                                 pc, verify=check)
    (seen, ids), = check.calls
    assert seen.shape == (3, 10) and ids == [0, 1, 2] and torch.allclose(seen, z[:3], atol=1e-4)  # z, not c
    assert (res.steps == 0).all() and res.verified.all()


def test_random_walk_is_seeded():
    w = torch.randn(8)
    cfg = ImagineConfig(method="random-walk", lr=0.1, max_steps=50, seed=3)
    a = imagine(linear_predictor(w), torch.zeros(3, 8), cfg)
    b = imagine(linear_predictor(w), torch.zeros(3, 8), cfg)
    assert torch.equal(a.z, b.z) and not torch.equal(a.z, torch.zeros(3, 8))


def test_bad_config():
    with pytest.raises(LearningError, match="method"):
        ImagineConfig(method="adam")
    with pytest.raises(LearningError, match="optimizer"):
        ImagineConfig(optimizer="rmsprop")
    with pytest.raises(LearningError, match="threshold"):
        ImagineConfig(threshold=1.5)
    for bad in ({"max_steps": True}, {"seed": False}, {"snapshots": (0, -10)}, {"snapshots": (2.5,)},
                {"verify_every": -1}):
        with pytest.raises(LearningError, match=next(iter(bad))):  # steps are ints, not flags or fractions
            ImagineConfig(**bad)
    with pytest.raises(LearningError, match="B >= 1"):  # nothing to imagine: said, not an obscure reduction error
        imagine(linear_predictor(torch.ones(4)), torch.zeros(0, 4))


def test_wald_interval_matches_the_paper():
    # Table 1, A, task-driven imagination: 96.4 +- 2.3 with N = 250 (241 successes).
    assert round(100 * wald_halfwidth(241, 250), 1) == 2.3
    # Tool selection total, task-driven: 94.3 +- 1.3 with N = 1250.
    assert round(100 * wald_halfwidth(round(0.943 * 1250), 1250), 1) == 1.3
    r = Rate(25, 100)
    assert r.ci95 == pytest.approx(1.959963984540054 * math.sqrt(0.25 * 0.75 / 100))
    assert r.percent() == "25.0 ± 8.5"
    assert Rate(0, 10).ci95 == 0.0


def test_a_rate_over_no_instances_has_no_mean():
    r = Rate(0, 0)
    assert math.isnan(r.mean) and math.isnan(r.ci95) and r.percent() == "n/a"


def test_rates_by_type():
    rates = rates_by_type([True, False, True, True], ["A", "A", "B", "B"])
    assert rates["A"].mean == 0.5 and rates["B"].mean == 1.0 and rates["total"].n == 4


def test_paired_difference_matches_mcnemar_and_the_paired_normal_interval():
    # 100 instances: 15 where only a succeeds, 5 where only b does, 60 both, 20 neither.
    a = [True] * 15 + [False] * 5 + [True] * 60 + [False] * 20
    b = [False] * 15 + [True] * 5 + [True] * 60 + [False] * 20
    d = paired_difference(a, b)
    assert (d.a_only, d.b_only, d.n, d.mean) == (15, 5, 100, 0.10)
    diffs = np.array(a, float) - np.array(b, float)  # the interval of the mean per-instance difference
    assert d.ci95 == pytest.approx(1.959963984540054 * diffs.std() / math.sqrt(100))
    assert d.ci95 == pytest.approx(1.959963984540054 * math.sqrt(20 - 10 ** 2 / 100) / 100)
    # McNemar exact: P(X <= 5 or X >= 15), X ~ Binomial(20, 1/2)
    assert d.p_value == pytest.approx(2 * sum(math.comb(20, k) for k in range(6)) / 2 ** 20)
    assert d.percent() == "+10.0 ± 8.5"
    assert paired_difference(b, a).mean == -0.10 and paired_difference(b, a).p_value == pytest.approx(d.p_value)
    same = paired_difference(a, a)
    assert (same.mean, same.ci95, same.p_value) == (0.0, 0.0, 1.0)
    by_type = paired_by_type(a, b, ["A"] * 50 + ["B"] * 50)  # every disagreement is among the first 50
    assert (by_type["A"].a_only, by_type["A"].b_only, by_type["A"].n) == (15, 5, 50)
    assert (by_type["B"].a_only, by_type["B"].b_only) == (0, 0) and by_type["total"] == d
    with pytest.raises(LearningError, match="same instances"):
        paired_difference(a, b[:-1])


def test_degenerate_meshes_are_infeasible_with_a_reason():
    task = TaskSpec("A", (0.0, 0.2))
    good = tool_mesh(ToolSpec("stick", 0.4, 0.03, 0.02))
    v, f = np.asarray(good.vertices), np.asarray(good.faces)
    nan = v.copy()
    nan[0, 0] = np.nan
    verdict, _ = judge_mesh(task, nan, f)
    assert not verdict.feasible and "non-finite" in verdict.reason
    verdict, _ = judge_mesh(task, v * 1e-3, f)
    assert not verdict.feasible and "collapsed" in verdict.reason
    folded = v.copy()
    folded[:, 2] *= -1  # mirror through the plane: every face flips orientation
    assert "self-intersecting" in mesh_defect(folded, f, template_vertices=v)
    verdict, poly = judge_mesh(task, v, f, template_vertices=v)
    assert verdict.feasible and poly.area == pytest.approx(0.4 * 0.03, rel=0.1)


def test_a_thin_tool_is_no_collapse_but_a_flat_one_is_a_line():
    good = tool_mesh(ToolSpec("stick", 0.4, 0.03, 0.02))
    v, f = np.asarray(good.vertices), np.asarray(good.faces)
    # 5 mm thick: below MIN_EXTENT (1 cm) in its smallest dimension, but its largest is 40 cm
    assert mesh_defect(v * [1.0, 1.0, 0.25], f) is None
    # squashed onto the x axis: 40 cm long, no width or thickness
    assert mesh_defect(v * [1.0, 0.0, 0.0], f) == "collapsed to a line"


def test_judging_in_worker_processes_gives_the_same_verdicts_in_order():
    f_tasks = [TaskSpec("A", (0.0, y)) for y in (0.15, 0.2, 0.45, 0.59)]
    tasks = [f_tasks[k % 4] for k in range(10)]
    good = tool_mesh(ToolSpec("stick", 0.4, 0.03, 0.02))
    v, f = np.asarray(good.vertices), np.asarray(good.faces)
    meshes = np.stack([v * s for s in (1.0, 0.5, 1.3, 1e-3, 1.0, 0.8, 1.1, 0.7, 1.0, 0.9)])
    meshes[4, 0, 0] = np.nan
    here = judge_meshes(tasks, meshes, f, v)
    with judge_workers(2) as pool:
        there = judge_meshes(tasks, meshes, f, v, pool)
    assert [(a.feasible, a.reason) for a, _ in here] == [(b.feasible, b.reason) for b, _ in there]
    assert len({a.feasible for a, _ in here}) == 2  # the batch holds both verdicts
    assert [p is None or p.area for _, p in here] == [p is None or p.area for _, p in there]
    with pytest.raises(LearningError, match="3 tasks for 10 meshes"):
        judge_meshes(tasks[:3], meshes, f)


def _exits_in_a_worker(parent: int, x: int) -> int:
    if os.getpid() != parent:
        os._exit(3)  # a crash in native code, as far as the pool can tell
    return x * x


def test_a_worker_that_dies_costs_its_chunk_time_not_the_batch():
    with judge_workers(2) as pool:
        assert parallel_map(_exits_in_a_worker, [(os.getpid(), x) for x in range(6)], pool) == [0, 1, 4, 9, 16, 25]
        assert parallel_map(_exits_in_a_worker, [(os.getpid(), 7)] * 2, pool) == [49, 49]  # the broken pool


def test_oracle_solves_what_the_family_can():
    assert oracle(TaskSpec("A", (0.0, 0.3)))[0] is not None
    wall = TaskSpec("C", (0.0, 0.4), (Box.from_bounds(-0.2, 0.34, 0.2, 0.37),))
    tool, verdict, _tried = oracle(wall)
    assert tool.kind == "hook" and verdict.feasible
    unreachable = TaskSpec("A", (0.0, 0.59), (Box.from_bounds(-0.45, 0.3, 0.45, 0.4),))
    assert oracle(unreachable)[0] is None


def test_oracle_counts_the_candidates_it_checked():
    from learning.oracle import candidates

    for task in (TaskSpec("A", (0.0, 0.3)), TaskSpec("C", (0.0, 0.4), (Box.from_bounds(-0.2, 0.34, 0.2, 0.37),))):
        tool, _verdict, tried = oracle(task)
        assert tried == candidates().index(tool) + 1  # every candidate before it, and itself
    unreachable = TaskSpec("A", (0.0, 0.59), (Box.from_bounds(-0.45, 0.3, 0.45, 0.4),))
    assert oracle(unreachable)[2] == len(candidates())  # all of them, in vain


def test_oracle_grid_spans_the_family_most_capable_first():
    from learning.oracle import candidates
    from sim.scenarios import TOOL_RANGES

    grid = candidates()
    sticks = [t for t in grid if t.kind == "stick"]
    hooks = [t for t in grid if t.kind == "hook"]
    assert (len(sticks), len(hooks)) == (9 * 3, 7 * 2 * 7 * 2)  # the docstring's grid
    assert grid[:len(sticks)] == tuple(sticks)  # sticks before hooks
    longest, thinnest = TOOL_RANGES["handle_length"][1], min(t.handle_width for t in grid)
    assert (grid[0].handle_length, grid[0].handle_width) == pytest.approx((longest, thinnest))
    for width in {t.handle_width for t in sticks}:  # within each width, from the longest down
        lengths = [t.handle_length for t in sticks if t.handle_width == width]
        assert lengths == sorted(lengths, reverse=True) and len(set(lengths)) == 9
    stick_lengths = sorted({t.handle_length for t in sticks}, reverse=True)
    assert sorted({t.handle_length for t in hooks}, reverse=True) == stick_lengths[:7]  # hooks: the 7 longest
    assert {t.hook_side for t in hooks} == {"left", "right"}


def test_video_steps_span_the_run_densest_at_the_start():
    from learning.figures import video_steps

    s = np.array(video_steps(10_000, n=80))
    assert s[0] == 0 and s[-1] == 10_000 and np.all(np.diff(s) > 0) and len(s) <= 80 + len(ImagineConfig.snapshots)
    assert set(ImagineConfig.snapshots) <= set(s.tolist())  # the strip's steps are among them
    assert np.sum(s <= 100) > np.sum(s > 1000)  # log spacing: the early steps, where the tool changes most
    assert {0, 10, 30} <= set(video_steps(30)) <= set(range(31)) and video_steps(0) == (0,)


def test_table1_says_a_zero_width_interval_is_not_certainty():
    from learning.tables import table1_markdown

    def rates(k):
        return {t: Rate(k, 250).to_dict() for t in "ABCDE"} | {"total": Rate(5 * k, 1250).to_dict()}

    results = {"selection": {}, "imagination": {"random-walk": rates(0), "task-driven": rates(100)}}
    md = table1_markdown(results)
    assert "| A | 0 | 250 | n/a | n/a | 0.0 ± 0.0 | n/a | 40.0 ± 6.1 | n/a |" in md
    assert "± 0.0 marks a rate of 0 or 100%" in md
    results["imagination"]["random-walk"] = rates(1)
    assert "± 0.0 marks" not in table1_markdown(results)


def test_table1_figure_draws_each_rate_beside_the_papers(tmp_path):
    from PIL import Image

    from learning.tables import PAPER, draw_table1, table1_bars

    rates = {t: Rate(50, 250).to_dict() for t in "ABCD"} | {"E": Rate(0, 0).to_dict(), "total": Rate(200, 1000).to_dict()}
    results = {"selection": {"task-driven": rates}, "imagination": {"oracle": rates, "task-unaware": rates}}
    bars = table1_bars(results)
    # COLUMNS order (task-unaware before oracle), types then the total, a type without instances left out
    assert [(b.method, b.row) for b in bars] == [(m, r) for m in ("task-driven", "task-unaware", "oracle")
                                                 for r in ("A", "B", "C", "D", "total")]
    assert all(b.percent == pytest.approx(20.0) and b.ci95 == pytest.approx(100 * Rate(50, 250).ci95)
               for b in bars if b.row != "total")
    assert bars[0].paper == PAPER["selection"]["task-driven"]["A"] and bars[5].paper == 55.6
    assert all(b.paper is None for b in bars if b.method == "oracle")  # the paper has no oracle row
    path = draw_table1(results, tmp_path / "table1.png")
    assert Image.open(path).size[0] > 400 and [p.name for p in tmp_path.iterdir()] == ["table1.png"]
    with pytest.raises(LearningError, match="no selection or imagination rates"):
        draw_table1({"selection": {}, "imagination": {}}, tmp_path / "empty.png")


def test_the_method_table_names_each_method_once_in_the_papers_column_order():
    from learning.eval_config import IMAGINATION_METHOD_TABLE, IMAGINATION_METHODS, ImaginationMethod
    from learning.experiments import PAIRED
    from learning.tables import COLUMNS

    assert len(set(IMAGINATION_METHODS)) == len(IMAGINATION_METHODS)
    assert sorted(m.column for m in IMAGINATION_METHOD_TABLE) == list(range(len(IMAGINATION_METHOD_TABLE)))
    # Table 1 of the paper: random walk, task-unaware, task-driven (then our oracle)
    assert [m for e, m, _ in COLUMNS if e == "imagination"] == ["random-walk", "task-unaware", "task-driven", "oracle"]
    assert {m for pair in PAIRED for m in pair} <= set(IMAGINATION_METHODS)
    with pytest.raises(LearningError, match="step must be one of"):
        ImaginationMethod("langevin", "Img. Langevin", 4, "k", "task-driven", "langevin", True)
    for variant in ("task-driven", None):  # a step without a model, or a search other than the oracle's
        with pytest.raises(LearningError, match="None for both for the oracle's search"):
            ImaginationMethod("search", "Img. search", 4, "k", variant, None, False)
