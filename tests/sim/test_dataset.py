"""Dataset builds: determinism, exact balance, resume after a kill, corrupt files, the torch Dataset."""

import dataclasses
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from models.tools import footprint
from sim.dataset.build import BuildConfig, build
from sim.dataset.reader import SplitReader
from sim.dataset.torch_data import ToolTaskDataset
from sim.errors import DatasetError, SpecError
from sim.feasibility import CheckConfig, check
from sim.scenarios import SAMPLER_VERSION
from sim.specs import SCENARIO_TYPES
from tests.conftest import SMALL
from toolsynth.cli import main


def small(split, out, n=8, seed=0, workers=1):
    return BuildConfig(split, out, n=n, seed=seed, workers=workers, **SMALL)


@pytest.fixture(scope="module")
def built(small_dataset):
    return small_dataset


def test_same_seed_same_fingerprint_any_worker_count(built, tmp_path):
    root, manifests = built
    again = build(small("train", tmp_path / "again", workers=2), progress=False)
    assert again["fingerprint"] == manifests["train"]["fingerprint"]
    assert SplitReader(root / "train").verify() == manifests["train"]["fingerprint"]


def test_different_seed_different_fingerprint(built, tmp_path):
    _root, manifests = built
    other = build(small("train", tmp_path / "other", seed=1), progress=False)
    assert other["fingerprint"] != manifests["train"]["fingerprint"]


def test_exact_balance_per_type(built):
    root, _ = built
    for split in ("train", "val"):
        r = SplitReader(root / split)
        counts = r.counts()
        assert set(counts) == set(r.manifest["types"])
        for t, c in counts.items():
            assert c[1] == c[0] > 0, (split, t, c)


def test_selection_has_exactly_one_feasible_tool(built):
    r = SplitReader(built[0] / "test-selection")
    assert r.labels.shape == (len(r), 3)
    assert (r.labels.sum(axis=1) == 1).all()
    assert len(set(r.labels.argmax(axis=1))) == 3  # the feasible tool is not always in the same slot


def test_imagination_warm_starts_are_infeasible_and_tasks_solvable(built):
    r = SplitReader(built[0] / "test-imagination")
    assert (r.labels == 0).all()
    for i in range(len(r)):
        j = int(r.solvable_with[i])
        assert check(r.task(i), footprint(r.tool_spec(j))).feasible
        assert not check(r.task(i), footprint(r.tool_spec(int(r.tool_ids[i][0])))).feasible


def test_labels_and_poses_agree_with_the_check(built):
    r = SplitReader(built[0] / "val")
    for i in range(len(r)):
        j = int(r.tool_ids[i][0])
        v = check(r.task(i), footprint(r.tool_spec(j)))
        assert v.feasible == bool(r.labels[i][0])
        assert v.pose == r.verdicts(i)[0].pose


def test_build_killed_midway_resumes_without_duplicates(built, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "toolsynth.cli", "data", "build", "--split", "train", "--out", str(out),
           "--n", "8", "--library", "40", "--shard-size", "4", "--tool-shard-size", "10", "--workers", "1",
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "train").glob("*.h5"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    split = out / "train"
    assert not (split / "manifest.json").exists(), "a killed build must not look finished"
    with pytest.raises(DatasetError, match="manifest"):
        SplitReader(split)
    done = list(split.glob("[!.]*.h5"))  # not a temporary the kill left
    assert 0 < len(done) < 6
    # A half-written shard left behind as .tmp, and a truncated shard, are both rebuilt.
    (split / "tasks-0001.h5.tmp").write_bytes(b"half a file")
    (split / ".manifest.json.4242.tmp.json").write_text('{"half": ')  # an atomic_path temporary
    victim = min(done)
    victim.write_bytes(victim.read_bytes()[:1000])
    m = build(small("train", out), progress=False)
    assert m["fingerprint"] == built[1]["train"]["fingerprint"]
    assert not list(split.glob("*.tmp")) and not list(split.glob(".*"))
    r = SplitReader(split)
    assert sorted(int(i) for i in np.concatenate([r._open(s["file"])["index"][()] for s in r.manifest["shards"]
                                                  if s["kind"] == "tasks"])) == list(range(8))


def test_a_repair_of_a_finished_split_that_stops_leaves_it_unfinished(built, tmp_path, monkeypatch):
    import shutil

    import sim.dataset.build as build_module

    shutil.copytree(built[0] / "train", tmp_path / "train")
    (tmp_path / "train" / "tasks-0001.h5").unlink()

    def killed(_work):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_module, "_run_unit_star", killed)
    with pytest.raises(KeyboardInterrupt):
        build(small("train", tmp_path), progress=False)
    with pytest.raises(DatasetError, match="manifest"):  # not taken for the finished split it was
        SplitReader(tmp_path / "train")


def test_corrupt_shard_is_named(built, tmp_path, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(built[0] / "val", bad / "val")
    shard = bad / "val" / "tasks-0000.h5"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\x00" * 64
    shard.write_bytes(bytes(data))
    assert main(["data", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "tasks-0000.h5" in err
    shard.write_bytes(bytes(data[:500]))  # truncated
    assert main(["data", "info", str(bad)]) == 2
    assert "tasks-0000.h5" in capsys.readouterr().err


def test_a_damaged_shard_or_manifest_is_named_not_a_traceback(built, tmp_path):
    import json
    import shutil

    import h5py

    for case in ("no labels", "bad task", "bad image"):
        d = tmp_path / case.replace(" ", "-") / "val"
        shutil.copytree(built[0] / "val", d)
        shard = d / "tasks-0000.h5"
        with h5py.File(shard, "r+") as f:
            if case == "no labels":
                del f["labels"]
            elif case == "bad task":
                f["task"][0] = b"{not json"
            else:
                del f["task_image"]
        with pytest.raises(DatasetError, match=f"{shard}: unreadable shard content"):
            reader = SplitReader(d)
            reader.task(0)
            reader.task_image(0)
    path = tmp_path / "no-labels" / "val" / "manifest.json"
    good = json.loads(path.read_text())
    for text, message in (("42", "expected a JSON object, got int"), (json.dumps(good | {"shards": "x"}),
                          "field 'shards' must be list, got str"), (json.dumps(good | {"shards": [{"kind": "x"}]}),
                          r"shards\[0\] must be an object with file, kind"),
                          (json.dumps({k: v for k, v in good.items() if k != "mode"}), "missing field 'mode'")):
        path.write_text(text)
        with pytest.raises(DatasetError, match=message):
            SplitReader(path.parent)
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(DatasetError, match="unreadable or corrupt JSON"):
        SplitReader(path.parent)


def test_changed_settings_in_the_same_directory_are_refused(built, tmp_path):
    import shutil

    shutil.copytree(built[0] / "train", tmp_path / "train")  # the shared dataset stays untouched
    with pytest.raises(DatasetError, match="different settings"):
        build(small("train", tmp_path, seed=5), progress=False)


def test_a_build_made_by_other_task_samplers_is_refused(built, tmp_path):
    import json
    import shutil

    shutil.copytree(built[0] / "train", tmp_path / "train")
    ident = tmp_path / "train" / "build.json"
    old = json.loads(ident.read_text())
    old["sampler_version"] -= 1
    ident.write_text(json.dumps(old))
    with pytest.raises(DatasetError, match="sampler_version"):
        build(small("train", tmp_path), progress=False)
    ident.write_text(json.dumps(old)[:-5])  # cut short: named as unreadable, not as other settings
    with pytest.raises(DatasetError, match="build.json: unreadable"):
        build(small("train", tmp_path), progress=False)


def test_a_build_from_before_sampler_versions_is_taken_as_version_1_and_refused(built, tmp_path):
    import json
    import shutil

    shutil.copytree(built[0] / "train", tmp_path / "train")
    ident = tmp_path / "train" / "build.json"
    old = json.loads(ident.read_text())
    assert old["sampler_version"] == SAMPLER_VERSION > 1  # the shared dataset draws with the newest samplers
    del old["sampler_version"]  # recorded only since version 2 existed: such a build drew with version 1
    ident.write_text(json.dumps(old))
    with pytest.raises(DatasetError, match=f"sampler_version: 1 there, {SAMPLER_VERSION} now"):
        build(small("train", tmp_path), progress=False)


def test_a_build_whose_samplers_check_renderer_or_types_changed_since_is_refused(built, tmp_path, monkeypatch):
    import json
    import shutil

    from sim import render, scenarios
    from sim.dataset import build as build_module
    from sim.dataset import splits

    shutil.copytree(built[0] / "train", tmp_path / "train")
    ident = tmp_path / "train" / "build.json"
    recorded = json.loads(ident.read_text())
    ident.write_text(json.dumps({k: v for k, v in recorded.items() if k not in build_module.LATER_FIELDS}))
    build(small("train", tmp_path), progress=False)  # a build from before the fields: resumed, and they are recorded
    assert json.loads(ident.read_text()) == recorded
    monkeypatch.setitem(scenarios.TOOL_RANGES, "handle_length", (0.15, 0.61))  # another tool sampler
    build_module.sampler_digest.cache_clear()
    with pytest.raises(DatasetError, match="samplers: '[0-9a-f]{16}' there, '[0-9a-f]{16}' now"):
        build(small("train", tmp_path), progress=False)
    monkeypatch.undo()
    build_module.sampler_digest.cache_clear()
    monkeypatch.setattr(build_module, "CheckConfig", lambda: CheckConfig(max_angle=0.5))  # another 2D check
    build_module.labels_digest.cache_clear()
    with pytest.raises(DatasetError, match="labels: '[0-9a-f]{16}' there, '[0-9a-f]{16}' now"):
        build(small("train", tmp_path), progress=False)
    monkeypatch.undo()
    build_module.labels_digest.cache_clear()
    shade = render.TaskRenderer.render
    monkeypatch.setattr(render.TaskRenderer, "render", lambda self, task: shade(self, task) // 2)  # another renderer
    build_module.render_digest.cache_clear()
    with pytest.raises(DatasetError, match="renders: '[0-9a-f]{16}' there, '[0-9a-f]{16}' now"):
        build(small("train", tmp_path), progress=False)
    monkeypatch.undo()
    build_module.render_digest.cache_clear()
    reordered = dataclasses.replace(splits.SPLITS["train"], types=("D", "C", "B", "A"))
    monkeypatch.setitem(splits.SPLITS, "train", reordered)  # task i would now be of another type
    with pytest.raises(DatasetError, match="types: 'ABCD' there, 'DCBA' now"):
        build(small("train", tmp_path), progress=False)


def test_shards_of_another_build_are_rebuilt_not_taken(built, tmp_path):
    import shutil

    shutil.copytree(built[0] / "train", tmp_path / "train")
    (tmp_path / "train" / "build.json").unlink()  # nothing left to say which build the shards are of
    moved = build(small("train", tmp_path, seed=1), progress=False)
    assert moved["build_stats"]["units_built"] == len(moved["shards"])
    assert moved["fingerprint"] == build(small("train", tmp_path / "fresh", seed=1), progress=False)["fingerprint"]


def test_verify_checks_the_manifest_against_the_shards(built, tmp_path):
    import json
    import shutil

    shutil.copytree(built[0] / "val", tmp_path / "val")
    path = tmp_path / "val" / "manifest.json"
    good = json.loads(path.read_text())
    for change, message in ((lambda m: m | {"fingerprint": "0" * 64}, "fingerprint 000000000000 differs"),
                            (lambda m: m | {"shards": m["shards"][:-1]}, "shards cover"),
                            (lambda m: m | {"n_tasks": m["n_tasks"] + 1}, "shards cover")):
        path.write_text(json.dumps(change(dict(good))))
        with pytest.raises(DatasetError, match=message):
            SplitReader(tmp_path / "val").verify()


def test_a_changed_label_inside_a_readable_shard_fails_its_digest(built, tmp_path):
    import shutil

    import h5py

    from sim.dataset import store

    shutil.copytree(built[0] / "val", tmp_path / "val")
    shard = tmp_path / "val" / "tasks-0000.h5"
    with h5py.File(shard, "r+") as f:  # one label flipped; the file stays a valid HDF5 shard
        f["labels"][0] = 1 - f["labels"][0]
    assert store.shard_status(shard, store.read_arrays(shard)[0]["labels"].shape[0]) is None
    with pytest.raises(DatasetError, match="tasks-0000.h5: content digest .* does not match the stored"):
        store.verify_shard(shard)
    with pytest.raises(DatasetError, match="does not match the stored"):
        SplitReader(tmp_path / "val").verify()


def test_the_digests_tell_apart_dtype_shape_split_and_shard_order():
    from sim.dataset.store import content_digest, fingerprint

    zeros = np.zeros(4, np.int32)  # 16 zero bytes, as are the next three arrays
    same_bytes = [zeros, zeros.reshape(2, 2), np.zeros(4, np.float32), np.zeros(2, np.int64)]
    assert len({content_digest({"a": a}, {}) for a in same_bytes}) == 4
    assert content_digest({"a": zeros}, {}) == content_digest({"a": np.zeros(4, np.int32)}, {})
    a, b = content_digest({"a": zeros}, {}), content_digest({"a": zeros + 1}, {})
    assert fingerprint("train", [a, b]) != fingerprint("val", [a, b])
    assert fingerprint("train", [a, b]) != fingerprint("train", [b, a])
    assert fingerprint("train", [a, b]) == fingerprint("train", [a, b])


def test_bad_build_options(tmp_path):
    with pytest.raises(SpecError, match="--n"):
        BuildConfig("train", tmp_path, n=-3)
    with pytest.raises(SpecError, match="multiple of 8"):
        BuildConfig("train", tmp_path, n=10)
    with pytest.raises(SpecError, match="valid splits"):
        BuildConfig("training", tmp_path)
    with pytest.raises(SpecError, match="--sampler-version must be one of \\[1, 2\\], got 0"):
        BuildConfig("train", tmp_path, sampler_version=0)
    with pytest.raises(SpecError, match="--tool-shard-size must be >= 1, got 0"):
        BuildConfig("train", tmp_path, tool_shard_size=0)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(DatasetError, match="cannot write"):
        build(small("train", blocker / "sub"), progress=False)


def test_cli_reports_bad_input(tmp_path, capsys):
    assert main(["data", "build", "--split", "train", "--out", str(tmp_path), "--n", "-8"]) == 2
    assert "--n" in capsys.readouterr().err
    assert main(["data", "info", str(tmp_path / "missing")]) == 2
    assert "missing" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["data", "build", "--split", "nope", "--out", str(tmp_path)])


def test_a_folder_that_is_not_a_split_says_what_it_is(built, tmp_path):
    root = built[0]
    with pytest.raises(DatasetError, match="a dataset root, not a split; give one of its splits \\(test-imagination"):
        SplitReader(root)
    with pytest.raises(DatasetError, match="is itself a finished split; give it where a split is asked for"):
        SplitReader(root / "val" / "train")  # a split given where the root was expected
    with pytest.raises(DatasetError, match="no such directory"):
        SplitReader(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="not a finished dataset split"):
        SplitReader(tmp_path)


def test_torch_dataset_items(built):
    ds = ToolTaskDataset(built[0] / "train", tool_size=64, seed=0)
    item, reader = ds[1], ds.reader
    assert item["task_image"].shape == (3, 128, 128) and item["view_rgb"].shape == (2, 3, 64, 64)
    # the stored task image in channel-first [0, 1], the stored label and type
    np.testing.assert_array_equal(item["task_image"].numpy(), reader.task_image(1).transpose(2, 0, 1) / np.float32(255))
    assert item["label"].item() == reader.labels[1][0] and item["scenario"].item() == reader.scenario[1]
    # two distinct ring views (not the top-down camera 12), each the 2 x 2 mean of the stored 128 px view
    views = item["view_index"].numpy()
    assert views[0] != views[1] and views.max() < 12
    rgb, sil = reader.tool_views(int(reader.tool_ids[1][0]), views)
    pooled = sil.astype(np.float32).reshape(2, 64, 2, 64, 2).mean((2, 4))
    np.testing.assert_allclose(item["view_sil"][:, 0].numpy(), pooled, atol=1e-6)
    np.testing.assert_allclose(item["view_rgb"][:, 0].numpy() * 255, rgb[..., 0].reshape(2, 64, 2, 64, 2).mean((2, 4)),
                               atol=1e-3)
    again = ToolTaskDataset(built[0] / "train", tool_size=64, seed=0)[1]
    assert (again["view_index"] == item["view_index"]).all()
    sel = ToolTaskDataset(built[0] / "test-selection")[0]
    assert sel["view_rgb"].shape == (3, 2, 3, 64, 64) and sel["label"].shape == (3,)
    import torch

    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, num_workers=1)))
    assert batch["view_rgb"].shape == (4, 2, 3, 64, 64)


_FORKED: SplitReader | None = None  # the reader a forked child inherits


def _read_in_child() -> tuple[bool, np.ndarray]:
    inherited = list(_FORKED._handles.values())  # held, so no new handle can take one's id
    image = _FORKED.task_image(1)
    return not {id(f) for f in inherited} & {id(f) for f in _FORKED._handles.values()}, image


def test_a_forked_worker_reads_through_shards_it_opened_itself(built):
    """h5py handles must not be shared across a fork (DataLoader workers on Linux fork)."""
    import multiprocessing

    global _FORKED
    _FORKED = SplitReader(built[0] / "train")
    _FORKED.task_image(0)  # the parent holds open handles
    with multiprocessing.get_context("fork").Pool(1) as pool:
        own, image = pool.apply(_read_in_child)
    assert own and np.array_equal(image, _FORKED.task_image(1))
    _FORKED.close()


def test_contact_sheet(built, tmp_path):
    from sim.dataset.sheet import sheet_examples

    out = tmp_path / "sheet.png"
    assert main(["data", "show", str(built[0]), "--split", "val", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    r = SplitReader(built[0] / "val")
    examples = sheet_examples(r, 2)
    assert list(examples) == [t for t in SCENARIO_TYPES if t in {SCENARIO_TYPES[s] for s in r.scenario}]
    for t, by_label in examples.items():
        for label, items in by_label.items():
            available = int(((r.scenario == SCENARIO_TYPES.index(t)) & (r.labels[:, 0] == label)).sum())
            assert len(items) == min(2, available) and items == sorted(items)
            for i in items:  # each panel: an item of its row's type, its column's label, a pose when feasible
                assert SCENARIO_TYPES[r.scenario[i]] == t and r.labels[i, 0] == label
                assert (r.verdicts(i)[0].pose is not None) == bool(label)
    import imageio.v3 as iio

    one, warm = tmp_path / "one.png", tmp_path / "warm.png"  # a column pair per label, one example each
    assert main(["data", "show", str(built[0]), "--split", "val", "--per-cell", "1", "--out", str(one)]) == 0
    # test-imagination holds infeasible warm starts only: their columns, no empty feasible half
    assert main(["data", "show", str(built[0]), "--split", "test-imagination", "--per-cell", "1", "--out", str(warm)]) == 0
    assert iio.imread(warm).shape[1] == pytest.approx(iio.imread(one).shape[1] / 2, abs=2)


def test_a_tool_past_the_task_image_keeps_the_panel_frame():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.dataset.sheet import draw_task, task_extent
    from sim.scenarios import sample_task
    from sim.specs import ToolSpec

    task = sample_task("A", np.random.default_rng(0))
    tool = ToolSpec("stick", 0.6, 0.03, 0.02, 0.0, "left", 0)
    verdict = check(task, footprint(tool))
    assert verdict.feasible
    # the same tool moved 0.8 m towards the robot lies far past the image's lower edge
    far = dataclasses.replace(verdict, pose=dataclasses.replace(verdict.pose, y=verdict.pose.y - 0.8))
    fig, ax = plt.subplots()
    draw_task(ax, np.zeros((8, 8, 3)), task, tool, far)
    xmin, xmax, ymin, ymax = task_extent()
    assert ax.get_xlim() == pytest.approx((xmin, xmax)) and ax.get_ylim() == pytest.approx((ymin, ymax))
    plt.close(fig)


def test_an_atomic_write_that_fails_keeps_the_old_file_and_leaves_no_part(tmp_path):
    from sim.dataset.store import atomic_path, write_text

    path = tmp_path / "figure.png"
    write_text(path, "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path  # writers take the format from the suffix
        tmp.write_text("half a fig")
        raise RuntimeError("the writer crashed")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["figure.png"]
    with atomic_path(path) as tmp:
        tmp.write_text("new")
    assert path.read_text() == "new" and os.listdir(tmp_path) == ["figure.png"]
