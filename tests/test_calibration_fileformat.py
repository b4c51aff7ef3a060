"""Model files: round trip, and every rejection path of load_white_model."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hyperdrive.calibration.models import load_white_model, train_white_model, upgrade_white_model
from hyperdrive.calibration.models.fileformat import FORMAT, array_checksum
from hyperdrive.errors import ModelFileError
from test_calibration_support import make_campaign


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("ff")
    c = make_campaign(root / "c.zarr", n_samples=24)
    model = train_white_model(c, "lowrank", show_progress=False)
    return model.save(root / "m.npz"), model


def _rewrite(src: Path, dst: Path, *, meta_edit=None, array_edit=None, reseal: bool = False) -> Path:
    """Copy a model file with edits; ``reseal`` recomputes the checksum (a valid file with that content)."""
    with np.load(src, allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    meta = json.loads(bytes(members["metadata"]).decode())
    if meta_edit:
        meta_edit(meta)
    if array_edit:
        array_edit(members)
    members["metadata"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)
    if reseal:
        del members["checksum"]
        members["checksum"] = np.frombuffer(array_checksum(members).encode(), dtype=np.uint8)
    with open(dst, "wb") as fh:
        np.savez(fh, **members)
    return dst


def _leaves(node, path=()):
    """Paths to every scalar in a JSON tree (lists: their first and last element)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(node, list):
        for i in sorted({0, len(node) - 1}) if node else ():
            yield from _leaves(node[i], (*path, i))
    else:
        yield path


def _tampered(value):
    if isinstance(value, bool):
        return not value
    if isinstance(value, int | float):
        return value + 1
    if isinstance(value, str):
        return value + "x"
    return 0  # None


def test_round_trip(saved) -> None:
    path, model = saved
    back = load_white_model(path)
    assert type(back) is type(model)
    for k, v in model.to_arrays().items():
        np.testing.assert_array_equal(back.to_arrays()[k], v)
    np.testing.assert_array_equal(back.preprocessing.camera_dark_norm, model.preprocessing.camera_dark_norm)
    assert back.preprocessing.mapping_index.tolist() == model.preprocessing.mapping_index.tolist()
    assert back.config["split"]["test"] == model.config["split"]["test"]
    assert back.metrics["rank"] == model.metrics["rank"]
    spec = np.full(back.preprocessing.n_pixels, 30000.0)
    np.testing.assert_array_equal(back.predict(spec, 0.5), model.predict(spec, 0.5))
    with zipfile.ZipFile(path) as z:  # no pickles inside
        assert all(name.endswith(".npy") for name in z.namelist())


def test_missing_and_not_npz(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no such model file"):
        load_white_model(tmp_path / "nope.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ModelFileError, match="not an npz archive"):
        load_white_model(tmp_path / "text.npz")


def test_truncated(saved, tmp_path: Path) -> None:
    data = saved[0].read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match=r"cut\.npz: (not a hyperdrive model file|corrupt or truncated)"):
        load_white_model(tmp_path / "cut.npz")


def test_corrupt_member(saved, tmp_path: Path) -> None:
    data = bytearray(saved[0].read_bytes())
    with zipfile.ZipFile(saved[0]) as z:
        info = z.getinfo("param__stacked.npy")
    data[info.header_offset + 200] ^= 0xFF  # inside the stored member: zip CRC fails
    (tmp_path / "bad.npz").write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=r"corrupt|checksum"):
        load_white_model(tmp_path / "bad.npz")


def test_foreign_npz(tmp_path: Path) -> None:
    with open(tmp_path / "foreign.npz", "wb") as fh:
        np.savez(fh, a=np.arange(3))
    with pytest.raises(ModelFileError, match="not a hyperdrive model file"):
        load_white_model(tmp_path / "foreign.npz")
    blob = np.frombuffer(json.dumps({"format": "other"}).encode(), dtype=np.uint8)
    with open(tmp_path / "other.npz", "wb") as fh:
        np.savez(fh, metadata=blob)
    with pytest.raises(ModelFileError, match="format 'other'"):
        load_white_model(tmp_path / "other.npz")


def test_wrong_version(saved, tmp_path: Path) -> None:
    dst = _rewrite(saved[0], tmp_path / "v.npz", meta_edit=lambda m: m.update(format_version=99))
    with pytest.raises(ModelFileError, match="version 99 is not supported"):
        load_white_model(dst)


def test_checksum_mismatch(saved, tmp_path: Path) -> None:
    def edit(members: dict) -> None:
        members["param__coef_bias"] = members["param__coef_bias"] + 1

    dst = _rewrite(saved[0], tmp_path / "sum.npz", array_edit=edit)
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        load_white_model(dst)


def test_unknown_kind_and_inconsistent_contents(saved, tmp_path: Path) -> None:
    dst = _rewrite(saved[0], tmp_path / "kind.npz", meta_edit=lambda m: m.update(kind="svm"), reseal=True)
    with pytest.raises(ModelFileError, match="kind 'svm'"):
        load_white_model(dst)

    def drop(members: dict) -> None:
        del members["param__coef_bias"]

    def fix_meta(m: dict) -> None:
        m["arrays"] = [a for a in m["arrays"] if a != "param__coef_bias"]

    dst = _rewrite(saved[0], tmp_path / "drop.npz", meta_edit=fix_meta, array_edit=drop, reseal=True)
    with pytest.raises(ModelFileError, match="inconsistent model contents"):
        load_white_model(dst)
    assert FORMAT == "hyperdrive-white-model"


def test_every_metadata_field_is_under_the_checksum(saved, tmp_path: Path) -> None:
    """Saturation counts, base times, mapping_index, config, metrics...: any edit is refused."""
    with np.load(saved[0]) as npz:
        meta = json.loads(bytes(npz["metadata"]).decode())
    paths = list(_leaves(meta))
    assert ("preprocessing", "mapping_index", 0) in paths
    assert ("preprocessing", "camera_saturation_count") in paths
    assert ("preprocessing", "spectrometer_base_integration_time_ms") in paths
    for path in paths:

        def edit(m: dict, path=path) -> None:
            node = m
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = _tampered(node[path[-1]])

        dst = _rewrite(saved[0], tmp_path / "t.npz", meta_edit=edit)
        expected = {"format": "not a hyperdrive model file", "format_version": "not supported"}.get(
            path[0], "checksum mismatch: the file .its metadata or parameters. was modified.*re-copy it"
        )
        with pytest.raises(ModelFileError, match=r"t\.npz: .*" + expected):
            load_white_model(dst)
    # bytes only (the same JSON, other whitespace) and a stripped checksum member
    with np.load(saved[0]) as npz:
        members = {k: npz[k] for k in npz.files}
    members["metadata"] = np.frombuffer(json.dumps(meta, sort_keys=True, indent=1).encode(), dtype=np.uint8)
    with open(tmp_path / "ws.npz", "wb") as fh:
        np.savez(fh, **members)
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        load_white_model(tmp_path / "ws.npz")
    del members["checksum"]
    with open(tmp_path / "nosum.npz", "wb") as fh:
        np.savez(fh, **members)
    with pytest.raises(ModelFileError, match="no 'checksum' member"):
        load_white_model(tmp_path / "nosum.npz")


def test_an_untampered_rewrite_loads(saved, tmp_path: Path) -> None:
    # the byte-identical metadata and members: the checksum check does not refuse good files
    dst = _rewrite(saved[0], tmp_path / "same.npz")
    spec = np.full(saved[1].preprocessing.n_pixels, 30000.0)
    np.testing.assert_array_equal(load_white_model(dst).predict(spec, 0.5), saved[1].predict(spec, 0.5))


def test_format_1_files_are_refused_and_upgraded(saved, tmp_path: Path) -> None:
    with np.load(saved[0]) as npz:
        members = {k: npz[k] for k in npz.files if k != "checksum"}
    meta = json.loads(bytes(members["metadata"]).decode())
    arrays = {k: v for k, v in members.items() if k != "metadata"}
    meta.update(format_version=1, sha256=array_checksum(arrays))  # the format-1 layout
    members["metadata"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)
    old = tmp_path / "old.npz"
    with open(old, "wb") as fh:
        np.savez(fh, **members)
    with pytest.raises(ModelFileError, match=r"old\.npz: written by an older hyperdrive .*upgrade_white_model"):
        load_white_model(old)
    new = upgrade_white_model(old, tmp_path / "new.npz")
    spec = np.full(saved[1].preprocessing.n_pixels, 30000.0)
    np.testing.assert_array_equal(load_white_model(new).predict(spec, 0.5), saved[1].predict(spec, 0.5))
    assert upgrade_white_model(old) == old  # in place
    assert load_white_model(old).kind == saved[1].kind
    # a format-1 file whose parameters changed is still refused by its own checksum
    arrays["param__coef_bias"] = arrays["param__coef_bias"] + 1
    with open(tmp_path / "old2.npz", "wb") as fh:
        np.savez(fh, metadata=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8), **arrays)
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        upgrade_white_model(tmp_path / "old2.npz")


def _patch_central(src: Path, dst: Path, offset: int, value: bytes) -> Path:
    """Copy ``src`` with bytes at ``offset`` of every central-directory record replaced."""
    raw = bytearray(src.read_bytes())
    i = raw.find(b"PK\x01\x02")
    while i >= 0:
        raw[i + offset : i + offset + len(value)] = value
        i = raw.find(b"PK\x01\x02", i + 4)
    dst.write_bytes(bytes(raw))
    return dst


@pytest.mark.parametrize(
    ("offset", "value"),
    [(10, b"\x63\x00"), (6, b"\xad\x00")],  # fuzz findings: compression method 99, "zip file version 17.3"
)
def test_unsupported_zip_features_are_a_model_file_error(saved, tmp_path: Path, offset: int, value: bytes) -> None:
    bad = _patch_central(saved[0], tmp_path / "bad.npz", offset, value)
    with pytest.raises(
        ModelFileError, match=r"bad\.npz: (cannot open entry .metadata.|corrupt or truncated model file)"
    ):
        load_white_model(bad)


def test_declared_sizes_are_checked_before_inflating(saved, tmp_path: Path, monkeypatch) -> None:
    from hyperdrive.calibration.models import fileformat

    monkeypatch.setattr(fileformat, "MAX_MODEL_BYTES", 1000)  # below this small file's uncompressed size
    with pytest.raises(ModelFileError, match=r"declare \d+ bytes uncompressed, more than a model file may hold"):
        load_white_model(saved[0])


def test_a_member_that_is_not_an_array_is_refused(saved, tmp_path: Path) -> None:
    bad = tmp_path / "extra.npz"
    bad.write_bytes(saved[0].read_bytes())
    with zipfile.ZipFile(bad, "a") as z:
        z.writestr("notes.txt", "hello")
    with pytest.raises(ModelFileError, match=r"member 'notes\.txt' is not an array"):
        load_white_model(bad)
