"""Equation numbers cited in the code and the README are the ones the paper prints (reflectance is (11))."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT.parent / "shared" / "reference" / "field_calibration_paper.tex"
#: numbered equations the paper prints
N_EQUATIONS = 17
_CITE = re.compile(r"\b[Ee]qs?\.\s*\(?(\d+(?:\s*(?:–|-|,|/)\s*\d+)*)")


def _printed_numbers(tex: str) -> dict[str, int]:
    """``label → number`` as LaTeX prints them: one per equation/multline, one per align/gather line."""
    numbers: dict[str, int] = {}
    n = 0
    for env, body in re.findall(r"\\begin\{(equation|multline|align|gather)\}(.*?)\\end\{\1\}", tex, re.S):
        rows = body.split("\\\\") if env in ("align", "gather") else [body]
        for row in rows:
            if "\\nonumber" in row:
                continue
            n += 1
            for label in re.findall(r"\\label\{([^}]+)\}", row):
                numbers[label] = n
    return numbers


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's source (shared/reference) is not beside this checkout")
def test_the_paper_prints_the_numbers_the_code_cites() -> None:
    numbers = _printed_numbers(PAPER.read_text())
    assert max(numbers.values()) == N_EQUATIONS
    assert numbers["eqn:standard_reflectance"] == 1
    assert numbers["eq:closest_wave_3"] == 5
    assert numbers["eq:spec_hsi_joint_calibration"] == 11
    assert numbers["eq:ndvi"] == 15
    assert numbers["eq:smc"] == N_EQUATIONS


def _cited(text: str) -> list[int]:
    out = []
    for group in _CITE.findall(text):
        out += [int(v) for v in re.findall(r"\d+", group)]
    return out


@pytest.mark.parametrize("path", [*sorted((ROOT / "src").rglob("*.py")), ROOT / "README.md"], ids=lambda p: p.name)
def test_cited_equations_exist_in_the_paper(path: Path) -> None:
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    beyond = [n for n in _cited(path.read_text()) if not 1 <= n <= N_EQUATIONS]
    assert not beyond, f"{path}: cites eq. {beyond}; the paper numbers its equations 1–{N_EQUATIONS}"


def test_the_reflectance_equation_is_cited_as_11() -> None:
    text = (ROOT / "src" / "hyperdrive" / "calibration" / "reflectance.py").read_text()
    assert "eq. 11" in text
