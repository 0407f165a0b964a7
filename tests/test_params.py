"""Appendix coefficients (30)-(38) against values computed by hand from Table I."""
import dataclasses

import pytest

from fishocp.model.params import TABLE_I, FishParams


def test_coefficients_by_hand():
    k = TABLE_I.coefficients
    # hand computation, Table I: rho = 1000, S_A = 0.011, C_D = 2.44, C_L = 3.41, m* = 4.42,
    # l1 = 0.07, l2 = 0.05, J = 0.0005, K_D = 0.00065, m_b = 0.3, added mass 10 %
    expected = dict(c1=13.42, c2=18.755, c3=0.005525, c4=1.3, c5=0.7735, c6=0.36833333333333335,
                    m1=0.33, m2=0.33, J=0.0005)
    for name, value in expected.items():
        assert getattr(k, name) == pytest.approx(value, rel=1e-12), name


def test_separate_added_masses_make_munk_term():
    k = FishParams(added_mass_ratio_x=0.2, added_mass_ratio_y=0.5).coefficients
    assert (k.m1, k.m2) == pytest.approx((0.36, 0.45), rel=1e-12)


def test_every_field_documents_symbol_and_unit():
    for f in dataclasses.fields(FishParams):
        assert f.metadata["symbol"] and f.metadata["unit"], f.name


@pytest.mark.parametrize("kw", [dict(m_b=0.0), dict(rho=-1.0), dict(l2=float("nan"))])
def test_bad_values_rejected(kw):
    with pytest.raises(ValueError):
        FishParams(**kw)
