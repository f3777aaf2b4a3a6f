"""Lemma 1: closed form (hyp2f1) against direct quadrature; the measured time in simulation."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from scipy import integrate  # noqa: E402

from quadftc_sitl.analysis import lemma1  # noqa: E402
from quadftc_sitl.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

CASES = [  # (k1, k2, alpha, p/l, e0)
    (1.0, 0.2, 2.0, 1.5, 0.1),
    (2.0, 1.0, 3.0, 1.2, 0.5),
    (0.5, 0.1, 1.8, 1.7, 1.0),
    (0.0, 0.3, 2.0, 1.5, 0.01),
    (10.0, 0.5, 2.5, 31 / 21, 0.13),
    (0.1, 5.0, 4.0, 1.9, 2.0),
    (1.0, 0.5, 2.0, 1.5, 1e-6),
]


@pytest.mark.parametrize("k1,k2,alpha,r,e0", CASES)
def test_closed_form_matches_quadrature(k1, k2, alpha, r, e0):
    t_cf = lemma1.reaching_time(e0, k1, k2, alpha, r)
    t_q = lemma1.reaching_time_quad(e0, k1, k2, alpha, r)
    assert t_cf == pytest.approx(t_q, rel=1e-8)
    # and an independent plain quad of the integrand as docs/derivations.md, "Lemma 1", writes it
    plain, _ = integrate.quad(lambda e: (e + k1 * e ** alpha) ** (-1 / r), 0, e0, limit=200)
    assert t_cf == pytest.approx(k2 ** (1 / r) * plain, rel=1e-5)
    assert lemma1.reaching_time(-e0, k1, k2, alpha, r) == t_cf      # odd surface


def test_pure_power_limit():
    # k1 = 0: T = k2^(1/r) e0^(1-1/r) / (1 - 1/r)
    k2, r, e0 = 0.4, 1.5, 0.2
    expect = k2 ** (1 / r) * e0 ** (1 - 1 / r) / (1 - 1 / r)
    assert lemma1.reaching_time(e0, 0.0, k2, 2.0, r) == pytest.approx(expect, rel=1e-12)


def test_c1_term_only_speeds_up():
    k1, k2, a, r, e0 = 1.0, 0.5, 2.0, 1.5, 0.13
    t0 = lemma1.reaching_time(e0, k1, k2, a, r)
    assert lemma1.reaching_time_c1(e0, k1, k2, a, r, 0.0) == pytest.approx(t0, rel=1e-8)
    prev = t0
    for c1 in (1.0, 5.0, 10.0):
        t = lemma1.reaching_time_c1(e0, k1, k2, a, r, c1)
        assert 0 < t < prev
        prev = t


def test_refuses_outside_lemma_conditions():
    with pytest.raises(ValueError):
        lemma1.reaching_time(0.1, 1.0, 0.2, 2.0, 2.0)      # p/l = 2
    with pytest.raises(ValueError):
        lemma1.reaching_time(0.1, 1.0, 0.2, 1.4, 1.5)      # α < p/l
    with pytest.raises(ValueError):
        lemma1.reaching_time(0.1, 1.0, 0.0, 2.0, 1.5)      # k2 = 0


def test_measured_close_to_computed():
    """Nominal flight, pitch (initial error 0.13 rad), proposed law, tuned gains, 2 s."""
    sc = load_scenario(SCENARIO_DIR / "nominal.toml")
    out = lemma1.compare(sc, "tuned", axis=1, seconds=2.0, stream=None)
    for row in out["rows"]:
        m = row["measured"]
        assert m is not None and m["T"] is not None, row
        computed = row["T_c1_to_tol"]        # the surface actually flown (c1 = 0 in row 2)
        assert m["T"] == pytest.approx(computed, rel=0.15), row
    lem = out["rows"][1]
    assert lem["c1"] == 0.0
    assert lem["T_lemma1_to_tol"] == pytest.approx(lem["T_c1_to_tol"], rel=1e-6)
    assert math.isfinite(lem["T_lemma1"])
