import pytest

from switch_casadi.validation import fig6a, fig6b, table2


def test_fig6_uniform_exact_tapered_within_paper_claim(params):
    for step in (fig6a, fig6b):
        checks, _ = step(params, 10)
        for c in checks:
            assert c.passed, c
        uniform = [c.error for c in checks if "_uniform_" in c.name]
        tapered = [c.error for c in checks if "_tapered_" in c.name]
        assert max(uniform) < 1e-6 and 0.05 < max(tapered) < 1.0   # taper softens the toe by ~0.26 %


def test_table2_within_10_percent_and_stiffness_8_6_n_per_mm(params):
    checks, rows = table2(params)
    assert all(c.passed for c in checks)
    d, force = rows[0][0], rows[0][1]
    assert force / d == pytest.approx(8.58, rel=0.01)   # N/mm, vs 8.0 experimental (docs/model.md: 8.0-8.2)
