"""Atomic writes and progress iteration."""

from __future__ import annotations

from pathlib import Path

import pytest

from hyperdrive._util import atomic_path, progress


def test_atomic_path_renames_on_success(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.txt"
    with atomic_path(target) as tmp:
        tmp.write_text("new")
        assert not target.exists()
    assert target.read_text() == "new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.txt"]


def test_atomic_path_keeps_old_content_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    target.write_text("old")

    def write_then_fail() -> None:
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        write_then_fail()
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_progress_yields_everything(monkeypatch: pytest.MonkeyPatch) -> None:
    assert list(progress(range(5), description="x")) == [0, 1, 2, 3, 4]
    monkeypatch.delenv("HYPERDRIVE_NO_PROGRESS", raising=False)
    assert list(progress(iter(range(3)), total=3, description="y")) == [0, 1, 2]
