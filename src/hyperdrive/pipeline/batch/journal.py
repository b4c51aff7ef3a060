"""The append-only journal beside ``manifest.json``: one line per frame record since the last checkpoint.

Rewriting the whole manifest after every frame made ``hyperdrive calibrate`` quadratic in the
number of frames. Instead the manifest is written in full at checkpoints (the start of a run, when
the journal has grown as long as the manifest, the end of the run) and each frame record in between
is appended to ``manifest.journal`` as one JSON line (the file closed after each), so a SIGKILL at any point loses at
most the frame being written (it is redone), as before.

The journal's first line names the exact manifest it continues: the SHA-256 of the bytes of
``manifest.json`` and the run's configuration hash. A journal whose header does not match the
manifest beside it (an older checkpoint, another configuration, a hand-edited manifest) is ignored
whole; a line cut short by a kill, or one that is not a frame record, is skipped and reported. The
records it holds are merged into the manifest's frames *before* the manifest's validation
(:func:`~hyperdrive.pipeline.batch.manifest.record_problem`), so a journal record is trusted no
more than a manifest record.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from hyperdrive._util import atomic_path, naming_disk_full

__all__ = ["JOURNAL_NAME", "JOURNAL_VERSION", "Journal", "merge_journal"]

JOURNAL_NAME = "manifest.journal"
JOURNAL_VERSION = 1


def _header(manifest_bytes: bytes, config_hash: str) -> dict[str, Any]:
    return {
        "journal": JOURNAL_VERSION,
        "manifest_sha256": hashlib.sha256(manifest_bytes).hexdigest(),
        "config_hash": config_hash,
    }


def _line(frame: str, camera: str, timestamp_ns: int | None, entry: dict[str, Any]) -> str:
    record = {"frame": frame, "camera": camera, "timestamp_ns": timestamp_ns, "entry": entry}
    return json.dumps(record, sort_keys=True, separators=(",", ":")) + "\n"


def merge_journal(
    path: Path, manifest_bytes: bytes, config_hash: str, frames: Any, problems: list[str]
) -> tuple[Any, int]:
    """``frames`` (a manifest's, as parsed) with the records of the journal at ``path`` laid over them.

    Parameters
    ----------
    path : Path
        ``<out>/manifest.journal`` (absent: ``frames`` unchanged).
    manifest_bytes : bytes
        The content of the ``manifest.json`` the frames come from.
    config_hash : str
        This run's configuration hash.
    frames : object
        The manifest's ``frames`` value; returned unchanged when it is not an object (the
        manifest's validation reports it).
    problems : list of str
        Lines of the journal that were skipped are appended here.

    Returns
    -------
    (object, int)
        The merged frames and the number of journal records merged.
    """
    if not path.is_file() or not isinstance(frames, dict):
        return frames, 0
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        problems.append(f"{path}: unreadable ({type(exc).__name__}); its frames are redone")
        return frames, 0
    lines = text.split("\n")
    try:
        header = json.loads(lines[0])
    except (ValueError, RecursionError):
        header = None
    if header != _header(manifest_bytes, config_hash):
        return frames, 0  # it continues another checkpoint or configuration: its records are not this run's
    merged = dict(frames)
    count = 0
    body, last = lines[1:-1], lines[-1]
    if last:  # no newline at the end: the write was cut short
        problems.append(f"{path}: its last line is incomplete (an interrupted write); that frame is redone")
    for number, line in enumerate(body, start=2):
        try:
            rec = json.loads(line)
        except (ValueError, RecursionError):
            rec = None
        if not (
            isinstance(rec, dict)
            and isinstance(rec.get("frame"), str)
            and isinstance(rec.get("camera"), str)
            and "entry" in rec
        ):
            problems.append(f"{path}: line {number} is not a frame record; skipped")
            continue
        frame, camera = rec["frame"], rec["camera"]
        slot = merged.get(frame)
        cameras = dict(slot["cameras"]) if isinstance(slot, dict) and isinstance(slot.get("cameras"), dict) else {}
        cameras[camera] = rec["entry"]
        merged[frame] = {"timestamp_ns": rec.get("timestamp_ns"), "cameras": cameras}
        count += 1
    return merged, count


class Journal:
    """Writes ``manifest.json`` checkpoints and appends frame records to the journal beside it.

    Parameters
    ----------
    manifest_path : Path
        ``<out>/manifest.json``.
    config_hash : str
        The run's configuration hash (in the journal header).
    """

    def __init__(self, manifest_path: Path, config_hash: str) -> None:
        self.manifest_path = manifest_path
        self.path = manifest_path.with_name(JOURNAL_NAME)
        self.config_hash = config_hash
        self.lines = 0
        self._open = False

    def checkpoint(self, text: str, *, keep_journal: bool = True) -> None:
        """Write ``text`` as the manifest (atomically), then start an empty journal after it (or remove it)."""
        data = text.encode("utf-8")
        with atomic_path(self.manifest_path, suffix=".json") as tmp:
            tmp.write_bytes(data)
        # a kill from here on leaves the old journal, whose header names the old manifest: it is ignored
        if keep_journal:
            with atomic_path(self.path, suffix=".journal") as tmp:
                tmp.write_text(json.dumps(_header(data, self.config_hash), sort_keys=True) + "\n", encoding="utf-8")
        else:
            self.path.unlink(missing_ok=True)
        self.lines = 0
        self._open = keep_journal

    def append(self, records: list[tuple[str, str, int | None, dict[str, Any]]]) -> None:
        """Append frame records and flush them to the OS (they survive a kill of this process)."""
        if not self._open:
            raise RuntimeError("Journal.append before the first checkpoint")
        # opened per call (~20 µs): no file handle outlives a call, whatever stops the run
        with naming_disk_full(self.path), open(self.path, "a", encoding="utf-8") as fh:
            fh.write("".join(_line(*rec) for rec in records))
        self.lines += len(records)
