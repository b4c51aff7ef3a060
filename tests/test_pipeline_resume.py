"""Resuming `calibrate`: the manifest read back is validated, and a SIGKILL at any point then a rerun
leaves exactly the outputs of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.io.npzio import load_cube_npz
from hyperdrive.pipeline.batch.run import MANIFEST_NAME
from test_pipeline_batch import FakeModel, _dataset, _run

TESTS = Path(__file__).parent
SRC = TESTS.parent / "src"


@pytest.fixture
def models():
    return {"vnir": FakeModel("vnir"), "swir": FakeModel("swir")}


def _tree(*roots: Path) -> dict[str, bytes]:
    """Every file under ``roots`` (relative name → bytes), the manifest excepted."""
    files = {}
    for root in roots:
        for p in sorted(root.rglob("*")):
            if p.is_file() and p.name != MANIFEST_NAME:
                files[f"{root.name}/{p.relative_to(root)}"] = p.read_bytes()
    return files


def _frames(out: Path) -> dict:
    return json.loads((out / MANIFEST_NAME).read_text())["frames"]


@pytest.fixture
def clean(tmp_path, rng, models):
    """A dataset of 2 frames × 2 cameras and its uninterrupted run (files, manifest frames)."""
    root, truth = _dataset(tmp_path, rng, models, n=2)
    ref = tmp_path / "ref"
    (ref / "bag").mkdir(parents=True)
    _run(root, ref / "out", models, bag_out=ref / "bag" / "r.bag")
    return root, truth, _tree(ref / "out", ref / "bag"), _frames(ref / "out")


def _edit(out: Path, change) -> None:
    path = out / MANIFEST_NAME
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _vnir0(d: dict) -> dict:
    return d["frames"]["bagA_0"]["cameras"]["vnir"]


def _swap_outputs(d: dict) -> None:
    # frame 0 claims frame 1's file (size and SHA-256 match that file): following it would publish the wrong cube
    _vnir0(d)["outputs"] = d["frames"]["bagA_1"]["cameras"]["vnir"]["outputs"]


TAMPERS = {
    "outside": (lambda d: _vnir0(d)["outputs"][0].update(path="../../evil.npz"), "leads outside the output folder"),
    "absolute": (lambda d: _vnir0(d)["outputs"][0].update(path="/etc/passwd"), "leads outside the output folder"),
    "other frame": (_swap_outputs, "is not this frame's file"),
    "size type": (lambda d: _vnir0(d)["outputs"][0].update(size="12"), "is not a byte count"),
    "sha": (lambda d: _vnir0(d)["outputs"][0].update(sha256=None), "is not a SHA-256 hex digest"),
    "no path": (lambda d: _vnir0(d)["outputs"][0].pop("path"), "is not a file name"),
    "outputs": (lambda d: _vnir0(d).update(outputs={"a": 1}), "without an output list"),
    "output item": (lambda d: _vnir0(d).update(outputs=[3]), "not an object"),
    "status": (lambda d: _vnir0(d).update(status="finished"), "unknown status 'finished'"),
    "timestamp": (lambda d: _vnir0(d).update(timestamp_ns="soon"), "is not an integer"),
    "record": (lambda d: d["frames"]["bagA_0"]["cameras"].update(vnir=[1, 2]), "the record is not an object"),
    "cameras": (lambda d: d["frames"]["bagA_0"].update(cameras="vnir"), "malformed record"),
    "slot": (lambda d: d["frames"].update(bagA_0=None), "malformed record"),
    "frames": (lambda d: d.update(frames=[1]), "'frames' is not an object"),
    "renamed": (lambda d: _vnir0(d).update(frame="bagA_1"), "describes frame 'bagA_1'"),
}


@pytest.mark.parametrize("tamper", sorted(TAMPERS))
def test_a_bad_record_is_reported_and_its_frame_redone(tmp_path, models, clean, tamper) -> None:
    root, _, want_files, want_frames = clean
    run = tmp_path / "run"
    (run / "bag").mkdir(parents=True)
    _run(root, run / "out", models, bag_out=run / "bag" / "r.bag")
    change, why = TAMPERS[tamper]
    _edit(run / "out", change)
    again = _run(root, run / "out", models, bag_out=run / "bag" / "r.bag")
    assert any(why in w for w in again.warnings), again.warnings
    assert again.done >= 1
    assert _tree(run / "out", run / "bag") == want_files  # the bag holds each frame's own cube
    assert _frames(run / "out") == want_frames


def test_missing_file_and_unreadable_manifest_redo_frames(tmp_path, models, clean) -> None:
    root, _, _, want_frames = clean
    out = tmp_path / "out"
    _run(root, out, models)
    (out / "SWIR_REFLECTANCE" / "bagA_1.npz").unlink()
    again = _run(root, out, models)
    assert (again.done, again.skipped) == (1, 3)
    assert any("bagA_1.npz is missing" in w for w in again.warnings)
    for text in ("{not json", "[1, 2]", "[" * 100_000):
        (out / MANIFEST_NAME).write_text(text)
        again = _run(root, out, models)
        assert again.done == 4
    assert any("unreadable" in w for w in again.warnings)
    assert _frames(out) == want_frames


def test_a_link_out_of_the_output_folder_is_not_followed(tmp_path, models, clean) -> None:
    root, truth, _, _ = clean
    out = tmp_path / "out"
    _run(root, out, models)
    target = out / "VNIR_REFLECTANCE" / "bagA_0.npz"
    outside = tmp_path / "elsewhere.npz"
    shutil.move(target, outside)
    target.symlink_to(outside)
    again = _run(root, out, models)
    assert any("leads outside the output folder" in w for w in again.warnings)
    assert not target.is_symlink()
    np.testing.assert_allclose(load_cube_npz(target).cube, truth[("bagA_0", "vnir")], atol=1e-4)


def test_a_changed_output_is_reported(tmp_path, models, clean) -> None:
    root, _, _, _ = clean
    out = tmp_path / "out"
    _run(root, out, models)
    target = out / "VNIR_REFLECTANCE" / "bagA_1.npz"
    data = bytearray(target.read_bytes())
    data[300] ^= 0xFF
    target.write_bytes(bytes(data))
    again = _run(root, out, models)
    assert any("bagA_1 vnir: its output changed" in w for w in again.warnings)


# -- SIGKILL at any point, then a rerun ---------------------------------------------------------------
_CHILD = textwrap.dedent(
    """
    import os, signal, sys
    sys.path[:0] = [{tests!r}, {src!r}]
    from test_pipeline_batch import FakeModel, _run
    import hyperdrive.pipeline.batch.outputs as outputs

    kind, n = sys.argv[1], int(sys.argv[2])
    calls = 0

    def killing(original):
        def wrapper(*args, **kwargs):
            global calls
            calls += 1
            if calls == n:
                os.kill(os.getpid(), signal.SIGKILL)
            return original(*args, **kwargs)
        return wrapper

    if kind == "replace":  # killed just before the n-th rename of a finished temporary file
        os.replace = killing(os.replace)
    else:  # killed while the bag is being written, before the n-th cube
        outputs._read_output = killing(outputs._read_output)
    models = {{"vnir": FakeModel("vnir"), "swir": FakeModel("swir")}}
    _run(sys.argv[3], sys.argv[4], models, bag_out=sys.argv[5], format=sys.argv[6])
    """
)


@pytest.mark.parametrize(
    ("fmt", "kind", "n"),
    # renames: 1 first cube, 2 manifest checkpoint, 3 journal header, 4-6 cubes, 7 bag, 8 final manifest
    [("npz", "replace", 1), ("npz", "replace", 2), ("npz", "replace", 3), ("npz", "replace", 6),
     ("npz", "replace", 8), ("npz", "bag", 3), ("envi", "replace", 1), ("zarr", "replace", 1), ("zarr", "bag", 3),
     ("npy", "replace", 1), ("npy", "bag", 3)],
)  # fmt: skip
def test_sigkill_then_rerun_leaves_exactly_the_uninterrupted_outputs(tmp_path, models, clean, fmt, kind, n) -> None:
    root, _, want_files, want_frames = clean
    if fmt != "npz":
        ref = tmp_path / f"ref_{fmt}"
        (ref / "bag").mkdir(parents=True)
        _run(root, ref / "out", models, bag_out=ref / "bag" / "r.bag", format=fmt)
        want_files, want_frames = _tree(ref / "out", ref / "bag"), _frames(ref / "out")
    run = tmp_path / "run"
    (run / "bag").mkdir(parents=True)
    child = tmp_path / "child.py"
    child.write_text(_CHILD.format(tests=str(TESTS), src=str(SRC)))
    env = {**os.environ, "HYPERDRIVE_NO_PROGRESS": "1"}
    args = [sys.executable, str(child), kind, str(n), str(root), str(run / "out"), str(run / "bag" / "r.bag"), fmt]
    killed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    leftovers = [p for p in run.rglob("*.hdtmp*")]
    assert leftovers  # the kill left a temporary file or staging folder behind
    again = _run(root, run / "out", models, bag_out=run / "bag" / "r.bag", format=fmt)
    assert any("temporary files an interrupted run left" in w for w in again.warnings)
    assert _tree(run / "out", run / "bag") == want_files
    assert _frames(run / "out") == want_frames


class _Stop(BaseException):
    """Stands for a kill: not caught by the engine, so the run stops where it is."""


def _interrupted(root: Path, out: Path, models, monkeypatch, after: int) -> None:
    """A run stopped while writing the ``after``-th cube (earlier records are in the manifest and journal)."""
    from hyperdrive.pipeline.batch.outputs import FORMATS

    original, calls = FORMATS["npz"], []

    def stopping(path: Path, record):
        calls.append(path)
        if len(calls) == after:
            raise _Stop
        return original(path, record)

    with monkeypatch.context() as m:
        m.setitem(FORMATS, "npz", stopping)
        with pytest.raises(_Stop):
            _run(root, out, models)


def _journal(out: Path) -> list[dict]:
    from hyperdrive.pipeline.batch.manifest import JOURNAL_NAME

    return [json.loads(line) for line in (out / JOURNAL_NAME).read_text().splitlines()]


def test_an_interrupted_run_resumes_from_the_journal(tmp_path, models, clean, monkeypatch) -> None:
    from hyperdrive.pipeline.batch.manifest import JOURNAL_NAME

    root, _, want_files, want_frames = clean
    out = tmp_path / "out"
    _interrupted(root, out, models, monkeypatch, after=4)
    lines = _journal(out)
    assert [(r["frame"], r["camera"]) for r in lines[1:]] == [("bagA_0", "swir"), ("bagA_1", "vnir")]
    assert set(_frames(out)) == {"bagA_0"}  # the checkpoint holds the first frame only
    again = _run(root, out, models)
    assert (again.done, again.skipped) == (1, 3)
    assert _tree(out) == {k: v for k, v in want_files.items() if k.startswith("out/")}
    assert _frames(out) == want_frames
    assert not (out / JOURNAL_NAME).exists()  # a finished run leaves the manifest alone


JOURNAL_TAMPERS = {
    "outside": (lambda r: r["entry"]["outputs"][0].update(path="../../evil.npz"), "leads outside the output folder"),
    "other frame": (lambda r: r.update(frame="bagA_0", camera="vnir"), "describes frame 'bagA_1'"),
    "status": (lambda r: r["entry"].update(status="finished"), "unknown status 'finished'"),
    "not a record": (lambda r: r.clear(), "line 3 is not a frame record"),
}


@pytest.mark.parametrize("tamper", sorted(JOURNAL_TAMPERS))
def test_a_bad_journal_record_is_reported_and_its_frame_redone(tmp_path, models, clean, monkeypatch, tamper) -> None:
    from hyperdrive.pipeline.batch.manifest import JOURNAL_NAME

    root, _, want_files, want_frames = clean
    out = tmp_path / "out"
    _interrupted(root, out, models, monkeypatch, after=4)
    lines = _journal(out)
    change, why = JOURNAL_TAMPERS[tamper]
    change(lines[2])  # the record of bagA_1 vnir
    (out / JOURNAL_NAME).write_text("".join(json.dumps(r) + "\n" for r in lines))
    again = _run(root, out, models)
    assert any(why in w for w in again.warnings), again.warnings
    assert again.done >= 2
    assert _tree(out) == {k: v for k, v in want_files.items() if k.startswith("out/")}
    assert _frames(out) == want_frames


def test_a_cut_journal_line_or_a_stale_journal_is_not_trusted(tmp_path, models, clean, monkeypatch) -> None:
    from hyperdrive.pipeline.batch.manifest import JOURNAL_NAME

    root, _, _, want_frames = clean
    out = tmp_path / "out"
    _interrupted(root, out, models, monkeypatch, after=4)
    journal = out / JOURNAL_NAME
    journal.write_bytes(journal.read_bytes()[:-20])  # the kill cut the last record short
    again = _run(root, out, models)
    assert any("last line is incomplete" in w for w in again.warnings), again.warnings
    assert (again.done, again.skipped) == (2, 2)
    assert _frames(out) == want_frames
    _interrupted(root, out / "b", models, monkeypatch, after=4)
    _edit(out / "b", lambda d: d.update(assumptions=["edited"]))  # the journal continues another manifest
    again = _run(root, out / "b", models)
    assert (again.done, again.skipped) == (3, 1)


def test_a_full_disk_stops_the_run_naming_the_file(tmp_path, models, clean, monkeypatch) -> None:
    import errno

    from hyperdrive._util import atomic_path
    from hyperdrive.errors import DiskFullError
    from hyperdrive.pipeline.batch.outputs import FORMATS

    def full(path: Path, record) -> list[Path]:
        with atomic_path(path.with_suffix(".npz")):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setitem(FORMATS, "npz", full)
    root = clean[0]
    with pytest.raises(DiskFullError, match=r"VNIR_REFLECTANCE/bagA_0\.npz: No space left on device"):
        _run(root, tmp_path / "out", models)  # not recorded as a failed frame and carried on
    assert not list((tmp_path / "out").rglob("*.hdtmp*"))


def test_an_edited_record_field_is_not_carried_over(tmp_path, models, clean) -> None:
    """Fuzz findings: a done record's mask counts or integration time edited, a status of the wrong type, the
    frame's timestamp edited: the resume redoes the record (or takes the timestamp from the input), never keeps it."""
    root, _, _, want_frames = clean
    run = tmp_path / "run"
    _run(root, run, models)
    edits = [
        (lambda d: _vnir0(d)["masks"].update(nan=-1), "edited after it was written"),
        (lambda d: _vnir0(d).update(camera_integration_time_ms={}), "edited after it was written"),
        (lambda d: _vnir0(d).update(status=[5]), "unknown status [5]"),
        (lambda d: _vnir0(d).pop("record_sha256"), "has no record_sha256"),
        (lambda d: d["frames"]["bagA_0"].update(timestamp_ns={}), None),
    ]
    for change, why in edits:
        _edit(run, change)
        again = _run(root, run, models)
        if why is not None:
            assert any(why in w for w in again.warnings), again.warnings
        assert _frames(run) == want_frames


def test_a_manifest_that_is_not_a_file_is_refused(tmp_path, models, clean) -> None:
    from hyperdrive.errors import InputError

    root = clean[0]
    run = tmp_path / "run"
    _run(root, run, models)
    (run / MANIFEST_NAME).unlink()
    (run / MANIFEST_NAME).mkdir()
    with pytest.raises(InputError, match="is not a regular file"):
        _run(root, run, models)
    (run / MANIFEST_NAME).rmdir()
    os.mkfifo(run / MANIFEST_NAME)
    with pytest.raises(InputError, match="is not a regular file"):
        _run(root, run, models)
