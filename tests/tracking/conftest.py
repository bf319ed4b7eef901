"""The tracking tests run with ``TypedOnce.CHECK`` on: every per-dwell compiled call of the
tracker (``core.tracking.typed_once``) is typed as numba's dispatcher would type it and must
have its first call's types, so a tracker argument that changed type between dwells fails here
instead of being read as the first call's type."""
import pytest

from core.tracking import coupled
from core.tracking.typed_once import TypedOnce


@pytest.fixture(autouse=True)
def _typed_once_checked(monkeypatch):
    monkeypatch.setattr(TypedOnce, "CHECK", True)


@pytest.fixture
def coupled_estimators(monkeypatch):
    """The ``CoupledEstimator`` instances built while the test runs, in order (to read their
    state, restarts and re-processings after ``api.run``)."""
    made = []
    orig = coupled.CoupledEstimator.__init__

    def init(self, *a, **k):
        orig(self, *a, **k)
        made.append(self)

    monkeypatch.setattr(coupled.CoupledEstimator, "__init__", init)
    return made
