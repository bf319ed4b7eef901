"""The tracking tests run with ``TypedOnce.CHECK`` on: every per-dwell compiled call of the
tracker (``core.tracking.typed_once``) is typed as numba's dispatcher would type it and must
have its first call's types, so a tracker argument that changed type between dwells fails here
instead of being read as the first call's type."""
import pytest

from core.tracking.typed_once import TypedOnce


@pytest.fixture(autouse=True)
def _typed_once_checked(monkeypatch):
    monkeypatch.setattr(TypedOnce, "CHECK", True)
