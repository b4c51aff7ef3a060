"""Atomic writes and progress iteration."""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hyperdrive._util import TEMP_MARK, atomic_path, progress, remove_stale_temps, temp_prefix
from hyperdrive.errors import DiskFullError, HyperdriveError
from hyperdrive.io.npzio import CubeRecord, save_cube_npz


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


def _record() -> CubeRecord:
    return CubeRecord(cube=np.zeros((2, 2, 3), np.float32), wavelength_nm=np.array([500.0, 600.0, 700.0]))


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_path_honours_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    old = os.umask(umask)
    try:
        with atomic_path(tmp_path / "out.npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, a=np.arange(3))
        save_cube_npz(tmp_path / "cube.npz", _record())
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out.npz").stat().st_mode) == mode
    assert stat.S_IMODE((tmp_path / "cube.npz").stat().st_mode) == mode


def test_a_full_disk_names_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out.bin"
    with (
        pytest.raises(DiskFullError, match=r"out\.bin: No space left on device while writing it; free space"),
        atomic_path(target),
    ):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert list(tmp_path.iterdir()) == []  # no temporary file left

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    with pytest.raises(DiskFullError, match=r"cube\.npz: No space left"):
        save_cube_npz(tmp_path / "cube.npz", _record())
    assert isinstance(DiskFullError("x"), HyperdriveError | OSError)
    with pytest.raises(PermissionError), atomic_path(target):  # other OS errors pass through unchanged
        raise PermissionError(errno.EACCES, "denied")


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (tmp_path / "sub").mkdir()
    stale = [
        tmp_path / f".a.npz.{pid}.x1y2z3{TEMP_MARK}.npz",
        tmp_path / "sub" / f".m.json.{pid}.abc_12{TEMP_MARK}.json",
        tmp_path / f".r.bag.{pid}.q9w8e7{TEMP_MARK}",  # a bag staging folder
    ]
    kept = [
        tmp_path / f"{temp_prefix('b.npz')}live01{TEMP_MARK}.npz",  # this (live) process
        tmp_path / ".hidden",
        tmp_path / "a.npz",
        tmp_path / f"x{TEMP_MARK}",  # not the pattern
    ]
    for p in stale[:2] + kept:
        p.write_text("x")
    stale[2].mkdir()
    (stale[2] / "r.bag").write_text("partial")
    assert remove_stale_temps(tmp_path) == sorted([stale[0], stale[2]])
    assert remove_stale_temps(tmp_path, recursive=True) == [stale[1]]
    assert all(p.exists() for p in kept)
    assert remove_stale_temps(tmp_path / "absent") == []


class _TerminalStderr:
    """A stderr that says it is a terminal and keeps what is written to it."""

    def __init__(self) -> None:
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return True

    def fileno(self) -> int:
        raise OSError("not a real terminal")


def test_progress_bar_draws_on_stderr_never_on_stdout(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("HYPERDRIVE_NO_PROGRESS", raising=False)
    fake = _TerminalStderr()
    monkeypatch.setattr(sys, "stderr", fake)
    assert list(progress(range(4), description="tiles")) == [0, 1, 2, 3]
    assert capsys.readouterr().out == ""
    assert "tiles" in "".join(fake.parts)  # the bar was drawn, on stderr


def test_progress_bar_leaves_piped_output_alone(capsys: pytest.CaptureFixture[str], monkeypatch) -> None:
    """stdout and stderr piped (not terminals): no bar, no stray newlines in either."""
    monkeypatch.delenv("HYPERDRIVE_NO_PROGRESS", raising=False)
    assert list(progress(range(3), description="tiles")) == [0, 1, 2]
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == ""


def test_progress_to_a_pipe_in_a_real_process(tmp_path: Path) -> None:
    code = "from hyperdrive._util import progress\nfor _ in progress(range(3), description='x'): pass\nprint('result')"
    env = {k: v for k, v in os.environ.items() if k != "HYPERDRIVE_NO_PROGRESS"}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parents[1] / "src"), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert done.stdout == "result\n"
    assert done.stderr == ""
