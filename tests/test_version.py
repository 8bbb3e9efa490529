"""The code version every dataset shard and checkpoint records: the commit in a git checkout,
the sources' digest anywhere else."""

import shutil
import subprocess

import pytest

from toolsynth import version


def test_a_tree_without_git_metadata_is_named_by_its_source_digest(tmp_path, monkeypatch):
    assert version.git_describe(tmp_path) is None  # not a checkout
    monkeypatch.setattr(version, "git_describe", lambda root: None)
    version.code_version.cache_clear()
    try:
        named = version.code_version()
    finally:
        version.code_version.cache_clear()
    assert named.endswith("+src." + version.source_digest()[:12]), named


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_a_git_checkout_is_named_by_its_commit_and_whether_it_is_dirty(tmp_path):
    def git(*args: str) -> str:
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@example.org", *args], cwd=tmp_path,
                              check=True, capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "f.py").write_text("x = 1\n")
    git("add", "f.py")
    git("commit", "-qm", "one")
    commit = git("rev-parse", "--short", "HEAD")
    assert version.git_describe(tmp_path) == f"g{commit}"
    (tmp_path / "f.py").write_text("x = 2\n")
    assert version.git_describe(tmp_path) == f"g{commit}.dirty"
