"""The CLI turns user errors into one line on stderr and exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from hyperdrive.cli import EXIT_USER_ERROR, run


def test_help_lists_commands(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["--help"]) == 0
    out = capsys.readouterr().out
    assert "simulate" in out


def test_unknown_command_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = run(["no-such-command"])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_library_error_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import typer

    from hyperdrive.cli import app
    from hyperdrive.errors import CampaignError

    @app.command("raise-for-test", hidden=True)
    def _raise() -> None:
        raise CampaignError(f"{tmp_path}/x.zarr: missing variable 'time'")

    try:
        code = run(["raise-for-test"])
    finally:
        app.registered_commands = [c for c in app.registered_commands if c.name != "raise-for-test"]
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    assert err.strip() == f"hyperdrive: error: {tmp_path}/x.zarr: missing variable 'time'"
    assert isinstance(app, typer.Typer)
