"""The package's lazy top-level API: every exported name resolves, unknown names raise."""

from __future__ import annotations

import pytest

import hyperdrive


def test_every_public_name_resolves() -> None:
    for name in hyperdrive.__all__:
        assert getattr(hyperdrive, name) is not None, name
    assert set(dir(hyperdrive)) == set(hyperdrive.__all__)


def test_unknown_name_raises_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'not_a_function'"):
        _ = hyperdrive.not_a_function  # type: ignore[attr-defined]
