"""Networks: appendix-B architectures, the decoder's mesh validity, templates, configs, sizes."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import trimesh
from torch import nn

from learning.config import from_dict, to_dict
from learning.errors import LearningError
from learning.networks import (
    Classifier,
    MeshDecoder,
    MeshDecoderConfig,
    ModelConfig,
    TaskEncoder,
    TaskEncoderConfig,
    ToolEncoder,
    ToolEncoderConfig,
    ToolSynthModel,
    parameter_counts,
)
from learning.template import TemplateConfig, make_template
from learning.train_config import TrainConfig


@pytest.fixture(scope="module")
def model() -> ToolSynthModel:
    torch.manual_seed(0)
    return ToolSynthModel().eval()


def _task_convs(phi: TaskEncoder) -> list[tuple]:
    return [(c.out_channels, c.kernel_size, c.stride, c.padding) for c in phi.modules() if isinstance(c, nn.Conv2d)]


def test_task_encoder_is_appendix_b():
    phi = TaskEncoder(TaskEncoderConfig.paper())
    expected = []
    for c in (16, 32, 64, 64, 128):
        expected += [(c, (5, 5), (1, 1), (2, 2)), (c, (5, 5), (2, 2), (2, 2))]
    expected.append((256, (4, 4), (1, 1), (0, 0)))
    assert _task_convs(phi) == expected
    assert sum(isinstance(m, nn.ELU) for m in phi.modules()) == len(expected)
    z = phi(torch.rand(2, 3, 128, 128))
    assert z.shape == (2, 256) and torch.isfinite(z).all()
    with pytest.raises(LearningError, match="128"):
        phi(torch.rand(2, 3, 64, 64))


def test_default_task_encoder_drops_the_first_three_stride_1_convs():
    phi = TaskEncoder()
    expected = [(c, (5, 5), (2, 2), (2, 2)) for c in (16, 32, 64)]
    for c in (64, 128):
        expected += [(c, (5, 5), (1, 1), (2, 2)), (c, (5, 5), (2, 2), (2, 2))]
    assert _task_convs(phi) == expected + [(256, (4, 4), (1, 1), (0, 0))]
    assert phi(torch.rand(2, 3, 128, 128)).shape == (2, 256)
    with pytest.raises(LearningError, match="same_convs"):
        TaskEncoderConfig((1, 1, 1))


@pytest.mark.parametrize(("norm", "layer"), [("group", nn.GroupNorm), ("batch", nn.BatchNorm2d)])
def test_task_encoder_norm_follows_every_block_conv(norm, layer):
    phi = TaskEncoder(TaskEncoderConfig(norm=norm))
    modules = list(phi.net)
    convs = [i for i, m in enumerate(modules) if isinstance(m, nn.Conv2d)]
    assert all(isinstance(modules[i + 1], layer) and isinstance(modules[i + 2], nn.ELU) for i in convs[:-1])
    assert isinstance(modules[convs[-1] + 1], nn.ELU)  # the 4x4 conv to z_G keeps its plain ELU
    assert sum(isinstance(m, layer) for m in modules) == len(convs) - 1
    assert phi(torch.rand(2, 3, 128, 128)).shape == (2, 256)
    with pytest.raises(LearningError, match="norm.*'layer'"):
        TaskEncoderConfig(norm="layer")


def test_task_encoder_coords_give_the_first_conv_each_pixels_x_and_y():
    phi = TaskEncoder(TaskEncoderConfig(coords=True))
    seen: list[torch.Tensor] = []
    phi.net[0].register_forward_pre_hook(lambda _, args: seen.append(args[0]))
    image = torch.rand(2, 3, 128, 128)
    assert phi(image).shape == (2, 256)
    x = seen[0]
    assert x.shape == (2, 5, 128, 128) and torch.equal(x[:, :3], image)
    assert x[0, 3, 7, 0] == -1 and x[0, 3, 7, 127] == 1 and x[1, 3, 0, 64] == pytest.approx(1 / 127)  # x: columns
    assert x[0, 4, 0, 7] == -1 and x[0, 4, 127, 7] == 1 and x[1, 4, 63, 0] == pytest.approx(-1 / 127)  # y: rows
    assert torch.equal(x[0, 3:], x[1, 3:])
    assert "coords" not in phi.state_dict()  # rebuilt from the config, never stored
    d = to_dict(ModelConfig(task_encoder=TaskEncoderConfig(coords=True)))
    assert ModelConfig.from_dict(d).task_encoder.coords
    del d["task_encoder"]["coords"]  # written before the field existed
    assert not ModelConfig.from_dict(d).task_encoder.coords


def test_model_config_without_task_encoder_is_the_papers_phi():
    d = to_dict(ModelConfig())
    del d["task_encoder"]
    assert ModelConfig.from_dict(d).task_encoder == TaskEncoderConfig.paper()
    assert ModelConfig.from_dict(to_dict(ModelConfig())) == ModelConfig()


def test_classifier_is_appendix_b():
    sigma = Classifier()
    dims = [(m.in_features, m.out_features) for m in sigma.modules() if isinstance(m, nn.Linear)]
    assert dims == [(768, 1024), (1024, 512), (512, 2)]
    assert sum(isinstance(m, nn.ELU) for m in sigma.modules()) == 2


def test_model_shapes_and_probability(model):
    rgb, sil = torch.rand(3, 3, 64, 64), torch.rand(3, 1, 64, 64)
    z_tool = model.encode_tool(rgb, sil)
    z_task = model.encode_task(torch.rand(3, 3, 128, 128))
    assert z_tool.shape == (3, 512) and z_task.shape == (3, 256)
    logits = model.logits(z_task, z_tool)
    assert logits.shape == (3, 2)
    torch.testing.assert_close(logits, model.classifier(torch.cat([z_task, z_tool], 1)))  # h_cat = [z_G, z_T]
    p = model.success_probability(z_task, z_tool)  # the softmax's feasible entry: sigmoid of the logit margin
    torch.testing.assert_close(p, torch.sigmoid(logits[:, 1] - logits[:, 0]))
    with pytest.raises(LearningError, match="RGB \\+ silhouette"):
        model.tool_encoder(torch.rand(3, 3, 64, 64))


def test_the_tool_encoder_sees_the_silhouette_as_its_fourth_channel(model):
    psi = copy.deepcopy(model)
    first = next(m for m in psi.tool_encoder.modules() if isinstance(m, nn.Conv2d))
    with torch.no_grad():
        first.weight[:, :3] = 0  # blind to RGB: z_T can then depend on the silhouette only
    g = torch.Generator().manual_seed(2)
    rgb, other_rgb, sil = (torch.rand(2, c, 64, 64, generator=g) for c in (3, 3, 1))
    with torch.no_grad():
        z = psi.encode_tool(rgb, sil)
        torch.testing.assert_close(psi.encode_tool(other_rgb, sil), z)  # another RGB, the same silhouette
        assert not torch.allclose(psi.encode_tool(rgb, 1 - sil), z)  # the silhouette changes z_T


@pytest.mark.parametrize("scale", [0.0, 1.0, 30.0, 1e4])
def test_decoder_gives_finite_meshes_inside_the_bound(model, scale):
    g = torch.Generator().manual_seed(1)
    z = torch.randn(8, 512, generator=g) * scale
    with torch.no_grad():
        vertices, faces = model.decode(z)
    n_v = model.decoder.n_vertices
    assert vertices.shape == (8, n_v, 3) and faces.shape == (1020, 3)
    assert torch.isfinite(vertices).all()
    bound = torch.tensor(model.cfg.decoder.bound)
    assert (vertices.abs() <= bound + 1e-6).all()
    assert int(faces.min()) == 0 and int(faces.max()) == n_v - 1


def test_decoder_keeps_template_octants_around_the_centroid():
    dec = MeshDecoder(MeshDecoderConfig(hidden=(16,), template=TemplateConfig(segments=(3, 5, 1))))
    with torch.no_grad():
        dec.fc_centroid.weight.zero_()
        dec.fc_centroid.bias.zero_()
        v = dec(torch.randn(4, 512))
    assert (torch.sign(v) == dec.base_sign).all()


def test_decoder_starts_near_the_template_with_zero_offsets():
    dec = MeshDecoder(MeshDecoderConfig(hidden=(16,)))
    with torch.no_grad():
        for lin in (dec.fc_bias, dec.fc_centroid):
            lin.weight.zero_()
            lin.bias.zero_()
        v = dec(torch.zeros(1, 512))[0]
    assert torch.allclose(v, dec.template_vertices, atol=1e-6)


@pytest.mark.parametrize("cfg", [TemplateConfig(), TemplateConfig(kind="ellipsoid"), TemplateConfig(segments=(1, 3, 1))])
def test_templates_are_closed_outward_meshes(cfg):
    v, f = make_template(cfg)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert np.allclose(np.abs(v).max(0), cfg.half_extents, rtol=0.01)
    if cfg.kind == "ellipsoid" and cfg.subdivisions == 3:
        assert (len(v), len(f)) == (642, 1280)  # SoftRas' sphere_642


def test_template_config_rejects_bad_values():
    with pytest.raises(LearningError, match="odd"):
        TemplateConfig(segments=(2, 9, 1))
    with pytest.raises(LearningError, match="kind"):
        TemplateConfig(kind="torus")
    with pytest.raises(LearningError, match="inside the decoder bound"):
        MeshDecoderConfig(template=TemplateConfig(half_extents=(0.02, 0.5, 0.01)))
    with pytest.raises(LearningError, match="divisible by 2"):  # fewer pixels than halvings
        ToolEncoderConfig(image_size=2)
    with pytest.raises(LearningError, match="must divide the dataset's 128 px tool views"):  # not a pooled size
        ToolEncoderConfig(image_size=72)


def test_default_model_fits_the_checkpoint_budget(model):
    counts = parameter_counts(model)
    assert counts["sigma"] == 1_313_282  # appendix B, exact
    assert counts["phi"] == 1_409_440  # appendix B less three stride-1 convs (TaskEncoderConfig)
    assert sum(p.numel() for p in TaskEncoder(TaskEncoderConfig.paper()).parameters()) == 1_543_952
    assert 2 * counts["total"] <= 20e6, counts  # fp16 shipping checkpoint <= 20 MB
    paper = ToolEncoder(ToolEncoderConfig.paper())
    assert sum(p.numel() for p in paper.parameters()) == 19_384_384  # SoftRas' encoder, for comparison


def test_configs_round_trip_through_dicts():
    cfg = TrainConfig(variant="task-unaware", select_scenarios=("A", "C"), model=ModelConfig.paper())
    assert from_dict(TrainConfig, to_dict(cfg)) == cfg
    with pytest.raises(LearningError, match="valid fields"):
        from_dict(TrainConfig, {"varaint": "both"})
    with pytest.raises(LearningError, match="variant must be one of"):
        TrainConfig(variant="all")
    for wrong in ((0, 1), "AB", ("A", "A", "B")):  # indices, a string, a type twice
        with pytest.raises(LearningError, match=r"select_scenarios must be distinct scenario types out of \['A'"):
            TrainConfig(select_scenarios=wrong)
