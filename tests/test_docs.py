"""The documentation: doctests of the package, the README front page, py.typed and the single version.

The site itself (``mkdocs build --strict``) is built by ``.ci/run``; these checks are fast and need no
documentation tooling.
"""

from __future__ import annotations

import doctest
import importlib
import importlib.metadata
import re
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "hyperdrive"
README = ROOT / "README.md"
DIST = "hyperdrive-hsi"

#: third-party modules that only optional extras install; a module that needs a missing one is skipped
OPTIONAL_IMPORTS = {"torch", "numba", "llvmlite", "dask", "distributed", "pvlib", "matplotlib", "prosail"}


def _modules_with_examples() -> list[str]:
    """Dotted names of the package modules whose source holds a ``>>>`` prompt (doctest finds no other)."""
    names = []
    for path in sorted(SRC.rglob("*.py")):
        if ">>>" in path.read_text(encoding="utf-8"):
            parts = path.relative_to(SRC.parent).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


DOCTEST_MODULES = _modules_with_examples()


def test_some_modules_have_examples() -> None:
    assert len(DOCTEST_MODULES) >= 20, DOCTEST_MODULES


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_doctests(name: str) -> None:
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] in OPTIONAL_IMPORTS:
            pytest.skip(f"{name} needs {exc.name}, an optional extra")
        raise
    if name.startswith("hyperdrive.simulation"):  # the examples simulate: sunlight from pvlib
        from conftest import missing_extra_reason

        reason = missing_extra_reason("sim")
        if reason is not None:
            pytest.skip(reason)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    failures: list[str] = []
    for test in finder.find(module, name):  # the module's own objects only (doctest's default)
        runner.run(test, out=failures.append)
    assert runner.failures == 0, "".join(failures)


# --- README: a front page of at most 200 lines whose links into the site exist -----------------------------

_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _readme_links() -> list[str]:
    return _LINK.findall(README.read_text(encoding="utf-8"))


def test_readme_is_short() -> None:
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= 200, f"README.md has {n} lines; move the detail into docs/ (limit 200)"


def test_readme_links_into_docs_exist() -> None:
    links = [link for link in _readme_links() if not re.match(r"[a-z]+:", link) and not link.startswith("#")]
    docs_links = [link for link in links if link.split("#")[0].startswith("docs/")]
    assert len(docs_links) >= 5, f"the README links into the site: {links}"
    missing = [link for link in links if not (ROOT / link.split("#")[0]).exists()]
    assert not missing, f"README links to missing files: {missing}"


def _ci_test_command() -> str:
    """The line of ``.ci/run`` under its ``# --- the README's test command ---`` marker."""
    lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    marker = lines.index("# --- the README's test command ---")
    return lines[marker + 1].strip()


def _bash_blocks(text: str) -> list[str]:
    return re.findall(r"^```bash\n(.*?)^```", text, re.M | re.S)


def test_readme_paths_exist() -> None:
    """Every repository path the README names in backticks (``tests/…``, ``.ci/run``, ``docs/…``) exists."""
    text = README.read_text(encoding="utf-8")
    paths = set(re.findall(r"(?<![\w/.])((?:tests|docs|src|benchmarks|\.ci)/[\w./-]+)", text))
    assert paths, "the README names no repository paths"
    missing = sorted(p for p in paths if not (ROOT / p.rstrip(".")).exists())
    assert not missing, f"README names missing paths: {missing}"


def test_readme_setup_commands() -> None:
    """Exactly two set-up commands: one installs and runs the demo, one is CI's test command verbatim."""
    text = README.read_text(encoding="utf-8")
    setup = text.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    commands = [line for block in _bash_blocks(setup) for line in block.splitlines() if line.strip()]
    assert len(commands) == 2, commands
    demo, tests = commands
    assert demo.startswith("pip install "), demo
    assert "&& hyperdrive demo " in demo, demo
    ci = _ci_test_command()
    assert ci.startswith("pip install "), ci
    assert "pytest" in ci, ci
    assert tests == ci, f"README test command {tests!r} differs from .ci/run's {ci!r}"


def test_readme_heldout_numbers_match_the_docs() -> None:
    """Every number of the README's held-out table is the one in the accuracy page (so an update moves both)."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Accuracy on days the models never saw", 1)[1].split("\n## ", 1)[0]
    rows = {
        m.group(1): re.findall(r"\d+\.\d+", m.group(2)) for m in re.finditer(r"^\| (VNIR|SWIR) \|(.*)$", section, re.M)
    }
    assert set(rows) == {"VNIR", "SWIR"}, rows
    assert all(len(v) == 10 for v in rows.values()), rows  # 3 models, the same without IMU, 3 baselines, oracle
    page = (ROOT / "docs" / "explanation" / "accuracy.md").read_text(encoding="utf-8")
    tables = {cam: page.split(f"| {cam} | all days", 1)[1].split("\n\n", 1)[0] for cam in rows}
    for cam, values in rows.items():
        page_values = re.findall(r"^\| [^|]+ \| \**(\d+\.\d+)", tables[cam], re.M)
        assert values == page_values, f"{cam}: README {values} vs docs/explanation/accuracy.md {page_values}"


def test_readme_command_table_lists_every_command() -> None:
    """Every command of the CLI appears in the README's command table, and nothing else does."""
    sys.path.insert(0, str(ROOT / "docs" / "hooks"))
    try:
        import cli_reference
    finally:
        sys.path.remove(str(ROOT / "docs" / "hooks"))
    rendered = cli_reference.render_cli_reference()
    commands = set(re.findall(r"^#+ `hyperdrive ([a-z -]+)`$", rendered, re.M))
    leaves = {c for c in commands if not any(other.startswith(c + " ") for other in commands)}
    table = set(re.findall(r"^\| `hyperdrive ([a-z -]+)`", README.read_text(encoding="utf-8"), re.M))
    assert leaves, rendered[:500]
    assert table == leaves, f"README table: missing {sorted(leaves - table)}, unknown {sorted(table - leaves)}"


def test_cli_commands_are_registered_at_import() -> None:
    """A fresh interpreter that only imports ``hyperdrive.cli`` sees every command (what doc tools read)."""
    import os
    import subprocess

    code = (
        "import typer, hyperdrive.cli as c; g = typer.main.get_command(c.app); "
        "print(' '.join(sorted(g.list_commands(None))))"
    )
    env = {**os.environ, "PYTHONPATH": str(SRC.parent)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    table = set(re.findall(r"^\| `hyperdrive ([a-z-]+)", README.read_text(encoding="utf-8"), re.M))
    assert set(out.split()) == table, (out, table)


# --- packaging: py.typed ships, the version lives in one place ---------------------------------------------


def test_version_has_one_source() -> None:
    import hyperdrive

    assert re.fullmatch(r"\d+\.\d+\.\d+([.-]?\w+)*", hyperdrive.__version__), hyperdrive.__version__
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"], "the version is read from src/hyperdrive/__init__.py only"
    assert "version" in project["project"]["dynamic"]
    assert project["tool"]["hatch"]["version"]["path"] == "src/hyperdrive/__init__.py"
    literals = re.findall(r"^__version__\s*=", (SRC / "__init__.py").read_text(encoding="utf-8"), re.M)
    assert len(literals) == 1


def test_py_typed_is_in_the_package() -> None:
    assert (SRC / "py.typed").is_file()


def test_wheel_ships_py_typed_and_the_version(tmp_path: Path) -> None:
    """Build the wheel with the project's backend (or read the installed one) and look inside."""
    import hyperdrive

    try:
        from hatchling.build import build_wheel
    except ImportError:
        build_wheel = None
    if build_wheel is not None:
        import os

        cwd = os.getcwd()
        os.chdir(ROOT)
        try:
            wheel = tmp_path / build_wheel(str(tmp_path))
        finally:
            os.chdir(cwd)
        with zipfile.ZipFile(wheel) as zf:
            names = zf.namelist()
            metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
            version = re.search(r"^Version: (.+)$", zf.read(metadata).decode(), re.M)
        assert "hyperdrive/py.typed" in names
        assert version is not None
        assert version.group(1).strip() == hyperdrive.__version__
        return
    try:
        files = importlib.metadata.files(DIST) or []
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("neither hatchling nor an installed hyperdrive-hsi to inspect")
    paths = {str(f) for f in files}
    if "hyperdrive/__init__.py" not in paths:
        pytest.skip("hyperdrive-hsi is installed in editable mode and hatchling is absent")
    installed_init = Path(str(importlib.metadata.distribution(DIST).locate_file("hyperdrive/__init__.py")))
    if installed_init.resolve() != Path(hyperdrive.__file__).resolve():
        pytest.skip("the installed hyperdrive-hsi is not the tree under test")
    assert "hyperdrive/py.typed" in paths
    assert importlib.metadata.version(DIST) == hyperdrive.__version__
