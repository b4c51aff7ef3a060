"""Seeded fuzzing of every file reader (the fast CI run of ``benchmarks/fuzz_readers.py``).

Each reader gets :data:`INPUTS_PER_READER` mutated inputs built from a small seed written in code
(bit flips, truncation, insertions, edited header numbers and JSON values, huge declared sizes,
NaN/inf, FIFOs and symlinks). An input passes when the reader returns or raises one of its
documented :class:`~hyperdrive.errors.HyperdriveError` subclasses, inside the per-input time
limit and under the reader's stated memory bound (``Reader.memory_bound``, tracemalloc). The same seed gives the same
inputs. The long run (docs/explanation/reliability.md):
``python benchmarks/fuzz_readers.py --per-reader 10000 --reader all --chunk 250 --jsonl run.jsonl``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fuzz_harness

fz = fuzz_harness.load()

#: mutated inputs per reader in CI (9 readers → 324 inputs)
INPUTS_PER_READER = 36
#: per-input limit: a reader that needs longer is treated as hung (normal inputs take < 0.5 s) [s]
PER_INPUT_TIMEOUT_S = 30.0
SEED = 20261219


@pytest.mark.parametrize("reader", sorted(fz.READERS))
def test_reader_survives_mutated_inputs(reader: str, tmp_path: Path) -> None:
    outcomes = fz.fuzz([reader], INPUTS_PER_READER, seed=SEED, timeout_s=PER_INPUT_TIMEOUT_S, workdir=tmp_path)
    summary = fz.Summary.of(outcomes)
    print(summary.table())
    assert len(outcomes) == INPUTS_PER_READER
    assert not summary.failures, "\n".join(f"[{o.status}] {o.mutation}: {o.detail}" for o in summary.failures)
    # the campaign must exercise both paths: some inputs accepted, some refused
    assert summary.counts[reader]["refused"] > 0


def test_mutations_are_deterministic(tmp_path: Path) -> None:
    seeds = []
    for run in ("a", "b"):
        d = tmp_path / run
        d.mkdir()
        path = fz._seed_npz(d, np.random.default_rng([1, 2]))
        desc = fz.mutate(path, "npz", np.random.default_rng(7))
        seeds.append((desc, path.read_bytes() if path.is_file() else b""))
    assert seeds[0] == seeds[1]


def test_harness_detects_undocumented_errors_hangs_and_memory(tmp_path: Path) -> None:
    """The harness itself must be able to fail: each kind of finding is reported as such."""
    from hyperdrive.io.errors import CubeFileError

    def raises(path: Path) -> None:
        raise KeyError("raw")

    def hangs(path: Path) -> None:
        import time

        time.sleep(60)

    def hogs(path: Path) -> None:
        # 4× the bound of an empty input: far above what a forked worker's page accounting can hide
        np.ones(4 * fz.MEMORY_FLOOR // 8)

    p = tmp_path / "x"
    p.write_bytes(b"")
    statuses = [
        fz.run_one(fz.Reader("t", fz._seed_npz, fn, (CubeFileError,)), p, "m", timeout).status
        for fn, timeout in ((raises, 30.0), (hangs, 1.0), (hogs, 30.0))
    ]
    assert statuses == ["undocumented", "hang", "memory"]


def test_chunked_long_run_appends_each_chunk_and_summarizes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--chunk`` gives the same inputs as one run (per-input seeds) and ``--summarize`` reports the file."""
    log = tmp_path / "run.jsonl"
    assert fz.main(["--per-reader", "4", "--chunk", "2", "--reader", "raw", "--jsonl", str(log), "--seed", "3"]) == 0
    rows = [line for line in log.read_text().splitlines() if line]
    assert [row.split('"mutation": "', 1)[1].split(" ", 1)[0] for row in rows] == ["#0", "#1", "#2", "#3"]
    whole = fz.fuzz(["raw"], 4, seed=3, workdir=tmp_path)
    assert [o.mutation for o in whole] == [fz._read_jsonl([log])[i].mutation for i in range(4)]
    capsys.readouterr()
    assert fz.main(["--summarize", str(log), str(log)]) == 0  # a repeated input counts once
    assert "4 inputs from" in capsys.readouterr().out
