"""The symbolic Lie-derivative checks of test_laws_lie, run against the compiled engine.

test_laws_lie compares the numpy laws with Lie derivatives of an independently written model. Here
its ``make_law`` is swapped for one returning :class:`~ftquad_control.compiled.api.CompiledLaw`
wrappers, and the same tests run again, so the compiled kernels face the independent reference too
(not only the numpy code they were written from).
"""

from __future__ import annotations

import pytest
from ftquad_control.compiled import numba_available

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba is not installed (compiled engine)")

lie = pytest.importorskip("test_laws_lie")


@pytest.fixture
def compiled_laws(monkeypatch):
    from ftquad_control.compiled.api import CompiledLaw

    reference = lie.make_law
    monkeypatch.setattr(lie, "make_law", lambda law, path_name: CompiledLaw(reference(law, path_name)))
    lie.comparison.cache_clear()  # cached linearizations of the numpy laws
    yield
    lie.comparison.cache_clear()


@pytest.mark.parametrize("law", lie.LAWS)
@pytest.mark.parametrize("path_name", lie.PATHS)
def test_xi_eta_drift_decoupling(compiled_laws, path_name, law):
    lie.test_xi_eta_drift_decoupling(path_name, law)


@pytest.mark.parametrize("path_name", lie.PATHS)
def test_nominal_yaw_row(compiled_laws, path_name):
    lie.test_nominal_yaw_row(path_name)


@pytest.mark.parametrize("law", ("M2", "nominal"))
@pytest.mark.parametrize("path_name", lie.PATHS)
def test_det_matches_fact5(compiled_laws, path_name, law):
    lie.test_det_matches_fact5(path_name, law)


@pytest.mark.parametrize("path_name", ("paper_curve", "helix"))
def test_internal_coordinates_m2(compiled_laws, path_name):
    lie.test_internal_coordinates_m2(path_name)


def test_input_order_matches_model(compiled_laws):
    for law in lie.LAWS:
        lie.test_input_order_matches_model(law)
